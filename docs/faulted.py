"""The ``faulted`` built-in example: its mesh picture for the README, and its quality against Gmsh's.

Run from the repository root: ``python docs/faulted.py [--gmsh] [--out docs/faulted.png]``.
Meshes the example with ``mesh_model`` at its recommended scaleref, prints q min, q mean,
the largest interface distance / scl, the smallest di / scl and the status, draws the
mesh over the velocity model with the horizons; with ``--gmsh`` also meshes the same
domain, horizons embedded and the same size field, with Gmsh
(``benchmarks.bench_end_to_end.gmsh_mesh``) and prints its row.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def summary(mesh, ex, field) -> dict:
    """The README's columns for one mesh, scored against the example's size field (host)."""
    from meshopt_jax import quality_report

    rep = quality_report(mesh, ex.model, ex.curves, size=field)
    horizons = {n: c["max"] for n, c in rep["curves"].items() if n != ex.domain.name}
    return {"triangles": int(mesh.n_triangles), "q_min": rep["q"]["min"], "q_mean": rep["q"]["mean"],
            "curve_max": max(horizons.values()), "worst_curve": max(horizons, key=horizons.get),
            "domain_max": rep["curves"][ex.domain.name]["max"], "di_min": rep["di_over_scl"]["min"]}


def row(tool: str, s: dict, wall: float, status: str) -> str:
    return (f"| {tool} | {s['triangles']:,} | {wall:.1f} | {s['q_min']:.3f} | {s['q_mean']:.3f} | "
            f"{s['curve_max']:.3f} ({s['worst_curve']}) | {s['domain_max']:.3f} | {s['di_min']:.3f} | {status} |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "faulted.png"), help="the picture (default docs/faulted.png)")
    ap.add_argument("--gmsh", action="store_true", help="also mesh with Gmsh and print its row")
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import meshopt_jax as mj

    ex = mj.examples.load("faulted")
    field = mj.size_field(ex.model, scaleref=ex.scaleref)
    t0 = time.perf_counter()
    res = mj.mesh_model(ex.model, ex.curves, size=field)
    wall = time.perf_counter() - t0
    print("| faulted | triangles | wall (s) | q min | q mean | horizon max / scl | domain max / scl "
          "| smallest di/scl | status |\n|---|---:|---:|---:|---:|---:|---:|---:|---|")
    print(row("meshopt_jax", summary(res.mesh, ex, field), wall, res.status))
    for j in res.joins:
        print(f"join: {j}", file=sys.stderr)
    ax = mj.plot_mesh(res.mesh, ex.model, ex.curves)
    ax.figure.set_size_inches(11, 6)
    ax.set_title(f"faulted: {res.mesh.n_triangles:,} triangles, horizons from curves_from_velocity")
    ax.figure.savefig(args.out, dpi=110, bbox_inches="tight")
    plt.close(ax.figure)
    if args.gmsh:
        sys.path.insert(0, str(ROOT))
        from benchmarks.bench_end_to_end import gmsh_mesh

        t0 = time.perf_counter()
        mesh, _, version = gmsh_mesh(ex, field)
        print(row(f"Gmsh {version}", summary(mesh, ex, field), time.perf_counter() - t0, "-"))


if __name__ == "__main__":
    main()
