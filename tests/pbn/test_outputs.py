"""The output folder of a run: metrics.json written atomically, and `pbn run`'s default folder
(one per LLC mode, a previous run never replaced unless asked)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from pbn.cli import main as cli_main
from pbn.outputs import OutputError, default_out, write_json

REPO = Path(__file__).resolve().parents[2]
CASE1 = REPO / "config" / "case1.yaml"


def test_metrics_json_is_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    f = write_json(tmp_path / "metrics.json", {"a": 1})
    assert json.loads(f.read_text()) == {"a": 1}

    def crash(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OutputError, match="disk full"):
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


SHORT = "extends: {case1}\nsim: {{duration: 0.05}}\n"


def _short_config(tmp_path: Path) -> Path:
    f = tmp_path / "short.yaml"
    f.write_text(SHORT.format(case1=CASE1))
    return f


def test_enospc_while_writing_metrics_json_exits_1_with_a_message_and_leaves_no_empty_file(tmp_path, monkeypatch,
                                                                                           capsys):
    import builtins
    import errno

    real_open = builtins.open

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, text):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def full_disk(file, mode="r", *a, **kw):
        f = real_open(file, mode, *a, **kw)
        return Full(f) if "w" in mode and str(file).endswith(".tmp") else f

    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text('{"previous": true}\n')
    monkeypatch.setattr(builtins, "open", full_disk)
    code = cli_main(["simulate", "--config", str(_short_config(tmp_path)), "--out", str(out), "--quiet", "--no-figures"])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert code == 1 and "No space left on device" in err and "metrics.json" in err and "Traceback" not in err
    assert json.loads((out / "metrics.json").read_text()) == {"previous": True}  # the previous file, whole
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]  # no temporary file left


def test_figures_are_moved_into_the_folder_whole(tmp_path):
    code = cli_main(["simulate", "--config", str(_short_config(tmp_path)), "--out", str(tmp_path / "out"), "--quiet"])
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert code == 0 and "metrics.json" in names and any(n.endswith(".png") for n in names)
    assert not [n for n in names if n.startswith(".")]  # the temporary folder is gone
