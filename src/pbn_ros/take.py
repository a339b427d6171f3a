"""`RawTaker`: receive samples without an executor, as raw CDR bytes with their sample info.

It waits on an rcl wait set of its own subscriptions and takes every ready sample. Costs per
sample: one `take_message(raw=True)`, no deserialisation, no executor task machinery. Used by
nodes that only collect data (the recorder, `pbn run`'s monitor), so they load the two cores that
the lockstep chain needs as little as possible. The node owning the subscriptions must not be
added to an executor (which would take the samples itself).
"""

from __future__ import annotations

import time
from collections.abc import Callable

Sink = Callable[[str, bytes, dict], None]  # (topic, CDR bytes, sample info: source/received timestamps in ns)


class RawTaker:
    def __init__(self, node):
        self.node = node
        self.subs: dict[str, object] = {}
        self._ws = None
        self._ws_size = 0

    def add(self, name: str, msg_cls, qos) -> None:
        """Subscribe raw to a topic (idempotent)."""
        if name not in self.subs:
            self.subs[name] = self.node.create_subscription(msg_cls, name, lambda data, info: None, qos, raw=True)

    def take(self, timeout_s: float, sink: Sink) -> int:
        """Wait up to timeout_s for a sample, then pass every sample that is there to sink; returns
        how many. timeout_s = 0 only takes what is ready."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        subs = list(self.subs.items())
        if not subs:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return 0
        if self._ws is None or self._ws_size != len(subs):
            self._ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, self.node.context.handle)
            self._ws_size = len(subs)
        ws = self._ws
        ws.clear_entities()
        for _, sub in subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(timeout_s * 1e9))
        ready = set(ws.get_ready_entities("subscription"))
        n = 0
        for name, sub in subs:
            if sub.handle.pointer not in ready:
                continue
            while True:
                got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                sink(name, got[0], got[1])
                n += 1
        return n
