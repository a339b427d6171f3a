"""Frozen configuration of the high-level controller (Sec. II-B, values of Sec. III-B)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pbn_interfaces_py.schema import spec


@dataclass(frozen=True)
class HLCConfig:
    """Gains of eqs. (3)-(5). Lengths in mm, rates in 1/s.

    Live (spec live=True, changeable while a run goes on): the gains and weights of eqs. (3)-(5) and approach_limit,
    read afresh at every step (the virtual target's s is kept). Read-only: epsilon (eq. 6's
    margin, checked at load and not used by a step: a change would do nothing), saturate (a
    limit) and the printed_* sign choices (which law runs)."""

    c1: float = field(default=1.1, metadata=spec(0.0, None, lo_open=True, unit="mm^2 (Lyapunov weight)", live=True))
    c2: float = field(default=1.24, metadata=spec(0.0, None, lo_open=True, unit="rad^2 (Lyapunov weight)", live=True))
    ka: float = field(default=0.8, metadata=spec(0.0, None, lo_open=True, unit="1/s", doc="eq. (4)", live=True))
    kb: float = field(default=15.0, metadata=spec(0.0, None, lo_open=True, unit="1/s", doc="pitch gain, eq. (5)", live=True))
    kc: float = field(default=15.0, metadata=spec(0.0, None, lo_open=True, unit="1/s", doc="yaw gain, eq. (5)", live=True))
    d1: float = field(default=150.0, metadata=spec(0.0, None, lo_open=True, unit="mm", doc="eq. (3), z", live=True))
    d2: float = field(default=150.0, metadata=spec(0.0, None, lo_open=True, unit="mm", doc="eq. (3), y", live=True))
    approach_limit: float = field(default=0.0, metadata=spec(0.0, math.pi / 2, hi_open=True, unit="rad", live=True, doc=(
        "bound on each channel's approach heading, the angle eq. (5) steers th_e (psi_e) to: rho + (c2/c1) v1 z_e "
        "(sin th_e - sin rho)/(th_e - rho) / Kb; beyond it the command steers to the bound; 0: none, eq. (5) as printed")))
    epsilon: float = field(default=0.1, metadata=spec(0.0, math.pi / 2, lo_open=True, hi_open=True,
                                                      unit="rad", doc="margin of eq. (6)"))
    saturate: bool = field(default=True, metadata=spec(doc="limit |v_ref| to Kmax v1"))
    printed_signs: bool = field(default=False, metadata=spec(
        doc="use the signs of eqs. (3), (5) as printed (diverges; for demonstration only): both of the two below"))
    printed_rho_psi: bool = field(default=False, metadata=spec(
        doc="rho_psi = +asin(...) as printed in eq. (3) (alone it converges; docs/derivation.md)"))
    printed_cross_term: bool = field(default=False, metadata=spec(
        doc="the u_psi cross term of eq. (5) with its printed sign and without cos(theta_e) (alone it diverges)"))
