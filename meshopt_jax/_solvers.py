"""One inner minimisation of a jitted energy with optimistix (LBFGS or BFGS).

The caller's energy works in scaled coordinates (metres divided by a length, the median
target size) so that optimistix's first unit step along -g cannot tangle the mesh and its
y-tolerance means "fraction of an element". ``y`` may be any pytree of arrays.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import _solve_store as solve_store
from ._compact_lbfgs import CompactLBFGS
from ._errors import MeshoptError

__all__ = ["SolverOptions", "make_solver", "solve", "SolveOutcome", "BFGS_MAX_VARIABLES", "clear_caches"]

#: Dense BFGS stores a (2n x 2n) float64 matrix; above this many variables it needs > ~2 GB.
BFGS_MAX_VARIABLES = 16_000


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Options of one inner solve (immutable, hashable: it keys the compiled solve).

    ``rtol``/``atol`` are optimistix's Cauchy tolerances on the change of y (scaled
    coordinates, so ``atol=1e-4`` is 1e-4 of a median element) and of f. ``window``,
    ``ftol``: a run has converged when its last ``window`` function evaluations (accepted
    steps or not) lowered the energy, but by at most ``ftol`` of its value (0: the test
    is off); twice as many with no step accepted stop it as optimistix's test does.
    """

    name: str = "lbfgs"
    rtol: float = 1e-8
    atol: float = 1e-5
    max_steps: int = 400
    history_length: int = 10
    window: int = 20
    ftol: float = 0.0

    def __post_init__(self):
        if self.name not in ("lbfgs", "bfgs"):
            raise MeshoptError(f"solver must be 'lbfgs' or 'bfgs', got {self.name!r}")
        if self.max_steps < 1:
            raise MeshoptError(f"max_steps must be >= 1, got {self.max_steps}")


def make_solver(options: SolverOptions) -> optx.AbstractMinimiser:
    """optimistix's BFGS, or our L-BFGS: optimistix's method with a faster step (`_compact_lbfgs`)."""
    if options.name == "bfgs":
        return optx.BFGS(rtol=options.rtol, atol=options.atol)
    return CompactLBFGS(rtol=options.rtol, atol=options.atol, history_length=options.history_length)


def check_solver_size(options: SolverOptions, n_variables: int) -> None:
    """Refuse dense BFGS where its (n x n) matrix would not fit comfortably in memory (host)."""
    if options.name == "bfgs" and n_variables > BFGS_MAX_VARIABLES:
        gb = 8.0 * n_variables**2 / 1e9
        raise MeshoptError(
            f"dense BFGS on {n_variables} variables would store a {n_variables} x {n_variables} "
            f"matrix ({gb:.1f} GB); use solver='lbfgs' (command line: --solver lbfgs; the limit is {BFGS_MAX_VARIABLES} variables)"
        )


@dataclasses.dataclass(frozen=True, eq=False)
class SolveOutcome:
    """What one inner solve did.

    ``values``: ``(k, 4)`` (total, f1, f2, f3) at each accepted step (the first row is the
    start); ``trace``: ``(evaluations,)`` the last accepted total after each evaluation
    (what the energy test reads); ``evaluations``: function evaluations (one per optimiser
    step, accepted or not); ``stopped_by``: "energy" (the windowed decrease test of
    ``SolverOptions``), "tolerances" (optimistix's Cauchy test, or ``2 window``
    evaluations with no step accepted), "budget" or "error"; ``traces``: traces of the
    solve's loop during this call (1 where it was compiled here, 0 where one in memory or,
    exported, on disk was reused: `_solve_store`)."""

    y: object
    steps: int
    result: str
    wall_s: float
    values: np.ndarray
    trace: np.ndarray
    runs: int = 1  # optimistix runs: 1 + the restarts (see solve)
    traces: int = 0
    stopped_by: str = "budget"

    @property
    def evaluations(self) -> int:
        return self.steps


EnergyParts = Callable[[object, object], tuple]
"""``parts(y, args) -> (total, f1, f2, f3)``: a pure JAX function of the variables."""

# Stop codes carried by the compiled loop.
_RUNNING, _TOLERANCES, _ENERGY, _ERROR = 0, 1, 2, 3
_STOPPED_BY = {_RUNNING: "budget", _TOLERANCES: "tolerances", _ENERGY: "energy", _ERROR: "error"}


def _loop_body(solver, fn, args, window: int, ftol):
    """One optimiser step, the accepted point's energies written to the buffer, and the
    stop tests (traced)."""

    def body(carry):
        y, state, values, trace, n_acc, k, stop, result = carry
        y, new, _ = solver.step(fn, y, args, {}, state, frozenset())
        accepted = new.num_accepted_steps > state.num_accepted_steps
        values = jnp.where(accepted, values.at[n_acc].set(new.aux), values)
        n_acc = n_acc + accepted.astype(n_acc.dtype)
        f_now = values[n_acc - 1, 0]
        trace = trace.at[k].set(f_now)
        terminate, result = solver.terminate(fn, y, args, {}, new, frozenset())
        # The energy test: the last ``window`` evaluations, rejected steps included, lowered
        # it, but by at most ftol of itself (counted in accepted steps, a search that keeps
        # shrinking its step ran on: zigzag's first polish solve took 239 evaluations for
        # 14 accepted steps). A window with no step accepted is no evidence yet: the search
        # may still be shrinking a step that then goes on (zigzag_smooth's second stage-2
        # round without snapping, 26 rejections in a row; stopped at 20 it ended at 871
        # against 0.90, so too after restarts). Twice the window (the step shrunk 2^40-fold,
        # 1e-12) is the small change optimistix's test stops on, and ends the same way
        # (restarted with a fresh history): zigzag's polish solves rejected 39-53 in a row
        # (273 steps a run instead of 411, its quality table unchanged; stopped as
        # converged, 227).
        f_then = trace[jnp.maximum(k - window, 0)]
        tested = ftol > 0  # ftol = 0: only the budget and optimistix's tolerances stop it
        flat = tested & (k >= window) & (f_now < f_then) & (f_then - f_now <= ftol * jnp.abs(f_now))
        stuck = tested & (k >= 2 * window) & (f_now == trace[jnp.maximum(k - 2 * window, 0)])
        failed = result != optx.RESULTS.successful
        stop = jnp.where(failed, _ERROR,
                         jnp.where(terminate | stuck, _TOLERANCES, jnp.where(flat, _ENERGY, _RUNNING)))
        return y, new, values, trace, n_acc, k + 1, stop.astype(k.dtype), result

    return body


def _is_leaf_array(x) -> bool:
    """``eqx.is_array`` for the shapes ``filter_eval_shape`` gives: advance partitions the
    carry's shapes as start partitioned its arrays, so the leaves line up in one order
    (both come from the same ``carry0``; a count that differs raises in tree_unflatten)."""
    return eqx.is_array(x) or isinstance(x, jax.ShapeDtypeStruct)


def _loop_functions(parts: EnergyParts, options: SolverOptions, treedef):
    """``(start, advance)`` over flat lists of arrays (traced; `_solve_store` exports them).

    ``start(*leaves)``: the loop's carry at y0, where ``leaves`` is the flattened
    ``(y0, args)``; ``advance(carry, leaves, until, ftol)``: up to ``until`` steps in all.
    The carry is the array leaves of (y, solver state, values, trace, accepted, steps,
    stop, result), so its last six are the energies buffer, the trace, the accepted count,
    the step count, the stop code and the result. No host callback: the whole loop can be exported."""
    solver = make_solver(options)
    cap = options.max_steps

    def fn(y, args):
        total, f1, f2, f3 = parts(y, args)
        return total, jnp.stack([total, f1, f2, f3])

    def carry0(y0, args):
        f_struct, aux_struct = jax.eval_shape(lambda: fn(y0, args))
        state = solver.init(fn, y0, args, {}, f_struct, aux_struct, frozenset())
        values = jnp.full((cap + 1, 4), jnp.nan, dtype=f_struct.dtype)
        trace = jnp.full((cap,), jnp.nan, dtype=f_struct.dtype)
        zero = jnp.zeros((), jnp.int32)
        return y0, state, values, trace, zero, zero, zero, optx.RESULTS.successful

    def start(*leaves):
        y0, args = jax.tree_util.tree_unflatten(treedef, leaves)
        return jax.tree_util.tree_leaves(eqx.filter(carry0(y0, args), eqx.is_array))

    def advance(carry, leaves, until, ftol):
        y, args = jax.tree_util.tree_unflatten(treedef, leaves)
        # The solver's state holds non-array leaves (jaxprs of its operators): rebuild them
        # from the start's shapes and loop over the arrays only, as optimistix's own
        # iterative_solve does.
        dynamic, static = eqx.partition(eqx.filter_eval_shape(carry0, y, args), _is_leaf_array)
        dynamic = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(dynamic), carry)
        body = _loop_body(solver, fn, args, options.window, ftol)

        def step(d):
            return eqx.partition(body(eqx.combine(d, static)), eqx.is_array)[0]

        dynamic = jax.lax.while_loop(lambda d: (d[5] < until) & (d[6] == _RUNNING), step, dynamic)
        return jax.tree_util.tree_leaves(dynamic)

    return start, advance


def clear_caches() -> None:
    """Forget the compiled solves held in memory (the next solve of each kind is found on
    disk where JAX's persistent cache is on, else compiled again)."""
    solve_store.clear_caches()


def _run(loop, leaves, cap: int, progress, every: int, done: int, ftol):
    """One optimistix run from ``leaves`` (the flat (y, args)): chunks of ``every`` steps
    between progress reports. Returns the flat carry, its steps and its stop code."""
    carry = loop.start(leaves)
    chunk = every if progress is not None else cap
    k = 0
    while True:
        carry = loop.advance(carry, leaves, jnp.asarray(min(k + chunk, cap), jnp.int32), ftol)
        k, stop = int(carry[-3]), int(carry[-2])
        if progress is not None:
            progress(done + k, float(carry[-6][max(int(carry[-4]) - 1, 0), 0]))
        if stop != _RUNNING or k >= cap:
            return carry, k, stop


def solve(
    parts: EnergyParts,
    y0,
    energy_args,
    options: SolverOptions,
    progress=None,
    every: int = 50,
    restarts: int = 0,
    budget: int | None = None,
    ftol: float | None = None,
) -> SolveOutcome:
    """Minimise ``parts(y, energy_args)[0]`` from ``y0`` (host driver).

    ``budget``: this solve's step budget, at most ``options.max_steps`` (the compiled
    loop's; a smaller one reuses it).

    ``parts`` must be the same Python object across calls (or carry the same
    ``solve_key``, which also keeps the loop on disk: `_solve_store`) for the compiled solve to be
    reused; the arrays in ``y0`` and ``energy_args`` may change as long as their shapes
    do not. ``progress(evaluations, energy)``, if given, is called every ``every`` steps
    (the compiled loop runs in chunks between the calls).

    A run stops when the energy has converged (``SolverOptions.window``, ``ftol``), on
    optimistix's Cauchy test, on an error, or at the step budget. optimistix's test is on
    small changes of y and f, which a step the backtracking search shrank a hundredfold
    also gives far from a minimum: with ``restarts=k`` a run that stops so within the
    budget is run again from where it stopped, with a fresh history, at most k times; at
    a true minimum the rerun stops after a step or two. The outcome sums the runs.

    ``ftol``: this solve's energy test (None: ``options.ftol``); like ``budget`` it is an
    argument of the compiled loop, so a stage may set its own without a compilation.
    """
    check_solver_size(options, sum(int(np.size(leaf)) for leaf in jax.tree_util.tree_leaves(y0)))
    cap = options.max_steps if budget is None else max(1, min(int(budget), options.max_steps))
    f = jnp.asarray(options.ftol if ftol is None else float(ftol), jnp.float64)
    t0 = time.perf_counter()
    y = jax.tree_util.tree_map(jnp.asarray, y0)
    leaves, treedef = jax.tree_util.tree_flatten((y, jax.tree_util.tree_map(jnp.asarray, energy_args)))
    y_treedef, n_y = jax.tree_util.tree_structure(y), len(jax.tree_util.tree_leaves(y))
    loop, traces = solve_store.loop_for(parts, options, leaves, treedef, lambda: _loop_functions(parts, options, treedef))
    steps, values, trace = 0, [], []
    for runs in range(1, restarts + 2):
        carry, n, stop = _run(loop, leaves, cap, progress, max(1, int(every)), steps, f)
        steps += n
        leaves = [*carry[:n_y], *leaves[n_y:]]  # a restart goes on from here
        values.append(np.asarray(carry[-6])[: int(carry[-4])])
        trace.append(np.asarray(carry[-5])[:n])
        result = "nonlinear_max_steps_reached" if stop == _RUNNING else _result_name(carry[-1])
        if stop != _TOLERANCES or steps >= cap or (runs > 1 and n <= 2):
            break
    y = jax.tree_util.tree_unflatten(y_treedef, [np.asarray(a) for a in jax.block_until_ready(carry[:n_y])])
    wall = time.perf_counter() - t0
    return SolveOutcome(y=y, steps=steps, result=result, wall_s=wall, values=np.concatenate(values),
                        trace=np.concatenate(trace), runs=runs,
                        traces=traces, stopped_by=_STOPPED_BY[stop])


def _result_code(item) -> int:
    """The integer an optimistix RESULTS item carries in a loop's carry (its one array leaf)."""
    return int(jax.tree_util.tree_leaves(item)[0])


def _result_name(code) -> str:
    """The name of the RESULTS item whose code the carry holds (see `_result_code`)."""
    for name in ("successful", "max_steps_reached", "nonlinear_divergence", "nonlinear_max_steps_reached"):
        item = getattr(optx.RESULTS, name, None)
        if item is not None and _result_code(item) == int(code):
            return name
    return "failed"
