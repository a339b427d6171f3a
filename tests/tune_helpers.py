"""What the `pbn tune` tests share: a small spec (two gains, short runs) and the ConfigError a bad
spec raises."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbn.tune import parse_spec
from pbn_interfaces_py.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "config" / "case1.yaml"
GAINS = {"hlc.kb": {"low": 0.05, "high": 0.6, "log": True},  # around the shipped 0.17
         "llc.kp": {"low": 0.5, "high": 2.0, "relative": True}}
FIXED = {"sim.dt": 0.01, "sim.duration": 5.0, "sim.metrics_after": 1.0}
DISTURBANCE = {"disturbance.scale": {"dist": "uniform", "low": 0.5, "high": 1.5}}
PLANT_AND_START = {"sim.initial_error": {"dist": "uniform", "low": 0.0, "high": 1.5, "relative": True},
                   "needle.kmin": {"dist": "uniform", "low": 0.95, "high": 1.05, "relative": True}}


def tune_spec(n: int, params: dict, **extra) -> dict:
    """A spec searching GAINS over `n` scenarios drawn from `params`, FIXED short runs, `n` trials;
    `extra` on top."""
    spec = {"gains": {k: dict(v) for k, v in GAINS.items()}, "fixed": dict(FIXED),
            "scenarios": {"n": n, "seed": 3, "params": params}, "trials": n}
    spec.update(extra)
    return spec


def spec_error(data) -> ConfigError:
    """The ConfigError parse_spec raises for `data` (fails the test if it raises none)."""
    with pytest.raises(ConfigError) as ei:
        parse_spec(data)
    return ei.value
