"""supports(): every config field is known to pbn_fast, and each value the kernel does not
implement is refused, naming the field. A field added to a config section without a kernel
entry in pbn_fast.support.FIELDS fails `test_every_field_is_known` (the guard of issue 15: a
change to a core without its kernel must not pass silently)."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import replace
from pathlib import Path

import pytest

import pbn_fast
from pbn.config import RunConfig, load_config
from pbn_fast import support
from pbn_fast.support import ANY, DEFAULT, FIELDS, IGNORED, AtMost, In

CONFIG = Path(__file__).resolve().parents[2] / "config"


def base() -> RunConfig:
    cfg = load_config(CONFIG / "case1.yaml")
    return replace(cfg, estimator=replace(cfg.estimator, enabled=False))


def sections(cfg: RunConfig):
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value) and f.name not in IGNORED:
            yield f.name, value


def test_the_base_config_is_supported():
    assert pbn_fast.supports(base()) == (True, "")


def test_every_field_is_known():
    """Each field of each section the loop reads has an entry saying what the kernel implements."""
    cfg = base()
    missing = [f"{name}.{f.name}" for name, sec in sections(cfg) for f in dataclasses.fields(sec)
               if f.name not in FIELDS.get(name, {})]
    missing += [f.name for f in dataclasses.fields(cfg)
                if not dataclasses.is_dataclass(getattr(cfg, f.name)) and f.name not in FIELDS[""]]
    assert not missing, ("fields pbn_fast does not know: implement them in pbn_fast.kernels (or declare them "
                         f"irrelevant) and list them in pbn_fast.support.FIELDS: {missing}")
    stale = [f"{name}.{k}" for name, table in FIELDS.items() if name for k in table
             if k not in {f.name for f in dataclasses.fields(getattr(cfg, name))}]
    assert not stale, f"pbn_fast.support.FIELDS lists fields the configs no longer have: {stale}"


def _other(cls, f: dataclasses.Field, value, rule):
    """A value of field f the rule does not allow (None if every valid value is allowed)."""
    if isinstance(rule, AtMost):
        return type(value)(rule.limit + 1)
    choices = (f.metadata or {}).get("choices")
    allowed = rule.values if isinstance(rule, In) else (value,)
    if choices:
        return next((c for c in choices if c not in allowed), None)
    if isinstance(value, bool):
        return None if (not value) in allowed else (not value)
    if isinstance(value, (int, float)):
        hi = (f.metadata or {}).get("hi")
        cand = value + 0.5 if hi is None or value + 0.5 <= hi else value / 2 + (hi or 0) / 2
        return type(value)(cand) if isinstance(value, float) else value + 1
    if isinstance(value, tuple) and not value:
        elem = typing.get_args(typing.get_type_hints(cls)[f.name])[0]
        return (elem(),)
    raise AssertionError(f"test_fast_support: no other value for {cls.__name__}.{f.name}: extend _other")


def restricted():
    cfg = base()
    for name, sec in sections(cfg):
        for f in dataclasses.fields(sec):
            rule = FIELDS[name].get(f.name)
            if rule is ANY or rule is None:
                continue
            other = _other(type(sec), f, getattr(sec, f.name), rule)
            if other is not None:
                yield pytest.param(name, f.name, other, id=f"{name}.{f.name}={other!r}")


@pytest.mark.parametrize("section,name,value", list(restricted()))
def test_each_restricted_field_is_refused(section, name, value):
    cfg = base()
    cfg = replace(cfg, **{section: replace(getattr(cfg, section), **{name: value})})
    ok, why = pbn_fast.supports(cfg)
    assert not ok and why.startswith(f"{section}.{name}"), why
    with pytest.raises(pbn_fast.Unsupported, match=f"{section}.{name}"):
        pbn_fast.run(cfg)


def test_a_new_field_is_refused_whatever_its_value(monkeypatch):
    """A section that grew a field the kernel does not know: refused, even at its default."""
    cfg = base()
    grown = dataclasses.make_dataclass("LLCConfigGrown", [("new_reading", str, dataclasses.field(default="old"))],
                                       bases=(type(cfg.llc),), frozen=True)
    llc = grown(**{f.name: getattr(cfg.llc, f.name) for f in dataclasses.fields(cfg.llc)})
    ok, why = pbn_fast.supports(replace(cfg, llc=llc))
    assert not ok and why.startswith("llc.new_reading: a field pbn_fast does not know"), why


def test_a_new_section_is_refused(monkeypatch):
    monkeypatch.delitem(FIELDS, "plant")
    ok, why = pbn_fast.supports(base())
    assert not ok and why.startswith("plant: a config section pbn_fast does not know"), why


def test_disturbance_kinds_must_be_the_kernels(monkeypatch):
    import pbn_sim.disturbance as dist

    monkeypatch.setattr(dist, "KINDS", (*dist.KINDS, "saw"))
    ok, why = pbn_fast.supports(base())
    assert not ok and "KINDS" in why


def test_a_control_period_beyond_the_stamp_gap_is_refused():
    cfg = base()
    cfg = replace(cfg, safety=replace(cfg.safety, stamp_max_gap=0.005))  # control period 0.01 s
    ok, why = pbn_fast.supports(cfg)
    assert not ok and "stamp_max_gap" in why


def test_rules_are_what_they_say():
    assert repr(ANY) == "ANY" and repr(DEFAULT) == "DEFAULT"
    assert support.In(("a",)).reason("a") is None and "implements 'a'" in support.In(("a",)).reason("b")


@pytest.mark.parametrize("llc,why", [({"n_rbf": 129}, "llc.n_rbf = 129"),
                                     ({"rbf_layout": "grid", "n_rbf_grid": 12}, "llc.n_rbf_grid = 12"),
                                     ({"rbf_layout": "grid", "n_rbf_grid": 11, "n_rbf": 500}, None),
                                     ({"n_rbf": 128}, None)])
def test_rbf_counts(llc, why):
    """numpy's pairwise sum of up to 128 products is mirrored: n_rbf (rows) or n_rbf_grid^2 (grid)."""
    cfg = base()
    ok, got = pbn_fast.supports(replace(cfg, llc=replace(cfg.llc, **llc)))
    assert (ok, got.startswith(why or "")) == (why is None, True), got
