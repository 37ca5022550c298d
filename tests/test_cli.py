"""The command line end to end on a small model, and its one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from meshopt_jax import _cli as cli
from meshopt_jax._io import read_mesh

from test_optimize import small_problem


@pytest.fixture(scope="module")
def small_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    model, curves, scaleref = small_problem()
    np.save(d / "vp.npy", model.vp)
    cli.write_curves(d / "curves.json", curves)
    return d, scaleref


def test_run_writes_mesh_picture_and_report(small_files, capsys):
    d, scaleref = small_files
    argv = ["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json"),
            "--scaleref", str(scaleref), "-o", str(d / "m.msh"), "--plot", str(d / "m.png"), "--report", str(d / "r.json")]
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


def test_curves_file_round_trip(tmp_path):
    _, curves, _ = small_problem()
    cli.write_curves(tmp_path / "c.json", curves)
    back = cli.read_curves(tmp_path / "c.json")
    assert [c.name for c in back] == [c.name for c in curves]
    assert [c.closed for c in back] == [c.closed for c in curves]
    for a, b in zip(back, curves):
        np.testing.assert_array_equal(a.points, b.points)


def test_examples_lists_the_models(capsys):
    assert cli.main(["examples"]) == 0
    out = capsys.readouterr().out
    assert "model1" in out and "model2" in out and "zigzag" in out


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
    cases = [
        (["run", "--velocity", str(tmp_path / "missing.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json")], "velocity file not found"),
        (["run", "nosuchmodel"], "nosuchmodel"),
        (["run", "--velocity", str(tmp_path / "nan.npy"), "--spacing", "10", "10", "--curves", str(d / "curves.json"), "--scaleref", "15"], "NaN"),
        (["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(far), "--scaleref", "15"], "outside"),
        (["run", "--velocity", str(d / "vp.npy"), "--spacing", "10", "10", "--curves", str(tmp_path / "none.json"), "--scaleref", "15"], "curves file not found"),
        (["run", "model1", "--scaleref", "-3"], "scaleref must be > 0"),
        (["run", "model1", "--max-steps", "0"], "must be >= 1"),
    ]
    for argv, text in cases:
        code, err = _error(argv + ["-o", str(tmp_path / "x.msh")], capsys)
        assert code == 2, argv
        # Progress lines may come first; the error is one line and there is no traceback.
        assert err[-1].startswith("meshopt-jax: error:") and text in err[-1], (argv, err)
        assert not any("Traceback" in line for line in err), (argv, err)


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "meshopt_jax._cli", "run", "--help"], capture_output=True, text=True, check=True).stdout
    assert "meshopt-jax run -o mesh.msh" in out and "curves file (JSON)" in out
