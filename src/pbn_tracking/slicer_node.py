"""slicer_sink node: /pbn/tip_pose, /pbn/tip_pose_true and /pbn/reference_path -> 3D Slicer over
OpenIGTLink (TRANSFORMs and a POLYDATA; `slicer_sink` says what Slicer shows).

Parameters: `slicer.*` (SlicerSinkConfig: mode, host, port, tip_device, true_tip_device,
path_device, rate_hz, registration).

    python -m pbn_tracking.slicer_node --ros-args -p slicer.mode:=server -p slicer.port:=18945

Server mode (default): the node listens, and Slicer's OpenIGTLinkIF connects as a client.
Client mode: the node connects to a Slicer server connector. /diagnostics at 1 Hz, status
`slicer_sink` (WARN while no Slicer is connected). A taken port stops the node with a config
error that names slicer.port. Needs `pip install pyigtl`.

Signals: this node must keep rclpy's SIGINT/SIGTERM handling. pyigtl's own server constructor
takes both signals, and after rclpy.init no `signal.signal` call can give them back (it replaces
rclpy's C-level handler). So `make_link` builds the server without pyigtl's constructor and no
handler is ever replaced. `_check_signals` makes sure of that.
"""

from __future__ import annotations

import signal

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_interfaces_py.errors import ConfigError
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import declare_config

from .slicer_config import SlicerSinkConfig
from .slicer_sink import SlicerSink, make_link


def _pyigtl():
    try:
        import pyigtl
    except ImportError as exc:
        raise SystemExit("slicer_sink (pbn_tracking.slicer_node): the 3D Slicer sink needs pyigtl: "
                         "pip install pyigtl (or pip install 'pbn[tracking]')") from exc
    return pyigtl


def _check_signals(before: dict) -> None:
    """Fail loudly if the link replaced a signal handler. A Python-level check only: after
    rclpy.init, restoring the handler with signal.signal would break rclpy's shutdown too."""
    changed = [s.name for s, h in before.items() if signal.getsignal(s) is not h]
    if changed:
        raise RuntimeError(f"slicer_sink: the OpenIGTLink link replaced the {'/'.join(changed)} handler(s); "
                           "the node would not stop on a signal (pyigtl version?)")


class SlicerSinkNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("slicer_sink", **kwargs)
        self.cfg = c = declare_config(self, "slicer", SlicerSinkConfig)
        pyigtl = _pyigtl()
        before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.sink = SlicerSink(c, lambda: make_link(c, pyigtl), pyigtl)
        except OSError as exc:  # server mode: bind failed
            raise ConfigError("slicer.port", c.port, f"a free TCP port on {c.host} ({exc})") from exc
        _check_signals(before)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        subscription(self, tp.TIP_POSE, self.on_tip)
        subscription(self, tp.TIP_POSE_TRUE, self.on_true_tip)
        subscription(self, tp.REFERENCE_PATH, self.on_path)
        self.create_timer(0.1, self.sink.poll)
        self.create_timer(1.0, self.diagnostics)
        how = "listening on" if c.mode == "server" else "connecting to"
        self.get_logger().info(f"OpenIGTLink {c.mode} {how} {c.address}: TRANSFORM '{c.tip_device}' "
                               f"(and '{c.true_tip_device}'), POLYDATA '{c.path_device}', <= {c.rate_hz:g} Hz")

    def _tip(self, msg, true: bool) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self.sink.on_tip(msgs.stamp_to_ns(msg.header.stamp), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), true=true)

    def on_tip(self, msg) -> None:
        self._tip(msg, False)

    def on_true_tip(self, msg) -> None:
        self._tip(msg, True)

    def on_path(self, msg) -> None:
        pts = [(ps.pose.position.x, ps.pose.position.y, ps.pose.position.z) for ps in msg.poses]
        self.sink.on_path(pts, msgs.stamp_to_ns(msg.header.stamp))

    def diagnostics(self) -> None:
        c = self.cfg
        if self.sink.connected():
            level, message = 0, f"Slicer connected ({c.mode} {c.address})"
        elif c.mode == "server":
            level, message = 1, f"no Slicer connected: listening on {c.address}"
        else:
            level, message = 1, f"connecting to Slicer at {c.address}"
        msgs.publish_diagnostics(self.pub_diag, self, "slicer_sink", level, f"OpenIGTLink: {message}",
                               self.sink.values())

    def destroy_node(self):
        sink = getattr(self, "sink", None)
        if sink is not None:
            try:
                sink.close()
            except Exception as exc:  # noqa: BLE001 - closing a failed link at exit
                self.get_logger().warning(f"closing the OpenIGTLink link: {exc}")
        return super().destroy_node()


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = SlicerSinkNode


def main(args=None) -> None:
    run_node(SlicerSinkNode, args)


if __name__ == "__main__":
    main()
