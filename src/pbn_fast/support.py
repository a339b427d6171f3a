"""`supports(cfg)`: whether the kernels run exactly the model pbn.loop.run would, field by field.

Every field of every section the in-process loop reads is listed in FIELDS with what the kernel
implements: ANY value, only the values of an `In(...)` set, or only the dataclass's DEFAULT.
A field that is not listed (one added to a config after this table was written) is refused
whatever its value: a new reading of an equation must be implemented here (or declared
irrelevant) before the fast path runs it, so a change to one side without the other fails
tests/pbn_fast/test_support.py. Sections the loop never reads (the graph's, the real trackers')
are IGNORED as a whole.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

from pbn.config import RunConfig

from . import layout as L
from .kernels import MAX_RBF


@dataclass(frozen=True)
class In:
    """The kernel implements exactly these values."""

    values: tuple

    def reason(self, value) -> str | None:
        return None if value in self.values else f"= {value!r}: the kernel implements {', '.join(map(repr, self.values))}"


@dataclass(frozen=True)
class AtMost:
    """The kernel implements values up to this one."""

    limit: float

    def reason(self, value) -> str | None:
        return None if value <= self.limit else f"= {value!r}: the kernel implements up to {self.limit!r}"


class _Any:
    def reason(self, value) -> str | None:
        return None

    def __repr__(self) -> str:
        return "ANY"


class _Default:
    def __repr__(self) -> str:
        return "DEFAULT"


ANY, DEFAULT = _Any(), _Default()

# the sections pbn.loop.run never reads: the real trackers', the 3D Slicer sink's, the node graph's
IGNORED = ("tracking", "igtl", "ndi", "slicer", "graph")

FIELDS: dict[str, dict[str, object]] = {
    "": {"name": ANY, "description": ANY, "base_dir": ANY},
    # the table of eq. (2), whatever builds it (kernels.path_lookup reads the table)
    "path": {"kind": ANY, "length": ANY, "curvature": ANY, "torsion": ANY, "file": ANY, "smoothing": ANY, "ds": ANY},
    "needle": {"v1": ANY, "kmin": ANY, "kmax": ANY, "offset_ref": ANY},
    # the true needle apart from the model (kernels.plant_gain, actuator_step, layer_scale)
    "plant": {"kmin_scale": ANY, "kmax_scale": ANY, "offset_ref_scale": ANY, "efm_shape": In(("sin2", "isotropic")),
              "layers": ANY, "actuator_tau": ANY, "actuator_backlash": ANY, "actuator_delay": ANY},
    "disturbance": {"terms": ANY, "scale": ANY},  # each term: TERM_FIELDS
    "hlc": {"c1": ANY, "c2": ANY, "ka": ANY, "kb": ANY, "kc": ANY, "d1": ANY, "d2": ANY,
            "epsilon": ANY,  # eq. (6)'s margin: checked at load, not used by a step
            "saturate": ANY, "printed_signs": ANY, "approach_limit": ANY,
            "printed_rho_psi": In((False,)), "printed_cross_term": In((False,))},  # (only both, printed_signs)
    # the tip-state filter in lockstep (kernels.eskf_*, called by run_one as StepChain calls it)
    "estimator": {"enabled": ANY, "sigma_p_mm": ANY, "sigma_theta_rad": ANY, "q_p": ANY, "q_theta": ANY,
                  "q_f": ANY, "p0_p_mm": ANY, "p0_theta_rad": ANY, "p0_roll_rad": ANY, "p0_f": ANY,
                  "five_dof": ANY, "latency": ANY, "gate_probability": ANY, "history": ANY, "nis_window": ANY},
    "llc": {"mode": In(("adaptive", "pd", "ideal")), "kp": ANY, "kd": ANY,
            "n_rbf": ANY,  # (rows: n_rbf <= MAX_RBF, _consistency)
            "rbf_min": ANY,
            "rbf_max": ANY, "sigma": ANY, "gamma": ANY, "lam": ANY, "deriv_tau": ANY, "estimator_tau": ANY,
            "anti_windup": ANY, "form": In(("rate", "slotine_li")), "gamma_reading": In(("inverse", "gain")),
            "rbf_layout": In(("rows", "grid")), "n_rbf_grid": ANY,  # (grid: n_rbf_grid^2 <= MAX_RBF, _consistency)
            "adaptation_guard": In(("", "freeze", "off", "projection")), "a_max": ANY},
    "allocator": {"b_lower": ANY, "b_upper": ANY, "rate_max": ANY, "weights": ANY, "neutral": ANY,
                  "backend": In(("closed_form",)),
                  "solver": ANY},  # (qpsolvers only)
    "sim": {"dt": ANY, "duration": ANY, "tracker_rate": ANY, "tracker_noise_mm": ANY, "tracker_noise_rad": ANY,
            "tracker_latency": ANY, "tracker_bias_walk_mm": ANY, "tracker_bias_walk_rad": ANY,
            "tracker_five_dof": ANY, "tracker_dropout": ANY, "seed": ANY,  # (dropout: with the estimator, _consistency)
            "initial_error": ANY, "initial_offsets": ANY, "metrics_after": ANY},
    # the pose gate is checked in the kernel (a rejection hands the run to pbn.loop.run); the
    # stamp check passes every lockstep stamp while the control period is within stamp_max_gap
    # (checked below); the rest are real time's, the supervisor's and the nodes'
    "safety": {"pose_timeout": ANY, "max_jump_mm": ANY, "max_jump_rad": ANY, "workspace_min": ANY,
               "workspace_max": ANY, "quaternion_tol": ANY, "stamp_future_tol": ANY, "stamp_max_age": ANY,
               "stamp_drift": ANY, "stamp_max_gap": ANY, "stamp_reanchor": ANY, "heartbeat_timeout": ANY,
               "targets_timeout": ANY, "max_late_periods": ANY, "max_late_fraction": ANY, "orchestrator_timeout": ANY,
               "resume": ANY},
    # fault injection is the graph's (the sim node); the fast path takes none
    "faults": {f: DEFAULT for f in ("tracker_nan_at", "tracker_bad_quaternion_at", "tracker_jump_at",
                                    "tracker_jump_mm", "tracker_outside_at", "tracker_dropout_at",
                                    "tracker_dropout_for", "hang_role", "hang_at", "crash_role", "crash_at")},
}
TERM_FIELDS: dict[str, object] = {"channel": In(("y", "z")), "kind": In(L.KINDS), "amp": ANY, "omega": ANY,
                                  "phase": ANY, "t_start": ANY, "label": ANY}


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _fields(obj, section: str, table: dict[str, object]) -> str | None:
    """The first field of dataclass `obj` the kernel does not implement, with why (None if none)."""
    for f in dataclasses.fields(obj):
        key = f"{section}.{f.name}" if section else f.name
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not section:
            continue  # a section: checked on its own
        rule = table.get(f.name)
        if rule is None:
            return f"{key}: a field pbn_fast does not know (add it to pbn_fast.support.FIELDS with what the kernel implements)"
        if rule is DEFAULT:
            if value != _default(f):
                return f"{key} = {value!r}: the kernel implements only the default ({_default(f)!r})"
            continue
        why = rule.reason(value)
        if why is not None:
            return f"{key} {why}"
    return None


def _sections(cfg: RunConfig) -> str | None:
    why = _fields(cfg, "", FIELDS[""])
    if why is not None:
        return why
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if not dataclasses.is_dataclass(value) or f.name in IGNORED:
            continue
        if f.name not in FIELDS:
            return f"{f.name}: a config section pbn_fast does not know (add it to pbn_fast.support.FIELDS)"
        why = _section(f.name, value)
        if why is not None:
            return why
    return None


def _section(name: str, value) -> str | None:
    """_fields of one section, remembered by value (a study's runs share most sections)."""
    try:
        return _section_cached(name, value, id(FIELDS.get(name)))
    except TypeError:  # an unhashable section
        return _fields(value, name, FIELDS[name])


@functools.lru_cache(maxsize=4096)
def _section_cached(name: str, value, _table_id: int) -> str | None:
    return _fields(value, name, FIELDS[name])


def _consistency(cfg: RunConfig) -> str | None:
    """What the kernel assumes beyond single fields."""
    from pbn_safety.stamps import NS
    from pbn_sim.disturbance import KINDS

    if tuple(KINDS) != L.KINDS:
        return f"pbn_sim.disturbance.KINDS is {KINDS}, the kernel's branches are {L.KINDS}"
    why = _terms(cfg.disturbance.terms)
    if why is not None:
        return why
    if cfg.sim.tracker_dropout > 0 and not cfg.estimator.enabled:
        return (f"sim.tracker_dropout = {cfg.sim.tracker_dropout!r}: the kernel implements a missing sample only "
                "with estimator.enabled (its prediction step); without it the controllers' hold is not in the kernel")
    c = cfg.llc
    if c.rbf_layout == "rows" and c.n_rbf > MAX_RBF:
        return (f"llc.n_rbf = {c.n_rbf!r}: the kernel implements up to {MAX_RBF} with rbf_layout rows "
                "(numpy's sum of more is not mirrored, kernels.pairwise_dot)")
    if c.rbf_layout == "grid" and c.n_rbf_grid ** 2 > MAX_RBF:
        return (f"llc.n_rbf_grid = {c.n_rbf_grid!r}: the kernel implements n_rbf_grid^2 up to {MAX_RBF} "
                "(numpy's sum of more is not mirrored, kernels.pairwise_dot)")
    a, lim = cfg.allocator, cfg.limits
    if (lim.b_lower, lim.b_upper, lim.rate_max) != (a.b_lower, a.b_upper, a.rate_max):
        return "the sim's last-line limits differ from the allocator's bounds (the kernel uses the allocator's)"
    period_ns = round(cfg.sim.control_period * NS)
    if period_ns + 1 > round(cfg.safety.stamp_max_gap * NS):
        return (f"sim's control period {cfg.sim.control_period:g} s is not within safety.stamp_max_gap: the "
                "stamp check would reject poses (not in the kernel)")
    return None


@functools.lru_cache(maxsize=1024)
def _terms(terms: tuple) -> str | None:
    for i, term in enumerate(terms):
        why = _fields(term, f"disturbance.terms[{i}]", TERM_FIELDS)
        if why is not None:
            return why
    return None


def supports(cfg: RunConfig) -> tuple[bool, str]:
    """(True, "") if pbn_fast runs exactly the model pbn.loop.run runs for cfg, else (False, why)."""
    why = _sections(cfg) or _consistency(cfg)
    return (why is None, why or "")
