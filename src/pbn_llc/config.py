"""Frozen configuration of the low-level controller (Sec. II-C, values of Sec. III-B).

The readings of the paper's LLC (docs/derivation.md, "LLC"), each a field whose default is the
original one: `form` (what u drives), `gamma_reading` (1/gamma or gamma as the update rate),
`rbf_layout` (two 1-D rows or one 2-D grid) and `adaptation_guard` (freeze / off / projection).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

GUARDS = ("freeze", "off", "projection")


@dataclass(frozen=True)
class LLCConfig:
    """PD + Gaussian-RBF adaptive term, eqs. (10)-(12). Commands v in rad/s.

    Live (changeable while a run goes on, the adaptive weights and the filters' states kept):
    kp, kd, gamma, lam and deriv_tau, read afresh at every step. Read-only: mode, form and the
    readings (which law runs), the RBF network (n_rbf, n_rbf_grid, rbf_min/max, sigma: the
    weights' meaning), estimator_tau (the estimate's filter is built with it), the adaptation
    guard and its bound a_max (a limit)."""

    mode: str = field(default="adaptive", metadata=spec(choices=("adaptive", "pd", "ideal"),
                      doc="ideal: v = v_ref exactly (bypasses LLC, allocator and EFM)"))
    kp: float = field(default=40.0, metadata=spec(0.0, None, unit="1/s (rate), 1/s^2 (slotine_li)", live=True))
    kd: float = field(default=10.0, metadata=spec(0.0, None, unit="- (rate), 1/s (slotine_li)", live=True))
    n_rbf: int = field(default=25, metadata=spec(1, 1000, doc="m, RBFs per channel"))
    rbf_min: float = field(default=-0.03, metadata=spec(-10.0, 10.0, unit="rad/s"))
    rbf_max: float = field(default=0.03, metadata=spec(-10.0, 10.0, unit="rad/s"))
    sigma: float = field(default=0.01, metadata=spec(0.0, None, lo_open=True, unit="rad/s"))
    gamma: float = field(default=15.0, metadata=spec(0.0, None, lo_open=True, unit="-",
                         doc="Gamma = gamma I; update rate is 1/gamma (eq. 12) or gamma (gamma_reading)", live=True))
    lam: float = field(default=3.5, metadata=spec(0.0, None, unit="1/s", doc="Lambda = lam I", live=True))
    deriv_tau: float = field(default=0.05, metadata=spec(0.0, 10.0, unit="s",
                             doc="low-pass time constant of the derivative estimates", live=True))
    estimator_tau: float = field(default=0.0, metadata=spec(0.0, 10.0, unit="s",
                                 doc="low-pass time constant of the realised-command estimate; 0 = none"))
    anti_windup: bool = field(default=True, metadata=spec(
        doc="freeze adaptation while the offset command is rate- or range-limited; the legacy key of "
            "adaptation_guard, read only while that is '' (true = freeze, false = off)"))
    form: str = field(default="rate", metadata=spec(choices=("rate", "slotine_li"), doc=(
        "what u drives: rate = the offset command's rate (delta_cmd = delta_realised + u dt/(K v1)); "
        "slotine_li = its acceleration (a command-rate state integrated from u, eqs. 13-15)")))
    gamma_reading: str = field(default="inverse", metadata=spec(choices=("inverse", "gain"), doc=(
        "inverse: a_hat' = -(1/gamma) Y^T s (eq. 12 as printed); gain: a_hat' = -gamma Y^T s "
        "(the law the proof, eqs. 13-15, yields)")))
    rbf_layout: str = field(default="rows", metadata=spec(choices=("rows", "grid"), doc=(
        "rows: n_rbf 1-D RBFs per channel, g(v_y) for y and g(v_z) for z; grid: one 2-D grid of "
        "n_rbf_grid x n_rbf_grid centres over (v_y, v_z), the same g(v) in both rows of Y")))
    n_rbf_grid: int = field(default=5, metadata=spec(1, 100, doc="centres per axis of the grid layout"))
    adaptation_guard: str = field(default="", metadata=spec(choices=("",) + GUARDS, doc=(
        "'' = from anti_windup (true: freeze, false: off); freeze: no update while the allocator "
        "limits; off: always update; projection: always update, each |a_hat_ij| <= a_max")))
    a_max: float = field(default=0.01, metadata=spec(0.0, None, lo_open=True, unit="rad/s^2 (rate), rad/s^3 (slotine_li)", doc=(
        "projection bound of each weight: the largest plausible disturbance one RBF must cancel "
        "(docs/derivation.md, LLC)")))

    def __post_init__(self) -> None:
        if self.rbf_max <= self.rbf_min:
            raise ValueError(f"llc.rbf_max ({self.rbf_max}) must be > llc.rbf_min ({self.rbf_min})")
        self._resolve_guard()

    def _resolve_guard(self) -> None:
        """adaptation_guard, when given, decides; '' leaves it to anti_windup (the legacy key).
        anti_windup: false beside adaptation_guard: freeze contradicts it: a ConfigError naming
        both keys. anti_windup: true is also that key's default, so beside off or projection it
        cannot be told from unset (a config overridden one key at a time, as sweeps and
        with_overrides do, carries it): the guard decides."""
        if self.adaptation_guard == "freeze" and not self.anti_windup:
            raise ConfigError("llc.anti_windup", False, "true (or unset) with llc.adaptation_guard = 'freeze'; "
                              "anti_windup false means adaptation_guard off: give one of the two keys")

    @property
    def guard(self) -> str:
        """The effective adaptation guard: freeze, off or projection."""
        return self.adaptation_guard or ("freeze" if self.anti_windup else "off")
