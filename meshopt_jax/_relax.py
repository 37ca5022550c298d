"""A differentiable mesh (issue 19): the pipeline's last solve as a JAX function of its data.

``relax(result, model, curves, scaleref=...)`` re-solves the last polish solve (thesis
eq. 5-18a with the chord f3 and the floor penalty, snapped vertices sliding along their
curves, key points and box corners fixed, the size field under the pipeline's gap limit)
on the topology of a ``MeshResult`` and returns the minimiser p*(theta) as a JAX array.
theta is the velocity grid (through scl, eq. 5-1), the curves' points (through f3, eq.
5-15, the sliding segments and the key points), scaleref and the weights. The
derivative is dp*/dtheta = -H^-1 d2E/dp dtheta by the implicit function theorem (a
``jax.custom_jvp``; reverse mode transposes it), the linear solve by conjugate
gradients on Hessian-vector products, never a dense Hessian.

Host half here and in ``_relax_slide`` (which vertex slides on which curve segment, which
are fixed, the crossing polygons' discrete structure); the traced half in ``_relax_jax``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Bool, Float, Int

from . import _regions as regions, _relax_slide as slide
from ._curves import Curve
from ._errors import MeshoptError
from ._gaps import limit_gaps
from ._options import Options
from ._polygons import Polygons, curve_polygons
from ._relax_jax import block_preconditioner, curve_knots, hessian_solve, key_positions, newton_solve
from ._relax_jax import points_energy, precondition, relax_energy, relaxed_positions, scaled_energy, scl_grid, vertex_blocks
from ._preconditioner import vertex_colours
from ._sizing import size_field

__all__ = ["RelaxTopology", "relax_topology", "relax"]


@dataclasses.dataclass(frozen=True, eq=False)
class RelaxTopology:
    """What ``relax`` holds fixed, from a ``MeshResult`` and the curves it was made with (host).

    Attributes:
        points: ``(n, 2)`` the untrimmed mesh's vertices (metres) at the minimiser of the
            base inputs (``relax``'s warm start; fixed vertices as in the result).
        triangles, mask: ``(m, 3)`` its triangles; ``(m,)`` 1.0 inside the domain (the
            triangles f1, f2 and the floor count), 0.0 for the padding.
        trimmed: ``(n_trimmed,)`` the untrimmed index of each vertex of ``result.mesh``.
        free, vscale: ``(f,)`` the vertices free in the plane; their preconditioner (local
            edge length over the scale: the minimiser does not depend on it).
        slide_index, slide_curve, slide_segment, slide_t, slide_pin: ``(k,)`` the vertices
            sliding on a curve, its index, the knot segment each stays on (global knot
            index of its start, ``curve_knots``), the fraction along it at the minimiser,
            and whether it is pinned on a knot (the segment's start if t = 0, else its end).
        key_index, key_point, key_junction: ``(h,)`` the fixed vertices on key points,
            the curve point each follows (global index into the curves' points end to
            end, or -1); ``(h, 4)`` else the two segments it is the crossing of.
        polygons, node_a, node_b: the f3 polygons at the result (metres) and, per node,
            the global curve point its ``a`` / ``b`` coordinate is (-1: none).
        weights, q_guard: the last polish solve's (w1, w2, w3) and q guard.
        size_cap, gap_floor: ``(nz, nx)`` the pipeline's gap limit on the size (metres,
            inf where none; ``scl_grid``), held fixed; its floor (fraction of vp's size).
        closed, sizes: per curve, closed or not and its number of points.
        rounds: the active-set rounds ``relax_topology`` took; ``steps``: per round, its
            (L-BFGS steps, Newton steps, CG iterations).
        colours: ``(n,)`` a vertex colouring, no two vertices of a triangle alike (the
            Hessian blocks of the preconditioner, ``_relax_jax.vertex_blocks``).
        precondition: ``relax``'s CG (Newton's and the derivative's) preconditioned by each
            variable's exact diagonal Hessian block; False: plain CG (the same result to
            the solve's tolerance), as ``relax_topology(precondition=)`` was asked.
    """

    points: Float[np.ndarray, "n 2"]
    triangles: Int[np.ndarray, "m 3"]
    mask: Float[np.ndarray, " m"]
    trimmed: Int[np.ndarray, " t"]
    scale: float
    free: Int[np.ndarray, " f"]
    vscale: Float[np.ndarray, " f"]
    slide_index: Int[np.ndarray, " k"]
    slide_curve: Int[np.ndarray, " k"]
    slide_segment: Int[np.ndarray, " k"]
    slide_t: Float[np.ndarray, " k"]
    slide_pin: Bool[np.ndarray, " k"]
    key_index: Int[np.ndarray, " h"]
    key_point: Int[np.ndarray, " h"]
    key_junction: Int[np.ndarray, "h 4"]
    polygons: Polygons
    node_a: Int[np.ndarray, " s"]
    node_b: Int[np.ndarray, " s"]
    weights: tuple[float, float, float]
    q_guard: float
    size_cap: Float[np.ndarray, "nz nx"]
    gap_floor: float
    closed: tuple[bool, ...]
    sizes: tuple[int, ...]
    rounds: int = 0
    steps: tuple = ()
    colours: Int[np.ndarray, " n"] | None = None
    precondition: bool = True


def _last_polish(result) -> object:
    """The record of the solve that made the result's mesh: the last polish solve kept."""
    kept = [r for r in result.records if r.stage == "snap" and not r.reverted]
    if not kept:
        raise MeshoptError("relax needs a result whose last solve slid the snapped vertices (PolishOptions(snap=True), curves given)")
    return kept[-1]


def _free_and_scale(mesh, mask, fixed, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The free vertices (not fixed, in a counted triangle: one only in padding has no pull
    but the guard, so the pipeline never moves it) and their mean edge length / scale."""
    tri = mesh.triangles
    counted = np.zeros(mesh.n_points, bool)
    counted[tri[mask > 0].ravel()] = True
    free = np.flatnonzero(counted & ~fixed)
    e = mesh.edges()
    length = np.linalg.norm(mesh.points[e[:, 0]] - mesh.points[e[:, 1]], axis=1)
    total = np.bincount(e.ravel(), np.r_[length, length], minlength=mesh.n_points)
    count = np.bincount(e.ravel(), minlength=mesh.n_points)
    return free, total[free] / np.maximum(count[free], 1) / scale


def relax_topology(result, model, curves: Sequence[Curve], *, scaleref, options: Options = Options(),
                   max_rounds: int = 12, precondition: bool = True) -> RelaxTopology:
    """The discrete structure ``relax`` keeps, from a ``MeshResult`` of ``mesh_model`` /
    ``optimize`` and the inputs it was made with (host driver). Build it once at the
    unperturbed inputs and pass it to every ``relax`` call that should share it (finite
    differences, a transformed call whose curves are traced).

    Each sliding vertex stays on one segment of its curve polyline (the energy has a kink
    at every curve point): rounds of (solve, ``_relax_slide.advance_segments``) move a
    vertex pressing on its segment's end on to the next segment, or pin it on that curve
    point (a kink minimum, where its position is not differentiable in s: it then follows
    the point), until no vertex moves; the last round's minimiser is the warm start.
    Each round's L-BFGS runs in the variables of the block-Jacobi change of variables at
    its start, and Newton's CG is preconditioned by the same blocks (``precondition=False``:
    neither, for comparison; ``relax`` on this topology follows the same choice).
    """
    curves = list(curves)
    topo = dataclasses.replace(_structure(result, curves, model, scaleref, options), precondition=bool(precondition))
    st = dataclasses.replace(_static(topo, model, options, 1e-9, 20_000), precondition=topo.precondition)
    cps = tuple(jnp.asarray(c.points) for c in curves)
    knots, knot_xy, _, _ = (np.asarray(a) for a in curve_knots(cps, topo.closed, topo.scale))
    start, _ = slide.knot_layout(curves)
    counts = np.asarray(topo.sizes) + np.asarray(topo.closed)
    for rnd in range(1, max_rounds + 1):
        y, points, grad_p, counts_r = _base_solve(_arrays(topo), model.vp, cps, jnp.asarray(scaleref, jnp.float64),
                                        jnp.asarray(topo.weights), st)
        seg = topo.slide_segment
        t_raw = (np.asarray(y[1]) - knots[seg]) / (knots[seg + 1] - knots[seg])
        seg, t, stuck, moved = slide.advance_segments(np.where(topo.slide_pin, 0.5, t_raw), seg, topo.slide_curve,
                                                      np.asarray(grad_p), knot_xy, start, counts, topo.closed)
        pin = topo.slide_pin | (stuck >= 0)
        t = np.where(topo.slide_pin, topo.slide_t, np.where(stuck >= 0, (stuck > seg).astype(float), t))
        topo = dataclasses.replace(topo, points=np.asarray(points) * topo.scale, slide_segment=seg, slide_t=t,
                                   slide_pin=pin, rounds=rnd, steps=(*topo.steps, tuple(int(c) for c in counts_r)))
        if moved == 0 and not (stuck >= 0).any():
            break
    return topo


def _structure(result, curves: list[Curve], model, scaleref, options: Options) -> RelaxTopology:
    """The topology at the result, before any vertex changes segment (host)."""
    domain = next((c for c in curves if c.closed), None)
    if domain is None:
        raise MeshoptError("no closed domain curve among the curves")
    record = _last_polish(result)
    mesh = result.untrimmed
    tol = 1e-9 * float(np.ptp(mesh.points, axis=0).max())
    last = getattr(result, "last_solve", None)
    if last is not None and len(last.fixed) == mesh.n_points:  # the pipeline's own assignment
        index, which, at_key = np.asarray(last.slide_index), np.asarray(last.slide_curve), np.asarray(last.at_key)
        arc = np.zeros(len(index))
        for k in np.unique(which):
            arc[which == k] = curves[k].project(mesh.points[index[which == k]]).arc
        mask, fixed = np.asarray(last.inside, np.float64), np.array(last.fixed)
    else:  # found again from the chains
        index, which, arc, at_key = slide.sliding(mesh, curves, tol)
        mask = regions.inside_domain(mesh, domain).astype(np.float64)
        fixed = _box_corners(mesh.points) | at_key
    fixed[index] = True  # sliding: their own variable
    free, vscale = _free_and_scale(mesh, mask, fixed, result.scale)
    key_index = np.flatnonzero(at_key)
    key_point, key_junction = slide.key_sources(mesh.points, key_index, curves, tol)
    polys = curve_polygons(mesh, curves)
    node_a, node_b = slide.node_points(polys, curves)
    _, _, vertex_map = regions.trim(mesh, domain)
    trimmed = np.argsort(np.where(vertex_map >= 0, vertex_map, np.iinfo(np.int64).max))[: int((vertex_map >= 0).sum())]
    closed, sizes = tuple(c.closed for c in curves), tuple(len(c.points) for c in curves)
    knots, _, offset, _ = (np.asarray(a) for a in curve_knots(tuple(jnp.asarray(c.points) for c in curves), closed,
                                                               float(result.scale)))
    start, _ = slide.knot_layout(curves)
    seg, t = slide.segment_of(offset[which] + arc / result.scale, which, knots, start, np.add(sizes, closed))
    cap, floor = _gap_cap(model, curves, scaleref, options)
    if last is not None and last.size_cap is not None and last.size_cap.shape == cap.shape:
        cap = np.asarray(last.size_cap)  # the pipeline's own lowered size
    return RelaxTopology(
        points=mesh.points, triangles=np.asarray(mesh.triangles), mask=mask, trimmed=trimmed, scale=float(result.scale),
        free=free, vscale=vscale, slide_index=index, slide_curve=which, slide_segment=seg, slide_t=t,
        slide_pin=np.zeros(len(index), bool), key_index=key_index, key_point=key_point, key_junction=key_junction,
        polygons=polys, node_a=node_a, node_b=node_b, weights=tuple(record.weights),
        q_guard=float(record.q_guard), size_cap=cap, gap_floor=floor, closed=closed, sizes=sizes,
        colours=vertex_colours(mesh.triangles, mesh.n_points),
    )


def _gap_cap(model, curves: list[Curve], scaleref, options: Options) -> tuple[np.ndarray, float]:
    """The pipeline's size lowering across narrow gaps (``mesh_model``'s ``limit_gaps`` on
    eq. 5-1's field) as a cap on scl, inf where it lowers nothing (host): for a result
    without ``last_solve`` (which carries the lowering the solve used, curve features too)."""
    c = options.curves
    size = size_field(model, scaleref=float(scaleref))
    lowered = limit_gaps(size, curves, across=c.across, grade=c.gap_grade, floor=c.gap_floor)
    low = np.asarray(lowered.values) < np.asarray(size.values)
    return np.where(low, np.asarray(lowered.values), np.inf), float(c.gap_floor)


def _box_corners(points: Float[np.ndarray, "n 2"]) -> Bool[np.ndarray, " n"]:
    """The vertices at the corners of the points' bounding box, fixed in every solve
    (a copy of ``_problem``'s rule: that module is the pipeline's, and private)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    tol = 2e-9 * np.max(hi - lo)
    mask = np.zeros(len(points), bool)
    for corner in ([lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]):
        d = np.abs(points - np.asarray(corner)).sum(axis=1)
        mask[int(np.argmin(d))] |= bool(d.min() <= tol)
    return mask


# ----------------------------------------------------------------------------- traced


@dataclasses.dataclass(frozen=True)
class _Static:
    """The compile-time choices of one relax (hashable: they key the compiled solve)."""

    closed: tuple[bool, ...]
    scale: float
    origin: tuple[float, float]
    spacing: tuple[float, float]
    floor: tuple[float, float, float]  # (weight, q, di / scl)
    gap_floor: float
    tol: float  # Newton stops at max |dE/dy| <= tol / (counted triangles)
    max_steps: int  # relax_topology's L-BFGS budget
    history: int
    newton: int = 30
    cg_rtol: float = 1e-10
    cg_steps: int = 20_000
    precondition: bool = True  # the block-Jacobi preconditioner (``_preconditioned``); False: plain CG, L-BFGS on y


def _arrays(topo: RelaxTopology) -> dict:
    """The topology's arrays, the jitted solve's non-differentiable inputs."""
    names = ("points", "triangles", "mask", "free", "vscale", "slide_index", "slide_curve", "slide_segment", "slide_t",
             "slide_pin", "key_index", "key_point", "key_junction", "node_a", "node_b", "trimmed", "size_cap")
    out = {k: jnp.asarray(getattr(topo, k)) for k in names}
    out["polygons"] = jax.tree.map(jnp.asarray, topo.polygons)
    out["q_guard"] = jnp.asarray(topo.q_guard)
    colours = topo.colours if topo.colours is not None else vertex_colours(topo.triangles, len(topo.points))
    out["colour_xy"], out["colour_s"] = jnp.asarray(colours[topo.free]), jnp.asarray(colours[topo.slide_index])
    out["n_colours"] = jnp.asarray(int(colours.max(initial=-1)) + 1)
    return out


def _frame_and_polygons(t: dict, curve_points, st: _Static):
    """Everything that depends on the curves' points, in solver units (traced)."""
    scale = st.scale
    all_points = jnp.concatenate(curve_points) / scale  # (P, 2)
    knots, knot_xy, _, _ = curve_knots(curve_points, st.closed, scale)
    base = t["points"] / scale
    key_xy = key_positions(all_points, t["key_point"], t["key_junction"], base[t["key_index"]])
    seg = t["slide_segment"]
    lo, hi = knots[seg], knots[seg + 1]
    pin_xy = knot_xy[seg + (t["slide_t"] > 0.5).astype(seg.dtype)]
    frame = (base, t["key_index"], key_xy, t["free"], t["vscale"], t["slide_index"], lo, hi, knot_xy[seg],
             knot_xy[seg + 1], t["slide_pin"], pin_xy)
    # warm start at the minimiser's place on its segment; a pinned s at the spring's rest
    s0 = jax.lax.stop_gradient(jnp.where(t["slide_pin"], lo, lo + t["slide_t"] * (hi - lo)))
    y0 = (base[t["free"]] / t["vscale"][:, None], s0)
    p = t["polygons"]
    fixed = lambda idx, old: jnp.where((idx >= 0)[:, None], all_points[jnp.maximum(idx, 0)], old / scale)
    polygons = dataclasses.replace(p, a=fixed(t["node_a"], p.a), b=fixed(t["node_b"], p.b))
    return frame, polygons, y0


def _problem(t: dict, vp, curve_points, scaleref, weights, st: _Static):
    """The solve's start and energy arguments (traced)."""
    frame, polygons, y0 = _frame_and_polygons(t, curve_points, st)
    grid = scl_grid(vp, scaleref, t["size_cap"], st.gap_floor)
    size = (grid, jnp.asarray(st.origin), jnp.asarray(st.spacing), st.scale, "exact", *st.floor[1:])
    w = jnp.stack([weights[0], weights[1], weights[2], jnp.asarray(st.floor[0], weights.dtype), t["q_guard"]])
    return y0, (frame, t["triangles"], t["mask"], size, polygons, w)


def _preconditioned(y, args, t: dict, st: _Static):
    """The block-Jacobi preconditioner at y (``vertex_blocks``, ``block_preconditioner``),
    or None (``st.precondition`` off). Traced."""
    if not st.precondition:
        return None
    return block_preconditioner(vertex_blocks(y, args, t["colour_xy"], t["colour_s"], t["n_colours"]))


def _inverse(pre):
    return None if pre is None else (lambda r: precondition(pre, r, -1.0))


def _newton(y, args, t: dict, st: _Static, pre=None):
    gtol = st.tol / jnp.sum(t["mask"])  # |dE/dy| of one vertex goes as 1 / m (f1, f2 are means)
    return newton_solve(y, args, st.newton, gtol, st.cg_rtol, st.cg_steps, _inverse(pre))


@functools.partial(jax.jit, static_argnames=("st",))
def _base_solve(t: dict, vp, curve_points, scaleref, weights, st: _Static):
    """One round of ``relax_topology``: L-BFGS from the topology's points, then Newton
    steps; ``(y, positions (n, 2) solver units, dE/dp (k, 2) at the sliding vertices,
    (L-BFGS steps, Newton steps, CG iterations))``."""
    y0, args = _problem(t, vp, curve_points, scaleref, weights, st)
    solver = optx.LBFGS(rtol=1e-10, atol=1e-10, history_length=st.history)
    pre = _preconditioned(y0, args, t, st)  # at the start: held for L-BFGS and Newton
    if pre is None:
        sol = optx.minimise(relax_energy, solver, y0, args, max_steps=st.max_steps, throw=False)
        y_lbfgs = sol.value
    else:  # in z = M^1/2 y: the blocks about the identity
        sol = optx.minimise(scaled_energy, solver, precondition(pre, y0, 0.5), (args, pre), max_steps=st.max_steps,
                            throw=False)
        y_lbfgs = precondition(pre, sol.value, -0.5)
    y, k, cg, _ = _newton(y_lbfgs, args, t, st, pre)
    points = relaxed_positions(y, args[0])
    return y, points, jax.grad(points_energy)(points, args)[t["slide_index"]], (sol.stats["num_steps"], k, cg)


@functools.lru_cache(maxsize=16)
def _implicit(st: _Static):
    """``root(y, pre, inputs) = y`` with the implicit function theorem's derivative
    (traced): y is the minimiser of ``relax_energy`` at ``inputs = (t, vp, curve_points,
    scaleref, weights)``, so dy = -H^-1 (d2E / dy dinputs) dinputs, H^-1 by CG
    (``hessian_solve``, transposable: reverse mode solves with H once more) preconditioned
    by ``pre`` (the forward solve's: one less copy of the block products to compile). Any
    tangent of y or pre is ignored (they come from a search that is not differentiated)."""

    @jax.custom_jvp
    def root(y, pre, inputs):
        return y

    @root.defjvp
    def root_jvp(primals, tangents):
        y, pre, inputs = primals
        _, rhs = jax.jvp(lambda inp: jax.grad(relax_energy)(y, _problem(*inp, st)[1]), (inputs,), (tangents[2],))
        args = _problem(*inputs, st)[1]
        return y, hessian_solve(y, args, jax.tree.map(jnp.negative, rhs), st.cg_rtol, st.cg_steps, _inverse(pre))

    return root


@functools.partial(jax.jit, static_argnames=("st",))
def _relax_traced(t: dict, vp, curve_points, scaleref, weights, st: _Static):
    """The minimiser near the topology's and its implicit derivative; positions in metres (traced)."""
    y0, args = _problem(t, vp, curve_points, scaleref, weights, st)
    frozen = jax.tree.map(lambda a: jax.lax.stop_gradient(a) if isinstance(a, jax.Array) else a, args)
    # Newton from the topology's minimiser (the base inputs' one: near it for nearby
    # inputs), not differentiated; then dy*/dtheta = -H^-1 d2E/dy dtheta (``_implicit``):
    # H at a minimum is symmetric positive definite (the fixed vertices are no
    # variables), and only Hessian-vector products are formed, never H.
    pre = _preconditioned(y0, frozen, t, st)  # at the start, held for Newton and the derivative
    y1, steps, cg, stationary = jax.lax.stop_gradient(_newton(y0, frozen, t, st, pre))
    root = _implicit(st)(y1, pre, (t, vp, curve_points, scaleref, weights))
    points = relaxed_positions(root, args[0]) * st.scale
    return points[t["trimmed"]], stationary, (steps, cg), jax.lax.stop_gradient(root[1])


def _static(topo: RelaxTopology, model, options: Options, tol: float, max_steps: int) -> _Static:
    e = options.energy
    return _Static(topo.closed, topo.scale, tuple(model.origin), tuple(model.spacing),
                   (float(e.floor_weight), float(e.floor_q), float(e.floor_di)), topo.gap_floor, float(tol),
                   int(max_steps), int(options.solve.history_length))


def relax(
    result,
    model,
    curves: Sequence[Curve],
    *,
    scaleref,
    options: Options = Options(),
    weights=None,
    topology: RelaxTopology | None = None,
    tol: float = 1e-9,
    max_steps: int = 30,
    info: bool = False,
):
    """The mesh's vertices as a differentiable function of the model, the curves, scaleref
    and the weights: the last polish solve of ``mesh_model`` / ``optimize`` re-run, pure JAX.

    Minimises eq. 5-18a (w1 f1 + w2 f2 + w3 f3, eqs. 5-4, 5-6, 5-15, scl from eq. 5-1 on
    ``model``'s grid) plus the floor penalty, with the guard, over the free vertices and
    the arc lengths of the sliding ones, on ``result``'s untrimmed mesh (the mesh the last
    solve ran on; f1, f2 and the floor count the triangles inside the domain). Returns
    ``(n, 2)`` positions in metres of ``result.mesh``'s vertices; ``jax.jvp``, ``jax.vjp``,
    ``jax.grad`` and ``jax.jit`` work through it with respect to ``model`` (a pytree: its
    ``vp`` is the leaf), ``curves`` (their ``points``), ``scaleref`` and ``weights``, by
    the implicit function theorem (``_implicit``: CG on Hessian-vector products).

    Args:
        result: a ``MeshResult`` made with polishing (the default ``snap=True``).
        model, curves, scaleref: the inputs, at or near those ``result`` was made with.
        options: the energy's floor and guard settings (``options.energy``); the solve's
            tolerances here are ``tol``, tighter than the pipeline's.
        weights: ``(w1, w2, w3)``; default the last polish solve's (w3 there is the
            normalised chord weight, eqs. 5-19, 5-20, fixed once per run).
        topology: from ``relax_topology(result, model, curves, scaleref=...)``; default
            built from the inputs given, which must then be concrete. Pass it whenever the curves differ from the
            result's (finite differences) or are traced.
        tol: Newton (from the topology's minimiser) stops at max |dE/dy| <= tol / m,
            m the counted triangles (a vertex's gradient goes as 1 / m); 1e-9 makes
            finite differences of relax agree with its derivative to about 1e-6.
        max_steps: at most this many Newton steps.
        info: also return ``(max |dE/dy|, (Newton steps, CG iterations), s)`` of the
            solve (s: the sliding vertices' arc lengths, solver units).

    Limits: the derivative is that of the relaxed vertices for the given topology.
    Triangles, the inside-domain mask, which vertex slides on which curve and the
    crossing polygons are fixed: flips, collapses and a new crossing structure are
    discrete and are not differentiated, and the perturbed mesh is not re-checked for
    them (compare ``relax`` with a fresh ``mesh_model`` where a perturbation is large); a
    sliding vertex stays on its curve segment, a pinned one on its curve point. The
    size field is scl = scaleref vp / 1500 (no hmin, hmax, grade or padding, as the
    pipeline's ``scaleref=`` rule) under the pipeline's gap limit, held at its base value
    (``RelaxTopology.size_cap``), and the gradients are the exact ones.
    """
    e = options.energy
    if e.gradient != "exact" or e.size_gradient != "exact":
        raise MeshoptError("relax differentiates the exact energy: use gradient='exact' and size_gradient='exact'")
    curves = list(curves)
    if topology is None:
        topology = relax_topology(result, model, curves, scaleref=scaleref, options=options)
    if tuple(c.closed for c in curves) != topology.closed or tuple(len(c.points) for c in curves) != topology.sizes:
        raise MeshoptError("the curves differ in number, closedness or point count from those of the topology")
    st = dataclasses.replace(_static(topology, model, options, tol, 0), newton=int(max_steps),
                             precondition=topology.precondition)
    w = jnp.asarray(topology.weights if weights is None else weights, dtype=jnp.float64)
    points, gnorm, steps, s = _relax_traced(_arrays(topology), model.vp, tuple(c.points for c in curves),
                                         jnp.asarray(scaleref, jnp.float64), w, st)
    return (points, (gnorm, steps, s)) if info else points
