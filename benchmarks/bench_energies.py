"""Value and gradient of f1 + 15 f2 and of f1 + 15 f2 + f3: jitted JAX against the NumPy hand gradients.

Run: python -m benchmarks.bench_energies [--sizes 1e4 1e5 1e6] [--no-write]
Writes the "Energies f1 + f2" and "Energies f1 + f2 + f3" sections of benchmarks/RESULTS.md
and benchmarks/throughput.png.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks._common import HERE, lattice_mesh, machine, timeit, write_section  # noqa: E402
from meshopt_jax import _energies as energies, _reference as reference  # noqa: E402
from meshopt_jax._polygons import curve_polygons  # noqa: E402
from meshopt_jax._fit import fit_energy  # noqa: E402
from meshopt_jax._mesh import Mesh  # noqa: E402

__all__ = ["lattice_mesh", "run", "main"]


def wavy_curves(mesh: Mesh, n_curves: int = 3) -> list[np.ndarray]:
    """Open sinusoids across the mesh, resampled about every 2 lattice spacings (host)."""
    lo, hi = mesh.points.min(0), mesh.points.max(0)
    w, h = hi - lo
    x = np.linspace(lo[0] - 5, hi[0] + 5, max(int(w / 20), 8))
    out = []
    for k in range(n_curves):
        zc = lo[1] + h * (k + 1) / (n_curves + 1)
        out.append(np.c_[x, zc + 0.1 * h / n_curves * np.sin(2 * np.pi * 3 * (x - lo[0]) / w + k)])
    return out


def _timed(vg, args, repeat):
    t0 = time.perf_counter()
    jax.block_until_ready(vg(*args))
    compile_s = time.perf_counter() - t0
    return compile_s, timeit(lambda: jax.block_until_ready(vg(*args)), 3 * repeat)


def bench(mesh: Mesh, repeat: int, with_f3: bool) -> dict:
    """Compile time, JAX and NumPy medians (s) for one mesh; both measured here, interleaved."""
    scl = np.full(mesh.n_triangles, 6.0)
    p, t, s = jnp.asarray(mesh.points), jnp.asarray(mesh.triangles), jnp.asarray(scl)
    out = {}
    if not with_f3:
        vg = jax.jit(jax.value_and_grad(energies.size_shape_energy))
        out["compile"], out["jax"] = _timed(vg, (p, t, s, 1.0, 15.0), repeat)
        out["numpy"] = timeit(lambda: reference.f12_g12(mesh.points, mesh.triangles, scl, 1.0, 15.0), repeat)
        # JAX again after NumPy, so that both see the same machine load; the median of the two medians.
        out["jax"] = 0.5 * (out["jax"] + timeit(lambda: jax.block_until_ready(vg(p, t, s, 1.0, 15.0)), 3 * repeat))
        return out
    P = curve_polygons(mesh, wavy_curves(mesh))
    out["polygons"] = int(P.n_used_polygons)
    for mode in ("exact", "thesis"):

        def f(p, P, mode=mode):
            return energies.size_shape_energy(p, t, s, 1.0, 15.0) + fit_energy(p, P, gradient=mode)

        vg = jax.jit(jax.value_and_grad(f))
        out[f"compile_{mode}"], out[f"jax_{mode}"] = _timed(vg, (p, P), repeat)

    def ref():
        f12, g12 = reference.f12_g12(mesh.points, mesh.triangles, scl, 1.0, 15.0)
        f3, g3 = reference.f3_g3_thesis(mesh.points, P)
        return f12 + f3, g12 + g3

    out["numpy"] = timeit(ref, repeat)
    return out


def run(sizes, repeat: int = 7, plot: bool = True) -> tuple[str, str, list[dict]]:
    rows12 = [
        "| triangles | order | NumPy reference (M tri/s) | JAX jit (M tri/s) | JAX / NumPy | compile (s) |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    rows123 = [
        "| triangles | polygons | order | NumPy f12_g12 + f3_g3_thesis (M tri/s) | JAX exact (M tri/s) | JAX thesis (M tri/s) "
        "| exact / NumPy | thesis / NumPy | compile exact, thesis (s) |",
        "|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    records = []
    for size in sizes:
        mesh = lattice_mesh(size)
        for order, m in (("random", mesh), ("Hilbert", mesh.reorder()[0])):
            mt = m.n_triangles / 1e6
            r = bench(m, repeat, with_f3=False)
            rows12.append(
                f"| {m.n_triangles:,} | {order} | {mt / r['numpy']:.2f} | {mt / r['jax']:.2f} | "
                f"{r['numpy'] / r['jax']:.1f}x | {r['compile']:.2f} |"
            )
            print(rows12[-1], flush=True)
            r3 = bench(m, repeat, with_f3=True)
            rows123.append(
                f"| {m.n_triangles:,} | {r3['polygons']:,} | {order} | {mt / r3['numpy']:.2f} | {mt / r3['jax_exact']:.2f} "
                f"| {mt / r3['jax_thesis']:.2f} | {r3['numpy'] / r3['jax_exact']:.1f}x | {r3['numpy'] / r3['jax_thesis']:.1f}x "
                f"| {r3['compile_exact']:.2f}, {r3['compile_thesis']:.2f} |"
            )
            print(rows123[-1], flush=True)
            records.append({"triangles": m.n_triangles, "order": order, "f12": r, "f123": r3})
    text = (
        "Jittered-lattice Delaunay meshes; median of repeated calls after compilation "
        "(`block_until_ready`), JAX and NumPy measured in the same run one after the other; compile time "
        "(first call) apart. 'random' is a shuffled vertex and triangle order, 'Hilbert' the order of "
        "`Mesh.reorder()`. float64."
    )
    body12 = (
        f"`python -m benchmarks.bench_energies`; {machine()}.\n\n"
        "Value and gradient of f1 + 15 f2 (eqs. 5-5, 5-8), `energies.size_shape_energy` under "
        "`jax.jit(jax.value_and_grad(...))` against `reference.f12_g12`. " + text + "\n\n" + "\n".join(rows12)
        + "\n\nTarget: at 1e6 triangles JAX at least 20x the NumPy reference."
    )
    body123 = (
        "Value and gradient of f1 + 15 f2 + f3 on the same meshes with three open sinusoids across them "
        "(polygons from `curve_polygons`, padded buckets), JAX with `gradient=\"exact\"` and `\"thesis\"` "
        "against `reference.f12_g12 + reference.f3_g3_thesis` (the thesis's partial g3). " + text + "\n\n"
        + "\n".join(rows123)
    )
    if plot:
        throughput_png(records)
        body12 += "\n\n![throughput against size](throughput.png)"
    return body12, body123, records


def throughput_png(records, path=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for order, ls in (("random", "--"), ("Hilbert", "-")):
        rs = [r for r in records if r["order"] == order]
        n = np.array([r["triangles"] for r in rs], float)
        if not len(n):
            continue
        ax.plot(n, n / 1e6 / np.array([r["f12"]["jax"] for r in rs]), "o" + ls, color="C0", label=f"JAX f1+f2, {order}")
        ax.plot(n, n / 1e6 / np.array([r["f12"]["numpy"] for r in rs]), "s" + ls, color="C1", label=f"NumPy f1+f2, {order}")
        ax.plot(n, n / 1e6 / np.array([r["f123"]["jax_exact"] for r in rs]), "^" + ls, color="C2", label=f"JAX f1+f2+f3 exact, {order}")
        ax.plot(n, n / 1e6 / np.array([r["f123"]["numpy"] for r in rs]), "v" + ls, color="C3", label=f"NumPy f1+f2+f3, {order}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles")
    ax.set_ylabel("value + gradient throughput (M triangles / s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path or HERE / "throughput.png", dpi=110)
    plt.close(fig)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    b12, b123, _ = run(args.sizes, args.repeat, plot=not args.no_write)
    if not args.no_write:
        write_section("Energies f1 + f2", b12)
        write_section("Energies f1 + f2 + f3", b123)
    return b12 + "\n\n" + b123


if __name__ == "__main__":
    main()
