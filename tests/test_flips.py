import numpy as np
import pytest
from scipy.spatial import Delaunay

from meshopt_jax.flips import flip_edges, interior_edges
from meshopt_jax.mesh import Mesh, radius_ratios_host, signed_areas_host

# A long thin quad split along its long diagonal: both triangles are slivers.
QUAD = np.array([[0.0, 0.0], [10.0, -1.0], [20.0, 0.0], [10.0, 1.0]])
LONG = np.array([[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("criterion", ["delaunay", "quality"])
def test_a_bad_diagonal_is_flipped(criterion):
    mesh, n = flip_edges(Mesh(QUAD, LONG), criterion=criterion)
    assert n == 1
    assert sorted(map(sorted, mesh.triangles.tolist())) == [[0, 1, 3], [1, 2, 3]]
    assert radius_ratios_host(mesh.points, mesh.triangles).min() > radius_ratios_host(QUAD, LONG).min()


def test_protected_edges_stay():
    mesh, n = flip_edges(Mesh(QUAD, LONG), protected=np.array([[2, 0]]))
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
