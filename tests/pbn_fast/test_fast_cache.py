"""Where numba's on-disk cache goes: next to the source when writable, else a user cache dir."""

from __future__ import annotations

import os

import pbn_fast


def test_an_unwritable_install_caches_in_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(os, "access", lambda *a, **k: False)
    pbn_fast._cache_dir()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "pbn" / "numba")


def test_a_writable_install_or_a_given_dir_is_left_alone(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(os, "access", lambda *a, **k: True)
    pbn_fast._cache_dir()
    assert "NUMBA_CACHE_DIR" not in os.environ
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(os, "access", lambda *a, **k: False)
    pbn_fast._cache_dir()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path)


def test_warm_up():
    assert pbn_fast.warm_up() < 60.0
