"""The mesh boundary against the domain curve (issue 20): no vertex outside it, no
boundary vertex with a single triangle but at sharp corners. Host NumPy."""

from __future__ import annotations

import numpy as np

from ._curves import Curve
from ._errors import MeshoptError
from ._features import SHARP
from ._mesh import Mesh

__all__ = ["SHARP_CORNER", "boundary_check"]

#: a domain corner sharper than this (inside, degrees) may hold a vertex with one triangle:
#: the corner the refine rules give one triangle (`_features.SHARP`, `_corners`)
SHARP_CORNER = SHARP


def boundary_check(mesh: Mesh, domain: Curve, *, sharp: float = SHARP_CORNER) -> dict:
    """The mesh boundary against the closed domain curve (issue 20). Host.

    Returns a dict of plain values: ``outside``: how many vertices lie outside the domain
    curve by more than round-off (1e-9 of its extent), ``outside_max`` (m): the farthest,
    ``outside_points``: their (x, z); ``single``: how many boundary vertices belong to one
    triangle only, away from the domain's corners sharper than ``sharp`` degrees inside
    (where one triangle is all a corner has room for), ``single_points``: their (x, z);
    ``single_at_corners``: how many single-triangle vertices sit on those corners.
    A vertex counts as at a corner within 1e-6 of the extent (the pipeline puts one on
    every corner exactly).
    """
    from matplotlib.path import Path

    from ._corners import inside_angles

    if not domain.closed:
        raise MeshoptError(f"boundary_check needs the closed domain curve, got the open curve {domain.name!r}")
    p = mesh.points
    extent = float(np.ptp(domain.points, axis=0).max())
    out = ~Path(domain.loop_points()).contains_points(p)
    dist = np.zeros(len(p))
    if out.any():
        dist[out] = domain.project(p[out]).distance
    far = dist > 1e-9 * extent
    count = np.bincount(np.asarray(mesh.triangles).ravel(), minlength=mesh.n_points)  # (n,) triangles per vertex
    single = mesh.boundary_vertices() & (count == 1)
    corners = domain.points[inside_angles(domain.points) < sharp]  # (c, 2)
    at = np.zeros(int(single.sum()), bool)
    if len(corners) and single.any():
        at = np.min(np.linalg.norm(p[single][:, None] - corners[None], axis=2), axis=1) <= 1e-6 * extent
        single[np.flatnonzero(single)[at]] = False
    return {
        "outside": int(far.sum()),
        "outside_max": float(dist.max()) if len(dist) else 0.0,
        "outside_points": p[far].tolist(),
        "single": int(single.sum()),
        "single_points": p[single].tolist(),
        "single_at_corners": int(at.sum()),
    }
