"""The command line's session with a running graph's safety supervisor (`pbn halt|status|resume`).

One short-lived rclpy node on the graph's domain (and namespace), localhost discovery as pbn run's
graph, that calls the supervisor's std_srvs services (pbn_ros.services) and reads their signed
answers (pbn_safety.answers). The run's key, when this machine has it, tells the supervisor's
answers from an impostor's: the domain is unauthenticated, anyone could serve the same names.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from dataclasses import dataclass

from pbn_interfaces_py.errors import ConfigError


def request_key(domain: int | None, key_file: str | None, namespace: str = "") -> bytes | None:
    """The run's key: --key-file, else $PBN_HALT_KEY / $PBN_HALT_KEY_FILE, else the one the pbn run
    of (domain, namespace) left on this machine (pbn.processes.key_file_for). ConfigError for a bad one."""
    from pbn_interfaces_py.authority import KEY_FILE_ENV, load_key

    from .processes import key_file_for

    if key_file:
        return load_key({KEY_FILE_ENV: key_file})
    key = load_key()
    if key is None and domain is not None and key_file_for(domain, namespace).exists():
        key = load_key({KEY_FILE_ENV: str(key_file_for(domain, namespace))})
    return key


def namespace_of(namespace: str | None) -> str:
    """The graph's namespace in ROS's absolute form ('' for none); ConfigError naming --namespace."""
    from pbn_interfaces_py.namespace import validate_namespace

    return validate_namespace(namespace or "", "--namespace")


def where(namespace: str) -> str:
    """The graph looked for, as a message says it."""
    return f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}" + (f", namespace {namespace}" if namespace else "")


@contextmanager
def session(domain: int | None, namespace: str, name: str):
    """An rclpy node `name` in `namespace` on `domain` (default: the environment's), shut down at the end."""
    if domain is not None:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # as pbn run's graph
    import rclpy

    rclpy.init()
    try:
        yield rclpy.create_node(name, namespace=namespace or "/")
    finally:
        rclpy.try_shutdown()


@dataclass(frozen=True)
class Answer:
    success: bool
    body: dict          # the answer's JSON object, without its `auth`
    verified: bool | None  # signed by the run's supervisor; None without the key (not checked)


def ask(node, client, deadline: float, verifier) -> tuple[Answer | None, int]:
    """Call the service until an answer that is the supervisor's (verified, or unchecked without a
    key) or `deadline`: (that answer or None, how many answers failed the signature check)."""
    from pbn_ros.services import call
    from pbn_safety.answers import unseal

    forged = 0
    while time.monotonic() < deadline:
        resp = call(node, client, min(deadline, time.monotonic() + 1.0))
        if resp is None:
            continue
        read = unseal(resp.message, verifier, time.time_ns())
        if read.body is not None and read.verified is not False:
            return Answer(bool(resp.success), read.body, read.verified), forged
        forged += 1
        time.sleep(0.05)
    return None, forged


def unverified_note(answer: Answer) -> str:
    return "" if answer.verified else " (unverified: no run key on this machine to check the answer; --key-file)"


def forged_note(forged: int) -> str:
    return (f"; {forged} answer(s) not signed with this run's key were ignored (a supervisor without the key, "
            "or an impostor on the domain)" if forged else "")


def safe_key(domain: int | None, key_file: str | None, namespace: str = "") -> tuple[bytes | None, str | None]:
    """(key, None), or (None, the error's text) for a key file that is not usable."""
    try:
        return request_key(domain, key_file, namespace), None
    except ConfigError as exc:
        return None, str(exc)
