"""Per-vertex 2x2 Hessian-block preconditioning of the energy (issue 18).

f1 and f2 are root means over the triangles, so each vertex's share of their curvature
falls as 1 / m, while f3 (eq. 5-15) is a plain sum: a vertex next to a curve is stiffer
than one away from it by a factor that grows with the mesh, and L-BFGS then moves the
others slowly. Scaling each vertex's variables by the inverse square root of its own
exact 2x2 block of the Hessian (its diagonal block) evens them out. The blocks come from
2 Hessian-vector products per colour of a vertex colouring in which no two vertices of a
colour share a triangle (every term of the energy lives on one triangle and its polygons,
except the root means' rank-one coupling, which the clamp below absorbs).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["vertex_colours", "hessian_blocks", "block_scaling"]


def vertex_colours(triangles: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``(n,)`` colours, no two vertices of one triangle alike (host; Luby's random
    independent sets, one colour at a time: about max valence + 1 colours)."""
    t = np.asarray(triangles)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    e = np.concatenate([e, e[:, ::-1]])  # (2k, 2) directed edges
    priority = np.random.default_rng(seed).random(n)
    colour = np.full(n, -1, np.int64)
    c = 0
    while (colour < 0).any():
        blocked = np.zeros(n, bool)  # next to a vertex of colour c
        while True:
            free = (colour < 0) & ~blocked
            if not free.any():
                break
            best = np.full(n, -1.0)
            live = free[e[:, 0]] & free[e[:, 1]]
            np.maximum.at(best, e[live, 0], priority[e[live, 1]])
            pick = free & (priority > best)  # a local maximum among the free vertices
            colour[pick] = c
            blocked[e[pick[e[:, 0]], 1]] = True
        c += 1
    return colour


@functools.lru_cache(maxsize=8)
def hessian_blocks(parts):
    """``blocks(xy (n, 2), s (k,), args, colours (n,), n_colours) -> (n, 2, 2)``: each
    vertex's diagonal Hessian block of ``parts((xy, s), args)[0]`` with respect to xy
    (sliding vertices' s held; traced, jitted)."""

    def total(xy, s, args):
        return parts((xy, s), args)[0]

    grad = jax.grad(total)

    @jax.jit
    def blocks(xy, s, args, colours, n_colours):
        def body(c, acc):
            on = (colours == c)[:, None]  # (n, 1)
            cols = []
            for d in range(2):
                v = jnp.where(on, jnp.eye(2, dtype=xy.dtype)[d], 0.0)  # (n, 2)
                hv = jax.grad(lambda p: jnp.vdot(grad(p, s, args), v))(xy)  # (n, 2): reverse over reverse (custom_vjp inside)
                cols.append(jnp.where(on, hv, 0.0))
            return acc + jnp.stack(cols, axis=2)  # (n, 2, 2): [:, i, d] = H[(v, i), (v, d)]

        return jax.lax.fori_loop(0, n_colours, body, jnp.zeros((xy.shape[0], 2, 2), xy.dtype))

    return blocks


def block_scaling(blocks: np.ndarray, vscale: np.ndarray, free: np.ndarray, floor: float = 0.05) -> np.ndarray:
    """``(n, 2, 2)`` maps M_v with M_v^T H_v M_v about equal for every free vertex (host).

    ``blocks`` are the Hessian blocks in the size-scaled variables (xy / vscale). Each is
    symmetrised, its eigenvalues clamped to at least ``floor`` times the median free
    vertex's (flat or concave directions keep the plain size scaling's step), and
    normalised by that median, so a typical vertex keeps M = vscale I and optimistix's
    first unit step stays a fraction of an element.
    """
    h = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
    lam, vec = np.linalg.eigh(h)  # (n, 2), (n, 2, 2)
    typical = float(np.median(lam[free].mean(axis=1))) if free.any() else 1.0
    if not np.isfinite(typical) or typical <= 0:
        return vscale[:, None, None] * np.eye(2)
    lam = np.maximum(lam / typical, floor)
    lam = np.where(np.isfinite(lam), lam, 1.0)
    inv_sqrt = np.einsum("nij,nj,nkj->nik", vec, 1.0 / np.sqrt(lam), vec)
    m = vscale[:, None, None] * inv_sqrt
    return np.where(free[:, None, None], m, vscale[:, None, None] * np.eye(2))
