"""Benchmark: real curves (issue 20), ours against Gmsh with the curves embedded, one run.

On each model: the sharp zigzag (teeth below the element size), the faulted example
(a pinch-out, a fault offset, a rough sea floor; horizons from curves_from_velocity),
the built-in model2, zigzag_smooth and model1, and a layer closing to 30 m under 100 m elements.
Both meshers get the same domain, curves and velocity size field (eq. 5-1); each mesh is
scored by the same ``quality_report`` against that size field. Columns: triangles, wall
time, our energy evaluations and converged solves, q min, q mean, f1 (the rms of di/scl - 1 against the velocity's scl: with
follow="refine" the size is lowered on purpose where a curve needs it, which f1 counts as
error), the largest distance of any curve (as given) from the mesh edges in
scl, the smallest di/scl, the assembled P1 time step, the vertices outside the domain curve
and the boundary vertices with one triangle away from its corners under 100 degrees
(`boundary_check`), and our status. Zigzag and faulted are also meshed at
tolerance 0.05 (``TIGHT``), issue 21's bound: their evaluations count every run the refit makes.

    python -m benchmarks.bench_curves [--models zigzag faulted ...] [--no-write]
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np

from benchmarks._common import fmt, machine, write_section

TITLE = "Real curves against Gmsh"
MODELS = ("zigzag", "faulted", "model2", "zigzag_smooth", "model1", "closing_layer")
#: the models our default tolerance (0.1 scl) leaves farther than issue 21's 0.05 scl, also
#: meshed at tolerance 0.05 (`CurveOptions.tolerance`, the refit meets it where it can)
TIGHT = {"zigzag": 0.05, "faulted": 0.05}


def closing_layer():
    """Two interfaces closing from 500 m to 30 m at the right side; scaleref 60 (100 m elements there)."""
    import meshopt_jax as mj

    W, H, d = 4000.0, 2000.0, 10.0
    x, z = np.arange(0, W + d, d), np.arange(0, H + d, d)
    X, Z = np.meshgrid(x, z)
    zb = 1300.0 + (830.0 - 1300.0) * X / W
    vp = np.where(Z < 800, 1800.0, np.where(Z < zb, 2500.0, 3200.0))
    xs = np.linspace(0, W, 81)
    domain = mj.Curve([[0, 0], [W, 0], [W, H], [0, H]], closed=True, name="domain")
    a = mj.Curve(np.c_[xs, np.full_like(xs, 800.0)], name="A")
    b = mj.Curve(np.c_[xs, 1300.0 + (830.0 - 1300.0) * xs / W], name="B")
    return SimpleNamespace(name="closing_layer", model=mj.VelocityModel(vp, (d, d)), curves=(domain, a, b),
                           domain=domain, interfaces=(a, b), scaleref=60.0)


def _load(name):
    import meshopt_jax as mj

    return closing_layer() if name == "closing_layer" else mj.examples.load(name)


def _score(mesh, ex, field) -> dict:
    from meshopt_jax import quality_report
    from meshopt_jax._boundary_check import boundary_check

    rep = quality_report(mesh, ex.model, ex.curves, size=field)
    edge = boundary_check(mesh, ex.domain)
    return {"triangles": int(mesh.n_triangles), "q_min": rep["q"]["min"], "q_mean": rep["q"]["mean"], "f1": rep["f1"],
            "fit": max(c["max"] for c in rep["curves"].values()), "di_min": rep["di_over_scl"]["min"],
            "dt_ms": 1e3 * rep["time_step"]["dt_assembled"], "outside": edge["outside"], "single": edge["single"]}


def run(models=MODELS) -> list[dict]:
    import meshopt_jax as mj
    from benchmarks.bench_end_to_end import gmsh_mesh

    rows = []
    for name in models:
        ex = _load(name)
        field = mj.size_field(ex.model, scaleref=ex.scaleref)
        ours = [_ours(ex, field, mj.Options(), "meshopt_jax")]
        if name in TIGHT:
            tight = mj.Options().replace(curves=mj.CurveOptions(tolerance=TIGHT[name]))
            ours.append(_ours(ex, field, tight, f"meshopt_jax, tolerance {TIGHT[name]:g}"))
        t0 = time.perf_counter()
        mesh, _, version = gmsh_mesh(ex, field)
        peer = dict(_score(mesh, ex, field), tool=f"Gmsh {version}", model=name,
                    seconds=time.perf_counter() - t0, status="-")
        rows += [*ours, peer]
        print(*ours, peer, sep="\n", flush=True)
    return rows


def _ours(ex, field, options, tool: str) -> dict:
    """One warm mesh_model (compiled by a first run) of ``ex``, scored."""
    import meshopt_jax as mj

    mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=options)  # compiled once: timings without it
    t0 = time.perf_counter()
    res = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=options)
    return dict(_score(res.mesh, ex, field), tool=tool, model=ex.name, seconds=time.perf_counter() - t0,
                status=res.status, evaluations=sum(h.evaluations for h in res.records),
                converged=f"{sum(h.converged for h in res.records)} / {len(res.records)}")


def table(rows) -> str:
    head = ("| model | tool | triangles | wall (s) | evaluations | converged | q min | q mean | f1 | curves max / scl "
            "| smallest di/scl | dt assembled (ms) | outside / single | status |\n"
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n")
    body = "".join(
        f"| {r['model']} | {r['tool']} | {r['triangles']:,} | {r['seconds']:.1f} | {r.get('evaluations', '')} | "
        f"{r.get('converged', '')} | {fmt(r['q_min'])} | "
        f"{r['q_mean']:.4f} | {r['f1']:.4f} | {fmt(r['fit'])} | {fmt(r['di_min'])} | {fmt(r['dt_ms'])} | "
        f"{r['outside']} / {r['single']} | {r['status']} |\n"
        for r in rows
    )
    note = (f"\n{machine()}. Ours warm (compiled by a first run); the same velocity size field "
            "(eq. 5-1) for both, scored by the same quality_report against it; curves as given. Evaluations: "
            "energy evaluations over all our inner solves (one per optimiser step); converged: the solves that "
            "stopped on their convergence test, not the step budget. Gmsh "
            "(Frontal-Delaunay, curves embedded as polylines) conforms by construction, but keeps every "
            "curve point as a node (20 m apart on model2's curves under 40-75 m elements, 8-31 m on "
            "faulted's), which makes short edges and costs its q mean at these sizes.\n")
    return head + body + note


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    body = table(run(args.models))
    print(body)
    if not args.no_write:
        write_section(TITLE, body)
    return body


if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    main()
