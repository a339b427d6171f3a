"""`pbn resume`: ask the safety supervisor of a running graph to leave a halt, and report its answer."""

from __future__ import annotations

import os
import sys
import time


def answer_of(m, sent_at: float) -> tuple[int, str] | None:
    """(exit code, text) if the /rosout line `m` is the supervisor's answer to a request first
    sent at `sent_at` (system time, s); None for any other line (latched: old lines come too)."""
    if m.name != "safety" or m.stamp.sec + m.stamp.nanosec * 1e-9 < sent_at - 1.0:
        return None
    if m.msg.startswith("RESUME:"):
        return 0, "[pbn] resumed: the insertion goes on"
    if m.msg.startswith("resume request: not halted"):
        return 0, "[pbn] not halted: nothing to resume"
    if m.msg.startswith("resume request:"):
        return 1, "pbn: error: not resumed: " + m.msg[len("resume request:"):].strip()
    return None


def _supervisor_listens(node, pub, deadline: float) -> bool:
    """Until the supervisor subscribes /pbn/resume (then 0.2 s for the writer to match it)."""
    import rclpy

    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    settle = time.monotonic() + 0.2
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.02)
    return True


def request_key(domain: int | None, key_file: str | None) -> bytes | None:
    """The key that signs the request: --key-file, else $PBN_HALT_KEY / $PBN_HALT_KEY_FILE, else
    the one pbn run left for its domain on this machine (pbn.processes.DomainLock)."""
    from pbn_interfaces_py.authority import KEY_FILE_ENV, load_key

    from .processes import DomainLock

    if key_file:
        return load_key({KEY_FILE_ENV: key_file})
    key = load_key()
    if key is None and domain is not None and DomainLock.DIR.joinpath(f"{domain}.key").exists():
        key = load_key({KEY_FILE_ENV: str(DomainLock.DIR / f"{domain}.key")})
    return key


def _ask(node, pub, state: dict, deadline: float, signer) -> tuple[int, str] | None:
    """Publish the signed request every 0.3 s until the supervisor answers (or `deadline`)."""
    import rclpy

    from pbn_interfaces_py.authority import REQUEST

    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs

    next_send = 0.0
    while time.monotonic() < deadline:
        if "answer" in state:
            return state["answer"]
        if time.monotonic() >= next_send:
            state.setdefault("sent_at", time.time())  # (ROS time of the log stamps: the system clock)
            pub.publish(msgs.msg_class(tp.RESUME)(data=signer.sign(REQUEST, time.time_ns())))
            next_send = time.monotonic() + 0.3
        rclpy.spin_once(node, timeout_sec=0.02)
    return None


def request_resume(domain: int | None, timeout: float, key_file: str | None = None) -> int:
    """Ask the safety supervisor of a running graph to leave a halt (/pbn/resume), and say whether
    it did. The request is repeated every 0.3 s until the supervisor answers in its log (/rosout):
    "RESUME: ..." (granted) or "resume request: ..." (refused, or not halted). A writer that has
    just joined may lose its first samples before the reader has matched it (docs/design.md), so
    a single request could vanish; and the latched /pbn/halt history cannot be the answer, since
    its old samples may arrive late. Returns the exit code: 0 when resumed (or not halted), 1 when refused or
    unanswered within `timeout` s."""
    import secrets

    from pbn_interfaces_py.authority import Signer
    from pbn_interfaces_py.errors import ConfigError

    try:
        key = request_key(domain, key_file)
    except ConfigError as exc:
        print(f"pbn: error: {exc}", file=sys.stderr)
        return 2
    if key is None:
        print(f"pbn: error: no key to sign the request for domain {domain}: run `pbn resume` as the user of "
              "pbn run on its machine, or pass --key-file (the PBN_HALT_KEY_FILE both sides use)", file=sys.stderr)
        return 2
    signer = Signer(key, "pbn_resume-" + secrets.token_hex(4))  # (one sender per request: its own sequence)
    if domain is not None:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # as pbn run's graph
    import rclpy

    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs

    rclpy.init()
    try:
        node = rclpy.create_node("pbn_resume")
        pub = node.create_publisher(msgs.msg_class(tp.RESUME), tp.RESUME.name, msgs.qos(tp.RESUME))
        state: dict = {}

        def on_log(m) -> None:  # the supervisor's answer: a line logged after our first request
            if "sent_at" in state and "answer" not in state and (a := answer_of(m, state["sent_at"])):
                state["answer"] = a

        node.create_subscription(msgs.msg_class(tp.ROSOUT), tp.ROSOUT.name, on_log, msgs.qos(tp.ROSOUT))
        deadline = time.monotonic() + timeout
        where = f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}"
        if not _supervisor_listens(node, pub, deadline):
            print(f"pbn: error: no safety supervisor subscribes {tp.RESUME.name} on {where} "
                  "(is the graph running? pass --domain)", file=sys.stderr)
            return 1
        got = _ask(node, pub, state, deadline, signer)
        if got is not None:
            print(got[1], file=sys.stderr if got[0] else sys.stdout)
            return got[0]
        print(f"pbn: error: no answer from the safety supervisor within {timeout:g} s on {where} "
              "(see its /diagnostics and log)", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
