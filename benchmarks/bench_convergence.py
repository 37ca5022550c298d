"""Benchmark: how the inner solves stop (issue 18), per model and seed.

For each run of ``mesh_model`` (seeds of ``InitialMeshOptions.seed``): the solves that
stopped on convergence (``SolveRecord.converged``: stopped by "energy" or "tolerances",
not "budget", and successful) out of all; the run's optimiser steps (one energy evaluation each) against the
old budget of 200 steps per solve; and the trimmed mesh's q min, q mean, f1, smallest
di/scl and largest curve distance (``quality_report`` against the velocity size field).
``--solves`` also prints each solve's stage, round, steps, how it stopped, and f3 at its
start and end (the stage-2 round-1 blow-up: f3 at round 1's start against round 0's end).

    python -m benchmarks.bench_convergence [--models model2 zigzag_smooth model1] [--seeds 0 1 2 3]
        [--solves] [--set round_max_steps=100 ...]

Measured (issue 18; 2 shared cores; the 12 runs of model2, zigzag_smooth, model1 seeds 0-3;
means over the runs; quality is deterministic):

| Stage2Options | converged / solves | steps | round-1 f3 jump | q min | q mean | f1 | di/scl | fit |
|---|---:|---:|---:|---:|---:|---:|---:|---:|
| defaults (slide="off") | 35 / 69 | 10674 | 3e3-2e5 | 0.725 | 0.9796 | 0.0690 | 0.677 | 0.040 |
| slide="domain" | 42 / 96 | 14506 | 0.99-1.43 | 0.750 | 0.9796 | 0.0725 | 0.631 | 0.038 |
| "domain", precondition | 44 / 85 | 12155 | 0.99-1.47 | 0.745 | 0.9796 | 0.0719 | 0.636 | 0.038 |
| "domain", round_max_steps=100 | 34 / 91 | 10508 | 0.99-1.37 | 0.751 | 0.9798 | 0.0721 | 0.619 | 0.038 |
| "domain", max_rounds=2 | 33 / 70 | 10754 | 0.99-1.43 | 0.750 | 0.9795 | 0.0721 | 0.634 | 0.038 |
| "domain", round_ftol=0.01 | 75 / 89 | 8873 | 0.98-1.37 | 0.746 | 0.9797 | 0.0715 | 0.647 | 0.038 |
| "domain", round_ftol=0.01, max_rounds=2 | 53 / 72 | 8579 | 0.98-1.37 | 0.747 | 0.9798 | 0.0717 | 0.627 | 0.038 |
| "domain", corners sliding, round_ftol=0.01 | 62 / 85 | 9661 | 1.24-64 | 0.746 | 0.9798 | 0.0714 | 0.649 | 0.038 |
| banded start, stage 2 skipped (skip_seeded), polish_ftol=1e-3 | 46 / 46 | 3705 | - | 0.761 | 0.9833 | 0.0652 | 0.656 | 0.039 |
| the same, stage 1 at ftol=1e-3 | 46 / 46 | 3342 | - | 0.761 | 0.9833 | 0.0650 | 0.655 | 0.039 |
| the same, the energy test over evaluations | 46 / 46 | 2681 | - | 0.759 | 0.9833 | 0.0648 | 0.656 | 0.039 |
| the same, the initial mesh's bars in float64 (compiled steps) | 46 / 46 | 2786 | - | 0.760 | 0.9832 | 0.0654 | 0.658 | 0.039 |
| today's defaults: the same, the compact L-BFGS (`_compact_lbfgs`: optimistix's steps up to rounding) | 46 / 46 | 2761 | - | 0.760 | 0.9832 | 0.0654 | 0.658 | 0.039 |

The last five rows are later sessions' (all rows above them on the dithered start): every
solve now stops on its test, at 0.26 of the first row's steps (176-196 a run on model2,
121-275 on zigzag_smooth, 239-323 on model1; a start or a step that differs in its last
digits ends elsewhere, by up to 0.005 in each mean); before the compact L-BFGS 176-181,
121-306 and 239-310; before the float64 bars 172-205, 100-253 and
226-348; with the test counted in accepted steps:
183-209, 255-400, 250-377; stage 1 at 1e-4 too: 221-243, 268-397, 337-408).

slide="curves" took model2's q mean to 0.964 on seeds 1 and 3. On bench_curves (one run each)
"domain" took zigzag's q min 0.74 -> 0.70 (q mean 0.9675 -> 0.9658) and zigzag_smooth's
smallest di/scl 0.66 -> 0.63; round_ftol=0.01 with slide="off" took zigzag's q min to 0.64.
The "domain" di/scl loss sits at the held domain corners (model1 seed 2: 0.754 -> 0.512 at
the top-left corner). Hence the defaults stay. The rest of the budget is the snap and
polish solves (zigzag_smooth, model1: snap round 0 and 1 at their 200 steps).
"""

from __future__ import annotations

import argparse
import ast

import numpy as np

MODELS = ("model2", "zigzag_smooth", "model1")
SEEDS = (0, 1, 2, 3)
OLD_BUDGET = 200  # steps per solve before issue 18


def solves(res) -> list[dict]:
    """Each solve of a ``MeshResult``: stage, round, steps, stopped_by, converged, f3 at start and end."""
    out = []
    for r in res.records:
        v = r.values[np.isfinite(r.values[:, 0])]
        out.append({"stage": r.stage, "round": r.round, "steps": r.steps, "stopped_by": r.stopped_by, "converged": r.converged,
                    "f3_start": float(v[0, 3]) if len(v) else np.nan, "f3_end": float(v[-1, 3]) if len(v) else np.nan,
                    "q_min": r.q_min, "reverted": r.reverted})
    return out


def round1_jump(res) -> float:
    """Stage 2's f3 at round 1's start over f3 at round 0's end (NaN without a round 1)."""
    s = [x for x in solves(res) if x["stage"] == "stage2"]
    if len(s) < 2:
        return np.nan
    return s[1]["f3_start"] / s[0]["f3_end"]


def run_one(name: str, seed: int, options=None, verbose: bool = False) -> dict:
    import meshopt_jax as mj

    ex = mj.examples.load(name)
    field = mj.size_field(ex.model, scaleref=ex.scaleref)
    opts = (options or mj.Options()).replace(seed=seed)
    res = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=opts)
    rep = mj.quality_report(res.mesh, ex.model, ex.curves, size=field)
    s = solves(res)
    if verbose:
        for x in s:
            print(f"  {name} seed {seed} {x['stage']:6s} r{x['round']} steps {x['steps']:3d} {x['stopped_by']:10s} "
                  f"f3 {x['f3_start']:.3e} -> {x['f3_end']:.3e} q_min {x['q_min']:.3f}{' reverted' if x['reverted'] else ''}",
                  flush=True)
    conv = sum(x["converged"] for x in s)
    return {"model": name, "seed": seed, "converged": conv, "solves": len(s),
            "steps": sum(x["steps"] for x in s), "budget": OLD_BUDGET * len(s), "jump": round1_jump(res),
            "q_min": rep["q"]["min"], "q_mean": rep["q"]["mean"], "f1": rep["f1"], "di_min": rep["di_over_scl"]["min"],
            "fit": max(c["max"] for c in rep["curves"].values()), "status": res.status}


def run(models=MODELS, seeds=SEEDS, options=None, verbose: bool = False) -> str:
    """The markdown table over ``models`` x ``seeds`` (and a total row)."""
    rows = []
    for name in models:
        for seed in seeds:
            r = run_one(name, seed, options, verbose)
            rows.append(r)
            print(r, flush=True)
    return table(rows)


def table(rows) -> str:
    head = ("| model | seed | converged / solves | steps / old budget | round-1 f3 jump | q min | q mean | f1 "
            "| smallest di/scl | curves max / scl | status |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n")
    body = "".join(
        f"| {r['model']} | {r['seed']} | {r['converged']} / {r['solves']} | {r['steps']} / {r['budget']} "
        f"({r['steps'] / r['budget']:.2f}) | {r['jump']:.3g} | {r['q_min']:.3f} | {r['q_mean']:.4f} | {r['f1']:.4f} "
        f"| {r['di_min']:.3f} | {r['fit']:.3f} | {r['status']} |\n"
        for r in rows
    )
    conv, n = sum(r["converged"] for r in rows), sum(r["solves"] for r in rows)
    steps, budget = sum(r["steps"] for r in rows), sum(r["budget"] for r in rows)
    total = f"| all | | {conv} / {n} ({conv / n:.2f}) | {steps} / {budget} ({steps / budget:.2f}) | | | | | | | |\n"
    return head + body + total


def _value(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def main(argv=None) -> str:
    import meshopt_jax as mj

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=list(MODELS))
    ap.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    ap.add_argument("--solves", action="store_true", help="print each solve")
    ap.add_argument("--set", nargs="*", default=[], help="options as name=value (Options.replace)")
    args = ap.parse_args(argv)
    changes = dict(kv.split("=", 1) for kv in args.set)
    options = mj.Options().replace(**{k: _value(v) for k, v in changes.items()})
    body = run(args.models, args.seeds, options, args.solves)
    print(body)
    return body


if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    main()
