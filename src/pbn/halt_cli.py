"""`pbn halt` and `pbn status`: the safety supervisor's halt and status services, from the command line.

`pbn halt` stops the rig now (anyone may: stopping is always allowed); the halt holds until a
signed `pbn resume`. `pbn status` says whether the graph is running or halted, why and since when.
Exit codes: halt 0 halted; status 0 running, 3 halted; both 1 when no supervisor answered within
the timeout, 2 for a bad --namespace or key file.
"""

from __future__ import annotations

import json
import sys
import time

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError

from . import safety_client as sc

HALTED_EXIT = 3


def _call(service, domain: int | None, timeout: float, namespace: str | None, key_file: str | None, name: str):
    """(Answer, note) from `service`, or (None, the error's text) and the exit code to give."""
    from pbn_interfaces_py.authority import Verifier
    from pbn_ros.services import create_client, wait_ready

    try:
        ns = sc.namespace_of(namespace)
    except ConfigError as exc:
        return None, str(exc), 2
    key, bad = sc.safe_key(domain, key_file, ns)
    if bad:
        return None, bad, 2
    with sc.session(domain, ns, name) as node:
        client = create_client(node, service)
        deadline = time.monotonic() + timeout
        if not wait_ready(node, client, deadline):
            return None, (f"no safety supervisor serves {service.name} on {sc.where(ns)} within {timeout:g} s "
                          "(is the graph running? pass --domain, and --namespace for a graph under one)"), 1
        answer, forged = sc.ask(node, client, deadline, Verifier(key))
        if answer is None:
            return None, f"no answer from the safety supervisor within {timeout:g} s on {sc.where(ns)}" + \
                sc.forged_note(forged), 1
        return answer, sc.unverified_note(answer) + sc.forged_note(forged), 0


def halt(domain: int | None, timeout: float = 5.0, namespace: str | None = None, key_file: str | None = None) -> int:
    """Ask the supervisor to halt (/pbn/safety/halt); 0 once it says it is halted."""
    answer, note, code = _call(tp.HALT_SRV, domain, timeout, namespace, key_file, "pbn_halt")
    if answer is None:
        print(f"pbn: error: halt not confirmed: {note}", file=sys.stderr)
        return code
    reason = answer.body.get("reason", "?")
    if not answer.success:
        print(f"pbn: error: the supervisor did not halt: {reason}{note}", file=sys.stderr)
        return 1
    first = "halted" if answer.body.get("changed") else "already halted"
    print(f"[pbn] {first}: {reason}; `pbn resume` leaves the halt{note}")
    return 0


def describe(body: dict) -> str:
    """One line of a status answer."""
    c = body.get("counters", {})
    counts = ", ".join(f"{k} {v}" for k, v in c.items())
    since = f"since {body.get('since', '?')}"
    if body.get("state") == "halted":
        return f"HALTED{' (final)' if body.get('final') else ''}: {body.get('reason', '?')} ({since}; {counts})"
    started = "" if body.get("started") else ", the insertion has not started"
    return f"running ({since}{started}; {counts})"


def status(domain: int | None, timeout: float = 5.0, namespace: str | None = None, key_file: str | None = None,
           as_json: bool = False) -> int:
    """Ask the supervisor its state (/pbn/safety/status): 0 running, 3 halted, 1 no answer."""
    answer, note, code = _call(tp.STATUS_SRV, domain, timeout, namespace, key_file, "pbn_status")
    if answer is None:
        print(f"pbn: error: {note}", file=sys.stderr)
        return code
    if as_json:
        print(json.dumps({**answer.body, "verified": answer.verified}, sort_keys=True))
    else:
        print(f"[pbn] {describe(answer.body)}{note}")
    return 0 if answer.success else HALTED_EXIT
