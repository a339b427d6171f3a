"""Frozen configuration of the low-level controller (Sec. II-C, values of Sec. III-B)."""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.schema import spec


@dataclass(frozen=True)
class LLCConfig:
    """PD + Gaussian-RBF adaptive term, eqs. (10)-(12). Commands v in rad/s."""

    mode: str = field(default="adaptive", metadata=spec(choices=("adaptive", "pd", "ideal"),
                      doc="ideal: v = v_ref exactly (bypasses LLC, allocator and EFM)"))
    kp: float = field(default=40.0, metadata=spec(0.0, None, unit="1/s"))
    kd: float = field(default=10.0, metadata=spec(0.0, None, unit="-"))
    n_rbf: int = field(default=25, metadata=spec(1, 1000, doc="m, RBFs per channel"))
    rbf_min: float = field(default=-0.03, metadata=spec(-10.0, 10.0, unit="rad/s"))
    rbf_max: float = field(default=0.03, metadata=spec(-10.0, 10.0, unit="rad/s"))
    sigma: float = field(default=0.01, metadata=spec(0.0, None, lo_open=True, unit="rad/s"))
    gamma: float = field(default=15.0, metadata=spec(0.0, None, lo_open=True, unit="-",
                         doc="Gamma = gamma I; update rate is 1/gamma (eq. 12)"))
    lam: float = field(default=3.5, metadata=spec(0.0, None, unit="1/s", doc="Lambda = lam I"))
    deriv_tau: float = field(default=0.05, metadata=spec(0.0, 10.0, unit="s",
                             doc="low-pass time constant of the derivative estimates"))
    estimator_tau: float = field(default=0.0, metadata=spec(0.0, 10.0, unit="s",
                                 doc="low-pass time constant of the realised-command estimate; 0 = none"))
    anti_windup: bool = field(default=True, metadata=spec(
        doc="freeze adaptation while the offset command is rate- or range-limited"))

    def __post_init__(self) -> None:
        if self.rbf_max <= self.rbf_min:
            raise ValueError(f"llc.rbf_max ({self.rbf_max}) must be > llc.rbf_min ({self.rbf_min})")
