"""EstimatorConfig: defaults, validation through schema.build, cross-field checks naming the key."""

from __future__ import annotations

import dataclasses

import pytest

from pbn_estimator import EstimatorConfig
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build, to_dict


def test_defaults_are_an_aurora_like_tracker_and_the_filter_is_off():
    c = build(EstimatorConfig, None, "estimator")
    assert c == EstimatorConfig()
    assert (c.enabled, c.sigma_p_mm, c.sigma_theta_rad, c.five_dof, c.latency, c.history) == \
        (False, 0.05, 0.002, False, 0.0, 0.5)
    assert build(EstimatorConfig, to_dict(c), "estimator") == c


def test_every_field_has_a_doc_and_numbers_a_unit_and_range():
    for f in dataclasses.fields(EstimatorConfig):
        assert f.metadata["doc"], f.name
        if f.type in ("float", "int"):
            assert f.metadata["unit"] and f.metadata["lo"] is not None, f.name


@pytest.mark.parametrize("data, key", [
    ({"sigma_p_mm": 0.0}, "estimator.sigma_p_mm"),
    ({"q_f": -1e-9}, "estimator.q_f"),
    ({"gate_probability": 1.5}, "estimator.gate_probability"),
    ({"five_dof": 1}, "estimator.five_dof"),
    ({"nis_window": 2.5}, "estimator.nis_window"),
    ({"sigma_p": 0.05}, "estimator.sigma_p"),
])
def test_bad_values_name_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        build(EstimatorConfig, data, "estimator")
    assert err.value.key == key


@pytest.mark.parametrize("data, key, words", [
    ({"latency": 0.6, "history": 0.5}, "estimator.latency", "history"),
    ({"q_p": 0.0, "q_theta": 0.0, "q_f": 0.0}, "estimator.q_f", "process noise"),
    ({"gate_probability": 0.5}, "estimator.gate_probability", "good samples"),
])
def test_inconsistent_values_raise_naming_the_key(data, key, words):
    with pytest.raises(ConfigError) as err:
        build(EstimatorConfig, data, "estimator")
    assert err.value.key == key and words in str(err.value)
    with pytest.raises(ConfigError):
        EstimatorConfig(**data)


def test_a_gate_of_0_or_1_is_allowed_and_means_no_gate():
    assert build(EstimatorConfig, {"gate_probability": 0.0}).gate_probability == 0.0
    assert build(EstimatorConfig, {"gate_probability": 1.0}).gate_probability == 1.0
