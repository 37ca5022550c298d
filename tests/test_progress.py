"""Progress for people (_progress): one line per stage on a non-terminal stream, live bars
on a terminal, quiet and verbose, results worded as states, progress=True in the API."""

import io
import logging

import pytest

from meshopt_jax._progress import Display, describe_result, reporter
from meshopt_jax._records import RESULTS


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def _feed(progress, skip_stage2=False):
    """The events of one main-job run, as _initial and the pipeline send them (stage 2
    reported as skipped, as on a seeded start, with ``skip_stage2``)."""
    init, opt = reporter(progress, "initial mesh"), reporter(progress, "optimise")
    init("points", 0, 50, {"points": 900, "boundary": 100, "seconds": 0.01})
    for i in range(1, 66):
        init("smooth", i, 65, {"move": 0.1, "rebuilds": 2, "seconds": 0.01 * i})
    init("done", 65, 65, {"points": 900, "triangles": 1700, "seconds": 0.7})
    opt("initial", 0, 1, {"triangles": 1700, "time_s": 0.7})
    end = {"f1": 0.07, "f2": 0.05, "f3": 0.0, "steps": 200, "time_s": 0.5}
    for ev in (100, 200):
        opt("stage1", 0, 1, {"round": 0, "evaluations": ev, "energy": 0.9})
    opt("stage1", 0, 1, {"round": 0, **end, "result": "nonlinear_max_steps_reached"})
    if skip_stage2:
        opt("skipped", 0, 1, {"stage": "stage2", "text": "the start has vertices on every curve"})
    for rnd, result in enumerate(() if skip_stage2 else ("successful", "nonlinear_max_steps_reached")):
        opt("stage2", rnd, 1, {"round": rnd, "evaluations": 100, "energy": 0.8})
        opt("stage2", rnd, 1, {"round": rnd, **end, "f3": 0.01, "result": result})
    for rnd in range(3):
        opt("snap", rnd, 1, {"round": rnd, **end, "f3": 0.1, "result": "max_steps_reached"})
    opt("done", 0, 1, {"triangles": 1590, "points": 850, "status": "ok"})


def test_plain_lines_one_per_stage():
    out = io.StringIO()
    with Display(stream=out) as display:
        _feed(display)
    lines = out.getvalue().splitlines()
    assert len(lines) == 5, lines  # initial mesh, stage 1, stage 2, snap, done
    assert lines[0].startswith("initial mesh") and "1,700 triangles" in lines[0]
    assert "1 solve, step budget reached (200 steps)" in lines[1]
    assert "2 rounds" in lines[2] and "1 converged" in lines[2] and "1 step budget reached" in lines[2]
    assert lines[3].startswith("snap and polish") and "3 rounds" in lines[3]
    assert lines[4].startswith("done") and "status ok" in lines[4]
    text = out.getvalue()
    assert "/1" not in text and "smooth" not in text and "nonlinear" not in text


@pytest.mark.parametrize("live", [False, True])
def test_a_skipped_stage_gets_its_line_in_order(live):
    out = _Terminal() if live else io.StringIO()
    with Display(stream=out) as display:
        _feed(display, skip_stage2=True)
    text = out.getvalue()
    # the stage lines (a live display also draws bars between them)
    order = [text.find(line) for line in ("stage 1 (size, shape)  1 solve", "stage 2 (+ curve fit)  skipped: the start has",
                                          "snap and polish        3 rounds", "done                   1,590")]
    assert -1 not in order and order == sorted(order), text
    if not live:
        assert len(text.splitlines()) == 5


def test_quiet_and_verbose():
    out = io.StringIO()
    _feed(Display(stream=out, verbosity=0))
    assert out.getvalue() == ""
    out = io.StringIO()
    _feed(Display(stream=out, verbosity=2))
    assert len(out.getvalue().splitlines()) > 60  # every event


def test_live_bars_on_a_terminal_end_with_the_stage_lines():
    out = _Terminal()
    display = Display(stream=out)
    assert display.live
    with display:
        _feed(display)
    text = out.getvalue()
    for name in ("initial mesh", "stage 1 (size, shape)", "stage 2 (+ curve fit)", "snap and polish", "done"):
        assert name in text
    assert "step budget reached" in text and display.closed


def test_reporter_forms():
    calls = []
    fn = reporter(lambda *a: calls.append(a), "x")
    fn("s", 1, 2, {})
    assert calls == [("s", 1, 2, {})]
    reporter(None, "x")("s", 0, 1, {})  # quiet
    shared = Display.shared()
    assert Display.shared() is shared
    shared.close()
    assert Display.shared() is not shared
    Display.shared().close()
    with pytest.raises(TypeError, match="progress must be"):
        reporter(42, "x")
    seen = []

    class H(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    log = logging.getLogger("test_progress")
    log.addHandler(H())
    log.setLevel(logging.INFO)
    reporter(log, "optimise")("stage1", 0, 1, {"energy": 0.5})
    assert seen == ["optimise: stage1 energy=0.5"]


def test_results_in_words():
    assert describe_result(RESULTS.successful) == "converged"
    assert describe_result(RESULTS.nonlinear_max_steps_reached) == "step budget reached"
    assert describe_result("max_steps_reached") == "step budget reached"
    assert describe_result(RESULTS.invalid_mesh_rejected).startswith("rejected")
    assert all(describe_result(r) != r.value for r in RESULTS if r != RESULTS.failed)


def test_api_progress_true_prints_a_few_lines(capsys):
    import meshopt_jax as mj

    from test_optimize import small_problem

    model, curves, scaleref = small_problem()
    options = mj.Options().replace(max_steps=20)
    result = mj.mesh_model(model, curves, scaleref=scaleref, options=options, progress=True)
    err = capsys.readouterr().err.splitlines()
    assert result.status == "ok"
    assert 3 <= len(err) <= 6, err
    assert err[0].startswith("initial mesh") and err[-1].startswith("done")
