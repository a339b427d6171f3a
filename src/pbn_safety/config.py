"""Frozen configuration of the safety layer: pose gate, tracker-loss, targets, orchestrator and heartbeat
timeouts, resume policy."""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

RESUME = ("manual", "auto")


@dataclass(frozen=True)
class SafetyConfig:
    """Positions in mm, times in s (wall clock on the rig; sim time in lockstep)."""

    pose_timeout: float = field(default=0.15, metadata=spec(0.0, 10.0, lo_open=True, unit="s",
                                doc="no accepted tip pose for this long = tracker loss -> halt (6 periods at 40 Hz, 15 at 100 Hz)"))
    max_jump_mm: float = field(default=2.0, metadata=spec(0.0, 1000.0, lo_open=True, unit="mm",
                               doc="a pose farther than this from the last accepted one is rejected"))
    max_jump_rad: float = field(default=0.2, metadata=spec(0.0, 3.2, lo_open=True, unit="rad",
                                doc="the same for the tip orientation (angle between rotations)"))
    workspace_min: tuple[float, ...] = field(default=(-50.0, -100.0, -100.0), metadata=spec(
        -1e4, 1e4, length=3, unit="mm", doc="x, y, z lower corner of the allowed tip positions"))
    workspace_max: tuple[float, ...] = field(default=(250.0, 100.0, 100.0), metadata=spec(
        -1e4, 1e4, length=3, unit="mm", doc="x, y, z upper corner"))
    quaternion_tol: float = field(default=1e-3, metadata=spec(0.0, 0.5, lo_open=True,
                                  doc="| |q| - 1 | above this is a bad sample"))
    # the stamp check of every controller input (pbn_safety/stamps.py); d = stamp - the node's monotonic clock
    stamp_future_tol: float = field(default=0.1, metadata=spec(0.0, 10.0, lo_open=True, unit="s", doc=(
        "real time: a stamp whose d is above the lowest-latency d of the stream's accepted samples by "
        "more than this is rejected (stamp_future); also the longest one plausible sample ahead of "
        "the others can hold its stream back (10 periods at 100 Hz, 4 at 40 Hz; < pose_timeout)")))
    stamp_max_age: float = field(default=0.5, metadata=spec(0.0, 60.0, lo_open=True, unit="s", doc=(
        "real time: a stamp whose d is below that reference by more than this is stale (stamp_old): "
        "50 periods at 100 Hz, 20 at 40 Hz, far above a normal latency (ms)")))
    stamp_drift: float = field(default=0.01, metadata=spec(0.0, 0.5, unit="s/s", doc=(
        "real time: how fast the reference for stamp_old may fall (a source clock slower than the "
        "node's, a sim that lost timer ticks): 1 %")))
    stamp_max_gap: float = field(default=1.0, metadata=spec(0.0, 1e4, lo_open=True, unit="s", doc=(
        "lockstep, in-process loop and replay (no wall reference): a stamp more than this after the "
        "stream's last accepted one is rejected (stamp_future): 100 steps at 100 Hz, 40 at 40 Hz")))
    stamp_reanchor: float = field(default=1.0, metadata=spec(0.0, 1e4, lo_open=True, unit="s", doc=(
        "a stream whose every sample was rejected this long (wall clock; stamp time in lockstep), "
        "consistently with each other, is re-anchored on them (stamp_reanchored): a bad first sample "
        "or a restarted source cannot block it for ever; longer than pose_timeout, so the tracker "
        "loss halts first")))
    heartbeat_timeout: float = field(default=3.0, metadata=spec(2.0, 600.0, unit="s", doc=(
        "a node with no /diagnostics for this long (wall clock) is hung; at least 2 s: the nodes publish "
        "/diagnostics at 1 Hz, so anything shorter than two periods calls a healthy node hung")))
    targets_timeout: float = field(default=0.2, metadata=spec(0.0, 10.0, lo_open=True, unit="s", doc=(
        "real time: the actuator (sim or driver) halts when no segment targets came for this long "
        "(consecutive late control periods covering it): a hung or starved controller inserts at "
        "most this long blind")))
    max_late_periods: int = field(default=50, metadata=spec(0, 100000, doc=(
        "real time: the sim halts after this many consecutive control periods whose targets came late "
        "(after the next period began): a loop that cannot keep its period (50: 0.5 s at 100 Hz; a new "
        "participant joining the domain once stalled every process for 14 periods); 0 = no such halt "
        "(late periods are still counted and WARNed)")))
    max_late_fraction: float = field(default=0.5, metadata=spec(0.0, 1.0, lo_open=True, doc=(
        "real time: the sim also halts when more than this fraction of the last safety.max_late_periods "
        "periods came late: a chain still answering, but at under this fraction of its rate (a flood "
        "of an input, other load); 1 = no such halt (pbn_safety.late_periods)")))
    orchestrator_timeout: float = field(default=0.5, metadata=spec(0.0, 60.0, lo_open=True, unit="s", doc=(
        "real time: the actuator halts when pbn run's signed heartbeat (20 Hz on /pbn/authority) "
        "is silent this long (pbn run killed, or the link to it cut)")))
    resume: str = field(default="manual", metadata=spec(choices=RESUME,
                        doc="after a tracker loss: manual = stay halted until resumed; auto = resume when poses return"))

    def __post_init__(self) -> None:
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max)):
            raise ConfigError("safety.workspace_max", list(self.workspace_max),
                              f"above safety.workspace_min = {list(self.workspace_min)} in every axis (mm)")
