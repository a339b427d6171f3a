"""A node's side of the sticky halt: /pbn/halt and /pbn/authority into a `HaltLatch`.

`HaltFollower(node, on_change)` subscribes both topics; `on_change(halted, reason)` is called
whenever the latch changes (a halt, or a resume granted by the supervisor's signed token).
The actuator side passes `heartbeat_timeout` to watch pbn run's heartbeat from `arm()` on, and
calls `halt(reason)` for a halt of its own, which it also announces on /pbn/halt so that the
supervisor and every other node halt too.
"""

from __future__ import annotations

import time

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.authority import KEY_ENV, KEY_FILE_ENV, load_key
from pbn_interfaces_py.halt import HaltLatch

from .msgs import msg_class
from .node import publisher, subscription


class HaltFollower:
    def __init__(self, node, on_change, heartbeat_timeout: float | None = None, announce: bool = False):
        self.node, self.on_change = node, on_change
        key = load_key()
        self.latch = HaltLatch(key, heartbeat_timeout)
        if key is None:
            node.get_logger().warning(
                f"no {KEY_ENV} / {KEY_FILE_ENV}: a halt of this node is final (it cannot verify a resume)"
                + (" and pbn run's heartbeat is not watched" if heartbeat_timeout else "")
                + "; pbn run sets the key for the nodes it starts (README 'Across machines' for others)")
        self.pub = publisher(node, tp.HALT) if announce else None
        self.subs = (subscription(node, tp.HALT, self._on_halt), subscription(node, tp.AUTHORITY, self._on_token))
        if self.latch.heartbeat_timeout:
            self.timer = node.create_timer(0.02, self._check)

    @property
    def halted(self) -> bool:
        return self.latch.halted

    def arm(self) -> None:
        """The insertion started: pbn run's heartbeat is watched from now on."""
        self.latch.arm(time.monotonic())

    def halt(self, reason: str) -> None:
        """A halt of this node's own (logged, announced on /pbn/halt when `announce`)."""
        if self.latch.halt(reason):
            self._announce()
            self._changed()

    def _on_halt(self, msg) -> None:
        if self.latch.on_halt_msg(bool(msg.data)):  # (not echoed: it might reach the supervisor after
            self._changed()                          # the resume that followed, and halt it again)

    def _on_token(self, msg) -> None:
        if self.latch.on_token(msg.data, time.monotonic(), time.time_ns()):
            self._changed()

    def _check(self) -> None:
        if self.latch.check(time.monotonic()):
            self._announce()
            self._changed()

    def _announce(self) -> None:
        if self.pub is not None:
            self.pub.publish(msg_class(tp.HALT)(data=True))

    def _changed(self) -> None:
        self.on_change(self.latch.halted, self.latch.reason)
