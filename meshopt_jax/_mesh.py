"""Mesh: the one plain data type (points, triangles, fixed mask) everything reads and writes.

Host code (NumPy; from 2e4 triangles the edges, areas and q from the compiled loops of
`_triangle_measures`), apart from the pytree registration that lets a Mesh pass through
``jax.jit``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np
from jaxtyping import Bool, Float, Int

from ._errors import MeshoptError

__all__ = [
    "Mesh",
    "interior_edges",
    "triangle_neighbours",
    "vertex_triangles",
    "signed_areas_host",
    "radius_ratios_host",
    "angle_deficits",
    "hilbert_index",
]


# --------------------------------------------------------------------------- connectivity
# The one implementation of triangle adjacency. Mesh caches each on the (immutable) mesh
# object; flips and collapses, which change a triangle array in a loop, call these on it.


# From this many triangles the interior edges, areas and q come from `_triangle_measures`
# (imported then: it loads Numba); 1.4e6 triangles' q take 0.12 s there, 0.45 s in NumPy.
_COMPILED_MIN = 20_000


def interior_edges(
    triangles: Int[np.ndarray, "m 3"],
) -> tuple[Int[np.ndarray, " e"], Int[np.ndarray, " e"], Int[np.ndarray, " e"], Int[np.ndarray, " e"]]:
    """Each interior edge once: ``(t1, k1, t2, k2)``, triangle t1's edge k1 (from corner k1
    to k1 + 1) is triangle t2's edge k2 (host).

    Sorted by the edge's key ``min * (max_index + 1) + max``, t1 < t2 within an edge. One
    stable sort of the 3m directed edges; an edge of three or more triangles (not a valid
    mesh) gives a pair per consecutive two.
    """
    if len(triangles) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, empty
    if len(triangles) >= _COMPILED_MIN:
        from ._triangle_measures import interior_edges as compiled

        return compiled(triangles)  # the same pairs in the same order (tested)
    a = triangles.reshape(-1)
    b = np.roll(triangles, -1, axis=1).reshape(-1)
    key = np.minimum(a, b).astype(np.int64) * (int(triangles.max()) + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pair = np.flatnonzero(ks[1:] == ks[:-1])
    h1, h2 = order[pair], order[pair + 1]
    return h1 // 3, h1 % 3, h2 // 3, h2 % 3


def triangle_neighbours(triangles: Int[np.ndarray, "m 3"]) -> Int[np.ndarray, "m 3"]:
    """``nbr[t, k]``: the triangle across edge k of t (opposite corner k), or -1 (host).

    Edge k of triangle t runs from corner k+1 to corner k+2 (counter-clockwise in t), which
    is :func:`interior_edges`'s edge k + 1 (from corner k + 1 to k + 2).
    """
    tri = np.asarray(triangles, dtype=np.int64)
    return _neighbours_from(interior_edges(tri), len(tri))


def _neighbours_from(edges: tuple[np.ndarray, ...], m: int) -> Int[np.ndarray, "m 3"]:
    """The neighbour table from :func:`interior_edges`'s pairs: its edge k is opposite corner k + 2."""
    t1, k1, t2, k2 = edges
    nbr = np.full(3 * m, -1, dtype=np.int64)
    nbr[3 * t1 + (k1 + 2) % 3] = t2
    nbr[3 * t2 + (k2 + 2) % 3] = t1
    return nbr.reshape(m, 3)


def vertex_triangles(
    triangles: Int[np.ndarray, "m 3"], n: int
) -> tuple[Int[np.ndarray, " n+1"], Int[np.ndarray, " 3m"]]:
    """CSR vertex -> triangles (host): the triangles of vertex v are
    ``ids[start[v]:start[v + 1]]``, in increasing order; ``n`` is the number of vertices."""
    flat = np.asarray(triangles).ravel()
    order = np.argsort(flat, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n))])
    return start, order // 3


def _corner_coordinates(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x0, x1, x2, z0, z1, z2), each (m,): 1-D gathers, about 4x faster than points[triangles]."""
    x, z = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    i0, i1, i2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    return x[i0], x[i1], x[i2], z[i0], z[i1], z[i2]


def signed_areas_host(
    points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]
) -> Float[np.ndarray, " m"]:
    """Signed triangle areas on the host (eq. 5-2 without the absolute value).

    Positive for counter-clockwise corners in the (x, z) frame. Large arrays go to the
    compiled loop, which gives the same doubles (`_triangle_measures`).
    """
    if len(triangles) >= _COMPILED_MIN:
        from ._triangle_measures import signed_areas

        return signed_areas(points, triangles)
    x0, x1, x2, z0, z1, z2 = _corner_coordinates(np.asarray(points), np.asarray(triangles))
    return 0.5 * ((x1 - x0) * (z2 - z0) - (z1 - z0) * (x2 - x0))


def radius_ratios_host(
    points: Float[np.ndarray, "n 2"], triangles: Int[np.ndarray, "m 3"]
) -> Float[np.ndarray, " m"]:
    """Radius ratio q = 16 s |s| / (P h21 h32 h13) on the host (eqs. 5-3, 5-7, 5-8).

    Negative for an inverted triangle, like ``geometry.radius_ratio``. Large arrays go to
    the compiled loop, which gives the same doubles (`_triangle_measures`).
    """
    if len(triangles) >= _COMPILED_MIN:
        from ._triangle_measures import radius_ratios

        return radius_ratios(points, triangles)
    x0, x1, x2, z0, z1, z2 = _corner_coordinates(np.asarray(points), np.asarray(triangles))
    s = 0.5 * ((x1 - x0) * (z2 - z0) - (z1 - z0) * (x2 - x0))
    h1, h2, h3 = np.hypot(x1 - x0, z1 - z0), np.hypot(x2 - x1, z2 - z1), np.hypot(x0 - x2, z0 - z2)
    return 16.0 * s * np.abs(s) / np.maximum((h1 + h2 + h3) * (h1 * h2 * h3), 1e-300)


def angle_deficits(
    points: Float[np.ndarray, "n 2"],
    triangles: Int[np.ndarray, "m 3"],
    n: int,
    region: Int[np.ndarray, " m"] | None = None,
    n_regions: int = 1,
) -> np.ndarray:
    """Angle sum / 60 degrees minus triangle count at each vertex: how many triangles an
    equilateral mesh would put there beyond the ones ``triangles`` have (host).

    ``(n,)``; with ``region`` (a label < ``n_regions`` per triangle) ``(n, n_regions)``,
    each vertex's triangles counted per region (per side of a curve). Large arrays go to
    the compiled loops, which give the same doubles (`_triangle_measures`).
    """
    if len(triangles) >= _COMPILED_MIN:
        from ._triangle_measures import angle_deficits as compiled

        return compiled(points, triangles, n, region, n_regions)
    n_reg = 1 if region is None else n_regions
    key = np.asarray(triangles, dtype=np.int64) * n_reg + (0 if region is None else region[:, None])
    count = np.bincount(key.ravel(), minlength=n * n_reg).astype(float)
    ang = np.zeros(n * n_reg)
    for k in range(3):
        u = points[triangles[:, (k + 1) % 3]] - points[triangles[:, k]]
        v = points[triangles[:, (k + 2) % 3]] - points[triangles[:, k]]
        cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        ang += np.bincount(key[:, k], np.arctan2(np.abs(cross), np.sum(u * v, axis=1)), minlength=n * n_reg)
    out = ang / (np.pi / 3.0) - count
    return out if region is None else out.reshape(n, n_reg)


def hilbert_index(points: Float[np.ndarray, "n 2"], order: int = 16) -> Int[np.ndarray, " n"]:
    """Position of each point along a Hilbert curve over the points' bounding box (host).

    Vectorised over points; loops over the ``order`` bit levels only.
    """
    pts = np.asarray(points, dtype=np.float64)
    lo = pts.min(axis=0)
    span = np.maximum(pts.max(axis=0) - lo, np.finfo(np.float64).tiny)
    side = 1 << order
    q = np.minimum(((pts - lo) / span * side).astype(np.int64), side - 1)
    x, y = q[:, 0].copy(), q[:, 1].copy()
    d = np.zeros(len(pts), dtype=np.int64)
    s = side >> 1
    while s > 0:
        rx = (x & s) > 0
        ry = (y & s) > 0
        d += s * s * ((3 * rx) ^ ry)
        # Rotate the quadrant so the curve stays continuous.
        flip = ~ry
        swap_and_mirror = flip & rx
        x = np.where(swap_and_mirror, side - 1 - x, x)
        y = np.where(swap_and_mirror, side - 1 - y, y)
        x, y = np.where(flip, y, x), np.where(flip, x, y)
        s >>= 1
    return d


@dataclasses.dataclass(frozen=True, init=False, eq=False)
class Mesh:
    """A 2D triangular mesh.

    Attributes:
        points: ``(n, 2)`` float64 vertex coordinates (x to the right, z = depth downward, metres).
        triangles: ``(m, 3)`` int32 vertex indices, counter-clockwise in the (x, z) frame
            (positive signed area, eq. 5-2).
        fixed: ``(n,)`` bool mask of vertices the optimiser must not move, or ``None``.

    Construction validates the arrays; ``orient=True`` flips clockwise triangles instead
    of refusing them. Zero-area, repeated or out-of-range triangles are always refused.
    """

    points: Float[np.ndarray, "n 2"]
    triangles: Int[np.ndarray, "m 3"]
    fixed: Bool[np.ndarray, " n"] | None

    def __init__(self, points, triangles, fixed=None, *, orient: bool = False):
        pts = np.array(points, dtype=np.float64)
        tri = np.array(triangles)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise MeshoptError(f"points must have shape (n, 2), got {pts.shape}")
        if tri.ndim != 2 or tri.shape[1] != 3:
            raise MeshoptError(f"triangles must have shape (m, 3), got {tri.shape}")
        if tri.size and not np.issubdtype(tri.dtype, np.integer):
            raise MeshoptError(f"triangles must hold integer indices, got dtype {tri.dtype}")
        tri = tri.astype(np.int32)
        bad = ~np.isfinite(pts).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise MeshoptError(
                f"{int(bad.sum())} vertices have NaN or inf coordinates; first is vertex {i} at {pts[i]}"
            )
        out = (tri < 0) | (tri >= len(pts))
        if out.any():
            t = int(np.flatnonzero(out.any(axis=1))[0])
            raise MeshoptError(
                f"triangle {t} {tri[t].tolist()} has a vertex index outside [0, {len(pts) - 1}]"
            )
        same = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
        if same.any():
            t = int(np.flatnonzero(same)[0])
            raise MeshoptError(f"triangle {t} {tri[t].tolist()} repeats a vertex")
        if len(tri) >= _COMPILED_MIN:
            from ._triangle_measures import any_repeated

            check_repeats = any_repeated(tri, len(pts))  # the message below names them
        else:
            check_repeats = len(tri) > 0
        if check_repeats:
            key = np.sort(tri, axis=1).astype(np.int64)
            # One int64 per triangle (exact while n^3 < 2^63, n < 2e6): sorting it is many
            # times faster than np.unique over rows, which the optimiser pays per Mesh.
            n = max(len(pts), 1)
            flat = (key[:, 0] * n + key[:, 1]) * n + key[:, 2] if n < 2_000_000 else None
            if flat is not None:
                srt = np.sort(flat)
                repeated = srt[1:][srt[1:] == srt[:-1]]
            else:
                uniq, counts = np.unique(key, axis=0, return_counts=True)
                repeated = uniq[counts > 1]
            if len(repeated):
                same = flat == repeated[0] if flat is not None else (key == repeated[0]).all(axis=1)
                dup = np.flatnonzero(same)
                raise MeshoptError(
                    f"triangles {dup.tolist()} repeat the vertices {tri[dup[0]].tolist()}"
                )
        area = signed_areas_host(pts, tri)
        scale = np.ptp(pts, axis=0).max() if len(pts) else 1.0
        zero = np.abs(area) <= 1e-14 * max(scale, 1e-300) ** 2
        if zero.any():
            t = int(np.flatnonzero(zero)[0])
            raise MeshoptError(
                f"{int(zero.sum())} triangles have zero area; first is triangle {t} {tri[t].tolist()}"
            )
        cw = area < 0
        if cw.any():
            if orient:
                tri[cw] = tri[cw][:, [0, 2, 1]]
            else:
                t = int(np.flatnonzero(cw)[0])
                raise MeshoptError(
                    f"{int(cw.sum())} triangles are clockwise; first is triangle {t} "
                    f"{tri[t].tolist()} (pass orient=True to flip them)"
                )
        if fixed is not None:
            fixed = np.array(fixed, dtype=bool)
            if fixed.shape != (len(pts),):
                raise MeshoptError(f"fixed must have shape ({len(pts)},), got {fixed.shape}")
            fixed.setflags(write=False)
        pts.setflags(write=False)
        tri.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "triangles", tri)
        object.__setattr__(self, "fixed", fixed)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    # Connectivity depends on the triangles only and the mesh is immutable, so each table
    # is computed on first use and kept on this object (scikit-fem style); it goes with the
    # object, and ``with_points`` hands it on to the moved mesh.
    _CACHES = ("_edges", "_interior_edges", "_neighbours", "_vertex_triangles")

    def _cached(self, name: str, build) -> Any:
        """``build()``, computed once per Mesh object and stored read-only in its ``__dict__``."""
        cached = self.__dict__.get(name)
        if cached is None:
            cached = build()
            for x in cached if isinstance(cached, tuple) else (cached,):
                x.setflags(write=False)
            object.__setattr__(self, name, cached)
        return cached

    def _edge_table(self) -> tuple[Int[np.ndarray, "e 2"], Int[np.ndarray, " e"]]:
        """(unique edges (e, 2) sorted by (i, j), triangles per edge (e,)), cached (host).

        One int64 key i * n + j per edge: np.unique over it is many times faster than
        over rows (2.8 s per call at 1e6 triangles).
        """

        def build():
            n = np.int64(max(self.n_points, 1))
            e = np.sort(self.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1).astype(np.int64)
            keys, counts = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
            return np.stack([keys // n, keys % n], axis=1), counts

        return self._cached("_edges", build)

    def interior_edges(
        self,
    ) -> tuple[Int[np.ndarray, " e"], Int[np.ndarray, " e"], Int[np.ndarray, " e"], Int[np.ndarray, " e"]]:
        """``(t1, k1, t2, k2)``: triangle t1's edge k1 (corner k1 to k1 + 1) is triangle
        t2's edge k2; each interior edge once (module :func:`interior_edges`, cached)."""
        return self._cached("_interior_edges", lambda: interior_edges(self.triangles))

    def neighbours(self) -> Int[np.ndarray, "m 3"]:
        """``(m, 3)`` int64: the triangle across edge k of t (opposite corner k), or -1
        (module :func:`triangle_neighbours`, cached)."""
        return self._cached("_neighbours", lambda: _neighbours_from(self.interior_edges(), self.n_triangles))

    def vertex_triangles(self) -> tuple[Int[np.ndarray, " n+1"], Int[np.ndarray, " 3m"]]:
        """CSR ``(start (n + 1,), ids (3m,))``: vertex v's triangles are
        ``ids[start[v]:start[v + 1]]`` (module :func:`vertex_triangles`, cached)."""
        return self._cached("_vertex_triangles", lambda: vertex_triangles(self.triangles, self.n_points))

    def edges(self) -> Int[np.ndarray, "e 2"]:
        """Unique undirected edges ``(i, j)`` with ``i < j``, sorted (host)."""
        return self._edge_table()[0]

    def boundary_edges(self) -> Int[np.ndarray, "b 2"]:
        """Edges that belong to one triangle only (host)."""
        edges, counts = self._edge_table()
        return edges[counts == 1]

    def boundary_vertices(self) -> Bool[np.ndarray, " n"]:
        """Mask of the vertices on the mesh boundary (host)."""
        mask = np.zeros(self.n_points, dtype=bool)
        mask[self.boundary_edges().ravel()] = True
        return mask

    def with_points(self, points, *, fixed: Any = "keep") -> Mesh:
        """The same connectivity with new vertex positions (validated).

        The connectivity tables already computed on this mesh are handed on, not rebuilt.
        """
        mesh = Mesh(points, self.triangles, self.fixed if isinstance(fixed, str) and fixed == "keep" else fixed)
        if mesh.n_points == self.n_points:  # vertex_triangles depends on n too
            for name in self._CACHES:
                if name in self.__dict__:
                    object.__setattr__(mesh, name, self.__dict__[name])
        return mesh

    def reorder(self) -> tuple[Mesh, Int[np.ndarray, " n"], Int[np.ndarray, " m"]]:
        """Sort vertices and triangles along a Hilbert curve for memory locality (host).

        Returns ``(mesh, point_perm, triangle_perm)``: new vertex ``k`` is old vertex
        ``point_perm[k]`` and new triangle ``k`` is old triangle ``triangle_perm[k]``.
        Each triangle is rotated so that its smallest new index comes first, which keeps
        the orientation.
        """
        point_perm = np.argsort(hilbert_index(self.points), kind="stable")
        inverse = np.empty_like(point_perm)
        inverse[point_perm] = np.arange(len(point_perm))
        tri = inverse[self.triangles]
        shift = np.argmin(tri, axis=1)
        rows = np.arange(len(tri))[:, None]
        tri = tri[rows, (shift[:, None] + np.arange(3)) % 3]
        triangle_perm = np.lexsort((tri[:, 1], tri[:, 0]))
        fixed = None if self.fixed is None else self.fixed[point_perm]
        mesh = Mesh(self.points[point_perm], tri[triangle_perm], fixed)
        return mesh, point_perm, triangle_perm

    @classmethod
    def from_meshio(cls, m, *, orient: bool = True) -> Mesh:
        """A Mesh from a ``meshio.Mesh`` (its triangle cells; z taken from the 2nd column)."""
        tris = [c.data for c in m.cells if c.type == "triangle"]
        if not tris:
            raise MeshoptError("the mesh has no triangle cells")
        return cls(np.asarray(m.points)[:, :2], np.concatenate(tris), orient=orient)

    @classmethod
    def from_file(cls, path, *, orient: bool = True) -> Mesh:
        """Read any meshio-readable file (Gmsh ``.msh``, Triangle, VTU, ...), re-oriented."""
        import meshio

        return cls.from_meshio(meshio.read(path), orient=orient)

    def to_meshio(self):
        import meshio

        return meshio.Mesh(self.points, [("triangle", np.asarray(self.triangles))])


def _flatten(mesh: Mesh):
    return (mesh.points, mesh.triangles, mesh.fixed), None


def _unflatten(_, children) -> Mesh:
    # Skip validation: under a transformation the leaves are tracers or placeholders.
    mesh = object.__new__(Mesh)
    for name, value in zip(("points", "triangles", "fixed"), children):
        object.__setattr__(mesh, name, value)
    return mesh


jax.tree_util.register_pytree_node(Mesh, _flatten, _unflatten)
