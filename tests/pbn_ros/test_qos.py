"""QoS of the contract (issue 17, the flood): the controllers' input subscriptions keep the last
CONTROL_DEPTH samples; every publisher and the sinks (recorder, pbn run's monitor) keep all."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_ros import node as pnode

CONTROLLER_INPUTS = (tp.JOINT_STATES, tp.TIP_POSE, tp.TIP_STATE, tp.COMMAND_REF, tp.OFFSET_CMD)


class FakeNode:
    """Records the QoS profiles a helper asks rclpy for."""

    context = None

    def __init__(self):
        self.subs, self.pubs = {}, {}

    def get_name(self):
        return "fake"

    def create_subscription(self, cls, name, callback, qos):
        self.subs["/" + name.lstrip("/")] = qos  # (a relative name resolves so in a node without a namespace)

    def create_publisher(self, cls, name, qos):
        self.pubs["/" + name.lstrip("/")] = qos


def test_the_controllers_input_subscriptions_keep_the_last_samples():
    n = FakeNode()
    for t in CONTROLLER_INPUTS:
        pnode.subscription(n, t, lambda m: None)
        q = n.subs[t.name]
        assert (q.history, q.depth, q.reliability) == (HistoryPolicy.KEEP_LAST, tp.CONTROL_DEPTH,
                                                       ReliabilityPolicy.RELIABLE), t.name
    # lockstep has at most a step and its re-send of a topic in flight: the depth loses nothing
    assert tp.CONTROL_DEPTH >= 2


def test_bounded_topics_keep_the_last_samples_on_every_side():
    """/pbn/authority carries tokens, not data: a frozen reader must never block its writer."""
    assert tp.AUTHORITY.bounded > 0
    n = FakeNode()
    pnode.subscription(n, tp.AUTHORITY, lambda m: None)
    pnode.publisher(n, tp.AUTHORITY)
    for q in (n.subs[tp.AUTHORITY.name], n.pubs[tp.AUTHORITY.name], msgs.qos(tp.AUTHORITY)):
        assert q.history == HistoryPolicy.KEEP_LAST and q.depth == tp.AUTHORITY.bounded


def test_other_subscriptions_and_every_publisher_keep_all():
    n = FakeNode()
    for t in tp.ALL + tp.RECORDED_EXTRA:
        if t.bounded:
            continue
        if t not in CONTROLLER_INPUTS:
            pnode.subscription(n, t, lambda m: None)
            assert n.subs[t.name].history == HistoryPolicy.KEEP_ALL, t.name
        pnode.publisher(n, t)
        assert n.pubs[t.name].history == HistoryPolicy.KEEP_ALL, t.name
        want = DurabilityPolicy.TRANSIENT_LOCAL if t.latched else DurabilityPolicy.VOLATILE
        assert n.pubs[t.name].durability == want


def test_the_sinks_keep_all():
    """The recorder's contract profiles and the monitor's (its rows and /diagnostics) are keep-all."""
    from pbn_record.node import CONTRACT, RecorderNode

    for name in CONTRACT:
        if not CONTRACT[name].bounded:
            assert RecorderNode._qos(None, name).history == HistoryPolicy.KEEP_ALL, name
    import inspect

    from pbn import monitor
    for t in monitor.ROW_TOPICS.values():
        assert msgs.qos(t).history == HistoryPolicy.KEEP_ALL, t.name
    src = inspect.getsource(monitor)
    assert "subscription=True" not in src and "KEEP_LAST" not in src
    assert msgs.qos(tp.DIAGNOSTICS, subscription=True).history == HistoryPolicy.KEEP_ALL
