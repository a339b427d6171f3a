"""Frozen configuration of the segment allocator (eqs. 8-9, bounds of Sec. III-B)."""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

BACKENDS = ("qpsolvers", "closed_form")


@dataclass(frozen=True)
class AllocatorConfig:
    """Offsets in mm, rates in mm/s.

    Live (changeable while a run goes on): the objective, weights and neutral (still checked
    against the bounds). Read-only: the bounds b_lower, b_upper, rate_max (limits) and the
    backend/solver."""

    b_lower: float = field(default=0.0, metadata=spec(-100.0, 100.0, unit="mm"))
    b_upper: float = field(default=35.0, metadata=spec(-100.0, 100.0, unit="mm"))
    rate_max: float = field(default=2.0, metadata=spec(0.0, 100.0, lo_open=True, unit="mm/s",
                            doc="v_upper = -v_lower"))
    weights: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 1.0), metadata=spec(
        0.0, None, lo_open=True, length=4, doc="diagonal of Q in eq. (8)", live=True))
    neutral: float = field(default=0.0, metadata=spec(-100.0, 100.0, unit="mm",
                           doc="offset the objective pulls each segment to; 0 = eq. (8) as printed", live=True))
    backend: str = field(default="closed_form", metadata=spec(choices=BACKENDS, doc=(
        "closed_form: the exact optimum of eqs. (8)-(9) in closed form (equals the QP to 1e-14 mm, ~10x "
        "faster); qpsolvers: the QP through qpsolvers (the test oracle)")))
    solver: str = field(default="daqp", metadata=spec(doc="qpsolvers solver name"))

    def __post_init__(self) -> None:
        if self.b_upper <= self.b_lower:
            raise ValueError(f"allocator.b_upper ({self.b_upper}) must be > allocator.b_lower ({self.b_lower})")
        if self.backend == "qpsolvers":
            import qpsolvers

            if self.solver not in qpsolvers.available_solvers:
                raise ConfigError("allocator.solver", self.solver,
                                  "an installed qpsolvers backend: " + ", ".join(qpsolvers.available_solvers))
        if not self.b_lower <= self.neutral <= self.b_upper:
            raise ValueError(f"allocator.neutral ({self.neutral}) must lie in [b_lower, b_upper] = "
                             f"[{self.b_lower}, {self.b_upper}]")
