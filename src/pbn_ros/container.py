"""A composed process: several pbn nodes on one executor in one OS process (`graph.compose`).

    python -m pbn_ros.container MODULE=PARAMS.yaml [MODULE=PARAMS.yaml ...] [--ros-args -r __ns:=/NS]

Each MODULE is a node module that names its node class `NODE` (every pbn node module does);
each node reads only its own params file (`cli_args`, no global arguments), so the nodes keep
the parameters, names, topics and diagnostics they have as separate processes; ROS arguments
after `--ros-args` (pbn run gives the graph's namespace so, `-r __ns:=/NS`) apply to every node
of the process, as they would to each node's own process. What changes is
the transport between them: rclpy gives all nodes of a process one DDS participant, and Fast DDS
hands a sample to a reader of the same process directly (no loopback socket, no shared-memory
segment, no wake-up of another process). On the 2-core test machine that is ~30 us per hop
instead of ~250-300 us (docs/design.md, "Composition"). The price is isolation: one crash or
hang stops all the nodes of the process, and they share one core's worth of Python.

This is rclcpp_components' component container, for Python nodes.
"""

from __future__ import annotations

import importlib
import sys

from pbn_interfaces_py.errors import ConfigError
from .node import run_nodes


def node_factory(module_name: str, params_file: str, ros_args: tuple[str, ...] = ()):
    """A callable that builds MODULE.NODE with only this params file (and `ros_args`, the
    process's ROS arguments such as `-r __ns:=/NS`) as its arguments."""
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError("graph.compose", module_name, f"an importable node module ({exc})") from exc
    cls = getattr(module, "NODE", None)
    if cls is None:
        raise ConfigError("graph.compose", module_name,
                          "a node module that sets NODE = <its rclpy Node class> (every pbn node module does; "
                          "a lab's node must define it to be composed, or run as its own process)")
    return lambda: cls(cli_args=["--ros-args", "--params-file", params_file, *ros_args], use_global_arguments=False)


def split_ros_args(argv: list[str]) -> tuple[list[str], tuple[str, ...]]:
    """(the MODULE=PARAMS arguments, the ROS arguments after `--ros-args`, every node's)."""
    if "--ros-args" not in argv:
        return list(argv), ()
    i = argv.index("--ros-args")
    return list(argv[:i]), tuple(a for a in argv[i + 1:] if a != "--")


def parse(argv: list[str]) -> list[tuple[str, str]]:
    pairs = []
    for a in argv:
        module, sep, params = a.partition("=")
        if not sep or not module or not params:
            raise ConfigError("container argument", a, "MODULE=PARAMS.yaml")
        pairs.append((module, params))
    if not pairs:
        raise ConfigError("container arguments", argv, "one or more MODULE=PARAMS.yaml")
    return pairs


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    pairs, ros_args = split_ros_args(argv)
    try:
        factories = [node_factory(m, f, ros_args) for m, f in parse(pairs)]
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)
    run_nodes(factories, args=[])


if __name__ == "__main__":
    main()
