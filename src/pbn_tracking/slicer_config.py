"""Frozen configuration of the 3D Slicer sink (ROS parameter section `slicer`).

The registration is a 4x4 homogeneous matrix given as 16 numbers in row-major order,
translation in mm, like the tracker sources' (`config.py`): T_slicer_world maps the graph's
`world` frame to Slicer's coordinates (RAS, mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

from .config import IDENTITY16, _rigid_error

DEVICE_NAME_BYTES = 20  # OpenIGTLink header field; pyigtl truncates longer names silently


@dataclass(frozen=True)
class SlicerSinkConfig:
    """OpenIGTLink link to 3D Slicer's OpenIGTLinkIF (section `slicer`)."""

    mode: str = field(default="server", metadata=spec(
        choices=("server", "client"),
        doc="server: pbn listens on host:port and Slicer's OpenIGTLinkIF connects as a client; "
            "client: pbn connects to a Slicer server connector at host:port"))
    host: str = field(default="127.0.0.1", metadata=spec(
        doc="client: the Slicer computer; server: the address to listen on (127.0.0.1 = this computer "
            "only, 0.0.0.0 = every interface)"))
    port: int = field(default=18945, metadata=spec(1, 65535, doc="TCP port (not PLUS's 18944)"))
    tip_device: str = field(default="NeedleTip", metadata=spec(
        doc="device name of the measured tip's TRANSFORM (/pbn/tip_pose); Slicer's transform node name"))
    true_tip_device: str = field(default="NeedleTipTrue", metadata=spec(
        doc="device name of the true tip's TRANSFORM (/pbn/tip_pose_true, simulation only)"))
    path_device: str = field(default="ReferencePath", metadata=spec(
        doc="device name of the reference path's POLYDATA; Slicer's model node name"))
    rate_hz: float = field(default=30.0, metadata=spec(
        0.0, 1000.0, unit="Hz", doc="max send rate of each tip transform, by message stamp (0 = every pose)"))
    registration: tuple[float, ...] = field(default=IDENTITY16, metadata=spec(
        length=16, unit="mm", doc="T_slicer_world, 4x4 row-major: the world frame in Slicer's (RAS) frame, "
                                  "applied to everything sent"))

    def __post_init__(self):
        try:
            _rigid_error(self.registration, "registration")
        except ValueError:
            raise ConfigError("slicer.registration", list(self.registration),
                              "a rigid transform T_slicer_world: 16 numbers row-major, mm, a proper rotation "
                              "(R^T R = I within 1e-6, det +1) and last row 0 0 0 1") from None
        if not self.host:
            raise ConfigError("slicer.host", self.host, "a host name or IP address")
        names = {}
        for key in ("tip_device", "true_tip_device", "path_device"):
            v = getattr(self, key)
            if not v or not v.isascii() or len(v) > DEVICE_NAME_BYTES:
                raise ConfigError(f"slicer.{key}", v, f"1 to {DEVICE_NAME_BYTES} ASCII characters "
                                                      "(the OpenIGTLink device name field)")
            if v in names:
                raise ConfigError(f"slicer.{key}", v, f"a name different from slicer.{names[v]}")
            names[v] = key

    @property
    def T_slicer_world(self) -> np.ndarray:
        return np.asarray(self.registration, float).reshape(4, 4)

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"
