"""The inner solve: progress from the recording callback, and the floor penalty."""

import jax.numpy as jnp
import numpy as np

from meshopt_jax._energy import floor_penalty
from meshopt_jax._solvers import SolverOptions, solve

FLOOR_Q = FLOOR_DI = 0.5  # the EnergyOptions defaults

SCALES = jnp.asarray(np.geomspace(1.0, 30.0, 20))


def parts(y, args):
    e = 0.5 * jnp.sum(args * (y - 1.0) ** 2)
    zero = jnp.zeros(())
    return e, e, zero, zero


def test_progress_is_reported_every_few_evaluations():
    seen = []
    out = solve(parts, np.zeros(20), SCALES, SolverOptions(), progress=lambda n, f: seen.append((n, f)), every=5)
    np.testing.assert_allclose(out.y, 1.0, atol=1e-4)
    # every 5 steps, and once where the solve stopped
    expect = [*range(5, out.evaluations, 5), out.evaluations]
    assert [n for n, _ in seen] == expect
    # The energy reported is the last accepted one, which only decreases.
    energies = [f for _, f in seen]
    assert energies == sorted(energies, reverse=True) and energies[-1] == out.values[-1][0]
    # The same solve without progress gives the same result (progress runs it in chunks).
    again = solve(parts, np.zeros(20), SCALES, SolverOptions())
    assert again.evaluations == out.evaluations
    np.testing.assert_array_equal(again.values, out.values)
    np.testing.assert_array_equal(again.y, out.y)


def test_the_energy_test_stops_a_solve_whose_energy_no_longer_falls():
    """With the windowed test on, the solve stops where its last `window` accepted steps
    lowered the energy by at most ftol of itself (checked on the recorded values), before
    the budget; with it off the same solve runs on."""
    on = SolverOptions(atol=0.0, rtol=0.0, max_steps=300, window=5, ftol=1e-3)
    out = solve(parts, np.zeros(20), SCALES, on)
    assert out.stopped_by == "energy" and out.result == "successful" and out.steps < 300
    f = out.values[:, 0]
    assert f[-6] - f[-1] <= 1e-3 * abs(f[-1])
    # nowhere earlier did the test hold
    assert all(f[k - 5] - f[k] > 1e-3 * abs(f[k]) for k in range(5, len(f) - 1))
    off = solve(parts, np.zeros(20), SCALES, SolverOptions(atol=0.0, rtol=0.0, max_steps=300))
    assert off.steps > out.steps


def test_floor_penalty_is_zero_above_the_floors_and_quadratic_below():
    q = jnp.asarray([1.0, 0.9, FLOOR_Q, 0.3, 0.1])
    di = jnp.asarray([1.0, 1.2, 0.7, FLOOR_DI, 0.2])
    expect = (FLOOR_Q - 0.3) ** 2 + (FLOOR_Q - 0.1) ** 2 + (FLOOR_DI - 0.2) ** 2
    np.testing.assert_allclose(float(floor_penalty(q, di)), expect, rtol=1e-12)
    assert float(floor_penalty(jnp.asarray([0.8, 0.95]), jnp.asarray([0.9, 1.1]))) == 0.0


def test_restarts_continue_a_solve_that_stopped_on_small_changes():
    # Loose Cauchy tolerances stop L-BFGS on the ill-conditioned quadratic short of its minimum.
    opts = SolverOptions(atol=0.1, rtol=0.0, max_steps=200)
    once = solve(parts, np.zeros(20), SCALES, opts)
    assert once.result == "successful" and once.steps < 50
    more = solve(parts, np.zeros(20), SCALES, opts, restarts=3)
    assert more.steps > once.steps and more.evaluations > once.evaluations
    assert once.runs == 1 and more.runs > 1
    assert more.values[-1][0] < 0.5 * once.values[-1][0]
    # At the minimum a rerun stops within a couple of steps.
    done = solve(parts, np.ones(20), SCALES, opts, restarts=3)
    assert done.result == "successful" and done.steps <= 4


def test_the_compiled_solve_goes_into_the_persistent_cache(tmp_path):
    """No host callback in the compiled loop, so JAX's persistent compilation cache keeps
    it: a second process finds it there (a fresh process, as a second run is)."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import jax, numpy as np, jax.numpy as jnp
        jax.config.update("jax_enable_x64", True)
        jax.config.update("jax_compilation_cache_dir", {str(tmp_path)!r})
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        from meshopt_jax._solvers import SolverOptions, solve
        def parts(y, a):
            e = 0.5 * jnp.sum(a * (y - 1.0) ** 2)
            return e, e, jnp.zeros(()), jnp.zeros(())
        out = solve(parts, np.zeros(20), jnp.asarray(np.geomspace(1.0, 30.0, 20)), SolverOptions())
        print(out.traces)
    """)
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    entries = sorted(p.name for p in tmp_path.iterdir())
    # the solver's loop and its start are there (JAX leaves out executables with host callbacks)
    assert any(e.startswith("jit_advance-") for e in entries), (entries, first.stderr[-2000:])
    assert any(e.startswith("jit_start-") for e in entries), entries
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    # the second process compiled nothing new: the cache holds the same entries
    assert sorted(p.name for p in tmp_path.iterdir()) == entries, second.stderr[-2000:]
