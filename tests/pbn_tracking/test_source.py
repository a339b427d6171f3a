"""Repeat / stale / bad-frame bookkeeping and the OpenIGTLink poller with a fake pyigtl client."""

import math
from types import SimpleNamespace

import numpy as np

from pbn_tracking.config import IGTLConfig, TrackerSourceConfig
from pbn_tracking.igtl_source import IGTLPoller
from pbn_tracking.source import SourceCore

MS = 1_000_000


def T_at(x):
    T = np.eye(4)
    T[0, 3] = x
    return T


def test_repeats_bad_frames_and_dropouts_are_counted():
    core = SourceCore(TrackerSourceConfig(stale_after=0.1), 0)
    assert core.sample(1, T_at(1.0), 10 * MS, 10 * MS)[0] == (1.0, 0.0, 0.0)
    assert core.sample(1, T_at(1.0), 20 * MS, 20 * MS) is None          # same key: repeat
    assert core.sample(2, T_at(2.0), 10 * MS, 30 * MS) is None          # stamp not increasing
    bad = T_at(0.0)
    bad[1, 1] = math.nan
    assert core.sample(3, bad, 40 * MS, 40 * MS) is None
    core.missing(50 * MS)
    assert core.dropouts == 0 and core.dropped == 0                   # not stale yet (10 ms < 100 ms ... 40 ms)
    for t in range(120, 200, 10):
        core.idle(t * MS)
    assert core.dropouts == 1 and core.dropped == 8 and core.stale
    assert core.status()[0] == 1
    assert core.sample(4, T_at(4.0), 200 * MS, 200 * MS) is not None
    assert not core.stale and core.status()[0] == 0
    v = core.values()
    assert v["repeats"] == 2 and v["bad_frames"] == 2 and v["bad_frames nan"] == 1 and v["bad_frames missing"] == 1
    assert v["published"] == 2 and v["received"] == 5


class FakeClient:
    made = []

    def __init__(self):
        self.inbox = {}
        self.stopped = False
        FakeClient.made.append(self)

    def get_latest_messages(self):
        out, self.inbox = list(self.inbox.values()), {}
        return out

    def put(self, device, x, ts, kind="TRANSFORM"):
        self.inbox[device] = SimpleNamespace(device_name=device, matrix=T_at(x), timestamp=ts, message_type=kind)

    def is_connected(self):
        return not self.stopped

    def stop(self):
        self.stopped = True


def test_igtl_poller_publishes_new_frames_once_and_reconnects():
    FakeClient.made = []
    cfg = IGTLConfig(device="Needle", reconnect_after=0.5)
    poller = IGTLPoller(cfg, SourceCore(TrackerSourceConfig(stale_after=0.1), 0), FakeClient, 0)
    c = FakeClient.made[-1]
    c.put("Needle", 1.0, 100.0)
    c.put("Other", 9.0, 100.0)
    p, R, stamp = poller.poll(10 * MS)
    assert p == (1.0, 0.0, 0.0) and stamp == 10 * MS
    assert poller.poll(20 * MS) is None                      # nothing new
    c.put("Needle", 1.0, 100.0)                              # the same message again (a re-send)
    assert poller.poll(30 * MS) is None and poller.core.repeats == 1
    c.put("Needle", 2.0, 100.02)
    assert poller.poll(40 * MS)[0] == (2.0, 0.0, 0.0)
    c.put("Needle", 2.0, 100.03, kind="STATUS")
    assert poller.poll(50 * MS) is None and poller.other_messages == 1
    for t in range(60, 700, 10):                             # the server went quiet
        assert poller.poll(t * MS) is None
    assert poller.reconnects == 1 and c.stopped and FakeClient.made[-1] is not c
    assert poller.core.dropouts == 1 and poller.core.dropped > 40
    FakeClient.made[-1].put("Needle", 3.0, 101.0)
    assert poller.poll(700 * MS)[0] == (3.0, 0.0, 0.0)


def test_igtl_message_stamps():
    FakeClient.made = []
    poller = IGTLPoller(IGTLConfig(device="N", stamp="message"), SourceCore(TrackerSourceConfig(), 0), FakeClient, 0)
    FakeClient.made[-1].put("N", 1.0, 1700000000.25)
    assert abs(poller.poll(5 * MS)[2] - 1700000000250000000) < 1000  # float seconds, as pyigtl keeps them


def test_insertion_time_base_stamps_since_the_start_and_nothing_before_it():
    """tracking.time_base: insertion. ROS-clock stamps (reception) become the time since the
    /pbn/start reception, as the driver's; before it, and for samples taken before it, None."""
    from pbn_tracking.source import InsertionTime

    EPOCH = 1_700_000_000 * 1_000_000_000  # a ROS clock (epoch) value
    tb = InsertionTime(latency_ns=2 * MS)
    assert tb.stamp(EPOCH - 2 * MS, EPOCH) is None  # not started: nothing to publish
    tb.start(EPOCH + 1 * MS)
    assert tb.stamp(EPOCH + 1 * MS - 2 * MS, EPOCH + 1 * MS) is None  # sampled before the start
    # (the offset was fixed by that sample: for reception stamps it is the start itself)
    assert tb.offset_ns == EPOCH + 1 * MS
    assert tb.stamp(EPOCH + 11 * MS - 2 * MS, EPOCH + 11 * MS) == 8 * MS
    tb.start(EPOCH + 500 * MS)  # a second /pbn/start (transient local, re-delivered) changes nothing
    assert tb.stamp(EPOCH + 21 * MS - 2 * MS, EPOCH + 21 * MS) == 18 * MS


def test_insertion_time_base_maps_a_senders_own_clock():
    """igtl.stamp: message with an unsynchronised sender (PLUS's clock, a rig's): the first sample
    after the start fixes the offset (its age = the latency), later ones keep the sender's spacing."""
    from pbn_tracking.source import InsertionTime

    tb = InsertionTime(latency_ns=0)
    ros0 = 1_700_000_000 * 1_000_000_000
    tb.start(ros0)
    sender = 42 * 1_000_000_000  # s since the sender booted
    assert tb.stamp(sender, ros0 + 30 * MS) == 30 * MS
    assert tb.stamp(sender + 10 * MS, ros0 + 43 * MS) == 40 * MS  # the sender's 10 ms, not the 13 ms of transport
