"""mesh_model benchmarks: compilations, exact against thesis gradient (one process each).

Run: python -m benchmarks.bench_mesh_model [--quick] [--no-write]
Writes the "Compilations over mesh_model" and "Exact against thesis gradient" sections.
Each measurement runs in a fresh subprocess (``--worker``) so that compile caches and
peak memory do not mix.
"""

from __future__ import annotations

import argparse
import json
import time

from benchmarks._common import machine, maxrss_mb, run_worker, time_step_fields, write_section

MODULE = "benchmarks.bench_mesh_model"


def _solves(records):
    keys = ("stage", "round", "steps", "evaluations", "result", "wall_s", "compilations")
    return [{k: str(getattr(h, k)) if k == "result" else getattr(h, k) for k in keys} for h in records]


def worker(model: str, gradient: str, repeats: int, scaleref: float | None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from meshopt_jax import Options, examples, mesh_model, quality_report
    from meshopt_jax._sizing import size_field

    ex = examples.load(model)
    s = scaleref or ex.scaleref
    field = size_field(ex.model, scaleref=s)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = mesh_model(ex.model, ex.curves, size=field, options=Options().replace(gradient=gradient))
        wall = time.perf_counter() - t0
        runs.append({"wall": wall, "solves": _solves(res.records), "status": res.status})
    rep = quality_report(res.mesh, ex.model, ex.curves, size=field)
    last = res.records
    f_last = {k: float(getattr(h, k)[np.isfinite(h.total)][-1]) if h.evaluations else float("nan")
              for h in last[-1:] for k in ("f1", "f2", "f3")}
    s2 = [h for h in last if h.stage == "stage2"]
    f3_stage2 = float(s2[-1].f3[np.isfinite(s2[-1].total)][-1]) if s2 else float("nan")
    return {
        "model": model, "gradient": gradient, "scaleref": s, "triangles": res.mesh.n_triangles, "runs": runs,
        "steps": sum(h.steps for h in last), "evaluations": sum(h.evaluations for h in last),
        "f1": rep["f1"], "f2": rep["f2"], "f3": rep["f3"], "f3_stage2": f3_stage2, "last": f_last,
        "qmin": rep["q"]["min"], "qmean": rep["q"]["mean"], "di_min": rep["di_over_scl"]["min"],
        "curve_max": max((c["max"] for c in rep["curves"].values()), default=float("nan")),
        "fit_before_snap": res.fit_before_snap, "maxrss_mb": maxrss_mb(), **time_step_fields(rep, res.mesh.n_points),
    }


def compile_section(r: dict) -> str:
    if "error" in r:
        return f"mesh_model failed: {r['error'][-500:]}"
    first, second = r["runs"][0], r["runs"][-1]
    rows = [
        "| solve | steps | evaluations | first run: wall (s) | compilations so far | second run: wall (s) | compilations so far |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for a, b in zip(first["solves"], second["solves"]):
        rows.append(
            f"| {a['stage']} {a['round']} | {a['steps']} | {a['evaluations']} | {a['wall_s']:.2f} | {a['compilations']} "
            f"| {b['wall_s']:.2f} | {b['compilations']} |"
        )
    tot1 = sum(a["wall_s"] for a in first["solves"])
    tot2 = sum(b["wall_s"] for b in second["solves"][: len(first["solves"])])
    return (
        f"`python -m benchmarks.bench_mesh_model`; {machine()}.\n\n"
        f"`mesh_model` on built-in {r['model']} (scaleref {r['scaleref']:g} m, {r['triangles']} triangles after trimming), "
        "run twice in one fresh process. 'compilations' is `records[i].compilations` (energy traces since the "
        "run started: each is one compilation of a solve). The second run reuses the compiled solves "
        "(same shapes); where the shapes differ (edge flips and boundary collapses do not change them; "
        "a different polygon bucket does) it compiles again.\n\n" + "\n".join(rows) + "\n\n"
        f"Whole run: first {first['wall']:.1f} s, second {second['wall']:.1f} s; inner solves {tot1:.1f} s then {tot2:.1f} s, "
        f"so about {tot1 - tot2:.1f} s of the first run is compilation "
        f"({first['solves'][-1]['compilations']} compilations in the first run, "
        f"{second['solves'][-1]['compilations']} in the second)."
    )


def gradient_section(results: list[dict]) -> str:
    rows = [
        "| model | gradient | triangles | steps | evaluations | wall (s) | f1 | f2 | f3 (end of stage 2) | q min | q mean "
        "| max curve distance before snap (scl) | max curve distance (scl) | dt assembled (ms) | nodes / dt (1/s) | status |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in results:
        if "error" in r:
            rows.append(f"| {r.get('model', '?')} | {r.get('gradient', '?')} | failed: {r['error'][-200:]!r} |")
            continue
        rows.append(
            f"| {r['model']} | {r['gradient']} | {r['triangles']} | {r['steps']} | {r['evaluations']} | {r['runs'][0]['wall']:.1f} "
            f"| {r['f1']:.4f} | {r['f2']:.4f} | {r['f3_stage2']:.3g} | {r['qmin']:.3f} | {r['qmean']:.4f} "
            f"| {r['fit_before_snap']:.3f} | {r['curve_max']:.3f} | {1e3 * r['dt_assembled']:.4g} | {r['nodes_per_dt']:.3g} "
            f"| {r['runs'][0]['status']} |"
        )
    return (
        f"`python -m benchmarks.bench_mesh_model`; {machine()}.\n\n"
        "`mesh_model(model, curves, scaleref=example.scaleref, options=Options().replace(gradient=...))` with the default weights (1, 15, 1), "
        "solver and snapping, one fresh process per row (wall time includes compilation). Steps and evaluations "
        "summed over all inner solves. f1, f2 of the final (snapped, trimmed) mesh against the size field; f3 "
        "(solver units) at the end of the last stage-2 solve; curve distances from `quality_report(...)[\"curves\"]` "
        "(largest over the curves, in units of the local scl), before snapping (`fit_before_snap`, the thesis's "
        "non-conforming result) and after; dt assembled: the stable leapfrog step of the assembled P1 "
        "operator (`quality_report(...)[\"time_step\"][\"dt_assembled\"]`), nodes / dt an explicit solver's cost "
        "per simulated second up to a constant.\n\n" + "\n".join(rows)
    )


def run(quick: bool = False):
    # The compile measurement (two runs in one process) doubles as the exact-gradient row of its model.
    compile_model = "model1" if quick else "model2"
    models = ["model1"] if quick else ["model1", "model2", "zigzag", "zigzag_smooth"]
    res = []
    t_c = None
    for m in models:
        for g in ("exact", "thesis"):
            twice = m == compile_model and g == "exact"
            r = run_worker(MODULE, ["--worker", m, g, "2" if twice else "1"])
            if twice:
                t_c = r
            r.setdefault("model", m)
            r.setdefault("gradient", g)
            res.append(r)
            print(m, g, {k: r.get(k) for k in ("steps", "evaluations", "f1", "f2", "qmin", "curve_max")}, flush=True)
    return compile_section(t_c), gradient_section(res), {"compile": t_c, "gradient": res}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--worker", nargs=3, metavar=("MODEL", "GRADIENT", "REPEATS"))
    ap.add_argument("--scaleref", type=float, default=None)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], args.worker[1], int(args.worker[2]), args.scaleref)))
        return
    c, g, _ = run(args.quick)
    print(c, "\n\n", g)
    if not args.no_write:
        write_section("Compilations over mesh_model", c)
        write_section("Exact against thesis gradient", g)


if __name__ == "__main__":
    main()
