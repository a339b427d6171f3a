"""Issue 17's fault table, measured: rerun the fault tests, collect what they measured, write docs/fault_table.md.

The tests (tests/pbn/test_fault_table.py, test_stamps_graph.py, test_two_pc.py) assert the bounds
and, with $PBN_FAULT_FIGURES set, append what they measured (tests/fault_figures.py). This script
runs them `--repeat` times and renders the worst figure of each row, so the table in docs/ is
always what the code gives on this machine.

    .venv/bin/python benchmarks/fault_table.py [--repeat 3] [--docs] [--no-two-pc]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ["tests/pbn/test_fault_table.py", "tests/pbn/test_stamps_graph.py"]
TWO_PC = ["tests/pbn/test_two_pc.py::test_link_cut_with_the_simulated_driver_halts_the_rig",
          "tests/pbn/test_two_pc.py::test_rig_rehearsal_serial_driver_igtl_tracker_across_two_pcs"]

# row -> (fault, what pbn does, expected); in the order of the table
ROWS = {
    "SIGSTOP hlc": ("SIGSTOP of the hlc (wall clock)", "the actuator's targets deadline halts; pbn run names the hung node", "halt <= 0.5 s, <= 0.5 mm"),
    "SIGSTOP llc": ("SIGSTOP of the llc", "the same", "halt <= 0.5 s, <= 0.5 mm"),
    "SIGSTOP allocator": ("SIGSTOP of the allocator", "the same", "halt <= 0.5 s, <= 0.5 mm"),
    "pbn run SIGKILL": ("kill -9 of `pbn run`", "every node gets SIGTERM (PR_SET_PDEATHSIG); the actuator also watches pbn run's signed heartbeat", "the rig stops; no orphans"),
    "pbn run SIGHUP": ("SIGHUP of `pbn run`", "the ordered stop, as Ctrl-C", "the rig stops; no orphans"),
    "stray false on /pbn/halt": ("`/pbn/halt = false` from an outsider 1 s after a tracker-loss halt", "ignored and counted (`ignored_clears`): only the supervisor's signed resume clears a halt", "stays halted, reported"),
    "pose stamped +1000 s": ("one `/pbn/tip_pose` stamped +1000 s", "rejected and counted (`rejected_stamp_future`); the stamp references never move on a rejected sample", "rejected; commands go on"),
    "forged llc heartbeat": ("a forged `/diagnostics` status `llc` at 2 Hz", "not signed with the run's key: ignored and counted (`forged_statuses`)", "cannot hide a hang"),
    "spoofed llc heartbeat + SIGSTOP llc": ("... then SIGSTOP of the llc", "the targets deadline halts; pbn run names the llc", "halt <= 0.5 s, <= 0.5 mm"),
    "pose flood": ("a flood on `/pbn/tip_pose` (one publisher, as fast as Python goes)", "keep-last inputs: the chain stays live; under half its periods answered in 0.5 s (`safety.max_late_fraction`) or none for 0.2 s halts", "every 0.5 s of insertion has > half its states answered"),
    "pose flood, halted": ("... when the chain falls behind under the flood", "the late-fraction rule or the targets deadline halts", "<= 0.5 mm after the state the last targets answered"),
    "loop cannot keep its period": ("the controllers at 1 kHz (a period no Python graph keeps here)", "late periods WARNed; `safety.max_late_periods` in a row (20 in the test, 50 by default), or more than half of them, halt", "a halt, said why; <= 0.5 mm"),
    "link cut, simulated rig": ("the link between controller PC and rig PC cut (network namespaces)", "the driver's command timeout halts the rig by itself", "halt <= 0.5 s, <= 0.5 mm"),
    "link cut, serial rig": ("the same, serial driver on the fake rig, OpenIGTLink tracker", "the same", "halt <= 0.5 s, <= 0.5 mm"),
    "rehearsal convergence": ("(the rig rehearsal before the cut: Aurora-like noise, controllers on the other PC)", "the insertion converges", "<= 0.3 mm"),
}
WORST = {"final_mm": max, "halt_s": max, "travel_mm": max, "orphans": max, "targets_hz": min, "rejected": max, "forged": min,
         "commands_after": min, "halted": max}


def run_tests(repeat: int, two_pc: bool) -> list[dict]:
    out = Path(tempfile.mkdtemp(prefix="pbn-faults-")) / "figures.jsonl"
    env = dict(os.environ, PBN_FAULT_FIGURES=str(out))
    for i in range(repeat):
        t0 = time.monotonic()
        code = subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "graph",
                                *TESTS, *(TWO_PC if two_pc else [])], cwd=ROOT, env=env)
        print(f"[faults] round {i + 1}/{repeat}: pytest exit {code} in {time.monotonic() - t0:.0f} s", flush=True)
    return [json.loads(line) for line in out.read_text().splitlines()] if out.exists() else []


def worst(figures: list[dict]) -> dict[str, dict]:
    rows: dict[str, dict] = {}
    for f in figures:
        row = rows.setdefault(f["row"], {"runs": 0})
        row["runs"] += 1
        for k, v in f.items():
            if k in WORST:
                row[k] = WORST[k](row[k], v) if k in row else v
    return rows


def measured(r: dict) -> str:
    parts = []
    if "halt_s" in r:
        parts.append(f"halt {r['halt_s'] * 1e3:.0f} ms")
    if "travel_mm" in r:
        parts.append(f"{r['travel_mm']:.2f} mm after the fault")
    if "final_mm" in r:
        parts.append(f"converged to {r['final_mm']:.3f} mm (RMS, last 1 s before the cut)")
    if "orphans" in r:
        parts.append(f"{r['orphans']} orphans")
    if "targets_hz" in r:
        parts.append(f"targets at {r['targets_hz']:.0f} Hz" + (", then a halt" if r.get("halted") else ", no halt"))
    if "rejected" in r:
        parts.append(f"{r['rejected']} rejected, {r['commands_after']} commands after it" + (", a halt" if r.get("halted") else ", no halt"))
    if "forged" in r:
        parts.append(f">= {r['forged']} forged statuses ignored")
    return "; ".join(parts) + f" (worst of {r['runs']})"


def render(rows: dict[str, dict], repeat: int) -> str:
    lines = ["# Fault table (measured)", "",
             "Generated by `benchmarks/fault_table.py --docs` from the fault tests' own measurements "
             f"({repeat} round{'s' if repeat != 1 else ''}, the worst figure of each row; wall-clock Case 1 runs on this machine, "
             "read from each run's bag or, across machines, from what the rig side did). "
             "Do not edit by hand.", "",
             "| fault | what pbn does | measured | expected |", "|---|---|---|---|"]
    for key, (fault, does, expected) in ROWS.items():
        m = measured(rows[key]) if key in rows else "not measured in this run"
        lines.append(f"| {fault} | {does} | {m} | {expected} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--docs", action="store_true", help="write docs/fault_table.md")
    ap.add_argument("--no-two-pc", action="store_true", help="leave out the network-namespace tests (need root)")
    a = ap.parse_args()
    text = render(worst(run_tests(a.repeat, not a.no_two_pc)), a.repeat)
    print(text)
    if a.docs:
        (ROOT / "docs" / "fault_table.md").write_text(text)
        print("[faults] wrote docs/fault_table.md")


if __name__ == "__main__":
    main()
