"""f3, the curve-fit energy (eqs. 5-13, 5-15), as pure JAX, and the w3 normalisation.

The polygons come from the host search (``_polygons.curve_polygons``); here every node
position is recomputed from the current vertices, so ``jax.grad`` is the exact gradient
for that discrete structure. ``gradient="thesis"`` stops the gradient through the
crossing points, which reproduces the thesis's partial g3 (eqs. 5-16, 5-17): only
polygon nodes that are mesh vertices get a derivative.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._polygons import Polygons, node_positions_host
from ._walker import NODE_CROSSING, NODE_VERTEX
from ._errors import MeshoptError

__all__ = ["fit_energy", "polygon_areas", "node_positions", "normalised_weight"]


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def node_positions(
    points: Float[Array, "n 2"], polygons: Polygons, gradient: str = "exact"
) -> Float[Array, "s 2"]:
    """Position of every polygon node (traced).

    A crossing of edge (p_i, p_j) with the fixed curve segment (a, b) solves eq. 5-11 in
    closed form: x = p_i + mu (p_j - p_i), mu = cross(a - p_i, b - a) / cross(p_j - p_i, b - a).
    Where the edge is (numerically) parallel to the segment the denominator is guarded
    and mu set to 1/2, keeping values and gradients finite.
    """
    if gradient not in ("exact", "thesis"):
        raise MeshoptError(f"gradient must be 'exact' or 'thesis', got {gradient!r}")
    points = jnp.asarray(points)
    kind = jnp.asarray(polygons.kind)
    a = jnp.asarray(polygons.a, dtype=points.dtype)
    b = jnp.asarray(polygons.b, dtype=points.dtype)
    pi = points[jnp.asarray(polygons.i)]
    pj = points[jnp.asarray(polygons.j)]
    e = pj - pi
    d = b - a
    den = _cross(e, d)
    scale = jnp.sqrt(jnp.sum(e * e, axis=-1) * jnp.sum(d * d, axis=-1))
    ok = jnp.abs(den) > 1e-12 * scale
    mu = jnp.where(ok, _cross(a - pi, d) / jnp.where(ok, den, 1.0), 0.5)
    x = pi + mu[:, None] * e
    if gradient == "thesis":
        x = jax.lax.stop_gradient(x)
    pos = jnp.where((kind == NODE_CROSSING)[:, None], x, a)
    return jnp.where((kind == NODE_VERTEX)[:, None], pi, pos)


def polygon_areas(
    points: Float[Array, "n 2"], polygons: Polygons, gradient: str = "exact"
) -> Float[Array, " p"]:
    """Signed shoelace area of each polygon (eq. 5-13), zero for padding (traced).

    Each term is taken relative to the polygon's first node, which leaves the area and
    its gradient unchanged and avoids cancellation for large coordinates.
    """
    pos = node_positions(points, polygons, gradient)
    ref = pos[jnp.asarray(polygons.first)]
    p0 = pos - ref
    p1 = pos[jnp.asarray(polygons.next)] - ref
    term = jnp.where(jnp.asarray(polygons.mask), _cross(p0, p1), 0.0)
    return 0.5 * jax.ops.segment_sum(
        term, jnp.asarray(polygons.poly), num_segments=polygons.n_polygons, indices_are_sorted=True
    )


def fit_energy(
    points: Float[Array, "n 2"], polygons: Polygons, gradient: str = "exact"
) -> Float[Array, ""]:
    """f3 = 0.5 * sum_j pa_j^2 (eq. 5-15) over the polygons (traced, jit-able).

    ``gradient="exact"``: autodiff through every node, crossings included.
    ``gradient="thesis"``: the crossing points are constants for the derivative
    (eqs. 5-16, 5-17); the value is the same.
    """
    pa = polygon_areas(points, polygons, gradient)
    return 0.5 * jnp.sum(pa * pa)


def normalised_weight(w3: float, f3: float, offset: int = 0) -> float:
    """w3n = w3 * 10^-(ordf3 + offset), ordf3 = floor(log10 |f3|) (eqs. 5-19, 5-20), host.

    ``offset`` is the thesis's manual adjustment of ordf3 ("adding or subtracting a certain
    number"): it is added to ordf3, so offset = +1 makes f3's weight ten times smaller and
    offset = -1 ten times larger. Where f3 is 0 or not finite there is no order of
    magnitude to take: ordf3 = 0 and w3n = w3 * 10^-offset.
    """
    f = abs(float(f3))
    order = math.floor(math.log10(f)) if (f > 0 and math.isfinite(f)) else 0
    return float(w3) * 10.0 ** (-(order + int(offset)))


def fit_energy_host(points: np.ndarray, polygons: Polygons) -> float:
    """f3 = 0.5 sum pa^2 (eqs. 5-13, 5-15) on the host, in NumPy.

    Same value as :func:`fit_energy`, without compiling anything: the optimiser uses it
    between solves (weight normalisation, stopping test).
    """
    pos = node_positions_host(
        np.asarray(points), np.asarray(polygons.kind), np.asarray(polygons.i), np.asarray(polygons.j),
        np.asarray(polygons.a), np.asarray(polygons.b),
    )
    ref = pos[np.asarray(polygons.first)]
    p0, p1 = pos - ref, pos[np.asarray(polygons.next)] - ref
    term = np.where(np.asarray(polygons.mask), p0[:, 0] * p1[:, 1] - p0[:, 1] * p1[:, 0], 0.0)
    pa = 0.5 * np.bincount(np.asarray(polygons.poly), term, minlength=polygons.n_polygons)
    return float(0.5 * np.sum(pa * pa))
