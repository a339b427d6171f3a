"""What a tune writes into OUT (all rebuilt from the study's journal, so they always match it):

- trials.csv: one row per trial: number, state, objective, best so far, the gains, failed and
  constraint-breaking runs, the mean and max of each reported metric over the scenarios, wall;
- history.png: the objective per trial and the best so far (the baseline and the validation
  beside them);
- best.yaml: the base config with the best trial's gains, each marked TUNED, under a header
  that says where the numbers came from (config and spec with their SHA-256, study, trial,
  objective, scenarios, validation, date, git revision, command);
- summary.json: the same in JSON.
"""

from __future__ import annotations

import csv
import io
import math
import textwrap
from pathlib import Path

import yaml

from ..outputs import write_text
from .spec import TuneSpec

TRIALS_CSV, HISTORY_PNG, BEST_YAML, SUMMARY_JSON = "trials.csv", "history.png", "best.yaml", "summary.json"


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


# ------------------------------------------------------------------ trials.csv
def trial_rows(trials, sp: TuneSpec) -> list[dict]:
    """One dict per optuna trial (FrozenTrial), in trial order, with the best so far."""
    rows, best = [], math.inf
    for t in sorted(trials, key=lambda t: t.number):
        ua = t.user_attrs
        done = t.state.name == "COMPLETE"
        if done and t.value is not None:
            best = min(best, t.value)
        row = {"trial": t.number, "state": t.state.name.lower(), "objective": t.value if done else None,
               "best_so_far": best if math.isfinite(best) else None}
        row.update({g.column: t.params.get(g.key) for g in sp.gains})
        row.update({"failed": ua.get("failed"), "infeasible": ua.get("infeasible"), **ua.get("aggregates", {}),
                    "wall_s": ua.get("wall_s"), "backend": ua.get("backend", ""),
                    "baseline": bool(ua.get("baseline")), "error": ua.get("error", "")})
        rows.append(row)
    return rows


def write_trials_csv(out: Path, rows: list[dict]) -> Path:
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, cols, restval="", extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else (repr(v) if isinstance(v, float) else v)) for k, v in r.items()})
    return write_text(out / TRIALS_CSV, buf.getvalue())


# ------------------------------------------------------------------ history.png
def write_history(out: Path, rows: list[dict], sp: TuneSpec, validation: dict | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r["state"] == "complete"]
    x = [r["trial"] for r in done]
    y = [_num(r["objective"]) for r in done]
    pen = [r for r in done if _num(r["objective"]) >= sp.objective.failure_penalty]
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    ax.plot(x, y, "o", ms=4, alpha=0.6, color="C0", label="trial")
    if pen:
        ax.plot([r["trial"] for r in pen], [_num(r["objective"]) for r in pen], "x", color="C3",
                label=f"every run failed or broke a constraint (= penalty {sp.objective.failure_penalty:g})")
    ax.step(x, [_num(r["best_so_far"]) for r in done], where="post", color="C1", lw=2, label="best so far")
    base = next((r for r in done if r.get("baseline")), None)
    if base is not None:
        ax.axhline(_num(base["objective"]), color="0.4", ls="--", lw=1,
                   label=f"base config's gains (trial {base['trial']})")
    if validation and validation.get("best") is not None:
        ax.axhline(validation["best"], color="C2", ls=":", lw=1.5,
                   label=f"best, on {validation['scenarios']} fresh scenarios (validation)")
        if validation.get("base") is not None:
            ax.axhline(validation["base"], color="0.4", ls=":", lw=1,
                       label="base config's gains, on the fresh scenarios")
    fin = [v for v in y if math.isfinite(v) and v > 0]
    if fin and max(fin) / min(fin) > 20:
        ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(textwrap.fill(f"objective: {sp.describe_objective()}", 48), fontsize=9 if sp.margin else None)
    ax.set_title(f"pbn tune: {sp.sampler}, {len(done)} trials, {sp.n} scenarios each")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = out / f".{HISTORY_PNG}.tmp.png"
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(out / HISTORY_PNG)
    return out / HISTORY_PNG


# ------------------------------------------------------------------ best.yaml
def tuned_config(base: dict, sp: TuneSpec, values: dict, base_dir: str) -> dict:
    """The base config (plain data, every default filled in) with the gains `values` applied;
    no name or base_dir, and a relative path.file made absolute (best.yaml lives in OUT)."""
    import copy

    from ..sweep.plan import apply

    d = copy.deepcopy(base)
    for g in sp.gains:
        apply(d, g.key, float(values[g.key]), g.relative, f"gains.{g.key}", base)
    d.pop("name", None)
    d.pop("base_dir", None)
    pf = (d.get("path") or {}).get("file")
    if pf and not Path(pf).is_absolute():
        d["path"]["file"] = str((Path(base_dir) / pf).resolve())
    return d


class _Block(dict):
    """A mapping dumped in block style (a section; what is inside may be in flow style)."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Block, lambda d, v: d.represent_mapping("tag:yaml.org,2002:map", v.items(), flow_style=False))


def _yaml_with_marks(d: dict, marks: dict[str, str]) -> str:
    """YAML of `d`, section by section (block style; lists of numbers and the mappings inside a
    section's lists in flow style), a `# comment` after each two-level key of `marks`."""
    out = []
    for sec, val in d.items():
        body = _Block(val) if isinstance(val, dict) else val
        text = yaml.dump(_Block({sec: body}), Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=120)
        lines = text.splitlines()
        for key, note in marks.items():
            s, _, k = key.partition(".")
            if s != sec or not k or "." in k:
                continue
            for i, ln in enumerate(lines):
                if ln.startswith(f"  {k}:"):
                    lines[i] = f"{ln}  # {note}"
                    break
        out.extend(lines)
    return "\n".join(out) + "\n"


def best_yaml(tuned: dict, header: list[str], marks: dict[str, str]) -> str:
    return "".join(f"# {h}\n" if h else "#\n" for h in header) + _yaml_with_marks(tuned, marks)


def write_best_yaml(out: Path, text: str) -> Path:
    return write_text(out / BEST_YAML, text)
