import numpy as np
import pytest

from meshopt_jax._mesh import interior_edges, radius_ratios_host
from meshopt_jax._valence import defect_census, valence_excess


def _lattice(n=8):
    """An equilateral triangulation of a parallelogram of the triangular lattice: (points, triangles)."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    pts = np.c_[(i + 0.5 * j).ravel(), (np.sqrt(3) / 2 * j).ravel()].astype(float)
    v = lambda a, b: a * (n + 1) + b  # noqa: E731
    tri = []
    for a in range(n):
        for b in range(n):
            tri += [[v(a, b), v(a + 1, b), v(a, b + 1)], [v(a + 1, b), v(a + 1, b + 1), v(a, b + 1)]]
    return pts, np.array(tri)


def _flip_one(pts, tri):
    """Flip the interior edge nearest the middle: (triangles, (a, b) the old edge, (c, d) the new)."""
    t = tri.copy()
    t1, k1, t2, k2 = interior_edges(t)
    a, b = t[t1, k1], t[t1, (k1 + 1) % 3]
    e = int(np.argmin(np.linalg.norm(0.5 * (pts[a] + pts[b]) - pts.mean(0), axis=1)))
    a, b, c, d = a[e], b[e], t[t1[e], (k1[e] + 2) % 3], t[t2[e], (k2[e] + 2) % 3]
    t[t1[e]], t[t2[e]] = [a, d, c], [d, b, c]
    return t, (a, b), (c, d)


def test_an_equilateral_patch_has_no_defect_even_on_its_boundary():
    pts, tri = _lattice()
    assert not valence_excess(pts, tri).any()
    c = defect_census(pts, tri)
    assert (c["defects"], c["triangles_at_defects"], c["vertices"]) == (0, 0.0, len(pts))


def test_one_flip_makes_two_fives_and_two_sevens_at_its_quad():
    pts, tri = _lattice()
    t, (a, b), (c, d) = _flip_one(pts, tri)
    ex = valence_excess(pts, t)
    assert ex[[a, b]].tolist() == [-1, -1] and ex[[c, d]].tolist() == [1, 1]
    assert np.count_nonzero(ex) == 4
    census = defect_census(pts, t)
    assert (census["defects"], census["fewer"], census["more"], census["worse"]) == (4, 2, 2, 0)
    # the triangles at the four quad vertices: 5 + 5 + 7 + 7, the flipped pair counted once each
    touching = np.isin(t, [a, b, c, d]).any(axis=1).sum()
    assert census["triangles_at_defects"] == pytest.approx(touching / len(t))


def test_the_two_losses_add_up_to_one_minus_q_mean_and_do_not_see_scale_or_rotation():
    pts, tri = _lattice()
    t, _, _ = _flip_one(pts, tri)
    rng = np.random.default_rng(0)
    moved = pts + 0.05 * rng.standard_normal(pts.shape)
    c = defect_census(moved, t)
    assert c["loss_at_defects"] + c["loss_elsewhere"] == pytest.approx(1 - radius_ratios_host(moved, t).mean())
    rot = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    c2 = defect_census(37.0 * moved @ rot.T + 5.0, t)
    assert c2 == pytest.approx(c)


def test_unused_vertices_are_not_counted():
    pts, tri = _lattice()
    extra = np.vstack([pts, [[100.0, 100.0]]])
    c = defect_census(extra, tri)
    assert (c["vertices"], c["defects"]) == (len(pts), 0)


def test_a_vertex_removed_and_its_hole_fanned_leaves_a_hub_with_two_more_and_two_with_one_fewer():
    pts, tri = _lattice()
    v = int(np.argmin(np.linalg.norm(pts - pts.mean(0), axis=1)))
    ring = tri[np.isin(tri, v).any(axis=1)]
    # the hexagon around v, counter-clockwise: each ring triangle (v, x, y) gives the step x -> y
    step = {}
    for t in ring:
        k = int(np.flatnonzero(t == v)[0])
        step[int(t[(k + 1) % 3])] = int(t[(k + 2) % 3])
    hexagon = [next(iter(step))]
    while len(hexagon) < 6:
        hexagon.append(step[hexagon[-1]])
    h = hexagon
    fan = [[h[0], h[i], h[i + 1]] for i in range(1, 5)]
    t = np.vstack([tri[~np.isin(tri, v).any(axis=1)], fan])
    ex = valence_excess(pts, t)
    assert (ex[h[0]], ex[h[1]], ex[h[5]]) == (2, -1, -1) and np.count_nonzero(ex) == 3
    c = defect_census(pts, t)
    assert (c["vertices"], c["defects"], c["fewer"], c["more"], c["worse"]) == (len(pts) - 1, 3, 2, 0, 1)


def test_the_quality_report_carries_the_census():
    from meshopt_jax import Mesh, VelocityModel, quality_report

    pts, tri = _lattice()
    t, _, _ = _flip_one(pts, tri)
    model = VelocityModel(np.full((20, 20), 2000.0), (1.0, 1.0))
    rep = quality_report(Mesh(pts, t), model, [], scaleref=1.0)
    assert rep["valence"] == defect_census(pts, t) and rep["valence"]["defects"] == 4
    assert "valence.defects" in str(rep)
