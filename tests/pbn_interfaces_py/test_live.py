"""Live parameters (pbn_interfaces_py.live): which fields may change at run time, the handover
between steps, and the applied-change record `pbn replay` reads back."""

from __future__ import annotations

import dataclasses

import pytest

from pbn_allocator.config import AllocatorConfig
from pbn_hlc.config import HLCConfig
from pbn_interfaces_py import live
from pbn_interfaces_py.errors import ConfigError
from pbn_llc.config import LLCConfig


def test_the_gains_are_live_and_structure_and_limits_are_read_only():
    assert {"c1", "c2", "ka", "kb", "kc", "d1", "d2", "approach_limit"} == set(live.live_fields(HLCConfig))
    assert {"kp", "kd", "gamma", "lam", "deriv_tau"} == set(live.live_fields(LLCConfig))
    assert {"weights", "neutral"} == set(live.live_fields(AllocatorConfig))
    for cls, fixed in ((HLCConfig, ("epsilon", "saturate", "printed_signs")),
                       (LLCConfig, ("mode", "n_rbf", "form", "rbf_layout", "sigma", "a_max", "adaptation_guard")),
                       (AllocatorConfig, ("b_lower", "b_upper", "rate_max", "backend"))):
        assert not any(live.is_live(cls, n) for n in fixed), cls


def test_a_read_only_change_is_refused_naming_the_key_and_why():
    with pytest.raises(ConfigError) as e:
        live.check_live("llc", LLCConfig(), LLCConfig(n_rbf=5))
    assert "llc.n_rbf" in str(e.value) and "read once when the node starts" in str(e.value)
    live.check_live("llc", LLCConfig(), LLCConfig(kp=1.0, gamma=2.0))  # live ones pass


def test_the_handover_gives_the_newest_offer_once_at_the_next_step_and_reports_it():
    seen = []
    h = live.Handover("hlc", HLCConfig(), lambda ns, old, new: seen.append((ns, old.kb, new.kb)))
    assert h.take(0) is None
    h.offer(HLCConfig(kb=2.0))
    h.offer(HLCConfig(kb=3.0))  # a second offer before the step replaces the first
    assert h.take(10).kb == 3.0 and h.take(20) is None
    assert seen == [(10, 15.0, 3.0)]
    h.offer(HLCConfig(kb=3.0))  # the current values again: nothing to take
    assert h.take(30) is None and len(seen) == 1
    with pytest.raises(ConfigError):
        h.offer(HLCConfig(kb=3.0, saturate=False))
    assert h.pending is None


def test_the_applied_line_names_old_and_new_and_its_record_round_trips_exactly():
    old = AllocatorConfig()
    new = dataclasses.replace(old, weights=(1.0, 0.1 + 0.2, 1.0, 1.0), neutral=1 / 3)
    line = live.applied_line("allocator", 1_230_000_000, old, new)
    assert "allocator.neutral 0.0 -> 0.3333333333333333" in line and "t = 1.230 s" in line
    rec = live.parse_applied(line)
    assert rec == {"section": "allocator", "ns": 1_230_000_000,
                   "values": {"weights": [1.0, 0.1 + 0.2, 1.0, 1.0], "neutral": 1 / 3}}
    assert live.parse_applied("some other log line | {\"a\": 1}") is None
    assert live.parse_applied(live.APPLIED_TAG + " broken | {not json}") is None
