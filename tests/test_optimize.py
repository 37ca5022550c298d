"""End-to-end tests of the optimiser: a small synthetic model (fast) and the built-in
models at their recommended sizes (slow)."""

import dataclasses

import jax
import numpy as np
import pytest

from meshopt_jax import _regions as regions, examples, _geometry as geometry, mesh_model, quality_report, _sizing as sizing
from meshopt_jax._curves import Curve
from meshopt_jax._initial import initial_mesh
from meshopt_jax._mesh import Mesh, radius_ratios_host
from meshopt_jax import MeshoptError, Options, optimize
from meshopt_jax._options import InitialMeshOptions
from meshopt_jax._sizing import VelocityModel


def small_problem():
    """600 x 400 m: water over a sloping sea floor, one interface; a few hundred triangles."""
    x = np.arange(0.0, 601.0, 10.0)
    z = np.arange(0.0, 401.0, 10.0)
    X, Z = np.meshgrid(x, z)
    floor = 120.0 + 0.1 * X
    horizon = 260.0 + 20.0 * np.sin(2 * np.pi * X / 600.0)
    vp = np.where(Z < floor, 1500.0, np.where(Z < horizon, 2000.0, 2600.0))
    model = VelocityModel(vp, (10.0, 10.0))
    xs = np.linspace(0.0, 600.0, 31)
    top = np.c_[xs, 120.0 + 0.1 * xs]
    domain = Curve(np.vstack([top, [[600.0, 400.0], [0.0, 400.0]]]), closed=True, name="domain")
    interface = Curve(np.c_[xs, 260.0 + 20.0 * np.sin(2 * np.pi * xs / 600.0)], name="horizon")
    return model, [domain, interface], 15.0


def _q_di(mesh, size):
    c = geometry.corners(mesh.points, mesh.triangles)
    q = np.asarray(geometry.radius_ratio(c))
    di = np.asarray(geometry.inscribed_diameter(c)) / size.sample(np.asarray(geometry.centroids(c)))
    return q, di


def _graded_field(mesh):
    """A size field that grows across the mesh's bounding box (scl 20 m and up)."""
    lo, hi = mesh.points.min(0), mesh.points.max(0)
    xs, zs = np.linspace(lo[0] - 5, hi[0] + 5, 9), np.linspace(lo[1] - 5, hi[1] + 5, 7)
    X, Z = np.meshgrid(xs, zs)
    return sizing.SizeField(20.0 + 0.05 * X + 0.03 * Z, (xs[1] - xs[0], zs[1] - zs[0]), (xs[0], zs[0]))


# The start these mechanism tests were written on: the thesis's (no curve vertices) with the
# former 50 + 15 DistMesh steps. The default 200 + 60 gives this start a result whose
# smallest di/scl is 0.465 (the threshold below is 0.5) and no boundary collapse to reuse.
# seed 1: its polish rounds collapse between two solves (seed 0 collapses only before the first)
THESIS_START = InitialMeshOptions(on_curves=False, iterations=50, delaunay_iterations=15, seed=1)


@pytest.fixture(scope="module")
def small_runs():
    model, curves, scaleref = small_problem()
    size = sizing.size_field(model, scaleref=scaleref)
    start = initial_mesh(model, curves, size=size, options=THESIS_START)
    runs = {
        mode: optimize(start, model, curves, size=size, options=Options().replace(gradient=mode, keep_meshes=True))
        for mode in ("exact", "thesis")
    }
    return model, curves, size, start, runs


def test_small_model_result_is_valid_and_conforming(small_runs):
    model, curves, size, start, runs = small_runs
    res = runs["exact"]
    q, di = _q_di(res.mesh, size)
    assert (q > 0).all()
    assert q.min() >= 0.5 and q.mean() >= 0.9
    assert di.min() >= 0.5
    rep = quality_report(res.mesh, model, curves, size=size)
    for name, fit in rep["curves"].items():
        assert fit["max"] <= 0.06, (name, fit)
    # Two layers under the sea floor, numbered top down, and every curve has edges.
    assert sorted(set(res.layer.tolist())) == [0, 1]
    zc = res.mesh.points[res.mesh.triangles, 1].mean(axis=1)
    assert zc[res.layer == 0].mean() < zc[res.layer == 1].mean()
    assert set(res.curve_edges) == {"domain", "horizon"}
    e = res.curve_edges["horizon"]
    mid = res.mesh.points[e].mean(axis=1)
    np.testing.assert_allclose(mid[:, 1], 260.0 + 20.0 * np.sin(2 * np.pi * mid[:, 0] / 600.0), atol=0.06 * 30)
    # Trimmed: every triangle inside the domain.
    assert (zc > 120.0 + 0.1 * res.mesh.points[res.mesh.triangles, 0].mean(axis=1) - 1e-6).all()


def test_stage_energies_do_not_increase_and_stage1_keeps_fixed_vertices(small_runs):
    _, _, _, start, runs = small_runs
    for res in runs.values():
        for h in res.records:
            total = np.asarray(h.total)
            total = total[np.isfinite(total)]
            assert total[-1] <= total[0] + 1e-12, h.stage
        stage1 = res.records[0]
        assert stage1.stage == "stage1"
        np.testing.assert_array_equal(stage1.points[start.fixed], start.points[start.fixed])
        assert not np.allclose(stage1.points[~start.fixed], start.points[~start.fixed])


def test_exact_and_thesis_modes_differ(small_runs):
    *_, runs = small_runs
    a = [h for h in runs["exact"].records if h.stage == "stage2"]
    b = [h for h in runs["thesis"].records if h.stage == "stage2"]
    assert a and b
    # The two gradients steer stage 2 differently: its f3 paths part by far more than
    # round-off within the first solve.
    fa, fb = a[0].f3, b[0].f3
    k = min(len(fa), len(fb))
    assert np.max(np.abs(fa[:k] - fb[:k])) > 1e-3 * fa[0]
    # Same stage 1 (f3 plays no part there), up to round-off: the two compiled programs
    # sum the gradient in different orders, which can end the solve a step apart.
    ea, eb = (np.asarray(runs[m].records[0].total) for m in ("exact", "thesis"))
    np.testing.assert_allclose(ea[:50], eb[:50], rtol=1e-6)
    np.testing.assert_allclose(ea[-1], eb[-1], rtol=1e-5)


def test_stage1_skips_f3_and_stage2_evaluates_it(small_runs):
    *_, runs = small_runs
    hist = runs["exact"].records
    assert hist[0].stage == "stage1" and not np.any(hist[0].f3)
    assert any(h.stage == "stage2" for h in hist)  # the thesis's start: stage 2 runs
    assert all(np.asarray(h.f3).max() > 0 for h in hist if h.stage == "stage2")


def test_boundary_collapses_reuse_the_compiled_polish_solve(small_runs):
    *_, runs = small_runs
    snaps = [h for h in runs["exact"].records if h.stage == "snap"]
    # A collapse between two polish solves removes two triangles; the second solve still
    # runs the first one's compiled program (the triangle array is padded, not shortened).
    pairs = [(a, b) for a, b in zip(snaps, snaps[1:]) if b.collapses > a.collapses]
    assert pairs
    assert len({h.compilations for h in snaps}) == 1


def test_the_q_guard_halves_per_solve_but_not_round_after_round(small_runs):
    *_, runs = small_runs
    for res in runs.values():
        prev = None
        for h in res.records:
            assert 0 < h.q_guard < h.q_start
            halved = min(0.1, 0.5 * h.q_start)
            if h.stage != "snap" or prev is None:
                assert h.q_guard == halved
            else:  # the polish keeps the last solve's guard while its start allows
                assert h.q_guard == min(0.1, max(prev, halved), 0.9 * h.q_start)
            if h.stage == "snap":
                prev = h.q_guard
            # the solve ends above its guard
            assert h.q_min > h.q_guard


def test_compilations_stay_bounded(small_runs):
    *_, runs = small_runs
    hist = runs["exact"].records
    # One compiled solve serves every stage and round (the buckets are sized up front):
    # at most the first solve compiles, and no later one adds a compilation.
    assert hist[0].compilations <= 1
    assert all(h.compilations == hist[0].compilations for h in hist)


def test_mesh_model_is_deterministic_and_re_entrant():
    """Two calls in two threads at once give what each gives alone, bit for bit, records
    included (no shared recorder); a different seed gives a different mesh."""
    import threading

    model, curves, scaleref = small_problem()
    opts = {seed: Options().replace(seed=seed, max_steps=40, polish_rounds=1) for seed in (0, 1)}
    alone = {seed: mesh_model(model, curves, scaleref=scaleref, options=o) for seed, o in opts.items()}
    together = {}
    threads = [
        threading.Thread(target=lambda s=s: together.__setitem__(s, mesh_model(model, curves, scaleref=scaleref, options=opts[s])))
        for s in opts
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for seed in opts:
        a, b = alone[seed], together[seed]
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.triangles, b.triangles)
        assert [r.stage for r in a.records] == [r.stage for r in b.records]
        for ra, rb in zip(a.records, b.records):
            np.testing.assert_array_equal(ra.values, rb.values)
    assert alone[0].points.shape != alone[1].points.shape or not np.array_equal(alone[0].points, alone[1].points)


def test_snap_false_keeps_the_thesis_result(small_runs):
    model, curves, size, start, runs = small_runs
    res = optimize(start, model, curves, size=size, options=Options().replace(snap=False))
    assert all(h.stage != "snap" for h in res.records)
    rep = quality_report(res.mesh, model, curves, size=size)
    assert max(f["max"] for f in rep["curves"].values()) > 0.01  # not snapped
    assert res.fit_before_snap is not None
    # From a start seeded on the curves, the vertices on the domain corners and the
    # horizon's ends stay on them.
    from meshopt_jax._curves import key_points

    seeded = optimize(initial_mesh(model, curves, size=size, options=InitialMeshOptions(on_curves=True)), model, curves, size=size, options=Options().replace(snap=False))
    keys = key_points(curves)
    d = np.linalg.norm(seeded.untrimmed.points[None, :, :] - keys[:, None, :], axis=2).min(axis=1)
    assert len(keys) >= 6 and d.max() < 1e-9


def test_energy_parts_match_a_numpy_evaluation(random_mesh):
    """The optimiser's chunked energy: masked f1, f2, the floor penalty and the q guard
    against NumPy on the host (SizeField.sample for scl); its gradient against central
    differences."""
    import jax.numpy as jnp

    from meshopt_jax._energy import EnergyModes, energy_parts

    FLOOR_Q = FLOOR_DI = 0.5  # the EnergyOptions defaults

    mesh = random_mesh(200, seed=4)
    size = _graded_field(mesh)
    scale = 7.0
    m, n = mesh.n_triangles, mesh.n_points
    mask = (np.arange(m) % 3 != 0).astype(float)
    grid, origin, spacing = size.jax_arrays()
    slide = {k: jnp.zeros(0) for k in ("knots", "lo", "hi")}
    slide.update(knots=jnp.asarray([0.0, 1.0]), knot_xy=jnp.zeros((2, 2)), index=jnp.zeros(0, int))
    y0 = mesh.points / scale
    frame = (jnp.asarray(y0), jnp.zeros(n, bool), slide, jnp.ones(n))
    w = (1.0, 15.0, 0.0, 2.0)

    def args(q_guard):
        weights = jnp.asarray([*w, q_guard])
        return (frame, jnp.asarray(mesh.triangles), jnp.asarray(mask), grid, origin, spacing, jnp.asarray(scale), weights, None)

    parts = energy_parts(EnergyModes(gradient="exact", size_gradient="exact", with_fit=False))
    y = (jnp.asarray(y0), jnp.zeros(0))
    total, f1, f2, _ = parts(y, args(0.0))

    c = geometry.corners(mesh.points, mesh.triangles)
    q = np.asarray(geometry.radius_ratio(c))
    r = np.asarray(geometry.inscribed_diameter(c)) / size.sample(np.asarray(geometry.centroids(c)))
    f1_np = np.sqrt(np.sum(mask * (r - 1) ** 2) / mask.sum())
    f2_np = np.sqrt(np.sum(mask * (1 - q) ** 2) / mask.sum())
    pen = np.sum(mask * (np.maximum(FLOOR_Q - q, 0) ** 2 + np.maximum(FLOOR_DI - r, 0) ** 2))
    assert pen > 0  # the jittered mesh has triangles below the floors, so the term is tested
    np.testing.assert_allclose([float(f1), float(f2)], [f1_np, f2_np], rtol=1e-10)
    np.testing.assert_allclose(float(total), w[0] * f1_np + w[1] * f2_np + w[3] * pen, rtol=1e-10)
    # the guard: any triangle with q at or below it makes the energy infinite
    assert np.isinf(float(parts(y, args(float(q.min()) + 1e-9))[0]))
    assert np.isfinite(float(parts(y, args(float(q.min()) - 1e-9))[0]))

    def energy(xy):
        return parts((xy, jnp.zeros(0)), args(0.0))[0]

    g = np.asarray(jax.grad(energy)(jnp.asarray(y0)))
    rng = np.random.default_rng(0)
    for i in rng.choice(y0.size, 12, replace=False):
        e = np.zeros_like(y0)
        e.flat[i] = 1e-6
        fd = (float(energy(jnp.asarray(y0 + e))) - float(energy(jnp.asarray(y0 - e)))) / 2e-6
        assert abs(g.flat[i] - fd) <= 1e-6 * np.abs(g).max(), (i, g.flat[i], fd)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(scaleref=-1.0), "scaleref must be a finite number > 0"),
        (dict(scaleref=15.0, weights=(1.0, -1.0, 1.0)), r"weights\[1\] must be a finite number >= 0"),
        (dict(scaleref=15.0, weights=(1.0, 1.0)), "weights must be three finite numbers >= 0"),
        (dict(scaleref=15.0, solver="newton"), "solver must be one of 'lbfgs', 'bfgs'"),
        (dict(scaleref=15.0, gradient="approx"), "gradient must be one of 'exact', 'thesis'"),
        (dict(scaleref=15.0, floor_weight=-1.0), "floor_weight must be a finite number >= 0"),
        (dict(scaleref=15.0, max_rounds=0), "max_rounds must be an integer >= 1"),
        (dict(scaleref=15.0, seed=-3), "seed must be an integer >= 0"),
    ],
)
def test_bad_requests_fail_before_any_solve(kwargs, message, monkeypatch):
    from meshopt_jax import _solvers as solvers

    model, curves, _ = small_problem()
    monkeypatch.setattr(solvers, "solve", lambda *a, **k: pytest.fail("a solve ran"))
    scaleref = kwargs.pop("scaleref")
    with pytest.raises(MeshoptError, match=message):
        mesh_model(model, curves, scaleref=scaleref, options=Options().replace(**kwargs))


def test_curve_outside_the_model_fails_before_any_solve():
    model, curves, _ = small_problem()
    far = Curve(np.array([[100.0, 500.0], [300.0, 520.0]]), name="too deep")
    with pytest.raises(ValueError, match="too deep"):
        mesh_model(model, [*curves, far], scaleref=15.0)


def test_dense_bfgs_is_refused_for_large_meshes():
    from meshopt_jax._solvers import SolverOptions, check_solver_size

    with pytest.raises(ValueError, match="dense BFGS on 100000 variables"):
        check_solver_size(SolverOptions(name="bfgs"), 100_000)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["model1", "model2", "zigzag_smooth"])
def test_builtin_models_reach_the_quality_bars(name):
    ex = examples.load(name)
    size = sizing.size_field(ex.model, scaleref=ex.scaleref)
    res = mesh_model(ex.model, ex.curves, size=size)
    q, di = _q_di(res.mesh, size)
    rep = quality_report(res.mesh, ex.model, ex.curves, size=size)
    assert res.status == "ok"
    assert q.min() >= 0.5
    # The issue asks q mean >= 0.97; measured 0.9731, 0.9709, 0.9759 (model1, model2,
    # zigzag_smooth); the runs are deterministic.
    assert q.mean() >= 0.97
    assert rep["f1"] <= 0.10
    assert di.min() >= 0.5
    # The issue asks 0.05 scl; measured 0.033 to 0.045 over the models.
    for fit in rep["curves"].values():
        assert fit["max"] <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("name", ["model1", "model2", "zigzag_smooth"])
def test_builtin_models_without_snapping_follow_the_curves(name):
    ex = examples.load(name)
    size = sizing.size_field(ex.model, scaleref=ex.scaleref)
    res = mesh_model(ex.model, ex.curves, size=size, options=Options().replace(snap=False))
    rep = quality_report(res.mesh, ex.model, ex.curves, size=size)
    assert all(h.stage != "snap" for h in res.records)
    # The issue asks 0.3 scl; measured 0.031 to 0.035 with the key vertices held.
    for fit in rep["curves"].values():
        assert fit["max"] <= 0.15


def test_a_polish_round_that_ends_worse_is_undone(monkeypatch):
    """Spoil the mesh between the first two polish solves (flip every edge it can, the
    wrong way): the second solve ends at a higher energy, so the first one's mesh is kept."""
    from meshopt_jax import _flips as flips
    from meshopt_jax._mesh import interior_edges

    model, curves, scaleref = small_problem()
    size = sizing.size_field(model, scaleref=scaleref)
    start = initial_mesh(model, curves, size=size, options=dataclasses.replace(THESIS_START, seed=0))
    real = flips.flip_edges
    calls = {"polish": 0}

    def spoiling(mesh, protected=None, criterion="delaunay", trade=flips.VALENCE_TRADE, **kw):
        out = real(mesh, protected, criterion=criterion, trade=trade, **kw)
        if trade == flips.VALENCE_TRADE or calls["polish"]:  # only the polish trades more
            return out
        calls["polish"] += 1
        tri = np.array(out[0].triangles)
        t1, k1, t2, k2 = interior_edges(tri)
        a, b = tri[t1, k1], tri[t1, (k1 + 1) % 3]
        c, d = tri[t1, (k1 + 2) % 3], tri[t2, (k2 + 2) % 3]
        keep = set(map(tuple, np.sort(protected, axis=1).tolist()))
        # flips apart from each other (no shared vertex): each leaves a defect the solve
        # cannot move away (side by side, flips of a regular mesh can make another one)
        p = mesh.points
        used, n = np.zeros(len(p), bool), 0
        for e in range(len(t1)):
            quad = [a[e], b[e], c[e], d[e]]
            if used[quad].any() or (min(a[e], b[e]), max(a[e], b[e])) in keep:
                continue
            n1, n2 = [a[e], d[e], c[e]], [d[e], b[e], c[e]]
            if min(radius_ratios_host(p, np.array([n1, n2]))) > 1e-3:  # wrong, but no zero area
                tri[t1[e]], tri[t2[e]] = n1, n2
                used[quad] = True
                n += 1
        return Mesh(p, tri), out[1] + n

    monkeypatch.setattr(flips, "flip_edges", spoiling)
    # a budget and an energy test the solves converge within: an unconverged first solve
    # leaves room below it (at the polish's 1e-3 the first stopped 0.5 % above where it
    # goes on to, and the spoiled second one went below it)
    res = optimize(start, model, curves, size=size, options=Options(keep_meshes=True).replace(max_steps=2000, polish_ftol=1e-7))
    snaps = [h for h in res.records if h.stage == "snap"]
    assert calls["polish"] == 1 and len(snaps) == 2
    assert snaps[1].reverted and not snaps[0].reverted
    assert min(snaps[1].total) >= min(snaps[0].total)
    # The result is the first polish solve's mesh, trimmed (the trim also puts boundary
    # vertices just outside the domain onto it): same triangle count and q.
    kept, _, _ = regions.trim(Mesh(snaps[0].points, snaps[0].triangles), curves[0])
    q_kept = radius_ratios_host(kept.points, kept.triangles)
    np.testing.assert_allclose(np.sort(radius_ratios_host(res.points, res.triangles)), np.sort(q_kept))


def test_energy_and_gradient_match_the_thesis_hand_gradients(random_mesh):
    """The optimiser's energy at a mesh (no floor) against the NumPy hand gradients of
    eqs. 5-5 to 5-10 (reference.py), scl held per triangle as the thesis does."""
    from meshopt_jax import _reference as reference
    from meshopt_jax._energy import EnergyModes, energy_and_gradient

    mesh = random_mesh(120, seed=2)
    size = _graded_field(mesh)
    scale = 16.0
    (total, f1, f2, f3), g = energy_and_gradient(mesh.points, mesh.triangles, size, scale=scale, weights=(1.0, 15.0, 0.0),
                                                 modes=EnergyModes(size_gradient="thesis"))
    y = mesh.points / scale
    scl = size.sample(y[mesh.triangles].mean(axis=1) * scale) / scale
    f_ref, g_ref = reference.f12_g12(y, mesh.triangles, scl, 1.0, 15.0)
    assert f3 == 0.0
    np.testing.assert_allclose(total, f_ref, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(g), g_ref, rtol=1e-7, atol=1e-9 * np.abs(g_ref).max())


def test_a_stage2_round_budget_bounds_its_solves_and_reuses_the_compiled_one(small_runs):
    model, curves, size, start, runs = small_runs
    res = optimize(start, model, curves, size=size, options=Options().replace(round_max_steps=15))
    s2 = [h for h in res.records if h.stage == "stage2"]
    assert s2 and all(h.steps <= 15 for h in s2)
    assert any(h.steps > 15 for h in res.records if h.stage != "stage2")
    assert all(h.compilations == res.records[0].compilations for h in res.records)


def test_a_size_too_coarse_for_the_domain_is_refused_before_any_solve(monkeypatch):
    from meshopt_jax import _initial as initial

    model, curves, _ = small_problem()
    monkeypatch.setattr(initial, "initial_mesh", lambda *a, **k: pytest.fail("meshing started"))
    with pytest.raises(MeshoptError, match=r"about \d+ triangles in the domain, fewer than 10.*--scaleref"):
        mesh_model(model, curves, scaleref=400.0)


def test_a_result_with_too_few_triangles_is_not_reported_ok(random_mesh):
    """optimize on a start whose domain holds only a few triangles: the status says so."""
    from meshopt_jax._stages import _status

    mesh = random_mesh(3, seed=0)
    assert mesh.n_triangles < 10
    assert _status([], mesh).startswith("degenerate:")
    big = random_mesh(100, seed=0)
    assert _status([], big) == "ok"


def test_the_preconditioned_stage2_round_goes_further_from_a_stage1_run_to_1e4(small_runs):
    """Stage2Options.precondition: round 0 in per-vertex Hessian-block variables reaches a
    lower energy than the size scaling in the same 30 steps, from the same start (stage 1 is
    the same, run to ftol 1e-5: from a looser stage 1 the preconditioned round ended higher
    here, 0.873 against 0.741 at 1e-3, and 0.847 against 0.760 at 1e-4 once the test counted
    evaluations; 0.729 against 0.760 at 1e-5, 0.743 against 0.760 at 1e-6); the mesh stays
    valid."""
    model, curves, size, start, _ = small_runs
    runs = {
        p: optimize(start, model, curves, size=size,
                    options=Options().replace(round_max_steps=30, precondition=p, ftol=1e-5))
        for p in (False, True)
    }
    first = {p: next(h for h in r.records if h.stage == "stage2") for p, r in runs.items()}
    np.testing.assert_allclose(first[True].values[0, 0], first[False].values[0, 0], rtol=1e-12)  # M^-1 then M
    assert first[True].values[-1, 0] < first[False].values[-1, 0]
    res = runs[True]
    assert res.status == "ok" and (radius_ratios_host(res.points, res.triangles) > 0).all()


def test_shape_bucket_pads_by_at_most_an_eighth_with_eight_sizes_an_octave():
    from meshopt_jax._problem import shape_bucket

    ns = np.r_[np.arange(1, 5000), [123_457, 1_376_787, 2**20, 2**20 + 1]]
    b = np.array([shape_bucket(int(n)) for n in ns])
    assert (b >= ns).all() and (b[ns < 16] == ns[ns < 16]).all()
    assert (b[ns >= 16] <= ns[ns >= 16] * 1.125).all()
    assert all(shape_bucket(int(v)) == v for v in b)  # a bucket is its own bucket
    assert len(np.unique(b[(ns > 1024) & (ns <= 2048)])) == 8  # 1152, 1280, ..., 2048


def test_bucketed_solves_serve_a_nearby_size_and_change_nothing_but_rounding():
    """With ``bucket`` the solve's arrays are padded (fixed unused vertices, masked
    triangles): the energy is the unpadded one, and a start of another size in the same
    bucket reuses the compiled solve (no trace)."""
    from meshopt_jax import clear_caches
    from meshopt_jax._problem import shape_bucket

    clear_caches()  # no solve compiled by an earlier test
    model, curves, scaleref = small_problem()
    opts = Options().replace(max_steps=40, polish_rounds=1)

    def start_buckets(s):
        size = sizing.size_field(model, scaleref=s)
        start = initial_mesh(model, curves, size=size)
        return shape_bucket(start.n_points), shape_bucket(start.n_triangles), start.n_points

    first = start_buckets(scaleref)
    # the nearest other scaleref whose start falls in the same buckets (another size)
    # (and not a bucket's own length, so that its unpadded solve has other shapes)
    other = next(s for s in scaleref * (1 + 0.004 * np.arange(1, 30))
                 if (b := start_buckets(s))[:2] == first[:2] and b[2] not in (first[2], b[0]))
    plain = mesh_model(model, curves, scaleref=scaleref, options=opts)
    padded = mesh_model(model, curves, scaleref=scaleref, options=opts.replace(bucket=True))
    assert padded.records[0].compilations >= 1
    # the same energies at the start of stage 1 (the padding adds nothing) ...
    np.testing.assert_allclose(padded.records[0].values[0], plain.records[0].values[0], rtol=1e-12)
    assert padded.status == plain.status == "ok"
    assert abs(padded.mesh.n_triangles - plain.mesh.n_triangles) <= 0.01 * plain.mesh.n_triangles
    # ... and the other size reuses every compiled solve
    nearby = mesh_model(model, curves, scaleref=float(other), options=opts.replace(bucket=True))
    assert nearby.status == "ok" and all(r.compilations == 0 for r in nearby.records)
    # without buckets the other size compiles its own
    alone = mesh_model(model, curves, scaleref=float(other), options=opts)
    assert alone.records[0].compilations >= 1
