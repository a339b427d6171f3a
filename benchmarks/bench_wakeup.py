"""The platform's own timing floor: how late a bare periodic Python loop wakes up.

A loop sleeps to 5 ms deadlines (200 Hz, the bench_graph wall-clock rate) and records how late
each wake-up is, on the normal scheduler and under SCHED_FIFO (when this user may). No ROS, no
DDS, nothing else: if this loop misses deadlines, no node graph on this machine can promise
"no missed period". Compare its max with bench_graph's late periods.

A second child never sleeps: it spins under SCHED_FIFO for `--spin` seconds and records every gap
between two consecutive clock reads longer than 0.5 ms. Nothing on the normal scheduler can take
the CPU from it, so such gaps are time the guest kernel or the hypervisor took (interrupts, vCPU
preemption), which no user-space scheduling can avoid. Gaps of about 50 ms are the kernel's RT
throttling (sched_rt_runtime_us < sched_rt_period_us) and are counted apart.

    .venv/bin/python benchmarks/bench_wakeup.py [--periods 4000] [--rt 20] [--spin 4]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path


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


def spin(priority: int, seconds: float) -> None:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    gaps = []
    last = time.monotonic()
    end = last + seconds
    while last < end:
        now = time.monotonic()
        if now - last > 5e-4:
            gaps.append(now - last)
        last = now
    throttled = [g for g in gaps if g > 0.03]
    taken = sorted(g for g in gaps if g <= 0.03)
    worst = f"{1e3 * taken[-1]:.3f}" if taken else "0"
    print(f"SCHED_FIFO {priority} spin, {seconds:g} s: CPU taken away {len(taken)} times for > 0.5 ms "
          f"(over 3 ms: {sum(g > 3e-3 for g in taken)}, max {worst} ms); RT throttling: {len(throttled)} "
          f"gaps of ~{1e3 * max(throttled, default=0):.0f} ms "
          f"(sched_rt_runtime_us {Path('/proc/sys/kernel/sched_rt_runtime_us').read_text().strip()})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=4000)
    ap.add_argument("--rt", type=int, default=20)
    ap.add_argument("--spin", type=float, default=4.0, help="seconds of the SCHED_FIFO spin (0: none)")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--spin-child", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child is not None:
        return loop(a.child, a.periods, 0.005)
    if a.spin_child is not None:
        return spin(a.spin_child, a.spin)
    def child(tag: str, *args: str) -> None:  # each measurement in a fresh process, its policy its own
        p = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, check=False)
        print(p.stdout.strip() or f"{tag}: not permitted ({p.stderr.strip().splitlines()[-1]})")

    for prio in (0, a.rt):
        child(f"SCHED_FIFO {prio}", "--child", str(prio), "--periods", str(a.periods))
    if a.spin > 0:
        child("SCHED_FIFO spin", "--spin-child", str(a.rt), "--spin", str(a.spin))
    print(f"(kernel {os.uname().release}, {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
