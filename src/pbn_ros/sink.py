"""main() of a sink process: a node that only collects samples (the recorder, the Foxglove bridge).

Such a node runs without an executor (`pbn_ros.take.RawTaker` takes its samples), so it has no
spin for SIGINT to end: `run_sink(make, loop)` turns SIGINT/SIGTERM into a stop flag that `loop`
polls (`loop(node, stopped)` returns once `stopped()` is true, after its last work: a drain, a
flush), so a Ctrl-C still ends with the node's `close()` (a valid bag, a stopped server). Exit
code: 0, 2 on a configuration error (the message names the key), 1 on any other failure (a
PbnError's message; a traceback only for what pbn did not foresee).
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable

from pbn_interfaces_py.errors import ConfigError, PbnError


def run_sink(make: Callable, loop: Callable, args=None) -> None:
    """Init rclpy (its own signal handlers off), run `loop(make(), stopped)`, close, exit."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = {"flag": False}

    def on_signal(signum, frame) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        code = serve(make, loop, lambda: stop["flag"])
    finally:
        rclpy.try_shutdown()
    sys.exit(code)


def serve(make: Callable, loop: Callable, stopped: Callable[[], bool]) -> int:
    """The exit code of making the node, running `loop` and closing it (close() then destroy_node())."""
    node = None
    try:
        node = make()
        loop(node, stopped)
        return 0
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr, flush=True)
        return 2
    except PbnError as exc:
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    except Exception:  # noqa: BLE001 - shown once, named by the process that pbn run reports
        import traceback

        traceback.print_exc()
        return 1
    finally:
        if node is not None:
            try:
                node.close()
            finally:
                node.destroy_node()
