"""Stage 2's rounds (issue 18): the curve vertices that slide in them, and what the next
round's crossing search finds after one."""

import jax
import numpy as np
import pytest

from meshopt_jax import MeshoptError, Options, examples, mesh_model
from meshopt_jax import _fit as fit
from meshopt_jax._polygons import Polygons, node_positions_host
from meshopt_jax._walker import NODE_CROSSING

jax.config.update("jax_enable_x64", True)


def _stage2(res):
    return [r for r in res.records if r.stage == "stage2"]


# model1 at scaleref 96: about 190 triangles, and the blow-up of issue 18 (round 1 started
# at 4.6e3-5.9e3 times round 0's end f3 on seeds 0, 1 with the domain's vertices freed).
SMALL = dict(name="model1", scaleref=96.0)


def _run(**changes):
    """mesh_model on SMALL; stage 2 runs (``skip_seeded=False``) unless ``changes`` say."""
    ex = examples.load(SMALL["name"])
    opts = Options(keep_meshes=True).replace(**{"skip_seeded": False, **changes})
    res = mesh_model(ex.model, ex.curves, scaleref=SMALL["scaleref"], options=opts)
    return ex, res


@pytest.fixture(scope="module")
def default_run():
    return _run(slide="domain")


def _f3_jump(res) -> float:
    s2 = _stage2(res)
    assert len(s2) >= 2
    end0 = s2[0].values[np.isfinite(s2[0].values[:, 0])][-1, 3]
    return s2[1].values[0, 3] / end0


def test_round_one_starts_near_where_round_zero_ended(default_run):
    """Round 0's solve sees the polygons found before it; round 1's search, after it, must
    find about the same f3 (1.36 here)."""
    _, res = default_run
    assert 0.5 <= _f3_jump(res) <= 3.0


def _off_domain(ex, points):
    return ex.domain.project(points).distance


def test_the_domain_vertices_slide_along_it_through_stage_2(default_run):
    """The vertices stage 1 held on the domain curve (seeded there) stay on it after every
    stage-2 round (to round-off), and move along it; the domain's corners stay put."""
    ex, res = default_run
    s1, s2 = res.records[0], _stage2(res)
    on = _off_domain(ex, s1.points) < 1e-9
    assert on.sum() > 20
    for r in s2:
        assert _off_domain(ex, r.points[on]).max() < 1e-6, r.round
    moved = np.linalg.norm(s2[-1].points[on] - s1.points[on], axis=1)
    assert np.count_nonzero(moved > 1.0) > on.sum() // 4
    for c in ex.domain.points[[0, -3, -2, -1]]:
        k = np.flatnonzero(np.linalg.norm(s1.points - c, axis=1) < 1e-9)
        assert len(k) == 1
        np.testing.assert_array_equal(s2[-1].points[k], s1.points[k])


def test_freed_domain_vertices_leave_it_and_round_one_jumps():
    """slide="off" (stage 2 before issue 18) frees them: they leave the curve, and the next
    crossing search finds an f3 thousands of times round 0's end (the counterpart of the
    two tests above)."""
    ex, res = _run(slide="off")
    s1, s2 = res.records[0], _stage2(res)
    on = _off_domain(ex, s1.points) < 1e-9
    assert _off_domain(ex, s2[0].points[on]).max() > 1.0
    assert _f3_jump(res) > 100.0


def _one_crossing(pi, pj, a, b) -> Polygons:
    z = np.zeros(1, np.int64)
    return Polygons(kind=np.array([NODE_CROSSING]), i=z, j=z + 1, a=np.array([a], float), b=np.array([b], float),
                    next=z, poly=z, first=z, mask=np.ones(1, bool), on_curve=np.zeros(1, bool), segment=z,
                    triangle=z, curve=z, case=z, poly_mask=np.ones(1, bool), n_polygons=1, n_segments=1)


@pytest.mark.parametrize("pj", [(3.0, 0.0), (2.0, 1.0)])
def test_host_node_positions_match_the_traced_ones_for_an_edge_along_its_segment(pj):
    """An edge lying on its curve segment (two vertices sliding on it) has no crossing: the
    host f3 (stage 2's stopping test) takes the edge's midpoint as the traced one does, not
    NaN; a transversal edge's crossing is the same in both."""
    points = np.array([[1.0, 0.0], pj])
    polys = _one_crossing(points[0], points[1], (0.0, 0.0), (4.0, 0.0))
    host = node_positions_host(points, polys.kind, polys.i, polys.j, polys.a, polys.b)
    traced = np.asarray(fit.node_positions(points, polys))
    assert np.isfinite(host).all()
    np.testing.assert_allclose(host, traced, rtol=0, atol=1e-15)


@pytest.mark.parametrize("changes, message", [(dict(slide="all"), "slide must be one of"),
                                              (dict(round_ftol=-1.0), "round_ftol must be"),
                                              (dict(polish_ftol=2.0), "polish_ftol must be"),
                                              (dict(polish_ftol=-1.0), "polish_ftol must be"),
                                              (dict(skip_seeded="yes"), "skip_seeded must be")])
def test_bad_stage2_options_are_refused(changes, message):
    with pytest.raises(MeshoptError, match=message):
        Options().replace(**changes)


def test_stage_2_is_skipped_on_a_seeded_start_and_runs_on_the_thesis_start():
    """Stage 2 brings the edges to the curves; a start with vertices on every curve has
    them there, and the snap fits them: no stage-2 solve, one "skipped" event. The
    thesis's start (no curve vertices) and ``skip_seeded=False`` keep it."""
    events = []
    ex = examples.load(SMALL["name"])
    seeded = mesh_model(ex.model, ex.curves, scaleref=SMALL["scaleref"],
                        progress=lambda stage, i, n, info: events.append((stage, info)))
    assert not _stage2(seeded) and seeded.status == "ok"
    assert [info["stage"] for stage, info in events if stage == "skipped"] == ["stage2"]
    _, kept = _run()
    assert _stage2(kept)
    _, thesis = _run(skip_seeded=True, on_curves=False)
    assert _stage2(thesis)


def test_polish_solves_stop_on_their_own_energy_test():
    """A polish solve that stopped on the energy test lowered the energy by at most
    ``polish_ftol`` of it over its last ``window`` evaluations (its trace, whose last
    entry is its last accepted energy)."""
    _, res = _run(skip_seeded=True, polish_ftol=1e-3)
    snaps = [r for r in res.records if r.stage == "snap"]
    window = Options().solve.window
    stopped = [r for r in snaps if r.stopped_by == "energy"]
    assert stopped
    for r in stopped:
        e = r.trace
        assert len(e) == r.steps > window and e[-1] == r.values[-1, 0]
        assert e[-1 - window] - e[-1] <= 1e-3 * abs(e[-1]) + 1e-15
    _, strict = _run(skip_seeded=True, polish_ftol=1e-5)
    assert sum(r.steps for r in strict.records if r.stage == "snap") > sum(r.steps for r in snaps)



def test_stage_2_runs_after_all_when_the_snap_alone_leaves_a_curve_off(monkeypatch):
    """In ``optimize`` (and in mesh_model without the refit, ``follow`` other than
    "refine") a skipped stage 2 whose result is "curves off" is run after all, from stage
    1's mesh (the slow test_cli run of the README's own model met such a case)."""
    from meshopt_jax import _stages as stages
    from meshopt_jax import initial_mesh, optimize, size_field

    real, calls, events = stages._conformity, [], []

    def first_off(mesh, problem):
        calls.append(1)
        return "curves off: domain 0.16 scl from the edges" if len(calls) == 1 else real(mesh, problem)

    monkeypatch.setattr(stages, "_conformity", first_off)
    ex = examples.load(SMALL["name"])
    size = size_field(ex.model, scaleref=SMALL["scaleref"])
    res = optimize(initial_mesh(ex.model, ex.curves, size=size), ex.model, ex.curves, size=size,
                   progress=lambda stage, i, n, info: events.append((stage, info)))
    assert len(calls) == 2 and res.status == "ok"
    assert _stage2(res) and [r.stage for r in res.records].count("stage1") == 1
    assert [stage for stage, _ in events].count("rerun") == 1
    assert [info["status"] for stage, info in events if stage == "done" and "status" in info] == ["ok"]


def test_a_result_that_misses_a_curve_is_refitted_and_the_closest_kept(monkeypatch):
    """follow="refine": at a tolerance the first mesh misses (0.01 scl), mesh_model lowers
    the size where it missed and runs again, REFITS times at most; it keeps the run that
    misses least (never worse than the first run alone, by quality_report's distance),
    reports each refit, and its records hold every run's solves."""
    from meshopt_jax import _pipeline as pipeline
    from meshopt_jax import CurveOptions, quality_report

    ex = examples.load(SMALL["name"])
    opts = Options().replace(curves=CurveOptions(tolerance=0.01))

    def run(refits):
        monkeypatch.setattr(pipeline, "REFITS", refits)
        events = []
        res = mesh_model(ex.model, ex.curves, scaleref=SMALL["scaleref"], options=opts,
                         progress=lambda stage, i, n, info: events.append((stage, info)))
        miss = max(c["max"] for c in quality_report(res.mesh, ex.model, ex.curves, scaleref=SMALL["scaleref"])["curves"].values())
        return res, miss, [info for stage, info in events if stage == "rerun" and info.get("stage") == "refit"]

    first, miss0, none = run(0)
    assert first.status.startswith("curves off") and miss0 > 0.01 and none == []
    res, miss, refits = run(2)
    assert 1 <= len(refits) <= 2 and "tolerance 0.01" in refits[0]["text"]
    assert [r.stage for r in res.records].count("stage1") == len(refits) + 1
    assert miss <= miss0 + 1e-12 and not res.status.startswith("degenerate")
    assert res.status == "ok" or res.status.startswith("curves off")
