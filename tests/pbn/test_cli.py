"""The command line on bad input and output (issue 17): every case a one-line message and an exit
code, never a traceback; checks that come before anything starts. In-process `main()` calls;
`pbn run` with run_graph replaced, so no graph starts."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pbn.cli import main
from pbn_record.reader import scan
from pbn_record.writer import BagWriter

REPO = Path(__file__).resolve().parents[2]
CASE1 = REPO / "config" / "case1.yaml"


@pytest.fixture
def graph_runs(monkeypatch):
    """run_graph replaced by a list of the `out` folders it was called with (no graph starts)."""
    import pbn.run

    outs: list[Path] = []
    monkeypatch.setattr(pbn.run, "run_graph", lambda cfg, *, out, **kw: outs.append(out))
    return outs


def _bag(path: Path, n: int = 3) -> Path:
    with BagWriter(path) as w:
        w.add_topic("/chatter", "std_msgs/msg/String", [], "RIHS01_" + "0" * 64, schema_text="string data")
        for i in range(n):
            w.write("/chatter", b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", i, i)
    return path


def _error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


# ------------------------------------------------------------------ output folders, checked first
def test_out_under_a_file_is_refused_before_anything_runs(tmp_path, capsys, graph_runs):
    (tmp_path / "afile").write_text("x")
    for cmd in (["run"], ["simulate", "--quiet"]):
        assert main([*cmd, "--config", str(CASE1), "--out", str(tmp_path / "afile" / "sub")]) == 2
        err = _error(capsys)
        assert "'--out'" in err and f"{tmp_path / 'afile'} is a file" in err
    assert graph_runs == []


def test_a_read_only_out_folder_is_refused_before_anything_runs(tmp_path, capsys, graph_runs, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(p) == ro else real_access(p, mode, **kw))
    assert main(["run", "--config", str(CASE1), "--out", str(ro)]) == 2
    assert "a writable folder (this one is read-only" in _error(capsys) and graph_runs == []


def test_report_into_a_folder_that_cannot_be_made_is_a_message(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert main(["report", str(_bag(tmp_path / "b.mcap")), "--out", str(tmp_path / "afile" / "r")]) == 2
    assert "is a file" in _error(capsys)


# ------------------------------------------------------------------ --record
def test_record_onto_an_existing_bag_needs_force(tmp_path, capsys, graph_runs):
    bag = _bag(tmp_path / "case1.mcap")
    args = ["run", "--config", str(CASE1), "--record", str(bag), "--out", str(tmp_path / "out")]
    assert main(args) == 2
    err = _error(capsys)
    assert f"'--record': got '{bag}'" in err and "pass --force to overwrite it, or choose another name" in err
    assert graph_runs == [] and len(scan(bag).messages) == 3  # untouched
    assert main(args + ["--force"]) == 0 and graph_runs == [tmp_path / "out"]


def test_record_into_a_missing_folder_is_accepted_and_under_a_file_is_refused(tmp_path, capsys):
    from pbn.config import load_config
    from pbn.run import check_options

    cfg = load_config(CASE1)
    check_options(cfg, "sim", tmp_path / "new" / "sub" / "b.mcap")  # (prepare() creates it)
    assert not (tmp_path / "new").exists()
    (tmp_path / "afile").write_text("x")
    from pbn_interfaces_py.errors import ConfigError

    with pytest.raises(ConfigError, match="'--record'") as e:
        check_options(cfg, "sim", tmp_path / "afile" / "b.mcap")
    assert "is a file" in str(e.value)


# ------------------------------------------------------------------ pbn bag
def test_bag_info_into_a_closed_pipe_exits_quietly(tmp_path, capsys, monkeypatch):
    import sys

    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

        def fileno(self):
            raise OSError("no file descriptor")

    bag = _bag(tmp_path / "b.mcap")
    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["bag", "info", str(bag)]) == 141  # as a shell reports a command SIGPIPE ended
    monkeypatch.undo()
    assert _error(capsys) == ""


def test_bag_recover_onto_an_existing_bag_needs_force(tmp_path, capsys):
    src, dst = _bag(tmp_path / "a.mcap", 3), _bag(tmp_path / "b.mcap", 1)
    assert main(["bag", "recover", str(src), "-o", str(dst)]) == 1
    assert "b.mcap: the file exists; pass --force to overwrite it" in _error(capsys)
    assert len(scan(dst).messages) == 1
    assert main(["bag", "recover", str(src), "-o", str(dst), "--force"]) == 0
    assert len(scan(dst).messages) == 3


def test_demo_script_passes_force_so_a_second_run_replaces_the_first():
    text = (REPO / "tools" / "demo.sh").read_text()
    assert "--force" in text.split("pbn run", 1)[1]
