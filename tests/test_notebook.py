"""Execute the notebooks at their small size; fail if a cell errors."""

import pathlib

import pytest

NOTEBOOK = pathlib.Path(__file__).resolve().parent.parent / "notebooks" / "exact_vs_thesis_gradient.ipynb"


def _execute_small(path, monkeypatch) -> tuple[list, str]:
    """Run the notebook at ``path`` at its small size from its folder, as a reader would;
    returns its code cells' outputs and their printed text."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("MESHOPT_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError naming the cell if any cell errors
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "SMALL = True" in text
    return outputs, text


@pytest.mark.slow
def test_notebook_runs_small(monkeypatch):
    outputs, _ = _execute_small(NOTEBOOK, monkeypatch)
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

    _, text = _execute_small(RELAX_NOTEBOOK, monkeypatch)
    grad, fd = (float(x) for x in re.search(r"relax ([-+.e0-9]+), finite difference ([-+.e0-9]+)", text).groups())
    assert abs(grad - fd) < 1e-4 * abs(fd)
    assert float(re.search(r"error (\S+) m after", text).group(1)) < 1e-2
