"""Signed tokens (pbn_interfaces_py.authority): what can and cannot clear a halt or fake a heartbeat."""

from __future__ import annotations

import pytest

from pbn_interfaces_py.authority import (DIAGNOSTICS, HEARTBEAT, KEY_ENV, KEY_FILE_ENV, MAX_AGE_S, RESUME, Signer,
                                         Verifier, load_key, new_key)
from pbn_interfaces_py.errors import ConfigError

KEY = bytes.fromhex(new_key())
NOW = 1_800_000_000 * 10**9


def test_a_signed_token_verifies_once():
    tok = Signer(KEY, "safety").sign(RESUME, NOW)
    v = Verifier(KEY)
    got = v.verify(tok, NOW)
    assert got is not None and (got.kind, got.sender, got.seq) == (RESUME, "safety", 1)
    assert v.verify(tok, NOW) is None  # a replay
    assert v.rejected == 1


def test_newer_tokens_pass_and_older_ones_do_not():
    s, v = Signer(KEY, "pbn_run"), Verifier(KEY)
    first, second = s.sign(HEARTBEAT, NOW), s.sign(HEARTBEAT, NOW)
    assert v.verify(second, NOW) is not None
    assert v.verify(first, NOW) is None  # out of order: older than the last accepted


def test_sequence_numbers_are_per_kind_and_sender():
    v = Verifier(KEY)
    assert v.verify(Signer(KEY, "safety").sign(RESUME, NOW), NOW)
    assert v.verify(Signer(KEY, "pbn_run").sign(HEARTBEAT, NOW), NOW)
    assert v.verify(Signer(KEY, "hlc").sign(DIAGNOSTICS, NOW, extra="hlc"), NOW, extra="hlc")


@pytest.mark.parametrize("mangle", [
    lambda t: t.replace("resume", "heartbeat"),           # another kind under the same MAC
    lambda t: t.replace(" safety ", " pbn_run "),         # another sender
    lambda t: t[:-1] + ("0" if t[-1] != "0" else "1"),   # a changed MAC
    lambda t: t.replace(" 1 ", " 2 ", 1),                 # another sequence number
    lambda t: "pbn0" + t[4:],
    lambda t: t + " extra",
    lambda t: "",
    lambda t: None,
])
def test_a_changed_token_is_refused(mangle):
    tok = Signer(KEY, "safety").sign(RESUME, NOW)
    assert Verifier(KEY).verify(mangle(tok), NOW) is None


def test_another_key_or_no_key_verifies_nothing():
    tok = Signer(KEY, "safety").sign(RESUME, NOW)
    assert Verifier(bytes.fromhex(new_key())).verify(tok, NOW) is None
    assert Verifier(None).verify(tok, NOW) is None


def test_the_extra_text_is_covered():
    tok = Signer(KEY, "llc").sign(DIAGNOSTICS, NOW, extra="llc")
    assert Verifier(KEY).verify(tok, NOW, extra="hlc") is None  # a status renamed


def test_an_old_token_is_refused_in_a_later_run():
    tok = Signer(KEY, "safety").sign(RESUME, NOW)
    later = NOW + int((MAX_AGE_S + 1) * 1e9)
    assert Verifier(KEY).verify(tok, later) is None  # a recorded token replayed later
    assert Verifier(KEY).verify(tok, NOW + int(0.5 * 1e9)) is not None


def test_load_key_from_env_and_file(tmp_path):
    k = new_key()
    assert load_key({KEY_ENV: k}) == bytes.fromhex(k)
    f = tmp_path / "key"
    f.write_text(k + "\n")
    assert load_key({KEY_FILE_ENV: str(f)}) == bytes.fromhex(k)
    assert load_key({}) is None


@pytest.mark.parametrize("env", [{KEY_ENV: "not hex"}, {KEY_ENV: "abcd"}, {KEY_FILE_ENV: "/nonexistent/key"}])
def test_a_bad_key_is_a_config_error(env):
    with pytest.raises(ConfigError):
        load_key(env)
