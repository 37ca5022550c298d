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
    assert mesh.n_triangles > 100 and set(edges) == {"domain", "horizon"}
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
    assert cli.options_from_args(parse(["run"])) == Options()  # defaults are the options' own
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
