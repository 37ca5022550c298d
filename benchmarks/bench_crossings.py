"""Crossing search and f3: search time versus crossings, f3 value-and-grad throughput.

`python -m benchmarks.bench_crossings [--quick]`. Writes the "## Crossing search and f3"
section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
from scipy.spatial import Delaunay

from benchmarks._common import machine, timeit, write_section
from meshopt_jax._energies import size_shape_energy
from meshopt_jax._fit import fit_energy
from meshopt_jax._mesh import Mesh
from meshopt_jax._polygons import curve_polygons
from meshopt_jax._walk import find_crossings


def lattice_mesh(k: int, seed: int = 0) -> Mesh:
    """Delaunay of a jittered k x k lattice over [0, 1000] x [0, 800] (host)."""
    rng = np.random.default_rng(seed)
    gx, gz = np.meshgrid(np.linspace(0, 1000, k), np.linspace(0, 800, k))
    pts = np.c_[gx.ravel(), gz.ravel()]
    pts = pts + rng.uniform(-0.25, 0.25, pts.shape) * np.array([1000, 800]) / (k - 1)
    return Mesh(pts, Delaunay(pts).simplices, orient=True)


def wavy_curve(n_waves: float, spacing: float) -> np.ndarray:
    """z = 400 + 350 sin(2 pi n x / 1000) from x = -20 to 1020, points ~spacing apart."""
    x = np.linspace(-20, 1020, 20001)
    z = 400 + 350 * np.sin(2 * np.pi * n_waves * x / 1000)
    s = np.r_[0, np.cumsum(np.hypot(np.diff(x), np.diff(z)))]
    t = np.linspace(0, s[-1], max(int(s[-1] / spacing), 2))
    return np.c_[np.interp(t, s, x), np.interp(t, s, z)]


def main(quick: bool = False, write: bool = True) -> str:
    k = 250 if quick else 450
    mesh = lattice_mesh(k)
    h = 1000 / (k - 1)
    rows = []
    targets = [(1e3, 0.0), (1e4, 0.0), (1e5, 0.0)] if not quick else [(1e3, 0.0), (1e4, 0.0)]
    for target, _ in targets:
        # find the number of waves giving ~target crossings (crossings ~ length / (0.6 h))
        lo, hi = 0.0, 400.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            pts = wavy_curve(mid, 2 * h)
            length = np.hypot(*np.diff(pts, axis=0).T).sum()
            if length / h * 2.37 < target:  # crossings per unit length, measured on this mesh
                lo = mid
            else:
                hi = mid
        curve = wavy_curve(lo, 2 * h)
        # A fresh Mesh has no connectivity cached yet: the first search builds it.
        mesh = Mesh(mesh.points, mesh.triangles)
        t0 = time.perf_counter()
        cr = find_crossings(mesh, curve)
        t_first = time.perf_counter() - t0
        t_find = timeit(lambda: find_crossings(mesh, curve), repeat=3)
        t_poly = timeit(lambda: curve_polygons(mesh, curve), repeat=3)
        P = curve_polygons(mesh, curve)
        # one straight segment crossing many triangles: the walk's worst case (one walker)
        rows.append((cr.n_crossings, len(curve), P.n_used_polygons, P.n_segments, P.n_polygons, t_first, t_find, t_poly))
    straight = np.array([[-10.0, 13.0], [1010.0, 787.0]])
    crs = find_crossings(mesh, straight)
    t_straight = timeit(lambda: curve_polygons(mesh, straight), repeat=3)

    # f3 value-and-grad throughput on the largest polygons
    P = curve_polygons(mesh, curve)
    x = jnp.asarray(mesh.points)
    tri = jnp.asarray(mesh.triangles)
    scl = jnp.full(len(mesh.triangles), 0.9 * h)
    out = []
    for name, fn in (
        ("f3 exact", lambda x, p: fit_energy(x, p)),
        ("f3 thesis", lambda x, p: fit_energy(x, p, gradient="thesis")),
        ("f1 + f2 + f3 exact", lambda x, p: size_shape_energy(x, tri, scl, 1.0, 1.0) + fit_energy(x, p)),
    ):
        vg = jax.jit(jax.value_and_grad(fn))
        t0 = time.perf_counter()
        jax.block_until_ready(vg(x, P))
        t_compile = time.perf_counter() - t0
        t_run = timeit(lambda: jax.block_until_ready(vg(x, P)), repeat=20)
        out.append((name, t_compile, t_run))

    lines = [
        f"`python -m benchmarks.bench_crossings{' --quick' if quick else ''}`; {machine()}.",
        "",
        f"Mesh: Delaunay of a jittered {k} x {k} lattice over 1000 m x 800 m, {len(mesh.triangles)} triangles, "
        f"h = {h:.2f} m. Curves: one open sinusoid z = 400 + 350 sin(2 pi n x / 1000), resampled every 2 h "
        "(as a curve resampled near the element size), n chosen for the crossing count; it leaves the mesh "
        "at both ends. Host NumPy times, medians of 3. The connectivity (neighbour table, vertex-triangle CSR, "
        "boundary) is cached on the triangle array, as in the outer loop where only vertices move; the first "
        "call builds it. The KD-tree over centroids and the orientation check are rebuilt every call.",
        "",
        "| crossings | curve points | polygons | segment bucket | polygon bucket | first find_crossings (s) | find_crossings (s) | curve_polygons (s) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]:.3f} | {r[6]:.3f} | {r[7]:.3f} |")
    lines += [
        "",
        f"Worst case for the walk (one segment, one walker stepping alone): a straight 2-point line across "
        f"the mesh, {crs.n_crossings} crossings, curve_polygons {t_straight:.3f} s.",
        "",
        f"Value and gradient, jitted, on the largest polygons above ({P.n_used_segments} nodes in a bucket of "
        f"{P.n_segments}, {P.n_used_polygons} polygons); median of 20 calls after compilation, "
        "block_until_ready; compile time (first call) apart. f1 + f2 over all triangles.",
        "",
        "| energy | compile (s) | value and grad (ms) |",
        "|---|---:|---:|",
    ]
    for name, tc, tr in out:
        lines.append(f"| {name} | {tc:.2f} | {1e3 * tr:.2f} |")
    lines += ["", "Target: 1e5 crossings searched in under 1 s."]
    body = "\n".join(lines)
    print(body)
    if write:
        write_section("Crossing search and f3", body)
    return body


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args()
    main(a.quick, not a.no_write)
