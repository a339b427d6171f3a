"""A simulated serial rig: speaks the `pbn_drivers.serial_driver` line protocol on a pseudo-terminal.

    dev, port = open_fake_rig(rate=10.0)      # port is e.g. /dev/pts/7
    drv = SerialLineDriver(port=port); drv.connect(); ...
    dev.stop()

The device runs in a background thread on the master side of a pty; the driver opens the slave
side like any serial port. Segments move toward their targets at `rate` mm/s each (axes
independent) while enabled, timed by `time.monotonic()`. Test hooks: `inject_fault` (next reply
is `ERR`), `mute` (stop answering), `drop_replies` / `garble_replies` (lose or corrupt the next n
replies, to exercise retries); `requests` records every line received.

This is a test fixture and a protocol reference, not a physical model of the needle.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty

ERR_UNKNOWN, ERR_ARGS, ERR_DISABLED, ERR_RANGE = 1, 2, 3, 4


class FakeRigDevice:
    """The device side of the protocol on a fresh pty; starts answering at once."""

    def __init__(self, rate: float = 10.0, identity: str = "PBN-RIG 1.0", travel: float = 10.0,
                 initial=(0.0, 0.0, 0.0, 0.0)):
        self.rate, self.identity, self.travel = float(rate), identity, float(travel)
        self.enabled = False
        self.insertion_speed = 0.0
        self.requests: list[str] = []  # every line received, in order
        self._pos = [float(x) for x in initial]
        self._target = list(self._pos)
        self._t = time.monotonic()
        self._fault: tuple[int, str] | None = None
        self._muted = False
        self._drop = 0
        self._garble = 0
        self._lock = threading.Lock()
        self._halt = threading.Event()
        self._master, self._slave = os.openpty()
        self._fds: tuple[int, ...] = (self._master, self._slave)
        tty.setraw(self._slave)  # no echo, no CR/LF translation, no line editing
        self.port = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._run, name=f"fake-rig {self.port}", daemon=True)
        self._thread.start()

    # --- state, for tests ----------------------------------------------------------------------

    @property
    def positions(self) -> tuple[float, float, float, float]:
        with self._lock:
            self._advance()
            return tuple(self._pos)  # type: ignore[return-value]

    @property
    def targets(self) -> tuple[float, float, float, float]:
        with self._lock:
            return tuple(self._target)  # type: ignore[return-value]

    # --- test hooks ----------------------------------------------------------------------------

    def inject_fault(self, code: int, text: str) -> None:
        """The next request is answered `ERR <code> <text>` (and not executed)."""
        with self._lock:
            self._fault = (int(code), text)

    def mute(self, muted: bool = True) -> None:
        """Stop (or resume) answering; requests are still recorded."""
        with self._lock:
            self._muted = muted

    def drop_replies(self, n: int = 1) -> None:
        """Execute the next n requests but send no reply."""
        with self._lock:
            self._drop = int(n)

    def garble_replies(self, n: int = 1) -> None:
        """Execute the next n requests but answer noise."""
        with self._lock:
            self._garble = int(n)

    def stop(self) -> None:
        """End the thread and close both ends of the pty (the driver then sees I/O errors)."""
        self._halt.set()
        self._thread.join(timeout=2.0)
        fds, self._fds = self._fds, ()
        for fd in fds:  # once only: a closed fd number may be reused by someone else
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    # --- the device ----------------------------------------------------------------------------

    def _run(self) -> None:
        buf = b""
        while not self._halt.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.01)
            if not ready:
                continue
            try:
                buf += os.read(self._master, 1024)
            except OSError:
                return
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode("ascii", "replace").strip()
                if not line:
                    continue
                with self._lock:
                    self.requests.append(line)
                    reply = self._reply(line)
                if reply is not None:
                    try:
                        os.write(self._master, (reply + "\n").encode("ascii"))
                    except OSError:
                        return

    def _reply(self, line: str) -> str | None:
        """Execute one request (lock held); the reply line, or None for silence."""
        if self._muted:
            return None
        if self._fault is not None:
            (code, text), self._fault = self._fault, None
            return f"ERR {code} {text}"
        reply = self._execute(line)
        if self._drop > 0:
            self._drop -= 1
            return None
        if self._garble > 0:
            self._garble -= 1
            return "#~\x7f?" + reply[::-1]
        return reply

    def _execute(self, line: str) -> str:
        self._advance()
        cmd, *args = line.split()
        if cmd == "ID?":
            return self.identity
        if cmd == "EN":
            self.enabled = True
            return "OK"
        if cmd == "DIS":
            self.enabled = False
            self._target = list(self._pos)
            return "OK"
        if cmd == "STOP":
            self.insertion_speed = 0.0
            self._target = list(self._pos)
            return "OK"
        if cmd == "P?":
            return "P " + " ".join(f"{x:.4f}" for x in self._pos)
        if cmd in ("T", "V"):
            try:
                vals = [float(a) for a in args]
            except ValueError:
                vals = []
            if len(vals) != (4 if cmd == "T" else 1) or not all(math.isfinite(v) for v in vals):
                return f"ERR {ERR_ARGS} bad arguments for {cmd}: {' '.join(args)!r}"
            if cmd == "V":
                if vals[0] < 0:
                    return f"ERR {ERR_RANGE} insertion speed {vals[0]} < 0"
                self.insertion_speed = vals[0]
                return "OK"
            if not self.enabled:
                return f"ERR {ERR_DISABLED} axes not enabled: send EN first"
            if any(abs(v) > self.travel for v in vals):
                return f"ERR {ERR_RANGE} target beyond travel +-{self.travel:g} mm"
            self._target = vals
            return "OK"
        return f"ERR {ERR_UNKNOWN} unknown command {cmd!r}"

    def _advance(self) -> None:
        now = time.monotonic()
        step, self._t = self.rate * (now - self._t), now
        if not self.enabled:
            return
        for i, (p, t) in enumerate(zip(self._pos, self._target)):
            self._pos[i] = p + max(-step, min(step, t - p))


def open_fake_rig(**kw) -> tuple[FakeRigDevice, str]:
    """Start a FakeRigDevice (keyword arguments as its constructor); return it and its port path."""
    dev = FakeRigDevice(**kw)
    return dev, dev.port
