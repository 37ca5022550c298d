"""The initial size-adapted triangulation of the padded box (the MESH2D step), on the host.

Thesis 5-1 starts the optimisation from a MESH2D mesh of the extended domain whose
element sizes already follow ``scl`` (eq. 5-1); chapter 6 reports that a plain Delaunay
mesh without the size field made the optimisation much harder. This module builds that
mesh with NumPy and SciPy only:

1. interior points: a hexagonal lattice at the finest spacing, thinned to the target
   density ``1 / h(x)^2`` by ordered dithering (a Bayer threshold matrix on the lattice
   indices, shifted by the seed), which keeps the survivors locally regular instead of
   random; points within half a spacing of the box are dropped;
2. box-boundary points on the four sides at the local spacing (equal steps of
   ``integral ds / h``), corners included;
3. ``scipy.spatial.Delaunay``, then DistMesh spring smoothing (Persson & Strang 2004,
   "A simple mesh generator in MATLAB", SIAM Review 46): repulsive bar forces towards
   ``L0 = h(midpoint) * Fscale * sqrt(sum L^2 / sum h^2)``, side vertices sliding along
   their side, corners fixed, re-triangulation only when a vertex has moved a set
   fraction of its spacing since the last one;
4. a final Delaunay, degenerate triangles removed, every triangle counter-clockwise.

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
from scipy.spatial import Delaunay, cKDTree

from ._mesh import signed_areas_host
from ._progress import ProgressFn, reporter

__all__ = ["initial_mesh", "size_adapted_mesh"]

SQRT3 = float(np.sqrt(3.0))

def _reporter(progress: ProgressFn | logging.Logger | None) -> ProgressFn:
    return reporter(progress, "initial mesh")


def _bayer(k: int) -> np.ndarray:
    """Host: the 2^k x 2^k Bayer ordered-dither matrix, thresholds in (0, 1)."""
    m = np.zeros((1, 1), dtype=np.int64)
    for _ in range(k):
        m = np.block([[4 * m, 4 * m + 2], [4 * m + 3, 4 * m + 1]])
    return (m + 0.5) / m.size


def _hex_lattice(box, h: float, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Host: points of a hexagonal lattice of spacing h covering box, with integer indices (i, j)."""
    xmin, xmax, zmin, zmax = box
    dz = h * SQRT3 / 2
    nj = int(np.ceil((zmax - zmin) / dz)) + 2
    ni = int(np.ceil((xmax - xmin) / h)) + 2
    j = np.arange(-1, nj)
    i = np.arange(-1, ni)
    I, J = np.meshgrid(i, j)
    x = xmin + (I + 0.5 * (J % 2) + shift[0]) * h
    z = zmin + (J + shift[1]) * dz
    keep = (x > xmin) & (x < xmax) & (z > zmin) & (z < zmax)
    return np.column_stack([x[keep], z[keep]]), I[keep], J[keep]


def _side_points(a: np.ndarray, b: np.ndarray, hfun, nsamp: int = 4097) -> np.ndarray:
    """Host: points from a to b (both included) spaced by the local h, in equal steps of integral ds/h."""
    t = np.linspace(0.0, 1.0, nsamp)
    pts = a[None, :] + t[:, None] * (b - a)[None, :]
    length = float(np.linalg.norm(b - a))
    w = 1.0 / hfun(pts)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t) * length)])
    nseg = max(1, int(round(cum[-1])))
    ts = np.interp(np.linspace(0.0, cum[-1], nseg + 1), cum, t)
    ts[0], ts[-1] = 0.0, 1.0
    return a[None, :] + ts[:, None] * (b - a)[None, :]


def _boundary_points(box, hfun) -> np.ndarray:
    """Host: box-boundary points on the four sides, corners once each, counter-clockwise."""
    xmin, xmax, zmin, zmax = box
    c = np.array([[xmin, zmin], [xmax, zmin], [xmax, zmax], [xmin, zmax]], dtype=np.float64)
    sides = [_side_points(c[k], c[(k + 1) % 4], hfun)[:-1] for k in range(4)]
    return np.concatenate(sides)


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


def _with_stops(pts: np.ndarray, extra: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert the points ``extra`` that lie on the polyline ``pts`` as vertices (host).
    Returns the new polyline and the indices of the inserted (or matched) vertices."""
    out, idx = pts, []
    for q in np.asarray(extra).reshape(-1, 2):
        a, b = out[:-1], out[1:]
        ab = b - a
        t = np.clip(np.sum((q - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-300), 0.0, 1.0)
        d = np.linalg.norm(a + t[:, None] * ab - q, axis=1)
        k = int(np.argmin(d))
        if d[k] > tol:
            continue
        if t[k] <= 0.0 or np.linalg.norm(out[k] - q) <= tol:
            idx.append(k)
        elif t[k] >= 1.0 or np.linalg.norm(out[k + 1] - q) <= tol:
            idx.append(k + 1)
        else:
            out = np.insert(out, k + 1, q, axis=0)
            idx = [i + 1 if i > k else i for i in idx] + [k + 1]
    return out, np.asarray(idx, dtype=np.int64)


def _junctions(curves, i: int) -> np.ndarray:
    """Where the other curves cross or end on curve ``i`` (host)."""
    from ._conform import _intersections, _loop_points

    mine = _loop_points(curves[i])
    out = [_intersections(mine, _loop_points(c)) for j, c in enumerate(curves) if j != i]
    return np.vstack(out) if out else np.zeros((0, 2))


def _curve_points(curve, hfun, box, junctions=None) -> np.ndarray:
    """Host: points along a polyline at the local spacing h (integral of ds/h in equal
    steps between its corners and the ``junctions`` on it, where other curves meet it),
    inside the box. Closed curves are walked round once."""
    from ._curves import Curve

    pts = np.vstack([curve.points, curve.points[:1]]) if curve.closed else curve.points
    # Curve.corners gives vertex indices (not a mask): every corner is a stop, so a vertex
    # is seeded on it.
    keep = curve.corners() if isinstance(curve, Curve) and len(curve.points) > 2 else np.zeros(0, np.int64)
    if junctions is not None and len(junctions):
        # Indices shift as junction vertices go in: mark the corners by position first.
        corner_xy = pts[keep]
        pts, at_junction = _with_stops(pts, junctions, 1e-9 * float(np.ptp(pts, axis=0).max() + 1.0))
        keep = np.r_[_with_stops(pts, corner_xy, 0.0)[1], at_junction].astype(np.int64)
    stops = np.unique(np.r_[0, keep, len(pts) - 1])
    out = []
    for a, b in zip(stops[:-1], stops[1:]):
        piece = pts[a : b + 1]
        seg = np.linalg.norm(np.diff(piece, axis=0), axis=1)
        arc = np.r_[0.0, np.cumsum(seg)]
        dense_s = np.linspace(0.0, arc[-1], max(64, 8 * len(piece)))
        dense = np.c_[np.interp(dense_s, arc, piece[:, 0]), np.interp(dense_s, arc, piece[:, 1])]
        w = 1.0 / hfun(dense)
        cum = np.r_[0.0, np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(dense_s))]
        nseg = max(1, int(round(cum[-1])))
        s = np.interp(np.linspace(0.0, cum[-1], nseg + 1), cum, dense_s)
        out.append(np.c_[np.interp(s, arc, piece[:, 0]), np.interp(s, arc, piece[:, 1])][:-1])
    if not curve.closed:
        out.append(pts[-1:])
    q = np.concatenate(out)
    xmin, xmax, zmin, zmax = box
    inside = (q[:, 0] > xmin) & (q[:, 0] < xmax) & (q[:, 1] > zmin) & (q[:, 1] < zmax)
    return q[inside]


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
    """Host: a size-adapted triangulation of the box ``(xmin, xmax, zmin, zmax)``.

    ``size_fn(points (n, 2)) -> (n,)`` gives the target inscribed-circle diameter scl at
    each point (metres). Returns ``points (n, 2) float64`` and counter-clockwise
    ``triangles (m, 3) int32``; the box-boundary vertices lie exactly on the box sides.
    The result depends only on the inputs and ``seed``.

    ``iterations`` DistMesh steps run on k-nearest-neighbour bars (``knn`` neighbours,
    re-queried when a vertex has moved ``ttol`` of its spacing), then ``polish`` steps on
    the Delaunay edges (re-triangulated on the same rule); a final Delaunay gives the
    triangles. ``curves`` (Curve objects) get vertices along them at the local spacing,
    held still while the others settle, with no other vertex within about h/2 of them:
    the start is then close to conforming. ``progress(stage, i, n, info)`` (or a
    ``logging.Logger``, at INFO) hears
    of the stages "points", "smooth" (each step) and "done"; None is quiet.
    """
    report = _reporter(progress)
    box = tuple(float(v) for v in box)
    xmin, xmax, zmin, zmax = box
    if not (xmax > xmin and zmax > zmin):
        raise ValueError(f"box must be (xmin, xmax, zmin, zmax) with xmax > xmin and zmax > zmin, got {box}")
    t0 = time.perf_counter()

    def hfun(pts):
        h = SQRT3 * np.asarray(size_fn(pts), dtype=np.float64)
        return h

    # the finest spacing: a grid sample, then refined on the lattice itself
    g = np.stack(np.meshgrid(np.linspace(xmin, xmax, 257), np.linspace(zmin, zmax, 257)), -1).reshape(-1, 2)
    hg = hfun(g)
    if not np.all(np.isfinite(hg)) or np.any(hg <= 0):
        raise ValueError("size_fn must return finite positive sizes over the box")
    rng = np.random.default_rng(seed)
    shift = rng.random(2)
    hl = float(hg.min())
    for _ in range(4):
        lat, I, J = _hex_lattice(box, hl, shift)
        hp = hfun(lat)
        if hp.min() >= hl * 0.999:
            break
        hl = float(hp.min())
    k = 4
    bay = _bayer(k)
    off = rng.integers(0, 2**k, size=2)
    thr = bay[(I + off[0]) % 2**k, (J + off[1]) % 2**k]
    keep = thr < (hl / hp) ** 2
    pin, hin = lat[keep], hp[keep]
    # keep interior points off the box by about half a lattice row
    dist = np.minimum.reduce([pin[:, 0] - xmin, xmax - pin[:, 0], pin[:, 1] - zmin, zmax - pin[:, 1]])
    ok = dist > 0.45 * hin
    pin = pin[ok]
    pb = _boundary_points(box, hfun)
    pc = (
        np.concatenate([_curve_points(c, hfun, box, _junctions(curves, i)) for i, c in enumerate(curves)])
        if len(curves)
        else np.zeros((0, 2))
    )
    if len(pc):
        # Curve points too close to the box or to each other (where curves meet) go.
        hc = hfun(pc)
        dbox = np.minimum.reduce([pc[:, 0] - xmin, xmax - pc[:, 0], pc[:, 1] - zmin, zmax - pc[:, 1]])
        pc, hc = pc[dbox > 0.45 * hc], hc[dbox > 0.45 * hc]
        keep_c = np.ones(len(pc), bool)
        for i, j in sorted(cKDTree(pc).query_pairs(0.3 * float(hc.min()))):
            if keep_c[i] and np.linalg.norm(pc[i] - pc[j]) < 0.3 * min(hc[i], hc[j]):
                keep_c[j] = False
        pc = pc[keep_c]
        near, _ = cKDTree(pc).query(pin, k=1)
        pin = pin[near > 0.5 * hfun(pin)]
    p = np.concatenate([pb, pc, pin])
    n = len(p)
    pinned = np.zeros(n, bool)
    pinned[len(pb) : len(pb) + len(pc)] = True
    report("points", 0, iterations, {"points": n, "boundary": len(pb), "seconds": time.perf_counter() - t0})

    # DistMesh (Persson & Strang 2004): first on k-nearest-neighbour bars (a KD-tree query
    # is much cheaper than a Delaunay), then on the Delaunay edges, re-triangulating only
    # when a vertex has moved more than ttol of its spacing since the last triangulation
    order = _morton_order(p, box)
    p, pinned = p[order], pinned[order]
    span = np.array([xmax - xmin, zmax - zmin])
    lo = np.array([xmin, zmin])
    tol = 1e-9 * span.max()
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
        if progress is not None:
            report("smooth", it + 1, total, {"move": move, "rebuilds": nrebuild, "seconds": time.perf_counter() - t0})
    # An interior point that the smoother pressed against a box side would make a sliver
    # with the side points there: drop it.
    dside = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - zmin, zmax - p[:, 1]])
    crowd = (dside > tol) & (dside < 0.3 * hfun(p)) & ~pinned
    if crowd.any():
        p, pinned = p[~crowd], pinned[~crowd]
        n = len(p)
        tri = None
    if tri is None or len(p) != len(plast) or np.any(p != plast):
        tri, _ = _triangulate(p)
    used = np.zeros(n, bool)
    used[tri.ravel()] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        p, pinned = p[used], pinned[used]
        tri = remap[tri]
    report("done", total, total, {"points": len(p), "triangles": len(tri), "seconds": time.perf_counter() - t0})
    if return_pinned:
        return p, tri.astype(np.int32), pinned
    return p, tri.astype(np.int32)


def _domain_curve(curves):
    """Host: the curves as a tuple and the first closed one (the domain)."""
    from ._curves import Curve

    if isinstance(curves, Curve):
        curves = (curves,)
    curves = tuple(curves)
    for c in curves:
        if not isinstance(c, Curve):
            raise ValueError(f"curves must be Curve objects, got {type(c).__name__}")
    closed = [c for c in curves if c.closed]
    if not closed:
        raise ValueError(
            f"no closed domain curve among the {len(curves)} curves given; the first closed curve "
            "(Curve(points, closed=True)) bounds the domain the initial mesh must cover"
        )
    return curves, closed[0]


def initial_mesh(
    model,
    curves,
    *,
    scaleref: float | None = None,
    size=None,
    padding: float | None = None,
    seed: int = 0,
    iterations: int = 50,
    polish: int = 15,
    progress: ProgressFn | logging.Logger | None = None,
    limit: float = 2e6,
    allow_large: bool = False,
    on_curves: bool = False,
):
    """Host: the initial size-adapted mesh of the padded box around the domain (thesis 5-1).

    Args:
        model: the `VelocityModel`; every curve must lie inside it.
        curves: a `Curve` or a sequence of them; the first closed one is the domain.
        scaleref: scl = scaleref * vp / 1500 (eq. 5-1), metres; or
        size: a ready `SizeField` (scl, the target inscribed diameter) instead.
        padding: metres added on every side of the domain's bounding box; default
            2 * the largest scl over that bounding box, so the domain stays inside the mesh
            while the optimiser moves vertices. Outside the size field's grid scl is the
            nearest value (the thesis's extension).
        seed: the result is a deterministic function of the inputs and the seed.
        iterations, polish: DistMesh steps, see `size_adapted_mesh`.
        progress: None (quiet), a callback ``progress(stage, i, n, info)`` or a logger.
        limit, allow_large: refuse more than about `limit` expected triangles
            (`check_triangle_count`) unless `allow_large`.
        on_curves: also put vertices along every curve at the local spacing (fixed, like
            the box sides). False is the thesis's start (MESH2D without the curves).

    Returns:
        a `Mesh` with counter-clockwise triangles, sorted along a Hilbert curve, and
        ``fixed`` marking the vertices on the box sides (stage 1 keeps them still).

    To use a mesh made elsewhere (Gmsh, Triangle, ...) instead, build it with
    ``Mesh.from_file(path)`` or ``Mesh(points, triangles, fixed, orient=True)``.
    """
    from ._mesh import Mesh
    from ._sizing import SizeField, VelocityModel, check_triangle_count, expected_triangles, size_field

    if not isinstance(model, VelocityModel):
        raise ValueError(f"model must be a VelocityModel, got {type(model).__name__}")
    if (scaleref is None) == (size is None):
        raise ValueError("give exactly one of scaleref=... (eq. 5-1) or size=SizeField(...)")
    if scaleref is not None and not (np.isfinite(scaleref) and scaleref > 0):
        raise ValueError(f"scaleref must be a positive number of metres, got {scaleref!r}")
    if size is not None and not isinstance(size, SizeField):
        raise ValueError(f"size must be a SizeField, got {type(size).__name__}")
    if padding is not None and not (np.isfinite(padding) and padding >= 0):
        raise ValueError(f"padding must be a non-negative number of metres, got {padding!r}")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    curves, domain = _domain_curve(curves)
    for c in curves:
        c.check_inside(model)
    field = size if size is not None else size_field(model, scaleref=scaleref)

    lo = domain.points.min(axis=0)
    hi = domain.points.max(axis=0)
    if padding is None:
        g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 201), np.linspace(lo[1], hi[1], 201)), -1).reshape(-1, 2)
        padding = 2.0 * float(field.sample(g).max())
    box = (float(lo[0] - padding), float(hi[0] + padding), float(lo[1] - padding), float(hi[1] + padding))
    corners = np.array([[box[0], box[2]], [box[1], box[2]], [box[1], box[3]], [box[0], box[3]]])
    expected = expected_triangles(field, corners)
    check_triangle_count(expected, limit=limit, allow_large=allow_large)

    points, triangles, pinned = size_adapted_mesh(
        field.sample, box, seed=int(seed), iterations=iterations, polish=polish, progress=progress,
        curves=curves if on_curves else (), return_pinned=True,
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
