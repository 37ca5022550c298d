"""Value and gradient of w1 f1 + w2 f2: jitted JAX against the NumPy hand gradients.

Run: python -m benchmarks.bench_energies [--sizes 1e4 1e5 1e6]
Writes the "Energies f1 + f2" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial import Delaunay  # noqa: E402

from benchmarks._common import machine, timeit, write_section  # noqa: E402
from meshopt_jax import energies, reference  # noqa: E402
from meshopt_jax.mesh import Mesh  # noqa: E402


def lattice_mesh(n_triangles: float, seed: int = 0) -> Mesh:
    """A jittered-lattice Delaunay mesh of about ``n_triangles`` triangles, vertices shuffled."""
    rng = np.random.default_rng(seed)
    k = int(np.sqrt(n_triangles / 2)) + 1
    gx, gz = np.meshgrid(np.arange(k, dtype=float), np.arange(k, dtype=float))
    pts = np.c_[gx.ravel(), gz.ravel()] + rng.uniform(-0.3, 0.3, (k * k, 2))
    pts = pts[rng.permutation(len(pts))] * 10.0
    tri = Delaunay(pts).simplices
    return Mesh(pts, tri[rng.permutation(len(tri))], orient=True)


def bench(mesh: Mesh, repeat: int) -> dict:
    scl = np.full(mesh.n_triangles, 6.0)
    p, t, s = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles), jnp.asarray(scl)
    vg = jax.jit(jax.value_and_grad(energies.size_shape_energy))
    t0 = time.perf_counter()
    jax.block_until_ready(vg(p, t, s, 1.0, 15.0))
    compile_s = time.perf_counter() - t0
    jax_s = timeit(lambda: jax.block_until_ready(vg(p, t, s, 1.0, 15.0)), repeat)
    np_s = timeit(lambda: reference.f12_g12(mesh.points, mesh.triangles, scl, 1.0, 15.0), max(1, repeat // 2))
    return {"compile": compile_s, "jax": jax_s, "numpy": np_s}


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    rows = [
        "| triangles | order | NumPy reference (M tri/s) | JAX jit (M tri/s) | JAX / NumPy | compile (s) |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for size in args.sizes:
        mesh = lattice_mesh(size)
        for order, m in (("random", mesh), ("Hilbert", mesh.reorder()[0])):
            r = bench(m, args.repeat)
            mt = m.n_triangles / 1e6
            rows.append(
                f"| {m.n_triangles:,} | {order} | {mt / r['numpy']:.2f} | {mt / r['jax']:.2f} | "
                f"{r['numpy'] / r['jax']:.1f}x | {r['compile']:.2f} |"
            )
            print(rows[-1], flush=True)
    body = (
        f"Machine: {machine()}.\n\n"
        "Value and gradient of f1 + 15 f2 (eqs. 5-5, 5-8) on jittered-lattice Delaunay meshes; "
        "median of repeated calls after compilation (`block_until_ready`), both measured in the "
        "same run. 'random' is a shuffled vertex and triangle order, 'Hilbert' the order of "
        "`Mesh.reorder()`.\n\n" + "\n".join(rows)
    )
    if not args.no_write:
        write_section("Energies f1 + f2", body)
    return body


if __name__ == "__main__":
    main()
