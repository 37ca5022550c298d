"""Benchmark: one VJP of ``relax`` (issue 19) against its forward solve, time and memory.

model2 at a scaleref giving about ``--target`` triangles: ``mesh_model`` and
``relax_topology`` run once in a setup process that pickles them; then two fresh
processes each load them and run ``relax`` once to compile and once to time: "forward"
the solve alone (Newton from the topology's minimiser), "vjp" the gradient with respect
to the velocity grid of a scalar mesh-quality functional, the mean (1 - q)^2 over the
trimmed mesh's triangles, by ``jax.vjp`` and its pullback (the implicit function
theorem: one CG solve on Hessian-vector products). Peak memory is each process's high-water mark (VmHWM). Writes the
"Differentiable relax" section of benchmarks/RESULTS.md.

    python -m benchmarks.bench_relax [--target 1e5] [--no-write]
"""

from __future__ import annotations

import argparse
import pickle
import tempfile
import time
from pathlib import Path

from benchmarks._common import machine, maxrss_mb, run_worker, write_section

MODULE = "benchmarks.bench_relax"
TITLE = "Differentiable relax"


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def setup(target: float, path: str) -> dict:
    _jax()
    import meshopt_jax as mj
    from meshopt_jax._relax import relax_topology

    ex = mj.examples.load("model2")
    s = ex.scaleref * (1700.0 / target) ** 0.5  # model2 has ~1.7e3 triangles at its own scaleref
    t0 = time.perf_counter()
    result = mj.mesh_model(ex.model, ex.curves, scaleref=s)
    t1 = time.perf_counter()
    topo = relax_topology(result, ex.model, ex.curves, scaleref=s)
    t2 = time.perf_counter()
    Path(path).write_bytes(pickle.dumps((s, result, topo)))
    return {"scaleref": s, "triangles": result.mesh.n_triangles, "untrimmed": result.untrimmed.n_triangles,
            "variables": 2 * len(topo.free) + len(topo.slide_index), "mesh_model_s": t1 - t0, "topology_s": t2 - t1,
            "rounds": [list(r) for r in topo.steps], "pinned": int(topo.slide_pin.sum()), "sliding": len(topo.slide_pin)}


def measure(mode: str, path: str) -> dict:
    jax = _jax()
    import jax.numpy as jnp
    import numpy as np

    import meshopt_jax as mj
    from meshopt_jax._relax import relax

    s, result, topo = pickle.loads(Path(path).read_bytes())
    ex = mj.examples.load("model2")
    from meshopt_jax._geometry import corners, radius_ratio

    tri = jnp.asarray(result.triangles)
    f = lambda m: relax(result, m, ex.curves, scaleref=s, topology=topo)
    quality = lambda m: jnp.mean(jnp.square(1.0 - radius_ratio(corners(f(m), tri))))

    def once():
        if mode == "forward":
            return jax.block_until_ready(f(ex.model)), 0.0
        _, pull = jax.vjp(quality, ex.model)
        t = time.perf_counter()
        g = jax.block_until_ready(pull(jnp.ones(())))
        return g, time.perf_counter() - t

    t0 = time.perf_counter()
    once()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, pull_s = once()
    return {"mode": mode, "first_s": first, "wall_s": time.perf_counter() - t0, "pull_s": pull_s, "maxrss_mb": maxrss_mb()}


def section(info: dict, fwd: dict, vjp: dict) -> str:
    for r in (info, fwd, vjp):
        if "error" in r:
            return f"failed: {r['error'][-800:]}"
    rows = [
        "| run | first call (s, with compilation) | timed call (s) | pullback (s) | peak memory (MB) |",
        "|---|---:|---:|---:|---:|",
        f"| forward solve | {fwd['first_s']:.1f} | {fwd['wall_s']:.1f} | - | {fwd['maxrss_mb']:.0f} |",
        f"| vjp (solve + pullback) | {vjp['first_s']:.1f} | {vjp['wall_s']:.1f} | {vjp['pull_s']:.1f} | {vjp['maxrss_mb']:.0f} |",
    ]
    return (
        f"`python -m benchmarks.bench_relax --target {info['target']:g}`; {machine()}.\n\n"
        f"model2 at scaleref {info['scaleref']:.2f} m: {info['triangles']} triangles after trimming "
        f"({info['untrimmed']} in the solve), {info['variables']} variables; mesh_model {info['mesh_model_s']:.0f} s, "
        f"relax_topology {info['topology_s']:.0f} s (rounds of (L-BFGS steps, Newton steps, CG iterations): "
        f"{info['rounds']}; {info['pinned']} of {info['sliding']} sliding vertices pinned on a curve point). One VJP with respect to the velocity model (a scalar "
        "functional: mean (1 - q)^2), each run in its own process.\n\n" + "\n".join(rows) + "\n\n"
        f"One VJP (solve + pullback) costs {vjp['wall_s'] / fwd['wall_s']:.2f}x the forward solve in time "
        f"(the pullback alone {vjp['pull_s'] / fwd['wall_s']:.2f}x) and {vjp['maxrss_mb'] / fwd['maxrss_mb']:.2f}x "
        f"its peak memory; against mesh_model, the VJP's timed call is {vjp['wall_s'] / info['mesh_model_s']:.2f}x, "
        f"relax_topology {info['topology_s'] / info['mesh_model_s']:.2f}x."
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", type=float, default=1e5)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--worker", choices=("setup", "forward", "vjp"))
    ap.add_argument("--path")
    args = ap.parse_args(argv)
    if args.worker:
        import json

        out = setup(args.target, args.path) if args.worker == "setup" else measure(args.worker, args.path)
        print(json.dumps(out))
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "relax.pkl")
        info = run_worker(MODULE, ["--worker", "setup", "--target", str(args.target), "--path", path])
        info["target"] = args.target
        fwd = run_worker(MODULE, ["--worker", "forward", "--path", path]) if "error" not in info else info
        vjp = run_worker(MODULE, ["--worker", "vjp", "--path", path]) if "error" not in info else info
    text = section(info, fwd, vjp)
    print(text)
    if not args.no_write:
        write_section(TITLE, text)


if __name__ == "__main__":
    main()
