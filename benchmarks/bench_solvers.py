"""Solvers on the same jitted energy: ours (optx.LBFGS's method, `_compact_lbfgs`), optx.LBFGS, optx.BFGS,
optax L-BFGS (zoom line search), SciPy L-BFGS-B.

The problem is stage-1-like: f1 + 15 f2 on the initial mesh of each built-in model, in the
optimiser's variables (metres / median scl, each free vertex's coordinates divided by its
own scl / median: the optimiser's diagonal preconditioner), the box-boundary vertices
fixed, scl sampled once at the initial centroids (constant per triangle). Every solver
calls the same jitted energy (a debug callback records each evaluation), from the same
start, with at most ``max_steps`` steps. :func:`step_overhead` measures what each L-BFGS
costs per step outside the energy, at large sizes.

Run: python -m benchmarks.bench_solvers [--models model1 model2 zigzag_smooth] [--no-write]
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
from meshopt_jax import _geometry as geometry, examples  # noqa: E402
from meshopt_jax._compact_lbfgs import CompactLBFGS  # noqa: E402
from meshopt_jax._energies import rms  # noqa: E402
from meshopt_jax._initial import initial_mesh  # noqa: E402
from meshopt_jax._options import InitialMeshOptions  # noqa: E402
from meshopt_jax._sizing import size_field  # noqa: E402
from meshopt_jax._options import SolveOptions  # noqa: E402

RTOL, ATOL = SolveOptions().rtol, SolveOptions().atol  # the optimiser's defaults
_REC: list[tuple[float, float, float]] = []


def _record(total, f1, f2):
    _REC.append((float(total), float(f1), float(f2)))


def problem(model: str, scaleref: float | None):
    """(y0, energy, minq, mesh): the stage-1-like problem in the optimiser's variables (host + traced).

    As ``optimize._Run`` poses it: coordinates in metres / median scl, each free vertex's
    coordinates divided by its own scl / median (the diagonal preconditioner), box-boundary
    vertices fixed.
    """
    ex = examples.load(model)
    s = scaleref or ex.scaleref
    field = size_field(ex.model, scaleref=s)
    mesh = initial_mesh(ex.model, ex.curves, size=field, options=InitialMeshOptions(on_curves=False))
    scale = float(np.median(field.sample(mesh.points)))
    c = mesh.points[mesh.triangles].mean(axis=1)
    x0 = jnp.asarray(mesh.points / scale)
    vscale = jnp.asarray(field.sample(mesh.points) / scale)[:, None]
    y0 = x0 / vscale
    fixed = jnp.asarray(mesh.fixed if mesh.fixed is not None else mesh.boundary_vertices())
    tri = jnp.asarray(mesh.triangles)
    scl = jnp.asarray(field.sample(c) / scale)

    def parts(y):
        pts = jnp.where(fixed[:, None], x0, y * vscale)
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


GAPS = (1e-2, 1e-3, 1e-4, 1e-5)  # energy levels E (1 + gap) above the common energy E


def _solve_all(model, scaleref, max_steps, bfgs):
    """Every solver on one model's problem: a list of result dicts (host driver)."""
    y0, energy, minq, mesh = problem(model, scaleref)
    n_var = int(y0.size)
    solvers = [
        ("CompactLBFGS (default)", lambda: run_optx(CompactLBFGS(rtol=RTOL, atol=ATOL, history_length=10), energy, y0, max_steps)),
        ("optx.LBFGS", lambda: run_optx(optx.LBFGS(rtol=RTOL, atol=ATOL, history_length=10), energy, y0, max_steps)),
    ]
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
        results.append({
            "model": model, "triangles": mesh.n_triangles, "variables": n_var,
            "name": name, "steps": steps_of(out), "evaluations": len(vals), "wall": wall, "compile": max(first - wall, 0.0),
            "values": vals, "f1": float(vals[-1, 1]), "f2": float(vals[-1, 2]),
            "best": float(np.min(vals[:, 0])), "minq": float(minq(y_of(out))),
        })
        print(model, name, results[-1]["steps"], results[-1]["evaluations"], f"{wall:.2f} s", results[-1]["best"], flush=True)
    # evaluations to reach each level above the energy that every solver reached
    common = max(r["best"] for r in results)
    for r in results:
        tot = r["values"][:, 0]
        r["common"] = common
        r["to_level"] = [int(np.flatnonzero(tot <= common * (1 + g))[0]) + 1 for g in GAPS]
    return results


def step_overhead(n_var: int, steps: int = 60) -> dict[str, float]:
    """ms per step that each L-BFGS spends outside the energy, at ``n_var`` variables (history 10).

    The energy is a separable quartic (its own cost measured apart and subtracted); optimistix
    runs compiled, SciPy on the host with one device round trip per evaluation.
    """
    rng = np.random.default_rng(0)
    # (vertices, 2), the optimiser's own shape: a history of (m, n, 2) buffers is what the
    # solvers carry (optimistix's copied on every step there; flat it did not)
    w = jnp.asarray(rng.uniform(0.5, 1.5, (n_var // 2, 2)))
    y0 = jnp.asarray(rng.normal(size=(n_var // 2, 2)))

    def energy(y, args=None):
        return jnp.sum(w * (y - 1.0) ** 4)

    vg = jax.jit(jax.value_and_grad(energy))
    jax.block_until_ready(vg(y0))
    t0 = time.perf_counter()
    for _ in range(10):
        jax.block_until_ready(vg(y0))
    per_eval = (time.perf_counter() - t0) / 10
    per_step = {}
    for name, solver in (("ours", CompactLBFGS(rtol=0.0, atol=0.0, history_length=10)),
                         ("optx", optx.LBFGS(rtol=0.0, atol=0.0, history_length=10))):

        @eqx.filter_jit
        def go(y0, solver=solver):
            sol = optx.minimise(energy, solver, y0, None, max_steps=steps, throw=False)
            return sol.value, sol.stats["num_steps"]

        jax.block_until_ready(go(y0))
        t0 = time.perf_counter()
        _, k = jax.block_until_ready(go(y0))
        per_step[name] = 1e3 * ((time.perf_counter() - t0) / int(k) - per_eval)
    count = [0]

    def fun(v):
        count[0] += 1
        f, g = vg(jnp.asarray(v.reshape(y0.shape)))
        return float(f), np.asarray(g).ravel()

    t0 = time.perf_counter()
    scipy.optimize.minimize(fun, np.asarray(y0).ravel(), jac=True, method="L-BFGS-B",
                            options={"maxiter": steps, "maxcor": 10, "ftol": 0.0, "gtol": 0.0})
    scipy_ms = 1e3 * ((time.perf_counter() - t0) / count[0] - per_eval)
    return {"variables": n_var, "energy_ms": 1e3 * per_eval, "ours_ms": per_step["ours"], "optx_ms": per_step["optx"],
            "scipy_ms": scipy_ms}


def run(models=("model1", "model2", "zigzag_smooth"), scaleref: float | None = None, max_steps: int = 400,
        bfgs: bool = True, plot: bool = True, overhead_sizes=(1e5, 1e6)):
    results = [r for model in models for r in _solve_all(model, scaleref, max_steps, bfgs)]
    levels = " | ".join(f"to E (1 + {g:g})" for g in GAPS)
    rows = [
        f"| model | solver | steps | evaluations | {levels} | wall (s) | compile (s) | final f1 + 15 f2 | f1 | f2 | min q |",
        "|---|---|---:|---:|" + "---:|" * len(GAPS) + "---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        rows.append(
            f"| {r['model']} | {r['name']} | {r['steps']} | {r['evaluations']} | "
            + " | ".join(str(k) for k in r["to_level"])
            + f" | {r['wall']:.2f} | {r['compile']:.2f} | {r['values'][-1, 0]:.6f} | {r['f1']:.5f} | {r['f2']:.5f} | {r['minq']:.4f} |"
        )
    # the target: the default against SciPy at every level of every model
    wins, total, worst = 0, 0, 0.0
    for model in models:
        d = next(r for r in results if r["model"] == model and "default" in r["name"])
        sp = next(r for r in results if r["model"] == model and "SciPy" in r["name"])
        for a, b in zip(d["to_level"], sp["to_level"]):
            total += 1
            wins += a <= b
            worst = max(worst, a / b - 1.0)
    problems = ", ".join(
        f"{m} ({next(r for r in results if r['model'] == m)['triangles']} triangles, "
        f"{next(r for r in results if r['model'] == m)['variables']} variables)" for m in models
    )
    body = (
        f"`python -m benchmarks.bench_solvers`; {machine()}.\n\n"
        f"Stage-1-like problem: f1 + 15 f2 on the initial mesh of {problems} at the built-in scaleref, "
        "in the optimiser's variables (metres / median scl, each free vertex divided by its own scl / median, "
        "the diagonal preconditioner of `optimize`), box boundary fixed, scl constant per triangle. Every "
        f"solver calls the same jitted energy from the same start, at most {max_steps} steps; optimistix with "
        f"rtol={RTOL:g}, atol={ATOL:g} (the optimiser's defaults), the optax loop stops on the same Cauchy test on "
        f"y and f, SciPy with ftol={RTOL:g}, gtol=1e-10, maxcor=10. Evaluations are counted by a callback in the "
        "energy (SciPy: one value-and-grad per evaluation; optimistix/optax: one per traced call). 'to E (1 + g)': "
        "evaluations until the energy first reaches that level, E being the highest final energy among the "
        "solvers on that model (so every solver reaches every level). Wall time of a second solve (compiled); "
        "compile = first minus second.\n\n"
        + "\n".join(rows)
        + f"\n\nThe default needs no more evaluations than SciPy's L-BFGS-B at {wins} of {total} (model, level) "
        f"pairs; where it needs more, at most {100 * worst:.0f} % more."
    )
    if overhead_sizes:
        ov = [step_overhead(int(n)) for n in overhead_sizes]
        body += (
            "\n\nCost of a solver step outside the energy (its bookkeeping; a separable quartic energy whose "
            "own value-and-grad time is subtracted), history 10:\n\n"
            "| variables | energy value and grad (ms) | CompactLBFGS (ms per step) | optx.LBFGS (ms per step) | SciPy L-BFGS-B (ms per evaluation) |\n"
            "|---:|---:|---:|---:|---:|\n"
            + "\n".join(f"| {o['variables']:,} | {o['energy_ms']:.1f} | {o['ours_ms']:.1f} | {o['optx_ms']:.1f} | {o['scipy_ms']:.1f} |"
                         for o in ov)
        )
    body += "\n\nTarget: the default solver needs no more function evaluations than SciPy's L-BFGS-B to reach the same energy."
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(models), figsize=(4.2 * len(models), 3.8), squeeze=False)
        for ax, model in zip(axes[0], models):
            rs = [r for r in results if r["model"] == model]
            lowest = min(r["best"] for r in rs)
            for r in rs:
                v = r["values"][:, 0]
                ok = np.isfinite(v)
                gap = (np.minimum.accumulate(v[ok]) - lowest) / lowest
                keep = gap > 0  # the log axis drops the solver that reached the lowest energy once it has
                ax.plot((np.flatnonzero(ok) + 1)[keep], gap[keep], label=r["name"])
            for g in GAPS:
                ax.axhline((1 + g) * rs[0]["common"] / lowest - 1, color="0.6", lw=0.6, ls=":")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("function evaluations")
            ax.set_title(f"{model}, {rs[0]['triangles']} triangles", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
        axes[0][0].set_ylabel("(best f1 + 15 f2 so far - lowest) / lowest")
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(HERE / "solvers.png", dpi=110)
        plt.close(fig)
        body += (
            "\n\nThe plot: the best energy so far, as its relative distance to the lowest energy any solver "
            "reached, against evaluations; the dotted lines are the table's four levels.\n\n"
            "![energy against evaluations](solvers.png)"
        )
    return body, results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--models", nargs="+", default=["model1", "model2", "zigzag_smooth"])
    ap.add_argument("--scaleref", type=float, default=None)
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    body, _ = run(tuple(args.models), args.scaleref, args.max_steps, plot=not args.no_write)
    print(body)
    if not args.no_write:
        write_section("Solvers", body)


if __name__ == "__main__":
    main()
