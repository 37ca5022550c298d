import meshio
import numpy as np
import pytest

import json

from meshopt_jax._curves import Curve
from meshopt_jax._errors import MeshoptError
from meshopt_jax._io import mesh_format, meshio_read, read_curves, read_mesh, read_sides, write_curves, write_mesh
from meshopt_jax._mesh import Mesh


def two_layer_mesh(n=6, side=600.0):
    """Structured square split at mid depth: layer 0 above z = side/2, layer 1 below,
    triangles in layer order; curve edges on the row z = side/2 and on the top side."""
    x = np.linspace(0.0, side, n + 1)
    X, Z = np.meshgrid(x, x)
    pts = np.column_stack([X.ravel(), Z.ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tri = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    mesh = Mesh(pts, tri, orient=True)
    cz = mesh.points[mesh.triangles].mean(axis=1)[:, 1]
    order = np.argsort(cz > side / 2, kind="stable")
    mesh = Mesh(mesh.points, mesh.triangles[order])
    layer = (mesh.points[mesh.triangles].mean(axis=1)[:, 1] > side / 2).astype(np.int64)
    mid = n // 2
    edges = {
        "interface": np.c_[idx[mid, :-1], idx[mid, 1:]],
        "topography": np.c_[idx[0, :-1], idx[0, 1:]],
    }
    return mesh, layer, edges


def check_same(path, mesh, layer, edges, exact_order=True):
    back, lay, ce = read_mesh(path)
    np.testing.assert_array_equal(back.points, mesh.points)
    if exact_order:
        np.testing.assert_array_equal(back.triangles, mesh.triangles)
        np.testing.assert_array_equal(lay, layer)
    else:
        key = lambda t, l: sorted(zip(l.tolist(), map(tuple, t.tolist())))
        assert key(back.triangles, lay) == key(mesh.triangles, layer)
    assert list(ce) == list(edges)
    for name in edges:
        np.testing.assert_array_equal(ce[name], edges[name])


@pytest.mark.parametrize("suffix, fmt", [(".msh", None), (".msh", "gmsh"), (".msh", "gmsh22"), (".vtu", None)])
def test_round_trip(tmp_path, suffix, fmt):
    mesh, layer, edges = two_layer_mesh()
    path = tmp_path / f"m{suffix}"
    write_mesh(path, mesh, layer=layer, curve_edges=edges, file_format=fmt)
    check_same(path, mesh, layer, edges)


def test_gmsh_physical_groups(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    for fmt in ("gmsh22", "gmsh"):
        path = tmp_path / f"{fmt}.msh"
        write_mesh(path, mesh, layer=layer, curve_edges=edges, file_format=fmt)
        assert open(path).readline().strip() == "$MeshFormat"
        assert open(path).read().split("\n")[1].startswith("2.2" if fmt == "gmsh22" else "4.1")
        m = meshio_read(str(path))  # meshio.read, past meshio 5.3's $ElementData bug in 2.2
        assert {k: v.tolist() for k, v in m.field_data.items()} == {
            "layer_0": [1, 2], "layer_1": [2, 2], "interface": [3, 1], "topography": [4, 1]
        }


def test_gmsh41_groups_triangles_by_layer(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    rng = np.random.default_rng(0)
    perm = rng.permutation(mesh.n_triangles)  # interleave the layers
    mixed = Mesh(mesh.points, mesh.triangles[perm])
    path = tmp_path / "m.msh"
    write_mesh(path, mixed, layer=layer[perm], curve_edges=edges, file_format="gmsh")
    check_same(path, mixed, layer[perm], edges, exact_order=False)
    write_mesh(path, mixed, layer=layer[perm], curve_edges=edges)  # 2.2 keeps the order
    check_same(path, mixed, layer[perm], edges)


def test_vtu_cell_data(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    path = tmp_path / "m.vtu"
    write_mesh(path, mesh, layer=layer, curve_edges=edges, cell_data={"vp": np.arange(mesh.n_triangles, dtype=float)})
    m = meshio.read(path)
    tri = [i for i, c in enumerate(m.cells) if c.type == "triangle"][0]
    np.testing.assert_array_equal(m.cell_data["layer"][tri], layer)
    assert np.all((m.cell_data["q"][tri] > 0) & (m.cell_data["q"][tri] <= 1))
    np.testing.assert_array_equal(m.cell_data["vp"][tri], np.arange(mesh.n_triangles))


def test_no_layer_is_one_group_and_plain_files_read(tmp_path):
    mesh, _, _ = two_layer_mesh()
    path = tmp_path / "m.msh"
    write_mesh(path, mesh)
    back, lay, ce = read_mesh(path)
    np.testing.assert_array_equal(lay, np.zeros(mesh.n_triangles))
    assert ce == {}
    plain = tmp_path / "plain.vtu"
    meshio.write(plain, mesh.to_meshio())
    back, lay, ce = read_mesh(plain)
    assert lay is None and ce == {}
    np.testing.assert_array_equal(back.triangles, mesh.triangles)


def test_xdmf_round_trip(tmp_path):
    pytest.importorskip("h5py")
    mesh, layer, edges = two_layer_mesh()
    path = tmp_path / "m.xdmf"
    write_mesh(path, mesh, layer=layer, curve_edges=edges)
    back, lay, ce = read_mesh(path)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    np.testing.assert_array_equal(lay, layer)


def test_bad_input(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    with pytest.raises(MeshoptError, match="unknown mesh file type"):
        write_mesh(tmp_path / "m.stl", mesh)
    with pytest.raises(MeshoptError, match="unknown file_format"):
        write_mesh(tmp_path / "m.msh", mesh, file_format="stl")
    with pytest.raises(MeshoptError, match="layer must be"):
        write_mesh(tmp_path / "m.msh", mesh, layer=layer[:-1])
    with pytest.raises(MeshoptError, match="vertex index outside"):
        write_mesh(tmp_path / "m.msh", mesh, curve_edges={"x": [[0, 10**6]]})
    assert not (tmp_path / "m.stl").exists()
    assert mesh_format(tmp_path / "a.vtu") == "vtu" and mesh_format("a.msh", "4.1") == "gmsh41"


def test_read_refuses_what_is_not_a_triangle_mesh(tmp_path):
    lines = meshio.Mesh(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]), [("line", np.array([[0, 1], [1, 2]]))])
    meshio.write(tmp_path / "lines.msh", lines, file_format="gmsh22", binary=False)
    with pytest.raises(MeshoptError, match=r"lines\.msh: the file has no triangle cells"):
        read_mesh(tmp_path / "lines.msh")
    with pytest.raises(MeshoptError, match=r"mesh file not found: .*none\.msh"):
        read_mesh(tmp_path / "none.msh")
    (tmp_path / "m.foo").write_text("1 2 3")
    with pytest.raises(MeshoptError, match=r"m\.foo: cannot read the mesh file"):
        read_mesh(tmp_path / "m.foo")


# ----------------------------------------------------------------------------- curves files


def test_curves_file_round_trip(tmp_path):
    curves = [
        Curve(np.array([[0.0, 100.0], [600.0, 160.0], [600.0, 400.0], [0.0, 400.0]]), closed=True, name="domain"),
        Curve(np.array([[0.0, 260.0], [300.0, 280.5], [600.0, 260.0]]), name="horizon"),
    ]
    write_curves(tmp_path / "c.json", curves)
    back = read_curves(tmp_path / "c.json")
    assert [c.name for c in back] == [c.name for c in curves]
    assert [c.closed for c in back] == [c.closed for c in curves]
    for a, b in zip(back, curves):
        np.testing.assert_array_equal(a.points, b.points)
    # {"curves": [...]} is read too, and a missing name and closed get defaults
    (tmp_path / "d.json").write_text(json.dumps({"curves": [{"points": [[0, 1], [2, 3]]}]}))
    (only,) = read_curves(tmp_path / "d.json")
    assert only.name == "curve_0" and not only.closed


@pytest.mark.parametrize(
    "content, message",
    [
        (None, r"curves file not found: .*c\.json"),
        ("[{", r"curves file .*c\.json is not valid JSON"),
        ("[]", r"c\.json must hold a non-empty list"),
        ('{"a": 1}', r"c\.json must hold a non-empty list"),
        ('[{"name": "x"}]', r"c\.json: curve 0 needs a 'points' list"),
        ('[{"points": [[0, 1], [2, 3]]}, 7]', r"c\.json: curve 1 needs a 'points' list"),
        ('[{"name": "top", "points": [[0, 1], [2, "a"]]}]', r"curve 0 \(top\): 'points' must be a list of \[x, z\]"),
        ('[{"name": "top", "points": [0, 1, 2]}]', r"curve 0 \(top\): 'points' must be \[x, z\] pairs, got shape \(3,\)"),
        ('[{"name": "top", "points": [[0, 1], [2, NaN]]}]', r"\(top\): 'points' has NaN"),
        ('[{"name": "top", "closed": "yes", "points": [[0, 1], [2, 3]]}]', r"'closed' must be true or false"),
        ('[{"name": 3, "points": [[0, 1], [2, 3]]}]', r"'name' must be a non-empty string"),
    ],
)
def test_curves_file_errors_name_the_file_and_the_problem(tmp_path, content, message):
    path = tmp_path / "c.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(MeshoptError, match=message):
        read_curves(path)


def test_curves_file_passes_on_the_curve_checks(tmp_path):
    # a closed curve crossing itself is refused by Curve; the message still names the file
    bow = [[0, 0], [10, 10], [10, 0], [0, 10]]
    (tmp_path / "c.json").write_text(json.dumps([{"name": "bow", "closed": True, "points": bow}]))
    with pytest.raises(MeshoptError, match=r"c\.json: curve 0 \(bow\): "):
        read_curves(tmp_path / "c.json")


SIDES = {"top": "topography", "left": "absorbing_left", "right": "absorbing_right", "bottom": "absorbing_bottom"}
_DOMAIN = '{"name": "domain", "closed": true, "points": [[0, 100], [600, 160], [600, 400], [0, 400]]}'


def test_sides_round_trip(tmp_path):
    curves = [Curve(np.array([[0.0, 100.0], [600.0, 160.0], [600.0, 400.0], [0.0, 400.0]]), closed=True, name="domain")]
    write_curves(tmp_path / "s.json", curves, sides=SIDES)
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["sides"] == SIDES and data["curves"][0]["name"] == "domain"
    assert read_sides(tmp_path / "s.json") == SIDES
    back = read_curves(tmp_path / "s.json")
    np.testing.assert_array_equal(back[0].points, curves[0].points)
    write_curves(tmp_path / "plain.json", curves)  # without sides: the plain list, as before
    assert isinstance(json.loads((tmp_path / "plain.json").read_text()), list)
    assert read_sides(tmp_path / "plain.json") == {}
    # a partial naming keeps the other sides' defaults (boundary_groups' side_names)
    write_curves(tmp_path / "t.json", curves, sides={"top": "sea_floor"})
    assert read_sides(tmp_path / "t.json") == {"top": "sea_floor"}


@pytest.mark.parametrize(
    "sides, message",
    [
        ('{"up": "x"}', r"c\.json: 'sides' key 'up' is not one of top, bottom, left, right"),
        ('{"top": ""}', r"c\.json: 'sides' 'top' must be a non-empty name"),
        ('{"left": 3}', r"c\.json: 'sides' 'left' must be a non-empty name"),
        ('{"left": "a\\"b"}', r"c\.json: 'sides' 'left' must be a non-empty name without quotes"),
        ('{"bottom": "domain"}', r"c\.json: 'sides' 'bottom': 'domain' is the name of a curve"),
        ('["top", "left"]', r"c\.json: 'sides' must be an object such as"),
    ],
)
def test_sides_errors_name_the_file_and_the_key(tmp_path, sides, message):
    path = tmp_path / "c.json"
    path.write_text('{"curves": [' + _DOMAIN + '], "sides": ' + sides + "}")
    with pytest.raises(MeshoptError, match=message):
        read_sides(path)
    read_curves(path)  # the curves themselves still read


def test_curves_object_refuses_an_unknown_key(tmp_path):
    path = tmp_path / "c.json"
    path.write_text('{"curves": [' + _DOMAIN + '], "side": {"top": "x"}}')  # a typo of "sides"
    with pytest.raises(MeshoptError, match=r"c\.json: unknown key 'side'; the object holds 'curves' and 'sides'"):
        read_curves(path)
    with pytest.raises(MeshoptError, match="'sides' key 'up' is not one of top"):  # the writer checks too
        write_curves(tmp_path / "w.json", [], sides={"up": "x"})
    assert not (tmp_path / "w.json").exists()
