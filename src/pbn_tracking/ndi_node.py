"""em_tracker node from an NDI tracker (Aurora EM, also Polaris/Vega) via scikit-surgerynditracker.

Parameters: `tracking.*` (TrackerSourceConfig) and `ndi.*` (NDIConfig: tracker_type,
serial_port, tool, ...).

    python -m pbn_tracking.ndi_node --ros-args -p ndi.serial_port:=/dev/ttyUSB0 -p tracking.five_dof:=true

Polling: a wall-clock timer at tracking.rate_hz in the node's one executor thread, not a thread
of its own: the node has no subscriptions and its only other callback is the 1 Hz diagnostics,
a BX/TX round trip over the serial link (a few ms at 115200 baud) fits well inside a 20-25 ms
period (Aurora updates at 40 Hz), and NDITracker/ndicapy are not thread-safe, so one thread
touching them needs no locks. Set rate_hz to the device rate or above; repeats (same NDI frame
number) are not republished. Missing tools / NaN frames are dropouts (counted, nothing
published). /diagnostics at 1 Hz, status `em_tracker`.
"""

from __future__ import annotations

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_ros.node import run_node
from pbn_ros.ros_params import declare_config

from .config import NDIConfig, TrackerSourceConfig
from .ndi_source import NDIAdapter, NDIPoller, import_nditracker
from .source import SourceCore
from .source_node import PollingSourceNode


class NDITrackerNode(PollingSourceNode):
    def __init__(self, adapter=None, **kwargs):
        super().__init__(tp.NODE_NAMES["tracker"], **kwargs)
        self.cfg = declare_config(self, "tracking", TrackerSourceConfig)
        self.ncfg = declare_config(self, "ndi", NDIConfig)
        if adapter is None:
            try:
                import_nditracker()
            except ImportError as exc:
                raise SystemExit(f"em_tracker (pbn_tracking.ndi_node): {exc}") from exc
            adapter = NDIAdapter(self.ncfg)
        now = self.now_ns()
        self.poller = NDIPoller(self.ncfg, SourceCore(self.cfg, now), adapter, now)
        self.start_polling()

    def diagnostics(self) -> None:
        level, message = self.poller.core.status()
        if not self.poller.adapter.is_open:
            level, message = 2, f"NDI {self.ncfg.tracker_type} not open ({self.poller.last_error or 'opening'})"
        msgs.publish_diagnostics(self.pub_diag, self, tp.NODE_NAMES["tracker"], level, f"NDI: {message}",
                                 {**self.poller.values(), **self.time_base_values()})

    def destroy_node(self):
        try:
            self.poller.adapter.close()
        except Exception:  # noqa: BLE001 - closing a failed device at exit
            pass
        return super().destroy_node()


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = NDITrackerNode


def main(args=None) -> None:
    run_node(NDITrackerNode, args)


if __name__ == "__main__":
    main()
