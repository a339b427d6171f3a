"""Config validation (`schema.build`) on small dataclasses of its own: every kind of field, every
error naming the full dotted key; and the error hierarchy. The run config's own sections are
checked through `parse_config` in tests/pbn/test_config.py."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbn_interfaces_py import errors
from pbn_interfaces_py.errors import ConfigError, PbnError
from pbn_interfaces_py.schema import build, describe_range, spec, to_dict


@dataclass(frozen=True)
class Inner:
    gain: float = field(default=1.0, metadata=spec(0.0, 10.0, lo_open=True, unit="1/s"))
    mode: str = field(default="pd", metadata=spec(choices=("pd", "adaptive")))


@dataclass(frozen=True)
class Outer:
    count: int = field(default=3, metadata=spec(1, 100))
    rate: float = field(default=0.5, metadata=spec(hi=1.0, hi_open=True, unit="Hz"))
    free: float = 0.0
    enabled: bool = False
    name: str = "x"
    point: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata=spec(-5.0, 5.0, length=3, unit="mm"))
    weights: tuple[float, ...] = field(default=(1.0,), metadata=spec(lo=0.0))
    # (typing.Optional: schema.py does not recognise a PEP 604 `float | None` yet)
    limit: Optional[float] = field(default=None, metadata=spec(0.0, 2.0))  # noqa: UP007
    inner: Inner = field(default_factory=Inner)
    derived: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        if self.limit is not None and self.limit > self.rate + 1.0:
            raise ValueError(f"limit ({self.limit}) must be <= rate + 1 ({self.rate + 1.0})")


def _error(data, prefix="cfg") -> ConfigError:
    with pytest.raises(ConfigError) as e:
        build(Outer, data, prefix)
    return e.value


@pytest.mark.parametrize("md, text", [
    (spec(0.0, 10.0, lo_open=True, unit="1/s"), "0 < value <= 10 1/s"),
    (spec(1, 100), "1 <= value <= 100"),
    (spec(hi=1.0, hi_open=True, unit="Hz"), "value < 1 Hz"),
    (spec(lo=0.0), "0 <= value"),
    (spec(), "any finite number"),
    (spec(unit="mm"), "any finite number mm"),
    (spec(1e-5, 0.1, unit="s"), "1e-05 <= value <= 0.1 s"),
    (spec(choices=("pd", "adaptive")), "one of 'pd', 'adaptive'"),
])
def test_describe_range(md, text):
    assert describe_range(md) == text


def test_defaults_and_what_build_accepts_as_is():
    d = build(Outer, None)
    assert d == Outer() and build(Outer, {}) == d
    assert build(Outer, d) is d  # an already built config passes through


def test_values_are_converted_to_the_field_types():
    c = build(Outer, {"count": 7.0, "rate": 0, "free": -1e300, "point": [1, 2, 3], "weights": (2, 3),
                      "limit": 1, "inner": {"gain": 10}})
    assert c.count == 7 and isinstance(c.count, int)
    assert isinstance(c.rate, float) and isinstance(c.inner.gain, float) and c.limit == 1.0
    assert c.point == (1.0, 2.0, 3.0) and isinstance(c.point, tuple) and c.weights == (2.0, 3.0)
    assert build(Outer, {"limit": None}).limit is None


@pytest.mark.parametrize("data, key, allowed", [
    ({"count": 0}, "cfg.count", "1 <= value <= 100"),
    ({"count": 101}, "cfg.count", "1 <= value <= 100"),
    ({"rate": 1.0}, "cfg.rate", "value < 1 Hz"),                        # hi open
    ({"inner": {"gain": 0.0}}, "cfg.inner.gain", "0 < value <= 10 1/s"),  # lo open, nested key
    ({"inner": {"gain": 10.5}}, "cfg.inner.gain", "0 < value <= 10 1/s"),
    ({"limit": -0.1}, "cfg.limit", "0 <= value <= 2"),                   # optional, still checked
    ({"point": [0, 0, 6]}, "cfg.point[2]", "-5 <= value <= 5 mm"),      # items named by index
    ({"weights": [1, -1]}, "cfg.weights[1]", "0 <= value"),
])
def test_out_of_range_names_the_key_and_the_range(data, key, allowed):
    err = _error(data)
    assert (err.key, err.allowed) == (key, allowed)
    value = err.value
    assert str(err) == f"config key '{key}': got {value!r}; allowed: {allowed}"


@pytest.mark.parametrize("data, key, text", [
    ({"count": 2.5}, "cfg.count", "an integer (1 <= value <= 100)"),
    ({"count": "3"}, "cfg.count", "an integer"),
    ({"rate": True}, "cfg.rate", "a number (value < 1 Hz)"),      # a bool is not a number
    ({"rate": "0.5"}, "cfg.rate", "a number"),
    ({"free": None}, "cfg.free", "a number (any finite number)"),
    ({"free": math.inf}, "cfg.free", "a finite number"),
    ({"free": math.nan}, "cfg.free", "a finite number"),
    ({"enabled": 1}, "cfg.enabled", "true or false"),
    ({"enabled": "yes"}, "cfg.enabled", "true or false"),
    ({"name": 3}, "cfg.name", "a string"),
    ({"inner": {"mode": 1}}, "cfg.inner.mode", "a string, one of 'pd', 'adaptive'"),
    ({"inner": {"mode": "fuzzy"}}, "cfg.inner.mode", "one of 'pd', 'adaptive'"),
    ({"point": 1.0}, "cfg.point", "a list of 3 items"),
    ({"point": [1, 2]}, "cfg.point", "a list of exactly 3 items"),
    ({"point": [1, 2, 3, 4]}, "cfg.point", "a list of exactly 3 items"),
    ({"point": [1, "b", 3]}, "cfg.point[1]", "a number"),
    ({"weights": {"a": 1}}, "cfg.weights", "a list"),
    ({"inner": [1]}, "cfg.inner", "a mapping of keys to values"),
])
def test_wrong_types_name_the_key_and_what_is_allowed(data, key, text):
    err = _error(data)
    assert err.key == key and text in err.allowed, (err.key, err.allowed)


def test_unknown_keys_are_errors_listing_the_known_ones():
    err = _error({"zeta": 1, "alpha": 2, "count": 5})
    assert err.key == "cfg.alpha" and err.value == 2  # the first unknown key, sorted
    known = [f.name for f in dataclasses.fields(Outer) if f.init]
    assert err.allowed == "known keys of 'cfg' are: " + ", ".join(sorted(known))
    assert "derived" not in err.allowed  # init=False fields are not keys
    nested = _error({"inner": {"gian": 1.0}})
    assert nested.key == "cfg.inner.gian" and nested.allowed == "known keys of 'cfg.inner' are: gain, mode"
    assert build_error_without_prefix({"bogus": 1}).key == "bogus"


def build_error_without_prefix(data) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        build(Outer, data)
    return e.value


def test_a_non_mapping_names_the_section_or_the_root():
    assert _error([1, 2]).key == "cfg"
    err = build_error_without_prefix("text")
    assert err.key == "<root>" and err.allowed == "a mapping of keys to values"


def test_cross_field_checks_become_config_errors_of_the_section():
    err = _error({"rate": 0.5, "limit": 2.0})
    assert err.key == "cfg" and err.value == {"rate": 0.5, "limit": 2.0}
    assert err.allowed == "limit (2.0) must be <= rate + 1 (1.5)"
    assert isinstance(err.__cause__, ValueError)


def test_an_unsupported_field_type_is_a_programming_error():
    @dataclass(frozen=True)
    class Bad:
        items: list = field(default_factory=list)

    with pytest.raises(TypeError, match="unsupported config field type"):
        build(Bad, {"items": [1]}, "bad")


def test_to_dict_is_plain_data_without_derived_fields():
    d = to_dict(build(Outer, {"point": [1, 2, 3], "inner": {"mode": "adaptive"}}))
    assert d["point"] == [1.0, 2.0, 3.0] and d["inner"] == {"gain": 1.0, "mode": "adaptive"}
    assert "derived" not in d and d["limit"] is None


@settings(max_examples=200, deadline=None)
@given(count=st.integers(1, 100), rate=st.floats(-1e6, 1.0, exclude_max=True),
       point=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
       weights=st.lists(st.floats(0.0, 1e6), max_size=5),
       gain=st.floats(0.0, 10.0, exclude_min=True), mode=st.sampled_from(["pd", "adaptive"]),
       enabled=st.booleans())
def test_build_of_to_dict_is_the_identity(count, rate, point, weights, gain, mode, enabled):
    c = build(Outer, {"count": count, "rate": rate, "point": point, "weights": weights, "enabled": enabled,
                      "inner": {"gain": gain, "mode": mode}})
    assert build(Outer, to_dict(c)) == c


def test_every_error_is_a_pbn_error_of_the_builtin_kind_callers_expect():
    assert issubclass(ConfigError, ValueError) and issubclass(errors.PathError, ValueError)
    assert issubclass(errors.SolverError, RuntimeError) and issubclass(errors.StateError, RuntimeError)
    for cls in (ConfigError, errors.PathError, errors.SolverError, errors.StateError):
        assert issubclass(cls, PbnError)
    e = ConfigError("sim.dt", 5.0, "1e-05 <= value <= 0.1 s")
    assert (e.key, e.value, e.allowed) == ("sim.dt", 5.0, "1e-05 <= value <= 0.1 s")
    assert str(e) == "config key 'sim.dt': got 5.0; allowed: 1e-05 <= value <= 0.1 s"


def test_step_params_are_validated_by_name():
    from pbn_interfaces_py.errors import ConfigError
    from pbn_interfaces_py.schema import build
    from pbn_interfaces_py.step_params import StepParams

    assert build(StepParams, {"joints_pairing": "latest", "control_period": 0.025}, "step").control_period == 0.025
    for key, value in (("joints_pairing", "newest"), ("clock_mode", "ros"), ("control_period", 0.0),
                       ("initial_state", [0.0] * 5)):
        with pytest.raises(ConfigError, match=f"step.{key}"):
            build(StepParams, {key: value}, "step")
