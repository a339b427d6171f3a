"""Command line: `pbn simulate --config config/case1.yaml [--llc pd|adaptive|ideal] [--dt S] [--out DIR]`.

Exit codes: 0 success, 2 invalid configuration or input (message names the key), 1 other errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pbn_interfaces_py.errors import ConfigError, PathError, PbnError

from . import __version__


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .config import load_config
    from .loop import run
    from .metrics import compute_metrics, format_table
    from .plots import write_figures
    from pbn_hlc import check_stability

    cfg = load_config(args.config).with_overrides(llc_mode=args.llc, dt=args.dt)
    h = cfg.hlc
    e0 = cfg.sim.initial_error
    rep = check_stability(h.c1, h.c2, h.d1, h.d2, h.epsilon, e0[:3], (e0[4], e0[5]))
    print(f"[pbn] {cfg.name}: LLC {cfg.llc.mode}, dt = {cfg.sim.dt:g} s, {cfg.sim.duration:g} s of insertion")
    print(f"[pbn] {rep.text()}")
    bar = tqdm(total=round(cfg.sim.duration, 6), unit="s", desc="insertion", disable=args.quiet,
               mininterval=0.5 if sys.stderr.isatty() else 5.0,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s sim [{elapsed}<{remaining}] {postfix}")

    def progress(t: float, err: float) -> None:
        bar.set_postfix_str(f"|r| = {err:.3f} mm", refresh=False)
        bar.update(round(t, 3) - bar.n)

    result = run(cfg, progress=progress)
    bar.n = bar.total
    bar.close()
    metrics = compute_metrics(result)
    metrics["stability_eq6"] = {"c_max": rep.c_max, "v0": rep.v0, "certifies_start": rep.certifies_start}
    out = Path(args.out or f"runs/{cfg.name}-{cfg.llc.mode}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    figs = [] if args.no_figures else write_figures(result, out)
    print(format_table(metrics))
    print(f"[pbn] wrote {out / 'metrics.json'}" + (f" and {len(figs)} figures in {out}/" if figs else ""))
    return 0


def _run(args: argparse.Namespace) -> int:
    from .config import load_config
    from .run import run_graph

    cfg = load_config(args.config).with_overrides(llc_mode=args.llc)
    out = Path(args.out or f"runs/{cfg.name}-graph")
    run_graph(cfg, out=out, duration=args.duration, quiet=args.quiet, figures=not args.no_figures, clock=args.clock)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pbn", description="Adaptive path-following for a programmable bevel-tip needle")
    ap.add_argument("--version", action="version", version=f"pbn {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("simulate", help="run the closed loop in-process and write metrics + figures")
    sp.add_argument("--config", required=True, help="run configuration YAML (e.g. config/case1.yaml)")
    sp.add_argument("--llc", choices=("adaptive", "pd", "ideal"), help="override llc.mode")
    sp.add_argument("--dt", type=float, help="override sim.dt [s]")
    sp.add_argument("--out", help="output directory (default runs/<config>-<llc>)")
    sp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    rp = sub.add_parser("run", help="run the ROS 2 node graph (one process per node) and write metrics + figures")
    rp.add_argument("--config", required=True, help="run configuration YAML (e.g. config/case1.yaml)")
    rp.add_argument("--clock", choices=("sim", "wall"), default="sim", help="sim: deterministic lockstep (default); wall: real time, as on the rig")
    rp.add_argument("--duration", type=float, help="override sim.duration [s]")
    rp.add_argument("--llc", choices=("adaptive", "pd"), help="override llc.mode")
    rp.add_argument("--out", help="output directory (default runs/<config>-graph)")
    rp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "simulate":
            return _simulate(args)
        if args.cmd == "run":
            return _run(args)
    except (ConfigError, PathError) as exc:
        print(f"pbn: error: {exc}", file=sys.stderr)
        return 2
    except PbnError as exc:
        print(f"pbn: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pbn: interrupted", file=sys.stderr)
        return 0 if args.cmd == "run" else 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
