"""The traced half of ``relax`` (issue 19): the last polish solve's energy as a pure JAX
function of the velocity grid, the curves' points, scaleref and the weights.

Why not ``_energy.energy_parts``: its per-triangle sums (``_triangle_sums``) and the fused
(di, q) kernel (``_geometry.di_q_from_corners``) carry hand-written VJPs, which JAX cannot
differentiate in forward mode, and ``triangle_sums`` gives its ``params`` (the size grid,
the scale) a zero cotangent. The implicit function theorem needs Hessian-vector products
(forward over reverse) and the mixed derivative d2E / dp d(theta), so the same energy is
written here again with plain whole-array expressions (the same formulas, the same
floor and guard); everything here is traced, nothing touches the host.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import lineax as lx
from jaxtyping import Array, Float, Int

from . import _energies as energies, _fit as fit, _geometry as geometry, _sizing as sizing
from ._energy import floor_penalty

__all__ = ["scl_grid", "curve_knots", "key_positions", "relaxed_positions", "relax_energy", "newton_polish",
           "vertex_gradient_norm", "HESSIAN_TAGS"]

#: The Hessian at a minimum, for lineax: symmetric positive (semi)definite, so CG applies.
HESSIAN_TAGS = frozenset({lx.symmetric_tag, lx.positive_semidefinite_tag})


def scl_grid(vp: Float[Array, "nz nx"], scaleref: Float[Array, ""]) -> Float[Array, "nz nx"]:
    """scl = scaleref * vp / 1500 (eq. 5-1), the rule ``size_field(model, scaleref=)``
    applies when no hmin, hmax, grade or padding is given (what ``mesh_model`` and
    ``optimize`` use with ``scaleref=``); outside the grid ``sample_scl`` takes the nearest
    value, as ``SizeField.sample`` does."""
    return scaleref * vp / 1500.0


def _loop(points: Float[Array, "k 2"], closed: bool) -> Float[Array, "l 2"]:
    return jnp.concatenate([points, points[:1]]) if closed else points


def curve_knots(
    curve_points: tuple[Float[Array, "k 2"], ...], closed: tuple[bool, ...], scale: float
) -> tuple[Float[Array, " K"], Float[Array, "K 2"], Float[Array, " c"], Float[Array, " c"]]:
    """The sliding parametrisation of ``_conform.slide_parameters`` in JAX, in solver units.

    Each curve's polyline (closed ones repeat their first point) laid end to end on one
    arc-length axis, with the same gap between curves (1.01 L + 1). Returns ``(knots (K,),
    knot_xy (K, 2), offset (c,), length (c,))``; derivatives reach the curve points through
    the segment lengths, so moving a point moves every knot after it.
    """
    knots, knot_xy, offsets, lengths = [], [], [], []
    offset = jnp.zeros(())
    for pts, cl in zip(curve_points, closed):
        loop = _loop(pts / scale, cl)
        seg = jnp.sqrt(jnp.sum(jnp.square(jnp.diff(loop, axis=0)), axis=1))  # no zero segment: Curve refuses repeats
        arc = jnp.concatenate([jnp.zeros(1), jnp.cumsum(seg)])
        knots.append(offset + arc)
        knot_xy.append(loop)
        offsets.append(offset)
        lengths.append(arc[-1])
        offset = offset + arc[-1] * 1.01 + 1.0
    return jnp.concatenate(knots), jnp.concatenate(knot_xy), jnp.stack(offsets), jnp.stack(lengths)


def key_positions(
    all_points: Float[Array, "P 2"], point: Int[Array, " h"], junction: Int[Array, "h 4"], base: Float[Array, "h 2"]
) -> Float[Array, "h 2"]:
    """The fixed vertices on key points, following the curves (solver units in, out).

    ``point[k] >= 0``: the vertex sits on that curve point (a corner, an open curve's
    end); else ``junction[k] = (a, b, c, d)`` >= 0: on the crossing of segments a-b and c-d
    of two curves (solved as in eq. 5-11); else it stays at ``base[k]``.
    """
    p = all_points[jnp.maximum(point, 0)]
    a, b, c, d = (all_points[jnp.maximum(junction[:, i], 0)] for i in range(4))
    r, s = b - a, d - c
    den = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    ok = junction[:, 0] >= 0
    t = ((c - a)[:, 0] * s[:, 1] - (c - a)[:, 1] * s[:, 0]) / jnp.where(ok, den, 1.0)
    x = jnp.where(ok[:, None], a + t[:, None] * r, base)
    return jnp.where((point >= 0)[:, None], p, x)


def relaxed_positions(y, frame) -> Float[Array, "n 2"]:
    """Vertex positions ``(n, 2)`` (solver units) from the variables ``y = (xy (f, 2), s (k,))``.

    Like ``_energy.positions`` (eq. 5-3's mask on the fixed vertices, arc-length sliding),
    but only the free vertices are variables: a fixed vertex's coordinates would be a flat
    direction of the energy, and the Hessian the implicit function theorem inverts must
    not have one. ``frame = (base (n, 2), key_index (h,), key_xy (h, 2), free (f,),
    vscale (f,), slide_index (k,), lo (k,), hi (k,), knots (K,), knot_xy (K, 2))``.
    """
    base, key_index, key_xy, free, vscale, slide_index, lo, hi, knots, knot_xy = frame
    xy, s = y
    points = base.at[key_index].set(key_xy).at[free].set(xy * vscale[:, None])
    s = jnp.clip(s, lo, hi)
    on_curve = jnp.stack([jnp.interp(s, knots, knot_xy[:, 0]), jnp.interp(s, knots, knot_xy[:, 1])], axis=1)
    return points.at[slide_index].set(on_curve)


def relax_energy(y, args) -> Float[Array, ""]:
    """w1 f1 + w2 f2 + w3 f3 + w_floor * floor penalty (eqs. 5-4, 5-6, 5-15, 5-18a), +inf
    where any triangle has q at or below the guard: the energy of the last polish solve.

    ``args = (frame, triangles (m, 3), mask (m,), size, polygons, weights (5,))``, ``size =
    (grid, origin, spacing, scale, size_gradient, floor_q, floor_di)``, ``weights = (w1, w2,
    w3, w_floor, q_guard)``; a module-level function holding no arrays, as
    ``optx.ImplicitAdjoint`` needs (its inputs carry every array).
    """
    frame, triangles, mask, size, polygons, weights = args
    grid, origin, spacing, scale, size_gradient, floor_q, floor_di = size
    points = relaxed_positions(y, frame)
    c = geometry.corners(points, triangles)
    di, q = geometry.inscribed_diameter(c), geometry.radius_ratio(c)
    scl = sizing.sample_scl(grid, origin, spacing, geometry.centroids(c) * scale, size_gradient) / scale
    r = di / scl  # eq. 5-5
    count = jnp.sum(mask)
    f1 = energies.root_mean(jnp.sum(mask * jnp.square(r - 1.0)), count)  # eq. 5-4
    f2 = energies.root_mean(jnp.sum(mask * jnp.square(1.0 - q)), count)  # eq. 5-6
    f3 = fit.fit_energy(points, polygons)  # eq. 5-15, the chord areas after snapping
    pen = floor_penalty(q, r, mask, floor_q, floor_di)
    total = weights[0] * f1 + weights[1] * f2 + weights[2] * f3 + weights[3] * pen
    return jnp.where(jnp.any(q <= weights[4]), jnp.inf, total)


def vertex_gradient_norm(y, args) -> Float[Array, ""]:
    """The largest |dE/dy| at y (traced): how far the solve is from stationary."""
    g = jax.grad(relax_energy)(y, args)
    return jnp.max(jnp.abs(jnp.concatenate([g[0].ravel(), g[1]])))


def newton_polish(y, args, steps: int, cg_rtol: float = 1e-12):
    """``steps`` Newton steps y <- y - H^-1 g, H^-1 g by CG on Hessian-vector products
    (forward over reverse; H is never formed). Traced.

    L-BFGS's line search compares energies, which float64 resolves to about 1e-16 of E,
    so it stops some 1e-8 of an element from the minimum; finite differences of relax
    would see that as noise. Newton's step uses only the gradient and, from there,
    converges quadratically to the rounding level of the gradient.
    """
    grad = jax.grad(relax_energy)

    def step(_, y):
        g = grad(y, args)
        hvp = lambda v: jax.jvp(lambda u: grad(u, args), (y,), (v,))[1]
        op = lx.FunctionLinearOperator(hvp, jax.eval_shape(lambda: y), tags=HESSIAN_TAGS)
        n = sum(leaf.size for leaf in jax.tree.leaves(y))
        d = lx.linear_solve(op, g, lx.CG(rtol=cg_rtol, atol=0.0, max_steps=4 * n), throw=False).value
        new = jax.tree.map(lambda a, b: a - b, y, d)
        # Keep the step only where it lowers |g| (it always should near a minimum).
        better = vertex_gradient_norm(new, args) < vertex_gradient_norm(y, args)
        return jax.tree.map(lambda a, b: jnp.where(better, a, b), new, y)

    return jax.lax.fori_loop(0, steps, step, y)
