import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

from meshopt_jax._curves import Curve
from meshopt_jax._errors import MeshoptError
from meshopt_jax._mesh import Mesh
from meshopt_jax._plotting import plot_comparison, plot_histograms, plot_history, plot_mesh
from meshopt_jax._sizing import SizeField, VelocityModel


@pytest.fixture
def setup(random_mesh):
    mesh = random_mesh(120, seed=2)
    X, Z = np.meshgrid(np.linspace(0, 1000, 11), np.linspace(0, 800, 9))
    model = VelocityModel(1500.0 + Z, (100.0, 100.0))
    size = SizeField(np.full((9, 11), 60.0), (100.0, 100.0))
    curves = (Curve([[0.0, 400.0], [1000.0, 450.0]], name="horizon"),
              Curve([[0.0, 0.0], [1000.0, 0.0], [1000.0, 800.0], [0.0, 800.0]], closed=True, name="domain"))
    return mesh, model, size, curves


def save(fig, tmp_path, name):
    path = tmp_path / f"{name}.png"
    fig.savefig(path, dpi=50)
    plt.close(fig)
    assert path.stat().st_size > 1000
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("color_by", [None, "layer", "q", "di_over_scl"])
def test_plot_mesh(setup, tmp_path, color_by):
    mesh, model, size, curves = setup
    layer = (mesh.points[mesh.triangles].mean(axis=1)[:, 1] > 400).astype(int)
    ax = plot_mesh(mesh, model, curves, color_by=color_by, layer=layer, size=size)
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # depth down
    if color_by == "layer":  # one colour and one colour-bar tick per layer
        bar = ax.collections[0].colorbar
        assert bar.cmap.N == 2
        np.testing.assert_array_equal(bar.get_ticks(), [0, 1])
    save(ax.figure, tmp_path, f"mesh_{color_by}")


def test_plot_mesh_needs_its_data(setup):
    mesh, model, _, _ = setup
    with pytest.raises(MeshoptError, match="layer="):
        plot_mesh(mesh, color_by="layer")
    with pytest.raises(MeshoptError, match="size="):
        plot_mesh(mesh, color_by="di_over_scl")
    with pytest.raises(MeshoptError, match="color_by"):
        plot_mesh(mesh, color_by="area")
    plt.close("all")


def test_plot_histograms(setup, tmp_path):
    mesh, _, size, _ = setup
    axes = plot_histograms(mesh, size)
    assert len(axes) == 2
    save(axes[0].figure, tmp_path, "hist")


def test_plot_history(tmp_path):
    history = [
        {"stage": "size+shape", "round": 0, "evaluations": [1, 2, 4, 8], "f1": [0.5, 0.3, 0.2, 0.1],
         "f2": [0.4, 0.2, 0.15, 0.1]},
        {"stage": "fit", "round": 1, "evaluations": 12, "f1": [0.1, 0.11, 0.12], "f2": [0.1, 0.1, 0.1],
         "f3": [1e3, 10.0, 1.0]},
        {"stage": "fit", "round": 2, "evaluations": 5, "f1": 0.12, "f2": 0.1, "f3": 0.5},
        {"stage": "size+shape", "round": 3, "evaluations": 3, "f1": [0.1, np.inf, 0.09], "f2": [0.1, 0.1, 0.1],
         "f3": [0.0, 0.0, 0.0]},
    ]
    ax = plot_history(history)
    assert ax.get_yscale() == "log"
    assert ax.get_xlim()[1] >= 8 + 12 + 5 + 3
    save(ax.figure, tmp_path, "history")


def test_plot_comparison(setup, tmp_path):
    mesh, model, _, curves = setup
    moved = mesh.with_points(mesh.points + 1.0)

    class Result:  # anything with a .mesh
        def __init__(self, m):
            self.mesh = m

    axes = plot_comparison({"exact": mesh, "thesis": Result(moved)}, model, curves)
    assert len(axes) == 2
    save(axes[0].figure, tmp_path, "comparison")
