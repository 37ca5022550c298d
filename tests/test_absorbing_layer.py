"""The absorbing layer kept around the domain (issue 22 item 3, like SeismicMesh's domain
padding): InitialMeshOptions.absorbing_width, the trim that keeps it (_regions), its
layer id and name in the files, the boundary groups of its outer boundary, the CLI flag."""

import numpy as np
import pytest

import meshopt_jax as mj
from meshopt_jax import _cli as cli
from meshopt_jax import _regions as regions
from meshopt_jax._boundary import curve_sides, surface_line
from meshopt_jax._curves import Curve
from meshopt_jax._errors import MeshoptError
from meshopt_jax._io import meshio_read, read_mesh
from meshopt_jax._mesh import radius_ratios_host

from test_conform import _grid_mesh
from test_optimize import small_problem

SQUARE = Curve(np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0]]), closed=True, name="domain")


def test_options_validate_the_width_against_the_padding():
    assert mj.Options().initial.absorbing_width == 0.0
    assert mj.Options().replace(absorbing_width=50).initial.absorbing_width == 50.0
    with pytest.raises(MeshoptError, match="absorbing_width must be a finite number >= 0"):
        mj.Options().replace(absorbing_width=-1.0)
    with pytest.raises(MeshoptError, match=r"padding \(40 m\) must be at least absorbing_width \(50 m\)"):
        mj.Options().replace(absorbing_width=50.0, padding=40.0)


def test_the_free_surface_is_the_upward_facing_side():
    # z is depth: the side at z = 20 is the top, whichever way round the curve runs
    for curve in (SQUARE, Curve(SQUARE.points[::-1], closed=True)):
        side, up = curve_sides(curve)
        assert up.sum() == 1
        line, _ = surface_line(curve)
        assert np.allclose(line[:, 1], 20.0) and line[0, 0] == 20.0 and line[-1, 0] == 80.0


def test_trim_keeps_the_layer_beside_and_below_the_domain():
    mesh = _grid_mesh()  # 10 m cells over [0, 100]^2
    plain, kept0, _ = regions.trim(mesh, SQUARE)
    cut, kept, vmap = regions.trim(mesh, SQUARE, 15.0)
    m = plain.n_triangles
    # the domain's triangles and vertices first, numbered as without the layer
    assert np.array_equal(cut.triangles[:m], plain.triangles) and np.array_equal(cut.points[: plain.n_points], plain.points)
    assert np.array_equal(kept[:m], kept0)
    layer = cut.triangles[m:]
    assert len(layer) > 0
    c = cut.points[layer].mean(axis=1)
    assert SQUARE.project(c).distance.max() <= 15.0
    assert not regions.inside_domain(cut, SQUARE)[m:].any()
    assert c[:, 1].min() >= 20.0  # nothing above the free surface (the top side's level)
    assert c[:, 1].max() > 80.0 and c[:, 0].min() < 20.0 and c[:, 0].max() > 80.0  # bottom and both sides
    assert (radius_ratios_host(cut.points, cut.triangles) > 0).all()
    assert (vmap[np.unique(mesh.triangles[kept])] >= 0).all()


@pytest.fixture(scope="module")
def layered():
    """The small problem meshed twice on the same padding: without and with a 60 m layer."""
    model, curves, scaleref = small_problem()
    options = mj.Options().replace(max_steps=60, polish_rounds=1, padding=100.0)
    plain = mj.mesh_model(model, curves, scaleref=2 * scaleref, options=options)
    with_layer = mj.mesh_model(model, curves, scaleref=2 * scaleref, options=options.replace(absorbing_width=60.0))
    return model, curves, plain, with_layer


def test_mesh_model_keeps_the_layer_as_its_own_region(layered):
    model, curves, plain, res = layered
    domain = curves[0]
    m = plain.mesh.n_triangles
    assert res.status == "ok"
    assert np.array_equal(res.mesh.triangles[:m], plain.mesh.triangles)  # the domain unchanged
    assert np.array_equal(res.layer[:m], plain.layer)
    assert (res.layer[m:] == plain.layer.max() + 1).all() and res.mesh.n_triangles > m
    c = res.mesh.points[res.mesh.triangles[m:]].mean(axis=1)
    assert domain.project(c).distance.max() <= 60.0
    assert not regions.inside_domain(res.mesh, domain)[m:].any()
    assert (radius_ratios_host(res.mesh.points, res.mesh.triangles) > 0).all()
    # the top of the layer: no centroid above the sea floor's ends (the free surface, level beyond them)
    top = np.interp(c[:, 0], domain.points[:31, 0], domain.points[:31, 1])
    assert (c[:, 1] >= top).all()


def test_boundary_groups_bound_the_layer(layered):
    model, curves, plain, res = layered
    domain = curves[0]
    lay = res.layer == res.layer.max()
    groups = mj.boundary_groups(res.mesh, domain, res.curve_edges["domain"], absorbing_layer=lay)
    assert list(groups) == ["free_surface", "absorbing"]
    key = lambda e: sorted(map(tuple, np.sort(e, axis=1).tolist()))
    assert key(np.vstack(list(groups.values()))) == key(res.mesh.boundary_edges())
    p = res.mesh.points
    fs = p[groups["free_surface"]].reshape(-1, 2)
    # the sea floor (z 120 .. 180) and the layer's top beside it, which follows the level
    # z = 180 to within a triangle (scl 40 m there at twice the scaleref)
    assert fs[:, 1].max() < 180.0 + 40.0
    assert fs[:, 0].min() < 0.0 and fs[:, 0].max() > 600.0
    ab = p[groups["absorbing"]].mean(axis=1)
    assert ab[:, 1].max() > 400.0 and ab[:, 0].min() < 0.0 and ab[:, 0].max() > 600.0
    named = mj.boundary_groups(res.mesh, domain, res.curve_edges["domain"], names=["top", "right", "bottom", "left"],
                               absorbing_layer=lay)
    assert set(named) == {"top", "right", "bottom", "left"}
    mid = {k: p[e].mean(axis=1) for k, e in named.items()}  # the layer is about one triangle thick
    assert (mid["left"][:, 0] < 0.0).all() and (mid["right"][:, 0] > 600.0).all()
    assert (mid["bottom"][:, 1] > 400.0).all() and (mid["top"][:, 1] < 200.0).all()


def test_cli_writes_the_layer_as_absorbing_layer(tmp_path, capsys):
    model, curves, scaleref = small_problem()
    np.save(tmp_path / "vp.npy", model.vp)
    mj.write_curves(tmp_path / "curves.json", curves)
    out, data = tmp_path / "m.msh", tmp_path / "DATA"
    base = ["run", "--velocity", str(tmp_path / "vp.npy"), "--spacing", "10", "10", "--curves",
            str(tmp_path / "curves.json"), "--scaleref", str(2 * scaleref), "--max-steps", "60", "-o", str(out), "-q"]
    argv = base + ["--absorbing-width", "60", "--specfem", str(data)]
    assert cli.main(argv) == 0
    m = meshio_read(str(out))
    assert "absorbing_layer" in m.field_data and "layer_0" in m.field_data
    mesh, layer, edges = read_mesh(out)
    tag = int(m.field_data["absorbing_layer"][0]) - 1
    assert tag == layer.max() and (layer == tag).sum() > 0
    outside = ~regions.inside_domain(mesh, curves[0])
    assert np.array_equal(outside, layer == tag)
    key = lambda e: sorted(map(tuple, np.sort(e, axis=1).tolist()))
    assert key(np.vstack([edges["free_surface"], edges["absorbing"]])) == key(mesh.boundary_edges())
    materials = np.loadtxt(data / "materials_file", dtype=int)
    assert materials.max() == tag + 1 and (materials == tag + 1).sum() == 3 * (layer == tag).sum()
    assert cli.main(base + ["--absorbing-width=-5"]) == 2  # refused before any work
    assert "--absorbing-width must be a finite number >= 0" in capsys.readouterr().err


def test_layer_names_in_every_format(layered, tmp_path):
    import json

    model, curves, plain, res = layered
    k = int(res.layer.max())
    for name, fmt in (("a.msh", "gmsh41"), ("b.msh", "gmsh22"), ("c.xdmf", None)):
        mj.write_mesh(tmp_path / name, res.mesh, layer=res.layer, file_format=fmt, layer_names={k: "absorbing_layer"})
        _, layer, _ = read_mesh(tmp_path / name)
        assert np.array_equal(layer, res.layer) if fmt != "gmsh41" else np.array_equal(np.bincount(layer), np.bincount(res.layer))
    assert '"absorbing_layer"' in (tmp_path / "a.msh").read_text()
    assert json.loads((tmp_path / "c_groups.json").read_text())["layer"]["absorbing_layer"] == k
    with pytest.raises(MeshoptError, match="layer_names"):
        mj.write_mesh(tmp_path / "d.msh", res.mesh, layer=res.layer, layer_names={k + 1: "x"})
    with pytest.raises(MeshoptError, match="is taken"):
        mj.write_mesh(tmp_path / "d.msh", res.mesh, layer=res.layer, layer_names={0: "x", 1: "x"})


def test_size_check_counts_the_layer(tmp_path, capsys):
    """The up-front estimate with --absorbing-width: the layer's count (the size field over
    the layer's outline) against a run's actual layer, and the padded box grown by the
    width for the limit. Measured on this problem (actual / estimated layer triangles):
    0.99 (scl 15 m, 40 m), 0.95 (15 m, 100 m), 0.96 (7 m, 60 m), 1.64 (10 m, 80 m), up to
    3.5 at scl 30 m where the domain's own estimate is 2.2x low: within 2x at >= 200."""
    from meshopt_jax._cli_problem import check_size, expected_counts, load_problem

    model, curves, scaleref = small_problem()
    np.save(tmp_path / "vp.npy", model.vp)
    mj.write_curves(tmp_path / "curves.json", curves)
    out = tmp_path / "m.msh"
    base = ["run", "--velocity", str(tmp_path / "vp.npy"), "--spacing", "10", "10", "--curves",
            str(tmp_path / "curves.json"), "--scaleref", str(scaleref), "--max-steps", "20", "-o", str(out)]
    parse = cli.build_parser().parse_args
    plain_args, wide_args = parse(base), parse(base + ["--absorbing-width", "100"])
    problem = load_problem(wide_args)
    inside, layer, padded = expected_counts(problem, cli.options_from_args(wide_args))
    inside0, layer0, padded0 = expected_counts(problem, cli.options_from_args(plain_args))
    assert inside == inside0 and layer0 == 0.0 and padded > padded0 + layer
    assert cli.main(base + ["--absorbing-width", "100"]) in (0, 1)  # 1: a status other than ok, the mesh written
    assert f"+ {layer:,.0f} in the absorbing layer" in capsys.readouterr().err.splitlines()[0]
    mesh, lay, _ = read_mesh(out)
    actual = int((lay == lay.max()).sum())
    assert 0.5 < actual / layer < 2.0 and 0.5 < (mesh.n_triangles - actual) / inside < 2.0
    # the limit counts the wider box: a limit between the two refuses the layer only
    limit = 0.5 * (padded0 + padded)
    opts = lambda args: cli.options_from_args(args).replace(max_triangles=limit)
    assert check_size(problem, opts(plain_args)) == inside
    with pytest.raises(MeshoptError, match=r"with the padding and the --absorbing-width 100 m layer around it"):
        check_size(problem, opts(wide_args))
