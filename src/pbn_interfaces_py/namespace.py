"""A graph's namespace: which names it moves, and how a contract name becomes a name on the wire.

The contract (`topics.py`) names every topic absolutely (`/pbn/tip_pose`). A graph run under a
namespace (`graph.namespace`, `pbn run --namespace`) puts every node, topic and service of that
graph under it, so two rigs can share one ROS domain: `/rig_a/pbn/tip_pose` and
`/rig_b/pbn/tip_pose` never meet. The nodes create their endpoints with the contract name made
relative (`endpoint_name`) and are started with `--ros-args -r __ns:=/NS`; with no namespace the
relative names resolve to the contract's own, so nothing changes.

What moves: every contract topic, /clock, /diagnostics and /tf, /tf_static included (the
multi-robot convention: each graph has its own sim time, its own health topic and its own frame
tree; two sims publishing one /clock, or two graphs' heartbeats on one /diagnostics, would be
crosstalk). What stays global (`GLOBAL`): /rosout and /parameter_events, which rcl itself names
absolutely for every node (ROS convention); a recorder under a namespace keeps only its own
graph's /rosout lines (the logger names carry the namespace, `logger_prefix`).

No rclpy here: the rules are the ones `rclpy.validate_namespace` applies (a test checks that
both agree), plus a length bound that leaves room for the contract's names.
"""

from __future__ import annotations

import re

from .errors import ConfigError

GLOBAL = ("/rosout", "/parameter_events")  # stay absolute under any namespace (rcl names them so)
MAX_LENGTH = 100  # characters of a namespace; ROS allows more, the contract's names need the rest
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def validate_namespace(value, key: str = "graph.namespace") -> str:
    """The namespace in ROS's absolute form ('' for none, '/rig_a', '/lab/rig_a'); accepts it
    with or without the leading '/'. ConfigError naming `key` and the fix if it is not one."""
    if not isinstance(value, str):
        raise ConfigError(key, value, "a ROS namespace string such as rig_a (or '' for none)")
    text = value.strip()
    if text in ("", "/"):
        return ""
    ns = text if text.startswith("/") else "/" + text
    bad = next((t for t in ns[1:].split("/") if not _TOKEN.fullmatch(t)), None)
    if bad is not None:
        raise ConfigError(key, value, "a ROS namespace: tokens of letters, digits and '_' joined by '/', none starting "
                          f"with a digit, no empty token or trailing '/' ('{bad}' is not one), e.g. rig_a or lab/rig_a")
    if len(ns) > MAX_LENGTH:
        raise ConfigError(key, value, f"a namespace of at most {MAX_LENGTH} characters")
    return ns


def endpoint_name(name: str) -> str:
    """The name a node creates a contract topic's (or service's) endpoint with: relative (the
    leading '/' stripped), so that it resolves against the node's namespace; GLOBAL names stay
    absolute."""
    return name if name in GLOBAL or not name.startswith("/") else name[1:]


def wire_name(name: str, namespace: str = "") -> str:
    """The absolute name a contract name has on the wire in a graph under `namespace`."""
    return name if not namespace or name in GLOBAL else namespace + name


def contract_name(wire: str, namespace: str = "") -> str:
    """The inverse of wire_name: the contract name of a wire name of this namespace's graph
    (a name outside the namespace, or a GLOBAL one, is returned as it is)."""
    if namespace and wire.startswith(namespace + "/"):
        return wire[len(namespace):]
    return wire


def logger_prefix(namespace: str) -> str:
    """How the logger names of a namespace's nodes begin (rcl: '/lab/rig_a' -> 'lab.rig_a.'); '' for none."""
    return namespace.strip("/").replace("/", ".") + "." if namespace else ""
