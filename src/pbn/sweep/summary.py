"""summary.json: run counts, the success rate overall and per LLC mode (failed and invalid runs
count as not successful), the metric's median/p90/max and the failures by error; and the lines
`pbn sweep` prints at the end."""

from __future__ import annotations

import math
from typing import Any

from .spec import SweepSpec


def number(v: Any) -> float:
    """A CSV cell as a float (NaN if it is not a number)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def mode_column(sp: SweepSpec) -> str | None:
    """The CSV column of llc.mode if the sweep varies it."""
    return next((p.column for p in sp.params if p.key == "llc.mode"), None)


FEASIBLE = "feasibility.feasible"  # metrics.json: can the true needle follow the path (pbn.feasibility)


def infeasible(r: dict) -> bool:
    """A run whose true needle cannot bend as much as the path asks: no controller failure."""
    return str(r.get(FEASIBLE, "")).strip().lower() in ("false", "0", "0.0")


SHORTFALL = "feasibility.shortfall_mm"  # metrics.json: a follower's deviation at the end from the segments' reach


def beyond_reach(r: dict, sp: SweepSpec) -> bool:
    """A run where even a needle that follows the path exactly ends at least the success bound off
    for want of the segments' reach, disturbance included (pbn.feasibility.reach): counted apart
    when the success metric is the final position error with a `below` bound."""
    from ..feasibility import beyond_reach as beyond

    return sp.metric == "position_error_mm.final" and sp.below is not None and beyond(number(r.get(SHORTFALL)), sp.below)


def _stats(rs: list[dict], sp: SweepSpec) -> dict:
    ok = [r for r in rs if r["status"] == "ok"]
    vals = sorted(number(r.get(sp.metric)) for r in ok)
    succ = sum(sp.succeeded(v) for v in vals)
    fin = [v for v in vals if math.isfinite(v)]
    feas = [r for r in ok if not infeasible(r)]
    succ_feas = sum(sp.succeeded(number(r.get(sp.metric))) for r in feas)
    reach = [r for r in feas if not beyond_reach(r, sp)]
    succ_reach = sum(sp.succeeded(number(r.get(sp.metric))) for r in reach)

    def q(p: float):
        return fin[min(len(fin) - 1, int(round(p * (len(fin) - 1))))] if fin else None

    return {"runs": len(rs), "ok": len(ok), "failed": sum(r["status"] == "failed" for r in rs),
            "invalid": sum(r["status"] == "invalid" for r in rs), "success": succ,
            "success_rate": succ / len(rs) if rs else None,
            "success_rate_of_ok": succ / len(ok) if ok else None,
            "infeasible": len(ok) - len(feas), "success_of_feasible": succ_feas,
            "success_rate_of_feasible": succ_feas / len(feas) if feas else None,
            "beyond_reach": len(feas) - len(reach), "success_within_reach": succ_reach,
            "success_rate_within_reach": succ_reach / len(reach) if reach else None,
            f"{sp.metric}": {"median": q(0.5), "p90": q(0.9), "max": fin[-1] if fin else None}}


def _by_mode(rows: list[dict], sp: SweepSpec) -> dict[str, list[dict]]:
    col = mode_column(sp)
    by: dict = {}
    for r in rows:
        m = r.get(col) if col else r.get("llc") or "?"
        by.setdefault(m or "?", []).append(r)
    return by


def _errors(rows: list[dict]) -> dict[str, int]:
    errors: dict = {}
    for r in rows:
        if r["status"] != "ok":
            e = (r.get("error") or "").split(":")[0]
            errors[e] = errors.get(e, 0) + 1
    return errors


def summarize(rows: list[dict], sp: SweepSpec, planned: int | None = None) -> dict:
    """summary.json: counts, success rate per LLC mode (failed/invalid runs count as not successful)."""
    s = _stats(rows, sp)
    return {"planned": planned if planned is not None else len(rows), "runs": len(rows),
            "runs_ok": s["ok"], "runs_failed": s["failed"] + s["invalid"], "runs_invalid": s["invalid"],
            "success": {"metric": sp.metric, "below": sp.below, "above": sp.above},
            "success_rate": s["success_rate"], "success_rate_of_ok": s["success_rate_of_ok"],
            "runs_infeasible": s["infeasible"], "success_rate_of_feasible": s["success_rate_of_feasible"],
            "failures_by_error": _errors(rows),
            "by_llc_mode": {m: _stats(rs, sp) for m, rs in sorted(_by_mode(rows, sp).items())}}


def result_lines(r) -> list[str]:
    """What `pbn sweep` prints at the end of a SweepResult: counts, success per LLC mode, files."""
    from ..metrics import _fmt

    s = r.summary
    lines = [f"[pbn] sweep: {r.planned} runs ({r.skipped} resumed, {len(r.executed)} run now): "
             f"{s['runs_ok']} ok, {s['runs_failed']} failed; success ({s['success']['metric']}) "
             f"{_fmt(s['success_rate'])} overall"]
    for mode, m in s["by_llc_mode"].items():
        lines.append(f"[pbn]   llc {mode}: {m['success']}/{m['runs']} successful ({_fmt(m['success_rate'])}), "
                     f"{m['failed'] + m['invalid']} failed; {m['infeasible']} infeasible (the true needle cannot "
                     f"bend as the path asks), {_fmt(m['success_rate_of_feasible'])} of the feasible successful; "
                     f"{m['beyond_reach']} of those beyond the segments' reach (a follower of the path would end "
                     f"off by the success bound), {_fmt(m['success_rate_within_reach'])} of the rest successful")
    lines.append(f"[pbn] wrote {r.out / 'runs.csv'}, {r.out / 'summary.json'} and {len(r.figures)} figures")
    return lines
