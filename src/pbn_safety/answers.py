"""The safety supervisor's service answers (/pbn/safety/halt|status|resume): built, signed, read.

Each is a std_srvs/Trigger response: `success` and a `message` that is one JSON object. The object
carries `auth`, a token signed with the run's key over the rest of it (kind `verdict`, sender
`safety`; pbn_interfaces_py.authority), or null without a key. The domain is unauthenticated, so
anyone could serve a service of the same name; a client holding the key (`pbn resume` always
does, `pbn halt|status` when the key is on their machine) takes only a signed answer as the
supervisor's. Without the key an answer is shown, marked unverified.

- halt: success = halted; {state, reason, changed}.
- status: success = not halted; {state, reason, since, since_unix, started, final, counters}.
- resume: success = the latest signed request left the rig running (resumed, or not halted);
  {request, outcome, reason, halted_after, at, halted, recent: [the earlier verdicts]}, or, when
  no signed request has arrived, request null, outcome "no request" and the fix (`pbn resume`).

Plain functions, no rclpy.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timezone

from pbn_interfaces_py.authority import VERDICT, Signer, Verifier
from pbn_interfaces_py.halt import SUPERVISOR

from .supervisor import HALTED, Decision, SafetySupervisor
from .verdicts import GRANTED, NOT_HALTED, ResumeVerdicts, sender_of

NO_REQUEST = "no request"


def _canonical(body: dict) -> str:
    return json.dumps(body, sort_keys=True, separators=(",", ":"))


def seal(body: dict, signer: Signer | None, now_ns: int) -> str:
    """`body` as the JSON message of an answer, with its `auth` token (None without a signer)."""
    auth = signer.sign(VERDICT, now_ns, extra=_canonical(body)) if signer is not None else None
    return json.dumps({**body, "auth": auth}, sort_keys=True)


@dataclass(frozen=True)
class Read:
    body: dict | None      # the answer without `auth`; None if the message is not a JSON object
    verified: bool | None  # signed by this run's supervisor; None when the reader has no key


def unseal(message: str, verifier: Verifier, now_ns: int) -> Read:
    """Read an answer's message; `verified` says whether its token is the supervisor's over it."""
    try:
        body = json.loads(message)
    except (TypeError, ValueError):
        body = None
    if not isinstance(body, dict):
        return Read(None, False if verifier.key is not None else None)
    auth = body.pop("auth", None)
    if verifier.key is None:
        return Read(body, None)
    tok = verifier.verify(auth, now_ns, extra=_canonical(body)) if isinstance(auth, str) else None
    return Read(body, tok is not None and tok.kind == VERDICT and tok.sender == SUPERVISOR)


def _iso(unix: float) -> str:
    return datetime.fromtimestamp(unix, timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def halt_answer(sup: SafetySupervisor, d: Decision) -> tuple[bool, dict]:
    """After a halt request: (success = halted, body)."""
    return sup.state == HALTED, {"state": sup.state, "reason": sup.reason, "changed": d.changed}


def status_answer(sup: SafetySupervisor, verdicts: ResumeVerdicts, since_unix: float) -> tuple[bool, dict]:
    """(success = not halted, body): the supervisor's state, since when (the last change, wall
    clock), and its counters."""
    lg = sup.log()
    counters = {k: lg[k] for k in ("halts", "resumes", "deferred_ticks")} | verdicts.counters()
    return sup.state != HALTED, {"state": sup.state, "reason": sup.reason, "since": _iso(since_unix),
                                 "since_unix": since_unix, "started": sup.started_at is not None,
                                 "final": sup.final, "counters": counters}


def resume_answer(sup: SafetySupervisor, verdicts: ResumeVerdicts, fix: str,
                  can_verify: bool = True) -> tuple[bool, dict]:
    """(success, body): the verdict on the latest signed request, the earlier ones in `recent`.
    With none, success is False and the reason names why a bare call cannot resume, and `fix`
    (the command that does)."""
    halted = sup.state == HALTED
    v = verdicts.latest
    if v is None:
        if not can_verify:
            why = ("this supervisor has no key ($PBN_HALT_KEY or $PBN_HALT_KEY_FILE): it can verify no request, "
                   "so every halt is final (README 'Across machines')")
        else:
            why = ("no signed resume request has arrived on /pbn/resume "
                   f"({verdicts.refused_unsigned} unsigned refused). The domain is unauthenticated, so calling this "
                   "service never resumes: it answers what the latest request signed with the run's key got. "
                   f"Run `{fix}`: it signs one and reads its verdict here")
        return False, {"request": None, "outcome": NO_REQUEST, "reason": why, "halted": halted, "recent": []}
    return v.outcome in (GRANTED, NOT_HALTED), {**v.as_dict(), "halted": halted,
                                                "recent": [w.as_dict() for w in verdicts.recent[1:]]}


def verdicts_of(body: dict, sender: str) -> list[dict]:
    """The verdicts a resume answer holds on `sender`'s requests, newest first."""
    if not isinstance(body, dict) or body.get("request") is None:
        return []
    items = [body] + [w for w in body.get("recent", []) if isinstance(w, dict)]
    return [w for w in items if isinstance(w.get("request"), str) and sender_of(w["request"]) == sender]


def conclusion(mine: list[dict]) -> dict | None:
    """What a client's requests got, from their verdicts (newest first): the grant if one of them
    resumed the rig (its later repeats say "already resumed" or "not halted"), else the newest."""
    if not mine:
        return None
    return next((w for w in mine if w.get("outcome") == GRANTED), mine[0])
