"""OpenIGTLink polling logic (pure: no rclpy; the pyigtl client is injected).

pyigtl pitfalls this handles:
* The client keeps only the LATEST message per device name (`incoming_messages[device]`,
  overwritten by each arrival; `get_latest_messages()` pops them). Poll at least at the device
  rate (tracking.rate_hz; 2x is safe) or intermediate samples are lost unseen. A message is
  identified by (header timestamp, matrix): the same pair again is a repeat, never republished.
* Any message type with our device name overwrites the TRANSFORM in that slot; others are counted
  (`other_messages`) and ignored.
* The client does not notice a server that closed the connection (recv returns b'', no
  exception, `is_connected()` stays true and its thread spins). So after igtl.reconnect_after s
  without a message the poller stops the client and makes a new one (which retries connect
  every 10 ms by itself).
* TRANSFORM carries float32: positions are exact to ~1e-7 relative (1e-9 m at 10 mm), rotations
  orthonormal to ~1e-7 (hence the polar projection in `convert`).
* A pyigtl SERVER (not used here) installs SIGINT/SIGTERM handlers when constructed, replacing
  rclpy's / run_node's; a process that hosts one must restore them (the tests do).

Stamp (igtl.stamp): "reception" (default) = the poll's ROS clock time minus tracking.latency,
i.e. late by up to one poll period plus the transport: independent of the sender's clock;
"message" = the message's header timestamp (s since 1970), right only if the sender's clock is
the ROS clock (same host, or PTP/NTP-synchronised). These are raw stamps: with tracking.time_base:
insertion (the default) the node maps them to the time since /pbn/start (source.InsertionTime),
which for "message" needs no synchronised clock, only a steady one.
"""

from __future__ import annotations

import numpy as np

from .config import IGTLConfig
from .source import SourceCore


class IGTLPoller:
    def __init__(self, cfg: IGTLConfig, core: SourceCore, client_factory, now_ns: int):
        self.cfg, self.core, self.factory = cfg, core, client_factory
        self.reconnect_ns = int(cfg.reconnect_after * 1e9)
        self.other_messages = self.reconnects = 0
        self.client = client_factory()
        self.last_msg_ns = now_ns  # reception time of the last message of any kind from our device

    def poll(self, now_ns: int):
        """(p_mm, R, stamp_ns) to publish, or None."""
        msg = None
        for m in self.client.get_latest_messages():
            if m.device_name != self.cfg.device:
                continue
            if getattr(m, "message_type", "TRANSFORM") != "TRANSFORM":
                self.other_messages += 1
                continue
            msg = m
        if msg is None:
            self.core.idle(now_ns)
            if now_ns - self.last_msg_ns > self.reconnect_ns:
                self.reconnect(now_ns)
            return None
        self.last_msg_ns = now_ns
        T = np.asarray(msg.matrix, dtype=float)
        key = (float(msg.timestamp), T.tobytes())
        if self.cfg.stamp == "message":
            stamp = int(round(float(msg.timestamp) * 1e9))
        else:
            stamp = now_ns - int(self.core.cfg.latency * 1e9)
        return self.core.sample(key, T, stamp, now_ns)

    def reconnect(self, now_ns: int) -> None:
        try:
            self.client.stop()
        except Exception:  # noqa: BLE001 - a broken client is replaced anyway
            pass
        self.client = self.factory()
        self.reconnects += 1
        self.last_msg_ns = now_ns

    def connected(self) -> bool:
        return bool(self.client.is_connected())

    def close(self) -> None:
        self.client.stop()

    def values(self) -> dict:
        return {**self.core.values(), "connected": self.connected(), "reconnects": self.reconnects,
                "other_messages": self.other_messages, "device": self.cfg.device,
                "server": f"{self.cfg.host}:{self.cfg.port}"}
