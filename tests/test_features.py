"""Curve features (issue 20 item 2, follow="refine"): the piece limit and its exception
for pieces shorter than the floor's edge (`_features`), and the short pieces at sharp
domain corners lengthened within the tolerance (`_corners`)."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

import meshopt_jax as mj  # noqa: E402
from meshopt_jax._corners import lengthen_corner_pieces  # noqa: E402
from meshopt_jax._features import feature_limits  # noqa: E402

SCL = 47.0


def _flat(value=SCL, w=600.0, h=300.0, d=5.0):
    return mj.SizeField(np.full((int(h / d) + 1, int(w / d) + 1), value), (d, d))


def _to_path(p, path):
    """Brute-force distance from points to a polyline (independent of the module's)."""
    out = np.full(len(p), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        out = np.minimum(out, np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1))
    return out


def _dense(path, n=2000):
    return np.vstack([a + np.linspace(0, 1, n)[:, None] * (b - a) for a, b in zip(path[:-1], path[1:])])


def test_a_piece_shorter_than_the_floor_edge_asks_nothing():
    """Pieces of 50 m between corners ask d = 50 / sqrt(3) (28.9 m under 100 m elements);
    a 20 m piece would ask 11.5 m, below the floor (25 m, whose edge is 43 m): it asks
    nothing, and its key points take the 50 m pieces' limit."""
    u = np.array([np.cos(np.radians(60)), np.sin(np.radians(60))])
    v = np.array([np.cos(np.radians(-60)), np.sin(np.radians(-60))])
    pts = [np.array([0.0, 800.0]), np.array([1000.0, 800.0])]
    pts.append(pts[-1] + 20.0 * u)  # the short piece
    for k in range(6):  # 50 m teeth
        pts.append(pts[-1] + 50.0 * (v if k % 2 == 0 else u))
    pts.append(pts[-1] + np.array([1000.0, 0.0]))
    curve = mj.Curve(np.array(pts), name="c")
    size = mj.SizeField(np.full((201, 401), 100.0), (10.0, 10.0))
    p, w = feature_limits([curve], size, tolerance=0.1, floor=0.25)
    assert len(p) > 0 and np.allclose(w, 50.0 / np.sqrt(3.0))
    on_short = _to_path(p, np.array(pts[1:3])) < 1e-6
    assert not np.any(on_short & (np.linalg.norm(p - pts[1], axis=1) > 1e-6) & (np.linalg.norm(p - pts[2], axis=1) > 1e-6))


def _corner_domain(tooth=+1.0):
    """A box whose top ends in a tooth (reflex for tooth=+1: pointing into the domain,
    z down) 10 m before a 34.5-degree corner at (400, 47.45): the zigzag's side corner."""
    top = [[0.0, 50.0], [380.0, 50.0], [390.0, 50.0 + 12.0 * tooth], [400.0, 47.45]]
    return np.array(top + [[400.0, 200.0], [0.0, 200.0]])


def test_short_piece_at_a_sharp_corner_is_lengthened_within_the_tolerance():
    pts = _corner_domain()
    dom = mj.Curve(pts, closed=True, name="domain")
    C, T, W = pts[3], pts[2], pts[1]
    for tol, share in ((0.05, 0.75), (0.1, 0.5)):
        curves, moves = lengthen_corner_pieces([dom], _flat(), tolerance=tol, floor=0.25, share=share)
        assert len(moves) == 1
        new = curves[0].points
        T2 = new[2]
        assert np.array_equal(np.delete(new, 2, axis=0), np.delete(pts, 2, axis=0))  # only T moves
        # on along C -> T: T stays on the edge C T', the corner's angle stays
        d, e = T - C, T2 - C
        assert abs(d[0] * e[1] - d[1] * e[0]) < 1e-9 * np.linalg.norm(d) * np.linalg.norm(e)
        assert np.linalg.norm(e) > np.linalg.norm(d) + 1.0
        # the largest move within share * tol scl of the old path (both ways), measured here
        old_p, new_p = np.array([C, T, W]), np.array([C, T2, W])
        miss = max(_to_path(_dense(old_p), new_p).max(), _to_path(_dense(new_p), old_p).max()) / SCL
        assert miss <= share * tol * (1 + 1e-3) and miss >= share * tol * 0.98, miss
        assert abs(moves[0].miss - miss) < 1e-3 * share * tol


def test_corner_pieces_that_stay():
    """A tooth pointing out of the domain (the move would leave it), a piece as long as the
    floor's edge, and a piece where a horizon meets the domain are left alone."""
    size = _flat()
    # the same sharp corner, the tooth before it now convex (the top comes down to it)
    convex = np.array([[0.0, 90.0], [392.0, 90.0], [390.0, 62.0], [400.0, 47.45], [400.0, 200.0], [0.0, 200.0]])
    out = mj.Curve(convex, closed=True, name="domain")
    assert lengthen_corner_pieces([out], size, tolerance=0.1, floor=0.25)[1] == ()
    pts = _corner_domain()
    dom = mj.Curve(pts, closed=True, name="domain")
    assert lengthen_corner_pieces([dom], size, tolerance=0.1, floor=0.15)[1] == ()  # edge 12.2 m < 17.65
    end = 0.5 * (pts[1] + pts[2])  # a horizon ending on the piece T W
    horizon = mj.Curve(np.array([[0.0, 120.0], [200.0, 120.0], end]), name="h")
    curves, moves = lengthen_corner_pieces([dom, horizon], size, tolerance=0.1, floor=0.25)
    assert moves == () and curves[0] is dom
    # the reversed domain (clockwise) moves the same point
    back = mj.Curve(pts[::-1], closed=True, name="domain")
    moves = lengthen_corner_pieces([back], size, tolerance=0.1, floor=0.25)[1]
    assert len(moves) == 1 and moves[0].point == tuple(pts[2])


def test_miss_limits_against_an_arcs_sagitta():
    """A mesh edge under a circular arc of sagitta s: the largest miss is s / scl, and the
    size asked at the apex is sqrt(aim tolerance / miss) of the target (a chord's miss goes
    as its length squared); a curve along the edges asks nothing."""
    from meshopt_jax._features import _REFIT_AIM, miss_limits
    from meshopt_jax._mesh import Mesh

    size, L, s = _flat(), 100.0, 4.0
    mesh = Mesh(np.array([[100.0, 100.0], [100.0 + L, 100.0], [100.0 + L, 100.0 + L], [100.0, 100.0 + L]]),
                np.array([[0, 1, 2], [0, 2, 3]]))
    R = (s * s + L * L / 4) / (2 * s)
    x = np.linspace(100.0, 100.0 + L, 201)  # the apex (x = 150) is a vertex
    arc = mj.Curve(np.c_[x, 100.0 + s - R + np.sqrt(R * R - (x - 150.0) ** 2)], name="arc")
    pts, want, worst = miss_limits(mesh, [arc], size, size, tolerance=0.05, floor=0.25)
    assert worst == pytest.approx(s / SCL, rel=1e-9)
    assert np.all(pts[:, 1] - 100.0 > _REFIT_AIM * 0.05 * SCL - 1e-6)  # the samples above the aim
    assert want.min() == pytest.approx(SCL * np.sqrt(_REFIT_AIM * 0.05 / (s / SCL)), rel=1e-9)
    assert np.all(want < SCL) and np.all(want >= 0.25 * SCL)
    edge = mj.Curve(np.array([[100.0, 100.0], [100.0 + L, 100.0]]), name="on")
    pts, want, worst = miss_limits(mesh, [edge], size, size, tolerance=0.05, floor=0.25)
    assert len(pts) == 0 and worst < 1e-12
