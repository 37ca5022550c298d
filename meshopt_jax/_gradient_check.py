"""How far the thesis's partial gradient of f3 is from the exact one, at a given mesh.

The thesis (5-2-3, eqs. 5-16, 5-17) differentiates f3 only through the polygon nodes
that are mesh vertices and treats the crossing points of the curves with the triangle
edges as constants. ``fit.fit_energy(..., gradient="exact")`` differentiates through
them as well. Both have the same value; this module measures the difference of the two
gradients as an angle and a relative norm (host driver, JAX for the gradients):

    angle_deg     = arccos(<g_t, g_e> / (|g_t| |g_e|))   in degrees,
    relative_norm = |g_t - g_e| / |g_e|.

With ``of="total"`` the gradients are those of w1 f1 + w2 f2 + w3n f3 (eq. 5-18a, w3n by
eqs. 5-19, 5-20 as in ``optimize``), whose f1 and f2 parts agree in both modes; that is
the direction a solver actually follows in stage 2. Both measures are invariant to a
uniform scaling of the coordinates (mesh and curves together) and to a positive factor
on the weights (``of="f3"``). Where the two gradients coincide (no crossing point
depends on a free vertex) both are 0; where the exact gradient vanishes the angle and
relative norm are 0 if the thesis one does too and nan otherwise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import _fit as fit, _sizing as sizing
from ._polygons import curve_polygons
from ._walker import NODE_CROSSING
from ._energy import energy_and_gradient
from ._errors import MeshoptError
from ._options import DEFAULT_WEIGHTS
from ._mesh import Mesh

__all__ = ["gradient_error", "gradient_errors_along", "f3_gradients"]


@functools.lru_cache(maxsize=4)
def _f3_grads():
    def both(points, polygons):
        ge = jax.grad(lambda p: fit.fit_energy(p, polygons, gradient="exact"))(points)
        gt = jax.grad(lambda p: fit.fit_energy(p, polygons, gradient="thesis"))(points)
        return fit.fit_energy(points, polygons), ge, gt

    return jax.jit(both)


def clear_caches() -> None:
    """Forget the compiled gradient pair."""
    _f3_grads.cache_clear()


def _points_triangles(mesh):
    if isinstance(mesh, Mesh) or (hasattr(mesh, "points") and hasattr(mesh, "triangles")):
        return np.asarray(mesh.points, dtype=np.float64), np.asarray(mesh.triangles)
    points, triangles = mesh
    return np.asarray(points, dtype=np.float64), np.asarray(triangles)


def _length_scale(points, triangles, size) -> float:
    """The length the coordinates are divided by: the optimiser's (a power of two near the
    median scl at the vertices), or the RMS edge length without a size field."""
    if size is not None:
        from ._problem import solver_scale

        return solver_scale(size, points)
    c = points[triangles]
    e = c[:, [1, 2, 0]] - c
    return float(np.sqrt(np.mean(np.sum(e * e, axis=-1))))


def f3_gradients(mesh, curves, *, scale: float | None = None, polygons=None):
    """(f3, g_exact, g_thesis) of f3 in coordinates divided by ``scale`` (host arrays).

    ``mesh`` is a Mesh or ``(points, triangles)``; ``scale`` defaults to the RMS edge
    length. The gradients are per vertex, shape ``(n, 2)``.
    """
    points, triangles = _points_triangles(mesh)
    if scale is None:
        scale = _length_scale(points, triangles, None)
    if polygons is None:
        polygons = curve_polygons((points, triangles), curves)
    f3, ge, gt = _f3_grads()(jnp.asarray(points / scale), polygons.scaled(1.0 / scale))
    return float(f3), np.asarray(ge), np.asarray(gt)


def _compare(ge: np.ndarray, gt: np.ndarray) -> tuple[float, float]:
    ne, nt = float(np.linalg.norm(ge)), float(np.linalg.norm(gt))
    nd = float(np.linalg.norm(gt - ge))
    if nd == 0.0:
        return 0.0, 0.0
    if ne == 0.0:
        return math.nan, math.nan
    if nt == 0.0:
        return math.nan, 1.0
    cos = float(np.dot(ge.ravel(), gt.ravel())) / (ne * nt)
    return math.degrees(math.acos(min(1.0, max(-1.0, cos)))), nd / ne


def gradient_error(
    mesh,
    curves: Sequence,
    size: sizing.SizeField | None = None,
    weights: Sequence[float] = DEFAULT_WEIGHTS,
    *,
    of: str = "f3",
    fixed: np.ndarray | None = None,
    w3_offset: int = 0,
) -> dict:
    """Angle (degrees) and relative norm of the thesis gradient against the exact one.

    Args:
        mesh: a Mesh or ``(points, triangles)`` (metres).
        curves: the curves (Curve objects or ``(k, 2)`` arrays), as for ``curve_polygons``.
        size: the target scl field; needed for ``of="total"``, and then also sets the
            length scale as ``optimize`` does.
        weights: (w1, w2, w3); only used with ``of="total"`` (w3 normalised, eqs. 5-19, 5-20).
        of: "f3" (the fit energy's gradient alone) or "total" (w1 g1 + w2 g2 + w3n g3).
        fixed: optional ``(n,)`` bool mask of vertices whose gradient rows are dropped
            (the optimiser's fixed vertices).

    Returns a dict: ``angle_deg``, ``relative_norm``, ``norm_exact``, ``norm_thesis`` (in
    the scaled coordinates), ``f3`` (scaled), ``n_crossings`` (crossing nodes of the
    polygons), ``n_moving_vertices`` (vertices where the two gradients differ).
    """
    if of not in ("f3", "total"):
        raise MeshoptError(f"of must be 'f3' or 'total', got {of!r}")
    if of == "total" and size is None:
        raise MeshoptError("of='total' needs size=SizeField(...) for f1")
    points, triangles = _points_triangles(mesh)
    scale = _length_scale(points, triangles, size)
    polygons = curve_polygons((points, triangles), curves)
    f3, ge, gt = f3_gradients((points, triangles), curves, scale=scale, polygons=polygons)
    diff_rows = np.any(ge != gt, axis=1)
    if of == "total":
        w1, w2, w3 = (float(w) for w in weights)
        w3n = fit.normalised_weight(w3, f3, w3_offset)
        # The f1 + f2 part of the optimiser's own energy (no floor, no guard).
        _, g12 = energy_and_gradient(points, triangles, size, scale=scale, weights=(w1, w2, 0.0))
        g12 = np.asarray(g12)
        ge = g12 + w3n * ge
        gt = g12 + w3n * gt
    if fixed is not None:
        keep = ~np.asarray(fixed, bool)
        ge, gt, diff_rows = ge[keep], gt[keep], diff_rows[keep]
    angle, rel = _compare(ge, gt)
    return {
        "angle_deg": angle,
        "relative_norm": rel,
        "norm_exact": float(np.linalg.norm(ge)),
        "norm_thesis": float(np.linalg.norm(gt)),
        "f3": f3,
        "n_crossings": polygons.n_crossings,
        "n_moving_vertices": int(np.count_nonzero(diff_rows)),
    }


def gradient_errors_along(records: Sequence, curves: Sequence, size: sizing.SizeField | None = None,
                          weights: Sequence[float] = DEFAULT_WEIGHTS, *, of: str = "f3",
                          stages: Sequence[str] = ("stage1", "stage2")) -> list[dict]:
    """`gradient_error` at every mesh stored in ``keep_meshes=True`` records (host).

    One dict per ``SolveRecord`` of the chosen stages, with the record's ``stage``,
    ``round`` and cumulative function ``evaluations`` added (counted over all records, as
    ``plot_history`` lays them out). Records without stored meshes are skipped.
    """
    out = []
    evals = 0
    for rec in records:
        evals += rec.evaluations
        if rec.stage not in stages or rec.points is None:
            continue
        err = gradient_error((rec.points, rec.triangles), curves, size, weights, of=of)
        err.update(stage=rec.stage, round=rec.round, evaluations=evals)
        out.append(err)
    return out
