"""Live parameters: which config fields may change while a run goes on, and how a change is
handed over between steps. No rclpy (pbn_ros.ros_params is the ROS side).

A field is live when its `spec(...)` says `live=True` (pbn_interfaces_py.schema): a gain the core
reads afresh at every step, from which no structure (RBF network, layouts), limit (offset and
rate bounds, the safety section), timing (step.*) or model (needle.*) is built. Every other field
is read-only at run time: it is read once at start, so a change would silently do nothing (or
break the core's state, or loosen a limit from outside) and is refused with `READ_ONLY_WHY`.

A change is validated like a config file (`schema.build`, the same ranges and cross-field
checks), handed to the stepper (`Handover.offer`) and taken at the start of its next step
(`Handover.take`), the core's state (integrators, adaptive weights, the virtual target) kept.
Each taken change is logged as one line (`applied_line`) that names old -> new and carries a JSON
record of the step it was taken at, so that a bag's /rosout lets `pbn replay` apply it at the
same step (`parse_applied`).
"""

from __future__ import annotations

import dataclasses
import json
import re
from typing import Any, Callable, Generic, TypeVar

from .errors import ConfigError
from .schema import to_dict

T = TypeVar("T")

READ_ONLY_WHY = ("read once when the node starts (it sets the controller's structure, a limit, the timing, "
                 "the needle model or a choice of law), so a change at run time would not take effect; "
                 "set it in the config and start the run again. Live parameters: README, 'Changing gains "
                 "while it runs'")
APPLIED_TAG = "live parameters applied"
_RECORD = re.compile(re.escape(APPLIED_TAG) + r".* \| (\{.*\})\s*$")


def is_live(cls, name: str) -> bool:
    """Whether field `name` of config class `cls` may change at run time."""
    return bool(_fields(cls)[name].metadata.get("live", False))


def live_fields(cls) -> tuple[str, ...]:
    """The names of the live fields of a config class, in declaration order."""
    return tuple(n for n, f in _fields(cls).items() if f.metadata.get("live", False))


def _fields(cls) -> dict:
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


def changes(old, new) -> dict[str, tuple[Any, Any]]:
    """{field: (old value, new value)} of the fields that differ between two configs of one class."""
    return {n: (getattr(old, n), getattr(new, n)) for n in _fields(type(old))
            if getattr(old, n) != getattr(new, n)}


def check_live(section: str, old, new) -> None:
    """A ConfigError naming the first read-only field that differs between old and new (a core's
    `set_config` guard: only live fields may change under a running core)."""
    for name in changes(old, new):
        if not is_live(type(old), name):
            raise ConfigError(f"{section}.{name}", getattr(new, name), f"its current value {getattr(old, name)!r}: "
                              f"{section}.{name} is {READ_ONLY_WHY}")


class Handover(Generic[T]):
    """A config change offered between steps and taken at the start of the next one.

    `offer(cfg)` may come at any time (a parameter service callback); the stepper calls
    `take(ns)` at the start of each step and applies what it returns. A second offer before the
    step replaces the first (the newest validated config wins). `applied(ns, old, new)`, when
    given, is told of every change taken (the node logs it)."""

    def __init__(self, section: str, current: T, applied: Callable[[int, T, T], None] | None = None):
        self.section, self.current, self.applied = section, current, applied
        self.pending: T | None = None

    def offer(self, cfg: T) -> None:
        check_live(self.section, self.current, cfg)
        self.pending = cfg

    def take(self, ns: int) -> T | None:
        """The config to apply from the step of stamp ns (None: unchanged)."""
        cfg, self.pending = self.pending, None
        if cfg is None or cfg == self.current:
            return None
        old, self.current = self.current, cfg
        if self.applied is not None:
            self.applied(ns, old, cfg)
        return cfg


def applied_line(section: str, ns: int, old, new) -> str:
    """The log line of a change taken at the step of stamp ns: old -> new per key, then ' | ' and
    its JSON record {"section", "ns", "values"} (floats as their repr: exact)."""
    diff = changes(old, new)
    text = ", ".join(f"{section}.{k} {_show(a)} -> {_show(b)}" for k, (a, b) in diff.items())
    record = {"section": section, "ns": int(ns), "values": {k: to_dict(b) for k, (_, b) in diff.items()}}
    return f"{APPLIED_TAG} from the step at t = {ns * 1e-9:.3f} s: {text} | {json.dumps(record)}"


def _show(v) -> str:
    return repr(list(v)) if isinstance(v, tuple) else repr(v)


def parse_applied(line: str) -> dict | None:
    """The record {"section", "ns", "values"} of an `applied_line`, or None for any other line."""
    m = _RECORD.search(line)
    if m is None:
        return None
    try:
        rec = json.loads(m.group(1))
    except json.JSONDecodeError:
        return None
    if not isinstance(rec, dict) or not {"section", "ns", "values"} <= set(rec):
        return None
    return rec
