"""Frozen configurations of the real tracker sources (ROS parameter sections `tracking`, `igtl`, `ndi`).

Transforms are 4x4 homogeneous matrices given as 16 numbers in row-major order, translation in
mm (as PLUS, 3D Slicer and NDI give them): T_a_b maps coordinates in frame b to frame a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pbn_interfaces_py.schema import spec

IDENTITY16 = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def _rigid_error(values, name: str) -> np.ndarray:
    """The 4x4 matrix of 16 row-major numbers; ValueError unless it is a rigid transform (1e-6)."""
    T = np.asarray(values, dtype=float).reshape(4, 4)
    R = T[:3, :3]
    if (np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9 or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
            or np.linalg.det(R) <= 0):
        raise ValueError(f"tracking.{name} must be a rigid transform: a proper rotation (R^T R = I within "
                         f"1e-6, det +1) and last row 0 0 0 1, 16 numbers row-major, mm; got {list(values)}")
    return T


@dataclass(frozen=True)
class TrackerSourceConfig:
    """What every real source shares: the geometry (registration, sensor-to-tip), the 5-DOF policy
    and the timing. Section `tracking`."""

    registration: tuple[float, ...] = field(default=IDENTITY16, metadata=spec(
        length=16, unit="mm", doc="T_world_tracker, 4x4 row-major: the tracker frame in the world frame "
                                  "(from a point-based registration, e.g. Slicer's Fiducial Registration)"))
    tip_offset: tuple[float, ...] = field(default=IDENTITY16, metadata=spec(
        length=16, unit="mm", doc="T_sensor_tip, 4x4 row-major: the tip frame (x along the needle, y/z the "
                                  "steering axes of eq. 1) in the sensor frame (from a pivot calibration)"))
    five_dof: bool = field(default=False, metadata=spec(
        doc="5-DOF sensor (no roll about the coil axis): the roll is propagated with omega_x = 0 from roll_reference"))
    sensor_axis: tuple[float, ...] = field(default=(0.0, 0.0, 1.0), metadata=spec(
        length=3, doc="5-DOF: the coil axis in the sensor frame (NDI 5-DOF sensors: z); tip_offset must put "
                      "the tip x axis and the tip position on it"))
    roll_reference: tuple[float, ...] = field(default=(0.0, 1.0, 0.0), metadata=spec(
        length=3, doc="5-DOF: world direction of the tip y axis at the first sample (projected orthogonal to "
                      "the needle axis); the path starts with N1 = +y"))
    rate_hz: float = field(default=100.0, metadata=spec(0.0, 2000.0, lo_open=True, unit="Hz",
                                                        doc="poll rate (>= the device's update rate)"))
    stale_after: float = field(default=0.1, metadata=spec(0.0, 10.0, lo_open=True, unit="s",
                                                          doc="no new pose for this long = a dropout"))
    orthonormal_tol: float = field(default=1e-3, metadata=spec(0.0, 0.1, lo_open=True,
                                                               doc="max |R^T R - I| of an accepted sensor rotation"))
    latency: float = field(default=0.0, metadata=spec(0.0, 1.0, unit="s",
                                                      doc="known delay from sample to reception, subtracted from the stamp"))
    time_base: str = field(default="insertion", metadata=spec(
        choices=("insertion", "ros"),
        doc="insertion: stamps are the time since /pbn/start, as the driver's and the sim's (nothing is "
            "published before it); ros: the source's own stamps (ROS clock, or the sender's with "
            "igtl.stamp: message), published from the first sample"))

    def __post_init__(self):
        _rigid_error(self.registration, "registration")
        T = _rigid_error(self.tip_offset, "tip_offset")
        for name in ("sensor_axis", "roll_reference"):
            if np.linalg.norm(getattr(self, name)) < 1e-9:
                raise ValueError(f"tracking.{name} must be a non-zero vector, got {list(getattr(self, name))}")
        if self.five_dof:
            a = np.asarray(self.sensor_axis, float)
            a /= np.linalg.norm(a)
            x, t = T[:3, 0], T[:3, 3]
            if np.linalg.norm(np.cross(x, a)) > 1e-6:
                raise ValueError("tracking.five_dof: tip_offset must map the tip x axis onto sensor_axis (its "
                                 f"rotation's first column {x.tolist()} is not parallel to {list(self.sensor_axis)}): "
                                 "a 5-DOF sensor measures only that direction")
            if np.linalg.norm(np.cross(t, a)) > 1e-6 * max(1.0, np.linalg.norm(t)):
                raise ValueError("tracking.five_dof: tip_offset's translation must lie on sensor_axis (got "
                                 f"{t.tolist()} mm): off the coil axis the tip position depends on the unmeasured roll")

    @property
    def T_world_tracker(self) -> np.ndarray:
        return np.asarray(self.registration, float).reshape(4, 4)

    @property
    def T_sensor_tip(self) -> np.ndarray:
        return np.asarray(self.tip_offset, float).reshape(4, 4)


@dataclass(frozen=True)
class IGTLConfig:
    """OpenIGTLink client (section `igtl`)."""

    host: str = field(default="127.0.0.1", metadata=spec(doc="OpenIGTLink server (PLUS, Slicer) host"))
    port: int = field(default=18944, metadata=spec(1, 65535, doc="server port"))
    device: str = field(default="NeedleToTracker", metadata=spec(doc="device name of the TRANSFORM messages"))
    stamp: str = field(default="reception", metadata=spec(
        choices=("reception", "message"),
        doc="reception: ROS clock at reception minus tracking.latency; message: the message's own timestamp "
            "(with tracking.time_base: ros, only if the sender's clock is the ROS clock's)"))
    reconnect_after: float = field(default=1.0, metadata=spec(0.0, 60.0, lo_open=True, unit="s",
                                                              doc="no message for this long: reconnect"))


@dataclass(frozen=True)
class NDIConfig:
    """NDI tracker through scikit-surgerynditracker (section `ndi`)."""

    tracker_type: str = field(default="aurora", metadata=spec(choices=("aurora", "polaris", "vega", "dummy")))
    serial_port: str = field(default="", metadata=spec(doc="e.g. /dev/ttyUSB0; empty = probe the serial ports"))
    ports_to_probe: int = field(default=20, metadata=spec(1, 256))
    ip_address: str = field(default="", metadata=spec(doc="vega only"))
    ip_port: int = field(default=8765, metadata=spec(1, 65535, doc="vega only"))
    romfiles: str = field(default="", metadata=spec(doc="polaris/vega: comma-separated .rom files"))
    tool: int = field(default=0, metadata=spec(0, 255, doc="index of the needle's tool in the tracker's tool list"))
    reconnect_after: float = field(default=1.0, metadata=spec(0.0, 60.0, lo_open=True, unit="s",
                                                              doc="wait before reopening after a device error"))

    def tracker_config(self) -> dict:
        """The configuration dict of sksurgerynditracker's NDITracker."""
        c: dict = {"tracker type": self.tracker_type, "ports to probe": self.ports_to_probe}
        if self.serial_port:
            c["serial port"] = self.serial_port
        if self.tracker_type == "vega":
            c["ip address"], c["port"] = self.ip_address, self.ip_port
        if self.romfiles:
            c["romfiles"] = [f.strip() for f in self.romfiles.split(",") if f.strip()]
        return c
