"""Grouped, immutable, validated options of the pipeline (host).

Each group is a frozen dataclass, validated on construction and hashable (the energy and
solve groups key compiled solves). The tuning constants of the method live here, each
with the measurement behind it; nowhere else. ``Options`` holds one of each group;
``Options.replace(weights=..., max_steps=...)`` sets fields by their flat name, which is
what the command line and short scripts want.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ._errors import MeshoptError
from ._validate import choice as _choice, flag as _flag, integer as _integer, number as _number
from ._validate import set_fields as _set, trade as _trade

__all__ = [
    "DEFAULT_WEIGHTS",
    "EnergyOptions",
    "SolveOptions",
    "Stage2Options",
    "PolishOptions",
    "InitialMeshOptions",
    "CurveOptions",
    "Options",
]

#: (w1, w2, w3) of eq. 5-18a: size, shape, fit. w2 = 15 is the thesis's choice for shape
#: over size; w3 is then normalised by eqs. 5-19, 5-20.
DEFAULT_WEIGHTS = (1.0, 15.0, 1.0)


@dataclasses.dataclass(frozen=True)
class EnergyOptions:
    """The energy every inner solve minimises (eq. 5-18a plus our floor and guard).

    Attributes:
        weights: (w1, w2, w3) of eq. 5-18a; w3 is normalised by eqs. 5-19, 5-20.
        w3_offset: added to ordf3 in eq. 5-20 (a positive offset lowers w3n).
        gradient: "exact" (autodiff through f3's crossing points) or "thesis" (eqs. 5-16,
            5-17: crossing points held constant).
        size_gradient: "exact", or "thesis" (scl constant per triangle, after eq. 5-5).
        floor_weight: weight of sum_t relu(floor_q - q)^2 + relu(floor_di - di/scl)^2
            (beyond the thesis: f1, f2 are means, so one triangle in 1e5 could collapse);
            0 minimises the thesis's energy exactly.
        floor_q, floor_di: where that floor penalty starts acting.
        chord_weight: the snapped solves keep f3, now the areas between each curve and its
            chord edges, at this fraction of its freshly normalised weight: enough to
            shorten chords where the curve bends, not so much that it spoils shape.
        q_guard: the energy is +inf where a triangle's q is below a guard, so the line
            search never accepts such a step. Each solve's guard is the smaller of this
            and half the worst q it starts from; the snapped solves do not lower it below
            the previous one's (halving it each round let zigzag's corner triangle go
            0.10, 0.05, 0.025 over three rounds).
        guard_fraction: the guard is at most this fraction of the worst q at a solve's start
            (a solve may not take its worst triangle below half of what it was: the floor
            penalty alone can be outweighed by f3 at a domain corner).
        guard_hold: a held guard stays below this fraction of the start's worst q, so a
            start that is already worse can still be solved.
    """

    weights: tuple[float, float, float] = DEFAULT_WEIGHTS
    w3_offset: int = 0
    gradient: str = "exact"
    size_gradient: str = "exact"
    floor_weight: float = 1.0
    floor_q: float = 0.5
    floor_di: float = 0.5
    chord_weight: float = 0.1
    q_guard: float = 0.1
    guard_fraction: float = 0.5
    guard_hold: float = 0.9

    def __post_init__(self):
        try:
            w = tuple(self.weights)
        except TypeError:
            w = (self.weights,)
        if len(w) != 3:
            raise MeshoptError(f"weights must be three finite numbers >= 0 (w1 w2 w3), got {self.weights!r}")
        _set(self, weights=tuple(_number(x, f"weights[{k}]") for k, x in enumerate(w)))
        _set(self, w3_offset=_integer(self.w3_offset, "w3_offset", low=-1000))
        _choice(self.gradient, "gradient", ("exact", "thesis"))
        _choice(self.size_gradient, "size_gradient", ("exact", "thesis"))
        _set(self, floor_weight=_number(self.floor_weight, "floor_weight"))
        _set(self, floor_q=_number(self.floor_q, "floor_q", high=1.0), floor_di=_number(self.floor_di, "floor_di"))
        _set(self, chord_weight=_number(self.chord_weight, "chord_weight"))
        _set(self, q_guard=_number(self.q_guard, "q_guard", strict=True, high=1.0))
        _set(self, guard_fraction=_number(self.guard_fraction, "guard_fraction", strict=True, high=1.0))
        _set(self, guard_hold=_number(self.guard_hold, "guard_hold", strict=True, high=1.0))


@dataclasses.dataclass(frozen=True)
class SolveOptions:
    """One inner minimisation (L-BFGS: optimistix's method, `_compact_lbfgs`; or dense BFGS).

    Attributes:
        solver: "lbfgs" or "bfgs" (dense; refused above ``BFGS_MAX_VARIABLES``).
        rtol, atol: optimistix's Cauchy tolerances on the change of the scaled coordinates
            (1e-4 is 1e-4 of a median element) and of the energy.
        max_steps: each run's step budget; None: 200 with snapping (the same q, f1,
            di / scl and fit as 400 on the built-in models and on model2 at 1e4 and 1e5
            triangles, in 0.6 of the time), 400 without (stage 2 then gives the final
            mesh: model2's q min is 0.695 after 400 steps, 0.657 after 200).
        restarts: optimistix stops on small changes of y and f, which a step the
            backtracking search shrank far also gives; such a solve is run again from
            where it stopped with a fresh history at most this often (model1's stage 2
            stopped so at step 134 of 400, 0.19 scl off a corner).
        history_length: L-BFGS's number of stored (s, y) pairs.
        window, ftol: the convergence test: a solve has converged when its last ``window``
            function evaluations (accepted steps or not: a backtracking search that keeps
            shrinking its step counts) lowered the energy, but by at most ``ftol`` of its
            value; ``2 window`` with no step accepted stop it as optimistix's small-change
            test does (0 turns the test off: the solve then runs to optimistix's
            tolerances or its budget; the polish solves use ``PolishOptions.polish_ftol`` unless it is None). A window of
            20 and 1e-4, when it was every solve's test (measured on the built-in models against ftol=0: the same q min, q mean
            within 0.0004, f1 within 0.0014, smallest di/scl within 0.002 or better, fit
            within 0.001 scl; 838, 905, 1088 steps a run on model2, model1, zigzag_smooth
            instead of 1200, 1183, 1200). 1e-3 for every solve moved the fit to 0.047 scl
            (dithered start, stage 2 run), so stage 2's rounds keep 1e-4
            (``Stage2Options.round_ftol``). The default 1e-3 is stage 1's (and any solve's
            without its own); against 1e-4 on the banded start with stage 2 skipped: model2
            at 1e5 triangles 417 -> 325 steps a run (q mean 0.9952 -> 0.9953, f1 0.0393 ->
            0.0396), zigzag 634 -> 411 (q min 0.560 -> 0.579), model1 380 -> 334, model2
            221 -> 200, zigzag_smooth 301 -> 278, the same q mean and f1 within 0.0003;
            faulted 296 -> 298, q min 0.728 -> 0.662 on seed 0 but the same within 0.006
            on seeds 1-3. Counted in evaluations, not accepted steps (`_solvers`): zigzag
            411 -> 273 steps a run, the built-in models 100-273, model2 at 1e4 363 -> 274;
            q min, q mean, f1, smallest di/scl within 0.004, the fit within 0.0001 scl.
        progress_every: steps between two progress reports of a solve.
        bucket: pad every solve's vertex and triangle arrays to the next of eight sizes
            per octave (`_problem.shape_bucket`: at most 12.5 % more), with fixed unused
            vertices and masked copies of a triangle, so that meshes of nearby sizes share
            one compiled solve (and, with JAX's persistent cache on, one exported loop on
            disk, `_solve_store`). The padding is computed like the rest, so a solve costs
            up to that much more; the command line turns it on (its cache outlives the
            run), the Python API leaves it off. The meshes are the same up to rounding (the
            sums run over longer arrays).
    """

    solver: str = "lbfgs"
    rtol: float = 1e-8
    atol: float = 1e-5
    max_steps: int | None = None
    restarts: int = 2
    history_length: int = 10
    window: int = 20
    ftol: float = 1e-3
    progress_every: int = 100
    bucket: bool = False

    def __post_init__(self):
        _choice(self.solver, "solver", ("lbfgs", "bfgs"))
        _set(self, bucket=_flag(self.bucket, "bucket"))
        _set(self, rtol=_number(self.rtol, "rtol"), atol=_number(self.atol, "atol"))
        if self.max_steps is not None:
            _set(self, max_steps=_integer(self.max_steps, "max_steps", low=1))
        _set(self, restarts=_integer(self.restarts, "restarts", low=0))
        _set(self, history_length=_integer(self.history_length, "history_length", low=1))
        _set(self, window=_integer(self.window, "window", low=1), ftol=_number(self.ftol, "ftol", high=1.0))
        _set(self, progress_every=_integer(self.progress_every, "progress_every", low=1))

    def steps(self, snap: bool) -> int:
        """The step budget of each run (see ``max_steps``)."""
        if self.max_steps is not None:
            return self.max_steps
        return 200 if snap else 400


@dataclasses.dataclass(frozen=True)
class Stage2Options:
    """Stage 2's outer loop (figures 5-8, 5-9) and the edge flips between its solves.

    Attributes:
        max_rounds: at most this many (crossing search, solve, flips) rounds; the loop
            also stops when the crossing structure repeats or f3 stops decreasing.
        round_max_steps: each stage-2 solve's step budget; None: the solve options' (at
            most theirs: a smaller one reuses the compiled solve). 100 cost the smallest
            di/scl on some seeds (issue 18; the numbers: benchmarks/bench_convergence.py).
        precondition: its solves in per-vertex 2x2 Hessian-block variables (`_preconditioner`):
            far faster minimisation, no better meshes (bench_convergence); from stage 1's
            looser default test (ftol 1e-3) its first 30 steps ended higher than the size
            scaling's on the tests' small model (0.873 against 0.741).
        slide: "domain": the vertices stage 1 held on the domain curve (seeded there) slide
            along it, its corners held: round 1 starts near round 0's end f3, not 1e4 times
            it; "curves": every curve's; "off": freed (cheaper in di/scl: bench_convergence).
        round_ftol: the energy test of its solves (``SolveOptions.window`` evaluations
            lowered the energy by at most this fraction of it); None: ``SolveOptions.ftol``.
            1e-4: 1e-3 moved the fit to 0.047 scl (``SolveOptions.ftol``). 0.01 lets 84 %
            of them converge with "domain", at a cost (bench_convergence).
        skip_seeded: no stage 2 when snapping and the start has vertices on every curve
            (``initial_mesh``'s ``on_curves`` seeds them; stage 1 holds them): its rounds
            bring the edges to the curves, which the snap then does alone (issue 18).
            With ``polish_ftol=1e-3``, against stage 2 and 1e-4 (stage 1 at 1e-4 then; banded start; the five
            built-in models, model2 at 1e4 and 1e5 triangles): q mean within 0.0014, f1
            within 0.0005, curve distance within 0.004 scl, smallest di/scl within 0.011
            and q min within 0.003, except zigzag (di/scl 0.232 -> 0.211, q min 0.603 ->
            0.560) and faulted (q min 0.662 -> 0.728); steps a run 910 -> 221 (model2),
            986 -> 380 (model1), 1262 -> 426 (1e4), 1021 -> 417 (1e5); the skip alone
            takes 910 -> 574 and 1021 -> 622. A result left "curves off" by the snap
            alone is made again with stage 2 (`_pipeline`). False: stage 2 always runs.
        f3_decrease: a round whose f3 is not below this fraction of the last one's ends it.
        flip_trade: the valence flips' (q floor, kept fraction of q, q weight): a flip may
            leave the pair's worse q no lower than max(floor, kept * q), and a gain of
            1 / weight in q counts as one unit of valence. Chosen on the built-in models
            (model2 q mean 0.963 -> 0.965).
    """

    max_rounds: int = 6
    round_max_steps: int | None = None
    precondition: bool = False
    slide: str = "off"
    round_ftol: float | None = 1e-4
    skip_seeded: bool = True
    f3_decrease: float = 0.999
    flip_trade: tuple[float, float, float] = (0.5, 0.8, 10.0)

    def __post_init__(self):
        _set(self, max_rounds=_integer(self.max_rounds, "max_rounds", low=1))
        if self.round_max_steps is not None:
            _set(self, round_max_steps=_integer(self.round_max_steps, "round_max_steps", low=1))
        _set(self, precondition=_flag(self.precondition, "precondition"), slide=_choice(self.slide, "slide", ("domain", "curves", "off")))
        _set(self, round_ftol=None if self.round_ftol is None else _number(self.round_ftol, "round_ftol", high=1.0))
        _set(self, skip_seeded=_flag(self.skip_seeded, "skip_seeded"))
        _set(self, f3_decrease=_number(self.f3_decrease, "f3_decrease", strict=True, high=1.0))
        _set(self, flip_trade=_trade(self.flip_trade, "flip_trade"))


@dataclasses.dataclass(frozen=True)
class PolishOptions:
    """The snap step and the polish rounds after it (not in the thesis).

    Attributes:
        snap: move the vertices along each curve onto it and let them slide along it in
            the polish solves (conforming output). False returns the thesis's result,
            except that vertices seeded on key points (corners, junctions) stay there.
        polish_rounds: at most this many (collapses, solve, flips) rounds; a round that
            ends at a higher energy than the one before is undone.
        collapse_boundary: before each polish solve, collapse the domain curve's vertices
            with two triangles inside where an equilateral mesh has three (flips cannot
            remove that defect).
        polish_trade: the valence flips after the first polish solve (see
            ``Stage2Options.flip_trade``) may take a pair's q to 0.6 of what it was, for
            the next solve to repair: model2 q mean 0.9679 -> 0.9709 (seeds 1, 2: 0.9698,
            0.9729), at 1e6 triangles 0.970 -> 0.972. Trading after the second solve too
            left unrepaired pairs at 1e6 (q min 0.56, was 0.76), and trading in the
            stages as well took 1e6 to 0.962. Later rounds flip only to raise q.
        snap_min_quality: a snap move that would take a triangle's q below this (where it
            was above) is halved until none does; a vertex left off its curve stays free.
        collapse_min_quality, collapse_outside_quality: the q every triangle a collapse
            changes must keep, inside / outside the domain.
        collapse_max_sag: a vertex is collapsed only where its distance from the chord
            between its chain neighbours is at most this fraction of the chord (0.02 of a
            chord of two edges is about 0.07 scl, which the polish solve then shortens;
            0.03 took the built-in models' fit to 0.054 scl).
        polish_ftol: the energy test of the polish solves (``SolveOptions.window``
            evaluations lowered the energy by at most this fraction of it); None:
            ``SolveOptions.ftol``. 1e-3 against 1e-4, without stage 2: model2 at 1e5 622 -> 417
            steps a run (q mean 0.9953 -> 0.9952, f1 0.0394 -> 0.0393), model2 574 -> 221,
            model1 488 -> 380, faulted 450 -> 296, the same quality.
        defect_rounds: after the flips of the first this many polish rounds (never after
            the last: at most ``polish_rounds - 1`` take effect), interior valence moves
            (`_topology`; their flips trade as ``polish_trade`` after round 0, as
            ``Stage2Options.flip_trade`` later); 0: off (measured in `_topology`).
    """

    snap: bool = True
    polish_rounds: int = 3
    collapse_boundary: bool = True
    polish_trade: tuple[float, float, float] = (0.5, 0.6, 3.0)
    snap_min_quality: float = 0.2
    collapse_min_quality: float = 0.7
    collapse_outside_quality: float = 0.2
    collapse_max_sag: float = 0.02
    polish_ftol: float | None = 1e-3
    defect_rounds: int = 0

    def __post_init__(self):
        _set(self, snap=_flag(self.snap, "snap"), collapse_boundary=_flag(self.collapse_boundary, "collapse_boundary"))
        _set(self, **{k: _integer(getattr(self, k), k, low=0) for k in ("polish_rounds", "defect_rounds")})
        _set(self, polish_trade=_trade(self.polish_trade, "polish_trade"))
        _set(self, **{k: _number(getattr(self, k), k, high=1.0) for k in ("snap_min_quality", "collapse_min_quality", "collapse_outside_quality")})
        _set(self, collapse_max_sag=_number(self.collapse_max_sag, "collapse_max_sag"))
        if self.polish_ftol is not None:
            _set(self, polish_ftol=_number(self.polish_ftol, "polish_ftol", high=1.0))


@dataclasses.dataclass(frozen=True)
class InitialMeshOptions:
    """The initial size-adapted mesh (thesis 5-1).

    Attributes:
        padding: metres added on every side of the domain's bounding box; None: twice the
            largest scl over it plus ``absorbing_width``, so the domain (and the layer)
            stays inside the mesh while vertices move.
        absorbing_width: metres of the padding kept as an absorbing layer around the
            domain (SeismicMesh's domain padding), tagged as the last layer; 0: none (the
            mesh is trimmed to the domain curve). Only the sides and the bottom are padded:
            the layer keeps the triangles outside the domain within this distance of its
            curve and below its free surface (the upward-facing sides, extended level
            beyond their ends; see `_regions.trim`). An explicit ``padding`` must be at least
            this wide; the default padding grows with it.
        seed: the mesh is a deterministic function of the inputs and the seed.
        iterations, delaunay_iterations: DistMesh steps on nearest-neighbour bars, then
            on Delaunay edges. On the banded start (`_seeding`) they even out its seams
            and the curves' neighbourhoods; its defects are already few. Model2, 200/60
            against 50/15, the default pipeline: at 1e4 triangles q mean 0.9891 / 0.9879,
            smallest di/scl 0.644 / 0.668; at 1e5 0.9953 / 0.9952, di/scl 0.666 / 0.623;
            at 1e6 di/scl 0.698 / 0.612 (Gmsh's 0.633), q mean 0.9986 both, f1 0.031
            both. So 200/60: 4 s more of CPU at 1e5, 40 s at 1e6 (NumPy steps; compiled, 4 s).
            (On the former dithered start they also annealed its defects: 24 % of the
            vertices at 50/15, 14 % at 200/60, 12 % at 400/120 on model2 at 1e5.)
        on_curves: seed vertices along every curve at the local spacing, one on every
            corner and junction; False is the thesis's start (MESH2D without the curves).
        max_triangles, allow_large: refuse more than about ``max_triangles`` expected
            triangles unless ``allow_large``.
    """

    padding: float | None = None
    absorbing_width: float = 0.0
    seed: int = 0
    iterations: int = 200
    delaunay_iterations: int = 60
    on_curves: bool = True
    max_triangles: float = 2e6
    allow_large: bool = False

    def __post_init__(self):
        _set(self, absorbing_width=_number(self.absorbing_width, "absorbing_width"))
        if self.padding is not None:
            _set(self, padding=_number(self.padding, "padding"))
            if self.padding < self.absorbing_width:
                raise MeshoptError(
                    f"padding ({self.padding:g} m) must be at least absorbing_width ({self.absorbing_width:g} m): "
                    "the layer is kept from the padding (leave padding None to size it with the layer)"
                )
        _set(self, seed=_integer(self.seed, "seed", low=0))
        _set(self, iterations=_integer(self.iterations, "iterations", low=0))
        _set(self, delaunay_iterations=_integer(self.delaunay_iterations, "delaunay_iterations", low=0))
        _set(self, on_curves=_flag(self.on_curves, "on_curves"), allow_large=_flag(self.allow_large, "allow_large"))
        _set(self, max_triangles=_number(self.max_triangles, "max_triangles", strict=True))


@dataclasses.dataclass(frozen=True)
class CurveOptions:
    """What is done to the curves before meshing (issue 20).

    Attributes:
        join_tolerance: an open curve's end within this fraction of scl (at that end) of
            another curve or of the domain curve is joined to it (extended, or trimmed where
            it overshoots) so that it ends exactly on it (``MeshResult.joins`` lists each
            join); 0 turns joining off. 0.5: on model2 at twice its scaleref, an interface
            end left free 0.1, 0.2, 0.3 scl inside the domain's side pulled the domain
            boundary off its curve by 0.10, 0.18, 0.24 scl (0.45 scl short: 0.07, as
            elsewhere), so every end closer than about 0.45 scl must be joined; a fault tip
            meant to end inside the domain is usually farther than half an element.
        tolerance: the mesh edges must follow every curve within this fraction of scl
            (``quality_report``'s curve distance); the status names the curves farther off
            ("curves off: ..."), never "ok". The polish slides chain vertices along a curve an
            edge misses by more (`_sag`); with ``follow="refine"`` a mesh still off is remade on
            a size lowered where it was (`_pipeline._refit`). 0.1: issue 20's bound (0.05 costs faulted 24 % of its dt).
        follow: "refine": the size field is lowered where a curve bends or turns within an
            element, until edges between its key points can follow it within
            ``tolerance`` (``_features``; the smallest di/scl pays, never below
            ``gap_floor``), and a piece of the domain shorter than the floor's edge at a
            corner sharper than 100 degrees is lengthened by moving its far key point on
            along it, within 0.75 ``tolerance`` (``_corners``; ``MeshResult.curves`` has
            the moved domain: the zigzag's last tooth, 3.5 m); "smooth": the curves are smoothed first by a Gaussian of
            ``smoothing`` scl (`_smoothing`; the thesis's way, figure 5-15), and the mesh
            follows the smoothed curves (``MeshResult.curves``; ``quality_report`` against
            your own curves gives the distance to them); "off": the velocity's size only.
        smoothing: the Gaussian's standard deviation with ``follow="smooth"``, in scl
            (the median along each curve); 1: the thesis's 40 m under 32-47 m elements.
        across: where two curves face each other closer than this many elements (a
            pinch-out, an interface near the boundary), the size field is lowered so that
            ``across`` layers of triangles fit between them (``_gaps.limit_gaps``); 0 turns
            it off. 2: one layer leaves each curve 0.2 scl from the edges on a wedge closing
            to 30 m under 100 m elements (see the closing note of issue 20).
        gap_grade: how fast that lowered size grows back away from the gap (metres per metre).
        gap_floor: the lowered size never goes below this fraction of the velocity-driven
            size (the tip of a pinch-out would otherwise ask for vanishing triangles).
    """

    join_tolerance: float = 0.5
    tolerance: float = 0.1
    follow: str = "refine"
    smoothing: float = 1.0
    across: float = 1.0
    gap_grade: float = 0.25
    gap_floor: float = 0.25

    def __post_init__(self):
        _set(self, join_tolerance=_number(self.join_tolerance, "join_tolerance", high=10.0),
             tolerance=_number(self.tolerance, "tolerance", strict=True, high=10.0),
             follow=_choice(self.follow, "follow", ("refine", "smooth", "off")),
             smoothing=_number(self.smoothing, "smoothing", strict=True, high=10.0),
             across=_number(self.across, "across", high=10.0),
             gap_grade=_number(self.gap_grade, "gap_grade", low=1e-3, high=10.0),
             gap_floor=_number(self.gap_floor, "gap_floor", low=1e-3, high=1.0))


_GROUPS = {"energy": EnergyOptions, "solve": SolveOptions, "stage2": Stage2Options, "polish": PolishOptions,
           "initial": InitialMeshOptions, "curves": CurveOptions}


@dataclasses.dataclass(frozen=True)
class Options:
    """All the pipeline's options, one immutable group per concern.

    Attributes:
        energy, solve, stage2, polish, initial, curves: the groups (see each class).
        keep_meshes: store points and triangles (metres) in each solve's record, for plots
            and gradient comparisons along the run.
    """

    energy: EnergyOptions = EnergyOptions()
    solve: SolveOptions = SolveOptions()
    stage2: Stage2Options = Stage2Options()
    polish: PolishOptions = PolishOptions()
    initial: InitialMeshOptions = InitialMeshOptions()
    curves: CurveOptions = CurveOptions()
    keep_meshes: bool = False

    def __post_init__(self):
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise MeshoptError(f"options.{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        _set(self, keep_meshes=_flag(self.keep_meshes, "keep_meshes"))

    def replace(self, **changes: Any) -> Options:
        """A copy with fields set by their flat names (``weights=``, ``max_steps=``, ``snap=``,
        ``seed=``, ...), each routed to the group that holds it; an unknown name is refused."""
        groups: dict[str, dict[str, Any]] = {}
        top = {}
        for key, value in changes.items():
            if key == "keep_meshes" or key in _GROUPS:
                top[key] = value
                continue
            owner = [g for g, cls in _GROUPS.items() if key in {f.name for f in dataclasses.fields(cls)}]
            if not owner:
                known = sorted({f.name for cls in _GROUPS.values() for f in dataclasses.fields(cls)} | {"keep_meshes"})
                raise MeshoptError(f"unknown option {key!r}; the options are {', '.join(known)}")
            groups.setdefault(owner[0], {})[key] = value
        clash = sorted(set(top) & set(groups))
        if clash:
            raise MeshoptError(f"give either the group {clash[0]!r} or fields of it, not both")
        new = {g: dataclasses.replace(getattr(self, g), **kw) for g, kw in groups.items()}
        return dataclasses.replace(self, **top, **new)
