"""The platform's own timing floor: how late a bare periodic Python loop wakes up.

A loop sleeps to 5 ms deadlines (200 Hz, the bench_graph wall-clock rate) and records how late
each wake-up is, on the normal scheduler and under SCHED_FIFO (when this user may). No ROS, no
DDS, nothing else: if this loop misses deadlines, no node graph on this machine can promise
"no missed period". Compare its max with bench_graph's late periods.

    .venv/bin/python benchmarks/bench_wakeup.py [--periods 4000] [--rt 20]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def loop(priority: int, n: int, period: float) -> None:
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    t0 = time.monotonic() + 0.01
    late = []
    for k in range(n):
        target = t0 + k * period
        d = target - time.monotonic()
        if d > 0:
            time.sleep(d)
        late.append(time.monotonic() - target)
    late.sort()

    def ms(q: float) -> float:
        return 1e3 * late[int(q * (len(late) - 1))]

    tag = f"SCHED_FIFO {priority}" if priority else "normal scheduler"
    print(f"{tag:18s} wake-up lateness p50 {ms(0.5):6.3f}  p99 {ms(0.99):6.3f}  max {1e3 * late[-1]:7.3f} ms;"
          f"  over 1 ms: {sum(v > 1e-3 for v in late):4d}  over 3 ms: {sum(v > 3e-3 for v in late):4d}  of {n}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=4000)
    ap.add_argument("--rt", type=int, default=20)
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child is not None:
        return loop(a.child, a.periods, 0.005)
    for prio in (0, a.rt):
        p = subprocess.run([sys.executable, __file__, "--child", str(prio), "--periods", str(a.periods)],
                           capture_output=True, text=True, check=False)
        print(p.stdout.strip() or f"SCHED_FIFO {prio}: not permitted ({p.stderr.strip().splitlines()[-1]})")
    print(f"(kernel {os.uname().release}, {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
