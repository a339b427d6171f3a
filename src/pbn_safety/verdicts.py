"""`ResumeVerdicts`: what the supervisor answered to each signed resume request, by the request's name.

A resume request is a token signed with the run's key (`pbn resume`, pbn_interfaces_py.authority)
that arrives on /pbn/resume; the supervisor judges it at once (`judge`) and keeps the verdict
here, newest first. The resume service (/pbn/safety/resume) only *reads* these verdicts: a
std_srvs/Trigger call carries nothing that could be signed, and the domain is unauthenticated,
so a call can never be what resumes the rig. Each verdict names its request, `<sender>/<seq>` of
the token (a `pbn resume` signs as a sender of its own, `pbn_resume-<random>`, and numbers its
repeats), so that a client never takes an older verdict, or another user's, for its own.

One grant per sender: once a request of a sender has resumed the rig, that sender's later
requests (its repeats still in flight) are answered "already resumed" and resume nothing, even if
the rig has halted again meanwhile: one `pbn resume` leaves at most one halt.

Plain object; the node gives it the times (s) and the supervisor. No rclpy.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from .supervisor import HALTED, Decision, SafetySupervisor

GRANTED, NOT_HALTED, REFUSED, REPEATED = "resumed", "not halted", "refused", "already resumed"
OUTCOMES = (GRANTED, NOT_HALTED, REFUSED, REPEATED)


def request_id(sender: str, seq: int) -> str:
    """The name of a signed request: its token's sender and sequence number."""
    return f"{sender}/{seq}"


def sender_of(request: str) -> str:
    """The sender part of a request's name (`request_id`)."""
    return request.rpartition("/")[0]


@dataclass(frozen=True)
class Verdict:
    request: str   # request_id of the token judged
    outcome: str   # one of OUTCOMES
    reason: str    # why, in the supervisor's words
    halted: bool   # the supervisor's state just after it
    at: float      # when it was judged (wall clock, s since the epoch)

    def __post_init__(self):
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome {self.outcome!r}: one of {OUTCOMES}")

    def as_dict(self) -> dict:
        return {"request": self.request, "outcome": self.outcome, "reason": self.reason,
                "halted_after": self.halted, "at": self.at}


class ResumeVerdicts:
    def __init__(self, keep: int = 16, senders: int = 256):
        if keep < 1 or senders < 1:
            raise ValueError("keep and senders: at least 1")
        self.keep, self.senders = keep, senders
        self.recent: list[Verdict] = []  # newest first, at most `keep`
        self.granted: OrderedDict[str, str] = OrderedDict()  # sender -> its request that resumed
        self.requests = 0   # signed requests judged
        self.refused_unsigned = 0  # requests not signed with the run's key (or replayed): never judged

    @property
    def latest(self) -> Verdict | None:
        return self.recent[0] if self.recent else None

    def judge(self, sender: str, seq: int, sup: SafetySupervisor, t: float, wall: float) -> tuple[Verdict, Decision]:
        """Judge the signed request (sender, seq) at time t (s, the supervisor's clock), `wall` the
        wall clock: the verdict (kept) and the supervisor's decision (for the node to apply)."""
        self.requests += 1
        rid = request_id(sender, seq)
        if sender in self.granted:
            d = Decision(sup.state == HALTED, sup.reason, False)
            v = Verdict(rid, REPEATED, f"request {self.granted[sender]} of the same sender resumed already; "
                                       "a new `pbn resume` is needed for another resume", d.halted, wall)
        else:
            d = sup.resume(t)
            v = self._verdict(rid, d, wall)
            if v.outcome == GRANTED:
                self._remember_grant(sender, rid)
        self.recent.insert(0, v)
        del self.recent[self.keep:]
        return v, d

    @staticmethod
    def _verdict(rid: str, d: Decision, wall: float) -> Verdict:
        if d.changed and not d.halted:
            return Verdict(rid, GRANTED, d.reason, False, wall)
        if not d.halted:
            return Verdict(rid, NOT_HALTED, "not halted: nothing to resume", False, wall)
        return Verdict(rid, REFUSED, d.reason, True, wall)

    def _remember_grant(self, sender: str, rid: str) -> None:
        self.granted[sender] = rid
        while len(self.granted) > self.senders:
            self.granted.popitem(last=False)

    def of_sender(self, sender: str) -> list[Verdict]:
        """The kept verdicts on `sender`'s requests, newest first."""
        return [v for v in self.recent if sender_of(v.request) == sender]

    def counters(self) -> dict:
        return {"resume_requests": self.requests, "refused_unsigned": self.refused_unsigned}
