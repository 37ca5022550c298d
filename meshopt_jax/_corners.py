"""Short pieces at sharp corners of the domain, lengthened within the curve tolerance
(issue 20, ``follow="refine"``). Host NumPy.

A corner C of the domain curve sharper than ``_features.SHARP`` (inside) gets one
triangle, with C's angle alpha and the piece a = |C T| to the next key point T as two of
its sides: at q >= 0.5 its inscribed diameter is at most about 0.57 a (alpha 39 degrees),
whatever the size field asks. The sharp zigzag's side corner (39 degrees, a 16.06 m piece
to the last tooth) caps it at 9.2 m, 0.195 scl; Gmsh reaches 0.206 there only with a
sliver (q 0.18).

Where T is a reflex corner (the domain turns inwards there), moving T on along C -> T
keeps C's angle and T on the edge C T', and only lengthens the piece: T' = T + t (T - C)
/ a, with the largest t whose path C T' W (W the vertex after T) stays within ``share``
of the curve tolerance of the path C T W, both ways (in scl at each point). W must be a
key point too: the mesh then follows both straight pieces C T' and T' W exactly (their
ends are vertices), so the move's miss is the curve's. Three quarters of the tolerance:
the zigzag's piece 16.06 -> 19.6 m, 0.065 scl off, smallest di/scl over seeds 0-3 0.222,
0.231, 0.219, 0.220 (half: 18.4 m, 0.043 scl, 0.216, 0.205, 0.170, 0.201; none: 0.187,
0.188, 0.190, 0.185). Only a piece shorter than the floor's edge
(``sqrt(3) floor scl``, the one `_features` leaves unrefined) is lengthened, by at most
what makes it that long; a T where another curve meets the domain, or whose move would
cross a curve, stays. None of the other built-in models has such a piece.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from jaxtyping import Float

from ._curves import Curve, intersections
from ._features import SHARP
from ._gaps import subdivide
from ._sizing import SizeField

__all__ = ["CornerMove", "inside_angles", "lengthen_corner_pieces"]

_TURN = 30.0  # degrees: a key point's corner (`_curves.key_points`)
_STEPS = 40  # bisection steps on t: t_max / 2^40, far below round-off of the points


@dataclasses.dataclass(frozen=True)
class CornerMove:
    """One key point moved on to lengthen a short piece at a sharp corner.

    Attributes:
        curve: the domain curve's label; ``corner``: (x, z) of the sharp corner C.
        point: (x, z) of the key point T before, ``to``: after the move.
        piece: |C T| before and after (metres).
        miss: the largest distance between the old and the new path, in scl.
    """

    curve: str
    corner: tuple[float, float]
    point: tuple[float, float]
    to: tuple[float, float]
    piece: tuple[float, float]
    miss: float

    def __str__(self) -> str:
        return (f"{self.curve}: key point ({self.point[0]:.6g}, {self.point[1]:.6g}) moved {self.piece[1] - self.piece[0]:.3g} m "
                f"on from the corner ({self.corner[0]:.6g}, {self.corner[1]:.6g}), piece {self.piece[0]:.3g} -> "
                f"{self.piece[1]:.3g} m ({self.miss:.3f} scl off)")


def inside_angles(pts: Float[np.ndarray, "k 2"]) -> Float[np.ndarray, " k"]:
    """(k,) the inside angle (degrees) at each vertex of a closed polygon, either orientation."""
    u = np.roll(pts, 1, axis=0) - pts
    v = np.roll(pts, -1, axis=0) - pts
    x, z = pts[:, 0], pts[:, 1]
    ccw = np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z) > 0
    ang = np.degrees(np.arctan2(v[:, 0] * u[:, 1] - v[:, 1] * u[:, 0], np.sum(u * v, axis=1))) % 360.0
    return ang if ccw else 360.0 - ang


def _to_path(p: Float[np.ndarray, "n 2"], path: Float[np.ndarray, "m 2"]) -> Float[np.ndarray, " n"]:
    """(n,) the distance from each point to the polyline ``path`` (host)."""
    a, b = path[:-1][None], path[1:][None]  # (1, m-1, 2)
    ab = b - a
    t = np.clip(np.sum((p[:, None] - a) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-300), 0.0, 1.0)
    return np.min(np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=2), axis=1)


def _miss(old: Float[np.ndarray, "3 2"], new: Float[np.ndarray, "3 2"], size: SizeField, spacing: float) -> float:
    """The larger of the two one-sided distances between the paths, each sample's in its
    own scl (as `quality_report` measures a curve; sampled every ``spacing`` metres)."""
    a, b = subdivide(old, spacing), subdivide(new, spacing)
    return max(float(np.max(_to_path(a, new) / size.sample(a))), float(np.max(_to_path(b, old) / size.sample(b))))


def _crosses(path: Float[np.ndarray, "3 2"], others: Sequence[Float[np.ndarray, "l 2"]], ends_ok: int) -> bool:
    """Whether the path meets any of ``others`` more often than at its ``ends_ok`` shared end points."""
    return sum(len(intersections(path, o)) for o in others) > ends_ok


def lengthen_corner_pieces(
    curves: Sequence[Curve], size: SizeField, *, tolerance: float, floor: float, share: float = 0.75
) -> tuple[list[Curve], tuple[CornerMove, ...]]:
    """The curves with the domain's short pieces at sharp corners lengthened (module
    docstring), and the moves; the curves themselves (same objects) when none moves."""
    curves = list(curves)
    k = next((i for i, c in enumerate(curves) if c.closed), None)
    if k is None:
        return curves, ()
    dom = curves[k]
    pts = dom.points.copy()  # (n, 2)
    n = len(pts)
    if n < 4:
        return curves, ()
    inside = inside_angles(pts)
    turn = np.abs(180.0 - inside)  # (n,) degrees the curve turns at each vertex
    others = [c.loop_points() for j, c in enumerate(curves) if j != k]
    scale = float(np.ptp(pts, axis=0).max())
    moves: list[CornerMove] = []
    moved = np.zeros(n, bool)
    for c in np.flatnonzero(inside < SHARP):
        for d in (1, -1):
            t_i, w_i = (c + d) % n, (c + 2 * d) % n
            C, T, W = pts[c].copy(), pts[t_i].copy(), pts[w_i].copy()
            if moved[t_i] or moved[w_i] or moved[c] or min(turn[t_i], turn[w_i]) <= _TURN or inside[t_i] <= 180.0:
                continue
            a = float(np.linalg.norm(T - C))
            short = np.sqrt(3.0) * floor * float(size.sample(0.5 * (C + T)[None])[0])
            old = np.array([C, T, W])
            u = (T - C) / a
            limit = share * tolerance
            lo, hi = 0.0, short - a
            if hi <= 0.0:  # a piece as long as the floor's edge stays
                continue
            for _ in range(_STEPS):
                mid = 0.5 * (lo + hi)
                if _miss(old, np.array([C, T + mid * u, W]), size, 0.01 * a) <= limit:
                    lo = mid
                else:
                    hi = mid
            if lo <= 1e-9 * scale:
                continue
            new = np.array([C, T + lo * u, W])
            first, last = (w_i, c) if d == 1 else (c, w_i)  # the domain without C T W, from C or W round
            rest = np.roll(pts, -first, axis=0)[: (last - first) % n + 1]
            # T' lies inside, so a curve ending on C T W (a horizon on the domain) crosses C T' W
            if _crosses(new, others, 0) or _crosses(new, [rest], 2):
                continue
            pts[t_i] = new[1]
            moved[t_i] = True
            moves.append(CornerMove(dom.label(k), tuple(C.tolist()), tuple(T.tolist()), tuple(new[1].tolist()),
                                    (a, a + lo), _miss(old, new, size, 0.01 * a)))
    if not moves:
        return curves, ()
    curves[k] = Curve(pts, closed=True, name=dom.name)
    return curves, tuple(moves)
