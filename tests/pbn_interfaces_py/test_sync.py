"""StampSync: the inputs of one control step, paired by stamp whatever order DDS delivers them in."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_interfaces_py.sync import StampSync

KEYS = ["ref", "pose", "joints"]


def test_a_step_completes_when_its_last_input_arrives_in_any_order():
    s = StampSync(KEYS)
    assert s.add("pose", 10, "p10") == [] and s.add("joints", 10, "j10") == []
    assert s.add("ref", 20, "r20") == []  # another step's input meanwhile
    assert s.add("ref", 10, "r10") == [(10, {"pose": "p10", "joints": "j10", "ref": "r10"})]
    assert s.add("joints", 20, "j20") == [] and s.add("pose", 20, "p20") == [(20, {"ref": "r20", "joints": "j20",
                                                                                     "pose": "p20"})]


def test_a_single_input_completes_at_once():
    s = StampSync(["cmd"])
    assert s.add("cmd", 5, 1.0) == [(5, {"cmd": 1.0})]
    assert s.add("cmd", 6, 2.0) == [(6, {"cmd": 2.0})]


def test_the_newest_value_of_an_input_wins_until_its_step_completes():
    s = StampSync(["a", "b"])
    s.add("a", 1, "old")
    assert s.add("a", 1, "new") == []
    assert s.add("b", 1, "b") == [(1, {"a": "new", "b": "b"})]


def test_re_sent_and_older_steps_are_ignored_after_a_newer_one_completes():
    s = StampSync(["a", "b"])
    s.add("a", 1, "a1")  # step 1 never gets its b
    assert s.add("a", 2, "a2") == [] and s.add("b", 2, "b2") == [(2, {"a": "a2", "b": "b2"})]
    assert s.add("b", 1, "b1") == []  # older than a completed step: can never complete
    assert s.add("a", 2, "again") == [] and s.add("b", 2, "again") == []  # a re-sent step
    assert s.add("a", 3, "a3") == [] and s.add("b", 3, "b3") == [(3, {"a": "a3", "b": "b3"})]
    assert s._buf == {}  # nothing left behind


def test_too_many_incomplete_steps_name_the_inputs():
    s = StampSync(["ref", "pose"], max_pending=3)
    for k in range(3):
        s.add("ref", k, k)
    with pytest.raises(RuntimeError, match=r"4 incomplete steps pending for inputs \('ref', 'pose'\)"):
        s.add("ref", 3, 3)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 30), seed=st.integers(0, 2**32 - 1))
def test_in_lockstep_every_step_completes_once_with_its_own_inputs(n, seed):
    """Within a step the inputs come in any order (and some twice); step k+1 starts after step k."""
    rng = random.Random(seed)
    s = StampSync(KEYS)
    out = []
    for k in range(n):
        msgs = [(key, 1000 * k) for key in KEYS] + [(rng.choice(KEYS), 1000 * k)] * rng.randint(0, 1)
        rng.shuffle(msgs)
        for key, stamp in msgs:
            out += s.add(key, stamp, (key, stamp))
    assert [stamp for stamp, _ in out] == [1000 * k for k in range(n)]
    assert all(d == {key: (key, stamp) for key in KEYS} for stamp, d in out)
