"""The sticky halt (pbn_interfaces_py.halt): only the supervisor's signed resume clears it."""

from __future__ import annotations

from pbn_interfaces_py.authority import HEARTBEAT, RESUME, Signer, new_key
from pbn_interfaces_py.halt import ORCHESTRATOR, SUPERVISOR, HaltLatch

KEY = bytes.fromhex(new_key())
NOW = 1_800_000_000 * 10**9


def test_a_false_on_the_halt_topic_clears_nothing():
    latch = HaltLatch(KEY)
    assert latch.on_halt_msg(False) is False and not latch.halted  # (the supervisor's false at start)
    assert latch.on_halt_msg(True) is True and latch.halted
    assert latch.on_halt_msg(False) is False and latch.halted
    assert latch.ignored_clears == 1


def test_only_the_supervisors_signed_resume_clears_a_halt():
    latch = HaltLatch(KEY)
    latch.halt("test")
    assert not latch.on_token(Signer(KEY, "intruder").sign(RESUME, NOW), 0.0, NOW)
    assert not latch.on_token(Signer(bytes.fromhex(new_key()), SUPERVISOR).sign(RESUME, NOW), 0.0, NOW)
    assert not latch.on_token(Signer(KEY, ORCHESTRATOR).sign(HEARTBEAT, NOW), 0.0, NOW)
    assert latch.halted
    grant = Signer(KEY, SUPERVISOR).sign(RESUME, NOW)
    assert latch.on_token(grant, 0.0, NOW) and not latch.halted and latch.resumes == 1
    latch.halt("again")
    assert not latch.on_token(grant, 0.0, NOW) and latch.halted  # a replayed grant


def test_a_final_halt_or_no_key_cannot_be_resumed():
    latch = HaltLatch(KEY)
    latch.halt("node died", final=True)
    assert not latch.on_token(Signer(KEY, SUPERVISOR).sign(RESUME, NOW), 0.0, NOW) and latch.halted
    keyless = HaltLatch(None, heartbeat_timeout=0.5)
    keyless.halt("x")
    assert not keyless.can_resume and keyless.heartbeat_timeout is None


def test_the_first_reason_is_kept():
    latch = HaltLatch(KEY)
    assert latch.halt("first") and not latch.halt("second")
    assert latch.reason == "first" and latch.halts == 1


def test_the_heartbeat_watch_halts_when_pbn_run_goes_silent():
    latch, beat = HaltLatch(KEY, heartbeat_timeout=0.5), Signer(KEY, ORCHESTRATOR)
    assert not latch.check(100.0)  # not armed: the insertion has not started
    latch.arm(10.0)
    assert not latch.check(10.4)
    latch.on_token(beat.sign(HEARTBEAT, NOW), 10.4, NOW)
    assert not latch.check(10.8)
    assert latch.check(10.95) and latch.halted and "orchestrator silent" in latch.reason


def test_a_forged_heartbeat_does_not_keep_it_alive():
    latch = HaltLatch(KEY, heartbeat_timeout=0.5)
    latch.arm(0.0)
    latch.on_token(Signer(bytes.fromhex(new_key()), ORCHESTRATOR).sign(HEARTBEAT, NOW), 0.4, NOW)
    assert latch.check(0.6)
