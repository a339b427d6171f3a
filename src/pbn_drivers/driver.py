"""The actuator-driver API: what a lab implements in plain Python to put its rig under pbn.

A driver moves the four segments of the needle and the insertion stage. Units: segment offsets
in mm (the paper's), insertion speed in mm/s. The generic node (`pbn_drivers.driver_node`) wraps any
driver and speaks the graph's topic contract: it reads `/segment_controller/commands`, writes
`/joint_states`, enforces the offset and rate limits again at the last line, and stops the
insertion and holds the segments on `/pbn/halt` or when commands go stale. So a driver only
talks to its hardware and never sees ROS.

Calls, all from one thread (the node's driver thread, `DriverWorker`, never its ROS executor:
a call may block on the device without delaying halts or diagnostics; one that lasts beyond the
node's `driver_timeout`, 1 s by default, ends the run), in this order:

    connect() -> enable() -> { write_targets(S) | set_insertion_speed(v) | read_positions() | update(dt) }*
              -> stop() -> disable() -> close()

`stop()` may also come at any time in between (halt, stale commands); `set_insertion_speed(v)`
with v > 0 resumes. A driver raises `DriverError` (with a message that names the fix) on
hardware faults; the node then stops the graph safely.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod

from pbn_interfaces_py.errors import ConfigError, PbnError

Offsets = tuple[float, float, float, float]  # segment_1..4, mm


class DriverError(PbnError):
    """The hardware reported a fault or stopped answering."""


class ActuatorDriver(ABC):
    """Subclass this; `params` are the `driver.*` ROS parameters of the node (strings, numbers,
    booleans), so a driver is configured without code changes."""

    def __init__(self, **params):
        self.params = params

    @abstractmethod
    def connect(self) -> None:
        """Open the connection (port, socket, ...); raise DriverError if the device is absent."""

    @abstractmethod
    def enable(self) -> None:
        """Power/enable the axes; the segments stay where they are."""

    @abstractmethod
    def write_targets(self, S: Offsets) -> None:
        """Command segment position targets S (mm); already within the offset and rate limits."""

    @abstractmethod
    def set_insertion_speed(self, v: float) -> None:
        """Insertion speed (mm/s, >= 0); 0 stops the insertion."""

    @abstractmethod
    def read_positions(self) -> Offsets:
        """Measured segment offsets (mm)."""

    @abstractmethod
    def stop(self) -> None:
        """Stop the insertion and hold the segments where they are, now."""

    @abstractmethod
    def disable(self) -> None:
        """Disable the axes (after stop())."""

    def close(self) -> None:
        """Release the connection (default: nothing)."""

    def update(self, dt: float) -> None:
        """Called once per node period with the elapsed time dt (s): simulated drivers advance
        their model here; hardware drivers need not override it."""

    def tip_pose(self):
        """Ground truth (p_mm, row-major R) if the driver knows it (a simulation), else None."""
        return None


def load_driver(spec: str, params: dict, context=None) -> ActuatorDriver:
    """Instantiate `module:Class` (or `module.Class`) with params; ConfigError names what is wrong.
    With the node's `context` (a `GraphContext`: its config sections), a class with a `from_graph(context, **params)`
    classmethod (a simulated driver) is built from it."""
    mod_name, sep, cls_name = spec.partition(":")
    if not sep:
        mod_name, _, cls_name = spec.rpartition(".")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ConfigError("driver", spec, f"an importable module:Class ({exc})") from None
    cls = getattr(mod, cls_name, None)
    if not (isinstance(cls, type) and issubclass(cls, ActuatorDriver)):
        raise ConfigError("driver", spec, f"a subclass of pbn_drivers.driver.ActuatorDriver in {mod_name}")
    try:
        if context is not None and hasattr(cls, "from_graph"):
            return cls.from_graph(context, **params)
        return cls(**params)
    except TypeError as exc:
        raise ConfigError("driver.*", params, f"the parameters {cls_name} accepts ({exc})") from None
