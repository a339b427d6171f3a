"""`Recorder`: what the recorder node does with each received message, without rclpy.

log time = receive time: in `sim` clock mode the latest /clock the recorder has received (as
rosbag2 does with use_sim_time), in `wall` mode the middleware's reception timestamp.
publish time = the publisher's source timestamp (wall clock, from the DDS sample info).
The chunk in progress is flushed to disk at least every `flush_period` seconds of wall time.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pbn_interfaces_py.errors import ConfigError

from .writer import BagWriter

CLOCK_TOPIC = "/clock"


def cdr_time_ns(data: bytes) -> int | None:
    """The leading builtin_interfaces/Time of a CDR message (rosgraph_msgs/Clock or a stamped
    message's header), or None if the buffer is too short."""
    if len(data) < 12:
        return None
    endian = "<" if data[1] & 1 else ">"
    sec, nsec = struct.unpack_from(endian + "iI", data, 4)
    return sec * 1_000_000_000 + nsec


@dataclass(frozen=True)
class RecorderConfig:
    """output: .mcap path; clock_mode: sim | wall; flush_period: s (> 0, <= 1 to lose <= 1 s);
    compression: zstd | lz4 | none; chunk_size: bytes."""

    output: str
    clock_mode: str = "sim"
    flush_period: float = 0.5
    compression: str = "zstd"
    chunk_size: int = 1 << 20

    def __post_init__(self):
        if not self.output:
            raise ConfigError("output", self.output, "a path ending in .mcap")
        if self.clock_mode not in ("sim", "wall"):
            raise ConfigError("clock_mode", self.clock_mode, "sim or wall")
        if not 0 < self.flush_period <= 60:
            raise ConfigError("flush_period", self.flush_period, "0 < flush_period <= 60 s")


class Recorder:
    def __init__(self, cfg: RecorderConfig, metadata: dict[str, str] | None = None):
        self.cfg = cfg
        self.clock_topic = CLOCK_TOPIC  # /clock as the recorder's graph names it (/rig_a/clock under a namespace)
        self.bag = BagWriter(cfg.output, compression=cfg.compression, chunk_size=cfg.chunk_size)
        if metadata:
            self.bag.add_metadata("pbn", metadata)
        self.sim_ns = 0
        self._last_flush_ns: int | None = None
        self.flushes = 0

    def add_topic(self, name: str, type_name: str, offered_qos_profiles: list[dict] | None = None,
                  type_hash: str | None = None) -> None:
        self.bag.add_topic(name, type_name, offered_qos_profiles, type_hash)

    def on_message(self, topic: str, data: bytes, received_ns: int, source_ns: int) -> None:
        """Record one message of a registered topic."""
        if topic == self.clock_topic:
            t = cdr_time_ns(data)
            if t is not None and t > self.sim_ns:
                self.sim_ns = t
        log_ns = self.sim_ns if self.cfg.clock_mode == "sim" else received_ns
        self.bag.write(topic, data, log_ns, source_ns or received_ns)

    def tick(self, wall_ns: int) -> bool:
        """Flush if `flush_period` has passed since the last flush; True if it flushed."""
        if self._last_flush_ns is None:
            self._last_flush_ns = wall_ns
            return False
        if wall_ns - self._last_flush_ns >= self.cfg.flush_period * 1e9:
            self.bag.flush()
            self._last_flush_ns = wall_ns
            self.flushes += 1
            return True
        return False

    def close(self) -> None:
        self.bag.close()
