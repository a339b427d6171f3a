"""The run in 3D Slicer over OpenIGTLink: tip poses and the reference path out to Slicer's
OpenIGTLinkIF. This is the other direction of `igtl_source`. Pure: no rclpy. The pyigtl link is
made by an injected factory (see `make_link`), and the message classes come from the injected
pyigtl module.

Frames and units. The poses arrive like the ROS topics carry them: position in m, quaternion
(x, y, z, w), frame `world`. Everything sent is in mm and goes through `slicer.registration`
(T_slicer_world, 4x4 row-major, mm):

    T_slicer_tip = T_slicer_world @ [[R(q), 1000 p], [0 0 0 1]]
    path point   = T_slicer_world @ [1000 p; 1]

What Slicer shows:
* TRANSFORM `slicer.tip_device` (default NeedleTip) becomes a linear transform node. Put a needle
  model under it (Data module, drag the model onto the transform) and the model moves with the
  tip. The needle axis is the tip frame's x axis. A model built along another axis needs a fixed
  rotation between the model and the transform.
* TRANSFORM `slicer.true_tip_device` (NeedleTipTrue) is the same for /pbn/tip_pose_true. Only the
  simulation publishes that topic, so on a real run the node never appears.
* POLYDATA `slicer.path_device` (ReferencePath) becomes a model node: one polyline through all
  the path points.
The TRANSFORM header timestamp is the pose's ROS stamp (s since 1970 with the wall clock; the
simulated time with sim time). Slicer shows it but does not use it.

Rate. Each tip device is sent at most at `slicer.rate_hz`, judged by the message stamps, not by
the reception time: replays and sim time give the same thinning. The schedule moves on by one
period per message sent and allows 10 % early. A 100 Hz tracker gives 30 Hz, and a jittery 30 Hz
tracker loses nothing. A stamp that goes back, or a gap longer than a period, restarts the
schedule.

Nobody connected. Without a client (server mode) or a server (client mode), nothing is queued;
the message is counted in `not_connected`. pyigtl queues up to 100 messages while it is
disconnected and later delivers them to the next peer, stale. The last pose of each device and
the path are kept. Each new connection gets them at once: the path is latched on ROS
(/pbn/reference_path is published once) and Slicer may connect later, or reconnect. A new
connection is detected by a connection counter that the links of `make_link` keep (accepted
sockets in server mode, new sockets in client mode). This was chosen over a periodic resend:
it is immediate and sends nothing twice. The counter is needed because a peer that reconnects
between two polls (10 Hz) can look connected at every poll. A plain pyigtl object has no
counter; with one, the sink counts the rising edges of `is_connected()` instead.

pyigtl 0.3.4 pitfalls (the links of `make_link` work around the signals, the stale queue and
the closed peer; the tests check those):
* `OpenIGTLinkServer.__init__` replaces the SIGINT/SIGTERM handlers with its own. Restoring them
  afterwards with `signal.signal` does not fix a ROS node: after `rclpy.init`, any
  `signal.signal` call replaces rclpy's C-level handler, so SIGINT no longer shuts the context
  down, and the node never exits. (Tried: restoring the old Python handlers, and also
  `rclpy.signals.uninstall/install_signal_handlers`: the process stays up after SIGINT.) So the
  sink's server does not call pyigtl's `__init__`. It does pyigtl's setup without the signal
  handlers, and it can also bind any address (pyigtl's binds 127.0.0.1 or the IP of `eth0`).
* The server is a plain `TCPServer`: it serves ONE client at a time. A second Slicer's connect
  succeeds (the listen backlog), but it gets nothing until the first one disconnects.
* When the peer closes, pyigtl notices nothing: `recv` returns b'' and no exception. The server
  thread then spins at 100 % CPU and `is_connected()` stays true until a send fails. That is
  the second send after the close; the first is lost. The links treat b'' as the end of the
  connection, so the next client is accepted at once.
* `PolyDataMessage`: `lines` must be a numpy array in VTK cell-array layout ([n, i0 .. in-1]).
  `vertices` is packed in the host's byte order, not big-endian (a pyigtl bug), so it is never
  sent. pyigtl cannot receive POLYDATA: its unpack is broken and POLYDATA is missing from its
  message table. The tests decode it themselves.
* Device names longer than 20 bytes are truncated silently (the config rejects them).
* TRANSFORM and POLYDATA carry float32: about 1e-7 relative. At 300 mm from Slicer's origin
  that is 4e-5 mm, far below what a display shows, but a test must compare with ~1e-4 mm.
"""

from __future__ import annotations

import logging
import math
import socketserver

import numpy as np

from pbn_interfaces_py.rotations import quaternion_to_rotation
from pbn_interfaces_py.units import MM_PER_M

from .slicer_config import SlicerSinkConfig

log = logging.getLogger(__name__)

TIP, TRUE_TIP = "tip", "true_tip"
EARLY = 0.1  # fraction of a period a stamp may come early and still be sent


def pose_matrix_mm(p_m, quat_xyzw) -> np.ndarray:
    """4x4 world pose (mm) of a position in m and a quaternion (x, y, z, w); ValueError if unusable."""
    q = [float(v) for v in quat_xyzw]
    p = [float(v) for v in p_m]
    if len(p) != 3 or len(q) != 4 or not all(math.isfinite(v) for v in p + q) or math.hypot(*q) < 1e-9:
        raise ValueError(f"pose must be a finite position and a non-zero quaternion, got {p}, {q}")
    T = np.eye(4)
    T[:3, :3] = np.reshape(quaternion_to_rotation(*q), (3, 3))
    T[:3, 3] = np.asarray(p) * MM_PER_M
    return T


def polyline(points_mm) -> tuple[np.ndarray, np.ndarray]:
    """(N x 3 points, VTK cell array [N, 0, 1, .., N-1]) of one polyline through the points."""
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    return pts, np.concatenate(([len(pts)], np.arange(len(pts)))).astype(np.uint32)


class SlicerSink:
    """Sends tip transforms and the path to one Slicer; see the module docstring.

    link_factory() -> a pyigtl-like link with `is_connected()`, `send_message(msg, wait)` and
    `stop()`, optionally `connections` (a counter of established connections). igtl: the pyigtl
    module (its message classes)."""

    def __init__(self, cfg: SlicerSinkConfig, link_factory, igtl):
        self.cfg, self.igtl = cfg, igtl
        self.link = link_factory()
        self.T = cfg.T_slicer_world
        self.period_ns = round(1e9 / cfg.rate_hz) if cfg.rate_hz > 0 else 0
        self.devices = {TIP: cfg.tip_device, TRUE_TIP: cfg.true_tip_device}
        self.last: dict[str, tuple[np.ndarray, int]] = {}    # kind -> (T_slicer_tip, stamp_ns) of the newest pose
        self.due: dict[str, int] = {}                        # kind -> stamp of the next send
        self.sent_stamp: dict[str, int] = {}                 # kind -> stamp of the last one sent
        self.path: tuple[np.ndarray, int | None] | None = None  # (points in Slicer's frame, mm; stamp)
        self.sent = self.skipped_by_rate = self.not_connected = self.bad_poses = self.bad_paths = self.resends = 0
        self.sent_by = {TIP: 0, TRUE_TIP: 0, "path": 0}
        self._seen = 0            # the link's connection count already served
        self._edges = 0           # rising edges of is_connected() (links without a counter)
        self._was_connected = False

    # ------------------------------------------------------------------ inputs
    def on_tip(self, stamp_ns: int, p_m, quat_xyzw, true: bool = False) -> bool:
        """A tip pose (m, quaternion x y z w, frame world). True if a TRANSFORM was queued."""
        kind = TRUE_TIP if true else TIP
        try:
            T = self.T @ pose_matrix_mm(p_m, quat_xyzw)
        except ValueError:
            self.bad_poses += 1
            return False
        stamp_ns = int(stamp_ns)
        self.last[kind] = (T, stamp_ns)
        connected, new = self._check_link()
        if not connected:
            self.not_connected += 1
            return False
        if new:
            self._resend()  # sends this pose too
            return True
        if not self._due(kind, stamp_ns):
            self.skipped_by_rate += 1
            return False
        self._send_tip(kind, T, stamp_ns)
        return True

    def on_path(self, points_m, stamp_ns: int | None = None) -> bool:
        """The reference path (N x 3, m, frame world): one POLYDATA polyline in mm. An empty path
        is ignored; the previous path stays shown. True if a POLYDATA was queued."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if len(pts) == 0:
            return False
        if not np.isfinite(pts).all():
            self.bad_paths += 1
            return False
        pts = pts * MM_PER_M @ self.T[:3, :3].T + self.T[:3, 3]
        self.path = (pts, None if stamp_ns is None else int(stamp_ns))
        connected, new = self._check_link()
        if not connected:
            self.not_connected += 1
            return False
        if new:
            self._resend()
        else:
            self._send_path()
        return True

    def poll(self) -> None:
        """Call periodically (e.g. 10 Hz): gives a new connection the path and last poses even
        when no pose arrives (a finished or halted run)."""
        connected, new = self._check_link()
        if connected and new:
            self._resend()

    # ------------------------------------------------------------------ internals
    def _check_link(self) -> tuple[bool, bool]:
        """(connected, a connection not served yet)."""
        connected = bool(self.link.is_connected())
        count = getattr(self.link, "connections", None)
        if count is None:
            if connected and not self._was_connected:
                self._edges += 1
            count = self._edges
        self._was_connected = connected
        if connected and count != self._seen:
            self._seen = count
            return True, True
        return connected, False

    def _due(self, kind: str, stamp: int) -> bool:
        """Rate limit by stamp: whether to send; if so, advance the schedule."""
        if self.period_ns == 0:
            return True
        due, last = self.due.get(kind), self.sent_stamp.get(kind)
        if due is not None and last is not None and stamp >= last and stamp <= due + self.period_ns:
            if stamp < due - EARLY * self.period_ns:
                return False
            self.due[kind] = due + self.period_ns
        else:  # first pose, stamp went back, or a gap: restart the schedule here
            self.due[kind] = stamp + self.period_ns
        return True

    def _send_tip(self, kind: str, T: np.ndarray, stamp_ns: int) -> None:
        self.sent_stamp[kind] = stamp_ns
        self._send(self.igtl.TransformMessage(T, timestamp=stamp_ns / 1e9, device_name=self.devices[kind]), kind)

    def _send_path(self) -> None:
        pts, stamp = self.path
        points, lines = polyline(pts)
        msg = self.igtl.PolyDataMessage(points=points.astype(np.float32), lines=lines,
                                        timestamp=None if stamp is None else stamp / 1e9,
                                        device_name=self.cfg.path_device)
        self._send(msg, "path")

    def _send(self, msg, kind: str) -> None:
        self.link.send_message(msg, wait=False)  # queued; pyigtl's thread packs and sends it
        self.sent += 1
        self.sent_by[kind] += 1

    def _resend(self) -> None:
        """Everything a new peer should see: the path, then the newest pose of each device."""
        self.resends += 1
        if self.path is not None:
            self._send_path()
        for kind, (T, stamp) in self.last.items():
            self._send_tip(kind, T, stamp)
            self.due[kind] = stamp + self.period_ns

    # ------------------------------------------------------------------ state
    def connected(self) -> bool:
        return bool(self.link.is_connected())

    def close(self) -> None:
        self.link.stop()

    def values(self) -> dict:
        c = self.cfg
        return {"connected": self.connected(), "mode": c.mode, "address": c.address,
                "connections": self._seen, "sent": self.sent, "sent_tip": self.sent_by[TIP],
                "sent_true_tip": self.sent_by[TRUE_TIP], "sent_path": self.sent_by["path"],
                "skipped_by_rate": self.skipped_by_rate, "not_connected": self.not_connected,
                "bad_poses": self.bad_poses, "bad_paths": self.bad_paths, "resends": self.resends,
                "path_points": 0 if self.path is None else len(self.path[0]), "rate_hz": c.rate_hz}


# ---------------------------------------------------------------------- pyigtl links
class _PeerClosed(Exception):
    """recv returned b'': the peer closed the connection."""


class _EOFGuard:
    """A socket whose recv raises _PeerClosed at end of stream (pyigtl reads b'' as 'no data yet')."""

    def __init__(self, sock):
        self.sock = sock

    def recv(self, n: int) -> bytes:
        data = self.sock.recv(n)
        if not data:
            raise _PeerClosed
        return data


class _SinkHandler(socketserver.BaseRequestHandler):
    """One client connection of the sink's server: pyigtl's TCPRequestHandler loop, ended by a
    closed peer (instead of spinning), dropping messages queued before the connection."""

    def handle(self):
        srv = self.server
        sock = self.request
        sock.settimeout(0.01)
        guard = _EOFGuard(sock)
        with srv.lock_outgoing_messages:
            srv.outgoing_messages.clear()  # queued for a previous client: stale
        srv.connections += 1
        srv._connected = True
        log.info("Slicer connected from %s:%s", *self.client_address[:2])
        try:
            while not srv.communication_thread_stop_requested:
                while srv._receive_message_from_socket(guard) and not srv.communication_thread_stop_requested:
                    pass
                while srv._send_queued_message_from_socket(sock):
                    pass
        except _PeerClosed:
            log.info("Slicer disconnected")
        except Exception as exc:  # noqa: BLE001 - reset, broken pipe, a stalled body (pyigtl's 5 s timeout),
            log.warning("Slicer connection lost: %s", exc)  # a message pyigtl cannot unpack: end this client
        finally:
            srv._connected = False


def _server_class(igtl):
    comm = igtl.comm

    class SinkServer(comm.OpenIGTLinkServer):
        """pyigtl's server without its signal handlers, bound to host, counting connections."""

        allow_reuse_address = True

        def __init__(self, host: str, port: int):
            comm.OpenIGTLinkBase.__init__(self)  # NOT OpenIGTLinkServer.__init__: it takes SIGINT/SIGTERM
            self.connections = 0
            socketserver.TCPServer.__init__(self, (host, port), _SinkHandler)
            self.host, self.port = self.server_address[:2]  # the bound port if port was 0
            self.start()

    return SinkServer


def _client_class(igtl):
    comm = igtl.comm

    class SinkClient(comm.OpenIGTLinkClient):
        """pyigtl's client (reconnecting every 10 ms) that notices a closed server and counts connections."""

        def __init__(self, host: str, port: int):
            self.connections = 0
            self._counted = None  # the socket of the last counted connection
            super().__init__(host=host, port=port)

        def _receive_message_from_socket(self, sock):
            if sock is not self._counted:  # the first receive on a newly connected socket
                self._counted = sock
                with self.lock_outgoing_messages:
                    self.outgoing_messages.clear()
                self.connections += 1
            try:
                return super()._receive_message_from_socket(_EOFGuard(sock))
            except _PeerClosed:
                self._drop(sock)
                return False

        def _send_queued_message_from_socket(self, sock):
            if not self._connected:
                return False
            try:
                return super()._send_queued_message_from_socket(sock)
            except OSError as exc:
                log.warning("Slicer connection lost: %s", exc)
                self._drop(sock)
                return False

        def _drop(self, sock) -> None:
            # pyigtl's thread then fails to reuse the closed socket and makes a new one
            self._connected = False
            sock.close()

    return SinkClient


def make_link(cfg: SlicerSinkConfig, igtl):
    """The pyigtl server (slicer.mode server) or client (client) of the sink, with the fixes of
    the module docstring. Server mode binds host:port now (OSError if the port is taken)."""
    if cfg.mode == "server":
        return _server_class(igtl)(cfg.host, cfg.port)
    return _client_class(igtl)(cfg.host, cfg.port)
