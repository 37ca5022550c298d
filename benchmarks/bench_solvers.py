"""Solvers on the same jitted energy: optx.LBFGS, optx.BFGS, optax L-BFGS (zoom line search), SciPy L-BFGS-B.

The problem is stage-1-like: f1 + 15 f2 on the initial mesh of a built-in model, in the
optimiser's scaled coordinates (metres / median scl), the box-boundary vertices fixed,
scl sampled once at the initial centroids (constant per triangle). Every solver calls the
same jitted energy (a debug callback records each evaluation), from the same start, with
at most ``max_steps`` steps.

Run: python -m benchmarks.bench_solvers [--model model1] [--no-write]
Writes the "Solvers" section of benchmarks/RESULTS.md and benchmarks/solvers.png.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
import optimistix as optx  # noqa: E402
import scipy.optimize  # noqa: E402

from benchmarks._common import HERE, machine, write_section  # noqa: E402
from meshopt_jax import examples, geometry  # noqa: E402
from meshopt_jax.energies import rms  # noqa: E402
from meshopt_jax.initial import initial_mesh  # noqa: E402
from meshopt_jax.sizing import size_field  # noqa: E402

RTOL, ATOL = 1e-8, 1e-5  # the optimiser's defaults (solvers.SolverOptions)
_REC: list[tuple[float, float, float]] = []


def _record(total, f1, f2):
    _REC.append((float(total), float(f1), float(f2)))


def problem(model: str, scaleref: float | None):
    ex = examples.load(model)
    s = scaleref or ex.scaleref
    field = size_field(ex.model, scaleref=s)
    mesh = initial_mesh(ex.model, ex.curves, size=field)
    scale = float(np.median(field.sample(mesh.points)))
    c = mesh.points[mesh.triangles].mean(axis=1)
    y0 = jnp.asarray(mesh.points / scale)
    fixed = jnp.asarray(mesh.fixed if mesh.fixed is not None else mesh.boundary_vertices())
    tri = jnp.asarray(mesh.triangles)
    scl = jnp.asarray(field.sample(c) / scale)

    def parts(y):
        pts = jnp.where(fixed[:, None], y0, y)
        di, q = geometry.inscribed_diameter_and_ratio(pts, tri)
        f1, f2 = rms(di / scl - 1.0), rms(1.0 - q)
        total = jnp.where(jnp.all(q > 0), f1 + 15.0 * f2, jnp.inf)
        return total, f1, f2, q

    def energy(y, args=None):
        total, f1, f2, _ = parts(y)
        jax.debug.callback(_record, total, f1, f2)
        return total

    minq = jax.jit(lambda y: jnp.min(parts(y)[3]))
    return y0, energy, minq, mesh


def run_optx(solver, energy, y0, max_steps):
    @eqx.filter_jit
    def go(y0):
        sol = optx.minimise(energy, solver, y0, None, max_steps=max_steps, throw=False)
        return sol.value, sol.stats["num_steps"]

    return go, lambda out: int(out[1]), lambda out: out[0]


def run_optax(energy, y0, max_steps):
    opt = optax.lbfgs()  # memory 10, zoom line search (strong Wolfe)
    value_and_grad = optax.value_and_grad_from_state(energy)

    @jax.jit
    def go(y0):
        def step(carry):
            y, y_prev, state, k, f_prev, f = carry
            value, grad = value_and_grad(y, state=state)
            updates, state = opt.update(grad, state, y, value=value, grad=grad, value_fn=energy)
            y_new = optax.apply_updates(y, updates)
            return y_new, y, state, k + 1, value, optax.tree.get(state, "value")

        def cond(carry):
            y, y_prev, state, k, f_prev, f = carry
            # optimistix's Cauchy test: both the change of y and of f within atol + rtol |.|
            y_ok = jnp.all(jnp.abs(y - y_prev) <= ATOL + RTOL * jnp.abs(y))
            f_ok = jnp.abs(f - f_prev) <= ATOL + RTOL * jnp.abs(f)
            return (k < max_steps) & ((k < 2) | ~(y_ok & f_ok))

        init = (y0, y0, opt.init(y0), 0, jnp.inf, jnp.inf)
        y, _, _, k, _, _ = jax.lax.while_loop(cond, step, init)
        return y, k

    return go, lambda out: int(out[1]), lambda out: out[0]


def run_scipy(energy, y0, max_steps):
    shape = y0.shape
    vg = jax.jit(jax.value_and_grad(energy))
    vg(y0)  # compile outside the timed solve

    def fun(v):
        f, g = vg(jnp.asarray(v.reshape(shape)))
        return float(f), np.asarray(g, dtype=np.float64).ravel()

    def go(y0):
        res = scipy.optimize.minimize(
            fun, np.asarray(y0, np.float64).ravel(), jac=True, method="L-BFGS-B",
            options={"maxiter": max_steps, "maxcor": 10, "ftol": RTOL, "gtol": 1e-10},
        )
        return res

    return go, lambda res: int(res.nit), lambda res: jnp.asarray(res.x.reshape(shape))


def run(model: str = "model1", scaleref: float | None = None, max_steps: int = 400, bfgs: bool = True, plot: bool = True):
    y0, energy, minq, mesh = problem(model, scaleref)
    n_var = int(y0.size)
    solvers = [("optx.LBFGS (default)", lambda: run_optx(optx.LBFGS(rtol=RTOL, atol=ATOL, history_length=10), energy, y0, max_steps))]
    if bfgs and n_var <= 16_000:
        solvers.append(("optx.BFGS", lambda: run_optx(optx.BFGS(rtol=RTOL, atol=ATOL), energy, y0, max_steps)))
    solvers += [
        ("optax.lbfgs (zoom, strong Wolfe)", lambda: run_optax(energy, y0, max_steps)),
        ("SciPy L-BFGS-B", lambda: run_scipy(energy, y0, max_steps)),
    ]
    results = []
    for name, make in solvers:
        go, steps_of, y_of = make()
        _REC.clear()
        t0 = time.perf_counter()
        jax.block_until_ready(go(y0)) if "SciPy" not in name else go(y0)
        first = time.perf_counter() - t0
        _REC.clear()
        t0 = time.perf_counter()
        out = go(y0)
        if "SciPy" not in name:
            out = jax.block_until_ready(out)
        wall = time.perf_counter() - t0
        vals = np.array(_REC)
        y = y_of(out)
        results.append({
            "name": name, "steps": steps_of(out), "evaluations": len(vals), "wall": wall, "compile": max(first - wall, 0.0),
            "values": vals, "f1": float(vals[-1, 1]) if len(vals) else np.nan, "f2": float(vals[-1, 2]) if len(vals) else np.nan,
            "best": float(np.min(vals[:, 0])) if len(vals) else np.nan, "minq": float(minq(y)),
        })
        print(name, results[-1]["steps"], results[-1]["evaluations"], f"{wall:.2f} s", results[-1]["best"], flush=True)
    # evaluations to reach the energy that every solver reached
    target = max(r["best"] for r in results)
    for r in results:
        tot = r["values"][:, 0]
        hit = np.flatnonzero(tot <= target * (1 + 1e-9))
        r["to_target"] = int(hit[0]) + 1 if len(hit) else None
    rows = [
        "| solver | steps | evaluations | evaluations to common energy | wall (s) | compile (s) | final f1 + 15 f2 | f1 | f2 | min q |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        rows.append(
            f"| {r['name']} | {r['steps']} | {r['evaluations']} | {r['to_target']} | {r['wall']:.2f} | {r['compile']:.2f} "
            f"| {r['values'][-1, 0]:.6f} | {r['f1']:.5f} | {r['f2']:.5f} | {r['minq']:.4f} |"
        )
    body = (
        f"`python -m benchmarks.bench_solvers --model {model}`; {machine()}.\n\n"
        f"Stage-1-like problem: f1 + 15 f2 on the initial mesh of built-in {model} "
        f"(scaleref {scaleref or examples.load(model).scaleref:g} m, {mesh.n_triangles} triangles, {n_var} variables), "
        "scaled coordinates, box boundary fixed, scl constant per triangle. Every solver calls the same jitted "
        f"energy from the same start, at most {max_steps} steps; optimistix with rtol={RTOL:g}, atol={ATOL:g} "
        "(the optimiser's defaults), the optax loop stops on the same Cauchy test on y and f, SciPy with "
        f"ftol={RTOL:g}, gtol=1e-10, maxcor=10. Evaluations are counted by a callback in the energy (SciPy: "
        "one value-and-grad per evaluation; optimistix/optax: one per traced call). 'Evaluations to common "
        f"energy': the first evaluation at or below {target:.6f}, the highest final energy among the solvers "
        "(so every solver reached it). Wall time of a second solve (compiled); compile = first minus second.\n\n"
        + "\n".join(rows)
        + "\n\nTarget: the default solver needs no more function evaluations than SciPy's L-BFGS-B to reach the same energy."
    )
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for r in results:
            v = r["values"][:, 0]
            ok = np.isfinite(v)
            ax.plot(np.flatnonzero(ok) + 1, np.minimum.accumulate(v[ok]), label=r["name"])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("function evaluations")
        ax.set_ylabel("best f1 + 15 f2 so far")
        ax.set_title(f"{model}, {mesh.n_triangles} triangles")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(HERE / "solvers.png", dpi=110)
        plt.close(fig)
        body += "\n\n![energy against evaluations](solvers.png)"
    return body, results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default="model1")
    ap.add_argument("--scaleref", type=float, default=None)
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    body, _ = run(args.model, args.scaleref, args.max_steps, plot=not args.no_write)
    print(body)
    if not args.no_write:
        write_section("Solvers", body)


if __name__ == "__main__":
    main()
