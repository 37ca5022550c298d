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
from jaxtyping import Array, Float, Int

from . import _energies as energies, _fit as fit, _geometry as geometry, _sizing as sizing
from ._energy import floor_penalty

__all__ = ["scl_grid", "curve_knots", "key_positions", "relaxed_positions", "points_energy", "relax_energy",
           "newton_solve", "hessian_solve", "conjugate_gradient", "vertex_gradient_norm", "vertex_blocks",
           "block_preconditioner", "precondition", "scaled_energy"]



def scl_grid(
    vp: Float[Array, "nz nx"], scaleref: Float[Array, ""], cap: Float[Array, "nz nx"], floor: float
) -> Float[Array, "nz nx"]:
    """scl = scaleref * vp / 1500 (eq. 5-1), the rule ``size_field(model, scaleref=)``
    applies when no hmin, hmax, grade or padding is given, then lowered across narrow gaps
    as the pipeline's ``_gaps.limit_gaps`` does: to ``cap`` (inf where no gap; held fixed,
    computed on the host at the base inputs), never below ``floor`` times the velocity's
    size. Outside the grid ``sample_scl`` takes the nearest value, as ``SizeField.sample``."""
    v = scaleref * vp / 1500.0
    return jnp.maximum(floor * v, jnp.minimum(v, cap))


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
    not have one. A sliding vertex stays on its own curve segment from ``a`` (at s = lo)
    to ``b`` (at s = hi), s clipped to it (the energy is smooth there; one segment, so no
    search of the knots as ``jnp.interp`` would compile); a pinned one sits on ``pin_xy``
    whatever its s. ``frame = (base (n, 2), key_index (h,), key_xy (h, 2), free (f,),
    vscale (f,), slide_index (k,), lo (k,), hi (k,), a (k, 2), b (k, 2), pin (k,), pin_xy (k, 2))``.
    """
    base, key_index, key_xy, free, vscale, slide_index, lo, hi, a, b, pin, pin_xy = frame
    xy, s = y
    points = base.at[key_index].set(key_xy).at[free].set(xy * vscale[:, None])
    u = (jnp.clip(s, lo, hi) - lo) / (hi - lo)  # (k,) the fraction along the segment
    on_curve = a + u[:, None] * (b - a)
    return points.at[slide_index].set(jnp.where(pin[:, None], pin_xy, on_curve))


def relax_energy(y, args) -> Float[Array, ""]:
    """``points_energy`` at the positions of the variables ``y`` (traced); a pinned
    vertex's s (no longer moving it) held at its segment's start by a unit spring, so
    that the Hessian has no flat direction."""
    frame = args[0]
    spring = 0.5 * jnp.sum(jnp.where(frame[10], jnp.square(y[1] - frame[6]), 0.0))
    return points_energy(relaxed_positions(y, frame), args) + spring


def points_energy(points: Float[Array, "n 2"], args) -> Float[Array, ""]:
    """w1 f1 + w2 f2 + w3 f3 + w_floor * floor penalty (eqs. 5-4, 5-6, 5-15, 5-18a), +inf
    where any triangle has q at or below the guard: the energy of the last polish solve.

    ``args = (frame, triangles (m, 3), mask (m,), size, polygons, weights (5,))``, ``size =
    (grid, origin, spacing, scale, size_gradient, floor_q, floor_di)``, ``weights = (w1, w2,
    w3, w_floor, q_guard)``; a module-level function holding no arrays, as
    ``optx.ImplicitAdjoint`` needs (its inputs carry every array).
    """
    _, triangles, mask, size, polygons, weights = args
    grid, origin, spacing, scale, size_gradient, floor_q, floor_di = size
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


def _dot(a, b) -> Float[Array, ""]:
    return sum(jnp.vdot(u, v) for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def conjugate_gradient(matvec, b, rtol: float, max_steps: int, precond=None):
    """Preconditioned CG for a symmetric positive definite ``matvec`` until |r| <= rtol |b|
    (2-norms over the pytree, whatever the preconditioner; lineax's CG tests each
    component against its own |b_i| instead, which a component with b_i = 0, a pinned s,
    ends at the first step). ``precond``: r -> M^-1 r, SPD (``block_preconditioner``);
    None for plain CG. Returns ``(x, steps)``. Traced."""
    precond = precond or (lambda r: r)
    bb = _dot(b, b)
    tol2 = jnp.square(rtol) * bb
    x = jax.tree.map(jnp.zeros_like, b)
    z = precond(b)

    def body(c):
        x, r, p, rz, _, k = c
        ap = matvec(p)
        alpha = rz / _dot(p, ap)
        x = jax.tree.map(lambda u, v: u + alpha * v, x, p)
        r = jax.tree.map(lambda u, v: u - alpha * v, r, ap)
        z = precond(r)
        new = _dot(r, z)
        p = jax.tree.map(lambda u, v: u + (new / rz) * v, z, p)
        return x, r, p, new, _dot(r, r), k + 1

    x, *_, k = jax.lax.while_loop(lambda c: (c[4] > tol2) & (c[5] < max_steps), body, (x, b, z, _dot(b, z), bb, 0))
    return x, k


def vertex_blocks(y, args, colour_xy: Int[Array, " f"], colour_s: Int[Array, " k"], n_colours):
    """Each variable group's diagonal block of the Hessian of ``relax_energy`` at y: ``(f,
    2, 2)`` for the free vertices' xy, ``(k,)`` for the sliding vertices' s (traced).

    2 Hessian-vector products per colour of a vertex colouring in which no two vertices of
    a colour share a triangle (``_preconditioner.vertex_colours`` on the mesh): f1, f2 and
    the floor are sums over triangles, so a product with the unit vectors of one colour's
    vertices returns each one's own block, up to the root means' rank-one coupling and
    f3's polygons spanning several triangles (the clamp of ``block_preconditioner``
    absorbs both)."""
    grad = jax.grad(relax_energy)
    hvp = lambda v: jax.jvp(lambda u: grad(u, args), (y,), (v,))[1]
    xy, s = y

    def body(i, acc):  # one product per pass (each copy in the graph is compiled: ~10 s measured)
        c, d = i // 2, i % 2
        on, on_s = (colour_xy == c)[:, None], (colour_s == c) & (d == 0)
        unit = jnp.where(d == 0, jnp.eye(2, dtype=xy.dtype)[0], jnp.eye(2, dtype=xy.dtype)[1])  # (2,)
        h = hvp((jnp.where(on, unit, 0.0), jnp.where(on_s, 1.0, 0.0)))
        bxy = jnp.where(on[..., None], h[0][:, :, None] * unit[None, None, :], 0.0)  # [:, i, d] = H[(v, i), (v, d)]
        return acc[0] + bxy, acc[1] + jnp.where(on_s, h[1], 0.0)

    return jax.lax.fori_loop(0, 2 * n_colours, body, (jnp.zeros((xy.shape[0], 2, 2), xy.dtype), jnp.zeros_like(s)))


def _clamped_eig(blocks: Float[Array, "f 2 2"], floor: float):
    """Eigen-decomposition of the symmetrised 2x2 blocks (closed form), eigenvalues
    clamped to at least ``floor`` times the median block's mean eigenvalue."""
    a, b, d = blocks[:, 0, 0], 0.5 * (blocks[:, 0, 1] + blocks[:, 1, 0]), blocks[:, 1, 1]
    mean, half = 0.5 * (a + d), jnp.sqrt(jnp.square(0.5 * (a - d)) + jnp.square(b))
    lam = jnp.stack([mean - half, mean + half], axis=1)  # (f, 2) ascending
    theta = 0.5 * jnp.arctan2(2.0 * b, a - d)  # the larger eigenvalue's direction
    c, s = jnp.cos(theta), jnp.sin(theta)
    vec = jnp.stack([jnp.stack([-s, c], axis=1), jnp.stack([c, s], axis=1)], axis=2)  # (f, 2, 2) columns
    return jnp.maximum(lam, _floor_of(mean, floor)), vec


def _floor_of(values, floor: float):
    typical = jnp.median(values) if values.size else jnp.ones(())
    typical = jnp.where(jnp.isfinite(typical) & (typical > 0), typical, 1.0)
    return floor * typical


def block_preconditioner(blocks, floor: float = 0.05):
    """From ``vertex_blocks``: ``pre = (vec (f, 2, 2), lam (f, 2), hs (k,))``, the blocks'
    eigen-decomposition with eigenvalues clamped to ``floor`` times the median's (xy and s
    each against their own: their units differ by the vertex scale; 0.05 is a guard for
    SPD, not tuned: no other value was measured), so that M is SPD
    even where a block is flat, indefinite, or polluted by the couplings
    ``vertex_blocks`` cannot separate. ``precondition(pre, z, e)`` applies M^e. Traced;
    the blocks are held constant (no derivative flows through a preconditioner)."""
    bxy, bs = jax.lax.stop_gradient(blocks)
    lam, vec = _clamped_eig(bxy, floor)
    hs = jnp.maximum(bs, _floor_of(bs, floor))
    ok = jnp.all(jnp.isfinite(lam), axis=1)
    lam = jnp.where(ok[:, None], lam, 1.0)
    vec = jnp.where(ok[:, None, None], vec, jnp.eye(2, dtype=vec.dtype))
    return vec, lam, jnp.where(jnp.isfinite(hs), hs, 1.0)


def precondition(pre, z, e: float):
    """M^e z for the block matrix M of ``block_preconditioner`` (e = -1: the CG
    preconditioner; e = -1/2: the change of variables under which every block is about
    the identity)."""
    vec, lam, hs = pre
    return jnp.einsum("fij,fj,fkj,fk->fi", vec, lam**e, vec, z[0]), z[1] * hs**e


def scaled_energy(z, zargs) -> Float[Array, ""]:
    """``relax_energy`` at y = M^-1/2 z, ``zargs = (args, pre)``: L-BFGS's variables, in
    which the Hessian's diagonal blocks are about the identity (its initial inverse
    Hessian guess), so stiff vertices (next to a curve: f3 is a sum, f1 and f2 means) and
    soft ones move at one pace. Not shifted by the start: optimistix's stopping test is
    relative to |z| (z = 0 at the start would leave only its atol). Module-level
    (optimistix's adjoint)."""
    args, pre = zargs
    return relax_energy(precondition(pre, z, -0.5), args)


def hessian_solve(y, args, b, rtol: float, max_steps: int, precond=None):
    """H^-1 b at y by (preconditioned) CG on Hessian-vector products (forward over
    reverse), transposable (``lax.custom_linear_solve``, H symmetric), so that reverse
    mode runs through it. Traced."""
    grad = jax.grad(relax_energy)
    hvp = lambda v: jax.jvp(lambda u: grad(u, args), (y,), (v,))[1]
    return jax.lax.custom_linear_solve(hvp, b, lambda mv, r: conjugate_gradient(mv, r, rtol, max_steps, precond)[0],
                                       symmetric=True)


_ROUNDING = 1e-14  # relative: a sum of ~1e4 triangle terms in float64 rounds to ~1e-15 of itself


def newton_solve(y, args, max_steps: int, gtol, cg_rtol: float = 1e-10, cg_steps: int = 20_000, precond=None):
    """Damped Newton from ``y`` until max |dE/dy| <= ``gtol`` or ``max_steps`` steps;
    H^-1 g by CG on Hessian-vector products (H is never formed), preconditioned by
    ``precond`` (r -> M^-1 r, held over the steps). Returns ``(y, steps,
    CG iterations, max |dE/dy|)`` (the last at the final y once converged). Traced.

    Each step halves its length (up to 12 times) until the energy falls (up to 1e-14 |E|,
    its rounding, see below); one that never does ends the loop. L-BFGS's line search compares energies, which float64 resolves
    to about 1e-16 of E, so it stops some 1e-8 of an element from the minimum; Newton
    uses the gradient and converges quadratically to its rounding level. The gradient,
    the energy and the Hessian-vector product each appear once in the loop (XLA compiles
    every copy: the compilation is most of a small problem's first call); a converged
    step solves H d = 0, which CG does in no iteration.
    """
    grad = jax.grad(relax_energy)

    def step(carry):
        y, e, k, cg, _, _ = carry
        g = grad(y, args)
        gmax = jnp.max(jnp.abs(jnp.concatenate([g[0].ravel(), g[1]])))
        done = gmax <= gtol
        hvp = lambda v: jax.jvp(lambda u: grad(u, args), (y,), (v,))[1]
        d, n_cg = conjugate_gradient(hvp, jax.tree.map(lambda a: jnp.where(done, 0.0, a), g), cg_rtol, cg_steps, precond)
        d = jax.tree.map(lambda a: jnp.where(jnp.all(jnp.isfinite(a)), a, 0.0), d)
        trial = lambda a: jax.tree.map(lambda u, v: u - a * v, y, d)

        def shorter(c):  # do-while: the first pass tries the full step
            return c[0] + 1, 0.5 * c[1], relax_energy(trial(0.5 * c[1]), args)

        # "falls" up to E's rounding: from a converged L-BFGS (preconditioned, model2 at 3x
        # its scaleref: |dE/dy| 6e-9, 1.5e3 gtol) the Newton step's decrease is below it,
        # and a strict test rejected every step there
        level = e + _ROUNDING * jnp.abs(e)
        n, a, e_new = jax.lax.while_loop(lambda c: (c[0] < 13) & ~(c[2] <= level), shorter, (0, 2.0, jnp.inf))
        ok = e_new <= level
        new = jax.tree.map(lambda u, v: jnp.where(ok, u, v), trial(a), y)
        return new, jnp.where(ok, e_new, e), k + 1, cg + n_cg, ok & ~done, gmax

    def more(carry):
        return carry[4] & (carry[2] < max_steps + 1)

    y, _, k, cg, _, gmax = jax.lax.while_loop(more, step, (y, relax_energy(y, args), 0, 0, jnp.asarray(True), jnp.inf))
    return y, jnp.maximum(k - 1, 0), cg, gmax
