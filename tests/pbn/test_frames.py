"""pbn.load / pbn.load_sweep (pbn.frames): a run as a DataFrame, with units, the error components as
the HLC computes them, the virtual target s and the allocator's limits, from a `pbn simulate`
folder (log.npz) or from a bag; a sweep's runs.csv, typed.

The bags here are written from an in-process run (BagWriter, the topics the graph's nodes
publish), so the bag's frame is checked against the run it came from, step by step.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")

import pbn  # noqa: E402
from pbn.analysis import load_run, target_arc_length  # noqa: E402
from pbn.config import load_config  # noqa: E402
from pbn.frames import COLUMNS, LOG_FILE, frame  # noqa: E402
from pbn.loop import run  # noqa: E402
from pbn.metrics import compute_metrics  # noqa: E402
from pbn.outputs import write_outputs  # noqa: E402
from pbn_interfaces_py.errors import PbnError  # noqa: E402

from run_bags import bag_of_run  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def short_case1(duration: float = 1.0, **sim):
    cfg = load_config(REPO / "config" / "case1.yaml")
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=duration, **sim))


@pytest.fixture(scope="module")
def sim_run():
    return run(short_case1(1.0))


@pytest.fixture(scope="module")
def sim_folder(sim_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    write_outputs(out, compute_metrics(sim_run), [sim_run], figures=False)
    return out


# ------------------------------------------------------------------ a pbn simulate folder
def test_a_simulate_folder_loads_with_units_and_a_time_index(sim_folder, sim_run):
    assert (sim_folder / LOG_FILE).is_file()
    df = pbn.load(sim_folder)
    log = sim_run.log
    assert df.index.name == "t_s" and np.array_equal(df.index.to_numpy(), log["t"])
    assert len(df) == len(log["t"]) == 100
    units = df.attrs["units"]
    assert set(df.columns) | {"t_s"} == set(units)
    for col in df.columns:  # the unit is in the name (but dimensionless and flags)
        assert units[col] in ("1", "bool") or col.endswith("_" + units[col].replace("/", "_")), col
    assert units["vy_rad_s"] == "rad/s" and units["x_e_mm"] == "mm" and units["psi_e_rad"] == "rad"
    for k in ("x", "y", "z", "s", "vy_ref", "vz", "S3", "est_err"):
        name = COLUMNS[k][0]
        assert np.array_equal(df[name].to_numpy(), log[k], equal_nan=True), k
    assert df["hlc_saturated"].dtype == "boolean" and df["allocator_limited"].dtype == "boolean"
    assert df["hlc_saturated"].to_numpy(dtype=float).tolist() == log["hlc_sat"].tolist()
    assert df.attrs["metrics"] == json.loads((sim_folder / "metrics.json").read_text())
    assert df.attrs["config"]["sim"]["duration"] == 1.0 and df.attrs["config_name"] == "case1"
    assert "duration: 1.0" in df.attrs["config_yaml"] and df.attrs["missing"] == []
    assert df.attrs["source"] == {"kind": "log", "path": str(sim_folder / LOG_FILE)}


def test_error_components_are_the_hlcs_of_the_true_tip(sim_folder):
    df = pbn.load(sim_folder)
    e = df[["x_e_mm", "y_e_mm", "z_e_mm", "phi_e_rad", "theta_e_rad", "psi_e_rad"]]
    # at t = 0 the tip is placed at sim.initial_error relative to {P}(0) (pbn.loop.initial_state)
    assert e.iloc[0].to_numpy() == pytest.approx(df.attrs["config"]["sim"]["initial_error"], abs=1e-12)
    # |r| of the components is the metrics' position error (pbn.metrics.tracking_errors)
    r = np.sqrt((e.iloc[:, :3] ** 2).sum(axis=1))
    assert np.allclose(r, df["pos_err_mm"], rtol=0, atol=1e-12)
    assert df["pos_err_mm"].iloc[-1] == pytest.approx(df.attrs["metrics"]["position_error_mm"]["final"], abs=1e-12)
    # the tangent angle from the components: the tip's x axis in {P} is R_e's first column
    c = np.cos(e["theta_e_rad"]) * np.cos(e["psi_e_rad"])
    assert np.allclose(np.arccos(np.clip(c, -1, 1)), df["ang_err_rad"], rtol=0, atol=1e-9)
    assert "HLC's error function" in df.attrs["errors"]


def test_segment_rates_are_the_metrics_rates(sim_folder):
    df = pbn.load(sim_folder)
    rates = df[[f"S{i}_rate_mm_s" for i in range(1, 5)]]
    assert rates.iloc[0].isna().all()
    assert rates.abs().max().max() == pytest.approx(df.attrs["metrics"]["segments"]["max_rate_mm_s"], rel=1e-12)


def test_a_folder_without_a_log_or_with_two_bags_says_what_it_holds(tmp_path):
    (tmp_path / "metrics.json").write_text("{}")
    with pytest.raises(PbnError, match=r"no log\.npz and no bag.*run `pbn simulate` again.*metrics\.json"):
        pbn.load(tmp_path)
    (tmp_path / "a.mcap").write_bytes(b"")
    (tmp_path / "b.mcap").write_bytes(b"")
    with pytest.raises(PbnError, match="2 bags"):
        pbn.load(tmp_path)
    with pytest.raises(PbnError, match="no run at"):
        pbn.load(tmp_path / "nothing.mcap")


def test_without_pandas_the_error_names_the_extra(sim_folder, monkeypatch):
    from pbn._optional import MissingExtraError

    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'pbn\[pandas\]'"):
        pbn.load(sim_folder)
    with pytest.raises(MissingExtraError, match=r"pbn\[pandas\]"):
        pbn.load_sweep(sim_folder)


def test_an_in_process_result_is_a_frame_too(sim_run):
    df = frame(sim_run)
    assert df.attrs["source"] == {"kind": "in-process"} and len(df) == 100
    assert df.attrs["metrics"]["steps"] == sim_run.steps


# ------------------------------------------------------------------ s from the virtual target
def test_target_arc_length_inverts_the_paths_lookup(sim_run):
    path = sim_run.path
    s = np.concatenate([np.linspace(path.s_min, path.s_max, 2001), [60.0, 0.0, -0.5]])
    pts = np.array([path.lookup(v)[0] for v in s])
    R = np.array([path.lookup(v)[1] for v in s])
    assert np.allclose(target_arc_length(path, pts, R), s, rtol=0, atol=1e-9)
    off = pts + [0.0, 0.0, 0.01]  # 10 um off the path: not a virtual target of it
    assert np.isnan(target_arc_length(path, off)).all()
    assert np.isnan(target_arc_length(path, np.full((3, 3), np.nan))).all()


@pytest.fixture(scope="module")
def sim_bag(sim_run, tmp_path_factory):
    return bag_of_run(sim_run, tmp_path_factory.mktemp("bag") / "run.mcap")


def test_a_bags_s_is_the_virtual_targets_arc_length(sim_bag, sim_run):
    r = load_run(sim_bag)
    n = len(r.result.log["t"])
    assert n == len(sim_run.log["t"])
    assert np.allclose(r.result.log["s"], sim_run.log["s"][:n], rtol=0, atol=1e-9)
    assert r.metrics["final_arc_length_mm"] == pytest.approx(sim_run.log["s"][n - 1], abs=1e-9)
    assert not any("virtual target" in m for m in r.missing), r.missing


def test_a_bags_allocator_limits_are_where_the_request_was_not_realised(sim_bag):
    r = load_run(sim_bag)
    lim = r.result.log["alloc_limited"]
    assert lim.tolist() == [float(k % 3 == 0) for k in range(len(lim))]
    assert r.metrics["allocator_limited_fraction"] == pytest.approx(np.mean(lim))


def test_a_bags_frame_has_the_runs_errors_and_the_hlcs_own(sim_bag, sim_folder):
    b, s = pbn.load(sim_bag), pbn.load(sim_folder)
    n = len(b)
    assert b.attrs["source"] == {"kind": "bag", "path": str(sim_bag)}
    assert b.attrs["provenance"]["config_name"] == "case1"
    for c in ("x_e_mm", "y_e_mm", "z_e_mm", "phi_e_rad", "theta_e_rad", "psi_e_rad", "s_mm", "pos_err_mm"):
        assert np.allclose(b[c], s[c].iloc[:n], rtol=0, atol=1e-9), c
    for c in ("x_e_mm", "theta_e_rad"):  # what the HLC published: the same pose, the same errors
        assert np.allclose(b["hlc_" + c], b[c], rtol=0, atol=1e-9)
    assert b["allocator_limited"].dtype == "boolean" and b["allocator_limited"].iloc[0]


def test_a_bag_without_virtual_target_says_so_and_falls_back_to_the_hlcs_errors(sim_run, tmp_path):
    bag = bag_of_run(sim_run, tmp_path / "novt.mcap", vt=False)
    df = pbn.load(bag)
    assert df["s_mm"].isna().all()
    assert any("/pbn/virtual_target" in m and "final_arc_length_mm" in m for m in df.attrs["missing"])
    assert np.allclose(df["x_e_mm"], df["hlc_x_e_mm"], rtol=0, atol=0) and df["x_e_mm"].notna().all()
    assert "tracking_error" in df.attrs["errors"]


# ------------------------------------------------------------------ a sweep
def test_load_sweep_types_the_columns_and_holds_the_spec(tmp_path):
    from pbn.sweep import sweep

    spec = {"fixed": {"sim.duration": 0.5, "sim.dt": 0.01},
            "grid": {"llc.mode": ["pd", "adaptive"], "hlc.kb": {"values": [0.8, 1.2], "relative": True}},
            "success": {"metric": "position_error_mm.final", "below": 5.0}}
    sweep(REPO / "config" / "case1.yaml", spec, tmp_path, workers=0, quiet=True, figures=False, engine="python",
          log=lambda s: None)
    df = pbn.load_sweep(tmp_path)
    assert df.index.name == "run_id" and len(df) == 4
    assert df["status"].dtype == "category" and set(df["status"]) == {"ok"}
    assert df["llc.mode"].dtype == "string" and set(df["llc.mode"]) == {"pd", "adaptive"}
    assert df["hlc.kb[rel]"].dtype == "float64" and sorted(set(df["hlc.kb[rel]"])) == [0.8, 1.2]
    assert df["steps"].dtype == "Int64" and df["bound_violations"].dtype == "Int64"
    assert df["position_error_mm.final"].dtype == "float64"
    assert df["position_error_mm.rms"].dtype == "float64" and df["position_error_mm.rms"].isna().all()  # t < 20 s
    assert df["error"].isna().all()
    assert df.attrs["units"]["position_error_mm.final"] == "mm"
    assert df.attrs["units"]["command_error.rms_vy"] == "rad/s"
    assert df.attrs["units"]["segments.max_rate_mm_s"] == "mm/s"
    assert df.attrs["spec"]["grid"]["llc.mode"] == ["pd", "adaptive"]
    assert df.attrs["summary"]["runs_ok"] == 4
    with pytest.raises(PbnError, match="no runs.csv"):
        pbn.load_sweep(tmp_path / "nowhere")


def test_load_sweep_parses_booleans_and_tuples(tmp_path):
    (tmp_path / "runs.csv").write_text("run_id,status,error,flag,vec,n,x\n"
                                       "a,ok,,True,\"[1.0, 2.0]\",3,nan\n"
                                       "b,failed,boom,False,\"[3.0, 4.0]\",4,\n")
    df = pbn.load_sweep(tmp_path)
    assert df["flag"].dtype == "boolean" and df["flag"].tolist() == [True, False]
    assert df["vec"].tolist() == [(1.0, 2.0), (3.0, 4.0)]
    assert df["n"].dtype == "Int64" and df["x"].isna().all() and df.loc["b", "error"] == "boom"
    assert df.attrs["spec"] is None and df.attrs["summary"] is None
    assert math.isnan(df["x"].iloc[0])
