"""`DriverWorker`: the driver's own thread, so that slow hardware never blocks the ROS executor.

A serial driver may wait for its device for up to timeout x retries (0.6 s with the example's
defaults). If the node called it from its executor, a halt or a stale-command stop would wait
behind it, and so would /diagnostics. The worker makes every driver call on one thread of its
own, as the driver API promises (connect ... close, in order, from one thread), and runs the
control period there:

    each period: [speed change] -> [newest targets] -> update(dt) -> read_positions() -> on_state(...)

The node only posts requests (`post_targets`, `post_goal`, `set_running`, `finish`) and returns at once.
The newest targets win: a period writes at most one set, and a `stop` is made before any
targets still waiting. With a `limit` (the driver node's last line, pbn_drivers.limits), the
node posts a *goal* instead: each period writes `limit(goal, written, measured)`, the goal
approached by at most the rate budget per period; the goal stays until a newer one or a stop,
so a period that got two commands is made up by the next that got none. `busy_for()` tells the node how long the current driver call has lasted, so a driver
that stops answering is reported and ends the run instead of hanging it silently.

Pure Python (threading, no rclpy); times in s, offsets in mm.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from .driver import ActuatorDriver, DriverError, Offsets


class DriverWorker:
    def __init__(self, driver: ActuatorDriver, period: float, v_insert: float,
                 on_state: Callable[[int, Offsets, object], None],
                 on_fault: Callable[[Exception], None], clock: Callable[[], float] = time.monotonic,
                 limit: Callable[[Offsets, Offsets | None, Offsets], tuple] | None = None):
        self.driver = driver
        self.limit = limit  # (goal, written, measured) -> (targets, clamped?)
        self._goal: Offsets | None = None
        self.measured: Offsets | None = None  # the offsets read at the last period (or at start)
        self.slewed = 0  # periods whose write the limit held short of the goal
        self.period = period
        self.v_insert = v_insert
        self.on_state = on_state
        self.on_fault = on_fault
        self.clock = clock
        self._cv = threading.Condition()
        self._targets: Offsets | None = None
        self._running: bool | None = None   # a pending speed change (True: v_insert, False: stop)
        self._ticking = False
        self._finished = False  # finish() was called: no period ever again
        self._quit = False
        self._call_started: float | None = None
        self._thread: threading.Thread | None = None
        self.k = 0
        self.pose = None    # the driver's tip_pose() at the last read (a simulated driver's ground truth)
        self.failed: Exception | None = None
        self.writes = 0
        self.written: Offsets | None = None  # the targets the last period took to write (None after a stop)
        self.overruns = 0   # periods that took longer than the period (the driver was slow)

    # ------------------------------------------------------------------ node side (any thread)
    def start(self, timeout: float = 30.0) -> Offsets:
        """Start the thread: connect() and enable() run on it. Returns the measured offsets (and
        sets `pose`); re-raises what connect/enable raised (DriverError, ConfigError...)."""
        ready = threading.Event()
        out: dict = {}

        def boot() -> None:
            try:
                self._call(self.driver.connect)
                self._call(self.driver.enable)
                out["S"] = self.measured = tuple(self._call(self.driver.read_positions))
                self.pose = self.driver.tip_pose()
            except Exception as exc:  # noqa: BLE001 - handed to the caller
                out["error"] = exc
                ready.set()
                return
            ready.set()
            self._loop()

        self._thread = threading.Thread(target=boot, name="pbn-driver", daemon=True)
        self._thread.start()
        if not ready.wait(timeout):
            raise DriverError(f"the driver did not connect within {timeout:g} s (check the device and its cable)")
        if "error" in out:
            raise out["error"]
        return out["S"]

    def begin_periods(self) -> None:
        """Start the periodic cycle (at /pbn/start)."""
        with self._cv:
            self._ticking = not self._finished
            self._cv.notify()

    def post_targets(self, S: Offsets) -> None:
        """Targets (mm, already limited) for the next period; replaces any not yet written."""
        with self._cv:
            self._targets = tuple(S)
            self._cv.notify()

    def post_goal(self, S: Offsets) -> None:
        """The targets (mm, finite, within the box) the periods approach through `limit`."""
        with self._cv:
            self._goal = tuple(S)
            self._cv.notify()

    def set_running(self, running: bool) -> None:
        """Insert at v_insert (True) or stop and hold (False), at the start of the next driver
        call; a stop also drops targets not yet written."""
        with self._cv:
            self._running = running
            if not running:
                self._targets = self._goal = None
                self.written = None
            self._cv.notify()

    def finish(self) -> None:
        """The insertion is over: stop the driver and hold, and run no further period (no more
        update() or on_state()). For good: only close() follows. Called from on_state, the
        period that reached the end is the last one."""
        with self._cv:
            self._ticking, self._finished = False, True
            self._running = False
            self._targets = self._goal = None
            self.written = None
            self._cv.notify()

    def busy_for(self) -> float:
        """How long the driver call in progress has lasted (s); 0 when idle."""
        t = self._call_started
        return 0.0 if t is None else max(0.0, self.clock() - t)

    def close(self, timeout: float = 2.0) -> bool:
        """stop(), disable(), close() on the worker thread; False if it did not finish in time
        (a driver stuck in a call: the process exit then releases the device)."""
        with self._cv:
            self._quit = True
            self._cv.notify()
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    # ------------------------------------------------------------------ worker thread
    def _take(self) -> Offsets | None:
        """The period's targets (None: write nothing), under the lock: the newest posted ones, or
        with a `limit` the goal approached from what was written; they become `written`."""
        if self.limit is None:
            targets, self._targets = self._targets, None
        elif self._goal is None:
            targets = None
        else:
            targets, short = self.limit(self._goal, self.written, self.measured)
            self.slewed += bool(short)
            if targets is not None and targets == self.written:
                targets = None  # nothing new to write
        if targets is not None:
            self.written = tuple(targets)
        return targets

    def _call(self, fn, *args):
        self._call_started = self.clock()
        try:
            return fn(*args)
        finally:
            self._call_started = None

    def _loop(self) -> None:
        try:
            next_t = None
            while True:
                with self._cv:
                    while not self._quit and not self._ticking and self._running is None:
                        self._cv.wait(0.1)
                    if self._quit:
                        break
                    running, self._running = self._running, None
                if running:  # speed changes first: a stop must not wait for targets
                    self._call(self.driver.set_insertion_speed, self.v_insert)
                elif running is not None:
                    self._call(self.driver.stop)
                if not self._ticking:
                    continue
                now = self.clock()
                if next_t is None:
                    next_t = now + self.period
                with self._cv:  # wait for the period's end, waking early only for a speed change
                    while not self._quit and self._running is None and self.clock() < next_t:
                        self._cv.wait(max(0.0, next_t - self.clock()))
                    if self._quit:
                        break
                    if self._running is not None:
                        continue
                    targets = self._take()
                if targets is not None:
                    self._call(self.driver.write_targets, targets)
                    self.writes += 1
                self._call(self.driver.update, self.period)
                S = self.measured = tuple(self._call(self.driver.read_positions))
                self.pose = self.driver.tip_pose()
                self.k += 1
                self.on_state(self.k, S, self.pose)
                next_t += self.period
                late = self.clock() - next_t
                if late > 0:  # the driver took longer than a period: skip the missed ones
                    self.overruns += 1
                    next_t += self.period * (1 + int(late // self.period))
        except Exception as exc:  # noqa: BLE001 - DriverError or a bug in the driver: the node ends the run
            self.failed = exc
            try:
                self.driver.stop()
            except Exception:  # noqa: BLE001, S110 - already failing; the process exit releases the device
                pass
            self.on_fault(exc)
            return
        for fn in (self.driver.stop, self.driver.disable, self.driver.close):
            try:
                self._call(fn)
            except Exception as exc:  # noqa: BLE001 - keep shutting down
                self.failed = self.failed or exc


__all__ = ["DriverError", "DriverWorker"]
