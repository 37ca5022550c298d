"""Sums of per-triangle terms over a mesh, in cache-sized chunks, with a custom VJP (traced).

Every energy of the thesis is a function of a few sums over the triangles (f1 and f2,
eqs. 5-5 and 5-8, are square roots of means). Written as whole-array expressions, XLA on
the CPU turns the value and gradient of such a sum into some twenty passes over (m,)
arrays, each one writing a temporary that no longer fits in the cache at 1e6 triangles.
:func:`triangle_sums` runs the same per-triangle code over chunks of ``chunk`` triangles
in a loop, so the temporaries stay in the cache, and its VJP repeats the loop with the
VJP of one chunk, scattering each chunk's corner gradients into the vertex gradient as
it goes. At 1e6 triangles this halves the time of a value-and-gradient call of f1 + f2
(benchmarks/bench_energies.py); at 1e5, where the whole arrays fit in the cache, it is
the same. Inside the optimiser's compiled L-BFGS loop the gain is smaller (measured: none
at 1e5, about a fifth of the step time at 1e6, on a noisy machine). Each chunk is a
dynamic slice of the (m, 3) triangles and the data: reshaping the first c * chunk rows into
(c, chunk, ...) instead copied them on every call (a quarter of the time at 1e6).

The vertices travel as one complex array x + i z: a corner is one gather of a complex
number instead of two of reals, and its gradient one complex scatter-add instead of two.
f1 + f2's value and gradient at 1e6 triangles (Hilbert order): 51 -> 32 ms, back to back
on the 2-core AMD EPYC (the same values; gradients within 1e-20 of the real pair's, 2e-5).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, Complex, Float, Int

__all__ = ["triangle_sums", "CHUNK"]

#: triangles per chunk: 32768 float64 = 256 KiB per temporary, so a chunk's ~20
#: temporaries stay in the L2/L3 cache (measured best at 1e5 and 1e6 on the 2-core AMD EPYC).
CHUNK = 32768

# terms(corners, data, params) -> (k,) sums over the chunk's triangles; corners is
# (x0, x1, x2, z0, z1, z2), each (b,); data is a pytree of (b, ...) arrays.
Terms = Callable[[tuple[Array, ...], Any, Any], Float[Array, " k"]]


def _corners(c: Complex[Array, " n"], tri: Int[Array, "b 3"]) -> tuple[Array, ...]:
    """(x0, x1, x2, z0, z1, z2) of the triangles from the vertices ``c = x + i z``."""
    a, b, d = c[tri[:, 0]], c[tri[:, 1]], c[tri[:, 2]]
    return a.real, b.real, d.real, a.imag, b.imag, d.imag


def _slice(tree, start, size: int):
    """Triangles [start, start + size) of every (m, ...) leaf; a view, not a copy of the head."""
    return jax.tree.map(lambda a: jax.lax.dynamic_slice_in_dim(a, start, size, 0), tree)


def _forward(terms: Terms, chunk: int, xz, tri, data, params):
    m = tri.shape[0]
    c, r = divmod(m, chunk)

    def one(t, d):
        return terms(_corners(xz, t), d, params)

    parts = []
    if c:
        first = one(*_slice((tri, data), 0, chunk))
        parts.append(jax.lax.fori_loop(1, c, lambda i, s: s + one(*_slice((tri, data), i * chunk, chunk)), first))
    if r or not c:  # the remainder (all of an empty mesh: zero sums)
        parts.append(one(*_slice((tri, data), c * chunk, r)))
    return parts[0] if len(parts) == 1 else parts[0] + parts[1]


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 7))
def _sums(terms: Terms, chunk: int, x, z, tri, data, params, data_grad: bool):
    return _forward(terms, chunk, jax.lax.complex(x, z), tri, data, params)


def _sums_fwd(terms, chunk, x, z, tri, data, params, data_grad):
    xz = jax.lax.complex(x, z)
    return _forward(terms, chunk, xz, tri, data, params), (xz, tri, data, params)


def _sums_bwd(terms, chunk, data_grad, res, ct):
    xz, tri, data, params = res
    m = tri.shape[0]
    c, r = divmod(m, chunk)

    def one(carry, start, size):
        g_xz, gdata = carry
        t, d = _slice((tri, data), start, size)
        _, vjp = jax.vjp(lambda cs, d: terms(cs, d, params), _corners(xz, t), d)
        g, gd = vjp(ct)
        for k in range(3):  # corner k's (d/dx, d/dz) as one complex number
            g_xz = g_xz.at[t[:, k]].add(jax.lax.complex(g[k], g[k + 3]))
        if data_grad:
            gdata = jax.tree.map(lambda a, b: jax.lax.dynamic_update_slice_in_dim(a, b, start, 0), gdata, gd)
        return g_xz, gdata

    # the data's gradient buffer is carried only when it is filled
    carry = (jnp.zeros_like(xz), jax.tree.map(jnp.zeros_like, data) if data_grad else None)
    if c:
        carry = jax.lax.fori_loop(0, c, lambda i, cr: one(cr, i * chunk, chunk), carry)
    if r:
        carry = one(carry, c * chunk, r)
    g_xz, gdata = carry
    if not data_grad:
        gdata = jax.tree.map(jnp.zeros_like, data)
    return g_xz.real, g_xz.imag, None, gdata, jax.tree.map(jnp.zeros_like, params)


_sums.defvjp(_sums_fwd, _sums_bwd)


def triangle_sums(
    terms: Terms,
    points: Float[Array, "n 2"],
    triangles: Int[Array, "m 3"],
    data: Any = None,
    params: Any = None,
    *,
    chunk: int | None = None,
    data_grad: bool = False,
) -> Float[Array, " k"]:
    """sum over all triangles of ``terms(corners, data, params)``, differentiable in the points.

    ``terms`` maps one chunk's corner coordinates ``(x0, x1, x2, z0, z1, z2)`` (each (b,)),
    its slice of the per-triangle ``data`` (a pytree of (m, ...) arrays) and the shared
    ``params`` (a pytree) to a (k,) vector of sums over the chunk; it must be a fixed
    function object (it is a static argument: a new object recompiles). The VJP gives the
    gradient with respect to the points, and with respect to ``data`` when ``data_grad``
    (otherwise zero); ``params`` get a zero cotangent (they are constants of the energy,
    such as the size-field grid). ``chunk`` defaults to :data:`CHUNK` on the CPU and to
    all the triangles at once on an accelerator, where one chunk of 32768 would leave most
    of the device idle.
    """
    points = jnp.asarray(points)
    triangles = jnp.asarray(triangles)
    if chunk is None:
        chunk = CHUNK if jax.default_backend() == "cpu" else max(triangles.shape[0], 1)
    return _sums(terms, int(chunk), points[:, 0], points[:, 1], triangles, data, params, bool(data_grad))
