"""Files for a wave solver: boundary groups, per-element velocity, z-up, Gmsh 2.2/4.1 and
XDMF cell data read back by meshio (and Gmsh), the SPECFEM2D quads, atomic writes."""

import os

import meshio
import numpy as np
import pytest

import meshopt_jax as mj
from meshopt_jax._boundary import free_surface_names, side_directions, side_names
from meshopt_jax._curves import Curve
from meshopt_jax._errors import MeshoptError
from meshopt_jax._io import meshio_read, read_mesh, write_mesh
from meshopt_jax._mesh import Mesh
from meshopt_jax._specfem import quad_report
from test_io import two_layer_mesh


@pytest.fixture(scope="module")
def model2():
    ex = mj.examples.load("model2")
    options = mj.Options().replace(max_steps=20, polish_rounds=1)
    result = mj.mesh_model(ex.model, ex.curves, scaleref=3 * ex.scaleref, options=options)
    domain = [c for c in ex.curves if c.closed][0]
    groups = mj.boundary_groups(result.mesh, domain, result.curve_edges["domain"])
    return ex, result, domain, groups


# ----------------------------------------------------------------------------- boundary groups


def test_model2_boundary_groups(model2):
    ex, result, domain, groups = model2
    mesh = result.mesh
    assert list(groups) == ["free_surface", "absorbing"]
    dom = result.curve_edges["domain"]
    assert len(groups["free_surface"]) + len(groups["absorbing"]) == len(dom)
    key = lambda e: sorted(map(tuple, np.sort(e, axis=1).tolist()))
    assert key(np.vstack(list(groups.values()))) == key(dom)
    # free surface: on the topography (the domain curve's top side, from x = 0 to 4000)
    ends = mesh.points[groups["free_surface"]].reshape(-1, 2)  # the vertices lie on the curve
    top = domain.points[: np.flatnonzero(domain.points[:, 0] == 4000.0)[0] + 1]
    topo_z = np.interp(ends[:, 0], top[:, 0], top[:, 1])
    assert np.abs(ends[:, 1] - topo_z).max() < 1e-6 and abs(ends[:, 1].mean() - top[:, 1].mean()) < 50
    assert ends[:, 0].min() == 0.0 and ends[:, 0].max() == 4000.0
    # absorbing: on x = 0, x = 4000 or z = 2000
    p = mesh.points[groups["absorbing"]]  # (k, 2, 2)
    on = [np.all(np.isclose(p[..., 0], 0.0), axis=1), np.all(np.isclose(p[..., 0], 4000.0), axis=1),
          np.all(np.isclose(p[..., 1], 2000.0), axis=1)]
    assert np.all(on[0] | on[1] | on[2]) and all(s.any() for s in on)


def test_boundary_groups_with_names_and_bad_input(model2):
    ex, result, domain, _ = model2
    dom = result.curve_edges["domain"]
    named = mj.boundary_groups(result.mesh, domain, dom, names=["top", "right", "bottom", "left"])
    assert list(named) == ["top", "right", "bottom", "left"]
    x = result.mesh.points[named["right"]][..., 0]
    assert np.allclose(x, 4000.0)
    assert np.allclose(result.mesh.points[named["bottom"]][..., 1], 2000.0)
    with pytest.raises(MeshoptError, match="names must give 4 non-empty names"):
        mj.boundary_groups(result.mesh, domain, dom, names=["a", "b"])
    with pytest.raises(MeshoptError, match="domain_edges: edge 0"):
        mj.boundary_groups(result.mesh, domain, [[0, 0]])
    with pytest.raises(MeshoptError, match="domain_curve must be the closed Curve"):
        mj.boundary_groups(result.mesh, ex.curves[1] if not ex.curves[1].closed else None, dom)


def test_boundary_groups_named_by_the_way_the_sides_face(model2):
    ex, result, domain, _ = model2
    dom = result.curve_edges["domain"]
    assert side_directions(domain) == ["top", "right", "bottom", "left"]  # model2's sides from its first corner
    by_list = mj.boundary_groups(result.mesh, domain, dom, names=["t", "r", "b", "l"])
    by_way = mj.boundary_groups(result.mesh, domain, dom, names={"left": "l", "bottom": "b", "top": "t", "right": "r"})
    assert list(by_way) == list(by_list) and all(np.array_equal(by_way[k], by_list[k]) for k in by_list)
    # a direction not given keeps its default name: the other sides stay one absorbing group
    part = mj.boundary_groups(result.mesh, domain, dom, names={"top": "topography"})
    plain = mj.boundary_groups(result.mesh, domain, dom)
    assert list(part) == ["topography", "absorbing"]
    assert np.array_equal(part["topography"], plain["free_surface"]) and np.array_equal(part["absorbing"], plain["absorbing"])
    with pytest.raises(MeshoptError, match="sides: unknown key 'up'; use top, bottom, left, right"):
        mj.boundary_groups(result.mesh, domain, dom, names={"up": "x"})


def test_side_names_and_the_specfem_free_surface_on_simple_curves():
    # a triangle with its top side flat (z is depth): it faces up, the slanted sides left and right
    tri = Curve(np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 80.0]]), closed=True, name="domain")
    facing = side_directions(tri)
    assert sorted(facing) == ["left", "right", "top"]
    names = side_names(tri, {"left": "west"})
    assert [n for f, n in zip(facing, names) if f == "left"] == ["west"]
    assert [n for f, n in zip(facing, names) if f == "top"] == ["free_surface"]
    assert [n for f, n in zip(facing, names) if f == "right"] == ["absorbing"]
    with pytest.raises(MeshoptError, match="no side of the domain curve faces bottom"):
        side_names(tri, {"bottom": "floor"})
    # SPECFEM2D's free-surface file: the upward side whatever its name, unless it is called absorbing
    assert free_surface_names(tri, None) == ("free_surface",)
    assert set(free_surface_names(tri, {"top": "topography"})) == {"topography", "free_surface"}
    assert "absorbing" not in free_surface_names(tri, {"top": "absorbing"})
    up = facing.index("top")
    shared = ["edge" if k == up or facing[k] == "left" else "other" for k in range(3)]
    assert "edge" not in free_surface_names(tri, shared)  # a name the top shares with a side stays absorbing


def test_element_velocity_is_the_model_at_the_centroids(model2):
    ex, result, _, _ = model2
    v = mj.element_velocity(result.mesh, ex.model)
    c = result.mesh.points[result.mesh.triangles].mean(axis=1)
    np.testing.assert_allclose(v, ex.model.sample(c))
    assert v.shape == (result.mesh.n_triangles,) and v.min() >= ex.model.vp.min()
    with pytest.raises(MeshoptError, match="model must be a VelocityModel"):
        mj.element_velocity(result.mesh, np.ones((3, 3)))


# ----------------------------------------------------------------------------- mesh files


def _tri_data(m, name):
    return np.concatenate([np.asarray(d) for d, c in zip(m.cell_data[name], m.cells) if c.type == "triangle"])


@pytest.mark.parametrize("fmt", ["gmsh22", "gmsh41", "vtu", "xdmf"])
def test_velocity_layer_groups_read_back_by_meshio(tmp_path, model2, fmt):
    ex, result, _, groups = model2
    mesh, v = result.mesh, mj.element_velocity(result.mesh, ex.model)
    path = str(tmp_path / ("m.msh" if fmt.startswith("gmsh") else f"m.{fmt}"))
    write_mesh(path, mesh, layer=result.layer, curve_edges=result.curve_edges, boundary=groups,
               velocity=v, file_format=fmt)
    m = meshio_read(path)
    np.testing.assert_array_equal(m.points[:, :2], mesh.points)
    tri = np.concatenate([c.data for c in m.cells if c.type == "triangle"])
    key = lambda t, *d: sorted(zip(map(tuple, t.tolist()), *(x.tolist() for x in d)))
    if fmt != "gmsh22":  # meshio 5.3 cannot read 2.2 $ElementData (meshio_read drops it): Gmsh below
        assert key(tri, _tri_data(m, "velocity"), _tri_data(m, "layer")) == key(mesh.triangles, v, result.layer)
    back, lay, ce = read_mesh(path)
    assert key(back.triangles, lay) == key(mesh.triangles, result.layer)
    names = set(result.curve_edges) | set(groups)
    if fmt == "xdmf":
        names -= {"domain"}  # each facet once: the domain edges carry the boundary groups' tags
        facets = meshio.read(tmp_path / "m_facets.xdmf")
        assert {c.type for c in facets.cells} == {"line"} and {c.type for c in m.cells} == {"triangle"}
        assert set(facets.field_data) == set(result.curve_edges) | set(groups)
    assert set(ce) == names
    for n in groups:
        assert sorted(map(tuple, np.sort(ce[n], axis=1).tolist())) == sorted(map(tuple, np.sort(groups[n], axis=1).tolist()))


def test_gmsh_reads_the_velocity_views(tmp_path):
    gmsh = pytest.importorskip("gmsh")
    mesh, layer, edges = two_layer_mesh(2)
    v = 1500.0 + np.arange(mesh.n_triangles)
    for fmt in ("gmsh22", "gmsh41"):
        path = str(tmp_path / f"{fmt}.msh")
        write_mesh(path, mesh, layer=layer, curve_edges=edges, velocity=v, file_format=fmt)
        gmsh.initialize()
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.open(path)
            views = {gmsh.option.getString(f"View[{gmsh.view.getIndex(t)}].Name"): t for t in gmsh.view.getTags()}
            assert set(views) == {"layer", "velocity"}
            _, tags, data, _, _ = gmsh.view.getModelData(views["velocity"], 0)
            etype, etags, enodes = gmsh.model.mesh.getElements(2)
            by_tag = dict(zip(np.asarray(tags).tolist(), np.ravel(data).tolist()))
            tri = np.asarray(enodes[0]).reshape(-1, 3) - 1
            got = {tuple(sorted(t)): by_tag[e] for t, e in zip(tri.tolist(), np.asarray(etags[0]).tolist())}
            want = {tuple(sorted(t)): x for t, x in zip(mesh.triangles.tolist(), v.tolist())}
            assert got == want
        finally:
            gmsh.finalize()


def test_z_up_writes_minus_depth_and_keeps_triangles_counter_clockwise(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    for fmt, name in (("gmsh22", "m.msh"), ("vtu", "m.vtu"), ("xdmf", "m.xdmf")):
        path = str(tmp_path / name)
        write_mesh(path, mesh, layer=layer, curve_edges=edges, z_up=True, file_format=fmt)
        m = meshio_read(path)
        np.testing.assert_array_equal(m.points[:, 1], -mesh.points[:, 1])
        tri = np.concatenate([c.data for c in m.cells if c.type == "triangle"])
        p = m.points[:, :2][tri]
        u, w = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        area = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
        assert np.all(area > 0)
        back, lay, _ = read_mesh(path, z_up=True)
        np.testing.assert_array_equal(back.points, mesh.points)


def test_mesh_file_bad_input(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    with pytest.raises(MeshoptError, match="velocity must be 72 finite numbers"):
        write_mesh(tmp_path / "m.msh", mesh, velocity=np.ones(3))
    with pytest.raises(MeshoptError, match="velocity must be"):
        write_mesh(tmp_path / "m.msh", mesh, velocity=np.full(72, np.nan))
    with pytest.raises(MeshoptError, match="boundary group 'interface' has the name of a curve"):
        write_mesh(tmp_path / "m.msh", mesh, curve_edges=edges, boundary={"interface": edges["interface"]})
    with pytest.raises(MeshoptError, match=r"boundary\['x'\] has a vertex index outside"):
        write_mesh(tmp_path / "m.msh", mesh, boundary={"x": [[0, 10**6]]})
    with pytest.raises(MeshoptError, match="the folder .* does not exist"):
        write_mesh(tmp_path / "none" / "m.msh", mesh)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", ["m.msh", "m41.msh", "m.vtu", "m.xdmf"])
def test_a_failed_write_leaves_no_file(tmp_path, monkeypatch, name):
    mesh, layer, edges = two_layer_mesh()
    fmt = "gmsh41" if name == "m41.msh" else None
    import meshopt_jax._gmsh as gm

    def half(path, *args, **kwargs):  # write part of the file, then fail
        with open(path, "w") as f:
            f.write("$MeshFormat\n")
        raise OSError("disk full")

    monkeypatch.setattr(meshio, "write", half)
    monkeypatch.setattr(gm, "_element_data_view", lambda *a: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        write_mesh(tmp_path / name, mesh, layer=layer, curve_edges=edges, file_format=fmt)
    assert os.listdir(tmp_path) == []
    monkeypatch.undo()
    write_mesh(tmp_path / name, mesh, layer=layer, curve_edges=edges, file_format=fmt)
    assert name in os.listdir(tmp_path) and not [f for f in os.listdir(tmp_path) if f.startswith(".")]


# ----------------------------------------------------------------------------- SPECFEM2D


def equilateral():
    return Mesh(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, np.sqrt(3.0)]]), np.array([[0, 1, 2]]), orient=True)


def test_equilateral_triangle_gives_quads_of_60_90_120_90_degrees():
    nodes, quads = mj.triangles_to_quads(equilateral())
    assert quads.shape == (3, 4) and len(nodes) == 3 + 3 + 1
    p = nodes[quads]
    for q in p:
        ang = []
        for k in range(4):
            u, w = q[k - 1] - q[k], q[(k + 1) % 4] - q[k]
            ang.append(np.degrees(np.arccos(u @ w / np.linalg.norm(u) / np.linalg.norm(w))))
        assert sorted(np.round(ang, 9).tolist()) == [60.0, 90.0, 90.0, 120.0]
    qq = mj.quad_quality(nodes, quads)
    np.testing.assert_allclose(qq["min_angle"], 60.0)
    np.testing.assert_allclose(qq["max_angle"], 120.0)
    np.testing.assert_allclose(qq["scaled_jacobian"], np.sin(np.radians(60.0)))
    report = quad_report(nodes, quads)  # skewness max(120 - 90, 90 - 60) / 90 = 1/3
    assert report["count"] == 3 and report["outside_22.5_157.5"] == 0
    assert report["angles"] == pytest.approx({"min": 60.0, "max": 120.0})
    assert report["skewness_max"] == pytest.approx(1 / 3)
    assert report["scaled_jacobian"] == pytest.approx({"min": np.sin(np.radians(60.0)), "mean": np.sin(np.radians(60.0))})


def test_quad_report_counts_the_quads_beyond_specfems_skewness_limit():
    # a flat triangle (angles about 11, 11, 158 degrees, apex (5, 1)): the base quads keep the
    # 11-degree corners; the apex quad's corner at the centroid (5, 1/3), between the edge
    # midpoints (2.5, 0.5) and (7.5, 0.5), is 180 - 2 atan((1/6) / 2.5) degrees
    flat = Mesh(np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 1.0]]), np.array([[0, 1, 2]]), orient=True)
    nodes, quads = mj.triangles_to_quads(flat)
    report = quad_report(nodes, quads)
    corner, widest = np.degrees(np.arctan2(1.0, 5.0)), 180.0 - 2.0 * np.degrees(np.arctan2(1.0 / 6.0, 2.5))
    assert report["angles"]["min"] == pytest.approx(corner) and report["angles"]["max"] == pytest.approx(widest)
    assert report["outside_22.5_157.5"] == 3
    assert report["skewness_max"] == pytest.approx((widest - 90) / 90)


def _read_table(path):
    lines = open(path).read().split("\n")
    return int(lines[0]), [list(map(float, l.split())) for l in lines[1:] if l.strip()]


def test_specfem2d_files(tmp_path, model2):
    ex, result, _, groups = model2
    mesh = result.mesh
    v = mj.element_velocity(mesh, ex.model)
    files = mj.write_specfem2d(tmp_path / "DATA", mesh, layer=result.layer, velocity=v, boundary=groups)
    n_nodes, xz = _read_table(files["nodes_coords_file"])
    xz = np.array(xz)
    assert n_nodes == len(xz) == mesh.n_points + len(mesh.edges()) + mesh.n_triangles
    n_el, quads = _read_table(files["mesh_file"])
    quads = np.array(quads, dtype=int) - 1
    assert n_el == len(quads) == 3 * mesh.n_triangles
    np.testing.assert_array_equal(xz[: mesh.n_points], np.c_[mesh.points[:, 0], -mesh.points[:, 1]])
    p = xz[quads]  # (q, 4, 2), z up
    x, z = p[..., 0], p[..., 1]
    area = 0.5 * np.sum(x * np.roll(z, -1, axis=1) - np.roll(x, -1, axis=1) * z, axis=1)
    assert np.all(area > 0)  # counter-clockwise in (x, z up)
    t = mesh.points[mesh.triangles]
    u, w = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    tri_area = 0.5 * np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    np.testing.assert_allclose(area.sum(), tri_area.sum(), rtol=1e-12)
    np.testing.assert_allclose(area.reshape(-1, 3).sum(axis=1), tri_area, rtol=1e-9)
    # each triangle's 3 quads meet at its centroid (one shared node)
    centroid = np.c_[mesh.points[mesh.triangles].mean(axis=1)[:, 0], -mesh.points[mesh.triangles].mean(axis=1)[:, 1]]
    shared = [set(a) & set(b) & set(c) for a, b, c in quads.reshape(-1, 3, 4).tolist()]
    assert all(len(s) == 1 for s in shared)
    g = np.array([s.pop() for s in shared])
    np.testing.assert_allclose(xz[g], centroid, atol=1e-9)
    mats = np.loadtxt(files["materials_file"], dtype=int)
    np.testing.assert_array_equal(mats, np.repeat(result.layer + 1, 3))
    # the boundary quad edges cover the domain boundary exactly once
    n_free, free = _read_table(files["free_surface_file"])
    n_abs, absorb = _read_table(files["absorbing_surface_file"])
    assert n_free == len(free) == 2 * len(groups["free_surface"]) and n_abs == len(absorb) == 2 * len(groups["absorbing"])
    assert all(len(r) == 4 and r[1] == 2 for r in free) and all(len(r) == 5 and r[1] == 2 for r in absorb)
    rows = np.array([r[:4] for r in free + absorb], dtype=int)
    el, ends = rows[:, 0] - 1, rows[:, 2:] - 1
    assert all(set(e) <= set(quads[q]) for q, e in zip(el, ends.tolist()))  # each edge is its element's
    quad_edges = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    uniq, counts = np.unique(quad_edges, axis=0, return_counts=True)
    boundary = {tuple(e) for e in uniq[counts == 1].tolist()}
    listed = [tuple(e) for e in np.sort(ends, axis=1).tolist()]
    assert len(listed) == len(set(listed)) and set(listed) == boundary
    # edge types: bottom (1) at z = -2000, right (2) at x = 4000, left (4) at x = 0
    kind = np.array([r[4] for r in absorb], dtype=int)
    ep = xz[np.array([r[2:4] for r in absorb], dtype=int) - 1]
    assert np.allclose(ep[kind == 1][..., 1], -2000.0) and np.allclose(ep[kind == 2][..., 0], 4000.0)
    assert np.allclose(ep[kind == 4][..., 0], 0.0) and set(kind.tolist()) == {1, 2, 4}
    table = [l.split() for l in open(files["materials_velocity.txt"]) if not l.startswith("#")]
    assert [int(r[0]) for r in table] == list(range(1, result.layer.max() + 2))
    for r in table:
        np.testing.assert_allclose(float(r[2]), np.median(v[result.layer == int(r[1])]), rtol=1e-5)
    qq = mj.quad_quality(*mj.triangles_to_quads(mesh))
    assert qq["min_angle"].min() > 10 and qq["max_angle"].max() < 180 and qq["scaled_jacobian"].min() > 0


def test_specfem2d_bad_input(tmp_path):
    mesh, layer, edges = two_layer_mesh()
    v = np.ones(mesh.n_triangles)
    with pytest.raises(MeshoptError, match="velocity must be"):
        mj.write_specfem2d(tmp_path, mesh, layer=layer, velocity=v[:3], boundary={})
    with pytest.raises(MeshoptError, match="layer must be"):
        mj.write_specfem2d(tmp_path, mesh, layer=layer[:3], velocity=v, boundary={})
    with pytest.raises(MeshoptError, match="parent folder .* does not exist"):
        mj.write_specfem2d(tmp_path / "a" / "b", mesh, layer=layer, velocity=v, boundary={})
    with pytest.raises(MeshoptError, match=r"boundary \(absorbing\): edge 0"):
        mj.write_specfem2d(tmp_path, mesh, layer=layer, velocity=v, boundary={"absorbing": [[0, 20]]})
    assert os.listdir(tmp_path) == []
