"""Execute notebooks/exact_vs_thesis_gradient.ipynb at its small size; fail if a cell errors."""

import os
import pathlib

import pytest

NOTEBOOK = pathlib.Path(__file__).resolve().parent.parent / "notebooks" / "exact_vs_thesis_gradient.ipynb"


@pytest.mark.slow
def test_notebook_runs_small(monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("MESHOPT_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    # run from the notebooks folder, as a reader would
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()  # raises CellExecutionError naming the cell if any cell errors
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "SMALL = True" in text
    # the conclusions cell rendered its computed text
    md = [o["data"]["text/markdown"] for o in outputs if "text/markdown" in o.get("data", {})]
    assert any("Gradient error" in m and "nan to nan" not in m for m in md)


RELAX_NOTEBOOK = NOTEBOOK.parent / "differentiable_mesh.ipynb"


@pytest.mark.slow
def test_differentiable_mesh_notebook_runs_small_and_recovers_the_shift(monkeypatch):
    """The relax notebook (issue 19) at its small size: no cell errors, its gradient
    agrees with a finite difference of the loss, and gradient descent through relax
    recovers the horizon's 25 m shift (to 1 cm: measured 8 steps leave ~1e-4 m)."""
    import re

    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("MESHOPT_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(RELAX_NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(RELAX_NOTEBOOK.parent)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "SMALL = True" in text
    grad, fd = (float(x) for x in re.search(r"relax (\S+), finite difference (\S+)", text).groups())
    assert abs(grad - fd) < 1e-4 * abs(fd)
    assert float(re.search(r"error (\S+) m after", text).group(1)) < 1e-2
