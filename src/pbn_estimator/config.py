"""Frozen configuration of the tip-state estimator (error-state EKF, docs/derivation.md).

Noise values are 1-sigma (sigma_*, p0_*) or white-noise densities (q_*: variance per second,
so a random walk of density q grows to sqrt(q t) after t seconds). Defaults: an NDI Aurora-like
EM tracker (0.05 mm, 0.002 rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

SECTION = "estimator"
MIN_GATE = 0.9  # a gate probability below it rejects many good samples


@dataclass(frozen=True)
class EstimatorConfig:
    """Tuning of `TipStateEstimator`. Units: mm, rad, s, 1/mm."""

    enabled: bool = field(default=False, metadata=spec(
        doc="estimate the tip state and the realised commands with the filter"))
    sigma_p_mm: float = field(default=0.05, metadata=spec(0.0, 100.0, lo_open=True, unit="mm",
                              doc="tracker position noise, 1-sigma per axis"))
    sigma_theta_rad: float = field(default=0.002, metadata=spec(0.0, 1.0, lo_open=True, unit="rad",
                                   doc="tracker orientation noise, 1-sigma per axis of the tip frame"))
    q_p: float = field(default=1e-4, metadata=spec(0.0, 1e3, unit="mm^2/s",
                       doc="process noise density on the position (unmodelled motion)"))
    q_theta: float = field(default=1e-7, metadata=spec(0.0, 1.0, unit="rad^2/s",
                           doc="process noise density on the orientation (unmodelled rotation)"))
    q_f: float = field(default=1e-7, metadata=spec(0.0, 1.0, unit="(1/mm)^2/s",
                       doc="random-walk density of the tissue disturbance f"))
    p0_p_mm: float = field(default=0.1, metadata=spec(0.0, 1e3, lo_open=True, unit="mm",
                           doc="initial 1-sigma of the position, per axis"))
    p0_theta_rad: float = field(default=0.005, metadata=spec(0.0, 3.2, lo_open=True, unit="rad",
                                doc="initial 1-sigma of the orientation, per axis"))
    p0_roll_rad: float = field(default=0.05, metadata=spec(0.0, 3.2, lo_open=True, unit="rad",
                               doc="initial 1-sigma of the roll about the needle axis if five_dof "
                                   "(the sensor does not measure it)"))
    p0_f: float = field(default=0.005, metadata=spec(0.0, 1.0, lo_open=True, unit="1/mm",
                        doc="initial 1-sigma of f, per channel"))
    five_dof: bool = field(default=False, metadata=spec(
        doc="5-DOF sensor: position and needle axis only, the roll of the pose is ignored"))
    latency: float = field(default=0.0, metadata=spec(0.0, 1.0, unit="s",
                           doc="tracker latency: a measurement stamped t was sampled at t - latency"))
    gate_probability: float = field(default=0.9999, metadata=spec(0.0, 1.0, unit="-",
                                    doc="chi-square gate on the NIS; 0 or 1 disables it"))
    history: float = field(default=0.5, metadata=spec(0.0, 10.0, unit="s",
                           doc="how far back a late measurement is still applied"))
    nis_window: int = field(default=2000, metadata=spec(1, 1_000_000, unit="samples",
                            doc="how many recent NIS values log() keeps"))

    def __post_init__(self) -> None:
        if self.latency > self.history:
            raise ConfigError(f"{SECTION}.latency", self.latency,
                              f"at most {SECTION}.history ({self.history} s): every sample would be "
                              "older than the history and rejected; raise history")
        if self.q_p == self.q_theta == self.q_f == 0.0:
            raise ConfigError(f"{SECTION}.q_f", self.q_f,
                              "> 0 when q_p and q_theta are 0: without process noise the covariance "
                              "shrinks to zero and the filter stops listening to the tracker")
        if 0.0 < self.gate_probability < MIN_GATE:
            raise ConfigError(f"{SECTION}.gate_probability", self.gate_probability,
                              f"0 or 1 (no gate) or {MIN_GATE} to 1: a lower probability rejects "
                              f"more than {1 - MIN_GATE:.0%} of good samples")
