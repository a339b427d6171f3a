"""StampCheck (pbn_safety/stamps.py): every rule, the first sample, references that never move on a
rejected sample, re-anchoring, and that the shipped configs and the noisy sim never trip it."""

from __future__ import annotations

import dataclasses

import pytest

from pbn_interfaces_py.errors import ConfigError
from pbn_safety.config import SafetyConfig
from pbn_safety.stamps import FUTURE, OLD, ORDER, StampCheck, node_clock

MS = 1_000_000
S = 1_000_000_000
EPOCH = 1_765_000_000 * S  # a ROS-clock (epoch) stamp
CFG = SafetyConfig()


class Clock:
    def __init__(self, ns: int = 5 * S):
        self.ns = ns

    def __call__(self) -> int:
        return self.ns


def wall(cfg: SafetyConfig = CFG):
    clock = Clock()
    return StampCheck(cfg, clock), clock


def test_defaults_and_bounds():
    assert (CFG.stamp_future_tol, CFG.stamp_max_age, CFG.stamp_max_gap, CFG.stamp_drift, CFG.stamp_reanchor) == (
        0.1, 0.5, 1.0, 0.01, 1.0)
    assert CFG.stamp_future_tol < CFG.pose_timeout < CFG.stamp_reanchor
    for key, bad in (("stamp_future_tol", 0.0), ("stamp_max_age", -1.0), ("stamp_max_gap", 0.0),
                     ("stamp_drift", 0.6), ("stamp_reanchor", 0.0)):
        from pbn_interfaces_py.schema import build
        with pytest.raises((ConfigError, ValueError)):
            build(SafetyConfig, {key: bad}, "safety")


def test_node_clock_is_monotonic_in_real_time_and_none_in_lockstep():
    import time
    assert node_clock("wall") is time.monotonic_ns and node_clock("sim") is None


# ---------------------------------------------------------------- lockstep (no clock)
def test_lockstep_first_sample_sets_the_reference_whatever_its_stamp():
    c = StampCheck(CFG)
    assert c.check("pose", 10**6 * S) is None  # any first stamp: there is no reference yet
    c2 = StampCheck(CFG)
    assert c2.check("pose", 0) is None and c2.check("pose", 10 * MS) is None


def test_lockstep_order_equal_and_gap():
    c = StampCheck(CFG)
    assert c.check("pose", 0) is None and c.check("pose", 10 * MS) is None
    assert c.check("pose", 10 * MS) is None  # equal: a re-sent step passes, changes nothing
    assert c.check("pose", 5 * MS) == ORDER
    assert c.check("pose", 10 * MS + CFG.stamp_max_gap * S + 1) == FUTURE
    assert c.check("pose", 10 * MS + int(CFG.stamp_max_gap * S)) is None  # the gap bound included
    assert c.rejected == {FUTURE: 1, OLD: 0, ORDER: 1}
    assert c.log() == {"rejected_stamp_future": 1, "rejected_stamp_old": 0, "rejected_stamp_order": 1,
                       "stamp_reanchored": 0}


def test_lockstep_a_rejected_stamp_never_moves_the_reference():
    c = StampCheck(CFG)
    c.check("pose", 0)
    assert c.check("pose", 1000 * S) == FUTURE
    # the next real steps pass: the reference is still 0
    assert [c.check("pose", k * 10 * MS) for k in range(1, 50)] == [None] * 49
    assert c.streams["pose"].last_ns == 490 * MS


def test_streams_are_independent():
    c = StampCheck(CFG)
    c.check("pose", EPOCH)
    assert c.check("joints", 3 * S) is None  # another time base: its own reference
    assert c.check("joints", 3 * S + 10 * MS) is None and c.check("pose", EPOCH + 10 * MS) is None


def test_commit_false_waits_for_accept_and_a_rejected_content_does_not_commit():
    c = StampCheck(CFG)
    c.check("pose", 0)
    assert c.check("pose", 10 * MS, commit=False) is None
    assert c.streams["pose"].last_ns == 0  # not yet: the caller's own check (pose gate) failed, say
    assert c.check("pose", 20 * MS, commit=False) is None
    c.accept()
    assert c.streams["pose"].last_ns == 20 * MS
    c.accept()  # nothing pending: a no-op
    assert c.check("pose", 15 * MS) == ORDER
    c.accept()  # a rejected check leaves nothing to accept
    assert c.streams["pose"].last_ns == 20 * MS


def test_reason_has_no_side_effects():
    c = StampCheck(CFG)
    c.check("pose", 0)
    assert c.reason("pose", 1000 * S) == FUTURE and c.reason("pose", 10 * MS) is None
    assert c.rejected_total == 0 and c.streams["pose"].last_ns == 0


def test_reset_forgets_the_references_and_keeps_the_counters():
    c = StampCheck(CFG)
    c.check("pose", 1000 * S)
    assert c.check("pose", 0) == ORDER
    c.reset()
    assert c.check("pose", 0) is None and c.rejected[ORDER] == 1


def test_lockstep_reanchors_after_a_consistent_run_of_stamp_reanchor_seconds():
    """A stream whose first sample was bad (+1000 s, say) is not blocked for ever."""
    c = StampCheck(CFG)
    c.check("pose", 1000 * S)
    period = 10 * MS
    n = int(CFG.stamp_reanchor * S) // period
    assert [c.check("pose", k * period) for k in range(n)] == [ORDER] * n
    assert c.check("pose", n * period) is None and c.reanchored == 1
    assert c.check("pose", (n + 1) * period) is None and c.streams["pose"].last_ns == (n + 1) * period


def test_single_outliers_between_good_samples_never_reanchor():
    c = StampCheck(CFG)
    c.check("pose", 0)
    for k in range(1, 500):
        assert c.check("pose", k * 10 * MS) is None
        assert c.check("pose", 1000 * S + k * 10 * MS) == FUTURE  # a second source, always ahead
    assert c.reanchored == 0 and c.rejected[FUTURE] == 499


# ---------------------------------------------------------------- real time (a clock)
def test_wall_future_and_old_relative_to_the_lowest_latency_offset():
    c, clock = wall()
    # epoch stamps against a monotonic clock: only the offset d = stamp - now matters
    assert c.check("pose", EPOCH) is None
    clock.ns += 10 * MS
    assert c.check("pose", EPOCH + 10 * MS) is None
    clock.ns += 10 * MS
    assert c.check("pose", EPOCH + 20 * MS + 1000 * S) == FUTURE
    assert c.check("pose", EPOCH + 20 * MS + int(CFG.stamp_future_tol * S) + 1) == FUTURE
    assert c.check("pose", EPOCH + 20 * MS + int(CFG.stamp_future_tol * S)) is None  # the bound included
    clock.ns += S
    late = EPOCH + 20 * MS + int(CFG.stamp_future_tol * S) + 10 * MS  # after the last accepted, but stale
    assert late - clock.ns < c.streams["pose"].d_max - int(CFG.stamp_max_age * S)
    assert c.check("pose", late) == OLD
    assert c.check("pose", EPOCH) == ORDER
    assert c.rejected == {FUTURE: 2, OLD: 1, ORDER: 1}


def test_wall_latency_jitter_and_dropouts_pass():
    """100 Hz with 0-40 ms latency jitter and a 0.5 s dropout: nothing rejected."""
    import random
    c, clock = wall()
    rng = random.Random(1)
    for k in range(3000):
        if 1000 <= k < 1050:
            continue  # a dropout
        clock.ns = 5 * S + k * 10 * MS + rng.randrange(0, 40 * MS)
        assert c.check("pose", EPOCH + k * 10 * MS) is None, k
    assert c.rejected_total == 0


def test_wall_a_rejected_sample_never_moves_the_references():
    c, clock = wall()
    c.check("pose", EPOCH)
    before = dataclasses.replace(c.streams["pose"])
    clock.ns += 10 * MS
    assert c.check("pose", EPOCH + 1000 * S) == FUTURE
    assert c.check("pose", EPOCH - 1000 * S) == ORDER
    s = c.streams["pose"]
    assert (s.last_ns, s.d_max, s.d_low, s.d_low_at) == (before.last_ns, before.d_max, before.d_low, before.d_low_at)
    assert c.check("pose", EPOCH + 10 * MS) is None


def test_wall_a_slow_source_clock_within_the_drift_rate_passes():
    """The source's clock runs 0.5 % slow: d falls 5 ms/s; after 200 s it is 1 s below its
    first value, beyond stamp_max_age, but the reference falls with it (stamp_drift 1 %)."""
    c, clock = wall()
    for k in range(20000):
        clock.ns = 5 * S + k * 10 * MS
        assert c.check("joints", int(k * 10 * MS * 0.995)) is None, k
    # a clock faster than the drift rate allows trips stamp_old once it has lost stamp_max_age
    c2, clock2 = wall()
    out = []
    for k in range(2000):
        clock2.ns = 5 * S + k * 10 * MS
        out.append(c2.check("joints", int(k * 10 * MS * 0.9)))
    assert OLD in out and out[:100] == [None] * 100


def test_wall_first_sample_with_a_large_latency_is_reanchored():
    """The first sample came 0.3 s late: the next ones look 0.3 s 'ahead' (stamp_future) until
    they have agreed for stamp_reanchor seconds; then they are the new reference."""
    c, clock = wall()
    c.check("pose", EPOCH - 300 * MS)  # taken 0.3 s before it arrived: its d is 0.3 s low
    out = []
    for k in range(1, 200):
        clock.ns += 10 * MS
        out.append(c.check("pose", EPOCH + k * 10 * MS))
    first_ok = out.index(None)
    assert set(out[:first_ok]) == {FUTURE} and all(r is None for r in out[first_ok:])
    assert 0.95 * CFG.stamp_reanchor <= first_ok * 0.01 <= 1.05 * CFG.stamp_reanchor and c.reanchored == 1


def test_wall_a_flood_of_future_stamps_beside_a_live_source_never_reanchors():
    c, clock = wall()
    for k in range(300):
        clock.ns = 5 * S + k * 10 * MS
        assert c.check("pose", EPOCH + k * 10 * MS) is None
        for j in range(20):  # 2 kHz of +1000 s stamps in between
            assert c.check("pose", EPOCH + 1000 * S + k * 10 * MS + j) == FUTURE
    assert c.reanchored == 0


# ---------------------------------------------------------------- the shipped configs
@pytest.mark.parametrize("name", ["case1", "case2", "case1_aurora", "case2_aurora", "paper_case1", "paper_case2"])
def test_shipped_configs_never_trip_it_in_the_loop(name):
    """The in-process loop's stamps (k dt, with the configured tracker latency and dropouts) for a
    whole insertion: no rejection, the LLC's and HLC's every pose accepted."""
    from graph_helpers import ROOT
    from pbn.config import load_config
    from pbn_sim.tracker import TrackerModel

    cfg = load_config(ROOT / f"config/{name}.yaml")
    sc = cfg.sim
    sim = dataclasses.replace(sc, tracker_dropout=max(sc.tracker_dropout, 0.05))  # and a noisy one's dropouts
    tracker = TrackerModel(sim)
    c = StampCheck(cfg.safety)
    period = int(round(sc.control_period * S))
    pose = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))
    for k in range(int(sc.duration / sc.control_period)):
        if tracker.measure(*pose) is not None:
            assert c.check("pose", k * period) is None
        assert c.check("joints", k * period) is None
    assert c.rejected_total == 0 and tracker.missing > 0
