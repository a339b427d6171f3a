"""examples/case1.ipynb runs top to bottom in a fresh kernel (nbclient): a short Case 1 in-process,
loaded with pbn.load, its errors plotted. Graph lane: it starts a kernel process."""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.graph

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.ipynb")))
def test_the_example_notebook_runs(name):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")

    nb = nbformat.read(EXAMPLES / name, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(EXAMPLES)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    if name == "case1.ipynb":
        assert "t_s 2500 steps" in text and "RMS |r| over t >= 20 s" in text
        assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure
