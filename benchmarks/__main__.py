"""Run every benchmark: ``python -m benchmarks [--quick] [--write | --no-write] [--sizes ...] [--only ...]``.

The full run writes benchmarks/RESULTS.md (and the PNGs) by default; ``--quick`` is a small
smoke run (CI) that leaves the tree alone unless ``--write`` is given.

Benchmarks (``--only`` names): energies (f1+f2 and f1+f2+f3 value and grad, JAX vs NumPy,
random vs Hilbert order, throughput.png), initial (initial mesh), crossings (host crossing
search vs crossings, f3 throughput), mesh_model (compilations; exact vs thesis gradient),
second_run (the command line run again on a warm cache),
solvers (optx LBFGS/BFGS, optax L-BFGS, SciPy L-BFGS-B, solvers.png), end_to_end
(mesh_model vs Gmsh on model2 with peak memory), curves (real curves: sharp zigzag, faulted,
pinch-out, against Gmsh).
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

from benchmarks import _common  # noqa: E402

ALL = ("energies", "initial", "crossings", "mesh_model", "second_run", "solvers", "end_to_end", "curves")


def main(argv=None) -> dict[str, str]:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes, a smoke run (about 2 minutes)")
    w = ap.add_mutually_exclusive_group()
    w.add_argument("--write", dest="write", action="store_true", default=None, help="rewrite RESULTS.md (default for a full run)")
    w.add_argument("--no-write", dest="write", action="store_false", help="print only")
    ap.add_argument("--sizes", type=float, nargs="+", default=None,
                    help="triangle counts for energies and end_to_end (default 1e4 1e5 1e6; quick: 3e3)")
    ap.add_argument("--e2e-sizes", type=float, nargs="+", default=None, help="end_to_end sizes if different from --sizes")
    ap.add_argument("--only", nargs="+", choices=ALL, default=list(ALL))
    args = ap.parse_args(argv)
    write = (not args.quick) if args.write is None else args.write
    # quick: 3e3, where every benchmark still runs its whole path (the smoke run 173 -> 122 s against 1e4)
    sizes = args.sizes or ([3e3] if args.quick else [1e4, 1e5, 1e6])
    e2e_sizes = args.e2e_sizes or sizes
    sections: dict[str, str] = {}
    timings = {}

    def step(name, fn):
        if name not in args.only:
            return
        t0 = time.perf_counter()
        print(f"== {name}", flush=True)
        out = fn()
        sections.update(out)
        timings[name] = time.perf_counter() - t0
        print(f"== {name} done in {timings[name]:.0f} s", flush=True)
        if write:  # section by section, so an interrupted run keeps what it finished
            for title, body in out.items():
                _common.write_section(title, body)

    def energies():
        from benchmarks import bench_energies

        b12, b123, _ = bench_energies.run(sizes, repeat=3 if args.quick else 7, plot=write)
        return {"Energies f1 + f2": b12, "Energies f1 + f2 + f3": b123}

    def initial():
        from benchmarks import bench_initial

        cold, warm = bench_initial.cold_compile(), bench_initial.warm_up(large=max(sizes) >= 1e5)
        return {bench_initial.TITLE: bench_initial.table(bench_initial.run(sizes), warm, cold)}

    def crossings():
        from benchmarks import bench_crossings

        return {"Crossing search and f3": bench_crossings.main(quick=args.quick, write=False)}

    def mesh_model():
        from benchmarks import bench_mesh_model

        c, g, _ = bench_mesh_model.run(quick=args.quick)
        return {"Compilations over mesh_model": c, "Exact against thesis gradient": g}

    def second_run():
        from benchmarks import bench_second_run

        if args.quick:  # five main jobs (about 40 s): the slow suite's budget; tests/test_solvers checks the behaviour
            return {}
        body, _ = bench_second_run.run()
        return {bench_second_run.TITLE: body}

    def solvers():
        from benchmarks import bench_solvers

        models = ("model1",) if args.quick else ("model1", "model2", "zigzag_smooth")
        body, _ = bench_solvers.run(models, None, max_steps=400, bfgs=True, plot=write,
                                    overhead_sizes=(3e3,) if args.quick else (1e5, 1e6))
        return {"Solvers": body}

    def end_to_end():
        from benchmarks import bench_end_to_end

        body, _ = bench_end_to_end.run(e2e_sizes, repeats=1 if args.quick else 3)
        return {bench_end_to_end.TITLE: body}

    def curves():
        from benchmarks import bench_curves

        models = ("closing_layer",) if args.quick else bench_curves.MODELS
        return {bench_curves.TITLE: bench_curves.table(bench_curves.run(models))}

    for name, fn in (("energies", energies), ("initial", initial), ("crossings", crossings),
                     ("mesh_model", mesh_model), ("second_run", second_run), ("solvers", solvers), ("end_to_end", end_to_end),
                     ("curves", curves)):
        step(name, fn)
    if write:
        cmd = "python -m benchmarks " + " ".join(argv if argv is not None else sys.argv[1:])
        _common.write_header(
            f"Last run: `{cmd.strip()}` ({', '.join(f'{k} {v:.0f} s' for k, v in timings.items())}); "
            "sections not in `--only` are from earlier runs (each section names its own date)."
        )
    for title, body in sections.items():
        print(f"\n## {title}\n\n{body}")
    return sections


if __name__ == "__main__":
    main()
