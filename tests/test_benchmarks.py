"""Smoke test of the benchmarks: ``python -m benchmarks --quick`` completes, prints every table, writes nothing.

Nothing here depends on timings. Runs in a subprocess (its own jax flags, as a user runs it).
"""

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _digest(paths):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.exists()}


@pytest.mark.slow
def test_quick_benchmarks_run_and_write_nothing():
    watched = [BENCH / "RESULTS.md", BENCH / "throughput.png", BENCH / "solvers.png"]
    before = _digest(watched)
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick"], cwd=ROOT, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    for title in (
        "Energies f1 + f2",
        "Energies f1 + f2 + f3",
        "Initial mesh",
        "Crossing search and f3",
        "Compilations over mesh_model",
        "Exact against thesis gradient",
        "Solvers",
        "End to end against Gmsh",
        "Real curves against Gmsh",
    ):
        assert f"## {title}" in out, title
    # every table has a header row and at least one data row, and nothing failed
    assert out.count("|---") >= 9
    assert "failed:" not in out
    assert _digest(watched) == before
