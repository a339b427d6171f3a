"""`Bridge`: the Foxglove WebSocket server and its channels, fed raw CDR bytes; no rclpy.

One channel per contract topic (`channels.channel_specs`), advertised from the start so a viewer
lists every topic. The ROS side (pbn_foxglove.node) asks `wanted()` which topics to subscribe:
the latched ones always (their last message is kept and re-sent to every viewer that subscribes
to them, however late), the others only while a viewer subscribes to their channel, so that
with no viewer the bridge reads nothing of the control loop's traffic and costs it nothing.

Threads: the server calls the listener (on_subscribe) from its own thread; `forward` runs on
the ROS side's. The latched store is shared under a lock; a late re-send goes to every viewer of
that channel (a duplicate of a latched state is harmless: it replaces itself).
"""

from __future__ import annotations

import threading

from pbn_interfaces_py.errors import PbnError

from .channels import MESSAGE_ENCODING, SCHEMA_ENCODING, ChannelSpec, LogClock
from .endpoint import Endpoint, port_in_use_error

SERVER_NAME = "pbn"


class BridgeError(PbnError):
    """The Foxglove server could not start (other than a port in use, a ConfigError)."""


class _Listener:
    """foxglove.websocket.ServerListener: re-sends a latched channel's last message on subscribe."""

    def __init__(self, bridge: Bridge):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.resend(channel.id)

    def on_unsubscribe(self, client, channel) -> None:
        pass


class Bridge:
    """Serves `specs` on `endpoint` from construction until `stop()`."""

    def __init__(self, specs: tuple[ChannelSpec, ...], endpoint: Endpoint):
        foxglove = _sdk()
        self.specs = {s.topic: s for s in specs}
        self.clock = LogClock()
        self._lock = threading.Lock()
        self._last: dict[str, tuple[bytes, int]] = {}  # latched topic -> (its last message, log time)
        self.forwarded: dict[str, int] = dict.fromkeys(self.specs, 0)
        self.ctx = foxglove.Context()
        self.channels = {s.topic: foxglove.Channel(s.topic, message_encoding=MESSAGE_ENCODING, context=self.ctx,
                                                   schema=foxglove.Schema(name=s.schema_name, encoding=SCHEMA_ENCODING,
                                                                          data=s.schema.encode()))
                         for s in specs}
        self._by_id = {ch.id(): topic for topic, ch in self.channels.items()}
        self.server = _start(endpoint, _Listener(self), self.ctx)
        self.port = self.server.port

    def wanted(self) -> set[str]:
        """The topics to take from ROS now: every latched one, and those a viewer subscribes to."""
        return {t for t, s in self.specs.items() if s.latched or self.channels[t].has_sinks()}

    def forward(self, topic: str, data: bytes) -> None:
        """Log one message of `topic` (CDR bytes as received) to its channel, at its log time."""
        spec = self.specs[topic]
        t = self.clock.log_time(spec, data)
        if spec.latched:
            with self._lock:
                self._last[topic] = (data, t)
        self.channels[topic].log(data, log_time=t)
        self.forwarded[topic] += 1

    def resend(self, channel_id: int) -> None:
        """A viewer subscribed to a channel: send it the latched topic's last message, if any."""
        topic = self._by_id.get(channel_id)
        with self._lock:
            last = self._last.get(topic) if topic is not None else None
        if last is not None:
            self.channels[topic].log(last[0], log_time=last[1])

    def stop(self) -> None:
        self.server.stop()
        for ch in self.channels.values():
            ch.close()


def _sdk():
    """foxglove-sdk, or a BridgeError naming the extra that installs it."""
    try:
        import foxglove
    except ImportError as exc:
        raise BridgeError(f"the live view needs foxglove-sdk ({exc}); install it with: pip install 'pbn[foxglove]'") from None
    return foxglove


def _start(endpoint: Endpoint, listener: _Listener, ctx):
    """foxglove.start_server on the endpoint; a port in use is the ConfigError naming it and the fix."""
    foxglove = _sdk()
    try:
        return foxglove.start_server(name=SERVER_NAME, host=endpoint.host, port=endpoint.port,
                                     server_listener=listener, context=ctx)
    except RuntimeError as exc:  # foxglove-sdk's FoxgloveError
        msg = str(exc)
        if "in use" in msg or "os error 98" in msg:
            raise port_in_use_error(endpoint, "address already in use") from None
        raise BridgeError(f"the Foxglove server could not start on {endpoint}: {msg}") from None
