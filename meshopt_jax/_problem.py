"""The fixed frame of one pipeline call (host): inputs, options, solver units, static arrays.

Everything here is set once when ``optimize`` starts and never changes while the stages
run; what changes lives in ``MeshState``. Metres become solver units, and back, only in
``Problem.to_solver`` and ``Problem.to_metres``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from jaxtyping import Array, Bool, Float

from . import _conform as conform, _curves as curves_mod, _sizing as sizing
from ._curves import Curve
from ._energy import EnergyModes
from ._errors import MeshoptError
from ._mesh import Mesh
from ._options import Options
from ._polygons import bucket_size
from ._progress import reporter
from ._seeding import SQRT3
from ._solvers import SolverOptions, check_solver_size
from ._state import frozen_array

__all__ = ["Problem", "shape_bucket", "solver_scale", "check_inputs", "resolve_size", "stage_reporter", "at_key_points"]


def solver_scale(size: sizing.SizeField, points: Float[np.ndarray, "n 2"]) -> float:
    """The length (m) the solver divides coordinates by (host).

    A power of two near the median target size at the vertices: scaling is then exact in
    floating point, so fixed vertices come back bit for bit.
    """
    return float(2.0 ** np.round(np.log2(np.median(size.sample(points)))))


def check_inputs(model, curves) -> tuple[Curve, list[Curve]]:
    """Every curve a Curve inside the model, and the domain curve among them (host)."""
    curves = list(curves_mod.as_curves(curves))
    for c in curves:
        c.check_inside(model)
    return curves_mod.domain_curve(curves), curves


def resolve_size(model, scaleref, size) -> sizing.SizeField:
    """The size field: ``size`` as given, or eq. 5-1 from ``scaleref`` (host)."""
    if scaleref is not None and not (np.isfinite(scaleref) and scaleref > 0):
        raise MeshoptError(f"scaleref must be a finite number > 0 (metres), got {scaleref}")
    if size is not None:
        return size
    if scaleref is None:
        raise MeshoptError("give scaleref (eq. 5-1, metres) or a SizeField as size=")
    return sizing.size_field(model, scaleref=scaleref)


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


def at_key_points(points: np.ndarray, curves: Sequence[Curve], size=None) -> np.ndarray:
    """The vertices that sit on a key point of the curves (a corner, an open curve's end,
    a junction), as ``initial_mesh`` with ``InitialMeshOptions(on_curves=True)`` places them
    (host). With ``size``, only the crowded ones: key points closer than ``_CROWDED`` scl to
    another (teeth, a fault's two bends), which the snap cannot all find again once they
    drift, while a lone corner's vertex is better left free until the snap."""
    mask = np.zeros(len(points), bool)
    keys = np.unique(curves_mod.key_points(curves), axis=0) if curves else np.zeros((0, 2))
    if len(keys):
        from scipy.spatial import cKDTree

        if size is not None and len(keys) > 1:
            gap, _ = cKDTree(keys).query(keys, k=2)
            keys = keys[gap[:, 1] < _CROWDED * size.sample(keys)]
        if len(keys):
            d, k = cKDTree(points).query(keys)
            mask[k[d <= 1e-9 * float(np.ptp(points, axis=0).max())]] = True
    return mask


# Key points nearer each other than this many scl are held from the start: on the sharp
# zigzag (corners 33 m apart under 32-47 m elements) 41 of 204 drifted too far for the
# snap, 0.36 scl off; holding every key point instead cost the small test problem's
# lone bottom corner 0.11-0.13 scl (its side's chain then skipped a vertex).
_CROWDED = 2.0


def stage_reporter(progress) -> Callable[[str, dict], None]:
    """``report(stage, info)`` on top of the shared ``progress(stage, i, n, info)``."""
    report = reporter(progress, "optimise")
    return lambda stage, info: report(stage, info.get("round", 0), info.get("rounds", 1), info)


# Eight sizes per octave: at most 12.5 % of padding, and a size change of a few per cent
# (another scaleref, curve or model of the same extent) usually keeps the bucket.
BUCKETS_PER_OCTAVE = 8


def shape_bucket(n: int) -> int:
    """The padded length of a solve's vertex or triangle arrays for ``n`` entries: eight
    sizes per octave (`bucket_size`; n itself up to 16). Host."""
    return bucket_size(n, 1, BUCKETS_PER_OCTAVE)


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """The frame of one ``optimize`` call (host data; the jax arrays are static inputs).

    Attributes:
        options: all options; ``solver``: the resolved key of the compiled solve;
            ``modes``: the energy's static choices.
        size: the size field (scl, eq. 5-1, lowered across narrow gaps, `_gaps`); ``grid``,
            ``origin``, ``spacing``: its jax arrays. ``velocity_size``: the field before the
            gap limit, which the status's curve distances are measured against (as
            ``quality_report`` measures them).
        curves: all curves; ``domain``: the first closed one; ``scaled_curves``: in solver units.
        scale: metres per solver unit (a power of two, so conversions are exact).
        vscale: ``(n,)`` each vertex's target size over the median, the diagonal
            preconditioner (the energies are scale-free per triangle, so their curvature
            in a vertex's coordinates goes as 1 / scl^2; dividing it out evens the
            conditioning across a graded mesh: fewer L-BFGS steps on model2, whose scl
            varies threefold).
        knots: ``(knots (K,), knot_xy (K, 2))``, all curves end to end on one arc-length
            axis in solver units (the sliding parametrisation).
        n_triangles: the start's triangle count: every solve's triangle array is padded to
            it, so collapses never recompile; with ``SolveOptions.bucket``, to its
            `shape_bucket`. ``n_vertices``: the length of every solve's vertex arrays, the
            start's vertex count (a run never adds or drops vertices: collapses leave
            them unused) or, with ``bucket``, its `shape_bucket`.
        corners, key_fixed: ``(n,)`` the bounding-box corners (fixed in stage 2), and the
            start's vertices on key points held in every stage: all of them without the
            snap, the crowded ones with it (`at_key_points`).
        report: ``report(stage, info)`` progress.
    """

    options: Options
    solver: SolverOptions
    modes: EnergyModes
    size: sizing.SizeField
    velocity_size: sizing.SizeField
    grid: Float[Array, "nz nx"]
    origin: Float[Array, " 2"]
    spacing: Float[Array, " 2"]
    curves: tuple[Curve, ...]
    domain: Curve
    scaled_curves: tuple[Curve, ...]
    scale: float
    vscale: Float[np.ndarray, " n"]
    knots: tuple[np.ndarray, np.ndarray]
    n_triangles: int
    n_vertices: int
    corners: Bool[np.ndarray, " n"]
    key_fixed: Bool[np.ndarray, " n"]
    report: Callable[[str, dict], None]

    @classmethod
    def build(cls, mesh: Mesh, curves: Sequence[Curve], domain: Curve, size, options: Options, progress,
              velocity_size=None) -> Problem:
        """The frame for optimising ``mesh`` (host); ``velocity_size`` defaults to ``size``."""
        scale = solver_scale(size, mesh.points)  # the one scale; the methods below convert
        grid, origin, spacing = size.jax_arrays()
        snap = options.polish.snap
        with_fit = bool(curves) and options.energy.weights[2] > 0
        scaled = tuple(Curve(c.points / scale, closed=c.closed, name=c.name) for c in curves)
        knots = (np.array([0.0, 1.0]), np.zeros((2, 2)))
        if curves:
            base = conform.slide_parameters(np.zeros((1, 2)), scaled, {}, np.zeros(1, bool))
            knots = (base["knots"], base["knot_xy"])
        s = options.solve
        solver = SolverOptions(name=s.solver, rtol=s.rtol, atol=s.atol, max_steps=s.steps(snap),
                               history_length=s.history_length, window=s.window, ftol=s.ftol)
        n_vertices = shape_bucket(mesh.n_points) if s.bucket else mesh.n_points
        check_solver_size(solver, 2 * n_vertices)  # before any long work
        return cls(
            options=options,
            solver=solver,
            modes=EnergyModes.from_options(options.energy, with_fit),
            size=size, velocity_size=size if velocity_size is None else velocity_size, grid=grid, origin=origin, spacing=spacing,
            curves=tuple(curves), domain=domain, scaled_curves=scaled,
            scale=scale,
            vscale=frozen_array(size.sample(np.asarray(mesh.points)) / scale),
            knots=(frozen_array(knots[0]), frozen_array(knots[1])),
            n_triangles=shape_bucket(mesh.n_triangles) if s.bucket else mesh.n_triangles,
            n_vertices=n_vertices,
            corners=frozen_array(_corner_mask(mesh.points)),
            key_fixed=frozen_array(at_key_points(mesh.points, curves) if not snap else at_key_points(mesh.points, curves, size)),
            report=stage_reporter(progress),
        )

    @property
    def with_fit(self) -> bool:
        return self.modes.with_fit

    def to_solver(self, points: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "n 2"]:
        """Metres to solver units (exact: the scale is a power of two)."""
        return points / self.scale

    def to_metres(self, y: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "n 2"]:
        """Solver units to metres."""
        return y * self.scale

    def polygons_to_solver(self, polys):
        """The crossing polygons (found in metres) in solver units."""
        return polys.scaled(1.0 / self.scale)

    def initial_slide_bucket(self) -> int:
        """Room for about one sliding vertex per local edge length along every curve, and
        half as many again (a bucket that must grow means a second compilation; the
        polish's collapses and flips change the count by a few per cent): one compiled
        solve serves every polish round."""
        est = sum(c.length / (SQRT3 * float(self.size.sample(c.points).min())) for c in self.curves)
        return bucket_size(int(1.5 * est) + 1, 64) if self.curves else 64
