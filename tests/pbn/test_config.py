"""Run configuration: validation of YAML data into frozen dataclasses."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from pbn.config import PathConfig, RunConfig, SimConfig, build_path, load_config, parse_config
from pbn_hlc import HLCConfig
from pbn_interfaces_py.errors import ConfigError, PathError
from pbn_interfaces_py.schema import describe_range, to_dict
from pbn_sim import NeedleParams

REPO = Path(__file__).resolve().parents[2]


def _meta(cls, name):
    return dict(next(f for f in dataclasses.fields(cls) if f.name == name).metadata)


def _raises(data, key):
    with pytest.raises(ConfigError) as exc:
        parse_config(data)
    msg = str(exc.value)
    assert key in msg, msg
    return exc.value, msg


def test_defaults():
    cfg = parse_config(None)
    assert isinstance(cfg, RunConfig)
    assert cfg.hlc == HLCConfig() and cfg.needle == NeedleParams() and cfg.sim == SimConfig()
    assert cfg.name == "run"


@pytest.mark.parametrize("data, key", [
    ({"hlc": {"kbb": 15.0}}, "hlc.kbb"),
    ({"sim": {"time_step": 0.01}}, "sim.time_step"),
    ({"needle": {"kmin": 0.01, "k_min": 0.01}}, "needle.k_min"),
    ({"planner": {}}, "planner"),
])
def test_unknown_key(data, key):
    err, msg = _raises(data, key)
    assert err.key == key
    assert "known keys" in msg
    section = key.split(".")[0]
    if "." in key:   # the allowed text lists the section's fields
        cls = {"hlc": HLCConfig, "sim": SimConfig, "needle": NeedleParams}[section]
        for f in dataclasses.fields(cls):
            assert f.name in msg


@pytest.mark.parametrize("data, key, cls, name", [
    ({"hlc": {"kb": "fast"}}, "hlc.kb", HLCConfig, "kb"),
    ({"hlc": {"kb": True}}, "hlc.kb", HLCConfig, "kb"),
    ({"sim": {"dt": [0.01]}}, "sim.dt", SimConfig, "dt"),
    ({"needle": {"kmin": None}}, "needle.kmin", NeedleParams, "kmin"),
    ({"sim": {"seed": 1.5}}, "sim.seed", SimConfig, "seed"),
])
def test_wrong_type(data, key, cls, name):
    err, msg = _raises(data, key)
    assert err.key == key
    assert describe_range(_meta(cls, name)) in msg


def test_wrong_type_texts():
    _, msg = _raises({"hlc": {"kb": "fast"}}, "hlc.kb")
    assert "a number" in msg and "0 < value" in msg and "1/s" in msg
    _, msg = _raises({"hlc": {"saturate": 1}}, "hlc.saturate")
    assert "true or false" in msg
    _, msg = _raises({"llc": {"mode": 3}}, "llc.mode")
    assert "a string" in msg
    _, msg = _raises({"sim": {"initial_error": 0.0}}, "sim.initial_error")
    assert "a list" in msg


@pytest.mark.parametrize("data, key, text", [
    ({"hlc": {"kb": 0.0}}, "hlc.kb", "0 < value"),            # lo open
    ({"hlc": {"kb": -3.0}}, "hlc.kb", "0 < value"),
    ({"sim": {"dt": 1.0}}, "sim.dt", "1e-05 <= value <= 0.1 s"),
    ({"sim": {"dt": 1e-6}}, "sim.dt", "1e-05 <= value <= 0.1 s"),
    ({"needle": {"kmin": 0.5}}, "needle.kmin", "0 < value <= 0.1 1/mm"),
    ({"needle": {"kmin": 0.0}}, "needle.kmin", "0 < value <= 0.1 1/mm"),
    ({"hlc": {"epsilon": math.pi / 2}}, "hlc.epsilon", "< 1.5708"),   # hi open
    ({"llc": {"mode": "fuzzy"}}, "llc.mode", "one of 'adaptive', 'pd', 'ideal'"),
    ({"llc": {"n_rbf": 0}}, "llc.n_rbf", "1 <= value <= 1000"),
    ({"sim": {"dt": float("nan")}}, "sim.dt", "a finite number"),
    ({"sim": {"initial_error": [0, 0, 0, 0, 0]}}, "sim.initial_error", "exactly 6"),
    ({"sim": {"initial_error": [0, 0, 0, 0, 0, 2000]}}, "sim.initial_error[5]", "-1000 <= value <= 1000"),
    ({"allocator": {"weights": [1, 1, 0, 1]}}, "allocator.weights[2]", "0 < value"),
    ({"disturbance": {"terms": [{"kind": "sin", "amp": 2.0}]}}, "amp", "-1 <= value <= 1"),
])
def test_out_of_range(data, key, text):
    err, msg = _raises(data, key)
    assert text in msg, msg


def test_out_of_range_message_uses_the_field_spec():
    for data, key, cls, name in [({"sim": {"dt": 1.0}}, "sim.dt", SimConfig, "dt"),
                                 ({"needle": {"kmin": 0.5}}, "needle.kmin", NeedleParams, "kmin"),
                                 ({"hlc": {"kb": 0.0}}, "hlc.kb", HLCConfig, "kb")]:
        err, msg = _raises(data, key)
        assert err.key == key and err.allowed == describe_range(_meta(cls, name))
        assert repr(data[key.split(".")[0]][name]) in msg


def test_cross_field_checks_name_the_keys():
    _, msg = _raises({"needle": {"kmin": 0.02, "kmax": 0.015}}, "needle.kmin")
    assert "needle.kmax" in msg
    _raises({"allocator": {"b_lower": 10.0, "b_upper": 5.0}}, "allocator.b_upper")
    _raises({"llc": {"rbf_min": 0.1, "rbf_max": -0.1}}, "llc.rbf_max")
    _raises({"sim": {"initial_error": [0, 0, 0, 0, 2.0, 0]}}, "sim.initial_error")


def test_in_range_values_accepted():
    cfg = parse_config({"hlc": {"kb": 3, "printed_signs": True}, "sim": {"dt": 0.1, "seed": 7},
                        "needle": {"kmin": 0.1, "kmax": 0.1},
                        "disturbance": {"terms": [{"channel": "z", "kind": "ramp", "amp": 1e-5}], "scale": 2}})
    assert cfg.hlc.kb == 3.0 and isinstance(cfg.hlc.kb, float) and cfg.hlc.printed_signs
    assert cfg.sim.dt == 0.1 and cfg.sim.seed == 7 and isinstance(cfg.sim.seed, int)
    assert cfg.needle.kmin == 0.1
    assert cfg.disturbance.terms[0].kind == "ramp" and cfg.disturbance(1.0) == (0.0, 2e-5)
    # to_dict is the inverse of build
    assert parse_config(to_dict(cfg)) == cfg


def test_root_must_be_mapping():
    with pytest.raises(ConfigError, match="<root>"):
        parse_config([1, 2, 3])


def test_load_config_missing_file(tmp_path):
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / "nope.yaml")
    assert "nope.yaml" in str(exc.value) and exc.value.key == "--config"


def test_load_config_invalid_yaml(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("hlc: {kb: [1, 2\n")
    with pytest.raises(ConfigError, match="valid YAML"):
        load_config(f)


def test_load_config_reports_dotted_key(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("sim:\n  dt: 0.5\n")
    with pytest.raises(ConfigError, match=r"sim\.dt"):
        load_config(f)


def test_load_config_sets_name_and_base_dir(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("hlc:\n  kb: 12.0\n")
    cfg = load_config(f)
    assert cfg.name == "mine" and Path(cfg.base_dir) == tmp_path.resolve() and cfg.hlc.kb == 12.0


@pytest.mark.parametrize("name", ["paper_case1.yaml", "paper_case2.yaml"])
def test_shipped_configs_load(name):
    f = REPO / "config" / name
    if not f.is_file():
        pytest.skip(f"{f} not present")
    cfg = load_config(f)
    assert cfg.needle.kmax == 0.015 and cfg.hlc.c1 == 1.1


def test_with_overrides_revalidates():
    cfg = parse_config({})
    assert cfg.with_overrides(llc_mode="pd", dt=0.01).llc.mode == "pd"
    with pytest.raises(ConfigError, match=r"llc\.mode"):
        cfg.with_overrides(llc_mode="magic")
    with pytest.raises(ConfigError, match=r"sim\.dt"):
        cfg.with_overrides(dt=5.0)


def test_build_path_csv(tmp_path):
    pts = "\n".join(f"{x},{0.001 * x * x},0" for x in range(0, 50, 2))
    (tmp_path / "p.csv").write_text("x,y,z\n" + pts + "\n")
    f = tmp_path / "c.yaml"
    f.write_text("path:\n  kind: csv\n  file: p.csv\n")
    path = build_path(load_config(f))
    assert path.length == pytest.approx(48.0, rel=0.01)
    bad = parse_config({"path": {"kind": "csv", "file": "missing.csv"}}, base_dir=str(tmp_path))
    with pytest.raises(ConfigError, match=r"path\.file"):
        build_path(bad)
    with pytest.raises(ConfigError, match=r"path\.file"):
        build_path(parse_config({"path": {"kind": "csv"}}))


def test_build_path_checks_kmax():
    with pytest.raises(PathError, match="Kmax"):
        build_path(parse_config({"path": {"kind": "helix", "curvature": 0.05, "torsion": 0.0}}))
    assert build_path(parse_config({"path": {"kind": "straight", "length": 50}})).length == 50.0
    assert PathConfig().kind == "paper"
