"""Velocity models and the size field scl they prescribe (thesis 5-1, eq. 5-1).

Host code (NumPy) builds and checks grids; `sample_scl` is the one pure JAX function,
used by f1 (eq. 5-5) to read scl at triangle centroids.
"""

from __future__ import annotations

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._errors import MeshoptError
from ._grid import as_points, bilinear_host, check_grid, check_pair, first_index, grid_extent, require_x64

__all__ = [
    "VelocityModel",
    "SizeField",
    "size_field",
    "sample_scl",
    "expected_triangles",
    "check_triangle_count",
    "limit_gradation",
    "EQUILATERAL_AREA_FACTOR",
]

#: area of an equilateral triangle of inscribed diameter d is EQUILATERAL_AREA_FACTOR * d**2
#: (edge a = sqrt(3) d, area = sqrt(3)/4 a^2 = 3 sqrt(3)/4 d^2).
EQUILATERAL_AREA_FACTOR = 3.0 * math.sqrt(3.0) / 4.0


# ----------------------------------------------------------------------------- velocity model


@dataclasses.dataclass(frozen=True, eq=False)
class VelocityModel:
    """A P-wave velocity grid vp[iz, ix] in m/s (host data, NumPy).

    x grows to the right and z is depth, growing downward; node (iz, ix) lies at
    (x0 + ix dx, z0 + iz dz). The array is copied and made read-only. Compared by
    identity (eq=False), as arrays have no single truth value.
    """

    vp: Float[np.ndarray, "nz nx"]
    spacing: tuple[float, float]
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        vp = check_grid(self.vp, "vp")
        bad = vp <= 0
        if bad.any():
            zeros = int((vp == 0).sum())
            hint = (
                f" ({zeros} of them are exactly 0, which some public models use to mark water: "
                "use VelocityModel.from_array(vp, spacing, water_velocity=1500.0) to fill them)"
                if zeros
                else ""
            )
            raise MeshoptError(
                f"vp must be > 0 m/s, but {int(bad.sum())} values are <= 0, first at (iz, ix) = "
                f"{first_index(bad)} with vp = {vp[bad][0]:g}{hint}"
            )
        object.__setattr__(self, "vp", vp)
        object.__setattr__(self, "spacing", check_pair(self.spacing, "spacing (dx, dz)", positive=True))
        object.__setattr__(self, "origin", check_pair(self.origin, "origin (x0, z0)", positive=False))

    @property
    def shape(self) -> tuple[int, int]:
        return self.vp.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, zmin, zmax) of the grid nodes."""
        return grid_extent(self.vp.shape, self.spacing, self.origin)

    def contains(self, points: Float[np.ndarray, "n 2"], tol: float | None = None) -> Bool[np.ndarray, " n"]:
        """Whether each point lies inside the extent, up to `tol` metres (default 1e-9 of the size). Host."""
        pts = as_points(points)
        xmin, xmax, zmin, zmax = self.extent
        if tol is None:
            tol = 1e-9 * max(xmax - xmin, zmax - zmin)
        return (
            (pts[:, 0] >= xmin - tol)
            & (pts[:, 0] <= xmax + tol)
            & (pts[:, 1] >= zmin - tol)
            & (pts[:, 1] <= zmax + tol)
        )

    def sample(self, points: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, " n"]:
        """vp at points by bilinear interpolation, nearest value outside the grid. Host NumPy."""
        return bilinear_host(self.vp, self.origin, self.spacing, as_points(points))

    @classmethod
    def from_array(cls, vp, spacing, origin=(0.0, 0.0), water_velocity: float | None = None) -> VelocityModel:
        """Build from an array; with `water_velocity`, entries exactly 0 (a water marker) get that value."""
        arr = np.array(vp, dtype=np.float64)
        if water_velocity is not None:
            if not (np.isfinite(water_velocity) and water_velocity > 0):
                raise MeshoptError(f"water_velocity must be a positive number of m/s, got {water_velocity!r}")
            arr[arr == 0] = water_velocity
        return cls(arr, spacing, origin)

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike,
        spacing=None,
        origin=(0.0, 0.0),
        *,
        water_velocity: float | None = None,
        transpose: bool = False,
    ) -> VelocityModel:
        """Read .npy, .npz (keys vp, optional spacing and origin) or SEG-Y (.segy/.sgy).

        A .npy array is taken as vp[iz, ix] (`transpose=True` for vp[ix, iz]); `spacing`
        is required for .npy and SEG-Y and overrides the one stored in a .npz (as a non-default
        `origin` does). A SEG-Y
        file holds one trace per x position, samples along depth; segyio (the optional
        extra `segy`) is imported only here.
        """
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower()
        if ext == ".npy":
            vp = np.load(path)
        elif ext == ".npz":
            with np.load(path) as data:
                if "vp" not in data:
                    raise MeshoptError(f"{path}: a .npz velocity file needs a key 'vp', found {sorted(data.files)}")
                vp = data["vp"]
                if spacing is None and "spacing" in data:
                    spacing = tuple(data["spacing"].tolist())
                if "origin" in data and tuple(origin) == (0.0, 0.0):
                    origin = tuple(data["origin"].tolist())
        elif ext in (".segy", ".sgy"):
            try:
                import segyio
            except ImportError as err:  # the optional extra
                raise ImportError(
                    f"reading {path} needs segyio: pip install 'meshopt_jax[segy]'"
                ) from err
            with segyio.open(path, "r", ignore_geometry=True) as f:
                vp = segyio.tools.collect(f.trace[:]).T  # (nsamples=nz, ntraces=nx)
        else:
            raise MeshoptError(f"{path}: unknown velocity file type {ext!r}; use .npy, .npz, .segy or .sgy")
        if spacing is None:
            raise MeshoptError(f"{path}: give spacing=(dx, dz) in metres; the file does not store it")
        vp = np.asarray(vp, dtype=np.float64)
        if transpose:
            vp = vp.T
        return cls.from_array(vp, spacing, origin, water_velocity=water_velocity)


def _model_flatten(model: VelocityModel):
    return (model.vp,), (model.spacing, model.origin)


def _model_unflatten(aux, children) -> VelocityModel:
    # Skip validation (as Mesh does): under a transformation vp is a tracer, a tangent or
    # a placeholder; spacing and origin stay static, vp is the differentiable leaf.
    model = object.__new__(VelocityModel)
    object.__setattr__(model, "vp", children[0])
    object.__setattr__(model, "spacing", aux[0])
    object.__setattr__(model, "origin", aux[1])
    return model


# A pytree, so that relax (issue 19) differentiates with respect to the velocity grid:
# jax.jvp(lambda m: ..., (model,), (dmodel,)) with dmodel a VelocityModel of tangents.
jax.tree_util.register_pytree_node(VelocityModel, _model_flatten, _model_unflatten)


# ----------------------------------------------------------------------------- size field


@dataclasses.dataclass(frozen=True, eq=False)
class SizeField:
    """Target inscribed-circle diameter scl[iz, ix] in metres on a regular grid (host data)."""

    values: Float[np.ndarray, "nz nx"]
    spacing: tuple[float, float]
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        values = check_grid(self.values, "size field values")
        bad = values <= 0
        if bad.any():
            raise MeshoptError(
                f"size field values must be > 0 m, {int(bad.sum())} are not, first at (iz, ix) = {first_index(bad)}"
            )
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "spacing", check_pair(self.spacing, "spacing (dx, dz)", positive=True))
        object.__setattr__(self, "origin", check_pair(self.origin, "origin (x0, z0)", positive=False))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, zmin, zmax) of the grid nodes."""
        return grid_extent(self.values.shape, self.spacing, self.origin)

    def sample(self, points: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, " n"]:
        """scl at points, bilinear; outside the grid the nearest value (the thesis's extension). Host NumPy."""
        return bilinear_host(self.values, self.origin, self.spacing, as_points(points))

    def jax_arrays(self) -> tuple[Float[Array, "nz nx"], Float[Array, "2"], Float[Array, "2"]]:
        """(values, origin, spacing) as float64 JAX arrays, the arguments of `sample_scl`."""
        require_x64("SizeField.jax_arrays")
        return (
            jnp.asarray(self.values, dtype=jnp.float64),
            jnp.asarray(self.origin, dtype=jnp.float64),
            jnp.asarray(self.spacing, dtype=jnp.float64),
        )


def sample_scl(
    values: Float[Array, "nz nx"],
    origin: Float[Array, "2"],
    spacing: Float[Array, "2"],
    points: Float[Array, "n 2"],
    size_gradient: str = "exact",
) -> Float[Array, " n"]:
    """scl at points by bilinear interpolation, clamped outside the grid. Pure JAX.

    Differentiable w.r.t. the points (piecewise bilinear; zero gradient outside the grid,
    where the value is the nearest one). `size_gradient="thesis"` stops the gradient
    through the points: scl is then a constant per triangle, as the thesis assumes after
    eq. 5-5 when deriving g1 (eq. 5-6); "exact" (default) lets it flow.
    """
    if size_gradient == "thesis":
        points = jax.lax.stop_gradient(points)
    elif size_gradient != "exact":
        raise MeshoptError(f"size_gradient must be 'exact' or 'thesis', got {size_gradient!r}")
    nz, nx = values.shape
    fx = jnp.clip((points[:, 0] - origin[0]) / spacing[0], 0.0, nx - 1.0)
    fz = jnp.clip((points[:, 1] - origin[1]) / spacing[1], 0.0, nz - 1.0)
    # the cell index is a constant of the derivative; the fraction carries it
    ix = jnp.minimum(jnp.floor(fx), nx - 2.0)
    iz = jnp.minimum(jnp.floor(fz), nz - 2.0)
    tx = fx - ix
    tz = fz - iz
    ix = jax.lax.stop_gradient(ix).astype(jnp.int32)
    iz = jax.lax.stop_gradient(iz).astype(jnp.int32)
    return (
        values[iz, ix] * (1 - tx) * (1 - tz)
        + values[iz, ix + 1] * tx * (1 - tz)
        + values[iz + 1, ix] * (1 - tx) * tz
        + values[iz + 1, ix + 1] * tx * tz
    )


def limit_gradation(
    values: Float[np.ndarray, "nz nx"], spacing: tuple[float, float], grade: float, max_iter: int | None = None
) -> Float[np.ndarray, "nz nx"]:
    """Lower `values` where needed so that |grad scl| <= grade (host NumPy).

    Gradient limiting as in Persson (2006) and SeismicMesh's `grade`: the result is the
    solution of min(|grad h| - grade, h - h0) = 0, found by vectorised Jacobi sweeps of
    the first-order upwind (Godunov) eikonal update over the whole grid until nothing
    changes; the number of sweeps grows with the grid diameter, each sweep is NumPy array
    work, no Python loop over cells. Values only go down; a field already within the
    bound is returned unchanged.
    """
    if not (np.isfinite(grade) and grade > 0):
        raise MeshoptError(f"grade must be a positive number (size growth per metre), got {grade!r}")
    h = np.array(values, dtype=np.float64)
    dx, dz = spacing
    nz, nx = h.shape
    if max_iter is None:
        max_iter = 4 * (nz + nx) + 10
    gx, gz = grade * dx, grade * dz
    tol = 1e-12 * float(np.max(np.abs(h)))
    for _ in range(max_iter):
        p = np.pad(h, 1, mode="edge")
        a = np.minimum(p[1:-1, :-2], p[1:-1, 2:])  # smaller x neighbour
        b = np.minimum(p[:-2, 1:-1], p[2:, 1:-1])  # smaller z neighbour
        # 1D updates, then the 2D one where both neighbours are upwind: solve
        # ((u-a)/dx)^2 + ((u-b)/dz)^2 = grade^2 for the larger root
        u1 = np.minimum(a + gx, b + gz)
        wx, wz = 1.0 / dx**2, 1.0 / dz**2
        bq = wx * a + wz * b
        disc = bq**2 - (wx + wz) * (wx * a**2 + wz * b**2 - grade**2)
        u2 = (bq + np.sqrt(np.maximum(disc, 0.0))) / (wx + wz)
        use2 = (disc >= 0) & (u2 >= np.maximum(a, b))
        u = np.where(use2, np.minimum(u1, u2), u1)
        new = np.minimum(h, u)
        if np.max(h - new) <= tol:
            return new
        h = new
    raise RuntimeError(f"gradation limiting did not converge in {max_iter} sweeps")


def size_field(
    model: VelocityModel,
    *,
    scaleref: float | None = None,
    frequency: float | None = None,
    per_wavelength: float | None = None,
    hmin: float | None = None,
    hmax: float | None = None,
    grade: float | None = None,
    padding: float = 0.0,
) -> SizeField:
    """The target inscribed diameter scl on the model's grid, extended by `padding`. Host.

    Exactly one rule:

    * ``scaleref``: scl = scaleref * vp / 1500 (eq. 5-1); the thesis picks scaleref so
      that at least three elements fit in a wavelength.
    * ``frequency`` f (Hz) and ``per_wavelength`` n: n element *edges* per wavelength
      vp / f, the SeismicMesh/Gmsh convention for the edge length, edge = vp / (f n).
      For an equilateral triangle edge = sqrt(3) * inscribed diameter, so
      scl = vp / (sqrt(3) f n), i.e. scaleref = 1500 / (sqrt(3) f n). (Counting
      inscribed diameters per wavelength instead would give scaleref = 1500 / (f n).)

    Then ``padding`` (metres) extends the grid on all four sides by nearest-value
    extrapolation, so the initial mesh can cover a box around the domain (thesis 5-1);
    ``hmin``/``hmax`` clamp scl (inscribed diameters, not edge lengths); ``grade`` limits
    |grad scl| <= grade (dimensionless, metres of size per metre), see `limit_gradation`.
    """
    if not isinstance(model, VelocityModel):
        raise MeshoptError(f"model must be a VelocityModel, got {type(model).__name__}")
    wave = frequency is not None or per_wavelength is not None
    if (scaleref is not None) == wave:
        raise MeshoptError(
            "give exactly one size rule: scaleref=... (eq. 5-1) or frequency=... with per_wavelength=..."
        )
    if scaleref is not None:
        if not (np.isfinite(scaleref) and scaleref > 0):
            raise MeshoptError(f"scaleref must be a positive number of metres, got {scaleref!r}")
        scl = scaleref * model.vp / 1500.0
    else:
        if frequency is None or per_wavelength is None:
            raise MeshoptError("the wavelength rule needs both frequency and per_wavelength")
        if not (np.isfinite(frequency) and frequency > 0):
            raise MeshoptError(f"frequency must be a positive number of Hz, got {frequency!r}")
        if not (np.isfinite(per_wavelength) and per_wavelength > 0):
            raise MeshoptError(f"per_wavelength must be a positive number, got {per_wavelength!r}")
        scl = model.vp / (math.sqrt(3.0) * frequency * per_wavelength)

    if not (np.isfinite(padding) and padding >= 0):
        raise MeshoptError(f"padding must be a non-negative number of metres, got {padding!r}")
    dx, dz = model.spacing
    px, pz = int(math.ceil(padding / dx - 1e-9)), int(math.ceil(padding / dz - 1e-9))
    scl = np.pad(scl, ((pz, pz), (px, px)), mode="edge")
    origin = (model.origin[0] - px * dx, model.origin[1] - pz * dz)

    for name, val in (("hmin", hmin), ("hmax", hmax)):
        if val is not None and not (np.isfinite(val) and val > 0):
            raise MeshoptError(f"{name} must be a positive number of metres, got {val!r}")
    if hmin is not None and hmax is not None and hmin > hmax:
        raise MeshoptError(f"hmin ({hmin}) is larger than hmax ({hmax})")
    if hmin is not None or hmax is not None:
        scl = np.clip(scl, hmin, hmax)
    if grade is not None:
        scl = limit_gradation(scl, model.spacing, grade)
    return SizeField(scl, model.spacing, origin)


# ----------------------------------------------------------------------------- triangle count


def _points_in_polygon(points: Float[np.ndarray, "n 2"], polygon: Float[np.ndarray, "k 2"]) -> Bool[np.ndarray, " n"]:
    """Whether points lie inside the closed polygon (even-odd rule, matplotlib's C code). Host."""
    from matplotlib.path import Path  # a dependency already; imported here to keep import light

    return Path(np.vstack([polygon, polygon[:1]]), closed=True).contains_points(points)


def expected_triangles(field: SizeField, polygon: Float[np.ndarray, "k 2"] | None = None) -> float:
    """About how many triangles a mesh following `field` has inside `polygon`. Host.

    The integral of 1 / (3 sqrt(3)/4 scl^2), the inverse area of an equilateral triangle
    of inscribed diameter scl, over the closed polygon (first point not repeated; a
    repeated one is dropped) or, with None, over the grid extent. Midpoint rule on a grid
    twice as fine as the field's; outside the field's grid scl is the nearest value.
    """
    if polygon is None:
        xmin, xmax, zmin, zmax = field.extent
        poly = None
    else:
        poly = as_points(polygon, "polygon")
        if len(poly) > 1 and np.array_equal(poly[0], poly[-1]):
            poly = poly[:-1]
        if len(poly) < 3:
            raise MeshoptError(f"polygon needs at least 3 points, got {len(poly)}")
        if not np.all(np.isfinite(poly)):
            raise MeshoptError("polygon has NaN or inf coordinates")
        xmin, zmin = poly.min(axis=0)
        xmax, zmax = poly.max(axis=0)
    dx, dz = field.spacing
    nxc = max(1, min(4000, int(math.ceil((xmax - xmin) / (dx / 2)))))
    nzc = max(1, min(4000, int(math.ceil((zmax - zmin) / (dz / 2)))))
    hx, hz = (xmax - xmin) / nxc, (zmax - zmin) / nzc
    xc = xmin + hx * (np.arange(nxc) + 0.5)
    zc = zmin + hz * (np.arange(nzc) + 0.5)
    X, Z = np.meshgrid(xc, zc)
    pts = np.column_stack([X.ravel(), Z.ravel()])
    if poly is not None:
        pts = pts[_points_in_polygon(pts, poly)]
    scl = field.sample(pts)
    return float(np.sum(1.0 / (EQUILATERAL_AREA_FACTOR * scl**2)) * hx * hz)


def check_triangle_count(expected: float, limit: float = 2e6, allow_large: bool = False) -> None:
    """Raise MeshoptError if about `expected` triangles exceed `limit`, unless `allow_large`. Host."""
    if not np.isfinite(expected) or expected < 0:
        raise MeshoptError(f"expected triangle count must be a finite non-negative number, got {expected!r}")
    if expected > limit and not allow_large:
        raise MeshoptError(
            f"the size field asks for about {expected:,.0f} triangles, more than the limit of {limit:,.0f}; "
            "raise the scaleref (or hmin) for a coarser mesh, or allow it if you mean it "
            "(command line: --allow-large; Python: the option allow_large=True, or a larger max_triangles)"
        )
