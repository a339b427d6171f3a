"""`pbn replay`: run the controller cores offline on a recorded bag and compare with what the
graph published.

The recorded tracker poses (/pbn/tip_pose) and joint states (/joint_states) are fed, in order,
through the same cores the ROS nodes use (PathFollowingHLC -> AdaptiveLLC with its
CommandEstimator -> SegmentAllocator, each behind its node's pose gate, zero-order hold, re-send
dedupe and StampSync pairing), and the recomputed /pbn/command_ref, /pbn/projected_offset_cmd and
/pbn/segment_targets are compared stamp by stamp with the recorded ones.

OPEN LOOP: the poses and joint states are the recorded ones; a changed config (other gains,
`--llc pd`) changes the commands but not the needle's response to them. A replay with other
settings shows what the controllers would have commanded on the same measurements, not what the
needle would have done.

With the bag's own config and a lockstep (`--clock sim`) bag the replay is bit-for-bit: every
input is a float64 read from the same message fields with the same conversions (msgs.read_pose,
x * MM_PER_M, ns * 1e-9), every parameter is the same float64 (ROS params and the bag's
config_yaml both carry Python reprs), and the cores are deterministic pure Python/NumPy, so the
same operations in the same order give the same doubles. Wall-clock bags pair joint states with
the newest one received (`joints_pairing: latest`), which depends on arrival order; the replay
uses the bag's log (reception) order, so agreement there is close but not guaranteed.

Live parameter changes (`ros2 param set /hlc hlc.kb 2.0` during the run, README "Changing gains
while it runs") are replayed at the step they took effect at: each node logs the change it took,
with the step's stamp, as a record on /rosout (pbn_interfaces_py.live.applied_line), and the
replay hands the same config to the same stepper before that step's inputs, so a lockstep bag
with live changes still replays bit for bit. With `--config` (other parameters by choice) the
bag's changes are not applied, and a bag whose /parameter_events show changes without those
records (e.g. recorded without /rosout) replays with the initial parameters: both say so in the
notes.

The per-message logic is the nodes' own: `HLCStepper`, `LLCStepper` and `AllocatorStepper`
(rclpy-free, on plain values), composed by `pbn.chain.StepChain` as the in-process loop uses
them. Messages are converted with the nodes' own functions (pbn_ros.msgs: m -> mm here).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import PbnError
from pbn_interfaces_py.live import parse_applied
from pbn_interfaces_py.namespace import logger_prefix
from pbn_interfaces_py.schema import build, to_dict
from pbn_interfaces_py.units import MM_PER_M
from pbn_ros.bag import decoded
from pbn_ros import msgs

from .chain import StepChain
from .config import RunConfig, build_path

INPUTS = (tp.TIP_POSE, tp.JOINT_STATES)
COMPARED = (tp.COMMAND_REF, tp.OFFSET_CMD, tp.SEGMENT_TARGETS)
OPEN_LOOP_NOTE = ("open loop: the recorded poses and joint states are replayed unchanged; replayed commands "
                  "never act on the needle, so a changed config shows what the controllers would have "
                  "commanded on the same measurements, not how the needle would have moved")


# ------------------------------------------------------------------ the replay
@dataclass
class ReplayResult:
    """Recorded and replayed series ({topic: {stamp ns: values}}), their comparison and the files."""

    config: RunConfig
    pairing: str
    recorded: dict[str, dict[int, tuple[float, ...]]]
    replayed: dict[str, dict[int, tuple[float, ...]]]
    summary: dict
    files: list[Path] = field(default_factory=list)


def _values(topic: str, msg) -> tuple[float, ...]:
    """The compared values of a message, in the topic's SI units (as published)."""
    if topic == tp.COMMAND_REF.name:
        return tuple(msgs.read_command(msg))  # (v_y, v_z) rad/s
    if topic == tp.OFFSET_CMD.name:
        return (msg.vector.y, msg.vector.z)  # delta_pr, dimensionless
    return tuple(float(v) for v in msg.position)  # segment targets, m


def events(bag, pairing: str) -> list[tuple[str, int, object]]:
    """(key, stamp ns, message) of the inputs in delivery order: lockstep (stamp pairing) by stamp
    (poses before joint states of the same step; file order otherwise); wall clock by log
    (reception) time. /pbn/halt is placed by its log time after the inputs of that time."""
    ev = []
    for key, topic, prio in (("pose", tp.TIP_POSE, 0), ("joints", tp.JOINT_STATES, 1)):
        for i, (log_ns, msg) in enumerate(decoded(bag, topic.name)):
            ns = msgs.stamp_to_ns(msg.header.stamp)
            ev.append(((ns if pairing == "stamp" else log_ns), prio, log_ns, i, key, ns, msg))
    for i, (log_ns, msg) in enumerate(decoded(bag, tp.HALT.name)):
        ev.append((log_ns, 2, log_ns, i, "halt", log_ns, msg))
    ev.sort(key=lambda e: e[:4])
    return [(e[4], e[5], e[6]) for e in ev]


LIVE_SECTIONS = {"hlc": "hlc", "llc": "llc", "allocator": "allocator"}  # section -> role whose node takes its live changes


def live_changes(bag) -> list[dict]:
    """The live parameter changes the bag's graph's nodes took, in step order: the records
    {"section", "ns", "values"} of their /rosout lines (pbn_interfaces_py.live.applied_line).
    /rosout is global under a namespace: only the lines of this graph's own node are taken."""
    prefix = logger_prefix(getattr(bag, "namespace", ""))
    recs = []
    for _, msg in decoded(bag, tp.ROSOUT.name):
        rec = parse_applied(msg.msg)
        if rec is not None and rec["section"] in LIVE_SECTIONS \
                and msg.name == prefix + tp.NODE_NAMES[LIVE_SECTIONS[rec["section"]]]:
            recs.append(rec)
    return sorted(recs, key=lambda r: r["ns"])


def parameter_changes(bag) -> int:
    """How many config parameters of the live sections /parameter_events shows changed on this
    graph's nodes (accepted sets; the declarations at start are new_parameters, not changes)."""
    ns = getattr(bag, "namespace", "")
    nodes = {f"{ns}/{tp.NODE_NAMES[role]}" for role in LIVE_SECTIONS.values()}
    return sum(1 for _, ev in decoded(bag, tp.PARAMETER_EVENTS.name) if ev.node in nodes
               for p in ev.changed_parameters if p.name.split(".", 1)[0] in LIVE_SECTIONS)


class LiveReplay:
    """Hands each recorded live change to its stepper before the first input of the step it took
    effect at (the stepper takes it at that step, as the node did)."""

    def __init__(self, chain: StepChain, cfg: RunConfig, changes: list[dict]):
        self.steppers = {"hlc": chain.hlc, "llc": chain.llc, "allocator": chain.alloc}
        self.current = {s: getattr(cfg, s) for s in LIVE_SECTIONS}
        self.todo = list(changes)
        self.applied: list[dict] = []

    def before(self, ns: int) -> None:
        while self.todo and self.todo[0]["ns"] <= ns:
            rec = self.todo.pop(0)
            s = rec["section"]
            self.current[s] = build(type(self.current[s]), {**to_dict(self.current[s]), **rec["values"]}, s)
            self.steppers[s].set_config(self.current[s])
            self.applied.append(rec)


def recompute(bag, cfg: RunConfig, pairing: str, changes: list[dict] | None = None
              ) -> tuple[dict[str, dict[int, tuple]], dict]:
    """Run the nodes' steppers (`StepChain`) on the bag's inputs; ({topic: {stamp: values}}, counters).

    Messages become plain values with the nodes' own conversions (pbn_ros.msgs), so the cores
    see the same doubles the nodes saw. `changes` (live_changes) are applied at their steps."""
    chain = StepChain(cfg, build_path(cfg), pairing)
    live = LiveReplay(chain, cfg, changes or [])
    out: dict[str, dict[int, tuple]] = {t.name: {} for t in COMPARED}
    for key, ns, msg in events(bag, pairing):
        if key == "halt":
            chain.on_halt(msg.data)
            continue
        live.before(ns)
        if key == "pose":
            produced = chain.on_pose(ns, *msgs.read_pose_quaternion(msg))
        else:
            produced = chain.on_joints(ns, msgs.joint_positions_or_nan(msg))
        for c in produced.commands:
            out[tp.COMMAND_REF.name].setdefault(c.ns, (c.vy, c.vz))
        for o in produced.offsets:
            out[tp.OFFSET_CMD.name].setdefault(o.ns, (o.dy, o.dz))
        for n, S in produced.targets:
            out[tp.SEGMENT_TARGETS.name].setdefault(n, tuple(v / MM_PER_M for v in S))
    hlc, llc, alloc = chain.hlc, chain.llc, chain.alloc
    counters = {"hlc_steps": hlc.steps, "hlc_held": hlc.held, "hlc_rejected": hlc.gate.rejected_total,
                "llc_steps": llc.steps, "llc_held": llc.held, "llc_limited": llc.limited_steps,
                "allocator_steps": alloc.steps, "allocator_blocked": alloc.blocked,
                "allocator_limited": alloc.limited_steps, "live_changes_applied": len(live.applied)}
    return out, counters


def recorded_series(bag) -> tuple[dict[str, dict[int, tuple]], dict[str, int]]:
    """{topic: {stamp: values}} of the recorded outputs (first message per stamp) and, per topic,
    how many re-published copies differ from the first (should be 0)."""
    rec: dict[str, dict[int, tuple]] = {}
    inconsistent: dict[str, int] = {}
    for t in COMPARED:
        series: dict[int, tuple] = {}
        bad = 0
        for _, msg in decoded(bag, t.name):
            ns, v = msgs.stamp_to_ns(msg.header.stamp), _values(t.name, msg)
            if ns in series:
                bad += series[ns] != v
            else:
                series[ns] = v
        rec[t.name], inconsistent[t.name] = series, bad
    return rec, inconsistent


def compare(recorded: dict, replayed: dict) -> dict:
    """Per topic: steps compared (common stamps), stamps only in one, max abs/rel difference and
    how many steps are bit-for-bit equal."""
    out = {}
    for t in COMPARED:
        r, p = recorded[t.name], replayed[t.name]
        common = sorted(set(r) & set(p))
        a = np.array([r[s] for s in common], dtype=float).reshape(len(common), -1)
        b = np.array([p[s] for s in common], dtype=float).reshape(len(common), -1)
        diff = np.abs(a - b)
        scale = np.maximum(np.abs(a), np.abs(b))
        rel = np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), 0.0)
        out[t.name] = {
            "steps_compared": len(common),
            "recorded_steps": len(r), "replayed_steps": len(p),
            "only_recorded": len(set(r) - set(p)), "only_replayed": len(set(p) - set(r)),
            "max_abs_diff": float(diff.max()) if diff.size else 0.0,
            "max_rel_diff": float(rel.max()) if rel.size else 0.0,
            "identical_steps": int(sum(r[s] == p[s] for s in common)),
        }
    return out


def bag_pairing(bag) -> str:
    """The joints pairing the graph used: stamp (lockstep, --clock sim) or latest (--clock wall)."""
    mode = bag.metadata.get("pbn", {}).get("clock_mode", "")
    if mode in ("sim", "wall"):
        return "stamp" if mode == "sim" else "latest"
    from .report import WALL_STAMP_NS

    poses = decoded(bag, tp.TIP_POSE.name)
    return "latest" if poses and msgs.stamp_to_ns(poses[0][1].header.stamp) >= WALL_STAMP_NS else "stamp"


def replay_bag(bag_path: Path, cfg: RunConfig | None = None, llc_mode: str | None = None) -> ReplayResult:
    """Replay a bag (no files written). cfg: None = the bag's recorded config; llc_mode overrides llc.mode."""
    from pbn_record.reader import open_bag

    from .report import bag_config

    bag = open_bag(bag_path)
    counts = bag.scan.counts()
    absent = [t.name for t in INPUTS + COMPARED if counts.get(t.name, 0) == 0]
    if absent:
        raise PbnError(f"{bag_path}: pbn replay needs the topics {', '.join(absent)}, which the bag lacks "
                       f"(inputs {', '.join(t.name for t in INPUTS)}; compared {', '.join(t.name for t in COMPARED)}; "
                       f"the bag has: {', '.join(sorted(t for t, n in counts.items() if n)) or 'no messages'})")
    notes: list[str] = []
    source = "--config"
    if cfg is None:
        cfg, _, _, from_bag = bag_config(bag, notes)
        source = "bag" if from_bag else "default"
    if llc_mode is not None:
        cfg = cfg.with_overrides(llc_mode=llc_mode)
    if cfg.llc.mode == "ideal":
        from pbn_interfaces_py.errors import ConfigError

        raise ConfigError("llc.mode", "ideal", "adaptive or pd for a replay (ideal has no LLC or allocator)")
    pairing = bag_pairing(bag)
    if pairing == "latest":
        notes.append("wall-clock bag (joints_pairing latest): joint states are paired in the bag's reception "
                     "order, which may differ from the live arrival order; agreement is not guaranteed exact")
    changes = live_changes(bag)
    accepted = parameter_changes(bag)
    if source == "--config" and (changes or accepted):
        notes.append(f"the bag has {len(changes) or accepted} live parameter change(s); with --config the replay "
                     "runs the given parameters throughout and does not apply them")
        changes = []
    elif accepted and not changes:
        notes.append(f"/parameter_events shows {accepted} live parameter change(s) but the bag has no /rosout "
                     "record of the step they took effect at: replayed with the initial parameters")
    elif changes:
        notes.append(f"replayed {len(changes)} live parameter change(s) at the step each took effect at")
    replayed, counters = recompute(bag, cfg, pairing, changes)
    recorded, inconsistent = recorded_series(bag)
    per_topic = compare(recorded, replayed)
    summary = {
        "bag": str(bag_path), "config": cfg.name, "config_source": source, "llc_mode": cfg.llc.mode,
        "joints_pairing": pairing, "control_period_s": cfg.sim.control_period,
        "open_loop": True, "note": OPEN_LOOP_NOTE,
        "steps_compared": min(v["steps_compared"] for v in per_topic.values()),
        "topics": per_topic, "recorded_inconsistent_resends": inconsistent,
        "counters": counters, "notes": notes, "live_changes": changes,
    }
    return ReplayResult(cfg, pairing, recorded, replayed, summary)


# ------------------------------------------------------------------ output
def write_commands_figure(res: ReplayResult, dest: Path) -> Path:
    """recorded (solid) vs replayed (dashed) v_y/v_z refs, offset commands and segment targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def arr(series: dict) -> tuple[np.ndarray, np.ndarray]:
        st = sorted(series)
        return np.array(st, dtype=float) * 1e-9, np.array([series[s] for s in st], dtype=float).reshape(len(st), -1)

    panels = [(tp.COMMAND_REF.name, ("v_y,ref", "v_z,ref"), 1.0, "rad/s"),
              (tp.OFFSET_CMD.name, ("delta_pr,y", "delta_pr,z"), 1.0, "-"),
              (tp.SEGMENT_TARGETS.name, tuple(f"S{i}" for i in range(1, 5)), MM_PER_M, "mm")]
    fig, axs = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    rows = [(panels[0], (0,)), (panels[0], (1,)), (panels[1], (0, 1)), (panels[2], (0, 1, 2, 3))]
    for ax, ((topic, names, scale, unit), cols) in zip(axs, rows):
        tr, vr = arr(res.recorded[topic])
        tq, vq = arr(res.replayed[topic])
        for j, c in enumerate(cols):
            color = f"C{j}"
            if len(tr):
                ax.plot(tr, vr[:, c] * scale, color=color, lw=1.4, label=f"{names[c]} recorded")
            if len(tq):
                ax.plot(tq, vq[:, c] * scale, color=color, lw=1.0, ls="--", label=f"{names[c]} replayed")
        d = res.summary["topics"][topic]
        ax.set_title(f"{topic}  (max |diff| {d['max_abs_diff']:.3g}, {d['steps_compared']} steps)", fontsize=9)
        ax.set_ylabel(unit)
        ax.legend(fontsize=7, ncol=4, loc="best")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(f"pbn replay ({res.summary['config']}, LLC {res.summary['llc_mode']}): recorded vs replayed "
                 "commands\nOPEN LOOP: recorded poses, the replayed commands did not act on the needle", fontsize=10)
    fig.tight_layout()
    fig.savefig(dest, dpi=110)
    plt.close(fig)
    return dest


def format_summary(s: dict) -> str:
    lines = [(f"[pbn] replay of {s['bag']}: config {s['config']} ({s['config_source']}), LLC {s['llc_mode']}, "
              f"pairing {s['joints_pairing']}, {s['steps_compared']} steps compared"),
             f"{'topic':<28} {'steps':>6} {'identical':>9} {'max |diff|':>12} {'max rel':>10}"]
    for t, d in s["topics"].items():
        extra = ""
        if d["only_recorded"] or d["only_replayed"]:
            extra = f"  (only recorded {d['only_recorded']}, only replayed {d['only_replayed']})"
        lines.append(f"{t:<28} {d['steps_compared']:>6} {d['identical_steps']:>9} {d['max_abs_diff']:>12.3g} "
                     f"{d['max_rel_diff']:>10.3g}{extra}")
    lines.append(f"[pbn] NOTE {s['note']}")
    lines += [f"[pbn] note: {n}" for n in s["notes"]]
    return "\n".join(lines)


def replay(bag_path: Path, out: Path, cfg: RunConfig | None = None, llc_mode: str | None = None,
           html: bool = True) -> ReplayResult:
    """`pbn replay`: the recorded run's report (metrics.json, figures, report.html, as `pbn report`)
    plus replay.json and replay_commands.png (recorded vs replayed commands) in `out`."""
    from .report import report

    res = replay_bag(bag_path, cfg, llc_mode)
    out.mkdir(parents=True, exist_ok=True)
    rep = report([Path(bag_path)], out, html=html)
    fig = write_commands_figure(res, out / "replay_commands.png")
    rj = out / "replay.json"
    rj.write_text(json.dumps(res.summary, indent=2) + "\n")
    res.files = [rj, fig, *rep.figures] + ([rep.html] if rep.html else [])
    print(format_summary(res.summary))
    print(f"[pbn] wrote {rj} and {fig}")
    return res


__all__ = ["ReplayResult", "compare", "recompute", "replay", "replay_bag"]
