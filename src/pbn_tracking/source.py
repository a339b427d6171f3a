"""Bookkeeping of a real tracker source: new vs repeated samples, bad frames, dropouts; pure.

A source polls its device at tracking.rate_hz and hands each poll's outcome here:

* `sample(key, T, stamp_ns, now_ns)`: a frame arrived. key identifies it (OpenIGTLink: message
  timestamp and matrix; NDI: frame number); a key equal to the last one is a REPEAT (the
  device's "latest" buffer returned the same sample again): nothing is published. A frame whose
  stamp does not increase is counted as a repeat too. Otherwise it is converted (`TipConverter`);
  a BadFrame is counted by reason (`bad_frames`) and nothing is published.
* `missing(now_ns, reason)`: the device said the tool is not there (NDI MISSING / DISABLED, NaN
  frame, out of volume): counted as a bad frame of that reason.
* `idle(now_ns)`: nothing new this poll.

Staleness is time since the last PUBLISHED pose (or since the start): once it exceeds
tracking.stale_after every poll that publishes nothing counts one `dropped` poll, and entering
that state counts one `dropout` (an episode). All times in ns.
"""

from __future__ import annotations

from .config import TrackerSourceConfig
from .convert import BadFrame, TipConverter


class SourceCore:
    def __init__(self, cfg: TrackerSourceConfig, start_ns: int):
        self.cfg = cfg
        self.converter = TipConverter(cfg)
        self.stale_ns = int(cfg.stale_after * 1e9)
        self.last_pub_ns = int(start_ns)  # reception time of the last published pose (ns)
        self.last_stamp_ns: int | None = None
        self.last_key = None
        self.received = self.published = self.repeats = self.dropped = self.dropouts = 0
        self.bad_frames: dict[str, int] = {}
        self.stale = False
        self.last_bad = ""

    # ---------------------------------------------------------------- outcomes of a poll
    def sample(self, key, T, stamp_ns: int, now_ns: int):
        """(p_mm, R, stamp_ns) to publish, or None."""
        self.received += 1
        if key is not None and key == self.last_key:
            self.repeats += 1
            self.idle(now_ns)
            return None
        self.last_key = key
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            self.repeats += 1
            self.idle(now_ns)
            return None
        try:
            p, R = self.converter.convert(T)
        except BadFrame as exc:
            self._bad(exc.reason, str(exc), now_ns)
            return None
        self.last_stamp_ns = stamp_ns
        self.last_pub_ns = now_ns
        self.published += 1
        self.stale = False
        return p, R, stamp_ns

    def missing(self, now_ns: int, reason: str = "missing") -> None:
        self._bad(reason, reason, now_ns)

    def idle(self, now_ns: int) -> None:
        if now_ns - self.last_pub_ns > self.stale_ns:
            self.dropped += 1
            if not self.stale:
                self.stale = True
                self.dropouts += 1

    def _bad(self, reason: str, text: str, now_ns: int) -> None:
        self.bad_frames[reason] = self.bad_frames.get(reason, 0) + 1
        self.last_bad = text
        self.idle(now_ns)

    # ---------------------------------------------------------------- reporting
    def since_last_ns(self, now_ns: int) -> int:
        return now_ns - self.last_pub_ns

    def values(self) -> dict:
        """Diagnostics key/values (counters since the start)."""
        v = {"received": self.received, "published": self.published, "repeats": self.repeats,
             "bad_frames": sum(self.bad_frames.values()), "dropped_polls": self.dropped, "dropouts": self.dropouts,
             "five_dof": self.cfg.five_dof}
        for r, n in sorted(self.bad_frames.items()):
            v[f"bad_frames {r}"] = n
        return v

    def status(self) -> tuple[int, str]:
        """(level, message): WARN while stale."""
        if self.stale:
            return 1, f"no pose for more than {self.cfg.stale_after:g} s" + (f" (last bad frame: {self.last_bad})"
                                                                            if self.last_bad else "")
        return 0, "tracking"


class InsertionTime:
    """The insertion's time base for a real source (tracking.time_base: insertion): the time since
    /pbn/start, as the driver node stamps its joint states and the sim stamps k dt, so that one
    real-time graph has one time base (the monitor's end of run, the bag's pairing of poses with
    joint states and commands).

    `start(now_ns)` at /pbn/start (its reception, on the ROS clock, as the driver takes it). A
    source's raw stamp is on its own clock: the ROS clock at reception minus tracking.latency, or
    a sender's clock (igtl.stamp: message, PLUS's or a device's, not necessarily synchronised).
    At the first sample after the start the offset is fixed so that this sample's age is its
    reception delay: offset = raw - (now - latency - start); every later stamp is raw - offset,
    so the sender's own sample spacing is kept. For ROS-clock stamps the offset is the start
    itself. Samples taken before the start (negative stamps), and every sample while not
    started, give None: nothing is published. Pure, ns."""

    def __init__(self, latency_ns: int = 0):
        self.latency_ns = int(latency_ns)
        self.start_ns: int | None = None
        self.offset_ns: int | None = None

    def start(self, now_ns: int) -> None:
        if self.start_ns is None:
            self.start_ns = int(now_ns)

    def stamp(self, raw_ns: int, now_ns: int) -> int | None:
        if self.start_ns is None:
            return None
        if self.offset_ns is None:
            self.offset_ns = int(raw_ns) - (int(now_ns) - self.latency_ns - self.start_ns)
        ns = int(raw_ns) - self.offset_ns
        return ns if ns >= 0 else None
