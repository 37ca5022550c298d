"""The thesis's two-stage optimisation (5-3), the outer crossing loop, and the result record.

Stage 1 minimises w1 f1 + w2 f2 with the box-boundary vertices fixed (figure 5-7).
Stage 2 adds w3n f3 (w3 normalised by eqs. 5-19, 5-20) with only the box corners fixed,
re-running the host crossing search between inner solves until the crossing structure
stops changing or f3 stops decreasing (figures 5-8, 5-9). Then the mesh is optionally
snapped onto the curves (conforming output), polished (solves, edge flips, collapses of
surplus boundary vertices), trimmed to the domain and tagged by layer.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import _collapse as collapse, _conform as conform, _crossings as crossings, _energies as energies, _fit as fit, _flips as flips, _geometry as geometry, _quality as quality, _sizing as sizing
from ._curves import Curve
from ._mesh import Mesh, radius_ratios_host, signed_areas_host
from ._progress import reporter
from ._solvers import TRACE_COUNT, SolveOutcome, SolverOptions, solve
from ._triangle_sums import triangle_sums

__all__ = ["MeshResult", "optimize", "mesh_model", "DEFAULT_WEIGHTS"]

DEFAULT_WEIGHTS = (1.0, 15.0, 1.0)

# The energy is +inf where a triangle's radius ratio is below a guard, so the line search
# never accepts a step that makes one (energies.py guards only s <= 0). Each solve's guard
# is the smaller of _Q_GUARD and half the worst q it starts from: no solve can take the
# worst triangle below half of what it was (the floor penalty alone can be outweighed by
# f3 at a domain corner), and a start that is already worse can still be solved. The
# polish solves do not lower the guard below the previous one's (``hold_guard``): halving
# it each round let zigzag's corner triangle go 0.10, 0.05, 0.025 over three rounds.
_Q_GUARD = 0.1
# A solve that optimistix calls converged after a tiny backtracked step is run again
# (solvers.solve): model1's stage 2 stopped so at step 134 of 400, 0.19 scl off the corner.
_RESTARTS = 2
# The polish's valence flips after its first solve (flips.flip_edges's trade: q floor,
# kept fraction of q, q weight): a flip may take a pair's q to 0.6 of what it was where
# the stages' flips keep 0.8, for the next solve to repair around the better valence.
# model2 q mean 0.9679 -> 0.9709 (seeds 1, 2: 0.9698, 0.9729); at 1e6 triangles 0.970 ->
# 0.972. Trading after the second solve too left unrepaired pairs at 1e6 (q min 0.56,
# was 0.76), and trading in the stages as well took 1e6 to 0.962.
_POLISH_TRADE = (0.5, 0.6, 3.0)

# Inner-solve outcomes after which the mesh is still a good start for the next stage.
_USABLE = ("successful", "max_steps_reached", "nonlinear_max_steps_reached")


@dataclasses.dataclass(frozen=True, eq=False)
class MeshResult:
    """A finished mesh with what a simulation needs next.

    Attributes:
        mesh: the final (trimmed) Mesh; ``points (n, 2)`` and ``triangles (m, 3)`` below.
        layer: ``(m,)`` int32, the region between the curves each triangle lies in,
            numbered from the top (smallest mean depth) down.
        curve_edges: curve name -> ``(k, 2)`` int32 mesh edges (vertex pairs) along it,
            in curve order.
        history: one dict per inner solve: stage, round, f1, f2, f3 and total per
            function evaluation (f3 is 0 where its weight is: stage 1 does not evaluate
            it), steps, runs (1 + the restarts of a solve that stopped early), evaluations,
            result code, wall time, and the number of energy compilations so far.
        status: "ok", or why the best valid mesh was returned instead of a converged one.
        untrimmed: the mesh of the padded box before trimming (for plots).
        scale: the length (m) the solver coordinates were divided by (a power of two).
        fit_before_snap: the largest curve-to-mesh distance (units of scl) after stage 2,
            before snapping: the thesis's result.
    """

    mesh: Mesh
    layer: np.ndarray
    curve_edges: dict[str, np.ndarray]
    history: list[dict]
    status: str
    untrimmed: Mesh
    untrimmed_layer: np.ndarray
    scale: float
    fit_before_snap: float | None = None

    @property
    def points(self) -> np.ndarray:
        return self.mesh.points

    @property
    def triangles(self) -> np.ndarray:
        return self.mesh.triangles


# ----------------------------------------------------------------------------- energy (traced)


@dataclasses.dataclass(frozen=True)
class _Modes:
    gradient: str  # "exact" | "thesis": f3's crossing points (fit.fit_energy)
    size_gradient: str  # "exact" | "thesis": scl at the centroid (sizing.sample_scl)
    with_fit: bool  # False only when there are no curves


def _positions(y, frame):
    """Scaled vertex positions from the variables ``y = (points, s)`` (traced).

    Free vertices are ``xy * vscale`` (the preconditioner of ``_Run``); fixed vertices keep
    their start position (the thesis's mask on the gradient, 5-3); sliding vertices sit on
    the curve polylines at arc length s. Every stage uses this one form (padding entries
    of s point past the last vertex and are dropped), so one compiled solve serves stage 1,
    stage 2 and the snapped polish.
    """
    y_start, fixed, slide, vscale = frame
    xy, s = y
    points = jnp.where(fixed[:, None], y_start, xy * vscale[:, None])
    s = jnp.clip(s, slide["lo"], slide["hi"])
    on_curve = jnp.stack(
        [jnp.interp(s, slide["knots"], slide["knot_xy"][:, 0]), jnp.interp(s, slide["knots"], slide["knot_xy"][:, 1])],
        axis=1,
    )
    return points.at[slide["index"]].set(on_curve, mode="drop")


# Below these the floor penalty acts (q = 2 di / do, and di / scl, the time-step ratio).
FLOOR_Q = 0.5
FLOOR_DI = 0.5


def _floor_penalty(q, di_scl, mask=None):
    """sum_t relu(0.5 - q_t)^2 + relu(0.5 - di_t / scl_t)^2 (beyond the thesis; traced).

    f1 and f2 are means over all triangles, so at 1e5 triangles one collapsing triangle
    barely moves them and the solver will crush one to fit a curve corner. This sum gives
    each triangle below the floors a pull of order one whatever the mesh size, and is zero
    for every triangle above them (a good mesh does not feel it). ``mask`` (m,) weights
    the triangles (default all 1).
    """
    per = jnp.square(jnp.maximum(FLOOR_Q - q, 0.0)) + jnp.square(jnp.maximum(FLOOR_DI - di_scl, 0.0))
    return jnp.sum(per if mask is None else mask * per)


@functools.lru_cache(maxsize=32)
def _energy_parts(modes: _Modes):
    """``parts(y, args) -> (total, f1, f2, f3)`` for one set of modes (traced).

    Coordinates are scaled (metres / scale); args = (frame, triangles, mask, grid,
    origin, spacing, scale, weights (w1, w2, w3, floor weight, q guard), polygons); mask
    (m,) is 1 for the triangles f1, f2 and the floor penalty count (after snapping: those
    inside the domain) and 0 for the others, which only have to stay valid. f1, f2 and the
    penalty come from one chunked pass over the triangles (``triangle_sums``). The same
    function object is returned for the same modes, so the compiled solve is reused.
    """

    def terms(c, mask, params):
        """Sums over one chunk: mask (di/scl - 1)^2, mask (1 - q)^2, mask penalty, mask, q <= guard."""
        grid, origin, spacing, scale, q_guard = params
        di, q = geometry.di_q_from_corners(*c)
        centre = jnp.stack([(c[0] + c[1] + c[2]) / 3.0, (c[3] + c[4] + c[5]) / 3.0], axis=1)
        scl = sizing.sample_scl(grid, origin, spacing, centre * scale, modes.size_gradient) / scale
        r = di / scl
        return jnp.stack(
            [
                jnp.sum(mask * jnp.square(r - 1.0)),
                jnp.sum(mask * jnp.square(1.0 - q)),
                _floor_penalty(q, r, mask),
                jnp.sum(mask),
                jnp.sum(jnp.where(q > q_guard, 0.0, 1.0)),
            ]
        )

    def parts(y, args):
        frame, triangles, mask, grid, origin, spacing, scale, weights, polygons = args
        points = _positions(y, frame)
        s = triangle_sums(terms, points, triangles, mask, (grid, origin, spacing, scale, weights[4]))
        f1 = energies.root_mean(s[0], s[3])
        f2 = energies.root_mean(s[1], s[3])
        zero = jnp.zeros((), points.dtype)
        if modes.with_fit:
            # Skipped at run time where w3 = 0 (stage 1, which shares this compiled solve):
            # the polygon areas and their gradient cost about as much as f1 + f2.
            f3 = jax.lax.cond(
                weights[2] != 0, lambda: fit.fit_energy(points, polygons, gradient=modes.gradient), lambda: zero
            )
        else:
            f3 = zero
        total = weights[0] * f1 + weights[1] * f2 + weights[2] * f3 + weights[3] * s[2]
        total = jnp.where(s[4] > 0, jnp.inf, total)
        return total, f1, f2, f3

    return parts


# ----------------------------------------------------------------------------- host driver


def _reporter(progress) -> Callable[[str, dict], None]:
    """``report(stage, info)`` on top of the shared ``progress(stage, i, n, info)``."""
    report = reporter(progress, "optimise")
    return lambda stage, info: report(stage, info.get("round", 0), info.get("rounds", 1), info)


def solver_scale(size: sizing.SizeField, points: np.ndarray) -> float:
    """The length (m) the solver divides coordinates by (host).

    A power of two near the median target size at the vertices: scaling is then exact in
    floating point, so fixed vertices come back bit for bit.
    """
    return float(2.0 ** np.round(np.log2(np.median(size.sample(points)))))


def _check_inputs(model, curves: Sequence[Curve], weights) -> tuple[Curve, list[Curve]]:
    if len(weights) != 3 or any(not np.isfinite(w) or w < 0 for w in weights):
        raise ValueError(f"weights must be three finite numbers >= 0, got {tuple(weights)}")
    curves = list(curves)
    for c in curves:
        c.check_inside(model)
    closed = [c for c in curves if c.closed]
    if not closed:
        raise ValueError("no closed domain curve among the curves: the first closed curve bounds the domain")
    return closed[0], curves


def _valid(points: np.ndarray, triangles: np.ndarray) -> bool:
    return bool(np.all(signed_areas_host(points, triangles) > 0))


class _Run:
    """State shared by the stages of one optimisation (host)."""

    def __init__(self, mesh: Mesh, size: sizing.SizeField, options, modes, report):
        self.tri = np.asarray(mesh.triangles)  # current connectivity; flips and collapses change it
        self.n_triangles = len(self.tri)  # the compiled solve's triangle count (see args)
        self.scale = solver_scale(size, mesh.points)
        self.grid, self.origin, self.spacing = size.jax_arrays()
        self.options = options
        self.gradient, self.size_gradient = modes
        self.report = report
        self.history: list[dict] = []
        self.compiles_at_start = TRACE_COUNT["energy"]
        self.flips = 0
        self.collapses = 0
        self.flip_criterion = "valence"
        self.floor_weight = 1.0
        self.mask = None  # triangles the energy counts; None: all
        self.keep_meshes = False
        self.poly_bucket = 64  # never shrinks within a run: one compiled solve serves all rounds
        self.with_fit = False
        self.knots = (np.array([0.0, 1.0]), np.zeros((2, 2)))
        self.slide_bucket = 64
        # Diagonal preconditioner: each vertex's variables are its scaled coordinates divided
        # by its local target size (relative to the median). The energies are scale-free per
        # triangle, so their curvature in a vertex's coordinates goes as 1 / scl^2; dividing
        # it out evens the conditioning across a graded mesh (fewer L-BFGS steps for the same
        # energy on model2, whose scl varies threefold).
        self.vscale = size.sample(np.asarray(mesh.points)) / self.scale

    def set_curves(self, curves: Sequence[Curve], size: sizing.SizeField, with_fit: bool) -> None:
        """Arc-length knots of the curves (solver units) and a slide bucket that fits them."""
        self.with_fit = bool(curves) and with_fit
        if not curves:
            return
        scaled = [_scaled_curve(c, self.scale) for c in curves]
        base = conform.slide_parameters(np.zeros((1, 2)), scaled, {}, np.zeros(1, bool))
        self.knots = (base["knots"], base["knot_xy"])
        # About one vertex per local edge length along every curve, with room to spare.
        est = sum(c.length / (np.sqrt(3.0) * float(size.sample(c.points).min())) for c in curves)
        self.slide_bucket = crossings._bucket(int(1.5 * est) + 1, 64)

    def polygons(self, y: np.ndarray, curves) -> crossings.Polygons:
        """The crossing search on the current mesh, in solver units, padded to the run's bucket."""
        mesh = self.mesh(y)
        polys = crossings.curve_polygons(mesh, curves, min_bucket=self.poly_bucket)
        if polys.n_segments > self.poly_bucket or (self.poly_bucket == 64 and 4 * polys.n_used_segments > polys.n_segments):
            # Room to grow fourfold: the crossings multiply once the vertices seeded on the
            # curves move off them, and a bigger bucket would mean another compilation.
            polys = crossings.curve_polygons(mesh, curves, min_bucket=crossings._bucket(4 * polys.n_used_segments, 64))
        self.poly_bucket = max(self.poly_bucket, polys.n_segments)
        return polys.scaled(1.0 / self.scale)

    def _slide(self, n: int, slide: dict | None) -> tuple[dict, np.ndarray]:
        """Padded slide arrays (index n marks padding) and the initial s."""
        k = 0 if slide is None else len(slide["index"])
        self.slide_bucket = crossings._bucket(k, self.slide_bucket)
        pad = self.slide_bucket - k
        knots, knot_xy = self.knots
        zero = np.full(pad, knots[0])
        arrays = {
            "knots": knots,
            "knot_xy": knot_xy,
            "index": np.r_[slide["index"] if k else np.zeros(0, np.int64), np.full(pad, n)].astype(np.int64),
            "lo": np.r_[slide["lo"] if k else zero[:0], zero],
            "hi": np.r_[slide["hi"] if k else zero[:0], zero],
        }
        s0 = np.r_[slide["s"] if k else zero[:0], zero]
        return arrays, s0

    def mesh(self, y: np.ndarray) -> Mesh:
        return Mesh(y * self.scale, self.tri)

    def flip(self, y: np.ndarray, protected=None, criterion: str | None = None, trade=flips.VALENCE_TRADE) -> None:
        """Edge flips of the current mesh (the run's criterion by default), curve edges protected."""
        mesh, n = flips.flip_edges(self.mesh(y), protected, criterion=criterion or self.flip_criterion, trade=trade)
        self.tri = np.asarray(mesh.triangles)
        self.flips += n

    def collapse(self, y: np.ndarray, chains: dict, name: str, domain: Curve, removable: np.ndarray) -> np.ndarray:
        """Collapse the domain chain's vertices with too few triangles inside (collapse.py),
        then flip if any went; returns the removed (now unused) vertices."""
        mesh = self.mesh(y)
        inside = conform.inside_domain(mesh, domain)
        self.tri, chains[name], removed = collapse.collapse_sparse_vertices(
            mesh.points, self.tri, chains[name], inside, removable
        )
        self.collapses += len(removed)
        if len(removed):
            self.flip(y, _all_chain_edges(chains))
        return removed

    def args(self, frame, weights, polygons, q_guard: float):
        # Padded to the start's triangle count with copies of triangle 0 that the mask
        # leaves out (a copy of a valid triangle is valid, and adds nothing to the sums):
        # collapses remove triangles without recompiling the solve.
        pad = self.n_triangles - len(self.tri)
        mask = self.mask if self.mask is not None else np.ones(len(self.tri))
        return (
            frame,
            jnp.asarray(np.vstack([self.tri, np.repeat(self.tri[:1], pad, axis=0)])),
            jnp.asarray(np.r_[mask, np.zeros(pad)]),
            self.grid,
            self.origin,
            self.spacing,
            jnp.asarray(self.scale),
            jnp.asarray([*weights, self.floor_weight, q_guard], dtype=jnp.float64),
            polygons,
        )

    def run(
        self, stage: str, rnd: int, y: np.ndarray, fixed: np.ndarray, weights, polygons, slide=None, hold_guard=None
    ) -> SolveOutcome:
        """One inner solve from scaled points ``y``; returns the outcome with ``y`` as points.

        ``hold_guard``: the q guard stays at least this (but below the start's worst q).
        """
        modes = _Modes(self.gradient, self.size_gradient, self.with_fit)
        arrays, s0 = self._slide(len(y), slide)
        slide_arrays = {k: jnp.asarray(v) for k, v in arrays.items()}
        frame = (jnp.asarray(y), jnp.asarray(fixed), slide_arrays, jnp.asarray(self.vscale))
        y0 = (y / self.vscale[:, None], s0)
        # y is where the solve starts (sliding vertices' s0 maps back onto their positions).
        q_start = float(radius_ratios_host(y, self.tri).min())
        q_guard = min(_Q_GUARD, 0.5 * q_start)
        if hold_guard is not None:
            q_guard = min(_Q_GUARD, max(hold_guard, q_guard), 0.9 * q_start)
        args = self.args(frame, weights, polygons, q_guard)

        def progress(evaluations, energy):
            self.report(stage, {"round": rnd, "evaluations": evaluations, "energy": energy})

        out = solve(_energy_parts(modes), y0, args, self.options, progress=progress, every=100, restarts=_RESTARTS)
        points = np.asarray(_jit_positions(out.y, frame))
        out = dataclasses.replace(out, y=points)
        if not _valid(out.y, self.tri):
            # The guard should make this impossible; never hand back a tangled mesh.
            out = dataclasses.replace(out, y=y, result="invalid_mesh_rejected")
        vals = np.array(out.values) if out.values else np.zeros((0, 4))
        q_end = radius_ratios_host(out.y, self.tri)
        q_end = q_end[self.mask > 0] if self.mask is not None else q_end  # the triangles that count
        record = {
            "stage": stage,
            "round": rnd,
            "total": vals[:, 0].tolist(),
            "f1": vals[:, 1].tolist(),
            "f2": vals[:, 2].tolist(),
            "f3": vals[:, 3].tolist(),
            "steps": out.steps,
            "runs": out.runs,
            "evaluations": out.evaluations,
            "result": out.result,
            "wall_s": out.wall_s,
            "compilations": TRACE_COUNT["energy"] - self.compiles_at_start,
            "flips": self.flips,
            "collapses": self.collapses,
            "weights": [float(w) for w in weights],
            "q_start": q_start,
            "q_guard": q_guard,
            "q_min": float(q_end.min()),
        }
        if self.keep_meshes:
            record["points"] = out.y * self.scale
            record["triangles"] = self.tri.copy()
        self.history.append(record)
        last = vals[np.isfinite(vals[:, 0])][-1] if len(vals) else [np.nan] * 4
        self.report(
            stage,
            {"round": rnd, "f1": float(last[1]), "f2": float(last[2]), "f3": float(last[3]),
             "steps": out.steps, "result": out.result, "time_s": out.wall_s},
        )
        return out


_jit_positions = jax.jit(_positions)


def _final_energy(out: SolveOutcome) -> float:
    """The lowest total energy a solve evaluated (inf if none): its end point's, since the
    line search accepts only decreases (within the Armijo margin of a rejected trial)."""
    totals = [v[0] for v in out.values if np.isfinite(v[0])]
    return float(min(totals)) if totals else np.inf


def _scaled_curve(curve: Curve, scale: float) -> Curve:
    return Curve(curve.points / scale, closed=curve.closed, name=curve.name)


def _all_chain_edges(chains: dict[str, np.ndarray]) -> np.ndarray:
    edges = [conform.chain_edges(c) for c in chains.values()]
    return np.vstack(edges) if edges else np.zeros((0, 2), np.int64)


def _corner_mask(points: np.ndarray) -> np.ndarray:
    """The vertices at the four corners of the points' bounding box (host)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    tol = 1e-9 * np.max(hi - lo)
    mask = np.zeros(len(points), dtype=bool)
    for cx in (lo[0], hi[0]):
        for cz in (lo[1], hi[1]):
            d = np.abs(points[:, 0] - cx) + np.abs(points[:, 1] - cz)
            k = int(np.argmin(d))
            if d[k] <= 2 * tol:
                mask[k] = True
    return mask


def _at_key_points(points: np.ndarray, curves: Sequence[Curve]) -> np.ndarray:
    """The vertices that sit on a key point of the curves (a corner, an open curve's end,
    a junction), as ``initial_mesh(on_curves=True)`` places them (host)."""
    mask = np.zeros(len(points), bool)
    keys = conform._key_points(curves) if curves else np.zeros((0, 2))
    if len(keys):
        from scipy.spatial import cKDTree

        d, k = cKDTree(points).query(keys)
        mask[k[d <= 1e-9 * float(np.ptp(points, axis=0).max())]] = True
    return mask


def optimize(
    mesh: Mesh,
    model: sizing.VelocityModel,
    curves: Sequence[Curve],
    *,
    scaleref: float | None = None,
    size: sizing.SizeField | None = None,
    weights: Sequence[float] = DEFAULT_WEIGHTS,
    solver: str = "lbfgs",
    gradient: str = "exact",
    size_gradient: str = "exact",
    snap: bool = True,
    max_rounds: int = 6,
    w3_offset: int = 0,
    max_steps: int | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-5,
    fixed: np.ndarray | None = None,
    polish_rounds: int = 3,
    keep_meshes: bool = False,
    chord_weight: float = 0.1,
    floor_weight: float = 1.0,
    collapse_boundary: bool = True,
    progress=None,
) -> MeshResult:
    """Optimise any starting mesh covering the domain: the two stages, snap, trim, layers.

    Args:
        mesh: the starting mesh (e.g. from ``initial_mesh`` or a Gmsh file); must cover the
            closed domain curve.
        model, curves: the velocity model and the curves (the first closed one bounds the
            domain; open ones are interfaces, faults).
        scaleref / size: the size rule (eq. 5-1) or a ready SizeField.
        weights: (w1, w2, w3) of eq. 5-18a; w3 is normalised by eqs. 5-19, 5-20, with
            ``w3_offset`` added to ordf3 (a positive offset lowers w3n).
        solver: "lbfgs" or "bfgs" (dense; refused above a few thousand vertices).
        gradient: "exact" (autodiff through the crossing points) or "thesis" (eqs. 5-16,
            5-17: crossing points held constant).
        size_gradient: "exact" or "thesis" (scl constant per triangle, after eq. 5-5).
        snap: move the vertices along each curve onto it, then re-solve f1 + f2 (+ the chord
            f3) with them sliding along the curve (conforming output). ``False`` returns the
            thesis's result, except that vertices seeded on key points (domain corners,
            junctions) stay there.
        max_steps, rtol, atol: each inner solve's step limit and optimistix's Cauchy
            tolerances (on scaled coordinates and energy). The solves rarely meet the
            tolerances, so the step limit sets the time. Default: 200 with ``snap``
            (the same q, f1, di / scl and fit as 400 on the built-in models and on
            model2 at 1e4 and 1e5 triangles, in 0.6 of the time), 400 without (stage 2
            then gives the final mesh: model2's q min is 0.695 after 400 steps, 0.657
            after 200).
        fixed: stage 1's fixed vertices; default ``mesh.fixed`` or the mesh boundary.
        polish_rounds: at most this many (solve, edge flips) rounds after snapping; the
            flips after the first solve trade more shape for valence (``_POLISH_TRADE``),
            the later ones only raise q, and a round that ends at a higher energy than the
            one before is undone (the run keeps the earlier mesh).
        keep_meshes: store ``points`` and ``triangles`` (metres) after each inner solve in
            the history, for plots and gradient comparisons along the run.
        chord_weight: the final (snapped) solve keeps f3, now the areas between the curve
            and its chord edges, at this fraction of its eq. 5-19/5-20 normalised weight:
            enough to shorten chords where the curve bends, not so much that it spoils shape.
        collapse_boundary: before each polish solve (``snap=True``), collapse the domain
            curve's vertices that have two triangles inside where an equilateral mesh has
            three (collapse.py): flips cannot remove that defect. The solve is not
            recompiled (the triangle array keeps its length, see ``_Run.args``).
        floor_weight: weight of the floor penalty (beyond the thesis, see
            ``_floor_penalty``) on triangles with q or di / scl below 0.5, in every solve;
            0 minimises the thesis's energy exactly.
        progress: None (quiet), a ``logging.Logger`` or ``progress(stage, i, n, info)``.
    """
    if not (np.isfinite(floor_weight) and floor_weight >= 0):
        raise ValueError(f"floor_weight must be a finite number >= 0, got {floor_weight}")
    if gradient not in ("exact", "thesis"):
        raise ValueError(f"gradient must be 'exact' or 'thesis', got {gradient!r}")
    if max_rounds < 1:
        raise ValueError(f"max_rounds must be >= 1, got {max_rounds}")
    domain, curves = _check_inputs(model, curves, weights)
    if size is None:
        if scaleref is None:
            raise ValueError("give scaleref (eq. 5-1) or a SizeField as size=")
        size = sizing.size_field(model, scaleref=scaleref)
    if max_steps is None:
        max_steps = 200 if snap else 400
    options = SolverOptions(name=solver, rtol=rtol, atol=atol, max_steps=max_steps)
    report = _reporter(progress)
    w1, w2, w3 = (float(w) for w in weights)
    run = _Run(mesh, size, options, (gradient, size_gradient), report)
    run.keep_meshes = keep_meshes
    run.floor_weight = float(floor_weight)
    run.set_curves(curves, size, with_fit=w3 > 0)
    scale = run.scale
    y = mesh.points / scale
    status = "ok"
    # Stage 1 carries the polygons with w3 = 0, so that it shares stage 2's compiled solve.
    polys = run.polygons(y, curves) if run.with_fit else None

    # Stage 1 (figure 5-7): f1 + f2, box boundary fixed.
    fixed1 = mesh.fixed if fixed is None and mesh.fixed is not None else fixed
    if fixed1 is None:
        fixed1 = mesh.boundary_vertices()
    # Without snapping nothing puts a vertex back on a domain corner or a junction later,
    # and f3's squared areas give no restoring force there (zero gradient at zero area),
    # so the stages cut the corners: the vertices seeded on key points stay put. With
    # snapping, the snap step takes the key points instead (measured better for shape).
    at_keys = _at_key_points(mesh.points, curves) if not snap else np.zeros(len(y), bool)
    out = run.run("stage1", 0, y, np.asarray(fixed1, bool) | at_keys, (w1, w2, 0.0), polys)
    y = out.y
    if out.result not in _USABLE:
        status = f"stage1: {out.result}"
    run.flip(y)

    # Stage 2 (figures 5-8, 5-9): all three terms, only the corners fixed.
    fixed2 = _corner_mask(mesh.points) | at_keys
    w3n = None
    signature = None
    f3_prev = np.inf
    if run.with_fit:
        for rnd in range(max_rounds):
            polys = run.polygons(y, curves)
            sig = polys.signature()
            if sig == signature:
                break
            signature = sig
            if w3n is None:
                w3n = fit.normalised_weight(w3, fit.fit_energy_host(y, polys), w3_offset)
            out = run.run("stage2", rnd, y, fixed2, (w1, w2, w3n), polys)
            y = out.y
            f3_new = fit.fit_energy_host(y, polys)
            if out.result not in _USABLE:
                status = f"stage2 round {rnd}: {out.result}"
                break
            run.flip(y, _all_chain_edges(conform.curve_chains(run.mesh(y), curves)))
            if f3_new >= 0.999 * f3_prev:
                break
            f3_prev = f3_new

    mesh_opt = run.mesh(y)
    fit_before = None
    if curves:
        chains = conform.curve_chains(mesh_opt, curves)
        fit_before = max(quality.curve_distances(mesh_opt, c, size)["max"] for c in curves)
        if snap:
            points, snapped, at_key = conform.snap_to_curves(mesh_opt, curves, chains)
            run.flip(points / scale, _all_chain_edges(chains))
            # Snapped vertices slide along their curves; corners and junctions stay put.
            scaled_curves = [_scaled_curve(c, scale) for c in curves]
            slide = conform.slide_parameters(points / scale, scaled_curves, chains, snapped & ~at_key)
            fixed3 = fixed2 | at_key | (snapped & ~np.isin(np.arange(len(points)), slide["index"]))
            domain_name = conform._curve_name(domain, next(k for k, c in enumerate(curves) if c is domain))
            w3p = None
            best = None  # (energy, points, triangles, chains, snapped, fixed3) after the best solve
            for k in range(polish_rounds):
                if collapse_boundary:
                    removed = run.collapse(points / scale, chains, domain_name, domain, snapped & ~fixed3)
                    snapped[removed] = False
                    fixed3[removed] = True
                slide = conform.slide_parameters(points / scale, scaled_curves, chains, snapped & ~at_key)
                # f3 now measures the chord areas between the curve and its chain edges.
                polys = None
                if run.with_fit:
                    polys = run.polygons(points / scale, curves)
                    if w3p is None:
                        # Normalised afresh once (eqs. 5-19, 5-20): the chord areas are far
                        # smaller than stage 2's f3. Not again in later rounds, where the
                        # smaller f3 would raise the weight tenfold and squeeze the triangles
                        # along the curves.
                        w3p = chord_weight * fit.normalised_weight(w3, fit.fit_energy_host(points / scale, polys), w3_offset)
                # The mesh conforms now: only the triangles inside the domain count in f1, f2
                # (the padding outside is trimmed off and must only stay valid).
                run.mask = conform.inside_domain(run.mesh(points / scale), domain).astype(np.float64)
                guard = run.history[-1]["q_guard"] if k else None
                out = run.run("snap", k, points / scale, fixed3, (w1, w2, w3p or 0.0), polys, slide=slide, hold_guard=guard)
                run.mask = None
                points = out.y * scale
                energy = _final_energy(out)
                if best is not None and not energy < best[0]:
                    # The flips (and collapses) before this solve cost more than it won
                    # back: keep the round before.
                    _, points, run.tri, chains, snapped, fixed3 = best
                    run.history[-1]["reverted"] = True
                    break
                best = (energy, points, run.tri.copy(), dict(chains), snapped.copy(), fixed3.copy())
                before = run.flips
                # After the first solve, valence flips that may trade more shape than the
                # stages' (see _POLISH_TRADE) for the next solve to repair; after the later
                # solves only flips that raise the worse q.
                if k == 0 and polish_rounds > 1:
                    run.flip(out.y, _all_chain_edges(chains), criterion="valence", trade=_POLISH_TRADE)
                else:
                    run.flip(out.y, _all_chain_edges(chains), criterion="quality")
                if run.flips == before:
                    break
            mesh_opt = run.mesh(points / scale)
            chains = conform.curve_chains(mesh_opt, curves)
        layer_full = conform.layers(mesh_opt, chains)
    else:
        chains = {}
        layer_full = np.zeros(mesh_opt.n_triangles, np.int32)

    trimmed, kept_tri, vertex_map = conform.trim(mesh_opt, domain)
    curve_edges = conform.edges_in(chains, vertex_map)
    layer = conform.renumber_layers(layer_full[kept_tri], trimmed)
    report("done", {"triangles": trimmed.n_triangles, "points": trimmed.n_points, "status": status})
    return MeshResult(
        mesh=trimmed,
        layer=layer,
        curve_edges=curve_edges,
        history=run.history,
        status=status,
        untrimmed=mesh_opt,
        untrimmed_layer=layer_full,
        scale=scale,
        fit_before_snap=fit_before,
    )


def mesh_model(
    model: sizing.VelocityModel,
    curves: Sequence[Curve],
    *,
    scaleref: float | None = None,
    size: sizing.SizeField | None = None,
    padding: float | None = None,
    seed: int = 0,
    allow_large: bool = False,
    on_curves: bool = True,
    progress=None,
    **kwargs,
) -> MeshResult:
    """The main job: initial size-adapted mesh (5-1), then :func:`optimize`.

    ``on_curves=True`` (default) starts from a size-adapted mesh that already has vertices
    along the curves, which keeps the triangles next to the curves well shaped; False is
    the thesis's start (MESH2D without the curves), where stage 2 does all the fitting.
    All of :func:`optimize`'s keywords (weights, solver, gradient, snap, ...) pass through.
    Bad input (a curve outside the model, scaleref <= 0, too many triangles) is refused
    before any solve.
    """
    from ._initial import initial_mesh

    if scaleref is not None and not (np.isfinite(scaleref) and scaleref > 0):
        raise ValueError(f"scaleref must be a finite number > 0 (metres), got {scaleref}")
    _check_inputs(model, curves, kwargs.get("weights", DEFAULT_WEIGHTS))
    if size is None:
        if scaleref is None:
            raise ValueError("give scaleref (eq. 5-1) or a SizeField as size=")
        size = sizing.size_field(model, scaleref=scaleref)
    t0 = time.perf_counter()
    mesh = initial_mesh(
        model, curves, size=size, padding=padding, seed=seed, allow_large=allow_large, on_curves=on_curves, progress=progress
    )
    _reporter(progress)("initial", {"triangles": mesh.n_triangles, "time_s": time.perf_counter() - t0})
    return optimize(mesh, model, curves, size=size, progress=progress, **kwargs)
