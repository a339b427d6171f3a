"""DriverWorker: every driver call on one thread of its own; a slow driver never blocks the caller."""

from __future__ import annotations

import threading
import time

import pytest

from pbn_drivers.driver import ActuatorDriver, DriverError
from pbn_drivers.driver_worker import DriverWorker


class Recorder(ActuatorDriver):
    """Logs (call, thread id, args); `slow` = {call: seconds} makes a call block."""

    def __init__(self, slow=None, fail=None, **params):
        super().__init__(**params)
        self.calls: list[tuple[str, int, tuple]] = []
        self.slow = slow or {}
        self.fail = fail or {}
        self.S = (17.5,) * 4

    def _log(self, name, *args):
        self.calls.append((name, threading.get_ident(), args))
        if name in self.fail:
            raise self.fail[name]
        time.sleep(self.slow.get(name, 0.0))

    def connect(self): self._log("connect")
    def enable(self): self._log("enable")
    def write_targets(self, S):
        self._log("write_targets", S)
        self.S = tuple(S)
    def set_insertion_speed(self, v): self._log("set_insertion_speed", v)
    def read_positions(self):
        self._log("read_positions")
        return self.S
    def stop(self): self._log("stop")
    def disable(self): self._log("disable")
    def close(self): self._log("close")
    def update(self, dt): self._log("update", dt)

    def names(self):
        return [c[0] for c in self.calls]


def make(driver, period=0.01):
    states, faults = [], []
    w = DriverWorker(driver, period, 0.5, lambda k, S, pose: states.append((k, S)), faults.append)
    return w, states, faults


def wait_for(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.002)
    return cond()


def test_every_call_is_on_one_thread_that_is_not_the_caller_s_in_the_api_order():
    d = Recorder()
    w, states, faults = make(d)
    assert w.start() == (17.5,) * 4
    w.begin_periods()
    w.set_running(True)
    w.post_targets((18.0,) * 4)
    assert wait_for(lambda: len(states) >= 10)
    assert w.close()
    names = d.names()
    assert names[:3] == ["connect", "enable", "read_positions"]
    assert names[-3:] == ["stop", "disable", "close"]
    assert "set_insertion_speed" in names and ("write_targets", ((18.0,) * 4,)) in [(c[0], c[2]) for c in d.calls]
    assert len({c[1] for c in d.calls}) == 1 and d.calls[0][1] != threading.get_ident()
    assert [k for k, _ in states] == list(range(1, len(states) + 1)) and not faults


def test_a_slow_driver_does_not_block_the_caller_and_a_stop_comes_before_waiting_targets():
    d = Recorder(slow={"write_targets": 0.3})
    w, states, _ = make(d)
    w.start()
    w.begin_periods()
    w.post_targets((18.0,) * 4)
    assert wait_for(lambda: w.busy_for() > 0.05)  # inside the slow write
    t0 = time.perf_counter()
    w.post_targets((19.0,) * 4)
    w.set_running(False)  # e.g. /pbn/halt while the device is busy
    assert time.perf_counter() - t0 < 0.01  # the node's thread returns at once
    assert wait_for(lambda: "stop" in d.names())
    after_stop = d.names()[d.names().index("stop"):]
    assert "write_targets" not in after_stop[:3]  # the targets posted before the stop were dropped
    assert w.close()


def test_the_newest_targets_win_at_most_one_write_per_period():
    d = Recorder()
    w, states, _ = make(d, period=0.05)
    w.start()
    w.begin_periods()
    assert wait_for(lambda: len(states) >= 1)
    for v in (18.0, 19.0, 20.0):
        w.post_targets((v,) * 4)
    assert wait_for(lambda: len(states) >= 3)
    w.close()
    writes = [c[2][0] for c in d.calls if c[0] == "write_targets"]
    assert writes == [(20.0,) * 4]


def test_periods_keep_their_rate_and_slow_ones_are_counted_as_overruns():
    d = Recorder()
    w, states, _ = make(d, period=0.01)
    w.start()
    w.begin_periods()
    time.sleep(0.3)
    n_fast = len(states)
    d.slow["update"] = 0.025
    time.sleep(0.3)
    w.close()
    assert 20 <= n_fast <= 31  # ~30 periods of 10 ms (scheduling may lose a few, never adds)
    assert w.overruns >= 5


def test_a_driver_error_is_reported_and_the_driver_is_stopped():
    d = Recorder(fail={"read_positions": DriverError("encoder lost: check cable X3")})
    states, faults = [], []
    w = DriverWorker(d, 0.01, 0.5, lambda *a: states.append(a), faults.append)
    with pytest.raises(DriverError, match="cable X3"):  # the first read is in start()
        w.start()
    d2 = Recorder()
    w2 = DriverWorker(d2, 0.01, 0.5, lambda *a: states.append(a), faults.append)
    w2.start()
    d2.fail["update"] = DriverError("axis 2 following error")
    w2.begin_periods()
    assert wait_for(lambda: faults)
    assert "following error" in str(faults[0]) and d2.names()[-1] == "stop"
    assert isinstance(w2.failed, DriverError)


def test_a_stuck_driver_is_visible_and_close_gives_up_in_time():
    d = Recorder()
    w, _, _ = make(d)
    w.start()
    d.slow["update"] = 5.0
    w.begin_periods()
    assert wait_for(lambda: w.busy_for() > 0.3)
    t0 = time.monotonic()
    assert w.close(timeout=0.2) is False
    assert time.monotonic() - t0 < 0.5


def test_connect_errors_reach_the_caller():
    from pbn_interfaces_py.errors import ConfigError

    d = Recorder(fail={"connect": ConfigError("driver.port", "/dev/ttyX", "an existing serial port")})
    w, _, _ = make(d)
    with pytest.raises(ConfigError, match="driver.port"):
        w.start()


def test_a_goal_is_approached_period_by_period_and_a_stop_forgets_it():
    """With a limit (the driver node's last line), a posted goal is written approached by at most
    the budget per period, relative to what the period before wrote (None before any write and
    after a stop); a period with no new command catches up; nothing is rewritten once reached."""
    d = Recorder()
    seen = []

    def limit(goal, written, measured):  # 1 mm per period from the written (else measured) offsets
        seen.append(written)
        ref = written or measured
        S = tuple(min(max(g, r - 1.0), r + 1.0) for g, r in zip(goal, ref))
        return S, S != tuple(goal)

    w = DriverWorker(d, 0.02, 1.0, lambda k, S, p: None, lambda e: None, limit=limit)
    w.start()
    w.post_goal((21.0,) * 4)
    w.begin_periods()
    assert wait_for(lambda: w.written is not None)
    assert seen[0] is None
    assert wait_for(lambda: w.written == (21.0,) * 4)  # several periods (from 17.5 mm), one goal
    writes = [a for a in d.calls if a[0] == "write_targets"]
    assert all(abs(b[2][0][0] - a[2][0][0]) <= 1.0 + 1e-12 for a, b in zip(writes, writes[1:])), writes
    assert w.slewed >= 1
    n = len(writes)
    time.sleep(0.1)
    assert len([a for a in d.calls if a[0] == "write_targets"]) == n  # reached: nothing rewritten
    w.set_running(False)
    assert w.written is None
    w.close()


def test_finish_in_the_last_period_stops_the_driver_and_no_period_follows():
    """The driver node calls finish() from the period that reached the insertion's end: the
    driver is stopped, no update() or state follows (a rig must not move past the run's end,
    however long the process lingers), a waiting goal is not written, and periods never resume."""
    d = Recorder()
    states = []
    w = DriverWorker(d, 0.01, 0.5, lambda k, S, pose: (states.append(k), k >= 3 and w.finish()), lambda e: None)
    w.start()
    w.begin_periods()
    assert wait_for(lambda: len(states) >= 3)
    assert wait_for(lambda: "stop" in d.names())
    w.post_goal((20.0,) * 4)
    w.post_targets((20.0,) * 4)
    w.begin_periods()  # (a second /pbn/start must not restart them either)
    time.sleep(0.15)   # 15 periods
    assert states == [1, 2, 3]
    assert d.names().count("update") == 3
    assert "write_targets" not in d.names()
    assert d.names()[-1] == "stop"
    w.close()
    assert d.names()[-2:] == ["disable", "close"]
