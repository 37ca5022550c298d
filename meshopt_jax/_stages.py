"""The pipeline's stages (host drivers), each ``(problem, state) -> (state, records)``.

Thesis figure 5-3: stage 1 (f1 + f2, box boundary fixed, figure 5-7), stage 2 (f1 + f2 +
w3n f3, rounds of crossing search and solve, figures 5-8, 5-9); then our snap step and
polish rounds (conforming output). ``finish`` trims and tags the result and returns it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import _conform as conform, _fit as fit, _quality as quality, _regions as regions
from . import _sag as sag, _topology as topology
from ._problem import Problem, at_key_points
from ._mesh import Mesh, radius_ratios_host
from ._records import SolveRecord
from ._result import LastSolve, MeshResult
from ._seeding import SQRT3
from ._state import MeshState
from ._transitions import chain_edges, collapse_boundary, flip, inner_solve, polygons

__all__ = ["stage1", "stage2", "snap", "polish", "finish", "skips_stage2"]

Records = list[SolveRecord]


def stage1(problem: Problem, state: MeshState) -> tuple[MeshState, Records]:
    """f1 + f2 with the box boundary (and, without snapping, the key points) fixed, then flips."""
    w1, w2, _ = problem.options.energy.weights
    # Stage 1 carries the polygons with w3 = 0, so that it shares stage 2's compiled solve.
    polys = None
    if problem.with_fit:
        polys, state = polygons(problem, state)
    state = state.replace(fixed=state.fixed | problem.key_fixed)
    state, record = inner_solve(problem, state, "stage1", 0, (w1, w2, 0.0), polys)
    return flip(problem, state), [record]


def stage2(problem: Problem, state: MeshState) -> tuple[MeshState, Records]:
    """Rounds of (crossing search, solve of f1 + f2 + w3n f3, flips that keep the chains),
    the box corners and the crowded key points fixed (with ``Stage2Options.slide``, also
    the domain's corners, its other seeded vertices sliding along it, ``_curve_vertices``),
    until the crossings repeat, f3 falls by less than
    ``1 - f3_decrease`` in a round, a solve fails, or ``max_rounds``.

    Each solve stops when its last ``SolveOptions.window`` evaluations lowered the energy
    by at most ``Stage2Options.round_ftol`` of it (stopped_by "energy"), on optimistix's
    Cauchy test on y and f ("tolerances"), or at ``round_max_steps`` ("budget")."""
    if not problem.with_fit:
        return state, []
    opt = problem.options
    if skips_stage2(problem, state):
        problem.report("skipped", {"stage": "stage2", "text": "the start has vertices on every curve; the snap fits them"})
        return state, []
    w1, w2, w3 = opt.energy.weights
    held, sliding = _curve_vertices(problem, state)
    state = state.replace(fixed=problem.corners | problem.key_fixed | held)
    records: Records = []
    signature, w3n, f3_prev = None, None, np.inf
    for rnd in range(opt.stage2.max_rounds):
        polys, state = polygons(problem, state)
        if polys.signature() == signature:
            break
        signature = polys.signature()
        if w3n is None:
            f3_start = fit.fit_energy_host(problem.to_solver(state.points), polys)
            w3n = fit.normalised_weight(w3, f3_start, opt.energy.w3_offset)  # eqs. 5-19, 5-20
        slide = _curve_slide(problem, state, sliding)
        state, record = inner_solve(problem, state, "stage2", rnd, (w1, w2, w3n), polys, slide=slide,
                                    limits=(opt.stage2.round_max_steps, opt.stage2.round_ftol),
                                    precondition=opt.stage2.precondition)
        records.append(record)
        f3_new = fit.fit_energy_host(problem.to_solver(state.points), polys)
        if not record.result.usable:
            break
        state = flip(problem, state, chain_edges(conform.curve_chains(state.mesh, problem.curves)))
        if f3_new >= opt.stage2.f3_decrease * f3_prev:
            break
        f3_prev = f3_new
    return state, records


def skips_stage2(problem: Problem, state: MeshState) -> bool:
    """Whether ``stage2`` leaves ``state`` (after stage 1) as it is: ``skip_seeded``, snapping
    on, and every curve seeded (`_seeded`)."""
    opt = problem.options
    return bool(problem.with_fit and opt.stage2.skip_seeded and opt.polish.snap and _seeded(problem, state))


def _seeded(problem: Problem, state: MeshState) -> bool:
    """Whether every curve carries fixed vertices (within round-off) at least half as
    many as an edge of the local size every step would put there (integral ds / h,
    h = sqrt(3) scl): the start ``initial_mesh`` seeds with ``on_curves``, which stage 1
    held; a user's mesh whose only fixed vertices are its boundary does not pass (host)."""
    y = problem.to_solver(state.points[state.fixed])
    tol = 1e-9 * float(np.ptp(problem.to_solver(state.points), axis=0).max())
    for curve, scaled in zip(problem.curves, problem.scaled_curves):
        loop = curve.loop_points()
        mid, ds = 0.5 * (loop[1:] + loop[:-1]), np.linalg.norm(np.diff(loop, axis=0), axis=1)
        wanted = float(np.sum(ds / (SQRT3 * problem.size.sample(mid))))
        if np.count_nonzero(scaled.project(y).distance <= tol) < max(2.0, 0.5 * wanted):
            return False
    return True


def _curve_vertices(problem: Problem, state: MeshState) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(held (n,), chains)``: of the vertices stage 1 held on the curves (``initial_mesh``
    seeds them there with ``on_curves``), those on key points (corners, junctions, ends),
    which stage 2 holds, and per curve the others, which slide along it
    (``Stage2Options.slide``: the domain curve's, every curve's, or none).

    Freed, the domain's drifted up to 0.66 scl off its curve in round 0 (model2), into the
    padding's large triangles, where round 0's polygons (found before it) no longer
    describe the fit: round 1 then started from an f3 1e4-1e5 times round 0's end (issue
    18). Letting the lone corners slide too (the snap finds them again) brought that back
    in part (11-64 times on model1 and zigzag_smooth), for the same quality."""
    n = len(state.points)
    mode = problem.options.stage2.slide
    held, chains = np.zeros(n, bool), {}
    if mode == "off":
        return held, chains
    y = problem.to_solver(state.points)
    tol = 1e-9 * float(np.ptp(y, axis=0).max())
    free = np.asarray(state.fixed) & ~problem.corners
    key = at_key_points(state.points, problem.curves)
    for k, curve in enumerate(problem.curves):
        if mode == "domain" and curve is not problem.domain:
            continue
        on = free & (problem.scaled_curves[k].project(y).distance <= tol)
        held |= on & key
        chains[curve.label(k)] = np.flatnonzero(on & ~key)  # held is on & key
    return held, chains


def _curve_slide(problem: Problem, state: MeshState, chains: dict[str, np.ndarray]) -> dict | None:
    """The slide parameters (``conform.slide_parameters``) of the chains' vertices, or None."""
    if not any(len(c) for c in chains.values()):
        return None
    sliding = np.zeros(len(state.points), bool)
    for c in chains.values():
        sliding[c] = True
    return conform.slide_parameters(problem.to_solver(state.points), problem.scaled_curves, chains, sliding)


def snap(problem: Problem, state: MeshState) -> tuple[MeshState, Records]:
    """Measure the thesis's fit, then (``snap=True``) move each chain vertex onto its curve
    and flip; snapped vertices will slide along their curves, key points stay put."""
    if not problem.curves:
        return state, []
    mesh = state.mesh
    fit_before = max(quality.curve_distances(mesh, c, problem.size)["max"] for c in problem.curves)
    state = state.replace(fit_before_snap=fit_before)
    if not problem.options.polish.snap:
        return state, []
    chains = conform.curve_chains(mesh, problem.curves)
    points, snapped, at_key = conform.snap_to_curves(
        mesh, problem.curves, chains, min_quality=problem.options.polish.snap_min_quality
    )
    state = state.replace(points=points, chains=chains, snapped=snapped, at_key=at_key)
    state = flip(problem, state, chain_edges(chains))
    slide = _slide(problem, state)
    taken = np.isin(np.arange(len(points)), slide["index"])
    fixed = problem.corners | problem.key_fixed | at_key | (snapped & ~taken)
    return state.replace(fixed=fixed), []


def _slide(problem: Problem, state: MeshState) -> dict:
    y = problem.to_solver(state.points)
    return conform.slide_parameters(y, problem.scaled_curves, state.chains, state.sliding)


def polish(problem: Problem, state: MeshState) -> tuple[MeshState, Records]:
    """Rounds of (boundary collapses, snapped solve, flips) after snapping.

    f1 and f2 count only the triangles inside the domain (the padding is trimmed off and
    must only stay valid); f3 measures the chord areas between each curve and its chain.
    After the first solve the flips may trade shape for valence (``polish_trade``), after
    later ones they only raise q; a round that ends at a higher energy than the round
    before is undone: the state before it is kept. Last, where a chain edge misses its
    curve by more than the tolerance, its ends slide along the curve (`_fit_sags`).
    """
    opt = problem.options
    if not (problem.curves and opt.polish.snap):
        return state, []
    name = problem.domain.label(problem.curves.index(problem.domain))
    records: Records = []
    best, w3p = None, None
    for k in range(opt.polish.polish_rounds):
        if opt.polish.collapse_boundary:
            state = collapse_boundary(problem, state, name)
        state, record, w3p = _polish_solve(problem, state, k, w3p)
        if best is not None and not record.final_energy < best[1]:
            # The flips (and collapses) before this solve cost more than it won back.
            records.append(dataclasses.replace(record, reverted=True))
            state = best[0]
            break
        records.append(record)
        best = (state, record.final_energy)
        before = state.flips
        if k == 0 and opt.polish.polish_rounds > 1:
            state = flip(problem, state, chain_edges(state.chains), "valence", opt.polish.polish_trade)
        else:
            state = flip(problem, state, chain_edges(state.chains), "quality")
        moves = 0
        if k < opt.polish.defect_rounds and k + 1 < opt.polish.polish_rounds:
            trade = opt.polish.polish_trade if k == 0 else opt.stage2.flip_trade
            state, moves = topology.remove_defects(problem, state, trade)
        if state.flips == before and not moves:
            break
    state, extra = _fit_sags(problem, state, len(records), w3p)
    return state, records + extra


def _fit_sags(problem: Problem, state: MeshState, k: int, w3p) -> tuple[MeshState, Records]:
    """Where a chain edge still misses its curve by more than ``CurveOptions.tolerance``
    scl, its ends slid along the curve to where it misses least (`_sag`), held there (as
    key points), and one more snapped solve for the rest; nothing where none does."""
    if w3p is None or not state.chains:
        return state, []
    inside = state.inside if state.inside is not None else regions.inside_domain(state.mesh, problem.domain)
    points, moved = sag.slide_to_fit(state.points, state.triangles, state.chains, problem.curves,
                                     problem.velocity_size, state.sliding, inside, problem.options.curves.tolerance)
    if not moved.any():
        return state, []
    state = state.replace(points=points, at_key=state.at_key | moved, fixed=state.fixed | moved)
    state, record, _ = _polish_solve(problem, state, k, w3p)
    return state, [record]


def _polish_solve(problem: Problem, state: MeshState, k: int, w3p):
    """One snapped solve: sliding vertices on their curves, the chord f3 (its weight
    normalised once, eqs. 5-19, 5-20, in the first round: in later rounds the smaller f3
    would raise it tenfold and squeeze the triangles along the curves)."""
    opt = problem.options
    w1, w2, w3 = opt.energy.weights
    slide = _slide(problem, state)
    polys = None
    if problem.with_fit:
        polys, state = polygons(problem, state)
        if w3p is None:
            f3 = fit.fit_energy_host(problem.to_solver(state.points), polys)
            w3p = opt.energy.chord_weight * fit.normalised_weight(w3, f3, opt.energy.w3_offset)
    state = state.replace(inside=regions.inside_domain(state.mesh, problem.domain))
    hold = state.q_guard if k else None
    state, record = inner_solve(problem, state, "snap", k, (w1, w2, w3p or 0.0), polys, slide=slide, hold_guard=hold,
                                limits=(None, opt.polish.polish_ftol))
    return state, record, w3p


def finish(problem: Problem, state: MeshState, records: Records) -> MeshResult:
    """The last stage: chains and layers on the padded mesh, the mesh trimmed to the domain
    (figure 5-9), layers renumbered top down; returns the result (no later stage needs a state).

    With ``InitialMeshOptions.absorbing_width`` the trim keeps the absorbing layer around
    the domain (`_regions.absorbing_layer`): its triangles follow the domain's (which are
    the same as without it) and form one more layer, numbered after the others."""
    mesh = state.mesh
    if problem.curves:
        chains = conform.curve_chains(mesh, problem.curves)
        layer_full = regions.layers(mesh, chains)
    else:
        chains = {}
        layer_full = np.zeros(mesh.n_triangles, np.int32)
    cut, kept_tri, vertex_map = regions.trim(mesh, problem.domain, problem.options.initial.absorbing_width)
    n_domain = int(np.count_nonzero(regions.inside_domain(mesh, problem.domain)))
    domain_tri = cut.triangles[:n_domain]
    domain_mesh = Mesh(cut.points[: int(domain_tri.max()) + 1], domain_tri) if n_domain < cut.n_triangles else cut
    layer = regions.renumber_layers(layer_full[kept_tri[:n_domain]], domain_mesh)
    layer = np.concatenate([layer, np.full(cut.n_triangles - n_domain, int(layer.max()) + 1, np.int32)])
    status = _status(records, cut)
    if status == "ok":
        status = _conformity(cut, problem)
    return MeshResult(
        mesh=cut,
        layer=layer.astype(np.int32),
        curve_edges=regions.edges_in(chains, vertex_map),
        records=tuple(_cumulative(records)),
        status=status,
        untrimmed=mesh,
        untrimmed_layer=layer_full,
        scale=problem.scale,
        fit_before_snap=state.fit_before_snap,
        last_solve=_last_solve(problem, state),
    )


def _last_solve(problem: Problem, state: MeshState) -> LastSolve | None:
    """The sliding assignment and masks the last polish solve used (``relax``'s topology)."""
    if not (problem.curves and problem.options.polish.snap) or state.snapped is None or state.q_guard is None:
        return None
    slide = _slide(problem, state)
    inside = state.inside if state.inside is not None else regions.inside_domain(state.mesh, problem.domain)
    low, vel = np.asarray(problem.size.values), np.asarray(problem.velocity_size.values)
    cap = np.where(low < vel, low, np.inf) if low.shape == vel.shape else None
    return LastSolve(fixed=np.array(state.fixed), at_key=np.array(state.at_key), slide_index=slide["index"],
                     slide_curve=slide["curve"], inside=np.array(inside, bool), q_guard=float(state.q_guard),
                     size_cap=cap)


# Fewer triangles than this in the domain is no mesh a wave solver can use (the command
# line refuses sizes under 50 expected triangles before any work).
MIN_TRIANGLES = 10


def _status(records: Records, mesh) -> str:
    """"ok"; or "degenerate: ..." for a mesh a solver cannot use (too few triangles, an
    inverted one); or the last stage-1 / stage-2 solve that left no usable mesh."""
    if mesh.n_triangles < MIN_TRIANGLES:
        return f"degenerate: {mesh.n_triangles} triangles in the domain (fewer than {MIN_TRIANGLES}); lower the scaleref"
    if not bool(np.all(radius_ratios_host(mesh.points, mesh.triangles) > 0)):
        return "degenerate: an inverted triangle"
    status = "ok"
    for r in records:
        if r.stage in ("stage1", "stage2") and not r.result.usable:
            status = "stage1: " + r.result.value if r.stage == "stage1" else f"stage2 round {r.round}: {r.result.value}"
    return status


def _conformity(mesh, problem: Problem) -> str:
    """"ok", or "curves off: ..." naming each curve farther than ``CurveOptions.tolerance``
    scl from the mesh edges (the distance ``quality_report`` gives)."""
    tol = problem.options.curves.tolerance
    off = []
    for i, c in enumerate(problem.curves):
        d = quality.curve_distances(mesh, c, problem.velocity_size)["max"]
        if d > tol:  # NaN (a curve wholly off the trimmed mesh) is not counted here
            off.append(f"{c.name or f'curve{i}'} {d:.2f}")
    if not off:
        return "ok"
    return f"curves off: {', '.join(off)} scl from the edges (tolerance {tol:g} scl)"


def _cumulative(records: Records) -> list[SolveRecord]:
    """Each record's ``compilations`` counted over the whole call up to it."""
    out, total = [], 0
    for r in records:
        total += r.compilations
        out.append(dataclasses.replace(r, compilations=total))
    return out
