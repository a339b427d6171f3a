"""Where one lockstep control step spends its wall time: a timeline of the critical path.

Runs Case 1 through the graph with $PBN_TRACE_DIR set (every pbn publish and subscription
callback is timed with CLOCK_MONOTONIC, comparable across processes), then, for each control
step, follows the chain the sim waits for and prints the median duration of every segment:
callbacks (work inside a node) and the gaps between one node's publish and the next node's
callback (transport, wake-up and waiting for a core).

    .venv/bin/python benchmarks/trace_step.py [--duration 5] [--compose hlc+llc+allocator ...]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import statistics
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the lockstep chain: (node, topic of the callback that starts its part, topic it publishes for the next)
CHAIN = (
    ("needle_sim", "/pbn/segment_targets", "/pbn/tip_pose_true"),
    ("em_tracker", "/pbn/tip_pose_true", "/pbn/tip_pose"),
    ("hlc", "/pbn/tip_pose", "/pbn/command_ref"),
    ("llc", "/pbn/command_ref", "/pbn/projected_offset_cmd"),
    ("allocator", "/pbn/projected_offset_cmd", "/pbn/segment_targets"),
)


def segments(rows: list) -> dict[str, list[float]]:
    """Durations (us) of each segment of each step, matched in time order."""
    by = collections.defaultdict(list)
    for kind, node, topic, t0, t1 in rows:
        by[(kind, node, topic)].append((t0, t1))
    for v in by.values():
        v.sort()
    out: dict[str, list[float]] = collections.defaultdict(list)
    # anchor: each publish of the allocator's targets; walk the chain forward from the sim's callback
    sim_cb = by[("sub", "needle_sim", "/pbn/segment_targets")]
    for s0, s1 in sim_cb:
        t = s0
        prev_pub_end = None
        ok = True
        for i, (node, tin, tout) in enumerate(CHAIN):
            cbs = by[("sub", node, tin)]
            cb = next(((a, b) for a, b in cbs if a >= t), None) if i else (s0, s1)
            if cb is None:
                ok = False
                break
            if prev_pub_end is not None:
                out[f"{CHAIN[i - 1][0]} -> {node}"].append((cb[0] - prev_pub_end) / 1e3)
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
    ap.add_argument("--compose", nargs="*", default=[])
    args = ap.parse_args()
    from pbn.config import load_config
    from pbn.run import run_graph

    cfg = load_config(ROOT / "config/case1.yaml")
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=args.duration),
                              graph=dataclasses.replace(cfg.graph, compose=tuple(args.compose)))
    with tempfile.TemporaryDirectory() as d:
        os.environ["PBN_TRACE_DIR"] = d
        run_graph(cfg, out=Path(d) / "out", quiet=True, figures=False)
        rows = [r for f in Path(d).glob("*.json") for r in json.loads(f.read_text())]
    seg = segments(rows)
    print(f"{'segment (median over steps)':58s} {'us':>8s} {'p90 us':>8s}")
    for k, v in seg.items():
        v = sorted(v)
        print(f"{k:58s} {statistics.median(v):8.0f} {v[int(0.9 * (len(v) - 1))]:8.0f}")


if __name__ == "__main__":
    main()
