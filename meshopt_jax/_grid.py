"""Regular grids on the host (NumPy): validation, extent and bilinear sampling.

Shared by the velocity model and the size field (`_sizing`); node (iz, ix) lies at
(x0 + ix dx, z0 + iz dz), x to the right, z depth growing downward.
"""

from __future__ import annotations

import jax
import numpy as np
from jaxtyping import Float

from ._errors import MeshoptError

__all__ = ["first_index", "check_pair", "check_grid", "grid_extent", "as_points", "bilinear_host", "require_x64"]


def first_index(mask: np.ndarray) -> tuple[int, ...]:
    """(iz, ix) of the first True entry."""
    return tuple(int(i) for i in np.argwhere(mask)[0])


def check_pair(value, what: str, *, positive: bool) -> tuple[float, float]:
    """Two finite floats (> 0 if ``positive``), e.g. a spacing (dx, dz) or an origin."""
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (2,):
        raise MeshoptError(f"{what} must be two numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise MeshoptError(f"{what} must be finite, got {value!r}")
    if positive and np.any(arr <= 0):
        raise MeshoptError(f"{what} must be > 0 in both directions, got {tuple(arr.tolist())}")
    return (float(arr[0]), float(arr[1]))


def check_grid(values, what: str) -> Float[np.ndarray, "nz nx"]:
    """Copy to a read-only float64 (nz, nx) array, rejecting wrong rank and NaN/inf."""
    arr = np.array(values, dtype=np.float64)  # a copy, so the caller's array stays theirs
    if arr.ndim != 2:
        raise MeshoptError(f"{what} must be a 2D array (nz, nx), got {arr.ndim} dimensions, shape {arr.shape}")
    if arr.shape[0] < 2 or arr.shape[1] < 2:
        raise MeshoptError(f"{what} needs at least 2 x 2 grid nodes, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        kind = "NaN" if np.isnan(arr).any() else "inf"
        raise MeshoptError(
            f"{what} has {int(bad.sum())} NaN/inf values ({kind} among them), "
            f"first at (iz, ix) = {first_index(bad)}"
        )
    arr.setflags(write=False)
    return arr


def grid_extent(shape, spacing, origin) -> tuple[float, float, float, float]:
    """(xmin, xmax, zmin, zmax) of the nodes of an (nz, nx) grid."""
    nz, nx = shape
    dx, dz = spacing
    x0, z0 = origin
    return (x0, x0 + (nx - 1) * dx, z0, z0 + (nz - 1) * dz)


def as_points(points, what: str = "points") -> Float[np.ndarray, "n 2"]:
    """``points`` as a float64 (n, 2) array, or MeshoptError naming ``what``."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise MeshoptError(f"{what} must have shape (n, 2), got {pts.shape}")
    return pts


def bilinear_host(
    values: Float[np.ndarray, "nz nx"], origin, spacing, points: Float[np.ndarray, "n 2"]
) -> Float[np.ndarray, " n"]:
    """Host bilinear interpolation, clamped (nearest value) outside the grid. NumPy."""
    nz, nx = values.shape
    fx = np.clip((points[:, 0] - origin[0]) / spacing[0], 0.0, nx - 1)
    fz = np.clip((points[:, 1] - origin[1]) / spacing[1], 0.0, nz - 1)
    # fx, fz >= 0 after the clip, so truncation is the floor; one flat index and four
    # 1D gathers instead of four 2D fancy indexings (same values, same rounding)
    ix = np.minimum(fx.astype(np.int64), nx - 2)
    iz = np.minimum(fz.astype(np.int64), nz - 2)
    tx = fx - ix
    tz = fz - iz
    sx, sz = 1 - tx, 1 - tz
    k = iz * nx + ix  # (n,)
    flat = values.reshape(-1)
    return flat[k] * sx * sz + flat[k + 1] * tx * sz + flat[k + nx] * sx * tz + flat[k + nx + 1] * tx * tz


def require_x64(where: str) -> None:
    """MeshoptError unless JAX computes in float64 (the energies need it)."""
    if not jax.config.jax_enable_x64:
        raise MeshoptError(
            f"{where} needs float64 in JAX; switch it on before creating arrays with "
            "jax.config.update('jax_enable_x64', True) or the environment variable JAX_ENABLE_X64=1"
        )
