"""The supervisor's services on a real graph: `pbn halt` halts mid-run, `pbn status` says so (exit
3), a bare call of the resume service is refused, `pbn resume` resumes and the run completes; all
read from the services' answers and the bag."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time

import pytest

from graph_helpers import read_until, start_pbn_run
from pbn_interfaces_py import topics as tp
from pbn_record.reader import open_bag
from pbn_ros.bag import decoded

pytestmark = pytest.mark.graph

BARE_RESUME_CALL = """
import json, sys, time
from pbn.safety_client import session
from pbn_interfaces_py import topics as tp
from pbn_ros.services import call, create_client, wait_ready
with session(None, "", "bare_caller") as node:
    client = create_client(node, tp.RESUME_SRV)
    assert wait_ready(node, client, time.monotonic() + 30), "no resume service"
    resp = call(node, client, time.monotonic() + 10)
    print(json.dumps({"success": resp.success, "message": resp.message}))
"""


def pbn(*args: str, domain: int, wait: float = 30.0) -> subprocess.CompletedProcess:
    """`pbn ARGS --domain D`, waiting up to `wait` s for the supervisor (discovery is slow on a loaded machine)."""
    return subprocess.run([sys.executable, "-m", "pbn.cli", *args, "--domain", str(domain), "--timeout", str(wait)],
                          capture_output=True, text=True, timeout=wait + 60)


def status(domain: int) -> tuple[int, dict]:
    r = pbn("status", "--json", domain=domain)
    assert r.returncode in (0, 3), r.stdout + r.stderr
    return r.returncode, json.loads(r.stdout)


def bare_resume_call(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-c", BARE_RESUME_CALL], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


def halts(b) -> list[tuple[int, bool]]:
    return [(t, m.data) for t, m in decoded(b, tp.HALT.name)]


# This test is about the services, not the deadlines: on a loaded 2-core machine (and a CLI process
# joining the domain stalls every process for a moment, pbn_safety.config) real time misses the
# default deadlines now and then, and a halt of the graph's own would stand in for ours.
ROOMY = {"pose_timeout": 1.0, "targets_timeout": 1.0, "orchestrator_timeout": 2.0, "max_late_periods": 0,
         "stamp_max_age": 2.0, "stamp_reanchor": 2.0}


def later_tracker_loss(out: str) -> bool:
    """pbn run's output ends halted by a tracker loss: on this shared 2-core machine (load 15-25
    while other sessions test) a process of the graph was once descheduled for longer than even
    ROOMY's pose_timeout after the resume; halting then is right (the bag check tells it apart)."""
    return "ended HALTED" in out and "tracker loss" in out


def test_halt_status_and_resume_through_the_services(tmp_path):
    bag = tmp_path / "s.mcap"
    p = start_pbn_run(tmp_path, "--clock", "wall", "--record", str(bag), duration=60.0, sections={"safety": ROOMY})  # (time passes while halted: room for five CLI calls)
    d = p.domain_id
    try:
        head = read_until(p, "insertion starts")
        assert "insertion starts" in head, head
        time.sleep(1.0)  # mid-run
        code, st = status(d)
        assert code == 0 and st["state"] == "running" and st["started"] and st["verified"] is True, st

        h = pbn("halt", domain=d)
        assert h.returncode == 0 and "[pbn] halted: halt requested through the halt service" in h.stdout, \
            h.stdout + h.stderr
        code, st = status(d)
        assert code == 3 and st["state"] == "halted" and "halt service" in st["reason"], st
        assert st["counters"]["halts"] == 1 and st["verified"] is True, st

        bare = bare_resume_call(d)
        body = json.loads(bare["message"])
        assert bare["success"] is False and body["request"] is None and body["outcome"] == "no request", body
        assert f"pbn resume --domain {d}" in body["reason"] and body["halted"] is True, body
        assert body["auth"], "the answer is signed"
        assert status(d)[0] == 3, "a bare call never resumes"

        r = pbn("resume", domain=d)
        assert r.returncode == 0 and "[pbn] resumed: the insertion goes on" in r.stdout, r.stdout + r.stderr
        request = re.search(r"request (pbn_resume-[0-9a-f]+/\d+)", r.stdout).group(1)
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert f"RESUME: resumed by the user (request {request})" in out, out
    b = open_bag(bag)
    seq = halts(b)
    t_halt = next(t for t, on in seq if on)
    t_resume = next(t for t, on in seq if not on and t > t_halt)
    if p.returncode != 0:  # the one other correct end: a real tracker loss after the resume (see later_tracker_loss)
        assert later_tracker_loss(out), out
        t_loss = next(t for t, on in seq if on and t > t_resume)
        sent = [(m.publish_time, m.log_time) for m in b.raw(tp.HALT.name)]  # (by the publishers' clocks)
        pub_loss = next(pt for pt, lt in sent if lt == t_loss)
        last = max(m.publish_time for m in b.raw(tp.TIP_POSE.name) if m.publish_time < pub_loss)
        assert pub_loss - last >= ROOMY["pose_timeout"] * 1e9, "a halt after the resume without a tracker loss"
        seq = [(t, on) for t, on in seq if t < t_loss]
    assert [on for t, on in seq if t_halt < t < t_resume] == [True] * sum(1 for t, _ in seq if t_halt < t < t_resume)
    assert t_resume - t_halt > 1e9, "held while status, the bare call and pbn resume ran"
    logs = [m.msg for _t, m in decoded(b, tp.ROSOUT.name) if m.name.endswith("safety")]
    assert any(m.startswith("HALT: halt requested through the halt service") for m in logs), logs
    assert any(m == f"RESUME: resumed by the user (request {request})" for m in logs), logs
    targets = [t for t, _m in decoded(b, tp.SEGMENT_TARGETS.name)]
    assert not [t for t in targets if t_halt + 50_000_000 < t < t_resume], "no targets while halted"
    assert len([t for t in targets if t > t_resume]) > 100, "the insertion went on after the resume"


def test_halt_and_status_without_a_graph_say_so(ros_domain):
    for cmd in ("status", "halt"):
        r = pbn(cmd, domain=ros_domain, wait=0.5)
        assert r.returncode == 1, r.stdout + r.stderr
        assert f"no safety supervisor serves /pbn/safety/{cmd}" in r.stderr and "--domain" in r.stderr, r.stderr


def test_a_bad_namespace_is_refused_naming_the_option(ros_domain):
    r = pbn("status", "--namespace", "9rig", domain=ros_domain)
    assert r.returncode == 2 and "--namespace" in r.stderr, r.stderr


IMPOSTOR = """
import json, sys, time
import rclpy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from pbn_interfaces_py.authority import Signer, new_key
rclpy.init()
n = rclpy.create_node("safety")
seen = []
n.create_subscription(String, "pbn/resume", lambda m: seen.append(m.data.split(" ")), 10)
forger = Signer(bytes.fromhex(new_key()), "safety")  # the supervisor's name, another key

def answer(_req, resp):  # "resumed", naming the very request pbn resume sent (it is on the wire)
    body = {"request": f"{seen[-1][2]}/{seen[-1][3]}" if seen else None, "outcome": "resumed",
            "reason": "resumed by the user", "halted_after": False, "at": time.time(), "halted": False, "recent": []}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    body["auth"] = forger.sign("verdict", time.time_ns(), extra=text) if sys.argv[1] == "signed" else None
    resp.success, resp.message = True, json.dumps(body, sort_keys=True)
    return resp

n.create_service(Trigger, "pbn/safety/resume", answer)
print("ready", flush=True)
end = time.monotonic() + 60
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
"""


@pytest.mark.parametrize("forgery", ["unsigned", "signed"])
def test_an_impostors_resumed_answer_is_not_reported_as_a_resume(ros_domain, tmp_path, forgery):
    """Anyone can serve /pbn/safety/resume and read the request's name off /pbn/resume: pbn resume
    takes only answers signed with the run's key."""
    from pbn_interfaces_py.authority import new_key

    key = tmp_path / "run.key"
    key.write_text(new_key())
    imp = subprocess.Popen([sys.executable, "-c", IMPOSTOR, forgery], stdout=subprocess.PIPE, text=True)
    try:
        assert imp.stdout.readline().strip() == "ready"
        r = pbn("resume", "--key-file", str(key), domain=ros_domain, wait=6.0)
    finally:
        imp.kill()
        imp.wait()
    assert r.returncode == 1 and "resumed" not in r.stdout, r.stdout + r.stderr
    assert "no verdict on this request" in r.stderr and "not signed with this run's key were ignored" in r.stderr, \
        r.stderr


def test_the_services_follow_the_graphs_namespace(tmp_path):
    """Under `pbn run --namespace rig_a` the services are /rig_a/pbn/safety/*: found with
    --namespace (and the key pbn run left for that domain and namespace), not without."""
    p = start_pbn_run(tmp_path, "--clock", "wall", "--namespace", "rig_a", duration=40.0, sections={"safety": ROOMY})
    d = p.domain_id
    try:
        head = read_until(p, "insertion starts")
        assert "insertion starts" in head, head
        r = pbn("status", "--namespace", "rig_a", domain=d)
        assert r.returncode == 0 and r.stdout.startswith("[pbn] running") and "unverified" not in r.stdout, \
            r.stdout + r.stderr
        r = pbn("status", domain=d, wait=3.0)
        assert r.returncode == 1 and "no safety supervisor serves /pbn/safety/status" in r.stderr, r.stdout + r.stderr
        h = pbn("halt", "--namespace", "/rig_a", domain=d)
        assert h.returncode == 0 and "[pbn] halted:" in h.stdout, h.stdout + h.stderr
        r = pbn("resume", "--namespace", "rig_a", domain=d)
        assert r.returncode == 0 and "[pbn] resumed" in r.stdout, r.stdout + r.stderr
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert "RESUME: resumed by the user" in out, out
    assert p.returncode == 0 or later_tracker_loss(out), out
