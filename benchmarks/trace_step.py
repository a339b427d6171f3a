"""Where one control step spends its wall time: a timeline of the critical path.

Runs Case 1 through the graph with $PBN_TRACE_DIR set (every pbn publish and subscription
callback is timed with CLOCK_MONOTONIC, comparable across processes), then, for each control
step, follows the chain and prints the median (and p90/p99) duration of every segment:
callbacks (work inside a node) and the gaps between one node's publish and the next node's
callback (transport, wake-up and waiting for a core).

Lockstep (default): from the sim's targets callback around the ring back to the next one.
`--clock wall`: from the sim's state publish (its timer tick) to the targets' callback in the
sim, the round trip the sim measures. The chain includes the estimator when it is enabled.

    .venv/bin/python benchmarks/trace_step.py [--duration 5] [--clock sim|wall] [--rate 100]
        [--compose sim+tracker estimator+hlc+llc+allocator ...]
"""

from __future__ import annotations

import argparse
import bisect
import collections
import dataclasses
import json
import os
import statistics
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the chain: (node, topic of the callback that starts its part, topic it publishes for the next)
CHAIN = (
    ("needle_sim", "/pbn/segment_targets", "/pbn/tip_pose_true"),
    ("em_tracker", "/pbn/tip_pose_true", "/pbn/tip_pose"),
    ("estimator", "/pbn/tip_pose", "/pbn/tip_state"),
    ("hlc", "/pbn/tip_state", "/pbn/command_ref"),
    ("llc", "/pbn/command_ref", "/pbn/projected_offset_cmd"),
    ("allocator", "/pbn/projected_offset_cmd", "/pbn/segment_targets"),
)
# without the estimator the HLC reads the tracker's poses
CHAIN_NO_ESTIMATOR = CHAIN[:2] + (("hlc", "/pbn/tip_pose", "/pbn/command_ref"),) + CHAIN[4:]


def _chain(by) -> tuple:
    return CHAIN if by.get(("sub", "estimator", "/pbn/tip_pose")) else CHAIN_NO_ESTIMATOR


def _first_after(spans: list, t: int):
    """The first (start, end) of sorted spans starting at or after t."""
    i = bisect.bisect_left(spans, (t, -1))
    return spans[i] if i < len(spans) else None


def wall_segments(rows: list) -> dict[str, list[float]]:
    """Real time: durations (us) of each segment from the sim's state publish (its tick) through
    the chain to the sim's callback for the answering targets, and the total (the round trip)."""
    by = _spans(rows)
    chain = _chain(by)
    out: dict[str, list[float]] = collections.defaultdict(list)
    for p0, p1 in by[("pub", "needle_sim", "/pbn/tip_pose_true")]:
        t, prev_end, marks = p0, p1, []
        out["needle_sim: publish /pbn/tip_pose_true"].append((p1 - p0) / 1e3)
        for i, (node, tin, tout) in enumerate(chain[1:] + (("needle_sim", "/pbn/segment_targets", None),)):
            cb = _first_after(by[("sub", node, tin)], t)
            if cb is None:
                break
            src = chain[i][0]
            marks.append((f"{src} -> {node} (publish end -> callback)", (cb[0] - prev_end) / 1e3))
            if tout is None:
                marks.append(("round trip (sim publish start -> sim targets callback)", (cb[0] - p0) / 1e3))
                break
            pub = next(((a, b) for a, b in by[("pub", node, tout)] if cb[0] <= a <= cb[1]), None)
            if pub is None:
                break
            marks += [(f"{node}: callback start -> publish {tout}", (pub[0] - cb[0]) / 1e3),
                      (f"{node}: publish {tout}", (pub[1] - pub[0]) / 1e3),
                      (f"{node}: rest of the callback after the publish", (cb[1] - pub[1]) / 1e3)]
            t, prev_end = pub[0], pub[1]
        if marks and marks[-1][0].startswith("round trip"):
            for k, v in marks:
                out[k].append(v)
    return out


def _spans(rows: list) -> dict:
    by = collections.defaultdict(list)
    for kind, node, topic, t0, t1 in rows:
        by[(kind, node, topic)].append((t0, t1))
    for v in by.values():
        v.sort()
    return by


def segments(rows: list) -> dict[str, list[float]]:
    """Durations (us) of each segment of each step, matched in time order."""
    by = _spans(rows)
    chain = _chain(by)
    out: dict[str, list[float]] = collections.defaultdict(list)
    # anchor: each publish of the allocator's targets; walk the chain forward from the sim's callback
    sim_cb = by[("sub", "needle_sim", "/pbn/segment_targets")]
    for s0, s1 in sim_cb:
        t = s0
        prev_pub_end = None
        ok = True
        for i, (node, tin, tout) in enumerate(chain):
            cbs = by[("sub", node, tin)]
            cb = next(((a, b) for a, b in cbs if a >= t), None) if i else (s0, s1)
            if cb is None:
                ok = False
                break
            if prev_pub_end is not None:
                out[f"{chain[i - 1][0]} -> {node}"].append((cb[0] - prev_pub_end) / 1e3)
            pub = next(((a, b) for a, b in by[("pub", node, tout)] if cb[0] <= a <= cb[1]), None)
            if pub is None:
                ok = False
                break
            out[f"{node}: callback to publish start"].append((pub[0] - cb[0]) / 1e3)
            out[f"{node}: publish {tout}"].append((pub[1] - pub[0]) / 1e3)
            out[f"{node}: after publish, in callback"].append((cb[1] - pub[1]) / 1e3)
            prev_pub_end, t = pub[1], pub[1]
        if not ok:
            continue
        nxt = next((a for a, _ in sim_cb if a > prev_pub_end), None)
        if nxt is not None:
            out["allocator -> needle_sim"].append((nxt - prev_pub_end) / 1e3)
            out["step total (sim callback to next sim callback)"].append((nxt - s0) / 1e3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--clock", choices=("sim", "wall"), default="sim")
    ap.add_argument("--rate", type=float, default=None, help="sim.tracker_rate [Hz] (default: the config's)")
    ap.add_argument("--compose", nargs="*", default=[])
    args = ap.parse_args()
    from pbn.config import load_config
    from pbn.run import run_graph

    cfg = load_config(ROOT / "config/case1.yaml")
    sim = dataclasses.replace(cfg.sim, duration=args.duration,
                              **({"tracker_rate": args.rate} if args.rate else {}))
    cfg = dataclasses.replace(cfg, sim=sim, graph=dataclasses.replace(cfg.graph, compose=tuple(args.compose)))
    with tempfile.TemporaryDirectory() as d:
        os.environ["PBN_TRACE_DIR"] = d
        run_graph(cfg, out=Path(d) / "out", quiet=True, figures=False, clock=args.clock)
        rows = [r for f in Path(d).glob("*.json") for r in json.loads(f.read_text())]
    seg = segments(rows) if args.clock == "sim" else wall_segments(rows)
    print(f"{'segment (over control steps)':66s} {'p50 us':>8s} {'p90 us':>8s} {'p99 us':>8s}")
    for k, v in seg.items():
        v = sorted(v)
        print(f"{k:66s} {statistics.median(v):8.0f} {v[int(0.9 * (len(v) - 1))]:8.0f} {v[int(0.99 * (len(v) - 1))]:8.0f}")


if __name__ == "__main__":
    main()
