"""The command line: the installed ``meshopt-jax`` script, the flags' mapping onto Options,
the exit codes (0 ok, 1 mesh written with a status that is not ok, 2 bad input) and
the one-line errors."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest

import meshopt_jax
from meshopt_jax import _cli as cli
from meshopt_jax._errors import MeshoptError
from meshopt_jax._io import read_mesh, write_curves
from meshopt_jax._options import Options

from test_optimize import small_problem


def _script() -> str:
    """The installed console script, next to this Python first (a venv not activated)."""
    path = shutil.which("meshopt-jax", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    assert path, "the meshopt-jax console script is not installed: pip install -e ."
    return path


def _run_script(*argv, cache=None, timeout=600):
    env = dict(os.environ, MESHOPT_JAX_CACHE=str(cache) if cache else "")
    return subprocess.run([_script(), *map(str, argv)], capture_output=True, text=True, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def small_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    model, curves, scaleref = small_problem()
    np.save(d / "vp.npy", model.vp)
    write_curves(d / "curves.json", curves)
    return d, scaleref


def _small_argv(d, scaleref, *more):
    return ["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json"),
            "--scaleref", str(scaleref), *more]


def test_run_writes_mesh_picture_and_report(small_files, capsys):
    d, scaleref = small_files
    argv = _small_argv(d, scaleref, "-o", str(d / "m.msh"), "--plot", str(d / "m.png"), "--report", str(d / "r.json"))
    assert cli.main(argv) == 0
    mesh, layer, edges = read_mesh(d / "m.msh")
    assert mesh.n_triangles > 100 and {"domain", "horizon", "free_surface"} <= set(edges)
    assert sorted(set(layer.tolist())) == [0, 1]
    assert (d / "m.png").stat().st_size > 10_000
    report = json.loads((d / "r.json").read_text())
    assert report["counts"]["triangles"] == mesh.n_triangles
    assert "q.mean" in capsys.readouterr().out
    # The quality command reads the file back and reports the same mesh.
    assert cli.main(["quality", str(d / "m.msh"), "--velocity", str(d / "vp.npy"), "--spacing", "10", "10",
                     "--curves", str(d / "curves.json"), "--scaleref", str(scaleref), "--report", str(d / "q.json")]) == 0
    again = json.loads((d / "q.json").read_text())
    assert again["q"]["mean"] == pytest.approx(report["q"]["mean"], rel=1e-9)


# ----------------------------------------------------------------------------- flags -> Options


def test_options_from_args_maps_each_flag():
    parse = cli.build_parser().parse_args
    # defaults are the options' own, but for the solves' shape buckets (the command line
    # keeps its compiled solves between runs)
    assert cli.options_from_args(parse(["run"])) == Options().replace(bucket=True)
    opts = cli.options_from_args(parse(["run", "--weights", "1", "2", "3", "--solver", "bfgs", "--gradient", "thesis",
                                        "--no-snap", "--seed", "4", "--max-steps", "7", "--max-rounds", "2",
                                        "--allow-large"]))
    assert opts.energy.weights == (1.0, 2.0, 3.0) and opts.energy.gradient == "thesis"
    assert opts.solve.solver == "bfgs" and opts.solve.max_steps == 7
    assert opts.stage2.max_rounds == 2 and opts.polish.snap is False
    assert opts.initial.seed == 4 and opts.initial.allow_large is True
    assert cli.options_from_args(parse(["run", "--seed", "0"])).initial.seed == 0


def test_refused_options_name_the_flag():
    parse = cli.build_parser().parse_args
    with pytest.raises(MeshoptError, match=r"^--max-rounds must be an integer >= 1, got 0$"):
        cli.options_from_args(parse(["run", "--max-rounds", "0"]))
    with pytest.raises(MeshoptError, match=r"^--seed must be an integer >= 0, got -1$"):
        cli.options_from_args(parse(["run", "--seed", "-1"]))
    with pytest.raises(MeshoptError, match=r"^--weights\[1\] must be a finite number >= 0"):
        cli.options_from_args(parse(["run", "--weights", "1", "-2", "1"]))
    # the same checks, through the options themselves
    with pytest.raises(MeshoptError, match="max_rounds must be an integer >= 1"):
        Options().replace(max_rounds=0)


# ----------------------------------------------------------------------------- exit codes


def _error(argv, capsys):
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def test_bad_input_gives_one_line_and_status_2(small_files, tmp_path, capsys):
    d, scaleref = small_files
    model, curves, _ = small_problem()
    nan = model.vp.copy()
    nan[3, 4] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    far = tmp_path / "far.json"
    far.write_text(json.dumps([{"name": "domain", "closed": True, "points": [[0, 100], [600, 100], [600, 900], [0, 900]]}]))
    lines = meshio.Mesh(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]), [("line", np.array([[0, 1], [1, 2]]))])
    meshio.write(tmp_path / "lines.msh", lines, file_format="gmsh22", binary=False)
    vel = ["--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json")]
    out = ["-o", str(tmp_path / "x.msh")]
    cases = [
        (["run", "--velocity", str(tmp_path / "missing.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json"), *out], "velocity file not found"),
        (["run", "nosuchmodel", *out], "nosuchmodel"),
        (["run", "--velocity", str(tmp_path / "nan.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json"), "--scaleref", "15", *out], "NaN"),
        (["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(far), "--scaleref", "15", *out], "outside"),
        (["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(tmp_path / "none.json"), "--scaleref", "15", *out], "curves file not found"),
        (["run", "model1", "--scaleref", "-3", *out], "scaleref must be > 0"),
        (["run", "model1", "--max-steps", "0", *out], "--max-steps must be an integer >= 1"),
        (["run", "model1", "--seed", "-2", *out], "--seed must be an integer >= 0, got -2"),
        (["run", "model1", "--max-rounds", "0", *out], "--max-rounds must be an integer >= 1, got 0"),
        (["run", *vel, "--water-velocity", "-5", "--scaleref", "15", *out], "--water-velocity must be a finite number > 0"),
        (["run", *vel, "--spacing", "0", "10", "--scaleref", "15", *out], "--spacing must be a finite number > 0"),
        (["run", "model1", "-o", str(tmp_path / "x.stl")], "unknown file type '.stl'"),
        (["quality", str(tmp_path / "lines.msh"), "--model", "model1"], "lines.msh: the file has no triangle cells"),
        (["quality", str(tmp_path / "none.msh"), "--model", "model1"], "mesh file not found"),
    ]
    for argv, text in cases:
        code, err = _error(argv, capsys)
        assert code == 2, argv
        # Progress lines may come first; the error is one line and there is no traceback.
        assert err[-1].startswith("meshopt-jax: error:") and text in err[-1], (argv, err)
        assert not any("Traceback" in line for line in err), (argv, err)
    assert not (tmp_path / "x.msh").exists() and not (tmp_path / "x.stl").exists()


@pytest.fixture(scope="module")
def small_result():
    """One real mesh_model run of the small problem, for the tests that replace mesh_model."""
    model, curves, scaleref = small_problem()
    return meshopt_jax.mesh_model(model, curves, scaleref=scaleref, options=Options())


def test_status_not_ok_exits_1_with_the_mesh_written(small_files, small_result, tmp_path, monkeypatch, capsys):
    d, scaleref = small_files
    seen = {}

    def fake(model, curves, *, options, **kw):
        seen["options"] = options
        return dataclasses.replace(small_result, status="stage1: max_steps_reached")

    monkeypatch.setattr(meshopt_jax, "mesh_model", fake)
    code = cli.main(_small_argv(d, scaleref, "--seed", "3", "-o", str(tmp_path / "m.msh"), "--report", str(tmp_path / "r.json")))
    captured = capsys.readouterr()
    assert code == 1
    assert seen["options"].initial.seed == 3  # the flags reached the pipeline as options
    assert "status stage1: max_steps_reached" in captured.err.strip().splitlines()[-1]
    assert read_mesh(tmp_path / "m.msh")[0].n_triangles == small_result.mesh.n_triangles
    assert (tmp_path / "r.json").exists() and "q.mean" in captured.out


def test_a_bug_is_not_reported_as_bad_input(small_files, tmp_path, monkeypatch):
    d, scaleref = small_files

    def broken(*args, **kw):
        raise ValueError("an internal inconsistency")

    monkeypatch.setattr(meshopt_jax, "mesh_model", broken)
    with pytest.raises(ValueError, match="internal inconsistency"):
        cli.main(_small_argv(d, scaleref, "-o", str(tmp_path / "m.msh")))


def test_examples_lists_the_models(capsys):
    assert cli.main(["examples"]) == 0
    out = capsys.readouterr().out
    assert "model1" in out and "model2" in out and "zigzag" in out


# ----------------------------------------------------------------------------- the installed script


def test_console_script_help():
    done = _run_script("run", "--help")
    assert done.returncode == 0, done.stderr
    assert "meshopt-jax run -o mesh.msh" in done.stdout and "curves file (JSON)" in done.stdout
    assert "--max-rounds" in done.stdout and "exit status" in done.stdout
    # python -m runs the same command line
    out = subprocess.run([sys.executable, "-m", "meshopt_jax._cli", "--help"], capture_output=True, text=True, check=True).stdout
    assert "figures" in out and "quality" in out


def test_console_script_examples_and_bad_input():
    done = _run_script("examples")
    assert done.returncode == 0 and "zigzag_smooth" in done.stdout
    done = _run_script("run", "model1", "--seed", "-1")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == ["meshopt-jax: error: --seed must be an integer >= 0, got -1"]


@pytest.mark.slow
def test_console_script_seed_is_deterministic(small_files, tmp_path):
    """Same --seed twice: the same mesh file, byte for byte (two full runs of the small
    problem; the second one reuses the first's compilation cache)."""
    d, scaleref = small_files
    outs = []
    for k in range(2):
        out = tmp_path / f"m{k}.msh"
        done = _run_script(*_small_argv(d, scaleref, "--seed", "5", "-o", out), cache=tmp_path / "jax-cache")
        assert done.returncode == 0, done.stderr[-2000:]
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


@pytest.mark.slow
def test_console_script_figures(tmp_path):
    done = _run_script("figures", tmp_path / "fig", cache=tmp_path / "jax-cache", timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    written = [Path(line) for line in done.stdout.split()]
    names = {p.name for p in written}
    assert {"fig5-2_initial.png", "fig5-6_stage1_free.png", "fig5-7_stage1_fixed.png", "fig5-8_stage2.png",
            "fig5-9_trimmed.png", "conforming.png", "fig5-12_5-13_model2_weights.png", "fig5-14_5-15_zigzag.png"} <= names
    assert all(p.parent == tmp_path / "fig" and p.stat().st_size > 10_000 for p in written)


# ----------------------------------------------------------------------------- issue 22: fail early, progress, rough edges


def test_help_examples_and_argument_errors_import_no_jax():
    code = (
        "import sys, meshopt_jax._cli as c\n"
        "for argv in (['--help'], ['run', '--help'], ['run', '--seed', '-1'], ['run', '-o', '/nonexistent/x.msh'], ['examples']):\n"
        "    try:\n"
        "        c.main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print('JAX', 'jax' in sys.modules, 'meshio' in sys.modules, 'optimistix' in sys.modules, file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stderr.strip().splitlines()[-1] == "JAX False False False", done.stderr


def test_examples_table_matches_the_models():
    from meshopt_jax import _examples as examples
    from meshopt_jax._cli_args import EXAMPLES

    assert list(EXAMPLES) == examples.names()
    for name, (scaleref, interfaces, description) in EXAMPLES.items():
        ex = examples.load(name)
        assert (ex.scaleref, len(ex.interfaces), ex.description) == (scaleref, interfaces, description)


def test_mesh_formats_agree_with_io():
    from meshopt_jax._cli_args import MESH_FORMATS
    from meshopt_jax._io import mesh_format

    for fmt, ext in MESH_FORMATS.items():
        assert mesh_format("m" + ext, fmt) == fmt
        assert mesh_format("m" + ext) in MESH_FORMATS


def test_outputs_checked_before_the_run(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    out = str(tmp_path / "m.msh")
    cases = [
        (["-o", str(tmp_path / "nofolder" / "m.msh")], "-o "),
        (["-o", str(tmp_path / "m.stl")], "unknown file type '.stl'"),
        (["-o", out, "--plot", str(tmp_path / "nofolder" / "m.png")], "--plot "),
        (["-o", out, "--plot", str(tmp_path / "m.gif")], "--plot "),
        (["-o", out, "--plot-quality", str(tmp_path / "q.txt")], "--plot-quality "),
        (["-o", out, "--report", str(tmp_path / "r.txt")], "--report "),
        (["-o", out, "--specfem", str(tmp_path / "afile")], "--specfem "),
        (["-o", str(tmp_path)], "is a folder"),
        (["--scaleref", "1000", "-o", out], "fewer than 50"),
        (["--scaleref", "0.01", "-o", out], "--allow-large"),
        (["--hmin", "5", "--hmax", "3", "-o", out], "--hmin 5 is larger than --hmax 3"),
        (["--grade", "-1", "-o", out], "--grade must be"),
        (["--transpose", "-o", out], "--transpose"),
    ]
    for argv, text in cases:
        code, err = _error(["run", "model2", "--max-steps", "20", *argv], capsys)
        assert code == 2 and len(err) == 1 and text in err[0], (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing written


def test_size_refusals_give_the_count_and_the_flag(capsys):
    code, err = _error(["run", "model2", "--scaleref", "1000"], capsys)
    assert code == 2 and "--scaleref gives about 1 triangles" in err[0] and "--scaleref 35" in err[0]
    code, err = _error(["run", "model2", "--scaleref", "0.5"], capsys)
    assert code == 2 and "more than the limit of 2,000,000" in err[0] and "--allow-large" in err[0]


def test_own_model_flags_reach_the_size_field_and_name_the_flags(small_files, tmp_path):
    from meshopt_jax._cli_problem import load_problem

    d, scaleref = small_files
    parse = cli.build_parser().parse_args
    base = ["run", "--velocity", str(d / "vp.npy"), "--curves", str(d / "curves.json"), "--scaleref", str(scaleref)]
    problem = load_problem(parse([*base, "--spacing", "10", "10", "--hmin", "12", "--hmax", "14"]))
    assert problem.size.values.min() >= 12 - 1e-9 and problem.size.values.max() <= 14 + 1e-9
    with pytest.raises(MeshoptError, match=r"--spacing DX DZ"):
        load_problem(parse(base))
    # an array stored as vp[ix, iz]: the error says --transpose, and --transpose reads it
    vp = np.load(d / "vp.npy")
    np.save(tmp_path / "vpT.npy", vp.T)
    flipped = ["run", "--velocity", str(tmp_path / "vpT.npy"), "--spacing", "10", "10", "--curves",
               str(d / "curves.json"), "--scaleref", str(scaleref)]
    with pytest.raises(MeshoptError, match="pass --transpose"):
        load_problem(parse(flipped))
    assert np.array_equal(load_problem(parse([*flipped, "--transpose"])).model.vp, vp)
    zeros = vp.copy()
    zeros[0, 0] = 0.0
    np.save(tmp_path / "zeros.npy", zeros)
    with pytest.raises(MeshoptError, match="pass --water-velocity 1500"):
        load_problem(parse(["run", "--velocity", str(tmp_path / "zeros.npy"), *base[3:], "--spacing", "10", "10"]))


def test_degenerate_result_is_not_ok(small_files, small_result, tmp_path, monkeypatch, capsys):
    d, scaleref = small_files
    mesh = small_result.mesh
    few = meshopt_jax.Mesh(mesh.points, mesh.triangles[:5])

    def fake(model, curves, **kw):
        return dataclasses.replace(small_result, mesh=few, layer=small_result.layer[:5])

    monkeypatch.setattr(meshopt_jax, "mesh_model", fake)
    code = cli.main(_small_argv(d, scaleref, "-q", "-o", str(tmp_path / "m.msh")))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and err[-1] == "meshopt-jax: degenerate mesh: 5 triangles: nothing written"
    assert not (tmp_path / "m.msh").exists()


def test_quality_needs_a_model_and_reads_unreadable_files_in_one_line(tmp_path):
    readme = Path(__file__).parents[1] / "README.md"
    done = _run_script("quality", readme)
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "meshopt-jax: error: quality needs --model NAME (a built-in model) or --velocity FILE --curves FILE"]
    done = _run_script("quality", readme, "--model", "model2")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "README.md" in lines[0], done.stderr


def test_version_and_broken_pipe():
    done = _run_script("--version")
    assert done.returncode == 0 and done.stdout.startswith("meshopt-jax ")
    # the reader goes away before the command writes (as `| head` does)
    proc = subprocess.Popen([_script(), "examples"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 141
    assert "Broken pipe" not in err and "Traceback" not in err, err


def _main_job(tmp_path, *more):
    # model2 at 3x its scaleref and 20 steps a solve: a few seconds
    return _run_script("run", "model2", "--scaleref", "84", "--max-steps", "20", "-o", tmp_path / "m.msh", *more,
                       cache=tmp_path / "jax-cache")


@pytest.mark.slow
def test_main_job_prints_a_few_lines_and_no_warnings(tmp_path):
    done = _main_job(tmp_path, "--plot", tmp_path / "m.png", "--plot-quality", tmp_path / "q.png")
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) <= 10, lines
    assert lines[0].startswith("meshing model2: about") and "roughly" in lines[0]
    assert "Warning" not in done.stderr and "nonlinear_max_steps" not in done.stderr
    assert "step budget reached" in done.stderr or "converged" in done.stderr
    assert (tmp_path / "m.png").stat().st_size > 10_000 and (tmp_path / "q.png").stat().st_size > 10_000
    quiet = _main_job(tmp_path, "-q")
    assert quiet.returncode == 0 and quiet.stderr == "" and "q.mean" in quiet.stdout


def test_an_interrupt_that_a_callback_swallowed_still_exits_130_and_writes_nothing(tmp_path, monkeypatch, capsys):
    # Ctrl-C during a gc callback (JAX's _xla_gc_callback) is printed and dropped by Python:
    # the run goes on to its end, and must still write nothing
    import meshopt_jax
    from meshopt_jax import _cli

    real = meshopt_jax.mesh_model

    def swallowed(*args, **kwargs):
        _cli._Interrupted.seen = True  # what the handler records before its raise is dropped
        return real(*args, **kwargs)

    monkeypatch.setattr(meshopt_jax, "mesh_model", swallowed)
    monkeypatch.setenv("MESHOPT_JAX_CACHE", "")
    argv = ["run", "model2", "--scaleref", "84", "--max-steps", "20", "-o", str(tmp_path / "m.msh")]
    assert _cli.main(argv) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "meshopt-jax: interrupted"
    assert not (tmp_path / "m.msh").exists()


def test_ctrl_c_exits_130_without_a_traceback(tmp_path):
    import signal
    import time

    env = dict(os.environ, MESHOPT_JAX_CACHE="")
    proc = subprocess.Popen([_script(), "run", "model2", "-o", str(tmp_path / "m.msh")], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True, env=env)
    first = proc.stderr.readline()  # the up-front line: the run has started
    assert first.startswith("meshing"), first
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "meshopt-jax: interrupted", err
    assert not (tmp_path / "m.msh").exists()


@pytest.mark.slow
def test_readme_own_model_example_runs(tmp_path):
    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split("<!-- own-model example")[1].split("```python\n", 1)[1].split("```", 1)[0]
    env = dict(os.environ, MESHOPT_JAX_CACHE="")
    done = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith("ok ")
    assert len(done.stderr.strip().splitlines()) <= 10, done.stderr
    mesh, layer, edges = read_mesh(tmp_path / "mesh.msh")
    assert mesh.n_triangles > 100 and {"domain", "horizon"} <= set(edges)
    # the command line reads the files the example wrote
    again = _run_script("run", "--velocity", tmp_path / "vp.npy", "--spacing", "10", "10", "--curves",
                        tmp_path / "curves.json", "--scaleref", "40", "--hmin", "15", "--hmax", "80", "--grade", "0.3",
                        "--max-steps", "20", "-o", tmp_path / "cli.msh")
    assert again.returncode == 0, again.stderr[-2000:]


# ----------------------------------------------------------------------------- solver files: quads, side names

SIDES = {"top": "topography", "left": "absorbing_left", "right": "absorbing_right", "bottom": "absorbing_bottom"}


def _quad_angles(xz, quads):
    """(q, 4) corner angles (degrees) from the written nodes and quads, by the law of cosines."""
    p = xz[quads]
    a, b = np.roll(p, 1, axis=1) - p, np.roll(p, -1, axis=1) - p
    cos = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.mark.slow
def test_console_script_reports_the_specfem_quads(small_files, tmp_path):
    d, scaleref = small_files
    out, data, rep = tmp_path / "m.msh", tmp_path / "DATA", tmp_path / "r.json"
    done = _run_script(*_small_argv(d, scaleref, "-o", out, "--specfem", data, "--report", rep, "-q"))
    assert done.returncode in (0, 1), done.stderr[-2000:]  # 1: a status other than ok, every file written
    quads = np.loadtxt(data / "mesh_file", skiprows=1, dtype=int) - 1
    xz = np.loadtxt(data / "nodes_coords_file", skiprows=1)
    ang = _quad_angles(xz, quads)  # the written quads are convex: arccos gives their corners
    assert np.allclose(ang.sum(axis=1), 360.0)
    sj = np.sin(np.radians(ang)).min(axis=1)
    outside = np.any((ang <= 22.5) | (ang >= 157.5), axis=1)
    got = json.loads(rep.read_text())["specfem_quads"]
    assert got["count"] == len(quads) == 3 * read_mesh(out)[0].n_triangles
    assert got["angles"]["min"] == pytest.approx(ang.min(), abs=1e-7)
    assert got["angles"]["max"] == pytest.approx(ang.max(), abs=1e-7)
    assert got["scaled_jacobian"] == pytest.approx({"min": sj.min(), "mean": sj.mean()}, abs=1e-9)
    assert got["outside_22.5_157.5"] == int(outside.sum())
    assert "specfem_quads.angles.min" in done.stdout and "angles.min" in done.stdout  # beside the triangles'
    plain = _run_script(*_small_argv(d, scaleref, "--max-steps", "20", "-o", tmp_path / "n.msh", "-q"))
    assert plain.returncode in (0, 1) and "q.mean" in plain.stdout and "specfem_quads" not in plain.stdout


@pytest.mark.parametrize("fmt", ["gmsh22", "gmsh41", "vtu", "xdmf"])
def test_curves_file_sides_reach_every_written_file(small_files, small_result, tmp_path, monkeypatch, fmt):
    d, scaleref = small_files
    model, curves, _ = small_problem()
    write_curves(tmp_path / "named.json", curves, sides=SIDES)
    ok = dataclasses.replace(small_result, status="ok")  # the files, whatever the run's status
    monkeypatch.setattr(meshopt_jax, "mesh_model", lambda *a, **kw: ok)
    out = tmp_path / ("m" + {"gmsh22": ".msh", "gmsh41": ".msh", "vtu": ".vtu", "xdmf": ".xdmf"}[fmt])
    argv = ["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(tmp_path / "named.json"),
            "--scaleref", str(scaleref), "-o", str(out), "--format", fmt, "--specfem", str(tmp_path / "DATA"), "-q"]
    assert cli.main(argv) == 0
    mesh, _, groups = read_mesh(out)
    assert set(SIDES.values()) <= set(groups) and not {"free_surface", "absorbing"} & set(groups)
    p = mesh.points
    near = 0.5 * scaleref  # the sides are hundreds of metres apart; a vertex may sit off its curve
    on = lambda name, axis, value: np.allclose(p[groups[name]][..., axis], value, atol=near)
    assert on("absorbing_left", 0, 0.0) and on("absorbing_right", 0, 600.0) and on("absorbing_bottom", 1, 400.0)
    top = p[groups["topography"]].reshape(-1, 2)
    assert np.allclose(top[:, 1], 120.0 + 0.1 * top[:, 0], atol=near)  # on the sea floor
    # SPECFEM2D: the renamed top is still its free surface, the renamed sides absorbing
    n_free = int((tmp_path / "DATA" / "free_surface_file").read_text().split()[0])
    n_abs = int((tmp_path / "DATA" / "absorbing_surface_file").read_text().split()[0])
    assert n_free == 2 * len(groups["topography"])
    assert n_abs == 2 * sum(len(groups[n]) for n in SIDES.values() if n != "topography")


def test_curves_file_sides_refused_before_the_run(small_files, tmp_path, capsys):
    d, scaleref = small_files
    model, curves, _ = small_problem()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"curves": json.loads((d / "curves.json").read_text()), "sides": {"north": "x"}}))
    argv = ["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--scaleref", str(scaleref),
            "-o", str(tmp_path / "m.msh")]
    assert cli.main(argv + ["--curves", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"meshopt-jax: error: curves file {bad}: 'sides' key 'north' is not one of top, bottom, left, right"]
    write_curves(tmp_path / "layer.json", curves, sides={"bottom": "absorbing_layer"})
    assert cli.main(argv + ["--curves", str(tmp_path / "layer.json"), "--absorbing-width", "30"]) == 2
    assert "'sides' may not use the name 'absorbing_layer'" in capsys.readouterr().err
    assert not (tmp_path / "m.msh").exists()


def test_interfaces_from_velocity_flag(small_files, tmp_path):
    """--interfaces-from-velocity contours the grid's jumps into interfaces (issue 20 item 4):
    with only the domain in the curves file, the small model's horizon is found within a
    grid cell of the exact one, and the sea floor (the domain's own top) is not doubled."""
    from meshopt_jax._cli_problem import load_problem

    d, scaleref = small_files
    model, curves, _ = small_problem()
    write_curves(tmp_path / "domain.json", curves[:1])
    base = ["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(tmp_path / "domain.json"),
            "--scaleref", str(scaleref)]
    parse = cli.build_parser().parse_args
    problem = load_problem(parse([*base, "--interfaces-from-velocity"]))
    assert len(problem.curves) == 2
    found = problem.curves[1]
    exact = curves[1].resample(2.0)
    assert np.max(found.project(exact.points[5:-5]).distance) <= 10.0
    assert len(load_problem(parse([*base, "--interfaces-from-velocity", "2300"])).curves) == 2
    assert len(load_problem(parse(base)).curves) == 1
    with pytest.raises(MeshoptError, match="--interfaces-from-velocity"):
        load_problem(parse([*base, "--interfaces-from-velocity", "9000"]))
    with pytest.raises(MeshoptError, match="--jump applies"):
        load_problem(parse([*base, "--jump", "0.1"]))
    assert cli.main([*base, "--interfaces-from-velocity", "-q", "-o", str(tmp_path / "m.msh")]) == 0
    mesh, layer, edges = read_mesh(tmp_path / "m.msh")
    assert sorted(set(layer.tolist())) == [0, 1]


def test_across_and_curve_tolerance_flags_reach_the_options():
    args = cli.build_parser().parse_args(["run", "--across", "2", "--curve-tolerance", "0.05", "--follow", "smooth"])
    opts = cli.options_from_args(args)
    assert (opts.curves.across, opts.curves.tolerance, opts.curves.follow) == (2.0, 0.05, "smooth")
    with pytest.raises(MeshoptError, match="^--across"):
        cli.options_from_args(cli.build_parser().parse_args(["run", "--across", "-1"]))


def test_a_ctrl_c_dropped_in_a_gc_callback_stops_the_command_without_a_traceback(monkeypatch, capsys):
    """Ctrl-C landing in a gc callback (JAX's ``_xla_gc_callback``; CI saw one) is printed
    and dropped by Python, and the run went on to its end: the command now stops soon after,
    exits 130 with its one line, and no traceback is printed."""
    import gc
    import signal
    import time

    from meshopt_jax import _cli

    if not _cli._main_thread():
        pytest.fail("the tests run in the main thread, where the command line installs its handler")
    state = {}

    def in_callback(phase, info):
        if phase == "start" and "sent" not in state:
            state["sent"] = True
            signal.raise_signal(signal.SIGINT)  # handled at once, inside this callback

    def command(args):
        gc.callbacks.append(in_callback)
        try:
            gc.collect()
        finally:
            gc.callbacks.remove(in_callback)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 5.0:  # the rest of a run
            pass
        state["ran_on"] = True
        return 0

    monkeypatch.setitem(_cli._COMMANDS, "examples", command)
    assert _cli.main(["examples"]) == 130
    err = capsys.readouterr().err
    assert state.get("sent") and not state.get("ran_on")
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert err.strip().splitlines()[-1] == "meshopt-jax: interrupted"
