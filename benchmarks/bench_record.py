"""Recording cost: the lockstep graph's wall time with and without `--record`, in the same run.

Runs config/case1.yaml through the real graph (`pbn run --clock sim`) `--reps` times each way,
alternating (plain, recorded, plain, recorded, ...) so that machine noise hits both alike, and
compares the median insertion wall time (goal: recording <= 5 % slower). Also prints the bag's
size, message rate and the recorder's write cost per message measured in-process
(BagWriter.write of raw CDR bytes, zstd chunks).

    .venv/bin/python benchmarks/bench_record.py [--duration 10] [--reps 3] [--out ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def writer_cost(n: int = 50_000) -> float:
    """µs per BagWriter.write of a PoseStamped (CDR bytes already serialised)."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message

    from pbn_record.writer import BagWriter

    data = serialize_message(PoseStamped())
    with tempfile.TemporaryDirectory() as d:
        w = BagWriter(Path(d) / "w.mcap")
        w.add_topic("/p", "geometry_msgs/msg/PoseStamped")
        t0 = time.perf_counter()
        for i in range(n):
            w.write("/p", data, i, i)
        w.close()
        return 1e6 * (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="insertion per run [s of sim time]")
    ap.add_argument("--reps", type=int, default=3, help="runs each way")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/bench_record.json"))
    args = ap.parse_args()

    from pbn.config import load_config
    from pbn.run import run_graph
    from pbn_record.reader import scan

    cfg = load_config(ROOT / "config/case1.yaml")
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=args.duration))
    plain, recorded, sizes, counts = [], [], [], []
    with tempfile.TemporaryDirectory() as d:
        for rep in range(args.reps):
            for rec in (False, True):
                bag = Path(d) / f"r{rep}.mcap" if rec else None
                m = run_graph(cfg, out=Path(d) / f"o{rep}{int(rec)}", quiet=True, figures=False,
                              record=bag).metrics
                (recorded if rec else plain).append(m["insertion_wall_time_s"])
                if rec:
                    sizes.append(bag.stat().st_size)
                    counts.append(len(scan(bag).messages))
                print(f"rep {rep}: {'recorded' if rec else 'plain   '} {m['insertion_wall_time_s']:.2f} s", flush=True)
    mp, mr = statistics.median(plain), statistics.median(recorded)
    res = {"duration_s": args.duration, "reps": args.reps, "plain_wall_s": plain, "recorded_wall_s": recorded,
           "slowdown": mr / mp - 1.0, "bag_bytes": statistics.median(sizes), "bag_messages": statistics.median(counts),
           "writer_us_per_message": writer_cost()}
    print(f"\n{'figure':52s} {'value':>10s}  goal")
    print("-" * 72)
    print(f"{'lockstep insertion wall, plain: median s':52s} {mp:10.2f}")
    print(f"{'lockstep insertion wall, recorded: median s':52s} {mr:10.2f}")
    print(f"{'recording slowdown':52s} {100 * res['slowdown']:9.1f}%  <= 5 %")
    print(f"{'messages recorded per second of wall time':52s} {res['bag_messages'] / mr:10.0f}")
    print(f"{'bag size per second of insertion: kB':52s} {res['bag_bytes'] / args.duration / 1e3:10.1f}")
    print(f"{'BagWriter.write (zstd chunks): us per message':52s} {res['writer_us_per_message']:10.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
