"""Tests for the banded lattice start (meshopt_jax/_seeding.py, issue 21).

Checked against what a lattice is, independently of the code: in one band the seeded
points are a hexagonal lattice (every inner Delaunay vertex has six neighbours at one
distance), the defects of a two-band field lie along the seam, the point count follows
the density 2 / (sqrt(3) h^2) of an equilateral mesh, and no two points crowd.
"""

import numpy as np
import pytest
from scipy.spatial import Delaunay, cKDTree

from meshopt_jax import _seeding as seeding
from meshopt_jax._seeding import BAND_RATIO, SQRT3, seed_points
from meshopt_jax._valence import valence_excess

BOX = (0.0, 100.0, 0.0, 60.0)


def interior(hfun, seed=0):
    _, _, pin = seed_points(BOX, hfun, np.random.default_rng(seed))
    return pin


def away_from_box(p, margin):
    return (p[:, 0] > BOX[0] + margin) & (p[:, 0] < BOX[1] - margin) & (p[:, 1] > BOX[2] + margin) & (p[:, 1] < BOX[3] - margin)


def test_one_band_is_a_perfect_hexagonal_lattice():
    h = 2.0
    p = interior(lambda x: np.full(len(x), h))
    tri = Delaunay(p).simplices
    inner = away_from_box(p, 3 * h)
    excess = valence_excess(p, tri)
    assert inner.sum() > 500
    assert np.all(excess[inner] == 0)
    d, _ = cKDTree(p).query(p[inner], k=7)
    # six neighbours at one spacing: h itself (one size is the middle of its band)
    np.testing.assert_allclose(d[:, 1:], h, rtol=1e-9)


def test_two_bands_have_their_defects_along_the_seam_only():
    h0, h1, seam = 2.0, 2.0 * BAND_RATIO**2, 50.0
    p = interior(lambda x: np.where(x[:, 0] < seam, h0, h1))
    tri = Delaunay(p).simplices
    bad = (valence_excess(p, tri) != 0) & away_from_box(p, 3 * h1)
    assert bad.any()  # two lattices of different spacing cannot join without defects
    assert np.all(np.abs(p[bad, 0] - seam) < 2 * h1)


@pytest.mark.parametrize("grade, seed", [(0.0, 0), (0.3, 0), (0.3, 1), (0.3, 2)])
def test_count_follows_the_equilateral_density(grade, seed):
    def hfun(x):
        return 1.5 * (1.0 + grade * x[:, 1] / 60.0)

    p = interior(hfun, seed)
    # the integral of 2 / (sqrt(3) h^2) over the box less the margin of about h / 2 along its
    # sides that no interior point takes (the box-side points go there)
    z = np.linspace(0, 60, 2001)
    h = hfun(np.c_[np.zeros_like(z), z])
    per_z = 2 / (SQRT3 * h**2) * (100.0 - h)
    expected = np.trapezoid(per_z, z) - 2 / (SQRT3 * h[0]) * 0.5 - 2 / (SQRT3 * h[-1]) * 0.5
    # the seams between bands come out a little short of points (up to 3.1 % over seeds
    # 0-2 here; the DistMesh steps close them)
    assert len(p) == pytest.approx(expected, rel=0.04)


def test_no_two_points_crowd_across_a_graded_field():
    def hfun(x):
        return 1.0 + 0.03 * x[:, 0] + 0.02 * x[:, 1]

    p = interior(hfun)
    h = hfun(p)
    pairs = cKDTree(p).query_pairs(0.5 * h.max(), output_type="ndarray")
    d = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
    # half an edge: a sliver's worth closer than any triangle the smoother starts from
    assert np.all(d >= 0.5 * np.minimum(h[pairs[:, 0]], h[pairs[:, 1]]))


def test_thinning_keeps_the_first_of_a_close_pair():
    p = np.array([[0.0, 0.0], [0.5, 0.0], [2.0, 0.0], [2.3, 0.0]])
    q, h = seeding._thinned(p, np.ones(4), 0.6)
    np.testing.assert_array_equal(q, p[[0, 2]])
    assert len(h) == 2


def test_the_seed_shifts_the_lattice():
    a = interior(lambda x: np.full(len(x), 2.0), seed=0)
    b = interior(lambda x: np.full(len(x), 2.0), seed=1)
    c = interior(lambda x: np.full(len(x), 2.0), seed=0)
    np.testing.assert_array_equal(a, c)
    assert not (len(a) == len(b) and np.allclose(a, b))


def test_a_box_smaller_than_one_spacing_gets_no_interior_point():
    _, _, pin = seed_points((0.0, 1.0, 0.0, 1.0), lambda x: np.full(len(x), 5.0), np.random.default_rng(0))
    assert pin.shape == (0, 2)
