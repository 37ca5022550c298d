"""The initial size-adapted triangulation of the padded box (the MESH2D step), on the host.

Thesis 5-1 starts the optimisation from a MESH2D mesh of the extended domain whose
element sizes already follow ``scl`` (eq. 5-1); chapter 6 reports that a plain Delaunay
mesh without the size field made the optimisation much harder. This module builds that
mesh with NumPy and SciPy only:

1. starting points (`_seeding`): a dithered hexagonal lattice at density ``1 / h(x)^2``,
   points on the four box sides at the local spacing, optionally points along the curves;
2. ``scipy.spatial.Delaunay``, then DistMesh spring smoothing (Persson & Strang 2004,
   "A simple mesh generator in MATLAB", SIAM Review 46): repulsive bar forces towards
   ``L0 = h(midpoint) * Fscale * sqrt(sum L^2 / sum h^2)``, side vertices sliding along
   their side, corners fixed, re-triangulation only when a vertex has moved a set
   fraction of its spacing since the last one;
3. a final Delaunay, degenerate triangles removed, every triangle counter-clockwise.

Here ``h = sqrt(3) * scl`` is the edge length of an equilateral triangle whose inscribed
diameter is ``scl``.

Everything here is host code (NumPy/SciPy), vectorised over points and edges.

To start from an existing mesh instead (Gmsh, Triangle, ...), use
``Mesh.from_file(path)`` or ``Mesh(points, triangles, fixed, orient=True)``: both validate
and re-orient the triangles, and the rest of the pipeline accepts any ``Mesh``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.spatial import Delaunay, cKDTree

from ._curves import Curve, as_curves, domain_curve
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


def _distmesh_step(p, hp, src, dst, box, tol, fscale: float = 1.2, deltat: float = 0.2, pinned=None):
    """Host: one DistMesh step on directed bars src -> dst (force applied to src).

    Repulsive bar forces max(L0 - L, 0) with L0 = h * fscale * sqrt(sum L^2 / sum h^2)
    (Persson & Strang 2004); vertices on a box side slide along it, corners stay.
    Returns the new points and the largest move relative to the local spacing.
    """
    xmin, xmax, zmin, zmax = box
    n = len(p)
    bv = p[src] - p[dst]
    L = np.sqrt((bv**2).sum(1))
    hb = 0.5 * (hp[src] + hp[dst])
    L0 = hb * (fscale * np.sqrt((L**2).sum() / (hb**2).sum()))
    F = deltat * np.maximum(L0 - L, 0.0) / L
    d = np.column_stack([np.bincount(src, F * bv[:, 0], n), np.bincount(src, F * bv[:, 1], n)])
    d[(np.abs(p[:, 0] - xmin) < tol) | (np.abs(p[:, 0] - xmax) < tol), 0] = 0.0
    d[(np.abs(p[:, 1] - zmin) < tol) | (np.abs(p[:, 1] - zmax) < tol), 1] = 0.0
    if pinned is not None:
        d[pinned] = 0.0
    new = np.clip(p + d, [xmin, zmin], [xmax, zmax])
    return new, float(np.max(np.sqrt((d**2).sum(1)) / hp))


def _triangulate(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Host: scipy Delaunay -> (counter-clockwise triangles without (near) zero-area ones, unique edges)."""
    d = Delaunay(p)
    simp = d.simplices.astype(np.int64)
    # each edge once: the half-edge opposite vertex v of triangle k, kept where the
    # neighbour across it has a smaller index (or is the outside, -1)
    k, v = np.nonzero(d.neighbors < np.arange(len(simp))[:, None])
    bars = np.column_stack([simp[k, (v + 1) % 3], simp[k, (v + 2) % 3]])
    return _orient_clean(p, simp), bars


def _orient_clean(p: np.ndarray, tri: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    """Host: flip clockwise triangles, drop triangles with area below rtol * (longest edge)^2."""
    s = signed_areas_host(p, tri)
    flip = s < 0
    tri = tri.copy()
    tri[flip] = tri[flip][:, [0, 2, 1]]
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    lmax2 = np.maximum.reduce([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)])
    return tri[np.abs(s) > rtol * lmax2]


def _distmesh(
    p: Float[np.ndarray, "n 2"], pinned: Bool[np.ndarray, " n"], hfun, box: Box,
    iterations: int, polish: int, knn: int, ttol: float, report,
) -> tuple[Float[np.ndarray, "n 2"], Int[np.ndarray, "m 3"] | None, Float[np.ndarray, "n 2"]]:
    """DistMesh (Persson & Strang 2004) on ``p (n, 2)``: first on k-nearest-neighbour bars
    (a KD-tree query is much cheaper than a Delaunay), then on the Delaunay edges,
    re-building the bars only when a vertex has moved more than ttol of its spacing since
    the last build. ``report(it, total, nrebuild)`` or None hears of each step.

    Returns the points, the last Delaunay triangles (None if none was made) and the
    points they were made from.
    """
    xmin, xmax, zmin, zmax = box
    n = len(p)
    tol = 1e-9 * max(xmax - xmin, zmax - zmin)
    plast = np.full_like(p, np.inf)
    hp = hfun(p)
    nrebuild = 0
    tri = None
    total = iterations + polish
    for it in range(total):
        delaunay_phase = it >= iterations
        if delaunay_phase and it == iterations:
            plast = np.full_like(p, np.inf)
        if np.max(np.linalg.norm(p - plast, axis=1) / hp) > ttol:
            if delaunay_phase:
                tri, bars = _triangulate(p)
                src, dst = np.concatenate([bars[:, 0], bars[:, 1]]), np.concatenate([bars[:, 1], bars[:, 0]])
            else:
                _, nb = cKDTree(p, balanced_tree=False, compact_nodes=False).query(p, k=knn + 1, workers=-1)
                src, dst = np.repeat(np.arange(n), knn), nb[:, 1:].ravel()
            plast = p.copy()
            nrebuild += 1
        hp = hfun(p)
        p, move = _distmesh_step(p, hp, src, dst, box, tol, pinned=pinned)
        if report is not None:
            report(it + 1, total, move, nrebuild)
    return p, tri, plast


def _finish(
    p: Float[np.ndarray, "n 2"], pinned: Bool[np.ndarray, " n"], tri: Int[np.ndarray, "m 3"] | None,
    plast: Float[np.ndarray, "n 2"], hfun, box: Box,
) -> tuple[Float[np.ndarray, "n2 2"], Int[np.ndarray, "m2 3"], Bool[np.ndarray, " n2"]]:
    """The final triangles of the smoothed points: crowded side points dropped, a fresh
    Delaunay where the points moved since the last one, unused vertices removed."""
    xmin, xmax, zmin, zmax = box
    tol = 1e-9 * max(xmax - xmin, zmax - zmin)
    # An interior point that the smoother pressed against a box side would make a sliver
    # with the side points there: drop it.
    dside = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - zmin, zmax - p[:, 1]])
    crowd = (dside > tol) & (dside < 0.3 * hfun(p)) & ~pinned
    if crowd.any():
        p, pinned = p[~crowd], pinned[~crowd]
        tri = None
    if tri is None or len(p) != len(plast) or np.any(p != plast):
        tri, _ = _triangulate(p)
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
    re-queried when a vertex has moved ``ttol`` of its spacing), then ``polish`` steps on
    the Delaunay edges (re-triangulated on the same rule); a final Delaunay gives the
    triangles. ``curves`` (Curve objects) get vertices along them at the local spacing,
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
    p, tri, plast = _distmesh(p, pinned, hfun, box, iterations, polish, knn, ttol, step if progress is not None else None)
    p, tri, pinned = _finish(p, pinned, tri, plast, hfun, box)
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

    points, triangles, pinned = size_adapted_mesh(
        field.sample, box, seed=options.seed, iterations=options.iterations, polish=options.delaunay_iterations,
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
