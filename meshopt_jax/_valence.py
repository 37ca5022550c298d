"""Valence defects of a triangle mesh (host, NumPy): where the mesh is not locally equilateral.

An equilateral mesh puts 6 triangles at an inner vertex and 3 at a vertex of a straight
boundary or on either side of a straight curve: as many as its angle sum over 60 degrees.
A vertex with one triangle fewer ("5") or more ("7") is a defect, and its triangles cannot
all be equilateral, whatever the optimiser does with the vertices. Most defects in a
relaxed mesh come as 5-7 pairs (dislocations), which flips only move along (issue 21).
Measured on model2 at 1e5 triangles (``defect_census``): with the former dithered start
29 % of our vertices were defects at 50 + 15 DistMesh steps and 18 % at 200 + 60, against
8.2 % of Gmsh's, and the triangles touching one held 75-86 % of the loss 1 - q mean; the
banded start (`_seeding`) leaves 3.0 %.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from ._mesh import angle_deficits, radius_ratios_host

__all__ = ["valence_excess", "defect_census"]


def valence_excess(points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]) -> Int[np.ndarray, " n"]:
    """Per vertex, its triangle count minus an equilateral mesh's (its angle sum / 60
    degrees), rounded: 0 where the vertex is regular, -1 for an inner "5", +1 for a "7";
    vertices in no triangle get 0 (host)."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    return np.rint(-angle_deficits(p, t, len(p))).astype(np.int64)  # (n,)


def defect_census(points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]) -> dict:
    """How many vertices are defects and what they cost in shape (host).

    Returns a dict: ``vertices`` (used by a triangle), ``defects`` (|excess| >= 1),
    ``fraction`` (defects / vertices), ``fewer`` and ``more`` (excess -1 and +1),
    ``worse`` (|excess| >= 2), ``triangles_at_defects`` (fraction of the triangles with a
    defect corner), ``loss_at_defects`` and ``loss_elsewhere`` (sum of 1 - q over those
    triangles and over the others, divided by the number of triangles: the two add up to
    1 - q mean).

    Counted over every vertex with the same rule (angle sum / 60 degrees), so a boundary
    or curve vertex is a defect when its triangles are one fewer or more than its angle
    allows, not because it has fewer than 6.
    """
    t = np.asarray(triangles, dtype=np.int64)
    excess = valence_excess(points, t)  # (n,)
    used = np.bincount(t.ravel(), minlength=len(excess)) > 0
    bad = (excess != 0) & used
    at = bad[t].any(axis=1)  # (m,)
    loss = 1.0 - radius_ratios_host(np.asarray(points, dtype=np.float64), t)
    m = max(len(t), 1)
    return {
        "vertices": int(used.sum()),
        "defects": int(bad.sum()),
        "fraction": float(bad.sum() / max(int(used.sum()), 1)),
        "fewer": int(((excess == -1) & used).sum()),
        "more": int(((excess == 1) & used).sum()),
        "worse": int(((np.abs(excess) >= 2) & used).sum()),
        "triangles_at_defects": float(at.sum() / m),
        "loss_at_defects": float(loss[at].sum() / m),
        "loss_elsewhere": float(loss[~at].sum() / m),
    }
