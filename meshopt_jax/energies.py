"""The energies f1 (size) and f2 (shape) as pure JAX functions, jit-able and differentiable.

Invalid triangles: a mesh with any triangle of signed area s <= 0 (inverted or collapsed)
has energy +inf. A backtracking line search then rejects the step that produced it,
and the gradient there is finite (zero from the invalid branch) rather than NaN.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from . import geometry

__all__ = ["size_energy", "shape_energy", "rms", "size_shape_energy"]


def rms(r: Float[Array, " m"]) -> Float[Array, ""]:
    """sqrt(mean(r^2)) with a finite (zero) gradient at r = 0."""
    ms = jnp.mean(r * r)
    pos = ms > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, ms, 1.0)), 0.0)


def _guard(valid: Float[Array, " m"], value: Float[Array, ""]) -> Float[Array, ""]:
    return jnp.where(jnp.all(valid), value, jnp.inf)


def size_energy(
    points: Float[Array, "n 2"], triangles: Int[Array, "m 3"], scl: Float[Array, " m"]
) -> Float[Array, ""]:
    """f1 = sqrt(mean_t (di_t / scl_t - 1)^2) (eq. 5-5); +inf if any triangle has s <= 0.

    ``scl`` is the target inscribed diameter per triangle (eq. 5-1, at the centroid). If
    ``scl`` is itself a function of the points (sampled at the centroids), autodiff carries
    its gradient too.
    """
    di, q = geometry.inscribed_diameter_and_ratio(points, triangles)
    return _guard(q > 0, rms(di / scl - 1.0))


def shape_energy(points: Float[Array, "n 2"], triangles: Int[Array, "m 3"]) -> Float[Array, ""]:
    """f2 = sqrt(mean_t (1 - 2 di_t / do_t)^2) (eq. 5-8); +inf if any triangle has s <= 0."""
    _, q = geometry.inscribed_diameter_and_ratio(points, triangles)
    return _guard(q > 0, rms(1.0 - q))


def size_shape_energy(
    points: Float[Array, "n 2"],
    triangles: Int[Array, "m 3"],
    scl: Float[Array, " m"],
    w1: float | Float[Array, ""] = 1.0,
    w2: float | Float[Array, ""] = 1.0,
) -> Float[Array, ""]:
    """w1 f1 + w2 f2 (eq. 5-18a without f3), from one pass over the triangles."""
    di, q = geometry.inscribed_diameter_and_ratio(points, triangles)
    return _guard(q > 0, w1 * rms(di / scl - 1.0) + w2 * rms(1.0 - q))
