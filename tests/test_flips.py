import numpy as np
import pytest
from scipy.spatial import Delaunay

from meshopt_jax._flips import VALENCE_TRADE, flip_edges
from meshopt_jax._mesh import interior_edges
from meshopt_jax._mesh import Mesh, radius_ratios_host, signed_areas_host

# A long thin quad split along its long diagonal: both triangles are slivers.
QUAD = np.array([[0.0, 0.0], [10.0, -1.0], [20.0, 0.0], [10.0, 1.0]])
LONG = np.array([[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("criterion", ["delaunay", "quality"])
def test_a_bad_diagonal_is_flipped(criterion):
    mesh, n = flip_edges(Mesh(QUAD, LONG), criterion=criterion)
    assert n == 1
    assert sorted(map(sorted, mesh.triangles.tolist())) == [[0, 1, 3], [1, 2, 3]]
    assert radius_ratios_host(mesh.points, mesh.triangles).min() > radius_ratios_host(QUAD, LONG).min()


def test_valence_flips_make_no_sliver():
    # The other diagonal is still a sliver (q < 0.5): the valence criterion leaves it.
    assert flip_edges(Mesh(QUAD, LONG), criterion="valence")[1] == 0


@pytest.mark.parametrize("criterion", ["delaunay", "quality"])
def test_protected_edges_stay(criterion):
    mesh, n = flip_edges(Mesh(QUAD, LONG), protected=np.array([[2, 0]]), criterion=criterion)
    assert n == 0
    np.testing.assert_array_equal(mesh.triangles, LONG)


def test_delaunay_mesh_needs_no_flip_and_scrambled_one_is_repaired():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 100, (200, 2))
    tri = Delaunay(pts).simplices
    mesh = Mesh(pts, tri, orient=True)
    assert flip_edges(mesh)[1] == 0
    # Flip a few interior edges the wrong way, then let flip_edges put them back.
    t1, k1, t2, k2 = interior_edges(mesh.triangles)
    bad = np.array(mesh.triangles)
    done = set()
    for e in range(0, len(t1), 7):
        a, b = bad[t1[e], k1[e]], bad[t1[e], (k1[e] + 1) % 3]
        c, d = bad[t1[e], (k1[e] + 2) % 3], bad[t2[e], (k2[e] + 2) % 3]
        if {t1[e], t2[e]} & done:
            continue
        new1, new2 = [a, d, c], [d, b, c]
        if (signed_areas_host(pts, np.array([new1, new2])) > 0).all():
            bad[t1[e]], bad[t2[e]] = new1, new2
            done |= {t1[e], t2[e]}
    repaired, n = flip_edges(Mesh(pts, bad))
    assert n >= len(done) // 2
    assert sorted(map(tuple, np.sort(repaired.triangles, 1).tolist())) == sorted(map(tuple, np.sort(mesh.triangles, 1).tolist()))


def _lattice(nx=12, nz=10):
    """An equilateral lattice: 6 triangles around inner vertices, 3 along the straight top
    and bottom (the valence criterion's targets)."""
    j, i = np.meshgrid(np.arange(nz), np.arange(nx), indexing="ij")
    pts = np.c_[(i + 0.5 * (j % 2)).ravel(), (j * np.sqrt(3) / 2).ravel()].astype(float)
    return Mesh(pts, Delaunay(pts).simplices, orient=True)


def _counts(mesh):
    return np.bincount(mesh.triangles.ravel(), minlength=mesh.n_points)


def test_valence_flips_undo_wrong_flips_in_an_equilateral_lattice():
    mesh = _lattice()
    assert flip_edges(mesh, criterion="valence")[1] == 0
    t1, k1, t2, k2 = interior_edges(mesh.triangles)
    tri = np.array(mesh.triangles)
    inner = ~mesh.boundary_vertices()
    done = []
    for e in range(0, len(t1), 13):  # a few edges apart, between inner vertices
        a, b = tri[t1[e], k1[e]], tri[t1[e], (k1[e] + 1) % 3]
        c, d = tri[t1[e], (k1[e] + 2) % 3], tri[t2[e], (k2[e] + 2) % 3]
        quad = [a, b, c, d]
        if not inner[quad].all() or any(set(quad) & set(q) for q in done):
            continue
        tri[t1[e]], tri[t2[e]] = [a, d, c], [d, b, c]
        done.append(quad)
    bad = Mesh(mesh.points, tri)
    assert len(done) >= 3 and (_counts(bad) != _counts(mesh)).sum() == 4 * len(done)
    repaired, n = flip_edges(bad, criterion="valence")
    assert n == len(done)
    # Protecting the wrongly flipped edges keeps them.
    kept, n_kept = flip_edges(bad, protected=np.array([[q[2], q[3]] for q in done]), criterion="valence")
    assert n_kept == 0
    np.testing.assert_array_equal(_counts(repaired), _counts(mesh))
    q = radius_ratios_host(repaired.points, repaired.triangles)
    np.testing.assert_allclose(np.sort(q), np.sort(radius_ratios_host(mesh.points, mesh.triangles)))


@pytest.mark.parametrize("criterion", ["delaunay", "quality", "valence"])
def test_flips_end_where_no_edge_of_the_whole_mesh_gains(criterion, random_mesh):
    # After the first round only edges near the last flips are tested; that must miss
    # nothing: a second call, which tests every edge again, finds nothing to flip.
    mesh = random_mesh(400, seed=7)
    rng = np.random.default_rng(7)
    tri = mesh.triangles.copy()
    t1, k1, t2, k2 = interior_edges(tri)
    # Scramble: flip a random third of the interior edges that stay convex.
    for e in rng.permutation(len(t1))[: len(t1) // 3]:
        a, b = tri[t1[e], k1[e]], tri[t1[e], (k1[e] + 1) % 3]
        c, d = tri[t1[e], (k1[e] + 2) % 3], tri[t2[e], (k2[e] + 2) % 3]
        if {a, b} <= set(tri[t2[e]]) and c not in tri[t2[e]]:
            new = np.array([[a, d, c], [d, b, c]])
            if (signed_areas_host(mesh.points, new) > 1e-9).all():
                tri[t1[e]], tri[t2[e]] = new
    scrambled = Mesh(mesh.points, tri)
    once, n1 = flip_edges(scrambled, criterion=criterion)
    assert n1 > 0
    again, n2 = flip_edges(once, criterion=criterion)
    assert n2 == 0


@pytest.mark.parametrize("t, flipped_by", [(0.5, {"default", "loose"}), (0.55, {"loose"}), (0.6, set())])
def test_the_valence_trade_bounds_the_shape_a_flip_may_cost(t, flipped_by):
    """One wrong flip in the lattice (valences 5, 5, 7, 7), then its new edge's end points
    moved toward each other: the wrong pair's q rises and flipping back would cost more
    shape the further they move. Flipping back keeps max(floor, keep * q) of the worse q."""
    mesh = _lattice()
    a, b, c, d = 30, 29, 17, 41  # edge (a, b) horizontal, c below and d above it
    tri = np.array(mesh.triangles)
    row = {frozenset(r): i for i, r in enumerate(tri.tolist())}
    tri[row[frozenset((a, b, c))]], tri[row[frozenset((a, b, d))]] = [a, d, c], [d, b, c]
    p = mesh.points.copy()
    p[[c, d]] += t * (p[[c, d]].mean(axis=0) - p[[c, d]])
    now = radius_ratios_host(p, np.array([[a, d, c], [d, b, c]])).min()
    back = radius_ratios_host(p, np.array([[a, b, c], [b, a, d]])).min()
    assert 0.5 < back < now  # flipping back lowers the worse q: by 0.82, 0.70, 0.60 of it
    for name, trade in (("default", VALENCE_TRADE), ("loose", (0.5, 0.65, 3.0))):
        out, n = flip_edges(Mesh(p, tri), criterion="valence", trade=trade)
        assert (n == 1) == (name in flipped_by), (name, back / now)
        assert _counts(out)[[a, b, c, d]].tolist() == ([6, 6, 6, 6] if n else [5, 5, 7, 7])
