"""Live parameters through the real graph (`pbn run --record`): a gain set mid-run through the
node's /set_parameters service takes effect (the run's metrics leave the untouched run's), the bag
keeps the change (/parameter_events, and the step it took effect at on /rosout), `pbn replay`
applies it at the same step (bit for bit), and out-of-range or read-only sets are refused with
their reason while the run goes on."""

from __future__ import annotations

import json
import os
import threading
import time

import numpy as np
import pytest

from graph_helpers import read_until, start_pbn_run

pytestmark = pytest.mark.graph

DURATION = 8.0
KB_AT, KP_AT = 3.0, 5.0  # s of sim time after which the test sets hlc.kb, then llc.kp


class GraphClient:
    """An rclpy node of the test on the run's domain, spun on a thread: parameter sets and the
    stamp of the latest /pbn/tracking_error (the step the run is at)."""

    def __init__(self, domain: int, nodes=("hlc", "llc")):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from pbn_interfaces_py import topics as tp
        from pbn_ros import msgs

        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("live_params_test", context=self.ctx)
        self.stamp = 0.0
        self.node.create_subscription(msgs.msg_class(tp.TRACKING_ERROR), tp.TRACKING_ERROR.name, self._on_error,
                                      msgs.qos(tp.TRACKING_ERROR, subscription=True))
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        # one client per node, matched before the insertion starts: a client made at the moment of
        # a set took seconds to discover its service on a loaded machine, and the set landed late
        from rcl_interfaces.srv import SetParameters

        self.clients = {n: self.node.create_client(SetParameters, f"/{n}/set_parameters") for n in nodes}
        for n, cli in self.clients.items():
            assert cli.wait_for_service(timeout_sec=120.0), f"/{n}/set_parameters"

    def _spin(self) -> None:
        while self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context went down under the spin at close()
                return

    def _on_error(self, msg) -> None:
        self.stamp = max(self.stamp, msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    def wait_stamp(self, t: float, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while self.stamp < t:
            assert time.monotonic() < deadline, f"the run did not reach t = {t} s (at {self.stamp} s)"
            time.sleep(0.005)

    def set(self, node: str, name: str, value):
        """The SetParametersResult of one parameter set through /<node>/set_parameters (the
        service `ros2 param set` calls)."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        fut = self.clients[node].call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
        deadline = time.monotonic() + 60.0
        while not fut.done():
            assert time.monotonic() < deadline, f"no answer from /{node}/set_parameters"
            time.sleep(0.002)
        (res,) = fut.result().results
        return res

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(5.0)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """An 8 s Case 1 graph run, recorded, with hlc.kb set to 1.0 after 3 s and llc.kp to 200 after 5 s
    (and two refused sets before), next to the untouched in-process loop of the same config."""
    tmp = tmp_path_factory.mktemp("live")
    bag = tmp / "live.mcap"
    env = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    p = start_pbn_run(tmp, "--record", str(bag), duration=DURATION)
    client, head = None, ""
    refused = {}
    try:
        client = GraphClient(p.domain_id)  # (the nodes serve their parameters before the insertion starts)
        head = read_until(p, "insertion starts", timeout=120.0)
        refused["range"] = client.set("hlc", "hlc.kb", -1.0)
        refused["read_only"] = client.set("hlc", "hlc.saturate", False)
        refused["structure"] = client.set("llc", "llc.n_rbf", 5)
        client.wait_stamp(KB_AT)
        kb = client.set("hlc", "hlc.kb", 1.0)
        client.wait_stamp(KP_AT)
        kp = client.set("llc", "llc.kp", 200.0)
        out, _ = p.communicate(timeout=180)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        if client is not None:
            client.close()
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    text = head + out
    assert p.returncode == 0, text
    from pbn.config import load_config
    from pbn.loop import run
    from pbn.metrics import compute_metrics

    untouched = compute_metrics(run(load_config(tmp / "cfg.yaml")))
    return {"bag": bag, "text": text, "refused": refused, "kb": kb, "kp": kp, "untouched": untouched,
            "metrics": json.loads((tmp / "out" / "metrics.json").read_text())}


def test_a_gain_set_mid_run_is_accepted_and_changes_the_runs_metrics(live_run):
    assert live_run["kb"].successful, live_run["kb"].reason
    assert live_run["kp"].successful, live_run["kp"].reason
    g, u = live_run["metrics"], live_run["untouched"]
    assert g["graph"]["control_steps"] == round(DURATION * 100)  # no step lost to the changes
    # the untouched graph equals the in-process loop to 1e-6 mm (tests/pbn/test_graph.py): a change
    # that did nothing would leave the final error there; kb 0.17 -> 1 changes the angle loop visibly
    assert abs(g["position_error_mm"]["final"] - u["position_error_mm"]["final"]) > 1e-3, (g, u)


def test_out_of_range_and_read_only_sets_are_refused_with_their_reason(live_run):
    r = live_run["refused"]
    assert not r["range"].successful and "hlc.kb" in r["range"].reason and "0 < value 1/s" in r["range"].reason
    assert not r["read_only"].successful and "hlc.saturate is read-only" in r["read_only"].reason
    assert not r["structure"].successful and "llc.n_rbf is read-only" in r["structure"].reason


def test_the_bag_records_each_change_and_the_step_it_took_effect_at(live_run):
    from pbn.replay import live_changes
    from pbn_interfaces_py import topics as tp
    from pbn_record.reader import open_bag
    from pbn_ros.bag import decoded

    bag = open_bag(live_run["bag"])
    changed = [(ev.node, p.name, p.value.double_value) for _, ev in decoded(bag, tp.PARAMETER_EVENTS.name)
               for p in ev.changed_parameters]
    assert changed == [("/hlc", "hlc.kb", 1.0), ("/llc", "llc.kp", 200.0)]  # the refused sets are not there
    recs = live_changes(bag)
    assert [(r["section"], r["values"]) for r in recs] == [("hlc", {"kb": 1.0}), ("llc", {"kp": 200.0})]
    assert KB_AT * 1e9 <= recs[0]["ns"] <= recs[1]["ns"] and KP_AT * 1e9 <= recs[1]["ns"] <= DURATION * 1e9
    logs = [m.msg for _, m in decoded(bag, tp.ROSOUT.name)]
    from graph_helpers import ROOT
    from pbn.config import load_config

    shipped = load_config(ROOT / "config/case1.yaml")  # what the graph ran (start_pbn_run's config)
    assert any(f"hlc.kb {shipped.hlc.kb!r} -> 1.0" in line for line in logs), logs  # the log names old -> new
    assert any(f"llc.kp {shipped.llc.kp!r} -> 200.0" in line for line in logs), logs


def test_replay_applies_the_changes_at_the_same_step_bit_for_bit(live_run):
    from pbn.replay import COMPARED, recompute, replay_bag
    from pbn_record.reader import open_bag

    res = replay_bag(live_run["bag"])
    s = res.summary
    assert len(s["live_changes"]) == 2 and s["counters"]["live_changes_applied"] == 2
    assert any("replayed 2 live parameter change(s)" in n for n in s["notes"])
    for t in COMPARED:
        assert s["topics"][t.name]["max_abs_diff"] == 0.0, (t.name, s["topics"][t.name])
        assert res.recorded[t.name] == res.replayed[t.name]
    # without the changes the replay agrees up to the step of the first one, and not after it
    first = s["live_changes"][0]["ns"]
    bare, _ = recompute(open_bag(live_run["bag"]), res.config, res.pairing, [])
    cmd = "/pbn/command_ref"
    before = [ns for ns in res.recorded[cmd] if ns < first]
    after = [ns for ns in res.recorded[cmd] if ns >= first]
    assert before and all(bare[cmd][ns] == res.recorded[cmd][ns] for ns in before)
    assert np.max([abs(np.subtract(bare[cmd][ns], res.recorded[cmd][ns])).max() for ns in after]) > 1e-6
    assert bare[cmd][first] != res.recorded[cmd][first]  # the change acted at exactly that step


def test_replay_says_when_it_runs_the_initial_parameters(live_run, tmp_path):
    from pbn.config import load_config
    from pbn.replay import replay_bag
    from test_replay import _without  # a copy of a bag without some topics

    # with --config: the given parameters throughout, the bag's changes named and not applied
    res = replay_bag(live_run["bag"], cfg=load_config(live_run["bag"].parent / "cfg.yaml"))
    s = res.summary
    assert s["config_source"] == "--config" and s["live_changes"] == [] and s["counters"]["live_changes_applied"] == 0
    assert any("2 live parameter change(s); with --config" in n and "does not apply them" in n for n in s["notes"])
    assert s["topics"]["/pbn/command_ref"]["max_abs_diff"] > 0.0  # so it differs from the run after the change
    # a bag with the changes on /parameter_events but without /rosout cannot place them: it says so
    thin = _without(live_run["bag"], tmp_path / "no_rosout.mcap", {"/rosout"})
    s = replay_bag(thin).summary
    assert any("/parameter_events shows 2 live parameter change(s)" in n and "initial parameters" in n
               for n in s["notes"]), s["notes"]
    assert s["topics"]["/pbn/command_ref"]["max_abs_diff"] > 0.0
