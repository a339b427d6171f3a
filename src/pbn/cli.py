"""Command line: `pbn simulate|run|record|resume|halt|status|bag|report|replay|sweep|tune ...` (`pbn --help`).

One function adds each subcommand's arguments and one runs it (the COMMANDS table).
Exit codes: 0 success, 2 invalid configuration or input (message names the key), 1 other errors.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pbn_interfaces_py.errors import ConfigError, PathError, PbnError

from . import __version__

CONFIG_HELP = "run configuration YAML (e.g. config/case1.yaml)"


# ------------------------------------------------------------------ simulate
def _add_simulate(sub) -> None:
    sp = sub.add_parser("simulate", help="run the closed loop in-process and write metrics + figures")
    sp.add_argument("--config", required=True, help=CONFIG_HELP)
    sp.add_argument("--llc", choices=("adaptive", "pd", "ideal"), help="override llc.mode")
    sp.add_argument("--dt", type=float, help="override sim.dt [s]")
    sp.add_argument("--out", help="output directory (default runs/<config>-<llc>)")
    sp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.add_argument("--engine", choices=("auto", "fast", "python"), default="auto",
                    help="auto (default): the compiled chain (pbn_fast) when it covers the config, else the "
                    "Python loop; fast: the compiled chain or an error saying what it does not cover; python: "
                    "always the Python loop (pbn.loop.run). Same results either way")


def _simulate(args: argparse.Namespace) -> int:
    from pbn_hlc import check_stability

    from .config import load_config
    from .engine import Redone, choose, describe
    from .loop import run
    from .metrics import compute_metrics
    from .outputs import check_dir, default_out, show, write_outputs
    from .progress import insertion_bar

    cfg = load_config(args.config).with_overrides(llc_mode=args.llc, dt=args.dt)
    out = check_dir(Path(args.out) if args.out else default_out(cfg.name, "", cfg.llc.mode))
    fast, why = choose(cfg, args.engine)
    h, e0 = cfg.hlc, cfg.sim.initial_error
    rep = check_stability(h.c1, h.c2, h.d1, h.d2, h.epsilon, e0[:3], (e0[4], e0[5]))
    print(f"[pbn] {cfg.name}: LLC {cfg.llc.mode}, dt = {cfg.sim.dt:g} s, {cfg.sim.duration:g} s of insertion")
    print(f"[pbn] {rep.text()}")
    print(f"[pbn] {describe(why)}")
    bar = insertion_bar(round(cfg.sim.duration, 6), args.quiet)

    def progress(t: float, err: float) -> None:
        bar.set_postfix_str(f"|r| = {err:.3f} mm", refresh=False)
        bar.update(round(t, 3) - bar.n)

    if fast is None:
        result = run(cfg, progress=progress)
    else:  # the whole run in one call (no progress in between); a run the kernel leaves early is redone in the loop
        try:
            with Redone() as redone:
                result = fast.run(cfg)
        except PbnError:
            raise  # what pbn.loop.run raises too (a path the needle cannot follow, ...)
        except Exception as exc:  # noqa: BLE001 - a fault of the compiled path: the Python loop is the reference
            if args.engine == "fast":
                raise PbnError(f"the compiled chain failed ({type(exc).__name__}: {exc}); --engine auto then "
                               "runs the Python loop") from exc
            print(f"[pbn] the compiled chain failed ({type(exc).__name__}: {exc}): running the Python loop")
            result = run(cfg, progress=progress)
        for note in redone.notes:
            print(f"[pbn] {note}")
    bar.n = bar.total
    bar.close()
    metrics = compute_metrics(result)
    metrics["stability_eq6"] = {"c_max": rep.c_max, "v0": rep.v0, "certifies_start": rep.certifies_start}
    show(metrics, write_outputs(out, metrics, [result], figures=not args.no_figures))
    return 0


# ------------------------------------------------------------------ run
def _add_run(sub) -> None:
    rp = sub.add_parser("run", help="run the ROS 2 node graph (one process per node) and write metrics + figures")
    rp.add_argument("--config", required=True, help=CONFIG_HELP)
    rp.add_argument("--clock", choices=("sim", "wall"), default="sim",
                    help="sim: deterministic lockstep (default); wall: real time, as on the rig")
    rp.add_argument("--duration", type=float, help="override sim.duration [s]")
    rp.add_argument("--llc", choices=("adaptive", "pd"), help="override llc.mode")
    rp.add_argument("--record", metavar="PATH.mcap", help="record every topic to this MCAP bag (rosbag2 layout)")
    rp.add_argument("--foxglove", nargs="?", const="", metavar="HOST:PORT",
                    help="live view: serve every topic on a Foxglove WebSocket server (default localhost:8765; "
                         "unauthenticated, keep it on localhost)")
    rp.add_argument("--out", help="output directory (default runs/<config>-graph-<llc>, never replaced without --force)")
    rp.add_argument("--force", action="store_true",
                    help="replace a previous run in the default output directory, and an existing --record bag")
    rp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    rp.add_argument("--domain", type=int, metavar="N", help="ROS_DOMAIN_ID 0-101 (wins over graph.domain_id, which "
                    "wins over an exported ROS_DOMAIN_ID; none of them: one picked for this run)")
    rp.add_argument("--namespace", metavar="NS", help="run the whole graph under this ROS namespace (e.g. rig_a; "
                    "overrides graph.namespace): two rigs can then share a domain")


def _run(args: argparse.Namespace) -> int:
    from .config import load_config
    from .outputs import check_dir, default_out, refuse_existing_bag, refuse_overwrite
    from pbn_foxglove.endpoint import parse_endpoint

    from .run import run_graph

    cfg = load_config(args.config).with_overrides(llc_mode=args.llc)
    out = Path(args.out) if args.out else default_out(cfg.name, "graph", cfg.llc.mode)
    if not args.out and not args.force:
        refuse_overwrite(out)
    if args.record and not args.force:
        refuse_existing_bag(Path(args.record), "--record")
    check_dir(out)
    foxglove = None if args.foxglove is None else parse_endpoint(args.foxglove)
    run_graph(cfg, out=out, duration=args.duration, quiet=args.quiet, figures=not args.no_figures, clock=args.clock,
              record=Path(args.record) if args.record else None, foxglove=foxglove, argv=["pbn"] + args.argv_used, domain=args.domain,
              namespace=args.namespace)
    return 0


# ------------------------------------------------------------------ record, resume, bag
def _add_record(sub) -> None:
    rec = sub.add_parser("record", help="record topics of a running ROS 2 graph to an MCAP bag (rosbag2 layout)")
    rec.add_argument("-o", "--output", required=True, help="the .mcap file to write")
    rec.add_argument("topics", nargs="*", help="topics to record (NAME or NAME:pkg/msg/Type); none = every topic")
    rec.add_argument("--clock", choices=("sim", "wall"), default="wall",
                     help="log time: latest /clock (sim) or reception time (wall, default)")
    rec.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    rec.add_argument("--domain", type=int, help="ROS_DOMAIN_ID to record on (default: the environment's)")
    rec.add_argument("--namespace", metavar="NS", help="the graph's namespace (pbn run --namespace): TOPICS are the "
                     "contract's names under it, none = every topic under it (and its nodes' /rosout lines)")


def _record(args: argparse.Namespace) -> int:
    import os

    from pbn_record.node import main as recorder_main
    from pbn_record.params import SECTION, TOPICS

    ros = ["--ros-args"]
    for key, value in (("output", args.output), ("clock_mode", args.clock), ("compression", args.compression)):
        ros += ["-p", f"{SECTION}.{key}:={value}"]
    if args.topics:
        ros += ["-p", f"{TOPICS}:=[" + ",".join(f"'{t}'" for t in args.topics) + "]"]
    if args.namespace is not None:
        from pbn_interfaces_py.namespace import validate_namespace

        from .graph import namespace_args

        ros += namespace_args(validate_namespace(args.namespace, "--namespace"))
    if args.domain is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    print(f"[pbn] recording {'every topic' if not args.topics else ' '.join(args.topics)} to {args.output}; "
          "Ctrl-C stops and writes the index", file=sys.stderr)
    try:
        recorder_main(ros)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def _graph_options(p, what: str) -> None:
    """The options of the commands that talk to a running graph's safety supervisor."""
    p.add_argument("--domain", type=int, help="ROS_DOMAIN_ID of the graph (pbn run prints it)")
    p.add_argument("--namespace", metavar="NS", help="the graph's namespace (pbn run --namespace), if it has one")
    p.add_argument("--timeout", type=float, default=5.0, help=f"wait this long for the supervisor {what} [s]")
    p.add_argument("--key-file", help="the run's key (default: the one pbn run left for the domain on this "
                                      "machine, or $PBN_HALT_KEY_FILE)")


def _add_resume(sub) -> None:
    rs = sub.add_parser("resume", help="ask the safety supervisor of a running graph to leave a halt")
    _graph_options(rs, "and its verdict")


def _add_halt(sub) -> None:
    hs = sub.add_parser("halt", help="halt a running graph now (the safety supervisor's halt service)")
    _graph_options(hs, "to answer")


def _add_status(sub) -> None:
    st = sub.add_parser("status", help="is a running graph halted? exit 0 running, 3 halted, 1 no graph found")
    _graph_options(st, "to answer")
    st.add_argument("--json", action="store_true", help="print the supervisor's answer as JSON")


def _domain_of(args: argparse.Namespace) -> int | None:
    import os

    return args.domain if args.domain is not None else (
        int(os.environ["ROS_DOMAIN_ID"]) if os.environ.get("ROS_DOMAIN_ID", "").isdigit() else None)


def _resume(args: argparse.Namespace) -> int:
    from .resume import request_resume

    return request_resume(_domain_of(args), args.timeout, args.key_file, args.namespace)


def _halt(args: argparse.Namespace) -> int:
    from .halt_cli import halt

    return halt(_domain_of(args), args.timeout, args.namespace, args.key_file)


def _status(args: argparse.Namespace) -> int:
    from .halt_cli import status

    return status(_domain_of(args), args.timeout, args.namespace, args.key_file, args.json)


def _add_bag(sub) -> None:
    bp = sub.add_parser("bag", help="inspect or recover a bag")
    bsub = bp.add_subparsers(dest="bag_cmd", required=True)
    bi = bsub.add_parser("info", help="topics, counts, duration and metadata of a bag (also of a broken one)")
    bi.add_argument("bag")
    br = bsub.add_parser("recover", help="rewrite a bag a crash left without its index into a complete one")
    br.add_argument("bag")
    br.add_argument("-o", "--output", help="output file (default BAG.recovered.mcap; an existing one needs --force)")
    br.add_argument("--force", action="store_true", help="overwrite an existing output file")


def _bag_info(path: str) -> None:
    from pbn_record.reader import scan

    s = scan(path)
    counts, types = s.counts(), s.topic_types()
    times = [m.log_time for m in s.messages]
    state = 'complete (indexed)' if s.complete else 'NOT finalised: ' + (s.stopped or 'no footer') + ' - run `pbn bag recover`'
    print(f"file:      {s.path} ({s.path.stat().st_size / 1e6:.2f} MB)")
    print(f"profile:   {s.profile or '-'}; library: {s.library or '-'}")
    print(f"state:     {state}")
    if times:
        print(f"duration:  {(max(times) - min(times)) * 1e-9:.3f} s (log time {min(times) * 1e-9:.3f} .. {max(times) * 1e-9:.3f} s)")
    print(f"messages:  {len(s.messages)}")
    w = max((len(t) for t in counts), default=10)
    for t in sorted(counts):
        print(f"  {t:<{w}}  {counts[t]:>8}  {types.get(t, '?')}")
    for name, md in s.metadata.items():
        print(f"metadata '{name}': " + ", ".join(k for k in md))


def _bag(args: argparse.Namespace) -> int:
    from pbn_record.reader import recover

    if args.bag_cmd == "info":
        _bag_info(args.bag)
        return 0
    out = args.output or str(Path(args.bag).with_suffix("")) + ".recovered.mcap"
    s = recover(args.bag, out, force=args.force)
    for note in s.skipped:
        print(f"[pbn] warning: {note}", file=sys.stderr)
    print(f"[pbn] {args.bag}: {'complete' if s.complete else 'stopped: ' + (s.stopped or 'end of file')}; "
          f"recovered {s.recovered[0]} messages on {s.recovered[1]} topics into {out}")
    return 0


# ------------------------------------------------------------------ report, replay, sweep, tune
def _add_report(sub) -> None:
    rp = sub.add_parser("report", help="metrics, the paper's figures and an HTML page from one or more bags")
    rp.add_argument("bags", nargs="+", help="bags written by `pbn run --record` or `pbn record`; two or more are overlaid")
    rp.add_argument("--out", help="output directory (default: the first bag's path without .mcap)")
    rp.add_argument("--no-html", action="store_true", help="PNG figures and metrics.json only")


def _report(args: argparse.Namespace) -> int:
    from .outputs import check_dir
    from .report import report

    out = check_dir(Path(args.out) if args.out else Path(args.bags[0]).with_suffix(""))
    report([Path(b) for b in args.bags], out, html=not args.no_html)
    return 0


def _add_replay(sub) -> None:
    rpl = sub.add_parser("replay", help="recompute a bag's commands offline with the controller cores (open loop) "
                         "and compare them with the recorded ones")
    rpl.add_argument("bag", help="a bag written by `pbn run --record` (needs /pbn/tip_pose and /joint_states)")
    rpl.add_argument("--config", help="run configuration YAML to replay with (default: the bag's recorded config)")
    rpl.add_argument("--llc", choices=("adaptive", "pd"), help="override llc.mode")
    rpl.add_argument("--out", help="output directory (default: the bag's path without .mcap, plus -replay)")
    rpl.add_argument("--no-html", action="store_true", help="PNG figures and JSON only")


def _replay(args: argparse.Namespace) -> int:
    from .config import load_config
    from .outputs import check_dir
    from .replay import replay

    cfg = load_config(args.config) if args.config else None
    out = check_dir(Path(args.out) if args.out else Path(str(Path(args.bag).with_suffix("")) + "-replay"))
    replay(Path(args.bag), out, cfg=cfg, llc_mode=args.llc, html=not args.no_html)
    return 0


def _add_sweep(sub) -> None:
    swp = sub.add_parser("sweep", help="Monte-Carlo / grid robustness sweep of the in-process closed loop (resumable)")
    swp.add_argument("--config", required=True, help="base run configuration YAML (e.g. config/case1.yaml)")
    swp.add_argument("--spec", required=True, help="sweep spec YAML (e.g. studies/robustness.yaml)")
    swp.add_argument("--out", required=True, help="output directory (runs.csv, summary.json, figures); rerun to resume")
    swp.add_argument("--workers", type=int, help="local worker processes (default: CPU count; 0 = serial in-process)")
    swp.add_argument("--scheduler", metavar="ADDR", help="use a running dask scheduler (tcp://HOST:8786) instead")
    swp.add_argument("--limit", type=int, help="run at most this many new runs, then stop (resume later)")
    swp.add_argument("--retry-failed", action="store_true", help="rerun runs recorded as failed")
    swp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    swp.add_argument("--quiet", action="store_true", help="no progress bar")
    swp.add_argument("--engine", choices=("auto", "fast", "python"), default="auto",
                     help="auto (default): batches of runs, each task a batch, the runs the compiled chain "
                     "(pbn_fast) covers stepped together, the others in the Python loop; fast: the same, but every "
                     "run must be covered (else an error saying why); python: the per-run path (pbn.loop.run, one "
                     "task per run). Same rows either way")
    swp.add_argument("--batch", type=int, metavar="N", help="runs per batch (default: about 8 batches per worker, "
                     "at most 128)")


def _sweep(args: argparse.Namespace) -> int:
    from .sweep import result_lines, sweep

    r = sweep(args.config, args.spec, Path(args.out), workers=args.workers, scheduler=args.scheduler,
              limit=args.limit, retry_failed=args.retry_failed, figures=not args.no_figures, quiet=args.quiet,
              engine=args.engine, batch=args.batch)
    print("\n".join(result_lines(r)))
    return 0


def _add_tune(sub) -> None:
    tn = sub.add_parser("tune", help="optimise controller gains over a distribution of scenarios (optuna; resumable)")
    tn.add_argument("--config", required=True, help="base run configuration YAML (e.g. config/case1.yaml)")
    tn.add_argument("--spec", required=True, help="tune spec YAML (e.g. studies/tune_case1.yaml)")
    tn.add_argument("--out", required=True, help="output directory (journal.log, trials.csv, history.png, best.yaml, "
                    "summary.json); rerun the same command to resume")
    tn.add_argument("--trials", type=int, help="finished trials to reach (default: the spec's trials)")
    tn.add_argument("--workers", type=int, help="worker processes for a trial's scenarios (default: CPU count; "
                    "0 = serial in-process)")
    tn.add_argument("--validate", type=int, metavar="N", help="rerun the best gains on N fresh scenarios at the end "
                    "(default: the spec's validate; 0 = skip)")
    tn.add_argument("--force", action="store_true", help="discard a study of another spec or config in --out and start over")
    tn.add_argument("--no-fast", action="store_true", help="always the per-run path (pbn.loop.run), not pbn_fast")
    tn.add_argument("--no-figures", action="store_true", help="skip history.png")
    tn.add_argument("--quiet", action="store_true", help="no progress bar")


def _tune(args: argparse.Namespace) -> int:
    from .tune import result_lines, tune

    argv = [a for a in args.argv_used if a != "--force"]  # the command that resumes (as recorded in best.yaml)
    r = tune(args.config, args.spec, Path(args.out), trials=args.trials, workers=args.workers, force=args.force,
             validate=args.validate, figures=not args.no_figures, quiet=args.quiet, fast=not args.no_fast, argv=argv)
    print("\n".join(result_lines(r)))
    if r.stopped:
        print("[pbn] resume with: pbn " + " ".join(argv), file=sys.stderr)
        return 130
    return 0


# ------------------------------------------------------------------ main
COMMANDS = {"simulate": (_add_simulate, _simulate), "run": (_add_run, _run), "record": (_add_record, _record),
            "resume": (_add_resume, _resume), "halt": (_add_halt, _halt), "status": (_add_status, _status),
            "bag": (_add_bag, _bag), "report": (_add_report, _report),
            "replay": (_add_replay, _replay), "sweep": (_add_sweep, _sweep), "tune": (_add_tune, _tune)}


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pbn", description="Adaptive path-following for a programmable bevel-tip needle")
    ap.add_argument("--version", action="version", version=f"pbn {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    for add, _ in COMMANDS.values():
        add(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    args.argv_used = sys.argv[1:] if argv is None else list(argv)
    try:
        return COMMANDS[args.cmd][1](args)
    except (ConfigError, PathError) as exc:
        print(f"pbn: error: {exc}", file=sys.stderr)
        return 2
    except PbnError as exc:
        print(f"pbn: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pbn: interrupted", file=sys.stderr)
        return 0 if args.cmd == "run" else 130
    except BrokenPipeError:  # e.g. `pbn bag info BAG | head`: the reader left; say nothing, as coreutils do
        _silence_stdout()
        return 141  # 128 + SIGPIPE, what a shell reports for a command killed by it


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's flush at exit cannot raise BrokenPipeError again."""
    import os

    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError, AttributeError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
