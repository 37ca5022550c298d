"""Per-triangle geometry in pure JAX: signed area, edges, di, do, radius ratio, angles.

Every function takes the triangle corners ``(m, 3, 2)`` from :func:`corners`, so an energy
gathers the vertices once. Degenerate triangles are guarded so that gradients stay finite;
the energies decide what an invalid triangle means (see ``energies.py``).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

__all__ = [
    "corners",
    "signed_area",
    "edge_lengths",
    "inscribed_diameter",
    "circumscribed_diameter",
    "radius_ratio",
    "angles",
    "centroids",
]


def corners(points: Float[Array, "n 2"], triangles: Int[Array, "m 3"]) -> Float[Array, "m 3 2"]:
    """Gather the three corners of every triangle (traced)."""
    return jnp.asarray(points)[jnp.asarray(triangles)]


def centroids(c: Float[Array, "m 3 2"]) -> Float[Array, "m 2"]:
    return jnp.mean(c, axis=1)


def signed_area(c: Float[Array, "m 3 2"]) -> Float[Array, " m"]:
    """Signed area s_t (eq. 5-2 without the ±): positive for counter-clockwise corners.

    The thesis takes |s|; we keep the sign so an inverted triangle is recognised.
    """
    d1 = c[:, 1] - c[:, 0]
    d2 = c[:, 2] - c[:, 0]
    return 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


def _safe_norm(d: Float[Array, "... 2"]) -> Float[Array, "..."]:
    sq = jnp.sum(d * d, axis=-1)
    pos = sq > 0
    # The double where keeps the gradient finite for a zero-length edge.
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def edge_lengths(c: Float[Array, "m 3 2"]) -> Float[Array, "m 3"]:
    """Edge lengths (h21, h32, h13) of eq. 5-4."""
    return jnp.stack(
        [
            _safe_norm(c[:, 1] - c[:, 0]),
            _safe_norm(c[:, 2] - c[:, 1]),
            _safe_norm(c[:, 0] - c[:, 2]),
        ],
        axis=1,
    )


def _positive(x: Float[Array, " m"]) -> Float[Array, " m"]:
    """x where x > 0, else 1: a stand-in that keeps divisions and gradients finite."""
    return jnp.where(x > 0, x, 1.0)


def inscribed_diameter(c: Float[Array, "m 3 2"]) -> Float[Array, " m"]:
    """Inscribed-circle diameter di = 4 s / (h21 + h32 + h13) (eq. 5-3).

    Uses the signed area, so di < 0 for an inverted triangle.
    """
    s = signed_area(c)
    perimeter = jnp.sum(edge_lengths(c), axis=1)
    return 4.0 * s / _positive(perimeter)


def circumscribed_diameter(c: Float[Array, "m 3 2"]) -> Float[Array, " m"]:
    """Circumscribed-circle diameter do = h21 h32 h13 / (2 s) (eq. 5-7).

    Returns +inf for a triangle with s <= 0.
    """
    s = signed_area(c)
    h = edge_lengths(c)
    return jnp.where(s > 0, jnp.prod(h, axis=1) / (2.0 * _positive(s)), jnp.inf)


def radius_ratio(c: Float[Array, "m 3 2"]) -> Float[Array, " m"]:
    """Radius ratio q = 2 di / do = 16 s^2 / ((h21 + h32 + h13) h21 h32 h13) (eqs. 5-3, 5-7, 5-8).

    1 for an equilateral triangle, 0 when degenerate; negative for an inverted triangle
    (q is given the sign of s so that it never rewards inversion).
    """
    s = signed_area(c)
    h = edge_lengths(c)
    denom = jnp.sum(h, axis=1) * jnp.prod(h, axis=1)
    return 16.0 * s * jnp.abs(s) / _positive(denom)


def angles(c: Float[Array, "m 3 2"]) -> Float[Array, "m 3"]:
    """Interior angles in radians at corners 1, 2, 3 (unsigned)."""
    out = []
    for k in range(3):
        a = c[:, (k + 1) % 3] - c[:, k]
        b = c[:, (k + 2) % 3] - c[:, k]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dot = jnp.sum(a * b, axis=1)
        out.append(jnp.arctan2(jnp.abs(cross), dot))
    return jnp.stack(out, axis=1)
