"""The initial size-adapted triangulation of the padded box (the MESH2D step), on the host.

Thesis 5-1 starts the optimisation from a MESH2D mesh of the extended domain whose
element sizes already follow ``scl`` (eq. 5-1); chapter 6 reports that a plain Delaunay
mesh without the size field made the optimisation much harder. This module builds that
mesh on the host, with NumPy, SciPy and a few Numba-compiled loops:

1. starting points (`_seeding`): hexagonal lattices, one per size band, at density ``1 / h(x)^2``,
   points on the four box sides at the local spacing, optionally points along the curves;
2. ``scipy.spatial.Delaunay``, then DistMesh spring smoothing (Persson & Strang 2004,
   "A simple mesh generator in MATLAB", SIAM Review 46): repulsive bar forces towards
   ``L0 = h(midpoint) * Fscale * sqrt(sum L^2 / sum h^2)``, side vertices sliding along
   their side, corners fixed, re-triangulation only when a vertex has moved a set
   fraction of its spacing since the last one;
3. a final Delaunay, degenerate triangles removed, every triangle counter-clockwise.

Each Delaunay is compiled (`_lawson`): the first by Bowyer-Watson insertion, each later
one a flip repair of the last with its neighbours kept (or a fresh insertion where a
triangle turned over), Qhull only where the insertion fails its check; the crowded
vertices are cut out of the last (`_delaunay`: the same triangles as Qhull's). The steps
themselves are compiled loops (`_bar_steps`), and the size field is sampled by a compiled
copy of its bilinear interpolation. `benchmarks/bench_initial.py` on model1 (the 2-core
AMD EPYC, the same day): 1e6 triangles in 8.8-9.1 s (on 2026-12-25, a noisier day on that
machine: 8.0-14.1 s over eight runs, median 12.1 s, the table 10.9 s; NumPy steps, Qhull and NumPy flip
repairs: 50.6 s), 1e5 in 0.86-0.95 s (5.0 s); q min at 1e6 0.652 (0.696: float64 bars, not
float32, end elsewhere), the other quality columns the same. What is left at
1e6 (cProfile, 12.4 s under it): the 260 steps 4.8 s (the force pass 3.3 s, the bar-length
sums 1.5 s), the six KD-tree queries 2.1 s, the Delaunay work 2.3 s, the seed points
1.1 s, the reordering 0.8 s.

Here ``h = sqrt(3) * scl`` is the edge length of an equilateral triangle whose inscribed
diameter is ``scl``.

Everything here is host code: NumPy/SciPy vectorised over points and edges, and the compiled steps.

To start from an existing mesh instead (Gmsh, Triangle, ...), use
``Mesh.from_file(path)`` or ``Mesh(points, triangles, fixed, orient=True)``: both validate
and re-orient the triangles, and the rest of the pipeline accepts any ``Mesh``.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.spatial import cKDTree

from ._curves import Curve, as_curves, domain_curve
from ._bar_steps import bar_step, bilinear, edge_csr
from ._delaunay import remove_vertices, repair, triangulate
from ._lawson import insert_delaunay, mesh_edges, neighbours
from ._errors import MeshoptError
from ._mesh import Mesh, signed_areas_host
from ._options import InitialMeshOptions
from ._progress import ProgressFn, reporter
from ._seeding import SQRT3, seed_points
from ._sizing import SizeField, VelocityModel, check_triangle_count, expected_triangles, size_field

__all__ = ["initial_mesh", "size_adapted_mesh"]

Box = tuple[float, float, float, float]


def _morton_order(p: np.ndarray, box, bits: int = 20) -> np.ndarray:
    """Host: the permutation sorting points along a Z-order (Morton) curve, for locality."""
    lo = np.array([box[0], box[2]])
    span = max(box[1] - box[0], box[3] - box[2])
    s = np.clip((p - lo) / span * (2**bits - 1), 0, 2**bits - 1).astype(np.uint64)

    def spread(v):
        v = (v | (v << np.uint64(16))) & np.uint64(0x0000FFFF0000FFFF)
        v = (v | (v << np.uint64(8))) & np.uint64(0x00FF00FF00FF00FF)
        v = (v | (v << np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
        v = (v | (v << np.uint64(2))) & np.uint64(0x3333333333333333)
        v = (v | (v << np.uint64(1))) & np.uint64(0x5555555555555555)
        return v

    return np.argsort(spread(s[:, 0]) | (spread(s[:, 1]) << np.uint64(1)), kind="stable")


def _knn_bars(p: Float[np.ndarray, "n 2"], knn: int) -> tuple[Int[np.ndarray, " n1"], Int[np.ndarray, " b"]]:
    """Host: each vertex's bars to its ``knn`` nearest neighbours, as CSR (indptr, idx)."""
    _, nb = cKDTree(p, balanced_tree=False, compact_nodes=False).query(p, k=knn + 1, workers=-1)
    n = len(p)
    return np.arange(0, n * knn + 1, knn, dtype=np.int64), np.ascontiguousarray(nb[:, 1:], dtype=np.int64).reshape(-1)


def _edge_bars(tri: Int[np.ndarray, "m 3"], nbr: Int[np.ndarray, "m 3"], n: int) -> tuple[Int[np.ndarray, " n1"], Int[np.ndarray, " b"]]:
    """Host: each vertex's bars along the triangles' edges (``nbr``: `_lawson.neighbours`), both directions, as CSR."""
    return edge_csr(mesh_edges(tri, nbr), n)


# The nearest-neighbour bars are re-queried when 1% of the vertices have moved ttol since
# the last query, not the first one: a few vertices beside the curve and box vertices keep
# moving 0.07 h a step. Measured on model2 at 1.4e5 triangles: 6 queries instead of 11 in
# the 50 steps, q mean 0.969 instead of 0.966, f1 0.039 instead of 0.042 (at 0.999: 8, 0.968).
KNN_REBUILD_SHARE = 0.01


# Fewer points than this go to Qhull: it takes 0.4 s at 5e4 (7 us a point, against 0.9 us
# for the compiled insertion), less than compiling the insertion (3.5 s, once per install).
INSERT_MIN_POINTS = 50_000


def _delaunay_of(p, previous, box, tol) -> tuple[Int[np.ndarray, "m 3"], Int[np.ndarray, "m 3"]]:
    """Host: the Delaunay triangles of ``p`` and their neighbours (`_lawson`): the flip
    repair of ``previous`` (a triangulation of the same points before they moved, and its
    neighbours, or None) where it is valid, else a fresh one (`_fresh_delaunay`).

    A vertex clipped onto a box side flattens the triangle it made with two side vertices;
    that triangle goes first (Qhull's triangulation drops it too)."""
    if previous is None:
        return _fresh_delaunay(p, box)
    side = np.zeros(len(p), np.uint8)  # a bit per box side the vertex lies on
    for bit, (c, v) in enumerate(((0, box[0]), (0, box[1]), (1, box[2]), (1, box[3]))):
        side |= (np.abs(p[:, c] - v) < tol).astype(np.uint8) << bit
    tri, nbr = previous
    s3 = side[tri]  # (m, 3)
    flat = (s3[:, 0] & s3[:, 1] & s3[:, 2]) != 0
    # the same triangles keep their neighbours: no new table unless one goes
    out = repair(p, tri[~flat], with_neighbours=True, nbr=None if flat.any() else nbr)
    return _fresh_delaunay(p, box) if out is None else out


def _qhull(p: Float[np.ndarray, "n 2"]) -> tuple[Int[np.ndarray, "m 3"], Int[np.ndarray, "m 3"]]:
    tri = triangulate(p)
    return tri, neighbours(tri, len(p))


def _fresh_delaunay(p: Float[np.ndarray, "n 2"], box: Box) -> tuple[Int[np.ndarray, "m 3"], Int[np.ndarray, "m 3"]]:
    """Host: the Delaunay triangles of ``p`` by compiled insertion (`_lawson`) from
    `INSERT_MIN_POINTS` points on, checked by a flip repair (which also refuses a flat
    triangle) and by covering the box; else Qhull's. With their neighbours."""
    if len(p) < INSERT_MIN_POINTS:
        return _qhull(p)
    tri = insert_delaunay(p)
    out = None if tri is None else repair(p, tri, with_neighbours=True)
    area = (box[1] - box[0]) * (box[3] - box[2])
    if out is None or not np.isclose(signed_areas_host(p, out[0]).sum(), area, rtol=1e-9, atol=0.0):
        return _qhull(p)
    return out


def _distmesh(
    p: Float[np.ndarray, "n 2"], pinned: Bool[np.ndarray, " n"], hfun, box: Box,
    iterations: int, polish: int, knn: int, ttol: float, report,
) -> tuple[Float[np.ndarray, "n 2"], tuple[Int[np.ndarray, "m 3"], Int[np.ndarray, "m 3"]] | None, Float[np.ndarray, "n 2"]]:
    """DistMesh (Persson & Strang 2004) on ``p (n, 2)``: first on k-nearest-neighbour bars
    (a KD-tree query is much cheaper than a Delaunay), then on the Delaunay edges,
    re-building the bars when a vertex (kNN: 1% of them) has moved more than ttol of its
    spacing since the last build (a Delaunay after the first one: a flip repair of the last).
    ``report(it, total, move, nrebuild)`` or None hears of each step.

    Returns the points, the last Delaunay triangles with their neighbours (None if none
    was made) and the points they were made from.
    """
    xmin, xmax, zmin, zmax = box
    tol = 1e-9 * max(xmax - xmin, zmax - zmin)
    plast = p
    nrebuild = 0
    last = None
    total = iterations + polish
    rebuild = True
    for it in range(total):
        delaunay_phase = it >= iterations
        hp = hfun(p)
        if rebuild or it == iterations:
            if delaunay_phase:
                last = _delaunay_of(p, last, box, tol)
                indptr, idx = _edge_bars(*last, len(p))
            else:
                indptr, idx = _knn_bars(p, knn)
            plast = p
            nrebuild += 1
        p, move, far = bar_step(p, hp, indptr, idx, pinned, box, tol, plast, ttol)
        rebuild = far > (0 if delaunay_phase else KNN_REBUILD_SHARE * len(p))
        if report is not None:
            report(it + 1, total, move, nrebuild)
    return p, last, plast


def _finish(
    p: Float[np.ndarray, "n 2"], pinned: Bool[np.ndarray, " n"], last: tuple[Int[np.ndarray, "m 3"], Int[np.ndarray, "m 3"]] | None,
    plast: Float[np.ndarray, "n 2"], hfun, box: Box,
) -> tuple[Float[np.ndarray, "n2 2"], Int[np.ndarray, "m2 3"], Bool[np.ndarray, " n2"]]:
    """The final triangles of the smoothed points: crowded side points dropped, the
    Delaunay triangles where the points moved since the last ones, unused vertices removed."""
    xmin, xmax, zmin, zmax = box
    tol = 1e-9 * max(xmax - xmin, zmax - zmin)
    # An interior point that the smoother pressed against a box side would make a sliver
    # with the side points there: drop it.
    dside = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - zmin, zmax - p[:, 1]])
    crowd = (dside > tol) & (dside < 0.3 * hfun(p)) & ~pinned
    if last is None or np.any(p != plast):
        last = _delaunay_of(p, last, box, tol)
    tri = last[0]
    if crowd.any():  # they are left unused, and go below
        tri = remove_vertices(p, tri, crowd)
        if tri is None:
            tri = triangulate(p[~crowd])
            p, pinned = p[~crowd], pinned[~crowd]
    used = np.zeros(len(p), bool)
    used[tri.ravel()] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        p, pinned = p[used], pinned[used]
        tri = remap[tri]
    return p, tri, pinned


def size_adapted_mesh(
    size_fn: Callable[[np.ndarray], np.ndarray],
    box: tuple[float, float, float, float],
    *,
    seed: int = 0,
    iterations: int = 50,
    polish: int = 15,
    knn: int = 6,
    ttol: float = 0.25,
    curves=(),
    progress: ProgressFn | logging.Logger | None = None,
    return_pinned: bool = False,
):
    """Host: a size-adapted triangulation of the box ``(xmin, xmax, zmin, zmax)`` (thesis 5-1).

    ``size_fn(points (n, 2)) -> (n,)`` gives the target inscribed-circle diameter scl at
    each point (metres, eq. 5-1). Returns ``points (n, 2) float64`` and counter-clockwise
    ``triangles (m, 3) int32`` (and ``pinned (n,)`` bool, the curve points, with
    ``return_pinned``); the box-boundary vertices lie exactly on the box sides. The
    result depends only on the inputs and ``seed``.

    ``iterations`` DistMesh steps run on k-nearest-neighbour bars (``knn`` neighbours,
    re-queried when 1% of the vertices have moved ``ttol`` of their spacing), then
    ``polish`` steps on the Delaunay edges (re-triangulated when a vertex has); a final
    Delaunay gives the triangles (after the first Qhull one, each is a flip repair of the
    last, see `_delaunay`). ``curves`` (Curve objects) get vertices along them at the local spacing,
    held still while the others settle, with no other vertex within about h/2 of them:
    the start is then close to conforming. ``progress(stage, i, n, info)`` (or a
    ``logging.Logger``, at INFO) hears of the stages "points", "smooth" (each step) and
    "done"; None is quiet.
    """
    report = reporter(progress, "initial mesh")
    box = tuple(float(v) for v in box)
    xmin, xmax, zmin, zmax = box
    if not (xmax > xmin and zmax > zmin):
        raise MeshoptError(f"box must be (xmin, xmax, zmin, zmax) with xmax > xmin and zmax > zmin, got {box}")
    t0 = time.perf_counter()

    def hfun(pts):
        return SQRT3 * np.asarray(size_fn(pts), dtype=np.float64)

    pb, pc, pin = seed_points(box, hfun, np.random.default_rng(seed), curves)
    p = np.concatenate([pb, pc, pin])
    pinned = np.zeros(len(p), bool)
    pinned[len(pb) : len(pb) + len(pc)] = True
    report("points", 0, iterations, {"points": len(p), "boundary": len(pb), "seconds": time.perf_counter() - t0})

    def step(i, total, move, nrebuild):
        report("smooth", i, total, {"move": move, "rebuilds": nrebuild, "seconds": time.perf_counter() - t0})

    # Z-order first, for memory locality in the bar sums and the KD-tree
    order = _morton_order(p, box)
    p, pinned = p[order], pinned[order]
    p, last, plast = _distmesh(p, pinned, hfun, box, iterations, polish, knn, ttol, step if progress is not None else None)
    p, tri, pinned = _finish(p, pinned, last, plast, hfun, box)
    total = iterations + polish
    report("done", total, total, {"points": len(p), "triangles": len(tri), "seconds": time.perf_counter() - t0})
    if return_pinned:
        return p, tri.astype(np.int32), pinned
    return p, tri.astype(np.int32)


def _checked_inputs(model, curves, scaleref, size, options) -> tuple[SizeField, tuple[Curve, ...], Curve]:
    """The size field, the curves as a tuple and the domain; MeshoptError on bad input."""
    if not isinstance(model, VelocityModel):
        raise MeshoptError(f"model must be a VelocityModel, got {type(model).__name__}")
    if (scaleref is None) == (size is None):
        raise MeshoptError("give exactly one of scaleref=... (eq. 5-1) or size=SizeField(...)")
    if scaleref is not None and not (np.isfinite(scaleref) and scaleref > 0):
        raise MeshoptError(f"scaleref must be a positive number of metres, got {scaleref!r}")
    if size is not None and not isinstance(size, SizeField):
        raise MeshoptError(f"size must be a SizeField, got {type(size).__name__}")
    if not isinstance(options, InitialMeshOptions):
        raise MeshoptError(f"options must be an InitialMeshOptions, got {type(options).__name__}")
    curves = as_curves(curves)
    domain = domain_curve(curves)
    for c in curves:
        c.check_inside(model)
    field = size if size is not None else size_field(model, scaleref=scaleref)
    return field, curves, domain


def _padded_box(domain: Curve, field: SizeField, padding: float | None, layer: float = 0.0) -> Box:
    """The domain's bounding box grown by ``padding`` metres on every side; None: twice
    the largest scl over the bounding box, room for the vertices to move, plus the width
    ``layer`` of an absorbing layer kept around the domain."""
    lo = domain.points.min(axis=0)
    hi = domain.points.max(axis=0)
    if padding is None:
        g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 201), np.linspace(lo[1], hi[1], 201)), -1).reshape(-1, 2)
        padding = 2.0 * float(field.sample(g).max()) + layer
    return (float(lo[0] - padding), float(hi[0] + padding), float(lo[1] - padding), float(hi[1] + padding))


def initial_mesh(
    model: VelocityModel,
    curves: Curve | tuple[Curve, ...] | list[Curve],
    *,
    scaleref: float | None = None,
    size: SizeField | None = None,
    options: InitialMeshOptions = InitialMeshOptions(),
    progress: ProgressFn | logging.Logger | None = None,
) -> Mesh:
    """Host: the initial size-adapted mesh of the padded box around the domain (thesis 5-1).

    Args:
        model: the `VelocityModel`; every curve must lie inside it.
        curves: a `Curve` or a sequence of them; the first closed one is the domain.
        scaleref: scl = scaleref * vp / 1500 (eq. 5-1), metres; or
        size: a ready `SizeField` (scl, the target inscribed diameter) instead. Outside
            its grid scl is the nearest value (the thesis's extension).
        options: `InitialMeshOptions`: padding, seed, the DistMesh steps (`iterations`,
            `delaunay_iterations`, see `size_adapted_mesh`), `on_curves` (default True,
            the main job's start: vertices along every curve, fixed like the box sides;
            False is the thesis's start, MESH2D without the curves), and the triangle
            count limit (`max_triangles`, `allow_large`; `check_triangle_count`).
        progress: None (quiet), a callback ``progress(stage, i, n, info)`` or a logger.

    Returns:
        a `Mesh` with counter-clockwise triangles, sorted along a Hilbert curve, and
        ``fixed`` marking the vertices on the box sides and the curves (stage 1 keeps
        them still).

    To use a mesh made elsewhere (Gmsh, Triangle, ...) instead, build it with
    ``Mesh.from_file(path)`` or ``Mesh(points, triangles, fixed, orient=True)``.
    """
    field, curves, domain = _checked_inputs(model, curves, scaleref, size, options)
    box = _padded_box(domain, field, options.padding, options.absorbing_width)
    corners = np.array([[box[0], box[2]], [box[1], box[2]], [box[1], box[3]], [box[0], box[3]]])
    expected = expected_triangles(field, corners)
    check_triangle_count(expected, limit=options.max_triangles, allow_large=options.allow_large)

    # the field's own doubles, from the compiled sampler (14 -> 1.5 ms a step at 5e5 vertices)
    sample = functools.partial(bilinear, field.values, field.origin, field.spacing)
    points, triangles, pinned = size_adapted_mesh(
        sample, box, seed=options.seed, iterations=options.iterations, polish=options.delaunay_iterations,
        progress=progress, curves=curves if options.on_curves else (), return_pinned=True,
    )
    tol = 1e-9 * max(box[1] - box[0], box[3] - box[2])
    fixed = (
        (np.abs(points[:, 0] - box[0]) < tol)
        | (np.abs(points[:, 0] - box[1]) < tol)
        | (np.abs(points[:, 1] - box[2]) < tol)
        | (np.abs(points[:, 1] - box[3]) < tol)
        | pinned
    )
    mesh, _, _ = Mesh(points, triangles, fixed).reorder()
    return mesh
