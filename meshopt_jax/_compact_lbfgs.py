"""L-BFGS with the compact inverse-Hessian product and the history carried once (traced).

The method is ``optimistix.LBFGS``'s, step for step: the same backtracking Armijo search
(halve the step until f falls by 0.1 of the predicted decrease, back to 1 on
acceptance), the same update rule (a pair enters the history where s . y > eps), the
same scaling g = s . y / y . y of the newest pair and the same Cauchy test on y and f.
Two things differ, both for speed at the mesh's size:

* the product of the inverse Hessian with the gradient is taken from Byrd, Nocedal &
  Schnabel's compact representation (1994, eq. 2.6),

      H = g I + [S  g Y] [[R^-T (D + g Y^T Y) R^-1, -R^-T], [-R^-1, 0]] [S^T; g Y^T],

  S, Y the last m steps and gradient changes, R the upper triangle of S^T Y and D its
  diagonal (oldest first), instead of the two-loop recursion (their Algorithm 4.1):
  two (m x n) matrix-vector products instead of 2m dependent passes, the (m x m)
  matrices kept up to date with one more at each update;
* the history is carried once, flat and written in place. optimistix's accepted-step
  cond holds it twice (in the state and in its operator's closure), and a cond in a cond
  copies its operands (11 ms a step for one (10, 1e6) buffer against 1 ms in place);
  its (m, n, 2) buffers, reshaped for the products, made XLA compute each update twice,
  from copies. Here a refused pair goes to a spare row (no cond around the history), the
  product is taken every step and selected, and only the gradient sits in a cond.

At 1e6 variables in the optimiser's (vertices, 2) arrays, history 10, the step outside
the energy costs 30.7 ms here against optimistix.LBFGS's 53.2 ms on 2 cores
(`benchmarks.bench_solvers`, which measures both side by side).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int, PyTree, Scalar

__all__ = ["CompactLBFGS"]

_SLOPE, _DECREASE = 0.1, 0.5  # optimistix.BacktrackingArmijo's defaults


class _History(eqx.Module):
    """The last m pairs in a ring buffer (slot ``count % m`` is written next) and their
    inner products by slot: ``sy[i, j] = s_i . y_j`` (column j written when pair j comes
    in, so it holds every pair older than j; the rest is masked), ``yy[i, j] = y_i . y_j``."""

    count: Int[Array, ""]
    s: PyTree  # (m + 1, y.size) a leaf: flat, as the products read them (see _push)
    y: PyTree  # (m + 1, y.size)
    sy: Float[Array, "m m"]
    yy: Float[Array, "m m"]


class _State(eqx.Module):
    first_step: Bool[Array, ""]
    y_eval: PyTree  # the point tried next
    step_size: Scalar
    f: Scalar  # at the last accepted point
    grad: PyTree
    newton: PyTree  # H grad at the last accepted point
    aux: Any
    history: _History
    terminate: Bool[Array, ""]
    result: optx.RESULTS
    num_accepted_steps: Int[Array, ""]


def _dot(a: PyTree, b: PyTree) -> Scalar:
    pairs = zip(jtu.tree_leaves(a), jtu.tree_leaves(b))
    return sum(jnp.vdot(x, z, precision=jax.lax.Precision.HIGHEST) for x, z in pairs)


def _rows_dot(history: PyTree, v: PyTree) -> Float[Array, " m"]:
    """``(h_i . v)_i`` over the rows of a history (one matrix-vector product a leaf)."""
    return sum(jnp.dot(h, x.reshape(-1), precision=jax.lax.Precision.HIGHEST)
               for h, x in zip(jtu.tree_leaves(history), jtu.tree_leaves(v)))


def _push(h: _History, s: PyTree, y: PyTree, ok: Bool[Array, ""]) -> _History:
    """The history with the pair (s, y) in its next slot where ``ok``; else it goes to the
    spare last row, which is never read."""
    m = h.sy.shape[0]
    k = jnp.where(ok, h.count % m, m)
    # Flat buffers: a (m + 1, n, 2) buffer reshaped for the products made XLA compute the
    # update twice, once a layout, each from a copy of the buffer (four 80 MB copies a
    # step at 1e6 variables: 75 ms a step against 32 ms).
    put = lambda buf, x: jax.lax.dynamic_update_index_in_dim(buf, x.reshape(-1).astype(buf.dtype), k, 0)
    s_hist, y_hist = jtu.tree_map(put, h.s, s), jtu.tree_map(put, h.y, y)
    sy_col, yy_col = _rows_dot(s_hist, y)[:m], _rows_dot(y_hist, y)[:m]
    kk = h.count % m
    sy = jnp.where(ok, h.sy.at[:, kk].set(sy_col), h.sy)
    yy = jnp.where(ok, h.yy.at[:, kk].set(yy_col).at[kk, :].set(yy_col), h.yy)
    return _History(h.count + ok.astype(h.count.dtype), s_hist, y_hist, sy, yy)


def _inverse_hessian_mv(v: PyTree, h: _History) -> PyTree:
    """H v by eq. 2.6 of Byrd et al. (1994); with no pair yet, v. Empty slots (fewer than m
    pairs) are zero rows: they get 1 on R's diagonal and contribute nothing."""
    m = h.sy.shape[0]
    order = (jnp.arange(m) + h.count) % m  # slots, oldest first
    filled = jnp.arange(m) >= m - jnp.minimum(h.count, m)  # the newest min(count, m)
    both = filled[:, None] & filled[None, :]
    sy = h.sy[order][:, order]
    r = jnp.where(both, jnp.triu(sy), 0.0) + jnp.diag(jnp.where(filled, 0.0, 1.0))
    d = jnp.where(filled, jnp.diagonal(sy), 0.0)
    yy = jnp.where(both, h.yy[order][:, order], 0.0)
    newest = (h.count - 1) % m
    curvature, y_norm2 = h.sy[newest, newest], h.yy[newest, newest]
    gamma = jnp.where(y_norm2 > 0, curvature / jnp.where(y_norm2 > 0, y_norm2, 1.0), 1.0)
    a = jnp.where(filled, _rows_dot(h.s, v)[order], 0.0)  # S^T v (the spare row m is not in order)
    b = jnp.where(filled, _rows_dot(h.y, v)[order], 0.0)  # Y^T v
    x = jax.scipy.linalg.solve_triangular(r, a, lower=False)  # R^-1 S^T v
    p = jax.scipy.linalg.solve_triangular(r.T, d * x + gamma * (yy @ x) - gamma * b, lower=True)
    c_s = jnp.zeros(m + 1, p.dtype).at[order].set(p)
    c_y = jnp.zeros(m + 1, p.dtype).at[order].set(-gamma * x)

    def leaf(x_, s, y):
        flat = lambda buf, c: jnp.dot(c, buf, precision=jax.lax.Precision.HIGHEST)
        return gamma * x_ + (flat(s, c_s) + flat(y, c_y)).reshape(x_.shape)

    return jtu.tree_map(leaf, v, h.s, h.y)


class CompactLBFGS(optx.AbstractMinimiser):
    """``optimistix.LBFGS`` (inverse form, backtracking Armijo, Cauchy test), with the
    compact product of eq. 2.6 of Byrd et al. (1994) and no copies of the history; the
    same iterates up to rounding (tested against optimistix's)."""

    rtol: float
    atol: float
    norm: Callable[[PyTree], Scalar] = optx.max_norm
    history_length: int = 10

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> _State:
        m = self.history_length
        dtype = jnp.result_type(*jtu.tree_leaves(y))
        zeros = lambda: jtu.tree_map(lambda x: jnp.zeros((m + 1, x.size), x.dtype), y)  # + the spare row
        history = _History(jnp.array(0), zeros(), zeros(), jnp.zeros((m, m), dtype), jnp.zeros((m, m), dtype))
        return _State(
            first_step=jnp.array(True), y_eval=y, step_size=jnp.array(1.0, dtype),
            f=jnp.zeros(f_struct.shape, f_struct.dtype), grad=jtu.tree_map(jnp.zeros_like, y),
            newton=jtu.tree_map(jnp.zeros_like, y), aux=jtu.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux_struct),
            history=history, terminate=jnp.array(False), result=optx.RESULTS.successful,
            num_accepted_steps=jnp.array(0),
        )

    def step(self, fn, y, args, options, state: _State, tags):
        f_eval, lin_fn, aux_eval = jax.linearize(lambda z: fn(z, args), state.y_eval, has_aux=True)
        y_diff = jtu.tree_map(lambda a, b: a - b, state.y_eval, y)
        predicted = _dot(state.grad, y_diff)
        accept = state.first_step | ((f_eval - state.f <= _SLOPE * predicted) & (predicted <= 0))
        pick = lambda new, old: jtu.tree_map(lambda a, b: jnp.where(accept, a, b), new, old)
        step_size = jnp.where(accept, 1.0, _DECREASE * state.step_size)
        grad = jax.lax.cond(accept, lambda: jax.linear_transpose(lin_fn, state.y_eval)(jnp.ones((), f_eval.dtype))[0],
                            lambda: state.grad)
        g_diff = jtu.tree_map(lambda a, b: a - b, grad, state.grad)
        history = _push(state.history, y_diff, g_diff, accept & (_dot(y_diff, g_diff) > jnp.finfo(f_eval.dtype).eps))
        newton = pick(_inverse_hessian_mv(grad, history), state.newton)
        f_scale = self.atol + self.rtol * jnp.abs(f_eval)
        y_scale = jtu.tree_map(lambda z: self.atol + self.rtol * jnp.abs(z), state.y_eval)
        small = (self.norm(jtu.tree_map(lambda d, sc: jnp.abs(d) / sc, y_diff, y_scale)) < 1) & (
            jnp.abs(f_eval - state.f) / f_scale < 1)
        y_new = pick(state.y_eval, y)
        new = _State(
            first_step=jnp.array(False),
            y_eval=jtu.tree_map(lambda a, d: a - step_size * d, y_new, newton),
            step_size=step_size, f=jnp.where(accept, f_eval, state.f), grad=grad, newton=newton,
            aux=pick(aux_eval, state.aux), history=history, terminate=accept & ~state.first_step & small,
            result=optx.RESULTS.successful,
            num_accepted_steps=state.num_accepted_steps + accept.astype(state.num_accepted_steps.dtype),
        )
        # optimistix hands back the aux of the point accepted before this step (this one's
        # on the first step); the solve loop reads ``state.aux`` instead
        prev_aux = jtu.tree_map(lambda a, b: jnp.where(state.first_step, a, b), new.aux, state.aux)
        return y_new, new, prev_aux

    def terminate(self, fn, y, args, options, state: _State, tags):
        return state.terminate, state.result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}
