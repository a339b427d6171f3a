"""`SimConfig`: the simulation's section of a run config (time step, duration, tracker model,
initial state), and the control period derived from it, defined once."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pbn_interfaces_py.schema import spec


@dataclass(frozen=True)
class SimConfig:
    """In-process simulation: time step, duration, tracker model, initial state."""

    dt: float = field(default=0.001, metadata=spec(1e-5, 0.1, unit="s", doc="plant and control period"))
    duration: float = field(default=120.0, metadata=spec(0.0, 1e5, lo_open=True, unit="s"))
    tracker_rate: float = field(default=0.0, metadata=spec(0.0, 1e5, unit="Hz",
                                doc="EM tracker sample rate; 0 = every control step"))
    tracker_noise_mm: float = field(default=0.0, metadata=spec(0.0, 10.0, unit="mm", doc="1-sigma"))
    tracker_noise_rad: float = field(default=0.0, metadata=spec(0.0, 1.0, unit="rad", doc="1-sigma"))
    tracker_latency: float = field(default=0.0, metadata=spec(0.0, 1.0, unit="s", doc=(
        "age of a tracker sample when the controllers get it (its stamp stays the step's, as a tracker "
        "that stamps on receipt); rounded to whole control periods")))
    tracker_bias_walk_mm: float = field(default=0.0, metadata=spec(0.0, 10.0, unit="mm/sqrt(s)", doc=(
        "random walk of a slowly drifting position bias (1-sigma growth per sqrt(s))")))
    tracker_bias_walk_rad: float = field(default=0.0, metadata=spec(0.0, 1.0, unit="rad/sqrt(s)", doc=(
        "random walk of a slowly drifting orientation bias (ZYX angles)")))
    tracker_five_dof: bool = field(default=False, metadata=spec(doc=(
        "a 5-DOF sensor: position and needle axis only; the roll is rebuilt with no spin from +y at the "
        "first sample, as pbn_tracking's sources do (pbn_tracking/five_dof.py)")))
    tracker_dropout: float = field(default=0.0, metadata=spec(0.0, 1.0, lo_open=False, doc=(
        "probability that a sample is missing (seeded); needs estimator.enabled in the graph's lockstep")))
    seed: int = field(default=0, metadata=spec(0, 2**32 - 1))
    initial_error: tuple[float, ...] = field(default=(-2.2, 1.1, 1.3, 0.02, 0.01, -0.03), metadata=spec(
        -1000.0, 1000.0, length=6, unit="mm, mm, mm, rad, rad, rad",
        doc="[x_e, y_e, z_e, phi_e, theta_e, psi_e] of {N} w.r.t. {P}(0), in {P}"))
    initial_offsets: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0), metadata=spec(
        -100.0, 100.0, length=4, unit="mm"))
    metrics_after: float = field(default=20.0, metadata=spec(0.0, None, unit="s",
                                 doc="RMS/max metrics use t >= this"))

    def __post_init__(self) -> None:
        e = self.initial_error
        if not all(abs(a) < math.pi / 2 for a in e[3:]):
            raise ValueError("sim.initial_error angles must be within (-pi/2, pi/2) rad")

    @property
    def control_every(self) -> int:
        """Plant steps per control period: the controllers run once per tracker sample
        (tracker_rate; every plant step if 0)."""
        if self.tracker_rate <= 0:
            return 1
        return max(1, int(round(1.0 / (self.tracker_rate * self.dt))))

    @property
    def tracker_delay_steps(self) -> int:
        """tracker_latency in whole control periods."""
        return int(round(self.tracker_latency / self.control_period))

    @property
    def control_period(self) -> float:
        """The controllers' period (s): control_every plant steps of dt."""
        return self.control_every * self.dt

    @property
    def steps(self) -> int:
        """Plant steps of the whole run."""
        return int(round(self.duration / self.dt))
