"""Benchmark: one VJP of ``relax`` (issue 19) against the forward solve, time and memory.

model2 at a scaleref giving about ``--target`` triangles. A setup process runs
``mesh_model`` (time, and its peak memory: the process's high-water mark VmHWM right
after it) and ``relax_topology`` with the block-Jacobi preconditioner and, with
``--compare``, without it (time, and per active-set round its L-BFGS steps, Newton steps
and CG iterations), and pickles them. Then fresh processes, one per (run, preconditioner),
each load them and run ``relax`` once to compile and once to time: "forward" the solve
alone (Newton from the topology's minimiser), "vjp" the gradient with respect to the
velocity grid of a scalar mesh-quality functional, the mean (1 - q)^2 over the trimmed
mesh's triangles, by ``jax.vjp`` and its pullback (the implicit function theorem: one CG
solve on Hessian-vector products); the vjp process also counts the CG iterations of one
adjoint-like solve H x = b (b a fixed random vector, relative residual 1e-10). Peak
memory is each process's VmHWM. ``run()`` returns the markdown section; the command prints
it and, without ``--no-write``, writes the "Differentiable relax" section of RESULTS.md.

    python -m benchmarks.bench_relax [--target 1e5] [--compare] [--no-write]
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


def _scaleref(ex, target: float) -> float:
    return ex.scaleref * (1700.0 / target) ** 0.5  # model2 has ~1.7e3 triangles at its own scaleref


def setup(target: float, path: str, modes: tuple[bool, ...]) -> dict:
    _jax()
    import meshopt_jax as mj
    from meshopt_jax._relax import relax_topology

    ex = mj.examples.load("model2")
    s = _scaleref(ex, target)
    t0 = time.perf_counter()
    result = mj.mesh_model(ex.model, ex.curves, scaleref=s)
    out = {"scaleref": s, "triangles": result.mesh.n_triangles, "untrimmed": result.untrimmed.n_triangles,
           "mesh_model_s": time.perf_counter() - t0, "mesh_model_mb": maxrss_mb(), "topology": {}}
    topos = {}
    for pc in modes:
        t0 = time.perf_counter()
        topo = relax_topology(result, ex.model, ex.curves, scaleref=s, precondition=pc)
        topos[pc] = topo
        out["topology"][str(pc)] = {"s": time.perf_counter() - t0, "rounds": [list(r) for r in topo.steps],
                                    "pinned": int(topo.slide_pin.sum()), "sliding": len(topo.slide_pin),
                                    "variables": 2 * len(topo.free) + len(topo.slide_index)}
    Path(path).write_bytes(pickle.dumps((s, result, topos)))
    return out


def _cg_iterations(result, topo, ex, s, precondition: bool) -> int:
    """CG iterations of H x = b at the topology's minimiser (b fixed random, rtol 1e-10)."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    import meshopt_jax as mj
    from meshopt_jax._relax import _arrays, _preconditioned, _inverse, _problem, _static
    from meshopt_jax._relax_jax import conjugate_gradient, relax_energy

    st = dataclasses.replace(_static(topo, ex.model, mj.Options(), 1e-9, 0), precondition=precondition)
    t = _arrays(topo)

    @jax.jit
    def count(vp, cps, b):
        y, args = _problem(t, vp, cps, jnp.asarray(s), jnp.asarray(topo.weights), st)
        grad = jax.grad(relax_energy)
        hvp = lambda v: jax.jvp(lambda u: grad(u, args), (y,), (v,))[1]
        return conjugate_gradient(hvp, b, st.cg_rtol, st.cg_steps, _inverse(_preconditioned(y, args, t, st)))[1]

    rng = np.random.default_rng(0)
    b = (jnp.asarray(rng.normal(size=(len(topo.free), 2))), jnp.asarray(rng.normal(size=len(topo.slide_index))))
    return int(count(ex.model.vp, tuple(jnp.asarray(c.points) for c in ex.curves), b))


def measure(mode: str, path: str, precondition: bool) -> dict:
    jax = _jax()
    import jax.numpy as jnp

    import meshopt_jax as mj
    from meshopt_jax._geometry import corners, radius_ratio
    from meshopt_jax._relax import relax

    s, result, topos = pickle.loads(Path(path).read_bytes())
    topo = topos[precondition]
    ex = mj.examples.load("model2")
    tri = jnp.asarray(result.triangles)
    f = lambda m: relax(result, m, ex.curves, scaleref=s, topology=topo)  # topo carries its precondition choice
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
    out = {"mode": mode, "first_s": first, "wall_s": time.perf_counter() - t0, "pull_s": pull_s, "maxrss_mb": maxrss_mb()}
    if mode == "vjp":
        out["cg"] = _cg_iterations(result, topo, ex, s, precondition)
    return out


def _rounds(r: list) -> str:
    return " ".join(f"({a}, {b}, {c})" for a, b, c in r)


def section(info: dict, runs: dict) -> str:
    """The markdown section: one row per preconditioner setting; ratios to mesh_model."""
    for r in (info, *runs.values()):
        if "error" in r:
            return f"failed: {r['error'][-800:]}"
    mm, mm_mb = info["mesh_model_s"], info["mesh_model_mb"]
    rows = [
        "| preconditioner | relax_topology (s) | its rounds (L-BFGS, Newton, CG) | forward: first / timed (s) "
        "| vjp: first / timed (s) | pullback (s) | adjoint CG iterations | vjp peak memory (MB) "
        "| vjp / mesh_model: time, memory |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for pc in (True, False):
        if (str(pc), "vjp") not in runs:
            continue
        top, fwd, vjp = info["topology"][str(pc)], runs[(str(pc), "forward")], runs[(str(pc), "vjp")]
        rows.append(
            f"| {'block Jacobi' if pc else 'none'} | {top['s']:.0f} | {_rounds(top['rounds'])} "
            f"| {fwd['first_s']:.1f} / {fwd['wall_s']:.2f} | {vjp['first_s']:.1f} / {vjp['wall_s']:.2f} "
            f"| {vjp['pull_s']:.2f} | {vjp['cg']} | {vjp['maxrss_mb']:.0f} "
            f"| {vjp['wall_s'] / mm:.2f}x, {vjp['maxrss_mb'] / mm_mb:.2f}x |"
        )
    top = info["topology"][next(iter(info["topology"]))]
    return (
        f"`python -m benchmarks.bench_relax --target {info['target']:g}{' --compare' if len(info['topology']) > 1 else ''}`;"
        f" {machine()}.\n\n"
        f"model2 at scaleref {info['scaleref']:.2f} m: {info['triangles']} triangles after trimming "
        f"({info['untrimmed']} in the solve), {top['variables']} variables, {top['pinned']} of {top['sliding']} "
        f"sliding vertices pinned on a curve point; mesh_model {mm:.1f} s, peak memory {mm_mb:.0f} MB. "
        "One VJP of the mean (1 - q)^2 with respect to the velocity grid (solve + pullback), each run in its own "
        "process; the timed call is the second (the first compiles).\n\n" + "\n".join(rows) + "\n"
    )


def run(target: float = 1e5, compare: bool = False) -> str:
    """Run the benchmark at about ``target`` triangles; return the markdown section."""
    modes = (True, False) if compare else (True,)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "relax.pkl")
        info = run_worker(MODULE, ["--worker", "setup", "--target", str(target), "--path", path,
                                   *(["--compare"] if compare else [])])
        info["target"] = target
        runs = {}
        if "error" not in info:
            for pc in modes:
                for mode in ("forward", "vjp"):
                    runs[(str(pc), mode)] = run_worker(MODULE, ["--worker", mode, "--path", path,
                                                                *([] if pc else ["--plain"])])
    return section(info, runs)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", type=float, default=1e5)
    ap.add_argument("--compare", action="store_true", help="also without the preconditioner")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--worker", choices=("setup", "forward", "vjp"))
    ap.add_argument("--plain", action="store_true", help="(worker) without the preconditioner")
    ap.add_argument("--path")
    args = ap.parse_args(argv)
    if args.worker:
        import json

        if args.worker == "setup":
            out = setup(args.target, args.path, (True, False) if args.compare else (True,))
        else:
            out = measure(args.worker, args.path, not args.plain)
        print(json.dumps(out))
        return
    text = run(args.target, args.compare)
    print(text)
    if not args.no_write:
        write_section(TITLE, text)


if __name__ == "__main__":
    main()
