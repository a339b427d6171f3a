"""A minimal Foxglove WebSocket viewer for the tests: connect, read serverInfo and the channels'
advertise, subscribe, receive messageData frames. It speaks the wire protocol itself (websockets,
sync client), independently of foxglove-sdk, so it checks what a Foxglove app would see.

Binary messageData frame: opcode 0x01, uint32 subscription id, uint64 log time (ns), payload
(little endian).
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass

from websockets.sync.client import connect

# foxglove-sdk 0.30 speaks foxglove.sdk.v1; older servers (and the text) foxglove.websocket.v1:
# offer both, the server picks the one it speaks
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


@dataclass(frozen=True)
class Message:
    subscription: int
    log_time: int
    data: bytes


class Viewer:
    def __init__(self, url: str, timeout: float = 10.0):
        self.ws = connect(url, subprotocols=SUBPROTOCOLS, proxy=None, open_timeout=timeout,
                          compression=None, legacy=True)
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.subs: dict[int, str] = {}  # subscription id -> topic
        self.messages: list[Message] = []
        deadline = time.monotonic() + timeout
        while (self.server_info is None or not self.channels) and time.monotonic() < deadline:
            self._recv(deadline - time.monotonic())

    def _recv(self, timeout: float) -> bool:
        try:
            frame = self.ws.recv(timeout=max(timeout, 0.001))
        except TimeoutError:
            return False
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
        elif frame[0] == MESSAGE_DATA:
            sub, t = struct.unpack_from("<IQ", frame, 1)
            self.messages.append(Message(sub, t, bytes(frame[13:])))
        return True

    def subscribe(self, *topics: str) -> dict[str, int]:
        """Subscribe to the channels of `topics`; {topic: subscription id}."""
        ids = {t: 100 + len(self.subs) + i for i, t in enumerate(topics)}
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sid, "channelId": self.channels[t]["id"]} for t, sid in ids.items()]}))
        self.subs.update({sid: t for t, sid in ids.items()})
        return ids

    def unsubscribe(self, *topics: str) -> None:
        ids = [sid for sid, t in self.subs.items() if t in topics]
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": ids}))
        for sid in ids:
            del self.subs[sid]

    def received(self, topic: str) -> list[Message]:
        return [m for m in self.messages if self.subs.get(m.subscription) == topic]

    def wait_for(self, counts: dict[str, int], timeout: float) -> bool:
        """Receive until each topic has at least its count of messages, or `timeout` s pass."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(len(self.received(t)) >= n for t, n in counts.items()):
                return True
            self._recv(deadline - time.monotonic())
        return all(len(self.received(t)) >= n for t, n in counts.items())

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
