"""End to end on model2 at about 1e4, 1e5, 1e6 triangles: mesh_model against Gmsh, with peak memory.

Each mesh is made in a fresh subprocess (``--worker``) so that peak memory (getrusage
maxrss) and compile caches do not mix. Gmsh (PyPI ``gmsh``, optional) meshes the same
domain with the same size field (mesh size = edge length = sqrt(3) scl, through a
background PostView field on the size grid) with the three interfaces embedded (OCC
fragments, so the mesh conforms to them). Both meshes are scored by
``quality.quality_report`` against the same size field.

Run: python -m benchmarks.bench_end_to_end [--sizes 1e4 1e5 1e6] [--repeats 3] [--no-write] [--section TITLE]
Writes the "End to end against Gmsh" section of benchmarks/RESULTS.md; issue 18's scale run,
``--sizes 1e7 --section "End to end at 1e7"`` (about an hour on 2 cores), its own section.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time

import numpy as np

from benchmarks._common import machine, maxrss_mb, run_worker, time_step_fields, write_section

MODULE = "benchmarks.bench_end_to_end"


def scaleref_for(target: float) -> float:
    """scaleref giving about ``target`` triangles inside model2's domain (host)."""
    from meshopt_jax import examples
    from meshopt_jax._sizing import expected_triangles, size_field

    ex = examples.load("model2")
    s = ex.scaleref
    for _ in range(3):
        e = expected_triangles(size_field(ex.model, scaleref=s), ex.domain.points)
        s *= math.sqrt(e / target)
    return float(s)


def _quality(mesh, ex, field) -> dict:
    from meshopt_jax import quality_report

    rep = quality_report(mesh, ex.model, ex.curves, size=field)
    return {
        **time_step_fields(rep, mesh.n_points),
        "triangles": int(mesh.n_triangles), "qmin": rep["q"]["min"], "qmean": rep["q"]["mean"], "f1": rep["f1"],
        "f2": rep["f2"], "di_min": rep["di_over_scl"]["min"],
        "curve_max": max(c["max"] for n, c in rep["curves"].items() if n != ex.domain.name),
        "domain_max": rep["curves"][ex.domain.name]["max"] if ex.domain.name in rep["curves"] else float("nan"),
    }


def worker_meshopt(scaleref: float, cache: str | None = None) -> dict:
    """One mesh_model run; with ``cache`` a folder, JAX's persistent compilation cache
    (and with it `_solve_store`'s exported solve loops) there, as the command line sets
    it up, so a run after a first one on the same folder is warm."""
    t_import = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    from meshopt_jax import Options, examples, mesh_model
    from meshopt_jax._sizing import size_field

    ex = examples.load("model2")
    field = size_field(ex.model, scaleref=scaleref)
    rss0 = maxrss_mb()
    t0 = time.perf_counter()
    res = mesh_model(ex.model, ex.curves, size=field, options=Options().replace(allow_large=True))
    wall = time.perf_counter() - t0
    solve_s = sum(h.wall_s for h in res.records)
    out = {"tool": "meshopt_jax", "wall": wall, "solves_s": solve_s, "rss_before_mb": rss0, "maxrss_mb": maxrss_mb(),
           "import_s": t0 - t_import, "status": res.status, "evaluations": sum(h.evaluations for h in res.records),
           "converged": sum(h.converged for h in res.records), "solves": len(res.records),
           "compilations": res.records[-1].compilations}
    out.update(_quality(res.mesh, ex, field))
    return out


def gmsh_mesh(ex, field):
    """Mesh model2's domain with Gmsh: OCC surface cut by the interfaces, size = sqrt(3) scl (host)."""
    import gmsh

    from meshopt_jax._mesh import Mesh

    gmsh.initialize(["-noenv"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("model2")
        occ = gmsh.model.occ

        def polyline(pts, closed):
            tags = [occ.addPoint(float(x), float(z), 0.0) for x, z in pts]
            if closed:
                tags.append(tags[0])
            return [occ.addLine(a, b) for a, b in zip(tags[:-1], tags[1:])]

        loop = occ.addCurveLoop(polyline(ex.domain.points, True))
        surf = occ.addPlaneSurface([loop])
        lines = [ln for c in ex.interfaces for ln in polyline(c.points, False)]
        occ.fragment([(2, surf)], [(1, ln) for ln in lines])
        occ.synchronize()
        # size field: a list-based view of scalar triangles over the size grid, as a background mesh
        g = field.values
        nz, nx = g.shape
        dx, dz = field.spacing
        x = field.origin[0] + dx * np.arange(nx)
        z = field.origin[1] + dz * np.arange(nz)
        X, Z = np.meshgrid(x, z)
        H = math.sqrt(3.0) * g
        ij = np.arange(nz * nx).reshape(nz, nx)
        a, b, c, d = ij[:-1, :-1].ravel(), ij[:-1, 1:].ravel(), ij[1:, 1:].ravel(), ij[1:, :-1].ravel()
        tri = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
        Xf, Zf, Hf = X.ravel(), Z.ravel(), H.ravel()
        data = np.c_[Xf[tri], Zf[tri], np.zeros_like(Xf[tri]), Hf[tri]].ravel()
        view = gmsh.view.add("size")
        gmsh.view.addListData(view, "ST", len(tri), data.tolist())
        fld = gmsh.model.mesh.field.add("PostView")
        gmsh.model.mesh.field.setNumber(fld, "ViewTag", view)
        gmsh.model.mesh.field.setAsBackgroundMesh(fld)
        for opt in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints", "Mesh.MeshSizeFromCurvature"):
            gmsh.option.setNumber(opt, 0)
        t0 = time.perf_counter()
        gmsh.model.mesh.generate(2)
        t_generate = time.perf_counter() - t0
        tags, coords, _ = gmsh.model.mesh.getNodes()
        etypes, _, enodes = gmsh.model.mesh.getElements(2)
        tri_nodes = np.concatenate([n for t, n in zip(etypes, enodes) if t == 2]).reshape(-1, 3)
        lookup = np.zeros(int(tags.max()) + 1, np.int64)
        lookup[tags.astype(np.int64)] = np.arange(len(tags))
        pts = coords.reshape(-1, 3)[:, :2]
        used = np.unique(lookup[tri_nodes.astype(np.int64)])
        remap = np.full(len(pts), -1)
        remap[used] = np.arange(len(used))
        mesh = Mesh(pts[used], remap[lookup[tri_nodes.astype(np.int64)]], orient=True)
        return mesh, t_generate, gmsh.__version__
    finally:
        gmsh.finalize()


def worker_gmsh(scaleref: float) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from meshopt_jax import examples
    from meshopt_jax._sizing import size_field

    ex = examples.load("model2")
    field = size_field(ex.model, scaleref=scaleref)
    rss0 = maxrss_mb()
    t0 = time.perf_counter()
    mesh, t_gen, version = gmsh_mesh(ex, field)
    wall = time.perf_counter() - t0
    out = {"tool": f"Gmsh {version}", "wall": wall, "generate_s": t_gen, "rss_before_mb": rss0, "maxrss_mb": maxrss_mb(),
           "status": f"generate(2) alone {t_gen:.1f} s"}
    out.update(_quality(mesh, ex, field))
    return out


def gmsh_available() -> str | None:
    try:
        import gmsh

        return gmsh.__version__
    except Exception:  # noqa: BLE001 - ImportError or a broken shared library
        return None


TITLE = "End to end against Gmsh"
#: issue 18's scale run, kept beside the 1e4-1e6 table: ``--sizes 1e7 --section "End to end at 1e7"``
SCALE_TITLE = "End to end at 1e7"


# from this size on each tool runs once (the rule: a median of three below it)
ONCE_FROM = 1e6


# warm runs (a compilation cache filled by a first run) below this size: at 1e6 one more
# pair of runs would add about 8 minutes, and compilation (6.3 s on the main job in
# bench_second_run) is a few percent of such a run (250-350 s)
WARM_BELOW = 1e6


def _median_run(tool: str, scaleref: float, n: int, cache: str | None = None) -> dict:
    """The worker run n times in fresh processes: the first run's record (the meshes are
    deterministic) with ``wall`` the median of the n walls and ``walls`` all of them."""
    extra = ["--cache", cache] if cache else []
    runs = [run_worker(MODULE, ["--worker", tool, repr(scaleref), *extra]) for _ in range(n)]
    if any("error" in r or "wall" not in r for r in runs):
        return next(r for r in runs if "error" in r or "wall" not in r)
    walls = [r["wall"] for r in runs]
    return {**runs[0], "wall": float(np.median(walls)), "walls": walls}


def _warm_run(scaleref: float, n: int) -> dict:
    """Ours on a fresh cache folder: one run to fill it (not timed), then n timed runs."""
    with tempfile.TemporaryDirectory(prefix="meshopt_jax_bench_cache_") as cache:
        first = run_worker(MODULE, ["--worker", "meshopt", repr(scaleref), "--cache", cache])
        if "error" in first:
            return first
        return _median_run("meshopt", scaleref, n, cache)


def run(sizes, repeats: int = 3, section: str = TITLE) -> tuple[str, list[dict]]:
    """Both tools at each size; the markdown body of ``section`` (named in its command line
    where it is not the default, so that the line rewrites the same section) and the records."""
    repeats = max(1, int(repeats))
    version = gmsh_available()
    rows = [
        "| target | scaleref (m) | tool | triangles | wall (s) | ours / Gmsh time | warm cache: wall (s) | warm / Gmsh "
        "| in solves (s) | evaluations | converged "
        "| peak RSS (MB) | RSS after imports (MB) "
        "| q min | q mean | f1 | smallest di/scl | max interface distance (scl) | dt assembled (ms) "
        "| dt (assembled) / Gmsh's | nodes / dt (1/s) | status |",
        "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    records = []
    for target in sizes:
        s = scaleref_for(target)
        n = repeats if target < ONCE_FROM else 1
        ours = _median_run("meshopt", s, n)
        warm = _warm_run(s, n) if target < WARM_BELOW else None
        theirs = _median_run("gmsh", s, n) if version else {"skipped": True}
        if warm is not None and "wall" in warm and "wall" in ours:
            ours = {**ours, "warm_wall": warm["wall"], "warm_walls": warm["walls"]}
        records.append({"target": target, "scaleref": s, "meshopt": ours, "gmsh": theirs})
        for r, other in ((ours, theirs), (theirs, None)):
            if "skipped" in r:
                rows.append(f"| {target:.0e} | {s:.3f} | Gmsh | skipped: gmsh is not installed |")
                continue
            if "error" in r:
                rows.append(f"| {target:.0e} | {s:.3f} | {'meshopt_jax' if other is not None else 'Gmsh'} | failed: {r['error'][-300:]!r} |")
                continue
            ratio = f"{r['wall'] / other['wall']:.2f}" if other is not None and "wall" in other else ""
            warm_cells = " | "
            if "warm_wall" in r:
                warm_ratio = f"{r['warm_wall'] / other['wall']:.2f}" if "wall" in other else ""
                warm_cells = f"{r['warm_wall']:.1f} | {warm_ratio}"
            dt_ratio = f"{r['dt_assembled'] / other['dt_assembled']:.2f}" if other is not None and "dt_assembled" in other else ""
            ours_only = (f"{r['solves_s']:.1f} | {r['evaluations']} | {r['converged']} / {r['solves']}" if "solves" in r
                         else " | | ")
            rows.append(
                f"| {target:.0e} | {s:.3f} | {r['tool']} | {r['triangles']} | {r['wall']:.1f} | {ratio} | {warm_cells} | {ours_only} "
                f"| {r['maxrss_mb']:.0f} "
                f"| {r['rss_before_mb']:.0f} | {r['qmin']:.3f} | {r['qmean']:.4f} | {r['f1']:.4f} | {r['di_min']:.3f} "
                f"| {r['curve_max']:.3f} | {1e3 * r['dt_assembled']:.4g} | {dt_ratio} | {r['nodes_per_dt']:.3g} "
                f"| {r.get('status', 'ok')} |"
            )
        print("\n".join(rows[-2:]), flush=True)
    note = (
        f"Gmsh {version} from PyPI, default 2D algorithm (Frontal-Delaunay), default thread settings."
        if version else "Gmsh is not installed (`pip install gmsh`), so its rows are missing."
    )
    body = (
        f"`python -m benchmarks.bench_end_to_end --sizes {' '.join(f'{s:.0e}' for s in sizes)} --repeats {repeats}"
        + (f' --section "{section}"' if section != TITLE else "") + "`; "
        f"{machine()}.\n\n"
        + (f"Wall times are the median of {repeats} runs per tool below {ONCE_FROM:.0e} triangles, one run from "
           "there on.\n\n" if repeats > 1 else "One run per tool and size.\n\n")
        + "Built-in model2 (three interfaces), scaleref chosen so that `expected_triangles` over the domain hits the "
        "target; one fresh process per mesh. meshopt_jax: `mesh_model(model, curves, size=field, options=Options().replace(allow_large=True))` "
        "with the defaults (initial mesh, stage 1, stage 2 rounds unless the start is seeded on the curves, "
        "snapping and polish, trimming), wall time including JAX "
        f"compilation. Warm cache (below {WARM_BELOW:.0e} triangles): the same run with JAX's persistent "
        "compilation cache on a fresh folder (`jax_compilation_cache_dir`, min compile time 0, as the command "
        "line sets it up; `_solve_store` keeps the exported solve loops there), filled by one untimed run first, "
        "then the median of as many timed runs: what a second run of the same model and size costs. Gmsh: the domain polygon as an OCC surface fragmented by the interface polylines (embedded, "
        "conforming), mesh size sqrt(3) scl from a PostView background field on the size grid (sizes from points, "
        "boundary and curvature off), `generate(2)`; wall time from `initialize` to the extracted mesh. "
        + note + " Both meshes scored by `quality_report` with the same size field: q = 2 di/do, f1 = "
        "sqrt(mean (di/scl - 1)^2), smallest di/scl, and the largest distance of the interfaces to the mesh edges "
        "(in units of the local scl). dt assembled: `quality_report(...)[\"time_step\"][\"dt_assembled\"]`, the "
        "stable leapfrog step 2 / sqrt(lambda_max) of the assembled P1 acoustic operator (vp^2 stiffness, lumped "
        "mass; `stable_time_step`); nodes / dt is an explicit solver's cost per simulated second up to a constant "
        "(work per step ~ vertices, steps ~ 1 / dt): lower is cheaper. In solves: the inner solves' own wall time "
        "(`records[i].wall_s`, compilation included; the rest is host work: the initial mesh, flips, crossings, "
        "snapping, trimming); evaluations: energy evaluations over all of them (one per optimiser step); "
        "converged: the solves that stopped on their convergence test rather than the step budget. Peak RSS: `VmHWM` of the worker process (getrusage's ru_maxrss is inherited across fork + exec on Linux, so it would show the parent's peak), which includes "
        "the imports (the column after it).\n\n" + "\n".join(rows)
        + "\n\nTargets: end to end faster than Gmsh with embedded curves at 1e5 and 1e6 triangles, at better "
        "quality; peak memory linear in the mesh size."
    )
    return body, records


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--repeats", type=int, default=3, help=f"runs per tool and size below {ONCE_FROM:.0e} (median wall)")
    ap.add_argument("--worker", nargs=2, metavar=("TOOL", "SCALEREF"))
    ap.add_argument("--cache", help="worker: JAX's persistent compilation cache in this folder (ours only)")
    ap.add_argument("--section", default=TITLE,
                    help=f"the RESULTS.md section to write (default {TITLE!r}; the 1e7 run writes {SCALE_TITLE!r})")
    args = ap.parse_args(argv)
    if args.worker:
        tool, s = args.worker[0], float(args.worker[1])
        print(json.dumps(worker_meshopt(s, args.cache) if tool == "meshopt" else worker_gmsh(s)))
        return
    body, _ = run(args.sizes, args.repeats, args.section)
    print(body)
    if not args.no_write:
        write_section(args.section, body)


if __name__ == "__main__":
    main()
