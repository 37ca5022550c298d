"""Benchmark: the initial size-adapted mesh (meshopt_jax._initial) at about 1e4, 1e5 and 1e6 triangles.

Built-in model 1 with scaleref chosen for each target count (default padding). Times
`initial_mesh` end to end (size field, count check, points, smoothing, Delaunay, Mesh
validation and Hilbert reordering), after a small warm-up mesh has loaded the compiled
DistMesh steps (Numba's cache; compiled there once per install).
Writes the table into the "## Initial mesh" section of benchmarks/RESULTS.md.

    python -m benchmarks.bench_initial [--targets 1e4 1e5 1e6] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy

from benchmarks._common import machine, write_section
from meshopt_jax import examples
from meshopt_jax._initial import initial_mesh
from meshopt_jax._options import InitialMeshOptions
from meshopt_jax._sizing import expected_triangles, size_field
from meshopt_jax._valence import defect_census

TITLE = "Initial mesh"


def quality(mesh, field):
    p, t = mesh.points, mesh.triangles
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    s = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
    l1, l2, l3 = (np.linalg.norm(u - v, axis=1) for u, v in ((b, a), (c, b), (a, c)))
    di = 4 * s / (l1 + l2 + l3)
    q = 2 * di / (l1 * l2 * l3 / (2 * s))
    r = di / field.sample((a + b + c) / 3)
    return q, r


def box_of(ex, scaleref):
    field = size_field(ex.model, scaleref=scaleref)
    lo, hi = ex.domain.points.min(0), ex.domain.points.max(0)
    g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 201), np.linspace(lo[1], hi[1], 201)), -1).reshape(-1, 2)
    pad = 2.0 * field.sample(g).max()
    box = np.array([[lo[0] - pad, lo[1] - pad], [hi[0] + pad, lo[1] - pad], [hi[0] + pad, hi[1] + pad], [lo[0] - pad, hi[1] + pad]])
    return field, expected_triangles(field, box)


def scaleref_for(ex, target):
    s = ex.scaleref
    for _ in range(4):
        _, e = box_of(ex, s)
        s *= np.sqrt(e / target)
    return float(s)


_COLD = """
import time
from meshopt_jax import examples
from meshopt_jax._initial import initial_mesh
ex = examples.load("model2")
t0 = time.perf_counter()
initial_mesh(ex.model, ex.curves, scaleref=ex.scaleref)
print(time.perf_counter() - t0)
"""


def cold_compile() -> float:
    """Seconds of the main job's initial mesh (model2) in a fresh process on an empty
    Numba cache (its own ``NUMBA_CACHE_DIR``): what the first run after an install pays
    to compile the loops (`_bar_steps`, `_lawson`), the mesh itself included (~0.4 s)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def warm_up(large: bool = False) -> float:
    """Seconds to load (or, the first time after an install, compile) the compiled DistMesh
    steps (`_bar_steps`, Numba's on-disk cache), on a small mesh, so the timings leave it out;
    ``large``: also a mesh of 1e5 triangles, for the compiled insertion and flip repairs
    that meshes from `_initial.INSERT_MIN_POINTS` points on use (a fresh copy's 1e5 row
    paid 6.6 s for them: 8.1 s instead of 1.45; compiling only the first insertion left 2.3 s)."""
    t0 = time.perf_counter()
    ex = examples.load("model1")
    initial_mesh(ex.model, ex.curves, scaleref=ex.scaleref, options=InitialMeshOptions(on_curves=False))
    if large:
        initial_mesh(ex.model, ex.curves, scaleref=scaleref_for(ex, 1e5), options=InitialMeshOptions(on_curves=False))
    return time.perf_counter() - t0


def run(targets):
    ex = examples.load("model1")
    rows = []
    for target in targets:
        s = scaleref_for(ex, target)
        field, expected = box_of(ex, s)
        t0, c0 = time.perf_counter(), time.process_time()
        # on_curves=False: the figures in the README were measured on the thesis's start
        mesh = initial_mesh(ex.model, ex.curves, scaleref=s, options=InitialMeshOptions(on_curves=False, allow_large=True))
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        q, r = quality(mesh, field)
        row = dict(
            target=target, scaleref=s, points=len(mesh.points), triangles=len(mesh.triangles),
            expected=expected, seconds=dt, cpu=cpu, qmin=q.min(), qmean=q.mean(), med=np.median(r),
            frac=np.mean((r >= 0.75) & (r <= 1.25)), f1=np.sqrt(np.mean((r - 1) ** 2)),
            defects=defect_census(mesh.points, mesh.triangles)["fraction"],
        )
        rows.append(row)
        print(
            f"{target:9.0e}  scaleref {s:7.3f}  {row['triangles']:8d} tri ({row['triangles'] / expected:.3f} of expected)"
            f"  {dt:7.2f} s ({cpu:.2f} s CPU)  q min {row['qmin']:.3f} mean {row['qmean']:.4f}  median di/scl {row['med']:.4f}"
            f"  in [0.75,1.25] {row['frac']:.4f}  f1 {row['f1']:.4f}  defects {row['defects']:.3f}",
            flush=True,
        )
    return rows


def table(rows, warm: float, cold: float) -> str:
    lines = [
        f"`python -m benchmarks.bench_initial`; {machine()}; SciPy {scipy.__version__}.",
        "",
        "Built-in model 1, scaleref set for each target, default padding (2 max scl); wall time of "
        "`initial_mesh` end to end (host code: size field, count check, points, DistMesh steps, Delaunay, "
        "Mesh validation, Hilbert reordering); the DistMesh steps are Numba-compiled (`_bar_steps`), loaded "
        f"from Numba's cache or compiled once per install by warm-up meshes first (a small one, and one of 1e5 "
        f"triangles for the insertion and flip repairs used from 50,000 points on: {warm:.1f} s in this "
        "run, the size fields and Numba's threads included), then timed. The first run after an "
        f"install compiles them: the main job's initial mesh (model2) took {cold:.1f} s in a fresh process on an "
        "empty Numba cache (`cold_compile`), the mesh itself included; q = 2 di/do; di/scl "
        "with scl at the centroid; f1 = sqrt(mean (di/scl - 1)^2); CPU: the process's CPU time, all "
        "threads (the KD-tree queries and the DistMesh steps use both cores), steadier than the wall time on a shared machine; "
        "defects: the share of vertices whose triangle count is not an equilateral mesh's (`_valence`; the "
        "box's padding included).",
        "",
        "| target | scaleref (m) | vertices | triangles | / expected | time (s) | CPU (s) | q min | q mean "
        "| median di/scl | di/scl in [0.75, 1.25] | f1 | defects |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['target']:.0e} | {r['scaleref']:.3f} | {r['points']} | {r['triangles']} "
            f"| {r['triangles'] / r['expected']:.3f} | {r['seconds']:.2f} | {r['cpu']:.2f} | {r['qmin']:.3f} | {r['qmean']:.4f} "
            f"| {r['med']:.4f} | {r['frac']:.4f} | {r['f1']:.4f} | {r['defects']:.3f} |"
        )
    lines += [
        "",
        "Targets: 1e6 triangles in under 60 s on the 2-core machine (Gmsh: about 45 s there); issue 18: under 10 s.",
    ]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--targets", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--no-write", action="store_true", help="print only, leave RESULTS.md alone")
    args = ap.parse_args()
    cold = cold_compile()
    print(f"compiled loops on an empty cache: {cold:.2f} s", flush=True)
    warm = warm_up(large=max(args.targets) >= 1e5)
    print(f"compiled DistMesh steps loaded in {warm:.2f} s", flush=True)
    rows = run(args.targets)
    if not args.no_write:
        write_section(TITLE, table(rows, warm, cold))
        print(f"wrote the '## {TITLE}' section of benchmarks/RESULTS.md")


if __name__ == "__main__":
    main()
