"""Per-triangle geometry in pure JAX: signed area, edges, di, do, radius ratio, angles.

Every function takes the triangle corners ``(m, 3, 2)`` from :func:`corners`, so an energy
gathers the vertices once. Degenerate triangles are guarded so that gradients stay finite;
the energies decide what an invalid triangle means (see ``energies.py``).
"""

from __future__ import annotations

import jax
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
    "inscribed_diameter_and_ratio",
    "di_q_from_corners",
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


# --- the fused kernel the energies use -------------------------------------------------


def _di_q_forward(x0, x1, x2, z0, z1, z2):
    d1x, d1z = x1 - x0, z1 - z0  # edge 21
    d2x, d2z = x2 - x1, z2 - z1  # edge 32
    d3x, d3z = x0 - x2, z0 - z2  # edge 13
    s = 0.5 * (d1x * (z2 - z0) - (x2 - x0) * d1z)
    valid = s > 0
    one = jnp.ones_like(s)
    h1 = jnp.where(valid, jnp.sqrt(d1x * d1x + d1z * d1z), one)
    h2 = jnp.where(valid, jnp.sqrt(d2x * d2x + d2z * d2z), one)
    h3 = jnp.where(valid, jnp.sqrt(d3x * d3x + d3z * d3z), one)
    s = jnp.where(valid, s, one)
    perimeter = h1 + h2 + h3
    di = 4.0 * s / perimeter
    q = 16.0 * s * s / (perimeter * h1 * h2 * h3)
    out = (jnp.where(valid, di, -one), jnp.where(valid, q, -one))
    return out, (d1x, d1z, d2x, d2z, d3x, d3z, h1, h2, h3, perimeter, s, di, q, valid)


@jax.custom_vjp
def _di_q(x0, x1, x2, z0, z1, z2):
    return _di_q_forward(x0, x1, x2, z0, z1, z2)[0]


def _di_q_backward(res, cotangent):
    d1x, d1z, d2x, d2z, d3x, d3z, h1, h2, h3, perimeter, s, di, q, valid = res
    a, b = (jnp.where(valid, ct, 0.0) for ct in cotangent)
    # d di = 4 ds / P - di dP / P;  d q = q (2 ds / s - dP / P - sum_k dh_k / h_k).
    c_s = 0.5 * (4.0 * a / perimeter + 2.0 * b * q / s)  # times 2 ds/dv below
    c_p = -(a * di + b * q) / perimeter
    c1 = (c_p - b * q / h1) / h1
    c2 = (c_p - b * q / h2) / h2
    c3 = (c_p - b * q / h3) / h3
    # ds/dv_k = 0.5 (z_{k+1} - z_{k+2}, x_{k+2} - x_{k+1}); dh/dv = ± unit edge vector.
    gx0 = -c_s * d2z - c1 * d1x + c3 * d3x
    gz0 = c_s * d2x - c1 * d1z + c3 * d3z
    gx1 = -c_s * d3z + c1 * d1x - c2 * d2x
    gz1 = c_s * d3x + c1 * d1z - c2 * d2z
    gx2 = -c_s * d1z + c2 * d2x - c3 * d3x
    gz2 = c_s * d1x + c2 * d2z - c3 * d3z
    return gx0, gx1, gx2, gz0, gz1, gz2


_di_q.defvjp(lambda *a: _di_q_forward(*a), _di_q_backward)


def di_q_from_corners(x0, x1, x2, z0, z1, z2) -> tuple[Float[Array, " b"], Float[Array, " b"]]:
    """(di, q) from the corner coordinates, each (b,): the fused kernel with its hand VJP.

    Triangles with s <= 0 get di = q = -1 and a zero gradient (see
    :func:`inscribed_diameter_and_ratio`).
    """
    return _di_q(x0, x1, x2, z0, z1, z2)


def inscribed_diameter_and_ratio(
    points: Float[Array, "n 2"], triangles: Int[Array, "m 3"]
) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
    """(di, q) of every triangle (eqs. 5-3, 5-8) in one fused pass, with a hand-written VJP.

    Gathers x and z separately (1-D gathers are cheaper than a 2-D one) and differentiates
    the per-triangle map analytically in one elementwise pass, which is about twice as fast
    as autodiff of the same expressions. Triangles with s <= 0 get di = q = -1 and a zero
    gradient. Checked against :func:`inscribed_diameter` / :func:`radius_ratio` and
    ``reference.py`` in the tests.
    """
    points = jnp.asarray(points)
    triangles = jnp.asarray(triangles)
    x, z = points[:, 0], points[:, 1]
    i0, i1, i2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    return _di_q(x[i0], x[i1], x[i2], z[i0], z[i1], z[i2])
