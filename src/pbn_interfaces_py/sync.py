"""Pair the inputs of one control step by their stamp (no rclpy; unit-testable).

In lockstep every input of a node for step k carries the stamp t_k, but DDS does not order
messages across topics. `StampSync(["ref", "pose", "joints"])` buffers what arrived and returns
the complete set for the oldest stamp that has all inputs.
"""

from __future__ import annotations

# how a node pairs joint states with the other inputs of a step: by stamp (lockstep: the sim stamps
# them with the step) or the newest one received (real time, a rig)
PAIRINGS = ("stamp", "latest")


class StampSync:
    def __init__(self, keys: list[str], max_pending: int = 1000):
        self.keys = tuple(keys)
        self.max_pending = max_pending
        self._buf: dict[int, dict] = {}
        self._done: int | None = None  # newest completed stamp: older or equal stamps are duplicates

    def add(self, key: str, stamp_ns: int, value) -> list[tuple[int, dict]]:
        """Add one input; returns the (stamp, {key: value}) sets now complete, oldest first.

        Inputs for a stamp that already completed (a re-sent step) are ignored."""
        if self._done is not None and stamp_ns <= self._done:
            return []
        d = self._buf.setdefault(stamp_ns, {})
        d[key] = value
        if len(d) < len(self.keys):  # (only the stamp just added can have become complete)
            if len(self._buf) > self.max_pending:
                raise RuntimeError(f"StampSync: {len(self._buf)} incomplete steps pending for inputs {self.keys}; "
                                   "an input topic is not being published")
            return []
        del self._buf[stamp_ns]
        self._done = stamp_ns
        if self._buf:  # anything older than a completed step can never complete
            for s in [s for s in self._buf if s < stamp_ns]:
                del self._buf[s]
        return [(stamp_ns, d)]
