"""`pbn resume`: ask the safety supervisor of a running graph to leave a halt, and report its verdict.

The domain is unauthenticated, so what resumes is a request signed with the run's key, published
on /pbn/resume (std_msgs/String); a call of the resume service carries nothing that could be
signed. The verdict comes back from the resume service (/pbn/safety/resume), which answers what
the latest signed requests got, each named `<sender>/<seq>` (pbn_safety.verdicts): this command
signs as a sender of its own, so it never takes an older verdict, or another user's, for its own.
The answer is itself signed by the supervisor (pbn_safety.answers), so an impostor serving the
same name cannot make it report a resume.
"""

from __future__ import annotations

import secrets
import sys
import time

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError

from . import safety_client as sc
from .safety_client import request_key

RESEND_S = 0.3  # a request is repeated this often until a verdict on one of them comes back


def _listening(node, pub, client, deadline: float) -> bool:
    """Until the supervisor subscribes /pbn/resume and serves its resume service (then 0.2 s for
    our writer to match its reader: DDS drops what a writer sends before that)."""
    import rclpy

    from pbn_ros.services import wait_ready

    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    if not wait_ready(node, client, deadline):
        return False
    settle = time.monotonic() + 0.2
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.02)
    return True


def report(verdict: dict | None) -> tuple[int, str]:
    """(exit code, text) of the verdict this command's requests got (pbn_safety.answers.conclusion)."""
    from pbn_safety.verdicts import GRANTED, NOT_HALTED

    outcome = verdict.get("outcome")
    if outcome == GRANTED:
        return 0, f"[pbn] resumed: the insertion goes on (request {verdict['request']})"
    if outcome == NOT_HALTED:
        return 0, "[pbn] not halted: nothing to resume"
    return 1, f"pbn: error: not resumed: {verdict.get('reason', '?')} (request {verdict.get('request')})"


def _exchange(node, pub, client, signer, verifier, deadline: float):
    """Publish a signed request every RESEND_S and read the resume service between them, until a
    verified verdict on one of ours: (that conclusion or None, the last unverified answer's
    reason or None, how many answers failed the signature check)."""
    from pbn_interfaces_py.authority import REQUEST
    from pbn_ros import msgs
    from pbn_ros.services import call
    from pbn_safety.answers import conclusion, unseal, verdicts_of

    String = msgs.msg_class(tp.RESUME)
    unverified, forged, next_send = None, 0, 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_send:
            pub.publish(String(data=signer.sign(REQUEST, time.time_ns())))
            next_send = time.monotonic() + RESEND_S
        resp = call(node, client, min(deadline, next_send))
        if resp is None:
            continue
        read = unseal(resp.message, verifier, time.time_ns())
        if not read.verified:
            forged += 1
            unverified = (read.body or {}).get("reason", unverified)
            continue
        got = conclusion(verdicts_of(read.body, signer.sender))
        if got is not None:
            return got, unverified, forged
        time.sleep(max(0.0, min(0.05, deadline - time.monotonic())))
    return None, unverified, forged


def request_resume(domain: int | None, timeout: float, key_file: str | None = None,
                   namespace: str | None = None) -> int:
    """Ask the safety supervisor of a running graph (on `domain`, under `namespace`) to leave a
    halt, and say what it decided. Returns the exit code: 0 resumed (or not halted), 1 refused or
    no verdict within `timeout` s, 2 no usable key or a bad namespace."""
    from pbn_interfaces_py.authority import Signer, Verifier
    from pbn_interfaces_py.namespace import endpoint_name
    from pbn_ros import msgs
    from pbn_ros.services import create_client

    try:
        ns = sc.namespace_of(namespace)
        key = request_key(domain, key_file, ns)
    except ConfigError as exc:
        print(f"pbn: error: {exc}", file=sys.stderr)
        return 2
    if key is None:
        print(f"pbn: error: no key to sign the request for domain {domain}: run `pbn resume` as the user of "
              "pbn run on its machine, or pass --key-file (the PBN_HALT_KEY_FILE both sides use)", file=sys.stderr)
        return 2
    signer = Signer(key, "pbn_resume-" + secrets.token_hex(4))  # (one sender per invocation: its own sequence)
    with sc.session(domain, ns, "pbn_resume") as node:
        pub = node.create_publisher(msgs.msg_class(tp.RESUME), endpoint_name(tp.RESUME.name), msgs.qos(tp.RESUME))
        client = create_client(node, tp.RESUME_SRV)
        deadline = time.monotonic() + timeout
        if not _listening(node, pub, client, deadline):
            print(f"pbn: error: no safety supervisor subscribes {tp.RESUME.name} and serves {tp.RESUME_SRV.name} on "
                  f"{sc.where(ns)} (is the graph running? pass --domain, and --namespace for a graph under one)",
                  file=sys.stderr)
            return 1
        got, unverified, forged = _exchange(node, pub, client, signer, Verifier(key), deadline)
    if got is not None:
        code, text = report(got)
        print(text + sc.forged_note(forged), file=sys.stderr if code else sys.stdout)
        return code
    said = f": an unverified answer said: {unverified}" if unverified else ""
    print(f"pbn: error: no verdict on this request from the safety supervisor within {timeout:g} s on "
          f"{sc.where(ns)}{said}{sc.forged_note(forged)} (see its /diagnostics and log)", file=sys.stderr)
    return 1
