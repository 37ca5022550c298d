"""The pipeline's moves on a ``MeshState`` (host drivers): one inner solve, edge flips,
boundary collapses, and the crossing search, each ``(problem, state, ...) -> state``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import _collapse as collapse, _conform as conform, _flips as flips, _preconditioner as precon, _regions as regions
from ._energy import energy_parts, positions
from ._mesh import radius_ratios_host, signed_areas_host
from ._polygons import Polygons, bucket_size, curve_polygons
from ._problem import Problem
from ._records import RESULTS, SolveRecord
from ._solvers import solve
from ._state import MeshState

__all__ = ["inner_solve", "flip", "collapse_boundary", "polygons", "chain_edges"]

_jit_positions = jax.jit(positions)


def clear_caches() -> None:
    """Forget the compiled position map."""
    _jit_positions.clear_cache()


def chain_edges(chains) -> np.ndarray:
    """All chains' edges ``(k, 2)``: the edges flips must keep."""
    edges = [conform.chain_edges(c) for c in chains.values()]
    return np.vstack(edges) if edges else np.zeros((0, 2), np.int64)


def polygons(problem: Problem, state: MeshState) -> tuple[Polygons, MeshState]:
    """The crossing search on the current mesh, in solver units, padded to the state's bucket."""
    mesh = state.mesh
    polys = curve_polygons(mesh, problem.curves, min_bucket=state.poly_bucket)
    if polys.n_segments > state.poly_bucket or (state.poly_bucket == 64 and 4 * polys.n_used_segments > polys.n_segments):
        # Room to grow fourfold: the crossings multiply once the vertices seeded on the
        # curves move off them, and a bigger bucket would mean another compilation.
        polys = curve_polygons(mesh, problem.curves, min_bucket=bucket_size(4 * polys.n_used_segments, 64))
    state = state.replace(poly_bucket=max(state.poly_bucket, polys.n_segments))
    return problem.polygons_to_solver(polys), state


def flip(problem: Problem, state: MeshState, protected=None, criterion: str = "valence", trade=None) -> MeshState:
    """Edge flips of the current mesh (``protected`` edges kept; stage 2's trade by default)."""
    trade = problem.options.stage2.flip_trade if trade is None else trade
    mesh, n = flips.flip_edges(state.mesh, protected, criterion=criterion, trade=trade)
    return state.replace(triangles=np.asarray(mesh.triangles), flips=state.flips + n)


def collapse_boundary(problem: Problem, state: MeshState, name: str) -> MeshState:
    """Collapse the domain chain's vertices with too few triangles inside (_collapse), then
    flip if any went; the removed vertices are left unused, no longer snapped, and fixed."""
    mesh = state.mesh
    inside = regions.inside_domain(mesh, problem.domain)
    removable = state.snapped & ~state.fixed
    chains = dict(state.chains)
    p = problem.options.polish
    tri, chains[name], removed = collapse.collapse_sparse_vertices(
        mesh.points, state.triangles, chains[name], inside, removable,
        min_quality=p.collapse_min_quality, outside_quality=p.collapse_outside_quality, max_sag=p.collapse_max_sag,
    )
    state = state.replace(triangles=tri, chains=chains, collapses=state.collapses + len(removed))
    if len(removed):
        state = flip(problem, state, chain_edges(chains))
    snapped, fixed = state.snapped.copy(), state.fixed.copy()
    snapped[removed] = False
    fixed[removed] = True
    return state.replace(snapped=snapped, fixed=fixed)


def _slide_arrays(problem: Problem, state: MeshState, slide: dict | None) -> tuple[dict, np.ndarray, MeshState]:
    """Padded slide arrays (index n marks padding, n the solve's vertex count), the
    initial s, and the grown bucket."""
    n = problem.n_vertices
    k = 0 if slide is None else len(slide["index"])
    bucket = bucket_size(k, state.slide_bucket)
    pad = bucket - k
    knots, knot_xy = problem.knots
    zero = np.full(pad, knots[0])
    arrays = {
        "knots": knots,
        "knot_xy": knot_xy,
        "index": np.r_[slide["index"] if k else np.zeros(0, np.int64), np.full(pad, n)].astype(np.int64),
        "lo": np.r_[slide["lo"] if k else zero[:0], zero],
        "hi": np.r_[slide["hi"] if k else zero[:0], zero],
    }
    s0 = np.r_[slide["s"] if k else zero[:0], zero]
    return arrays, s0, state.replace(slide_bucket=bucket)


def _padded_frame(problem: Problem, state: MeshState, y, arrays):
    """The solve's frame ``(y_start, fixed, slide, vscale)``, its vertex arrays padded to
    ``problem.n_vertices`` with fixed copies of vertex 0 (in no triangle: they add nothing
    and never move), and the start's scaled variables ``y_start / vscale`` (host driver)."""
    pad = problem.n_vertices - len(y)
    y = np.vstack([y, np.repeat(y[:1], pad, axis=0)])
    fixed = np.r_[state.fixed, np.ones(pad, bool)]
    vscale = np.r_[problem.vscale, np.ones(pad)]
    frame = (jnp.asarray(y), jnp.asarray(fixed), {k: jnp.asarray(v) for k, v in arrays.items()}, jnp.asarray(vscale))
    return frame, y / vscale[:, None]


def _energy_args(problem: Problem, state: MeshState, frame, weights, polys, q_guard: float, mask):
    # Padded to the start's triangle count with copies of triangle 0 that the mask leaves
    # out (a copy of a valid triangle is valid, and adds nothing to the sums): collapses
    # remove triangles without recompiling the solve.
    tri = state.triangles
    pad = problem.n_triangles - len(tri)
    mask = mask if mask is not None else np.ones(len(tri))
    return (
        frame,
        jnp.asarray(np.vstack([tri, np.repeat(tri[:1], pad, axis=0)])),
        jnp.asarray(np.r_[mask, np.zeros(pad)]),
        problem.grid,
        problem.origin,
        problem.spacing,
        jnp.asarray(problem.scale),
        jnp.asarray([*weights, problem.options.energy.floor_weight, q_guard], dtype=jnp.float64),
        polys,
    )


def _block_frame(problem: Problem, state: MeshState, frame, y0, args):
    """The frame with per-vertex 2x2 maps (``_preconditioner``) in place of the size
    scaling, and the start's variables in them (host driver)."""
    colours = precon.vertex_colours(state.triangles, problem.n_vertices)
    blocks = precon.hessian_blocks(energy_parts(problem.modes))(
        jnp.asarray(y0[0]), jnp.asarray(y0[1]), args, jnp.asarray(colours), int(colours.max()) + 1)
    m = precon.block_scaling(np.asarray(blocks), np.asarray(frame[3]), ~np.asarray(frame[1]))  # (n, 2, 2)
    xy0 = np.linalg.solve(m, np.asarray(frame[0])[:, :, None])[:, :, 0]  # (n, 2)
    return (*frame[:3], jnp.asarray(m)), (xy0, y0[1])


def _guard(problem: Problem, q_start: float, hold: float | None) -> float:
    """The solve's q guard (``EnergyOptions.q_guard``, ``guard_fraction``, ``guard_hold``):
    below half its worst start q; at least ``hold`` (the previous polish solve's) where the
    start allows, so that it cannot halve round after round."""
    e = problem.options.energy
    q_guard = min(e.q_guard, e.guard_fraction * q_start)
    if hold is not None:
        q_guard = min(e.q_guard, max(hold, q_guard), e.guard_hold * q_start)
    return q_guard


def inner_solve(
    problem: Problem,
    state: MeshState,
    stage: str,
    rnd: int,
    weights: tuple[float, float, float],
    polys: Polygons | None,
    *,
    slide: dict | None = None,
    hold_guard: float | None = None,
    limits: tuple[int | None, float | None] = (None, None),
    precondition: bool = False,
) -> tuple[MeshState, SolveRecord]:
    """One inner solve from ``state``: its ``fixed`` vertices held, ``slide``'s vertices on
    their curves, f1, f2 and the floor over ``state.inside`` (None: every triangle), the
    weights (w1, w2, w3) of eq. 5-18a; ``limits``: (step budget, ftol of the energy test,
    `_solvers.solve`), None: the solve options';
    ``precondition``: in per-vertex Hessian-block variables (``_block_frame``; their
    (n, 2, 2) frame is a second compiled solve, so the default path stays as it was).
    Returns the new state and the solve's record."""
    y = problem.to_solver(state.points)
    arrays, s0, state = _slide_arrays(problem, state, slide)
    frame, xy0 = _padded_frame(problem, state, y, arrays)
    y0 = (xy0, s0)
    # y is where the solve starts (sliding vertices' s0 maps back onto their positions).
    q_start = float(radius_ratios_host(y, state.triangles).min())
    q_guard = _guard(problem, q_start, hold_guard)
    mask = None if state.inside is None else state.inside.astype(np.float64)
    args = _energy_args(problem, state, frame, weights, polys, q_guard, mask)
    if precondition:
        frame, y0 = _block_frame(problem, state, frame, y0, args)
        args = (frame, *args[1:])

    def progress(evaluations, energy):
        problem.report(stage, {"round": rnd, "evaluations": evaluations, "energy": energy})

    s = problem.options.solve
    out = solve(energy_parts(problem.modes), y0, args, problem.solver, progress=progress, every=s.progress_every, restarts=s.restarts,
                budget=limits[0], ftol=limits[1])
    y_end, result = np.asarray(_jit_positions(out.y, frame))[: len(y)], RESULTS(out.result)
    if not bool(np.all(signed_areas_host(y_end, state.triangles) > 0)):
        # The guard should make this impossible; never hand back a tangled mesh.
        y_end, result = y, RESULTS.invalid_mesh_rejected
    q_end = radius_ratios_host(y_end, state.triangles)
    q_end = q_end[mask > 0] if mask is not None else q_end  # the triangles that count
    state = state.replace(points=problem.to_metres(y_end), q_guard=q_guard)
    record = _record(problem, state, out, stage, rnd, result, weights, (q_start, q_guard, float(q_end.min())))
    _report_end(problem, record)
    return state, record


def _record(problem, state, out, stage, rnd, result, weights, qs) -> SolveRecord:
    keep = problem.options.keep_meshes
    return SolveRecord(
        stage=stage, round=rnd,
        values=out.values, trace=out.trace, steps=out.steps, runs=out.runs, result=result, wall_s=out.wall_s,
        stopped_by=out.stopped_by if result == RESULTS(out.result) else "error",
        compilations=out.traces, flips=state.flips, collapses=state.collapses,
        weights=tuple(float(w) for w in weights), q_start=qs[0], q_guard=qs[1], q_min=qs[2],
        points=state.points.copy() if keep else None, triangles=state.triangles.copy() if keep else None,
    )


def _report_end(problem: Problem, r: SolveRecord) -> None:
    finite = r.values[np.isfinite(r.values[:, 0])]
    last = finite[-1] if len(finite) else [np.nan] * 4
    problem.report(
        r.stage,
        {"round": r.round, "f1": float(last[1]), "f2": float(last[2]), "f3": float(last[3]),
         "steps": r.steps, "result": r.result.value, "stopped_by": r.stopped_by, "time_s": r.wall_s},
    )

