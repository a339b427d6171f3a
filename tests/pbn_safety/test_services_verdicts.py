"""The supervisor's service answers (pbn_safety.verdicts, pbn_safety.answers), without rclpy:
a call never resumes, each verdict names its request, and only the run's key signs an answer."""

from __future__ import annotations

import dataclasses
import json

import pytest

from pbn_interfaces_py.authority import RESUME, Signer, Verifier, new_key
from pbn_interfaces_py.halt import SUPERVISOR
from pbn_safety import answers
from pbn_safety.config import SafetyConfig
from pbn_safety.supervisor import SafetySupervisor
from pbn_safety.verdicts import GRANTED, NOT_HALTED, REFUSED, REPEATED, ResumeVerdicts, Verdict

CFG = SafetyConfig(pose_timeout=0.05)
KEY = bytes.fromhex(new_key())
NOW = 1_800_000_000 * 10**9  # a wall time (ns) for the tokens
FIX = "pbn resume --domain 42"


def halted_by_tracker_loss(cfg: SafetyConfig = CFG) -> SafetySupervisor:
    s = SafetySupervisor(cfg)
    s.start(0.0)
    s.pose(1.0)
    assert s.tick(1.06).halted
    return s


def test_a_bare_call_with_no_signed_request_never_resumes_and_names_the_fix():
    s, v = halted_by_tracker_loss(), ResumeVerdicts()
    s.pose(1.2)  # poses are fresh again: a signed request would be granted now
    v.refused_unsigned = 3  # outsiders' requests were refused
    for _ in range(5):
        ok, body = answers.resume_answer(s, v, FIX)
        assert not ok and body["request"] is None and body["outcome"] == answers.NO_REQUEST
        assert FIX in body["reason"] and "never resumes" in body["reason"] and "3 unsigned" in body["reason"]
    assert s.state == "halted" and s.resumes == 0


def test_without_a_key_the_answer_says_no_request_can_be_verified():
    ok, body = answers.resume_answer(halted_by_tracker_loss(), ResumeVerdicts(), FIX, can_verify=False)
    assert not ok and "no key" in body["reason"] and "final" in body["reason"]


def test_a_signed_request_is_judged_and_its_verdict_names_it():
    s, v = halted_by_tracker_loss(), ResumeVerdicts()
    s.pose(1.2)
    verdict, d = v.judge("pbn_resume-aa", 1, s, 1.21, 100.0)
    assert (verdict.request, verdict.outcome, verdict.halted, verdict.at) == ("pbn_resume-aa/1", GRANTED, False, 100.0)
    assert d.changed and not d.halted and s.state == "running"
    ok, body = answers.resume_answer(s, v, FIX)
    assert ok and body["request"] == "pbn_resume-aa/1" and body["outcome"] == GRANTED and not body["halted"]


def test_refused_without_fresh_poses_then_granted_once_they_are_back():
    s, v = halted_by_tracker_loss(), ResumeVerdicts()
    verdict, d = v.judge("pbn_resume-aa", 1, s, 1.5, 0.0)  # last pose at 1.0: stale
    assert verdict.outcome == REFUSED and "no fresh tip pose" in verdict.reason and not d.changed and d.halted
    assert not answers.resume_answer(s, v, FIX)[0]
    s.pose(1.6)
    assert v.judge("pbn_resume-aa", 2, s, 1.61, 0.0)[0].outcome == GRANTED  # a refused sender may try again


def test_not_halted_is_a_success_that_changes_nothing():
    s, v = SafetySupervisor(CFG), ResumeVerdicts()
    verdict, d = v.judge("pbn_resume-aa", 1, s, 0.0, 0.0)
    assert verdict.outcome == NOT_HALTED and not d.changed and answers.resume_answer(s, v, FIX)[0]


def test_one_grant_per_sender_its_repeats_in_flight_resume_nothing_more():
    s, v = halted_by_tracker_loss(), ResumeVerdicts()
    s.pose(1.2)
    assert v.judge("pbn_resume-aa", 1, s, 1.21, 0.0)[0].outcome == GRANTED
    s.pose(1.3)
    s.tick(1.38)
    assert s.tick(1.4).halted  # halted again (another tracker loss) ...
    s.pose(1.41)
    verdict, d = v.judge("pbn_resume-aa", 2, s, 1.42, 0.0)  # ... a repeat of the first request arrives late
    assert verdict.outcome == REPEATED and "pbn_resume-aa/1" in verdict.reason and d.halted and not d.changed
    assert s.state == "halted" and s.resumes == 1
    assert v.judge("pbn_resume-bb", 1, s, 1.43, 0.0)[0].outcome == GRANTED  # a new pbn resume does


def test_recent_verdicts_are_bounded_newest_first_and_read_per_sender():
    s, v = SafetySupervisor(CFG), ResumeVerdicts(keep=4)
    for k in range(1, 7):
        v.judge("pbn_resume-aa" if k % 2 else "pbn_resume-bb", k, s, 0.0, float(k))
    assert [w.request for w in v.recent] == ["pbn_resume-bb/6", "pbn_resume-aa/5", "pbn_resume-bb/4",
                                             "pbn_resume-aa/3"]
    assert v.requests == 6 and [w.request for w in v.of_sender("pbn_resume-aa")] == ["pbn_resume-aa/5",
                                                                                      "pbn_resume-aa/3"]
    _, body = answers.resume_answer(s, v, FIX)
    assert [w["request"] for w in answers.verdicts_of(body, "pbn_resume-aa")] == ["pbn_resume-aa/5", "pbn_resume-aa/3"]
    assert answers.verdicts_of(body, "pbn_resume-cc") == [] and answers.verdicts_of({"request": None}, "x") == []


def test_a_client_concludes_the_grant_over_its_later_repeats():
    mine = [{"request": "s/3", "outcome": NOT_HALTED}, {"request": "s/2", "outcome": GRANTED},
            {"request": "s/1", "outcome": REFUSED}]
    assert answers.conclusion(mine)["request"] == "s/2"
    assert answers.conclusion(mine[2:])["outcome"] == REFUSED and answers.conclusion([]) is None


def test_a_verdict_has_a_known_outcome():
    with pytest.raises(ValueError, match="outcome"):
        Verdict("s/1", "maybe", "", False, 0.0)


# ------------------------------------------------------------------ signed answers
def test_an_answer_signed_by_the_supervisor_reads_back_verified():
    body = {"request": "s/1", "outcome": GRANTED, "reason": "resumed by the user", "at": 1.5, "recent": []}
    msg = answers.seal(body, Signer(KEY, SUPERVISOR), NOW)
    reader = Verifier(KEY)
    read = answers.unseal(msg, reader, NOW)
    assert read.verified is True and read.body == body
    assert answers.unseal(msg, reader, NOW).verified is False, "the same answer twice: a replay"


@pytest.mark.parametrize("forge", [
    lambda m: m.replace("refused", "resumed"),                                  # the verdict changed
    lambda m: answers.seal(json.loads(m) | {"outcome": GRANTED}, None, NOW),    # unsigned
    lambda m: answers.seal({k: v for k, v in json.loads(m).items() if k != "auth"} | {"outcome": GRANTED},
                           Signer(bytes.fromhex(new_key()), SUPERVISOR), NOW),  # another run's key
    lambda m: answers.seal({k: v for k, v in json.loads(m).items() if k != "auth"} | {"outcome": GRANTED},
                           Signer(KEY, "pbn_resume-aa"), NOW),                  # the key, but not the supervisor
    lambda m: json.dumps(json.loads(m) | {"auth": Signer(KEY, SUPERVISOR).sign(RESUME, NOW)}),  # a grant token
    lambda m: "resumed",                                                         # not JSON
])
def test_a_forged_answer_does_not_read_as_the_supervisors(forge):
    real = answers.seal({"request": "s/1", "outcome": REFUSED, "reason": "no fresh tip pose"},
                        Signer(KEY, SUPERVISOR), NOW)
    assert answers.unseal(forge(real), Verifier(KEY), NOW).verified is False


def test_an_old_answer_is_refused_and_without_a_key_nothing_is_checked():
    msg = answers.seal({"state": "running"}, Signer(KEY, SUPERVISOR), NOW)
    assert answers.unseal(msg, Verifier(KEY), NOW + 3 * 10**9).verified is False  # older than MAX_AGE_S
    read = answers.unseal(msg, Verifier(None), NOW)
    assert read.verified is None and read.body == {"state": "running"}
    assert answers.unseal("not json", Verifier(None), NOW) == answers.Read(None, None)


# ------------------------------------------------------------------ halt and status
def test_a_requested_halt_holds_until_a_signed_request_and_never_resumes_by_itself():
    s, v = SafetySupervisor(dataclasses.replace(CFG, resume="auto")), ResumeVerdicts()
    s.start(0.0)
    s.pose(0.01)
    d = s.requested("halt requested through the halt service")
    assert d.halted and d.changed and not s.final
    ok, body = answers.halt_answer(s, d)
    assert ok and body == {"state": "halted", "reason": "halt requested through the halt service", "changed": True}
    again = s.requested("another reason")
    assert answers.halt_answer(s, again) == (True, {"state": "halted", "changed": False,
                                                    "reason": "halt requested through the halt service"})
    assert not s.pose(0.02).changed and s.state == "halted"  # resume: auto is for tracker losses only
    assert v.judge("pbn_resume-aa", 1, s, 0.03, 0.0)[0].outcome == GRANTED


def test_status_says_the_state_why_since_when_and_the_counters():
    s, v = halted_by_tracker_loss(), ResumeVerdicts()
    v.judge("pbn_resume-aa", 1, s, 1.5, 0.0)  # refused: stale poses
    v.refused_unsigned = 2
    ok, body = answers.status_answer(s, v, 1_800_000_000.25)
    assert not ok and body["state"] == "halted" and "tracker loss" in body["reason"]
    assert body["since"] == "2027-01-15T08:00:00.250Z" and body["since_unix"] == 1_800_000_000.25
    assert body["started"] and not body["final"]
    assert body["counters"] == {"halts": 1, "resumes": 0, "deferred_ticks": 0, "resume_requests": 1,
                                "refused_unsigned": 2}
    ok, body = answers.status_answer(SafetySupervisor(CFG), ResumeVerdicts(), 0.0)
    assert ok and body["state"] == "running" and not body["started"]
