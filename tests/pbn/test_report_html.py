"""`pbn report`'s page (pbn.report_html, pbn.report_plotly): human metric labels with units (no
raw dotted keys), every n/a metric listed with why ("nothing missing" only when nothing is),
interactive plotly figures (inlined, one legend group per run, shading), the PNG figures kept,
several runs over a common window; and the page rendered by headless Chromium without a
JavaScript error (graph lane: it starts a browser process).

The bags are written from short in-process Case 1 runs (tests/run_bags.py)."""

from __future__ import annotations

import dataclasses
import html
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.loop import run
from pbn.metrics import compute_metrics, flatten
from pbn.report import report
from pbn.report_html import metric_label

from run_bags import bag_of_run

REPO = Path(__file__).resolve().parents[2]


def case1(duration: float, dt: float = 0.001):
    cfg = load_config(REPO / "config" / "case1.yaml")
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=duration, dt=dt))


@pytest.fixture(scope="module", autouse=True)
def _quick_figures():
    """The page is what is tested here, not the figures' resolution (tests/pbn/test_plots.py): PNG
    at 50 dpi, no PDF, to keep the unit lane quick."""
    from pbn import plots

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plots, "DPI", 50)
        mp.setattr(plots, "FORMATS", (".png",))
        yield


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    """A 2 s run: the metrics over t >= 20 s are n/a."""
    return bag_of_run(run(case1(2.0)), tmp_path_factory.mktemp("short") / "short.mcap")


@pytest.fixture(scope="module")
def full_bag(tmp_path_factory):
    """A 21 s run: every metric has a value."""
    return bag_of_run(run(case1(21.0, dt=0.01)), tmp_path_factory.mktemp("full") / "full.mcap")


@pytest.fixture(scope="module")
def short_page(short_bag, tmp_path_factory):
    res = report([short_bag], tmp_path_factory.mktemp("rep"))
    return res, res.html.read_text()


def visible(page: str) -> str:
    """The text a reader sees: no scripts, styles, tags or attributes."""
    body = re.sub(r"<(script|style)\b.*?</\1>", " ", page, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", " ", body))


def test_every_metric_has_a_human_label_with_its_unit():
    m = compute_metrics(run(case1(0.5, dt=0.01)))
    for key in flatten(m):
        lab = metric_label(key)
        assert not re.search(r"[a-z_]\.[a-z_]", lab), (key, lab)
        if key.endswith(("_mm", "_rad", "_s")) or key.split(".")[0].endswith(("_mm", "_rad")):
            assert "[" in lab and "]" in lab, (key, lab)
    assert metric_label("position_error_mm.rms", 20.0) == "position error |r|, RMS, t ≥ 20 s [mm]"
    assert metric_label("command_error.rms_vy") == "command error: RMS of v_y − v_y,ref, t ≥ 20 s [rad/s]"
    assert metric_label("feasibility.at_mm") == "feasibility: at [mm]"  # a key without a label of its own


def test_the_page_shows_no_raw_dotted_keys(short_page):
    res, page = short_page
    text = visible(page)
    keys = [k for k in flatten(res.metrics[0], skip=("bag",)) if "." in k]
    assert keys and not [k for k in keys if k in text]
    assert "position error |r|, RMS, t ≥ 20 s [mm]" in text
    assert 'data-key="position_error_mm.rms"' in page  # machine-readable, not shown


def test_na_metrics_are_listed_with_why_and_nothing_missing_is_not_said(short_page, capsys):
    res, page = short_page
    text = visible(page)
    assert "nothing missing" not in text
    for lab in ("position error |r|, RMS, t ≥ 20 s [mm]", "command error: RMS of v_z − v_z,ref, t ≥ 20 s [rad/s]"):
        assert f"{lab}: n/a (the run ends at t = 1.99 s, before the metrics window starts (t ≥ 20 s))" in text
    assert page.count('<td class="na">n/a</td>') == 8
    assert "allocator limited [share of steps]" in text and "virtual target s at the end [mm]" in text


def test_nothing_missing_only_when_every_metric_has_a_value(full_bag, tmp_path, capsys):
    res = report([full_bag], tmp_path)
    text = visible(res.html.read_text())
    assert "nothing missing: every metric and figure is from the recorded data" in text
    assert "n/a" not in text
    assert "complete" in capsys.readouterr().out


def test_the_terminal_notes_list_na_metrics_too(short_bag, tmp_path, capsys):
    report([short_bag], tmp_path, html=False)
    out = capsys.readouterr().out
    assert "short.mcap): missing:" in out and "position error |r|, RMS, t ≥ 20 s [mm]: n/a" in out


def test_the_figures_are_interactive_and_the_pngs_kept(short_page):
    res, page = short_page
    assert page.count('class="plotly-graph-div"') == 5 and page.count("Plotly.newPlot") == 5
    assert "plotly.js v" in page or "plotly.js" in page  # the library inlined, nothing fetched
    markup = re.sub(r"<script>.*?</script>", "", page, flags=re.S)  # (the library's own code names sites)
    assert not re.search(r'(src|href)="(https?:|//)', markup) and "<script src" not in page
    assert "<link" not in markup
    assert '"legendgroup":"case1\\u002fadaptive"' in page and '"groupclick":"togglegroup"' in page  # (JSON: / is \u002f)
    for name in ('"name":"x_e"', '"name":"psi_e"', '"name":"S_4"', '"name":"dS_1\\u002fdt"', "HLC saturated"):
        assert name in page, name
    assert '"aspectmode":"data"' in page  # the 3D path with equal axes
    pngs = [f for f in res.figures if f.suffix == ".png"]
    assert len(re.findall(r'<img [^>]*src="data:image/png;base64,', page)) == len(pngs) >= 6


def test_without_plotly_the_page_says_how_to_get_it(short_bag, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "plotly", None)
    page = report([short_bag], tmp_path).html.read_text()
    assert "pip install 'pbn[report]'" in page and "Plotly.newPlot" not in page
    assert "<img " in page


def test_runs_of_different_durations_get_a_common_window(short_bag, full_bag, tmp_path):
    page = report([full_bag, short_bag], tmp_path).html.read_text()
    text = visible(page)
    assert "Over a common window" in text and "end at different times" in text
    assert "the window all runs share, t = 0 … 1.99 s" in text
    assert '"legendgroup":"full"' in page and '"legendgroup":"short"' in page  # (labels clash: the bag stems)


# ------------------------------------------------------------------ the page in a browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def render(page: Path, tmp_path: Path) -> tuple[str, list[str]]:
    """(the DOM after the scripts ran, the console's messages) of `page` in headless Chromium."""
    proc = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=20000",
                           "--enable-logging=stderr", "--v=0", "--dump-dom", page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    console = re.findall(r":CONSOLE[^\]]*\] (.*)", proc.stderr)
    return proc.stdout, console


@pytest.mark.graph
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium: .ci/run installs Debian's package (apt-get install chromium)")
def test_the_page_renders_in_headless_chromium_without_errors(short_page, tmp_path):
    res, _ = short_page
    dom, console = render(res.html, tmp_path)
    assert re.search(r'<body[^>]*data-plots="5"', dom), dom[:500]  # every plotly figure drawn
    assert re.search(r'<body[^>]*data-js-errors="0"', dom)
    errors = [c for c in console if re.search(r"error|uncaught", c, re.I)]
    assert not errors, errors
    assert dom.count("main-svg") >= 5  # plotly drew its SVG layers


@pytest.mark.graph
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium: .ci/run installs Debian's package (apt-get install chromium)")
def test_the_browser_check_sees_an_error(tmp_path):
    """The check itself: a page with a JavaScript error is caught by both the console and the DOM."""
    from pbn.report_html import PAGE

    start = PAGE.index("<script>")
    head = PAGE[start:PAGE.index("</script>", start) + len("</script>")].replace("{{", "{").replace("}}", "}")
    bad = tmp_path / "bad.html"
    bad.write_text(f"<html><head>{head}</head><body><pre id='js-errors'></pre><script>undefinedFn();</script>"
                   "<script>document.body.setAttribute('data-js-errors', String(window.pbnErrors.length));</script>"
                   "</body></html>")
    dom, console = render(bad, tmp_path)
    assert any("Uncaught ReferenceError: undefinedFn" in c for c in console), console
    assert 'data-js-errors="1"' in dom and "JavaScript error:" in dom
