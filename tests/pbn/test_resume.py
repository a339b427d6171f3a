"""What `pbn resume`, `pbn halt` and `pbn status` say of the supervisor's answers (no graph here;
tests/pbn_safety/test_services_graph.py runs them on one)."""

from __future__ import annotations

from pbn.cli import parser
from pbn.halt_cli import describe
from pbn.resume import report
from pbn_safety.verdicts import GRANTED, NOT_HALTED, REFUSED, REPEATED


def test_the_verdict_sets_the_exit_code_and_names_the_request():
    assert report({"request": "pbn_resume-ab/2", "outcome": GRANTED}) == (
        0, "[pbn] resumed: the insertion goes on (request pbn_resume-ab/2)")
    assert report({"request": "pbn_resume-ab/1", "outcome": NOT_HALTED})[0] == 0
    code, text = report({"request": "pbn_resume-ab/1", "outcome": REFUSED,
                         "reason": "tracker loss: ... (resume refused: no fresh tip pose)"})
    assert code == 1 and text.startswith("pbn: error: not resumed: tracker loss") and "no fresh tip pose" in text
    assert report({"request": "pbn_resume-ab/3", "outcome": REPEATED, "reason": "resumed already"})[0] == 1


def test_status_lines_say_running_or_halted_why_and_since_when():
    counters = {"halts": 1, "resumes": 0}
    halted = describe({"state": "halted", "reason": "halt requested through the halt service", "final": False,
                       "since": "2026-12-16T14:00:00.000Z", "counters": counters})
    assert halted == ("HALTED: halt requested through the halt service (since 2026-12-16T14:00:00.000Z; "
                      "halts 1, resumes 0)")
    assert describe({"state": "halted", "reason": "r", "final": True, "since": "t", "counters": {}}).startswith(
        "HALTED (final): r")
    assert "has not started" in describe({"state": "running", "started": False, "since": "t", "counters": counters})


def test_the_three_commands_take_the_same_graph_options():
    for cmd in ("resume", "halt", "status"):
        a = parser().parse_args([cmd, "--domain", "7", "--namespace", "rig_a", "--timeout", "2", "--key-file", "k"])
        assert (a.domain, a.namespace, a.timeout, a.key_file) == (7, "rig_a", 2.0, "k")
    assert parser().parse_args(["status", "--json"]).json
