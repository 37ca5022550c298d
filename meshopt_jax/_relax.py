"""A differentiable mesh (issue 19): the pipeline's last solve as a JAX function of its data.

``relax(result, model, curves, scaleref=...)`` re-solves the last polish solve (thesis
eq. 5-18a with the chord f3 and the floor penalty, snapped vertices sliding along their
curves, key points and box corners fixed) on the topology of a ``MeshResult`` and returns
the minimiser p*(theta) as a JAX array. theta is the velocity grid (through scl, eq.
5-1), the curves' points (through f3, eq. 5-15, the sliding parametrisation and the key
points), scaleref and the weights. ``optx.minimise(..., adjoint=optx.ImplicitAdjoint())``
gives dp*/dtheta = -H^-1 d2E/dp dtheta by the implicit function theorem, the linear solve
by conjugate gradients on Hessian-vector products (lineax), never a dense Hessian.

Host half here (NumPy: which vertex slides on which curve, which are fixed, the crossing
polygons' discrete structure); the traced half in ``_relax_jax``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Bool, Float, Int

from . import _conform as conform, _regions as regions
from ._curves import Curve, key_points
from ._errors import MeshoptError
from ._options import Options
from ._polygons import Polygons, curve_polygons
from ._relax_jax import (
    HESSIAN_TAGS, curve_knots, key_positions, newton_polish, relax_energy, relaxed_positions, scl_grid,
    vertex_gradient_norm,
)
from ._walker import NODE_VERTEX

__all__ = ["RelaxTopology", "relax_topology", "relax"]


@dataclasses.dataclass(frozen=True, eq=False)
class RelaxTopology:
    """What ``relax`` holds fixed, from a ``MeshResult`` and the curves it was made with (host).

    Attributes:
        points: ``(n, 2)`` the untrimmed mesh's vertices (metres), the last solve's mesh.
        triangles, mask: ``(m, 3)`` its triangles; ``(m,)`` 1.0 inside the domain (the
            triangles f1, f2 and the floor count), 0.0 for the padding.
        trimmed: ``(n_trimmed,)`` the untrimmed index of each vertex of ``result.mesh``.
        free, vscale: ``(f,)`` the vertices free in the plane; their preconditioner (local
            edge length over the scale: the minimiser does not depend on it).
        slide_index, slide_curve, slide_arc: ``(k,)`` the vertices sliding on a curve, its
            index, their arc length along it (metres) at the result.
        key_index, key_point, key_junction: ``(h,)`` the fixed vertices on key points,
            the curve point each follows (global index into the curves' points end to
            end, or -1); ``(h, 4)`` else the two segments it is the crossing of.
        polygons, node_a, node_b: the f3 polygons at the result (metres) and, per node,
            the global curve point its ``a`` / ``b`` coordinate is (-1: none).
        weights, q_guard: the last polish solve's (w1, w2, w3) and q guard.
        closed, sizes: per curve, closed or not and its number of points.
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
    slide_arc: Float[np.ndarray, " k"]
    key_index: Int[np.ndarray, " h"]
    key_point: Int[np.ndarray, " h"]
    key_junction: Int[np.ndarray, "h 4"]
    polygons: Polygons
    node_a: Int[np.ndarray, " s"]
    node_b: Int[np.ndarray, " s"]
    weights: tuple[float, float, float]
    q_guard: float
    closed: tuple[bool, ...]
    sizes: tuple[int, ...]


def _last_polish(result) -> object:
    """The record of the solve that made the result's mesh: the last polish solve kept."""
    kept = [r for r in result.records if r.stage == "snap" and not r.reverted]
    if not kept:
        raise MeshoptError("relax needs a result whose last solve slid the snapped vertices (PolishOptions(snap=True), curves given)")
    return kept[-1]


def _sliding(mesh, curves: Sequence[Curve], tol: float):
    """Per the pipeline's snap step and ``slide_parameters``: chain vertices on their curve
    are snapped, those on a key point fixed, the others slide on the first curve whose
    chain holds them. Returns ``(index, curve, arc, at_key)``."""
    chains = conform.curve_chains(mesh, curves)
    keys = key_points(curves)
    n = mesh.n_points
    at_key, taken = np.zeros(n, bool), np.zeros(n, bool)
    index, which, arc = [], [], []
    for k, c in enumerate(curves):
        chain = np.unique(chains.get(c.label(k), np.zeros(0, np.int64)))
        proj = c.project(mesh.points[chain])
        on = chain[proj.distance <= tol]
        near_key = np.min(np.linalg.norm(mesh.points[on][:, None] - keys[None], axis=2), axis=1, initial=np.inf) <= tol
        at_key[on[near_key]] = True
        mine = on[~near_key & ~taken[on] & ~at_key[on]]
        taken[mine] = True
        index.append(mine)
        which.append(np.full(len(mine), k))
        arc.append(proj.arc[np.isin(chain, mine)])
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)
    return cat(index, np.int64), cat(which, np.int64), cat(arc, float), at_key


def _key_sources(points, key_index, curves: Sequence[Curve], tol: float):
    """For each key vertex, the curve point it sits on (open curves first: their ends are
    what one moves), else the two crossing segments ``(a, b, c, d)`` (global point indices)."""
    offsets = np.cumsum([0] + [len(c.points) for c in curves])
    point = np.full(len(key_index), -1)
    junction = np.full((len(key_index), 4), -1)
    order = sorted(range(len(curves)), key=lambda k: curves[k].closed)
    for h, v in enumerate(key_index):
        p = points[v]
        for k in order:
            d = np.linalg.norm(curves[k].points - p, axis=1)
            if d.min() <= tol:
                point[h] = offsets[k] + int(np.argmin(d))
                break
        else:
            junction[h] = _junction(p, curves, offsets, tol)
    return point, junction


def _junction(p, curves: Sequence[Curve], offsets, tol: float) -> np.ndarray:
    """The first pair of segments of two curves passing within ``tol`` of ``p`` (or -1s)."""
    segs = []
    for k, c in enumerate(curves):
        n = len(c.points)
        a = np.arange(n if c.closed else n - 1)
        ab = c.segments()
        t = np.clip(np.sum((p - ab[:, 0]) * (ab[:, 1] - ab[:, 0]), 1) / np.sum((ab[:, 1] - ab[:, 0]) ** 2, 1), 0, 1)
        d = np.linalg.norm(ab[:, 0] + t[:, None] * (ab[:, 1] - ab[:, 0]) - p, axis=1)
        for s in a[d <= tol][:1]:
            segs.append((offsets[k] + s, offsets[k] + (s + 1) % n))
    return np.array([*segs[0], *segs[1]]) if len(segs) >= 2 else np.full(4, -1)


def _node_points(polys: Polygons, curves: Sequence[Curve]) -> tuple[np.ndarray, np.ndarray]:
    """Per polygon node, the global curve point its fixed coordinates ``a`` and ``b`` are
    (found by exact match within the node's own curve; -1 for mesh-vertex nodes)."""
    offsets = np.cumsum([0] + [len(c.points) for c in curves])
    lookup = [{tuple(q): offsets[k] + i for i, q in enumerate(c.points.tolist())} for k, c in enumerate(curves)]
    kind, mask, poly = np.asarray(polys.kind), np.asarray(polys.mask), np.asarray(polys.poly)
    owner = np.asarray(polys.curve)[poly]
    node_a, node_b = np.full(len(kind), -1), np.full(len(kind), -1)
    for s in np.flatnonzero(mask & (kind != NODE_VERTEX)):
        table = lookup[owner[s]]
        node_a[s] = table.get(tuple(np.asarray(polys.a)[s].tolist()), -1)
        node_b[s] = table.get(tuple(np.asarray(polys.b)[s].tolist()), -1)
        if node_a[s] < 0 or node_b[s] < 0:
            raise RuntimeError(f"polygon node {s}: its coordinates are no point of curve {owner[s]}")
    return node_a, node_b


def _free_and_scale(mesh, mask, fixed, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The free vertices (not fixed, in a counted triangle: a vertex only in padding
    triangles has no pull but the guard, so the pipeline never moves it either) and their
    preconditioner, the mean length of their edges over the scale."""
    tri = mesh.triangles
    counted = np.zeros(mesh.n_points, bool)
    counted[tri[mask > 0].ravel()] = True
    free = np.flatnonzero(counted & ~fixed)
    e = mesh.edges()
    length = np.linalg.norm(mesh.points[e[:, 0]] - mesh.points[e[:, 1]], axis=1)
    total = np.bincount(e.ravel(), np.r_[length, length], minlength=mesh.n_points)
    count = np.bincount(e.ravel(), minlength=mesh.n_points)
    return free, total[free] / np.maximum(count[free], 1) / scale


def relax_topology(result, model, curves: Sequence[Curve], *, scaleref, options: Options = Options()) -> RelaxTopology:
    """The discrete structure ``relax`` keeps, from a ``MeshResult`` of ``mesh_model`` /
    ``optimize`` and the inputs it was made with (host driver). Build it once at the
    unperturbed inputs and pass it to every ``relax`` call that should share it (finite
    differences, a transformed call whose curves are traced).

    A sliding vertex whose minimum lies on a curve point (a kink of its arc-length path,
    where the chord f3 often puts it) is stuck there: its position is not differentiable
    in s, and for small changes of the inputs it stays on that point. Such vertices are
    found by solving at the base inputs (rounds of solve and re-classify, until none
    is left on a point) and then follow their curve point like the key points do.
    """
    topo = _structure(result, list(curves))
    st = _static(topo, model, options, 1e-12, 20_000)
    curve_points = tuple(jnp.asarray(c.points) for c in curves)
    w = jnp.asarray(topo.weights)
    for _ in range(6):
        # The L-BFGS minimiser alone (no Newton, no adjoint: a cheaper compilation) is
        # within ~1e-8 of an element, well inside the 1e-7 that marks a stuck vertex.
        s = _first_solve(_arrays(topo), model.vp, curve_points, jnp.asarray(scaleref, jnp.float64), w, st)[1]
        stuck, point = _on_knots(np.asarray(s), curves, topo.scale)
        if not stuck.any():
            break
        k = np.flatnonzero(stuck)
        keep = ~stuck
        topo = dataclasses.replace(
            topo, slide_index=topo.slide_index[keep], slide_curve=topo.slide_curve[keep], slide_arc=topo.slide_arc[keep],
            key_index=np.r_[topo.key_index, topo.slide_index[k]], key_point=np.r_[topo.key_point, point[k]],
            key_junction=np.vstack([topo.key_junction, np.full((len(k), 4), -1)]),
        )
    return topo


def _on_knots(s: Float[np.ndarray, " k"], curves: Sequence[Curve], scale: float, tol: float = 1e-7):
    """Which arc lengths s (solver units) sit on a knot (within ``tol`` of a median
    element), and the global curve point of that knot (host)."""
    knots, _, _, _ = curve_knots(tuple(jnp.asarray(c.points) for c in curves), tuple(c.closed for c in curves), scale)
    knots = np.asarray(knots)
    offsets = np.cumsum([0] + [len(c.points) for c in curves])
    point = np.concatenate([offsets[k] + np.arange(len(c.points) + c.closed) % len(c.points) for k, c in enumerate(curves)])
    j = np.clip(np.searchsorted(knots, s), 1, len(knots) - 1)
    j = np.where(np.abs(knots[j - 1] - s) < np.abs(knots[j] - s), j - 1, j)
    return np.abs(knots[j] - s) <= tol, point[j]


def _structure(result, curves: list[Curve]) -> RelaxTopology:
    """The topology before the stuck vertices are known (host)."""
    domain = next((c for c in curves if c.closed), None)
    if domain is None:
        raise MeshoptError("no closed domain curve among the curves")
    record = _last_polish(result)
    mesh = result.untrimmed
    tol = 1e-9 * float(np.ptp(mesh.points, axis=0).max())
    index, which, arc, at_key = _sliding(mesh, curves, tol)
    mask = regions.inside_domain(mesh, domain).astype(np.float64)
    fixed = _box_corners(mesh.points) | at_key
    fixed[index] = True  # sliding: their own variable
    free, vscale = _free_and_scale(mesh, mask, fixed, result.scale)
    key_index = np.flatnonzero(at_key)
    key_point, key_junction = _key_sources(mesh.points, key_index, curves, tol)
    polys = curve_polygons(mesh, curves)
    node_a, node_b = _node_points(polys, curves)
    _, _, vertex_map = regions.trim(mesh, domain)
    trimmed = np.argsort(np.where(vertex_map >= 0, vertex_map, np.iinfo(np.int64).max))[: int((vertex_map >= 0).sum())]
    return RelaxTopology(
        points=mesh.points, triangles=np.asarray(mesh.triangles), mask=mask, trimmed=trimmed, scale=float(result.scale),
        free=free, vscale=vscale, slide_index=index, slide_curve=which, slide_arc=arc,
        key_index=key_index, key_point=key_point, key_junction=key_junction,
        polygons=polys, node_a=node_a, node_b=node_b, weights=tuple(record.weights),
        q_guard=float(record.q_guard),
        closed=tuple(c.closed for c in curves), sizes=tuple(len(c.points) for c in curves),
    )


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
    rtol: float
    atol: float
    max_steps: int
    history: int
    newton: int = 4


def _arrays(topo: RelaxTopology) -> dict:
    """The topology's arrays, the jitted solve's non-differentiable inputs."""
    names = ("points", "triangles", "mask", "free", "vscale", "slide_index", "slide_curve", "slide_arc",
             "key_index", "key_point", "key_junction", "node_a", "node_b", "trimmed")
    out = {k: jnp.asarray(getattr(topo, k)) for k in names}
    out["polygons"] = jax.tree.map(jnp.asarray, topo.polygons)
    out["q_guard"] = jnp.asarray(topo.q_guard)
    return out


def _frame_and_polygons(t: dict, curve_points, st: _Static):
    """Everything that depends on the curves' points, in solver units (traced)."""
    scale = st.scale
    all_points = jnp.concatenate(curve_points) / scale  # (P, 2)
    knots, knot_xy, offset, length = curve_knots(curve_points, st.closed, scale)
    base = t["points"] / scale
    key_xy = key_positions(all_points, t["key_point"], t["key_junction"], base[t["key_index"]])
    lo = offset[t["slide_curve"]]
    frame = (base, t["key_index"], key_xy, t["free"], t["vscale"], t["slide_index"], lo, lo + length[t["slide_curve"]],
             knots, knot_xy)
    s0 = jax.lax.stop_gradient(lo + t["slide_arc"] / scale)  # warm start at the result
    y0 = (base[t["free"]] / t["vscale"][:, None], s0)
    p = t["polygons"]
    fixed = lambda idx, old: jnp.where((idx >= 0)[:, None], all_points[jnp.maximum(idx, 0)], old / scale)
    polygons = dataclasses.replace(p, a=fixed(t["node_a"], p.a), b=fixed(t["node_b"], p.b))
    return frame, polygons, y0


def _problem(t: dict, vp, curve_points, scaleref, weights, st: _Static):
    """The solve's start and energy arguments (traced)."""
    frame, polygons, y0 = _frame_and_polygons(t, curve_points, st)
    size = (scl_grid(vp, scaleref), jnp.asarray(st.origin), jnp.asarray(st.spacing), st.scale, "exact", *st.floor[1:])
    w = jnp.stack([weights[0], weights[1], weights[2], jnp.asarray(st.floor[0], weights.dtype), t["q_guard"]])
    return y0, (frame, t["triangles"], t["mask"], size, polygons, w)


def _solver(st: _Static):
    return optx.LBFGS(rtol=st.rtol, atol=st.atol, history_length=st.history)


@functools.partial(jax.jit, static_argnames=("st",))
def _first_solve(t: dict, vp, curve_points, scaleref, weights, st: _Static):
    """L-BFGS from the result, not differentiated; ``(y, s)`` (traced)."""
    y0, args = _problem(t, vp, curve_points, scaleref, weights, st)
    return optx.minimise(relax_energy, _solver(st), y0, args, max_steps=st.max_steps, throw=False).value


@functools.partial(jax.jit, static_argnames=("st",))
def _relax_traced(t: dict, vp, curve_points, scaleref, weights, st: _Static):
    """The last polish solve and its implicit derivative; positions in metres (traced)."""
    y0, args = _problem(t, vp, curve_points, scaleref, weights, st)
    frozen = jax.tree.map(lambda a: jax.lax.stop_gradient(a) if isinstance(a, jax.Array) else a, args)
    # 1. L-BFGS from the result, then 2. Newton steps to the rounding level (neither is
    # differentiated: the inputs are stopped), then 3. L-BFGS from there once more, whose
    # ImplicitAdjoint gives the derivative at that minimiser: CG on Hessian-vector
    # products (the Hessian at a minimum is symmetric positive definite, the fixed
    # vertices being no variables), never a dense Hessian.
    start = optx.minimise(relax_energy, _solver(st), y0, frozen, max_steps=st.max_steps, throw=False)
    y1 = jax.lax.stop_gradient(newton_polish(start.value, frozen, st.newton))
    n = y0[0].size + y0[1].size
    adjoint = optx.ImplicitAdjoint(linear_solver=lx.CG(rtol=1e-10, atol=0.0, max_steps=20 * n))
    sol = optx.minimise(relax_energy, _solver(st), y1, args, max_steps=st.max_steps, adjoint=adjoint, throw=False,
                        tags=HESSIAN_TAGS)
    points = relaxed_positions(sol.value, args[0]) * st.scale
    stationary = jax.lax.stop_gradient(vertex_gradient_norm(sol.value, args))
    steps = start.stats["num_steps"] + sol.stats["num_steps"]
    return points[t["trimmed"]], stationary, steps, jax.lax.stop_gradient(sol.value[1])


def _static(topo: RelaxTopology, model, options: Options, tol: float, max_steps: int) -> _Static:
    e = options.energy
    return _Static(topo.closed, topo.scale, tuple(model.origin), tuple(model.spacing),
                   (float(e.floor_weight), float(e.floor_q), float(e.floor_di)), float(tol), float(tol), int(max_steps),
                   int(options.solve.history_length))


def relax(
    result,
    model,
    curves: Sequence[Curve],
    *,
    scaleref,
    options: Options = Options(),
    weights=None,
    topology: RelaxTopology | None = None,
    tol: float = 1e-12,
    max_steps: int = 20_000,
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
    the implicit function theorem (``optx.ImplicitAdjoint``, CG on Hessian-vector products).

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
        tol: the L-BFGS rtol and atol (changes of the coordinates in median elements and
            of the energy); 1e-12 makes finite differences of relax agree with its
            derivative to about 1e-6.
        info: also return ``(max |dE/dy|, steps, s)`` of the solve (s: the sliding
            vertices' arc lengths, solver units).

    Limits: the derivative is that of the relaxed vertices for the given topology.
    Triangles, the inside-domain mask, which vertex slides on which curve and the
    crossing polygons are fixed: flips, collapses and a new crossing structure are
    discrete and are not differentiated, and the perturbed mesh is not re-checked for
    them (compare ``relax`` with a fresh ``mesh_model`` where a perturbation is large). The
    size field is scl = scaleref vp / 1500 only (no hmin, hmax, grade or padding, as the
    pipeline's ``scaleref=`` rule), and the gradients are the exact ones.
    """
    e = options.energy
    if e.gradient != "exact" or e.size_gradient != "exact":
        raise MeshoptError("relax differentiates the exact energy: use gradient='exact' and size_gradient='exact'")
    curves = list(curves)
    if topology is None:
        topology = relax_topology(result, model, curves, scaleref=scaleref, options=options)
    if tuple(c.closed for c in curves) != topology.closed or tuple(len(c.points) for c in curves) != topology.sizes:
        raise MeshoptError("the curves differ in number, closedness or point count from those of the topology")
    st = _static(topology, model, options, tol, max_steps)
    w = jnp.asarray(topology.weights if weights is None else weights, dtype=jnp.float64)
    points, gnorm, steps, s = _relax_traced(_arrays(topology), model.vp, tuple(c.points for c in curves),
                                         jnp.asarray(scaleref, jnp.float64), w, st)
    return (points, (gnorm, steps, s)) if info else points
