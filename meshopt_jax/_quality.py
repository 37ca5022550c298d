"""Mesh quality and curve-fit metrics for a finished mesh (host, NumPy and SciPy).

`quality_report` gathers counts, angles, radius ratio q, size ratio di / scl, the
energies f1, f2, f3, how closely the mesh edges follow each curve, and an estimate of
the stable time step of an explicit P1 wave solver. `curve_distances` is the per-curve
part on its own (`_boundary_check.boundary_check`: the mesh boundary against the domain curve).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.spatial import cKDTree

from ._curves import Curve
from ._errors import MeshoptError
from ._mesh import Mesh
from ._gaps import subdivide
from ._operator import stable_time_step
from ._sizing import SizeField, VelocityModel, size_field
from ._valence import defect_census

__all__ = [
    "QualityReport",
    "quality_report",
    "curve_distances",
    "curve_samples",
    "triangle_quality",
    "TIME_STEP_CONSTANT",
    "FIT_TOLERANCE",
]

#: C in dt = C * min(di / vp); see `quality_report` for where it comes from.
TIME_STEP_CONSTANT = 1.0 / math.sqrt(3.0)

#: a curve point counts as "on" the mesh edges within this many local scl.
FIT_TOLERANCE = 0.05


# ----------------------------------------------------------------------------- per triangle


def triangle_quality(mesh: Mesh) -> dict[str, np.ndarray]:
    """Per-triangle geometry on the host in float64 (NumPy, same formulas as geometry.py).

    Returns a dict of arrays: ``area`` (m,), ``edges`` (m, 3) lengths (h21, h32, h13),
    ``di`` inscribed diameter (eq. 5-3), ``do`` circumscribed diameter (eq. 5-7),
    ``q`` = 2 di / do (eq. 5-8), ``angles`` (m, 3) in degrees, ``centroids`` (m, 2).
    """
    c = mesh.points[mesh.triangles]
    d = c[:, [1, 2, 0]] - c  # edge k runs from corner k to corner k+1
    h = np.linalg.norm(d, axis=2)
    area = 0.5 * (d[:, 0, 0] * (c[:, 2, 1] - c[:, 0, 1]) - (c[:, 2, 0] - c[:, 0, 0]) * d[:, 0, 1])
    perimeter = h.sum(axis=1)
    di = 4.0 * area / perimeter
    do = h.prod(axis=1) / (2.0 * area)
    ang = np.empty_like(h)
    for k in range(3):
        a = c[:, (k + 1) % 3] - c[:, k]
        b = c[:, (k + 2) % 3] - c[:, k]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        ang[:, k] = np.degrees(np.arctan2(np.abs(cross), np.sum(a * b, axis=1)))
    return {
        "area": area,
        "edges": h,
        "di": di,
        "do": do,
        "q": 2.0 * di / do,
        "angles": ang,
        "centroids": c.mean(axis=1),
    }


# ----------------------------------------------------------------------------- curve fit


def segment_distance(p, a, b):
    """Distance from points p (..., 2) to segments a-b (..., 2), broadcast. NumPy."""
    ab = b - a
    t = np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    t = np.clip(t, 0.0, 1.0)
    foot = a + t[..., None] * ab
    return np.linalg.norm(p - foot, axis=-1)


# Per mesh (immutable): its edges, their end points, half the longest and a KD-tree over
# the midpoints, shared by the calls for each curve of one mesh.
_EDGE_TREES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def clear_caches() -> None:
    """Forget the edge trees (they also go with their meshes)."""
    _EDGE_TREES.clear()


def _tree_of(mesh: Mesh, edges: np.ndarray):
    a, b = mesh.points[edges[:, 0]], mesh.points[edges[:, 1]]
    half = 0.5 * float(np.max(np.linalg.norm(b - a, axis=1))) if len(edges) else 0.0
    return edges, a, b, half, cKDTree(0.5 * (a + b))


def _edge_tree(mesh: Mesh, boundary: bool = False):
    """The KD-tree over all edges' midpoints, or over the boundary edges' (cached)."""
    cached = _EDGE_TREES.get(mesh, {}).get(boundary)
    if cached is None:
        cached = _tree_of(mesh, mesh.boundary_edges() if boundary else mesh.edges())
        _EDGE_TREES.setdefault(mesh, {})[boundary] = cached
    return cached


def nearest_edge_distance(
    mesh: Mesh, points: Float[np.ndarray, "k 2"], k: int = 16
) -> tuple[Float[np.ndarray, " k"], Int[np.ndarray, " k"]]:
    """Distance from each point to the nearest mesh edge (any edge), and that edge's index
    into ``mesh.edges()``. Host, exact.

    A KD-tree over edge midpoints gives each point its ``k`` nearest candidates. If the
    nearest edge is at distance d, its midpoint is within d + L/2 (L the longest edge), so
    the candidate set is complete when its farthest midpoint lies beyond best + L/2; the
    points where it does not are redone with twice as many candidates, until complete.
    """
    return _nearest_in(_edge_tree(mesh), points, k)


def _nearest_in(tree_of, points, k: int = 16):
    """`nearest_edge_distance` over the edges of one `_edge_tree`."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    edges, a, b, half, tree = tree_of
    best = np.empty(len(pts))
    which = np.empty(len(pts), dtype=np.int64)
    todo = np.arange(len(pts))
    while len(todo):
        k = min(k, len(edges))
        mid_dist, cand = tree.query(pts[todo], k=k)
        mid_dist, cand = mid_dist.reshape(len(todo), k), cand.reshape(len(todo), k)
        dist = segment_distance(pts[todo, None, :], a[cand], b[cand])
        j = np.argmin(dist, axis=1)
        rows = np.arange(len(todo))
        best[todo], which[todo] = dist[rows, j], cand[rows, j]
        if k == len(edges):
            break
        todo = todo[mid_dist[:, -1] <= best[todo] + half]
        k *= 2
    return best, which


def _edge_distance(
    mesh: Mesh, points: Float[np.ndarray, "k 2"], located: Int[np.ndarray, " k"] | None = None
) -> tuple[Float[np.ndarray, " k"], Bool[np.ndarray, " k"]]:
    """Distance from each point to the nearest mesh edge, and whether the point lies on
    the mesh (boundary included); ``located``: each point's triangle (-1 off the mesh) if
    already found. Host, exact.

    In a mesh whose triangles do not overlap (a `Mesh` is counter-clockwise; a folded one
    is not looked for) the nearest edge to a point of triangle T is one of T's three: a
    segment from the point to any other edge leaves T through one of them. So each
    point is located (the crossing search's exact point location, ten times faster than
    matplotlib's trifinder at 1e5 triangles) and measured against its triangle's edges;
    the points off the mesh to the nearest boundary edge. On the end-to-end benchmark's
    1e6 start (model2, 1.4e6 triangles, 3.2e5 samples on its four curves) this took the
    four curves' fit from 10.1 s to 2.7 s, the same values (before: a KD-tree over 2e6
    edge midpoints, 16 candidates a point, and the point location besides)."""
    from ._locate import locate_points

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    t = locate_points(mesh, pts)[0] if located is None else located
    on = t >= 0
    dist = np.empty(len(pts))
    v = mesh.triangles[t[on]]  # (k_on, 3)
    p, q = mesh.points, pts[on]
    dist[on] = np.min([segment_distance(q, p[v[:, k]], p[v[:, (k + 1) % 3]]) for k in range(3)], axis=0)
    if not on.all():
        # a point off the mesh is nearest to a boundary edge (every other edge lies in
        # the mesh, beyond the boundary from it): the tree and its queries 3.8 -> 0.15 s for
        # the domain curve's 40,787 samples off model2's final 1e6 mesh, the same distances
        dist[~on] = _nearest_in(_edge_tree(mesh, boundary=True), pts[~on])[0]
    return dist, on


def _subdivide(curve: Curve, spacing: float) -> np.ndarray:
    """The curve's vertices with each segment cut into ceil(length / spacing) equal pieces
    (closing segment of a closed curve included, first point not repeated). Host."""
    if not (np.isfinite(spacing) and spacing > 0):
        raise MeshoptError(f"spacing must be a positive number of metres, got {spacing!r}")
    dense = subdivide(curve.loop_points(), spacing)
    return dense[:-1] if curve.closed else dense


def _default_spacing(curve: Curve, size: SizeField) -> float:
    return float(np.min(size.sample(curve.points))) / 20.0


def curve_samples(
    mesh: Mesh, curve: Curve, size: SizeField, spacing: float | None = None
) -> tuple[Float[np.ndarray, "k 2"], Float[np.ndarray, " k"], Float[np.ndarray, " k"]]:
    """The sample points of one curve that `curve_distances` counts, the arc length each
    stands for (m) and its distance to the nearest mesh edge over scl there. Host.

    The curve is sampled at most ``spacing`` metres apart (default: 1/20 of the smallest
    scl at its vertices), its vertices included. Each point stands for its share of arc
    length (half of each adjacent segment). Only the part on the mesh counts: an open
    curve may run past a trimmed mesh, so the leading and trailing runs of sample points
    outside the mesh are dropped. Points outside the mesh elsewhere (where a closed domain
    curve bulges past the mesh boundary, say) are kept, so a boundary the mesh misses
    shows up as distance.
    """
    from ._locate import locate_points

    if spacing is None:
        spacing = _default_spacing(curve, size)
    dense = _subdivide(curve, spacing)
    located = locate_points(mesh, dense)[0]
    if curve.closed:
        loop = np.vstack([dense, dense[:1]])
        seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
        weight = 0.5 * (seg + np.roll(seg, 1))
        keep = np.ones(len(dense), dtype=bool)
    else:
        seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        weight = 0.5 * (np.r_[0.0, seg] + np.r_[seg, 0.0])
        inside = located >= 0
        keep = np.zeros(len(dense), dtype=bool)
        if inside.any():
            first, last = np.flatnonzero(inside)[[0, -1]]
            keep[first : last + 1] = True
            # the ends of the kept run stand for half a segment on the mesh side only
            weight = weight.copy()
            if first > 0:
                weight[first] = 0.5 * seg[first]
            if last < len(dense) - 1:
                weight[last] = 0.5 * seg[last - 1] if last > 0 else 0.0
    pts, w = dense[keep], weight[keep]
    if len(pts) == 0:
        return pts, w, np.zeros(0)
    dist, _ = _edge_distance(mesh, pts, located[keep])  # the dropped ends never reach the KD-tree
    return pts, w, dist / size.sample(pts)


def curve_distances(mesh: Mesh, curve: Curve, size: SizeField, spacing: float | None = None) -> dict:
    """How closely the mesh edges follow one curve: for each of `curve_samples`'s points
    the distance to the nearest mesh edge (any edge, point-to-segment) over scl there. Host.

    Returns a dict of plain floats: ``max`` and ``mean`` (arc-length weighted) of
    distance / scl, ``frac_within_0.05``: the fraction of the counted length whose
    distance is at most 0.05 scl, ``length`` (m) counted, ``samples`` counted. With no
    sample on the mesh the values are NaN.
    """
    pts, w, rel = curve_samples(mesh, curve, size, spacing)
    if len(pts) == 0:
        nan = float("nan")
        return {"max": nan, "mean": nan, f"frac_within_{FIT_TOLERANCE}": nan, "length": 0.0, "samples": 0}
    total = float(np.sum(w))
    return {
        "max": float(np.max(rel)),
        "mean": float(np.sum(rel * w) / total) if total > 0 else float(np.mean(rel)),
        f"frac_within_{FIT_TOLERANCE}": float(np.sum(w[rel <= FIT_TOLERANCE]) / total) if total > 0 else float(np.mean(rel <= FIT_TOLERANCE)),
        "length": total,
        "samples": int(len(pts)),
    }


# ----------------------------------------------------------------------------- the report


class QualityReport(dict):
    """The quality report: a plain dict of JSON-serialisable values; ``str()`` is a table."""

    def __str__(self) -> str:
        rows: list[tuple[str, str]] = []

        def fmt(v) -> str:
            if isinstance(v, bool) or v is None:
                return str(v)
            if isinstance(v, int):
                return f"{v:d}"
            if isinstance(v, float):
                return "nan" if math.isnan(v) else f"{v:.6g}"
            return str(v)

        def walk(prefix: str, value) -> None:
            if isinstance(value, dict):
                for k, v in value.items():
                    walk(f"{prefix}{k}" if not prefix else f"{prefix}.{k}", v)
            else:
                rows.append((prefix, fmt(value)))

        for key, value in self.items():
            if key == "curves":
                for name, d in value.items():
                    walk(f"curve[{name}]", d)
            else:
                walk(key, value)
        width = max((len(k) for k, _ in rows), default=0)
        vwidth = max((len(v) for _, v in rows), default=0)
        return "\n".join(f"{k:<{width}}  {v:>{vwidth}}" for k, v in rows)


def _fit_energy(mesh: Mesh, curves: Sequence[Curve]) -> float:
    """f3 of the mesh against the curves (eq. 5-15), in m^4, on the host."""
    if not curves:
        return 0.0
    from ._fit import fit_energy_host
    from ._polygons import curve_polygons

    return fit_energy_host(mesh.points, curve_polygons(mesh, list(curves)))


def quality_report(
    mesh: Mesh,
    model: VelocityModel,
    curves: Sequence[Curve] = (),
    *,
    size: SizeField | None = None,
    scaleref: float | None = None,
    spacing: float | None = None,
) -> QualityReport:
    """Quality and fit of a mesh, as a `QualityReport` (a dict; print it for a table). Host.

    ``size`` is the target scl field; or give ``scaleref`` for ``size_field(model,
    scaleref=scaleref)`` (eq. 5-1). ``model`` gives vp for the time step. ``spacing`` is
    passed to `curve_distances`.

    Keys (angles in degrees, distances in units of the local scl):

    * ``counts``: ``points``, ``triangles``;
    * ``angles``: ``min``, ``p1`` (1st percentile of all angles), ``max``;
    * ``q`` (radius ratio 2 di / do): ``min``, ``p1``, ``mean``, ``frac_below_0.5``;
    * ``di_over_scl`` (scl at the centroids): ``min``, ``p5``, ``p50``, ``p95``;
    * ``f1``, ``f2`` (eqs. 5-5, 5-8), ``f3`` (eq. 5-15, m^4);
    * ``curves``: per curve name (``curve<i>`` when unnamed) the dict of `curve_distances`;
    * ``time_step``: ``dt`` (s), ``C``, ``min_di_over_vp`` (s), ``dt_element`` (s), and
      from the assembled operator (`stable_time_step`): ``dt_assembled`` (s),
      ``assembled_over_element`` (dt_assembled / dt_element, >= 1), the vertex where the
      limiting mode sits: ``mode_vertex``, ``mode_x``, ``mode_z`` (m), ``mode_triangles``
      (triangles at it), ``mode_vp`` (m/s), and ``assembled_converged``.
    * ``valence``: the valence defects (vertices with more or fewer triangles than an
      equilateral mesh's), `_valence.defect_census`.

    The time step is an *estimate* for an explicit P1 (linear triangle) acoustic/elastic
    solver with a lumped (diagonal) mass matrix and central differences (leapfrog) in
    time, which is stable for dt <= 2 / sqrt(lambda_max(M^-1 K)). The global
    lambda_max is at most the largest element one (Irons/Fried bound), and for a P1
    triangle with lumped mass lambda_e = 3 vp^2 mu / (4 s^2), mu the largest eigenvalue
    of the Gram matrix of the edge vectors, mu <= sum h^2 < (sum h)^2. With di = 4 s /
    sum h this gives lambda_e < 12 vp^2 / di^2, i.e. the shape-independent bound

        dt = C * min(di / vp),   C = 1 / sqrt(3) ~ 0.577,

    safe for any triangle (vp at the centroids). ``dt_element`` = 2 / sqrt(max lambda_e)
    from the exact element eigenvalues is less pessimistic (for equilateral triangles it
    equals sqrt(2) di / vp). Both are sufficient, not sharp; a consistent mass matrix,
    higher-order elements or another time scheme need a smaller dt, and vp should be the
    fastest wave speed the solver sees. ``dt_assembled`` is the sharp value for that
    solver: 2 / sqrt(lambda_max) of the assembled P1 operator (Lanczos; 0.1 s of a 1 s
    report at 1e5 triangles of model2, 0.24 s at Gmsh's 1e5 vertices, 4-6 s at 1e6);
    ``mode_*`` say which part of the mesh limits it.
    """
    size = _target_size(model, size, scaleref)
    tq = triangle_quality(mesh)
    ratio = tq["di"] / size.sample(tq["centroids"])  # (m,) di / scl
    return QualityReport(
        counts={"points": int(mesh.n_points), "triangles": int(mesh.n_triangles)},
        **_shape_stats(tq["angles"], tq["q"], ratio),
        f1=float(np.sqrt(np.mean((ratio - 1.0) ** 2))),
        f2=float(np.sqrt(np.mean((1.0 - tq["q"]) ** 2))),
        f3=_fit_energy(mesh, curves),
        curves=_curve_fits(mesh, curves, size, spacing),
        time_step=_time_step(mesh, tq, model),
        valence=defect_census(mesh.points, mesh.triangles),
    )


def _target_size(model: VelocityModel, size: SizeField | None, scaleref: float | None) -> SizeField:
    """The scl field of the report: ``size``, or eq. 5-1 from ``scaleref``."""
    if size is None:
        if scaleref is None:
            raise MeshoptError("give size=SizeField(...) or scaleref=... (metres, eq. 5-1)")
        return size_field(model, scaleref=scaleref)
    if scaleref is not None:
        raise MeshoptError("give size or scaleref, not both")
    return size


def _percentile(x: np.ndarray, p: float) -> float:
    return float(np.percentile(x, p))


def _shape_stats(ang: np.ndarray, q: np.ndarray, ratio: np.ndarray) -> dict:
    """The report's ``angles``, ``q`` and ``di_over_scl`` entries from (m, 3) angles in
    degrees, (m,) q and (m,) di / scl."""
    return {
        "angles": {"min": float(np.min(ang)), "p1": _percentile(ang, 1), "max": float(np.max(ang))},
        "q": {
            "min": float(np.min(q)),
            "p1": _percentile(q, 1),
            "mean": float(np.mean(q)),
            "frac_below_0.5": float(np.mean(q < 0.5)),
        },
        "di_over_scl": {
            "min": float(np.min(ratio)),
            "p5": _percentile(ratio, 5),
            "p50": _percentile(ratio, 50),
            "p95": _percentile(ratio, 95),
        },
    }


def _curve_fits(mesh: Mesh, curves: Sequence[Curve], size: SizeField, spacing: float | None) -> dict[str, dict]:
    """`curve_distances` per curve, keyed by name (``curve<i>`` unnamed, ``name#i`` repeated)."""
    fits: dict[str, dict] = {}
    for i, cv in enumerate(curves):
        name = cv.name if cv.name is not None else f"curve{i}"
        if name in fits:
            name = f"{name}#{i}"
        fits[name] = curve_distances(mesh, cv, size, spacing)
    return fits


def _time_step(mesh: Mesh, tq: dict[str, np.ndarray], model: VelocityModel) -> dict:
    """The report's ``time_step`` entry (the bounds are derived in `quality_report`)."""
    vp = model.sample(tq["centroids"])  # (m,)
    min_di_vp = float(np.min(tq["di"] / vp))
    # exact lumped-mass element eigenvalue: mu_max of sum_k e_k e_k^T (2 x 2)
    c = mesh.points[mesh.triangles]  # (m, 3, 2)
    e = c[:, [1, 2, 0]] - c
    sxx = np.sum(e[:, :, 0] ** 2, axis=1)
    szz = np.sum(e[:, :, 1] ** 2, axis=1)
    sxz = np.sum(e[:, :, 0] * e[:, :, 1], axis=1)
    mu = 0.5 * (sxx + szz) + np.sqrt(0.25 * (sxx - szz) ** 2 + sxz**2)
    lam = 3.0 * vp**2 * mu / (4.0 * tq["area"] ** 2)
    dt_element = float(2.0 / np.sqrt(np.max(lam)))
    sharp = stable_time_step(mesh, model)
    return {
        "dt": TIME_STEP_CONSTANT * min_di_vp,
        "C": TIME_STEP_CONSTANT,
        "min_di_over_vp": min_di_vp,
        "dt_element": dt_element,
        "dt_assembled": sharp.dt,
        "assembled_over_element": sharp.dt / dt_element,
        "mode_vertex": sharp.vertex,
        "mode_x": sharp.point[0],
        "mode_z": sharp.point[1],
        "mode_triangles": sharp.vertex_triangles,
        "mode_vp": sharp.vp,
        "assembled_converged": sharp.converged,
    }
