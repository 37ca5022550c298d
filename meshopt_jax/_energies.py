"""The energies f1 (size) and f2 (shape) as pure JAX functions, jit-able and differentiable.

Both are square roots of sums over the triangles, computed by
:func:`~meshopt_jax.triangle_sums.triangle_sums` (chunked, with a custom VJP).

Invalid triangles: a mesh with any triangle of signed area s <= 0 (inverted or collapsed)
has energy +inf. A backtracking line search then rejects the step that produced it,
and the gradient there is finite (zero from the invalid branch) rather than NaN.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from . import _geometry as geometry
from ._triangle_sums import triangle_sums

__all__ = ["size_energy", "shape_energy", "rms", "root_mean", "size_shape_energy"]


def rms(r: Float[Array, " m"]) -> Float[Array, ""]:
    """sqrt(mean(r^2)) with a finite (zero) gradient at r = 0."""
    ms = jnp.mean(r * r)
    pos = ms > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, ms, 1.0)), 0.0)


def _terms(c: tuple[Array, ...], scl: Float[Array, " b"] | None, params: None) -> Float[Array, "3"]:
    """(sum (di/scl - 1)^2, sum (1 - q)^2, number of triangles with s <= 0) over one chunk."""
    di, q = geometry.di_q_from_corners(*c)
    e2 = 1.0 - q
    e1_sq = jnp.zeros_like(e2) if scl is None else jnp.square(di / scl - 1.0)
    return jnp.stack([jnp.sum(e1_sq), jnp.sum(e2 * e2), jnp.sum(jnp.where(q > 0, 0.0, 1.0))])


def _sums(points, triangles, scl) -> Float[Array, "3"]:
    if scl is not None:  # a scalar scl is one target for every triangle
        scl = jnp.broadcast_to(jnp.asarray(scl, dtype=jnp.asarray(points).dtype), (triangles.shape[0],))
    # data_grad: scl may itself depend on the points (sampled at the centroids)
    return triangle_sums(_terms, points, triangles, scl, data_grad=scl is not None)


def root_mean(total: Float[Array, ""], count: int | Float[Array, ""]) -> Float[Array, ""]:
    """sqrt(total / count) with a finite (zero) gradient at total = 0: :func:`rms` from a sum."""
    pos = total > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, total, 1.0) / count), 0.0)


def _guard(n_invalid: Float[Array, ""], value: Float[Array, ""]) -> Float[Array, ""]:
    return jnp.where(n_invalid > 0, jnp.inf, value)


def size_energy(
    points: Float[Array, "n 2"], triangles: Int[Array, "m 3"], scl: Float[Array, " m"]
) -> Float[Array, ""]:
    """f1 = sqrt(mean_t (di_t / scl_t - 1)^2) (eq. 5-5); +inf if any triangle has s <= 0.

    ``scl`` is the target inscribed diameter per triangle (eq. 5-1, at the centroid). If
    ``scl`` is itself a function of the points (sampled at the centroids), autodiff carries
    its gradient too.
    """
    s = _sums(points, triangles, scl)
    return _guard(s[2], root_mean(s[0], triangles.shape[0]))


def shape_energy(points: Float[Array, "n 2"], triangles: Int[Array, "m 3"]) -> Float[Array, ""]:
    """f2 = sqrt(mean_t (1 - 2 di_t / do_t)^2) (eq. 5-8); +inf if any triangle has s <= 0."""
    s = _sums(points, triangles, None)
    return _guard(s[2], root_mean(s[1], triangles.shape[0]))


def size_shape_energy(
    points: Float[Array, "n 2"],
    triangles: Int[Array, "m 3"],
    scl: Float[Array, " m"],
    w1: float | Float[Array, ""] = 1.0,
    w2: float | Float[Array, ""] = 1.0,
) -> Float[Array, ""]:
    """w1 f1 + w2 f2 (eq. 5-18a without f3), from one chunked pass over the triangles."""
    s = _sums(points, triangles, scl)
    m = triangles.shape[0]
    return _guard(s[2], w1 * root_mean(s[0], m) + w2 * root_mean(s[1], m))
