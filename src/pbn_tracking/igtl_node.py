"""em_tracker node from OpenIGTLink: TRANSFORM messages of one device (PLUS, 3D Slicer) -> /pbn/tip_pose.

Parameters: `tracking.*` (TrackerSourceConfig: registration, tip_offset, five_dof, rate_hz,
stale_after, ...) and `igtl.*` (IGTLConfig: host, port, device, stamp, reconnect_after).

    python -m pbn_tracking.igtl_node --ros-args -p igtl.host:=192.168.0.10 -p igtl.device:=NeedleToTracker

Polls the pyigtl client on a wall-clock timer at tracking.rate_hz; publishes only new, valid
frames (repeats, bad frames and dropouts are counted, see `source` and `igtl_source`), stamped
per igtl.stamp (default: ROS clock at reception) in tracking.time_base (default: the time since
/pbn/start, nothing published before it; source_node). /diagnostics at 1 Hz, status `em_tracker`
(WARN while no pose for tracking.stale_after s). Needs `pip install pyigtl`.
"""

from __future__ import annotations

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_ros.node import run_node
from pbn_ros.ros_params import declare_config

from .config import IGTLConfig, TrackerSourceConfig
from .igtl_source import IGTLPoller
from .source import SourceCore
from .source_node import PollingSourceNode


def _pyigtl():
    try:
        import pyigtl
    except ImportError as exc:
        raise SystemExit("em_tracker (pbn_tracking.igtl_node): the OpenIGTLink source needs pyigtl: "
                         "pip install pyigtl (or pip install 'pbn[tracking]')") from exc
    return pyigtl


class IGTLTrackerNode(PollingSourceNode):
    def __init__(self, **kwargs):
        super().__init__(tp.NODE_NAMES["tracker"], **kwargs)
        self.cfg = declare_config(self, "tracking", TrackerSourceConfig)
        self.icfg = declare_config(self, "igtl", IGTLConfig)
        pyigtl = _pyigtl()
        now = self.now_ns()
        ic = self.icfg
        self.poller = IGTLPoller(ic, SourceCore(self.cfg, now),
                                 lambda: pyigtl.OpenIGTLinkClient(host=ic.host, port=ic.port), now)
        self.start_polling()
        self.get_logger().info(f"OpenIGTLink client of {ic.host}:{ic.port}, device '{ic.device}', "
                               f"{self.cfg.rate_hz:g} Hz, {'5' if self.cfg.five_dof else '6'}-DOF")

    def diagnostics(self) -> None:
        level, message = self.poller.core.status()
        if not self.poller.connected():
            level, message = 1, f"connecting to {self.icfg.host}:{self.icfg.port}; " + message
        msgs.publish_diagnostics(self.pub_diag, self, tp.NODE_NAMES["tracker"], level, f"OpenIGTLink: {message}",
                               {**self.poller.values(), **self.time_base_values()})

    def destroy_node(self):
        try:
            self.poller.close()
        except Exception:  # noqa: BLE001 - closing a failed client at exit
            pass
        return super().destroy_node()


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = IGTLTrackerNode


def main(args=None) -> None:
    run_node(IGTLTrackerNode, args)


if __name__ == "__main__":
    main()
