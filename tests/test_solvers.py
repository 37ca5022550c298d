"""The inner solve: progress, the stopping tests, the loops kept by `_solve_store`, and the floor penalty."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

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
    """With the windowed test on, the solve stops where its last `window` evaluations
    lowered the energy by at most ftol of itself, before the budget; with it off the same
    solve runs on. Checked on the trace, which is itself checked against the accepted
    steps' values: the running last accepted energy, one entry per evaluation."""
    on = SolverOptions(atol=0.0, rtol=0.0, max_steps=300, window=5, ftol=1e-3)
    out = solve(_offset_parts, np.zeros(20), SCALES, on)
    assert out.stopped_by == "energy" and out.result == "successful" and out.steps < 300
    t, f = out.trace, out.values[:, 0]
    assert len(t) == out.evaluations and np.all(np.diff(t) <= 0)
    assert set(t.tolist()) <= set(f.tolist()) and t[-1] == f[-1] and set(f[1:].tolist()) <= set(t.tolist())
    assert 0 < t[-6] - t[-1] <= 1e-3 * abs(t[-1])
    # nowhere earlier did the test hold
    assert not any(0 < t[k - 5] - t[k] <= 1e-3 * abs(t[k]) for k in range(5, len(t) - 1))
    off = solve(_offset_parts, np.zeros(20), SCALES, SolverOptions(atol=0.0, rtol=0.0, max_steps=300))
    assert off.steps > out.steps


def _walled(y, args):
    """The quadratic behind a wall: +inf where any y passes 0.9 (its minimum, 1, lies past it)."""
    e = jnp.where(jnp.max(y) > 0.9, jnp.inf, 0.5 * jnp.sum(args * (y - 1.0) ** 2))
    zero = jnp.zeros(())
    return e, e, zero, zero


def test_the_energy_test_counts_rejected_steps():
    """Against a wall (+inf past 0.9) the backtracking search keeps rejecting steps: the
    solve stops on the energy test with fewer accepted steps than the window (so a test
    counted in accepted steps could not have stopped it yet); without the test it runs on
    to its budget."""
    opts = SolverOptions(atol=0.0, rtol=0.0, max_steps=300, window=20, ftol=1e-3)
    out = solve(_walled, np.zeros(20), SCALES, opts)
    assert out.stopped_by == "energy" and out.steps < 300 and len(out.values) <= 20
    t = out.trace
    assert t[-21] - t[-1] <= 1e-3 * abs(t[-1]) and np.isfinite(t).all()
    off = solve(_walled, np.zeros(20), SCALES, dataclasses.replace(opts, ftol=0.0))
    assert off.stopped_by == "budget" and off.steps == 300


def test_twice_the_window_with_no_step_accepted_stops_as_optimistix_s_test():
    """Where the search rejects ``2 window`` steps in a row the solve ends as on
    optimistix's small-change test ("tolerances"), so a restart with a fresh history
    follows; a run of rejections shorter than that goes on."""
    opts = SolverOptions(atol=0.0, rtol=0.0, max_steps=300, window=5, ftol=1e-3)
    out = solve(_walled, np.zeros(20), SCALES, opts)
    t = out.trace
    assert out.stopped_by == "tolerances" and out.steps < 300 and len(np.unique(t[-11:])) == 1
    accepted = np.flatnonzero(np.r_[True, t[1:] < t[:-1]])
    assert (np.diff(accepted) - 1).max() >= 5  # a run of a window's rejections that went on
    more = solve(_walled, np.zeros(20), SCALES, opts, restarts=2)
    assert more.runs > 1 and more.steps > out.steps and more.trace[-1] <= t[-1]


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


def _two_processes(tmp_path, keyed: bool = True):
    """Run one solve in a fresh process twice over the same cache folder (as two runs of
    the command line are); returns each one's printed traces and final energy."""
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
        if {keyed!r}:
            parts.solve_key = "test quadratic"
        out = solve(parts, np.zeros(20), jnp.asarray(np.geomspace(1.0, 30.0, 20)), SolverOptions())
        print(out.traces, repr(float(out.values[-1, 0])), out.steps)
    """)
    return [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
            for _ in range(2)]


def test_a_second_process_finds_the_exported_loop_and_compiles_nothing(tmp_path):
    """The loop is exported beside JAX's persistent cache: a second process neither traces
    it (traces 0) nor compiles anything new (JAX's cache holds the same entries), and it
    takes the same steps to the same energy."""
    first, second = _two_processes(tmp_path)
    assert first[0] == "1" and second[0] == "0", (first, second)
    assert first[1:] == second[1:]
    assert len(list((tmp_path / "meshopt_jax_loops").iterdir())) == 1
    entries = sorted(p.name for p in tmp_path.iterdir())
    _, third = _two_processes(tmp_path)
    assert third == second and sorted(p.name for p in tmp_path.iterdir()) == entries


def test_an_unusable_exported_loop_is_exported_again(tmp_path):
    first, _ = _two_processes(tmp_path)
    (stored,) = (tmp_path / "meshopt_jax_loops").iterdir()
    stored.write_bytes(b"not an exported loop")
    again, after = _two_processes(tmp_path)
    assert again[0] == "1" and after[0] == "0" and again[1:] == first[1:]


def test_an_energy_without_a_solve_key_stays_off_the_disk(tmp_path):
    first, second = _two_processes(tmp_path, keyed=False)
    assert first[0] == second[0] == "1" and first[1:] == second[1:]
    assert not (tmp_path / "meshopt_jax_loops").exists()


def _offset_parts(y, args):
    """The quadratic plus 1: its energy tends to 1, so the relative test can hold."""
    e = 1.0 + 0.5 * jnp.sum(args * (y - 1.0) ** 2)
    zero = jnp.zeros(())
    return e, e, zero, zero


def test_a_solve_s_own_ftol_overrides_the_options_without_a_compilation():
    """``solve(ftol=)``: the energy test of this solve only, an argument of the compiled loop:
    the same steps as the options' own ftol, from the loop compiled for another ftol."""
    base = dict(atol=0.0, rtol=0.0, max_steps=300, window=5)
    static = solve(_offset_parts, np.zeros(20), SCALES, SolverOptions(**base, ftol=1e-3))
    off = SolverOptions(**base, ftol=0.0)
    never = solve(_offset_parts, np.zeros(20), SCALES, off)
    assert static.stopped_by == "energy" and static.steps < never.steps
    given = solve(_offset_parts, np.zeros(20), SCALES, off, ftol=1e-3)
    assert given.traces == 0 and given.stopped_by == "energy"
    np.testing.assert_array_equal(given.values, static.values)


def _energy_setup(mesh, weights=(1.0, 15.0, 0.0, 2.0)):
    """parts, y = (xy, s) and args of the optimiser's energy on ``mesh`` (every vertex free)."""
    from meshopt_jax._energy import EnergyModes, energy_parts
    from test_optimize import _graded_field

    size, scale, n = _graded_field(mesh), 7.0, mesh.n_points
    grid, origin, spacing = size.jax_arrays()
    slide = {k: jnp.zeros(0) for k in ("knots", "lo", "hi")}
    slide.update(knots=jnp.asarray([0.0, 1.0]), knot_xy=jnp.zeros((2, 2)), index=jnp.zeros(0, int))
    y0 = jnp.asarray(mesh.points / scale)
    frame = (y0, jnp.zeros(n, bool), slide, jnp.ones(n))
    w = jnp.asarray([*weights, 0.0])
    args = (frame, jnp.asarray(mesh.triangles), jnp.ones(mesh.n_triangles), grid, origin, spacing,
            jnp.asarray(scale), w, None)
    parts = energy_parts(EnergyModes(gradient="exact", size_gradient="exact", with_fit=False))
    return parts, (y0, jnp.zeros(0)), args


def test_vertex_colours_never_repeat_within_a_triangle(random_mesh):
    from meshopt_jax._preconditioner import vertex_colours

    for seed in range(3):
        mesh = random_mesh(400, seed=seed)
        c = vertex_colours(mesh.triangles, mesh.n_points, seed=seed)
        t = c[mesh.triangles]  # (m, 3)
        assert (c >= 0).all()
        assert (t[:, 0] != t[:, 1]).all() and (t[:, 1] != t[:, 2]).all() and (t[:, 0] != t[:, 2]).all()
        valence = np.bincount(mesh.triangles.ravel(), minlength=mesh.n_points).max()
        assert c.max() + 1 <= valence + 1


def test_hessian_blocks_match_the_dense_hessian(random_mesh):
    """The coloured probes give, per vertex, the sum of the dense Hessian's blocks over the
    vertices of its colour (jax.hessian of the whole energy, independently); that is its
    own diagonal block up to the root means' rank-one coupling, a few per cent here."""
    import jax

    from meshopt_jax._preconditioner import hessian_blocks, vertex_colours

    mesh = random_mesh(120, seed=2)
    parts, (xy, s), args = _energy_setup(mesh)
    colours = vertex_colours(mesh.triangles, mesh.n_points)
    got = np.asarray(hessian_blocks(parts)(xy, s, args, jnp.asarray(colours), int(colours.max()) + 1))
    # reverse over reverse, as the probes: the energy has custom_vjp parts
    h = np.asarray(jax.jacrev(jax.grad(lambda p: parts((p, s), args)[0]))(xy))  # (n, 2, n, 2)
    same = colours[:, None] == colours[None, :]  # (n, n)
    probed = np.einsum("uivj,uv->uij", h, same.astype(float))
    np.testing.assert_allclose(got, probed, rtol=1e-8, atol=1e-10 * np.abs(h).max())
    own = np.einsum("uiuj->uij", h)
    assert np.abs(got - own).max() <= 0.1 * np.abs(own).max()


def test_block_scaling_evens_out_the_vertices_curvature():
    """M^T H M is the median curvature times I for every free vertex above the floor, the
    size scaling where the block is flat or the vertex fixed."""
    from meshopt_jax._preconditioner import block_scaling

    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 2, 2))
    h = np.einsum("nij,nkj->nik", a, a) + 0.5 * np.eye(2) * rng.uniform(1, 100, (50, 1, 1))  # SPD, spread 100x
    h[3] = 0.0  # flat: an unconnected vertex
    vscale = rng.uniform(0.5, 2.0, 50)
    free = np.ones(50, bool)
    free[7] = False
    b = h * vscale[:, None, None] ** 2  # the blocks in the size-scaled variables x / vscale
    m = block_scaling(b, vscale, free)
    lam = np.linalg.eigvalsh(b)
    typical = np.median(np.delete(lam.mean(axis=1), 7))
    mhm = np.einsum("nji,njk,nkl->nil", m, h, m)
    ok = free & (lam.min(axis=1) >= 0.05 * typical)
    np.testing.assert_allclose(mhm[ok], np.broadcast_to(typical * np.eye(2), mhm[ok].shape), rtol=1e-9, atol=1e-9 * typical)
    np.testing.assert_allclose(m[7], vscale[7] * np.eye(2))
    np.testing.assert_allclose(m[3], vscale[3] / np.sqrt(0.05) * np.eye(2))


def _quadratic_specs(n):
    return [jax.ShapeDtypeStruct((n,), np.float64)]


def test_the_store_reads_back_only_a_loop_for_these_inputs_and_this_platform(tmp_path):
    """`_solve_store._read`: a file written for other input shapes, or exported for another
    platform (a CUDA loop met by a CPU run), is refused, so the loop is exported again
    instead of failing in the solve."""
    from meshopt_jax import _solve_store as store

    start = lambda x: [x * 2.0]  # noqa: E731
    advance = lambda carry, leaves, until, ftol: [carry[0] + leaves[0] * ftol]  # noqa: E731
    path = tmp_path / "loop"
    store._write(path, *store._exported(start, advance, _quadratic_specs(3)))
    assert [p.name for p in tmp_path.iterdir()] == ["loop"]  # no temporary file left
    found = store._read(path, _quadratic_specs(3))
    assert found is not None
    loop = store.Loop(found[0].call, found[1].call)
    carry = loop.start([jnp.ones(3)])
    np.testing.assert_allclose(loop.advance(carry, [jnp.ones(3)], jnp.int32(1), jnp.float64(0.5))[0], 2.5)
    assert store._read(path, _quadratic_specs(4)) is None
    cuda = jax.export.export(jax.jit(start), platforms=["cuda"])(*_quadratic_specs(3))
    store._write(path, cuda, found[1])
    assert store._read(path, _quadratic_specs(3)) is None


def test_an_energy_that_cannot_be_exported_is_still_solved(tmp_path, monkeypatch):
    """A host callback in the energy (here a debug callback) cannot be exported: the loop is
    compiled with plain jit in memory, the same solve as without the callback."""
    from meshopt_jax import _solve_store as store

    monkeypatch.setattr(store, "store_dir", lambda: tmp_path)
    seen = []

    def parts_calling(y, a):
        e = 0.5 * jnp.sum(a * (y - 1.0) ** 2)
        jax.debug.callback(lambda v: seen.append(float(v)), e)
        return e, e, jnp.zeros(()), jnp.zeros(())

    parts_calling.solve_key = "a quadratic that calls back"
    out = solve(parts_calling, np.zeros(20), SCALES, SolverOptions())
    plain = solve(parts, np.zeros(20), SCALES, SolverOptions())
    assert seen and out.traces == 1 and out.steps == plain.steps
    np.testing.assert_allclose(out.values, plain.values, rtol=1e-12)
    assert not list(tmp_path.iterdir())  # nothing kept on disk


@pytest.mark.parametrize("exported", [False, True])
def test_chunks_and_restarts_reuse_one_compiled_loop(exported, tmp_path, monkeypatch):
    """A solve run in progress chunks and restarted (fresh start, the last run's points)
    compiles its start and its advance once each, jitted or exported: the weak-typed scalars
    of a start's carry and a restart's committed points used to key new compilations (7-10 s
    each at 1e4)."""
    from meshopt_jax import _solve_store as store

    monkeypatch.setattr(store, "store_dir", lambda: tmp_path if exported else None)

    def keyed(y, a):
        return parts(y, a)

    keyed.solve_key = "test quadratic, chunked"
    store.clear_caches()
    out = solve(keyed, np.zeros(20), SCALES, SolverOptions(atol=0.1, rtol=0.0, max_steps=200),
                progress=lambda n, f: None, every=3, restarts=3)
    assert out.runs > 1 and out.steps > 6
    (loop,) = store._MEMORY.values()
    assert loop._start._cache_size() == 1 and loop._advance._cache_size() == 1
    assert len(list(tmp_path.iterdir())) == int(exported)


@pytest.mark.parametrize("exported", [False, True])
def test_each_advance_donates_its_carry_and_the_solve_is_the_same(exported, tmp_path, monkeypatch):
    """The loop's carry is donated to the next advance (its buffers hold the new carry:
    about a fifth of the solve's memory at 1e5), jitted or exported; the driver never
    reads a carry it gave away, so the steps and values are those of a solve in one chunk."""
    from meshopt_jax import _solve_store as store

    monkeypatch.setattr(store, "store_dir", lambda: tmp_path if exported else None)
    given = []
    advance = store.Loop.advance

    def spy(self, carry, leaves, until, ftol):
        out = advance(self, carry, leaves, until, ftol)
        given.append([x for x in carry if isinstance(x, jax.Array) and x.size > 1])
        return out

    monkeypatch.setattr(store.Loop, "advance", spy)

    def keyed(y, a):
        return parts(y, a)

    keyed.solve_key = "test quadratic, donated"
    store.clear_caches()
    options = SolverOptions(atol=1e-9, rtol=0.0, max_steps=200)
    out = solve(keyed, np.zeros(20), SCALES, options, progress=lambda n, f: None, every=3)
    whole = solve(keyed, np.zeros(20), SCALES, options)
    assert len(given) > 2 and all(given)
    assert all(x.is_deleted() for carry in given for x in carry)
    assert out.steps == whole.steps
    np.testing.assert_array_equal(out.values, whole.values)
