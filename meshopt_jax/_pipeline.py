"""The main job as a composition of stages (thesis figure 5-3 plus our snap step).

``optimize``: stage 1, stage 2, snap, polish, trim. ``mesh_model``: the initial
size-adapted mesh (5-1), then ``optimize``; with ``follow="refine"``, run again on a size
lowered where the result missed a curve (`_refit`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from . import _stages as stages
from ._curves import Curve, domain_curve
from ._corners import lengthen_corner_pieces
from ._errors import MeshoptError
from ._features import feature_limits, miss_limits
from ._gaps import gap_limits, lower_size
from ._joins import Join, join_curves
from ._mesh import Mesh
from ._options import Options
from ._problem import Problem, check_inputs, resolve_size, stage_reporter
from ._records import SolveRecord
from ._result import MeshResult
from ._sizing import SizeField, VelocityModel, expected_triangles
from ._smoothing import smooth_curves
from ._stages import MIN_TRIANGLES
from ._state import MeshState

__all__ = ["optimize", "mesh_model"]


def _options(options) -> Options:
    if not isinstance(options, Options):
        raise MeshoptError(f"options must be a meshopt_jax.Options, got {options!r}")
    return options


def _joined(curves: list[Curve], size: SizeField, options: Options, progress) -> tuple[list[Curve], tuple[Join, ...]]:
    """The curves smoothed (``follow="smooth"``), their near ends joined and, with
    ``follow="refine"``, the domain's short pieces at sharp corners lengthened within 0.75
    of the curve tolerance (``options.curves``, `_corners`), reported once."""
    c = options.curves
    if c.follow == "smooth":
        curves = smooth_curves(curves, size, c.smoothing)
    curves, joins = join_curves(curves, size, c.join_tolerance)
    if joins:
        stage_reporter(progress)("joins", {"joins": len(joins), "text": "; ".join(map(str, joins))})
    if c.follow == "refine":
        curves, moves = lengthen_corner_pieces(curves, size, tolerance=c.tolerance, floor=c.gap_floor)
        if moves:
            stage_reporter(progress)("corners", {"moves": len(moves), "text": "; ".join(map(str, moves))})
    return curves, joins


def _target_size(size: SizeField, curves: list[Curve], options: Options) -> SizeField:
    """The size field lowered across narrow gaps between the (joined) curves (issue 20 item
    3) and, with ``follow="refine"``, where a curve bends or turns within an element (item 2)."""
    c = options.curves
    pts, want = gap_limits(size, curves, c.across)
    if c.follow == "refine":
        fp, fw = feature_limits(curves, size, tolerance=c.tolerance, floor=c.gap_floor)
        pts, want = np.vstack([pts, fp]), np.concatenate([want, fw])
    return lower_size(size, pts, want, grade=c.gap_grade, floor=c.gap_floor)


def optimize(
    mesh: Mesh,
    model: VelocityModel,
    curves: Sequence[Curve],
    *,
    scaleref: float | None = None,
    size: SizeField | None = None,
    fixed: np.ndarray | None = None,
    options: Options = Options(),
    progress=None,
) -> MeshResult:
    """Optimise any starting mesh covering the domain: the two stages, snap, polish, trim.

    Args:
        mesh: the starting mesh (from ``initial_mesh``, Gmsh, Triangle, ...); it must cover
            the closed domain curve.
        model, curves: the velocity model and the curves (the first closed one bounds the
            domain; open ones are interfaces and faults). An open curve's end within
            ``options.curves.join_tolerance`` scl of another curve is joined to it first
            (``result.joins``; ``result.curves`` are the joined curves).
        scaleref / size: the size rule (eq. 5-1, metres) or a ready SizeField.
        fixed: stage 1's fixed vertices; default ``mesh.fixed`` or the mesh boundary.
        options: see ``Options`` (energy, solve, stage 2, polish groups).
        progress: None (quiet), a ``logging.Logger`` or ``progress(stage, i, n, info)``.
    """
    options = _options(options)
    domain, curves = check_inputs(model, curves)
    size = resolve_size(model, scaleref, size)
    curves, joins = _joined(curves, size, options, progress)
    domain = domain_curve(curves)  # smoothed with the rest (follow="smooth")
    return _optimize(mesh, domain, curves, joins, size, fixed, options, progress)


def _optimize(mesh, domain, curves, joins, size, fixed, options, progress, target=None, rescue=True,
              report=True) -> MeshResult:
    """``optimize`` on curves already checked and joined; ``target``: ``size`` lowered across
    the gaps between them (computed here when not given); ``rescue``: a skipped stage 2 is
    run after all where the snap alone leaves a curve off; ``report``: the result is
    reported "done" (mesh_model's refit reports the one it keeps instead)."""
    if target is None:
        target = _target_size(size, curves, options)
    if fixed is None:
        fixed = mesh.fixed if mesh.fixed is not None else mesh.boundary_vertices()
    if np.shape(fixed) != (mesh.n_points,):
        raise MeshoptError(f"fixed must be a ({mesh.n_points},) bool mask of the mesh's vertices, got shape {np.shape(fixed)}")
    problem = Problem.build(mesh, curves, domain, target, options, progress, velocity_size=size)
    state = MeshState(mesh.points, np.asarray(mesh.triangles), np.asarray(fixed, bool),
                      slide_bucket=problem.initial_slide_bucket())
    state, records = stages.stage1(problem, state)
    result = _after_stage1(problem, state, records)
    if rescue and result.status.startswith("curves off") and stages.skips_stage2(problem, state):
        # The snap alone can leave a curve off where the seeds it started from were not
        # enough (the README's own-model example, through the command line's size
        # limits: its domain 0.16 scl off); stage 2 then runs after all, from stage 1's mesh.
        problem.report("rerun", {"stage": "stage2", "text": f"run after all: the snap alone left {result.status}"})
        forced = dataclasses.replace(problem, options=problem.options.replace(skip_seeded=False))
        result = _after_stage1(forced, state, records)
    if report:
        _report_done(stage_reporter(progress), result)
    return dataclasses.replace(result, joins=joins, curves=tuple(curves))


def _report_done(report, result: MeshResult) -> None:
    mesh = result.mesh
    report("done", {"triangles": mesh.n_triangles, "points": mesh.n_points, "status": result.status})


def _after_stage1(problem: Problem, state: MeshState, records: list[SolveRecord]) -> MeshResult:
    """Stage 2, snap, polish and finish from stage 1's ``state`` and ``records``."""
    records = list(records)
    for stage in (stages.stage2, stages.snap, stages.polish):
        state, new = stage(problem, state)
        records.extend(new)
    return stages.finish(problem, state, records)


def mesh_model(
    model: VelocityModel,
    curves: Sequence[Curve],
    *,
    scaleref: float | None = None,
    size: SizeField | None = None,
    options: Options = Options(),
    progress=None,
) -> MeshResult:
    """The main job: the initial size-adapted mesh (5-1, ``options.initial``), then :func:`optimize`.

    With ``options.initial.on_curves`` (default) the start already has vertices along the
    curves, which keeps the triangles next to them well shaped; False is the thesis's
    start (MESH2D without the curves), where stage 2 does all the fitting. Bad input (a
    curve outside the model, scaleref <= 0, too many or too few triangles) is refused before
    any solve.
    Open-curve ends near another curve are joined to it first (``options.curves``).
    """
    options = _options(options)
    domain, curves = check_inputs(model, curves)
    size = resolve_size(model, scaleref, size)
    _check_enough(size, domain)
    curves, joins = _joined(curves, size, options, progress)
    domain = domain_curve(curves)  # smoothed with the rest (follow="smooth")
    target = _target_size(size, curves, options)
    if options.curves.follow != "refine":
        return _from_start(model, domain, curves, joins, size, target, options, progress)
    result = _from_start(model, domain, curves, joins, size, target, options, progress, rescue=False, report=False)
    result = _refit(result, model, domain, curves, joins, size, target, options, progress)
    _report_done(stage_reporter(progress), result)
    return result


def _from_start(model, domain, curves, joins, size, target, options, progress, rescue=True,
                report=True) -> MeshResult:
    """The initial mesh on ``target``, then ``_optimize`` (``rescue``, ``report`` as there)."""
    from ._initial import initial_mesh

    t0 = time.perf_counter()
    mesh = initial_mesh(model, curves, size=target, options=options.initial, progress=progress)
    stage_reporter(progress)("initial", {"triangles": mesh.n_triangles, "time_s": time.perf_counter() - t0})
    return _optimize(mesh, domain, curves, joins, size, None, options, progress, target, rescue, report)


#: at most this many runs again after a result that misses a curve, each a whole run (faulted at
#: tolerance 0.05: its curves 0.064 -> 0.066 -> 0.053 scl off over the three runs)
REFITS = 2


def _refit(result, model, domain, curves, joins, size, target, options, progress) -> MeshResult:
    """While ``result``'s status says it misses a curve by more than
    ``options.curves.tolerance`` scl, the target size lowered where it does (`miss_limits`)
    and the job run again from the initial mesh, at most ``REFITS`` times; the last of
    them (or the first where nothing can be lowered) runs a skipped stage 2 after all
    where the snap alone leaves a curve off (``_optimize``'s rescue, which the earlier runs
    leave out: on faulted at tolerance 0.05 it took 400 evaluations and still missed,
    where one refit of 288 met it). The result that misses least is kept, its ``records``
    preceded by the earlier runs' (so evaluations and wall times count all the work)."""
    c = options.curves
    best, worst, records, rescued = result, float("inf"), [], False
    for k in range(REFITS + 1):
        records.extend(result.records)
        if not result.status.startswith("curves off"):  # followed (or unusable: no refit helps)
            best = result if result.status == "ok" else best
            break
        pts, want, miss = miss_limits(result.mesh, curves, size, target, tolerance=c.tolerance, floor=c.gap_floor)
        if miss < worst:
            best, worst = result, miss
        if k == REFITS or rescued:
            break
        lowered = lower_size(target, pts, want, grade=c.gap_grade, floor=c.gap_floor)
        rescued = k + 1 == REFITS or lowered is target
        target = lowered
        text = (f"curves {miss:.2f} scl off (tolerance {c.tolerance:g}): the size lowered at {len(pts)} points "
                f"near them, run {k + 2} of at most {REFITS + 1}")
        stage_reporter(progress)("rerun", {"stage": "refit", "text": text})
        result = _from_start(model, domain, curves, joins, size, target, options, progress, rescue=rescued,
                             report=False)
    return dataclasses.replace(best, records=tuple(records))


def _check_enough(size: SizeField, domain: Curve) -> None:
    """Refuse a size field that leaves fewer than ``MIN_TRIANGLES`` in the domain (host)."""
    expected = expected_triangles(size, domain.points)
    if expected < MIN_TRIANGLES:
        raise MeshoptError(
            f"the size field gives about {expected:.0f} triangles in the domain, fewer than {MIN_TRIANGLES}: "
            "lower the scaleref (command line: --scaleref) for a mesh a solver can use"
        )
