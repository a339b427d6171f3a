"""Run configuration: validation of YAML data into frozen dataclasses."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import pytest

from pbn.config import RunConfig, build_path, load_config, parse_config
from pbn_hlc.path_config import PathConfig
from pbn_sim.config import SimConfig
from pbn_hlc import HLCConfig
from pbn_interfaces_py.errors import ConfigError, PathError
from pbn_interfaces_py.schema import describe_range, to_dict
from pbn_interfaces_py.needle import NeedleParams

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
    f.write_text("path:\n  kind: csv\n  file: p.csv\nsim:\n  duration: 48.0\n")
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
    assert build_path(parse_config({"path": {"kind": "straight", "length": 50}, "sim": {"duration": 50}})).length == 50.0
    assert PathConfig().kind == "paper"


# ---------------------------------------------------------------- eq. (6) and bad configs of `pbn run`
import os  # noqa: E402
import subprocess  # noqa: E402

import yaml  # noqa: E402

from pbn.cli import main as cli_main  # noqa: E402
from pbn_hlc import check_stability  # noqa: E402


@pytest.mark.parametrize("name", ["case1.yaml", "case2.yaml", "paper_case1.yaml", "paper_case2.yaml"])
def test_shipped_configs_meet_eq6_without_certifying_the_paper_start(name):
    cfg = load_config(REPO / "config" / name)
    h, e0 = cfg.hlc, cfg.sim.initial_error
    rep = check_stability(h.c1, h.c2, h.d1, h.d2, h.epsilon, e0[:3], (e0[4], e0[5]))
    assert rep.c_max > 0
    if name.startswith("paper"):
        assert rep.certifies_start is False   # a printed note, not a config error


@pytest.mark.parametrize("hlc, key", [
    ({"c2": 1e16}, "hlc.c2"),                  # sqrt(c c2) alone exceeds pi/2 - eps at every c
    ({"epsilon": 1.5707963}, "hlc.epsilon"),   # pi/2 - eps ~ 3e-8 rad: no room left
    ({"d1": 1e-300}, "hlc.d1"),                # asin(r / (r + d)) = pi/2 for any c
    ({"d2": 1e-300}, "hlc.d2"),
    ({"c1": 1e300, "d1": 1.0, "d2": 1.0}, None),
])
def test_violated_eq6_is_a_config_error_naming_a_key_that_fixes_it(hlc, key):
    with pytest.raises(ConfigError) as exc:
        parse_config({"hlc": hlc})
    err = exc.value
    assert "eq. (6)" in str(err)
    if key is not None:
        assert err.key == key
    assert err.value == hlc.get(err.key.split(".")[1], err.value)
    # check_stability itself cannot find an admissible c here (its root bracket fails)
    h = parse_config({"hlc": {}}).hlc
    h = dataclasses.replace(h, **hlc)
    with pytest.raises(ValueError):
        check_stability(h.c1, h.c2, h.d1, h.d2, h.epsilon)
    # the named limit is right: a value just inside it loads and is certified for some c > 0
    limit = float(err.allowed.split()[1])
    fixed = limit * (1 + 1e-4) if err.allowed.startswith(">=") else limit * (1 - 1e-4)
    keys = [err.key.split(".")[1]] + (["d1", "d2"] if "too)" in err.allowed else [])
    cfg = parse_config({"hlc": {**hlc, **{k: fixed for k in keys}}})
    assert check_stability(cfg.hlc.c1, cfg.hlc.c2, cfg.hlc.d1, cfg.hlc.d2, cfg.hlc.epsilon).c_max > 0


def test_eq6_not_certifying_the_start_is_not_an_error():
    cfg = parse_config({"sim": {"initial_error": [-50.0, 40.0, 30.0, 0.5, 0.5, 0.5]}})
    h, e0 = cfg.hlc, cfg.sim.initial_error
    assert check_stability(h.c1, h.c2, h.d1, h.d2, h.epsilon, e0[:3], (e0[4], e0[5])).certifies_start is False


def _bad_yaml(tmp_path, section, key, value):
    data = yaml.safe_load((REPO / "config" / "case1.yaml").read_text())
    data.setdefault(section, {})[key] = value
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(data, sort_keys=False))
    return f


@pytest.mark.parametrize("section, key, value, named, allowed", [
    ("safety", "pose_timout", 0.05, "safety.pose_timout", "known keys"),            # unknown key (typo)
    ("safety", "max_jump_mm", "two", "safety.max_jump_mm", "a number"),              # wrong type
    ("faults", "tracker_nan_at", [1.0], "faults.tracker_nan_at", "a number"),
    ("safety", "pose_timeout", 0, "safety.pose_timeout", "0 < value <= 10"),         # out of range
    ("safety", "quaternion_tol", 0.9, "safety.quaternion_tol", "<= 0.5"),
    ("faults", "tracker_jump_at", -5.0, "faults.tracker_jump_at", "-1 <= value"),
    ("faults", "hang_role", "planner", "faults.hang_role", "one of"),
    ("safety", "workspace_min", [0.0, 0.0, 200.0], "safety.workspace_max", "above safety.workspace_min"),
    ("hlc", "c2", 1e16, "hlc.c2", "eq. (6)"),                                         # violated eq. (6)
    ("graph", "sim", "no_such_pkg.node", "graph.sim", "an importable Python module"),  # missing driver
])
def test_pbn_run_with_a_bad_config_exits_2_before_any_node_starts(tmp_path, capsys, monkeypatch,
                                                                  section, key, value, named, allowed):
    f = _bad_yaml(tmp_path, section, key, value)

    def no_process(*a, **k):
        raise AssertionError(f"a node process was started: {a}")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    monkeypatch.setattr(os, "environ", dict(os.environ))  # run_graph exports the domain id before node_specs
    code = cli_main(["run", "--config", str(f), "--out", str(tmp_path / "out"), "--no-figures", "--quiet"])
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("pbn: error: config key"), err
    msg = lines[0]
    assert f"'{named}'" in msg and allowed in msg, msg
    assert repr(value) in msg or str(value) in msg, msg
    assert "started" not in out and "processes, ROS_DOMAIN_ID" not in out, out
    assert not (tmp_path / "out").exists()


def test_the_missing_driver_module_is_caught_by_node_specs_before_any_process(tmp_path):
    from pbn.graph import node_specs

    cfg = load_config(_bad_yaml(tmp_path, "graph", "tracker", "no_such_pkg.tracker"))
    with pytest.raises(ConfigError) as exc:
        node_specs(cfg, tmp_path)
    assert exc.value.key == "graph.tracker" and exc.value.value == "no_such_pkg.tracker"


def test_tracker_source_sections_reach_the_tracker_role():
    """A real tracker source (pbn_tracking) is configured in the run config, like every node."""
    import yaml

    from pbn.config import parse_config
    from pbn.graph import node_params

    from graph_helpers import ROOT

    data = yaml.safe_load((ROOT / "config/case1.yaml").read_text())
    data["igtl"] = {"host": "10.0.0.2", "device": "NeedleTip"}
    data["tracking"] = {"rate_hz": 40.0, "stale_after": 0.2}
    p = node_params(parse_config(data), "tracker", "wall")
    assert p["igtl.host"] == "10.0.0.2" and p["igtl.device"] == "NeedleTip"
    assert p["tracking.rate_hz"] == 40.0 and p["tracking.stale_after"] == 0.2
    assert len(p["tracking.registration"]) == 16


# ---------------------------------------------------------------------- extends
def _write(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(text)
    return f


def test_extends_merges_sections_key_by_key_and_the_extending_file_wins(tmp_path):
    from pbn.config import load_config

    _write(tmp_path, "base.yaml", "hlc: {c1: 2.0, ka: 0.5}\nllc: {mode: pd}\ndescription: base\n")
    cfg = load_config(_write(tmp_path, "child.yaml", "extends: base.yaml\nhlc: {ka: 0.7}\n"))
    assert (cfg.hlc.c1, cfg.hlc.ka, cfg.llc.mode, cfg.description, cfg.name) == (2.0, 0.7, "pd", "base", "child")


def test_extends_keeps_the_extended_file_s_csv_path_relative_to_it(tmp_path):
    from pbn.config import resolve_extends

    (tmp_path / "paths").mkdir()
    _write(tmp_path / "paths", "base.yaml", "path: {kind: csv, file: plan.csv}\n")
    data = resolve_extends(_write(tmp_path, "child.yaml", "extends: paths/base.yaml\npath: {smoothing: 0.1}\n"))
    assert data["path"] == {"kind": "csv", "file": str((tmp_path / "paths" / "plan.csv").resolve()), "smoothing": 0.1}


@pytest.mark.parametrize(("files", "key", "text"), [
    ({"a.yaml": "extends: b.yaml\n", "b.yaml": "extends: a.yaml\n"}, "extends", "a.yaml -> b.yaml -> a.yaml"),
    ({"a.yaml": "extends: missing.yaml\n"}, "extends", "an existing YAML file"),
    ({"a.yaml": "extends: [b.yaml]\n"}, "extends", "the file name of the config"),
])
def test_extends_errors_name_the_key(tmp_path, files, key, text):
    from pbn.config import load_config

    for name, body in files.items():
        _write(tmp_path, name, body)
    with pytest.raises(ConfigError, match=f"'{key}'") as e:
        load_config(tmp_path / "a.yaml")
    assert text in str(e.value)


def test_the_rig_template_is_valid_and_starts_what_it_says(tmp_path):
    from pbn.config import load_config
    from pbn.graph import node_specs

    from graph_helpers import ROOT

    cfg = load_config(ROOT / "config/rig_example.yaml")
    case1 = load_config(ROOT / "config/case1.yaml")
    assert cfg.hlc == case1.hlc and cfg.llc == case1.llc and cfg.allocator == case1.allocator
    specs = {s.role: s for s in node_specs(cfg, tmp_path, clock="wall")}
    assert set(specs) == {"sim", "tracker", "estimator+hlc+llc+allocator", "safety", "slicer"}
    assert "driver:=pbn_drivers.serial_driver:SerialLineDriver" in specs["sim"].argv
    assert specs["tracker"].argv[1:4] == ("-u", "-m", "pbn_tracking.igtl_node")
    assert cfg.graph.realtime_priority == 20 and cfg.igtl.device == "NeedleToTracker"


def test_numbers_in_scientific_notation_are_numbers(tmp_path):
    # PyYAML's YAML 1.1 reads 1e-3 as the string '1e-3'; a config means the number
    f = tmp_path / "sci.yaml"
    f.write_text("sim: {dt: 1e-3, duration: 2.0}\nestimator: {q_f: 1e-6}\n")
    cfg = load_config(f)
    assert cfg.sim.dt == 0.001 and cfg.estimator.q_f == 1e-6


def test_a_duplicate_key_is_an_error_naming_it(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("hlc: {kb: 1.0}\nsim: {duration: 2.0}\nhlc: {kb: 2.0}\n")
    with pytest.raises(ConfigError, match="duplicate key 'hlc'"):
        load_config(f)


# ------------------------------------------------------------------ bad input files (issue 17)
@pytest.mark.parametrize(("body", "text"), [
    (b"\x7fELF\x02\x01\x01\x00\x00\xd0\xff\x00binary", "not UTF-8 (a binary file?)"),
    ("sim: {dt: 0.001}\n".encode("utf-16"), "UTF-16: save it as UTF-8"),
    (b"sim: {dt: 0.001}\x00\n", "NUL bytes"),
])
def test_a_binary_or_utf16_config_is_a_config_error_naming_the_file(tmp_path, body, text):
    f = tmp_path / "bad.yaml"
    f.write_bytes(body)
    with pytest.raises(ConfigError, match="'--config'") as e:
        load_config(f)
    assert text in str(e.value) and "bad.yaml" in str(e.value)


@pytest.mark.parametrize(("target", "text"), [
    ("/etc/passwd", "a run config YAML file (a mapping of sections); it holds a str"),
    (sys.executable, "not UTF-8"),
])
def test_extends_naming_a_system_file_that_is_not_a_config_is_a_config_error(tmp_path, target, text):
    if not Path(target).is_file():
        pytest.skip(f"no {target} here")
    f = tmp_path / "c.yaml"
    f.write_text(f"extends: {target}\n")
    with pytest.raises(ConfigError, match="'extends'") as e:
        load_config(f)
    assert text in str(e.value)


@pytest.mark.parametrize("body", ["", "# only a comment\n"])
def test_an_empty_config_file_is_an_error_naming_the_file(tmp_path, body):
    f = tmp_path / "empty.yaml"
    f.write_text(body)
    with pytest.raises(ConfigError, match="'--config'") as e:
        load_config(f)
    assert "empty.yaml" in str(e.value) and "is empty" in str(e.value)
    f.write_text("{}\n")  # the defaults on purpose
    assert load_config(f).sim == SimConfig()


# ------------------------------------------------------------------ runs the path or the memory cannot hold
def test_an_insertion_past_the_path_s_end_is_a_config_error_naming_the_longest_duration():
    from pbn.config import longest_insertion

    cfg = load_config(REPO / "config/case1.yaml")
    longest = longest_insertion(cfg, build_path(cfg))  # 120 mm at 1 mm/s + the 2.78 mm initial offset
    assert longest == pytest.approx(120.0 + math.dist(cfg.sim.initial_error[:3], (0, 0, 0)))
    for duration, text in ((200.0, "<= 122.782 s"), (longest + 0.5, "<= 122.782 s")):
        with pytest.raises(ConfigError, match=r"'sim\.duration'") as e:
            build_path(dataclasses.replace(
                cfg, sim=dataclasses.replace(cfg.sim, duration=duration)))
        assert text in str(e.value) and "the 120 mm path ends after 120 s at needle.v1 = 1 mm/s" in str(e.value)
    build_path(dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=longest)))


def test_a_run_whose_log_does_not_fit_in_memory_is_refused_with_the_estimate(monkeypatch):
    from pbn import config

    data = {"path": {"kind": "straight", "length": 10000}, "needle": {"v1": 0.1},
            "sim": {"duration": 1e5, "tracker_rate": 0.0}}  # 1e8 control steps: ~110 GB of log
    monkeypatch.setattr(config, "memory_limit_bytes", lambda: 8 << 30)
    with pytest.raises(ConfigError, match=r"'sim\.duration'") as e:
        build_path(parse_config(data))
    assert "1e+08 control steps" in str(e.value) and "~110 GB" in str(e.value) and "8.59 GB" in str(e.value)
    data["sim"]["tracker_rate"] = 10.0  # 1e6 control steps, ~1 GB: runs
    assert build_path(parse_config(data)).length == 10000.0


def test_pbn_simulate_past_the_path_s_end_exits_2_before_running(tmp_path, capsys):
    f = tmp_path / "long.yaml"
    f.write_text(f"extends: {REPO / 'config/case1.yaml'}\nsim: {{duration: 200}}\n")
    assert cli_main(["simulate", "--config", str(f), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "sim.duration" in err and "<= 122.782 s" in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", [0.001, 1.0, 1.99])
def test_a_heartbeat_timeout_under_two_diagnostics_periods_is_refused(value):
    # the nodes publish /diagnostics at 1 Hz: 0.001 s gave a false "node hung" at once
    err, msg = _raises({"safety": {"heartbeat_timeout": value}}, "safety.heartbeat_timeout")
    assert "2 <= value <= 600 s" in msg
    assert parse_config({"safety": {"heartbeat_timeout": 2.0}}).safety.heartbeat_timeout == 2.0


def test_with_values_replaces_dotted_keys_and_validates_each_section():
    cfg = load_config(REPO / "config" / "case1.yaml")
    new = cfg.with_values({"hlc.kb": 0.3, "sim.dt": 0.01, "hlc.kc": 0.2})
    assert (new.hlc.kb, new.hlc.kc, new.sim.dt) == (0.3, 0.2, 0.01)
    assert new.llc == cfg.llc and new.hlc.d1 == cfg.hlc.d1  # the rest untouched
    assert cfg.with_overrides(llc_mode="pd", dt=0.01) == cfg.with_values({"llc.mode": "pd", "sim.dt": 0.01})
    with pytest.raises(ConfigError, match="sim.dt"):
        cfg.with_values({"sim.dt": -1.0})
