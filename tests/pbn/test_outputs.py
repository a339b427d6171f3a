"""The output folder of a run: metrics.json written atomically, and `pbn run`'s default folder
(one per LLC mode, a previous run never replaced unless asked)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from pbn.cli import main as cli_main
from pbn.outputs import default_out, write_json

REPO = Path(__file__).resolve().parents[2]
CASE1 = REPO / "config" / "case1.yaml"


def test_metrics_json_is_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    f = write_json(tmp_path / "metrics.json", {"a": 1})
    assert json.loads(f.read_text()) == {"a": 1}

    def crash(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        write_json(f, {"a": 2})
    assert json.loads(f.read_text()) == {"a": 1}  # the previous file, intact
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]  # no temporary file left


@pytest.fixture
def fake_run(tmp_path, monkeypatch):
    """`pbn run` in tmp_path with run_graph replaced by a recorder of its `out` (no graph starts)."""
    import pbn.run

    monkeypatch.chdir(tmp_path)
    outs: list[Path] = []
    monkeypatch.setattr(pbn.run, "run_graph", lambda cfg, *, out, **kw: outs.append(out))
    return outs


def _previous_run(folder: Path) -> Path:
    folder.mkdir(parents=True)
    f = folder / "metrics.json"
    f.write_text('{"llc": "previous"}\n')
    return f


def test_the_default_folder_depends_on_the_llc_mode():
    assert default_out("case1", "graph", "pd") == Path("runs/case1-graph-pd")
    assert default_out("case1", "graph", "adaptive") == Path("runs/case1-graph-adaptive")
    assert default_out("case1", "", "pd") == Path("runs/case1-pd")  # pbn simulate's, unchanged


def test_pbn_run_pd_does_not_touch_the_adaptive_runs_folder(fake_run):
    adaptive = _previous_run(Path("runs/case1-graph-adaptive"))
    assert cli_main(["run", "--config", str(CASE1), "--llc", "pd", "--quiet"]) == 0
    assert cli_main(["run", "--config", str(CASE1), "--llc", "adaptive", "--force", "--quiet"]) == 0
    assert fake_run == [Path("runs/case1-graph-pd"), Path("runs/case1-graph-adaptive")]
    assert adaptive.read_text() == '{"llc": "previous"}\n'  # (the fake run wrote nothing)


def test_a_previous_run_in_the_default_folder_is_kept_unless_asked(fake_run, capsys):
    previous = _previous_run(Path("runs/case1-graph-pd"))
    assert cli_main(["run", "--config", str(CASE1), "--llc", "pd", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "runs/case1-graph-pd/metrics.json exists" in err and "--out" in err and "--force" in err, err
    assert fake_run == [] and previous.read_text() == '{"llc": "previous"}\n'  # refused before anything ran
    assert cli_main(["run", "--config", str(CASE1), "--llc", "pd", "--force", "--quiet"]) == 0
    assert cli_main(["run", "--config", str(CASE1), "--llc", "pd", "--out", "runs/case1-graph-pd", "--quiet"]) == 0
    assert fake_run == [Path("runs/case1-graph-pd")] * 2  # --force, or naming the folder, asks for it
