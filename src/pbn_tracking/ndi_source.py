"""NDI tracker polling logic (pure: no rclpy), behind a small adapter of sksurgerynditracker.

`NDIAdapter` is the only code that touches `sksurgerynditracker.nditracker.NDITracker` (imported
lazily: it imports `ndicapy`, the compiled NDI library from the `ndicapi` distribution).
`NDIPoller.poll` takes one frame per call and turns it into a pose or a counted dropout:

* tool index `ndi.tool` beyond the tracker's tool list -> bad frame `tool_absent`;
* NDI "MISSING"/"DISABLED" (NDITracker returns a NaN matrix and NaN quality), out of volume, or
  any NaN -> bad frame `missing`; a non-rigid matrix -> `not_rigid` (in `convert`);
* the same NDI frame number as the last sample -> a repeat (the tracker had no new frame);
* an exception from the device (serial error, unplugged) -> `device_errors`, the tracker is
  closed and reopened after ndi.reconnect_after s.
NDI gives the translation in mm, the tracker frame's unit: `convert` works in mm and
`topics.fill_pose` writes metres. 5-DOF tools: NDI reports the coil axis with an arbitrary roll;
tracking.five_dof applies the policy of `five_dof`. Stamp: ROS clock when the frame arrived minus
tracking.latency (NDI's frame number is not a clock shared with ROS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import NDIConfig
from .source import SourceCore

MISSING_HINT = ("the NDI source needs scikit-surgerynditracker and its compiled dependency ndicapi "
                "(module ndicapy): pip install scikit-surgerynditracker (ndicapi has wheels for some "
                "platforms only; elsewhere build it from source, github.com/PlusToolkit/ndicapi)")


def import_nditracker():
    """The NDITracker class; ImportError naming what to install."""
    try:
        from sksurgerynditracker.nditracker import NDITracker
    except ImportError as exc:
        raise ImportError(f"{MISSING_HINT} ({exc})") from exc
    return NDITracker


@dataclass(frozen=True)
class ToolFrame:
    """One tool's sample: port handle, NDI frame number, 4x4 matrix (mm), quality (NaN = missing)."""

    port_handle: object
    frame_number: object
    matrix: np.ndarray
    quality: float


class NDIAdapter:
    """open() / read() -> [ToolFrame] / close() over sksurgerynditracker's NDITracker."""

    def __init__(self, cfg: NDIConfig):
        self.cfg = cfg
        self.tracker = None

    @property
    def is_open(self) -> bool:
        return self.tracker is not None

    def open(self) -> None:
        NDITracker = import_nditracker()
        tracker = NDITracker(self.cfg.tracker_config())
        tracker.start_tracking()
        self.tracker = tracker

    def read(self) -> list[ToolFrame]:
        handles, _, frames, tracking, quality = self.tracker.get_frame()
        return [ToolFrame(h, f, np.asarray(T, dtype=float), float(q))
                for h, f, T, q in zip(handles, frames, tracking, quality)]

    def close(self) -> None:
        t, self.tracker = self.tracker, None
        if t is not None:
            t.close()


class NDIPoller:
    def __init__(self, cfg: NDIConfig, core: SourceCore, adapter, now_ns: int):
        self.cfg, self.core, self.adapter = cfg, core, adapter
        self.reconnect_ns = int(cfg.reconnect_after * 1e9)
        self.device_errors = 0
        self.last_error = ""
        self.last_attempt_ns: int | None = None
        self.tools = 0

    def _try_open(self, now_ns: int) -> bool:
        if self.last_attempt_ns is not None and now_ns - self.last_attempt_ns < self.reconnect_ns:
            return False
        self.last_attempt_ns = now_ns
        try:
            self.adapter.open()
        except Exception as exc:  # noqa: BLE001 - IOError, OSError, ... from the device: retried
            self._error(exc)
            return False
        return True

    def _error(self, exc: Exception) -> None:
        self.device_errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"

    def poll(self, now_ns: int):
        """(p_mm, R, stamp_ns) to publish, or None."""
        if not self.adapter.is_open and not self._try_open(now_ns):
            self.core.idle(now_ns)
            return None
        try:
            frames = self.adapter.read()
        except Exception as exc:  # noqa: BLE001
            self._error(exc)
            try:
                self.adapter.close()
            except Exception:  # noqa: BLE001
                self.adapter.tracker = None
            self.last_attempt_ns = now_ns
            self.core.idle(now_ns)
            return None
        self.tools = len(frames)
        if self.cfg.tool >= len(frames):
            self.core.missing(now_ns, "tool_absent")
            return None
        f = frames[self.cfg.tool]
        if not (np.isfinite(f.matrix).all() and math.isfinite(f.quality)):
            self.core.missing(now_ns, "missing")
            return None
        return self.core.sample(f.frame_number, f.matrix, now_ns - int(self.core.cfg.latency * 1e9), now_ns)

    def values(self) -> dict:
        return {**self.core.values(), "device_open": self.adapter.is_open, "tools": self.tools,
                "device_errors": self.device_errors, "tracker_type": self.cfg.tracker_type,
                **({"last_device_error": self.last_error} if self.last_error else {})}
