"""One inner minimisation of a jitted energy with optimistix (LBFGS or BFGS).

The caller's energy works in scaled coordinates (metres divided by a length, the median
target size) so that optimistix's first unit step along -g cannot tangle the mesh and its
y-tolerance means "fraction of an element". ``y`` may be any pytree of arrays.
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import itertools
import time
import weakref
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._errors import MeshoptError

__all__ = ["SolverOptions", "make_solver", "solve", "SolveOutcome", "BFGS_MAX_VARIABLES", "clear_caches"]

#: Dense BFGS stores a (2n x 2n) float64 matrix; above this many variables it needs > ~2 GB.
BFGS_MAX_VARIABLES = 16_000


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Options of one inner solve (immutable, hashable: it keys the compiled solve).

    ``rtol``/``atol`` are optimistix's Cauchy tolerances on the change of y (scaled
    coordinates, so ``atol=1e-4`` is 1e-4 of a median element) and of f.
    """

    name: str = "lbfgs"
    rtol: float = 1e-8
    atol: float = 1e-5
    max_steps: int = 400
    history_length: int = 10

    def __post_init__(self):
        if self.name not in ("lbfgs", "bfgs"):
            raise MeshoptError(f"solver must be 'lbfgs' or 'bfgs', got {self.name!r}")
        if self.max_steps < 1:
            raise MeshoptError(f"max_steps must be >= 1, got {self.max_steps}")


def make_solver(options: SolverOptions) -> optx.AbstractMinimiser:
    if options.name == "bfgs":
        return optx.BFGS(rtol=options.rtol, atol=options.atol)
    return optx.LBFGS(rtol=options.rtol, atol=options.atol, history_length=options.history_length)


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
    """What one inner solve did. ``values`` holds (total, f1, f2, f3) per function evaluation;
    ``traces``: compilations of the energy during this solve (0 when a compiled solve was reused)."""

    y: object
    steps: int
    result: str
    wall_s: float
    values: list[tuple[float, float, float, float]]
    runs: int = 1  # optimistix runs: 1 + the restarts (see solve)
    traces: int = 0

    @property
    def evaluations(self) -> int:
        return len(self.values)


EnergyParts = Callable[[object, object], tuple]
"""``parts(y, args) -> (total, f1, f2, f3)``: a pure JAX function of the variables."""


class _Tape:
    """The energies one solve evaluated, filled from the host callback (one per solve call,
    so that solves in two threads, or nested, never see each other's values)."""

    def __init__(self, progress, every: int):
        self.values: list[tuple[float, float, float, float]] = []
        self.progress, self.every = progress, every
        self.traces = 0

    def record(self, total, f1, f2, f3) -> None:
        self.values.append((float(total), float(f1), float(f2), float(f3)))
        if self.progress is not None and len(self.values) % self.every == 0:
            self.progress(len(self.values), float(total))


# The live tapes by token: the compiled solve passes its token to the host callback, which
# finds the tape here (a registry of the calls in flight, not shared recording state).
_LIVE: weakref.WeakValueDictionary[int, _Tape] = weakref.WeakValueDictionary()
_TOKENS = itertools.count(1)
# The tape of the solve being traced in this thread or task: tracing runs synchronously in
# the caller, so a context variable attributes each compilation to its own call.
_TRACING: contextvars.ContextVar[_Tape | None] = contextvars.ContextVar("meshopt_jax_tracing", default=None)


def _record(token, total, f1, f2, f3) -> None:
    tape = _LIVE.get(int(token))
    if tape is not None:
        tape.record(total, f1, f2, f3)


@functools.lru_cache(maxsize=64)
def _compiled_solve(parts: EnergyParts, options: SolverOptions):
    solver = make_solver(options)

    def energy(y, args):
        token, energy_args = args
        tape = _TRACING.get()
        if tape is not None:
            tape.traces += 1
        total, f1, f2, f3 = parts(y, energy_args)
        jax.debug.callback(_record, token, total, f1, f2, f3)
        return total

    @eqx.filter_jit
    def run(y0, args):
        sol = optx.minimise(energy, solver, y0, args, max_steps=options.max_steps, throw=False)
        return sol.value, sol.stats["num_steps"], sol.result

    return run


def clear_caches() -> None:
    """Forget the compiled solves (the next solve of each kind compiles again)."""
    _compiled_solve.cache_clear()


def solve(
    parts: EnergyParts,
    y0,
    energy_args,
    options: SolverOptions,
    progress=None,
    every: int = 50,
    restarts: int = 0,
) -> SolveOutcome:
    """Minimise ``parts(y, energy_args)[0]`` from ``y0`` (host driver).

    ``parts`` must be the same Python object across calls for the compiled solve to be
    reused; the arrays in ``y0`` and ``energy_args`` may change as long as their shapes
    do not. ``progress(evaluations, energy)``, if given, is called every ``every``
    evaluations from the host callback that records the energy.

    optimistix stops on small changes of y and f, not on the gradient, and after a step
    the backtracking search has shrunk a hundredfold both are small far from a minimum.
    With ``restarts=k`` a solve that stops so ("successful") within its first
    ``options.max_steps`` steps in total is run again from where it stopped, with a fresh
    history, at most k times; at a true minimum the rerun stops after a step or two. The
    outcome sums the steps and evaluations of all runs.
    """
    check_solver_size(options, sum(int(np.size(leaf)) for leaf in jax.tree_util.tree_leaves(y0)))
    run = _compiled_solve(parts, options)
    tape = _Tape(progress, max(1, int(every)))
    token = next(_TOKENS)
    _LIVE[token] = tape
    args = (jnp.asarray(token, dtype=jnp.int32), energy_args)
    reset = _TRACING.set(tape)
    t0 = time.perf_counter()
    steps, y = 0, jax.tree_util.tree_map(jnp.asarray, y0)
    try:
        for runs in range(1, restarts + 2):
            y, n, result = run(y, args)
            steps += int(n)
            result = _result_name(result)
            if result != "successful" or steps >= options.max_steps or (runs > 1 and int(n) <= 2):
                break
        y = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(y))
        jax.effects_barrier()  # every callback of this solve has run
    finally:
        _TRACING.reset(reset)
        _LIVE.pop(token, None)
    wall = time.perf_counter() - t0
    return SolveOutcome(y=y, steps=steps, result=result, wall_s=wall, values=tape.values, runs=runs, traces=tape.traces)


def _result_name(result) -> str:
    for name in ("successful", "max_steps_reached", "nonlinear_divergence", "nonlinear_max_steps_reached"):
        item = getattr(optx.RESULTS, name, None)
        if item is not None and bool(result == item):
            return name
    return "failed"
