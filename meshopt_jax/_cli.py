"""The command line, ``meshopt-jax`` (host).

Exit status: 0 when the mesh is made and its status is "ok"; 1 when the mesh is written
but the optimiser's status is not "ok" (the status goes to stderr: the file holds the
best valid mesh, not a converged one); 2 for bad input: every failure the user can cause
(a missing file, an unknown model, a NaN velocity, a curve outside the model, a flag out
of range) raises `MeshoptError` or a file-system error and ends in one line on stderr,
never a traceback. Any other exception is a bug and surfaces as one.

The flags that tune the pipeline map onto `Options` in one place, `options_from_args`;
their defaults are the options' defaults, held once in ``_options.py``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

from ._errors import MeshoptError
from ._options import Options

__all__ = ["main", "build_parser", "options_from_args"]

EPILOG = """\
examples:
  meshopt-jax run -o mesh.msh --plot mesh.png            # built-in model2, the thesis's weights
  meshopt-jax run model1 --gradient thesis -o m1.msh     # the thesis's partial gradient of f3
  meshopt-jax run --velocity vp.npy --spacing 10 10 --curves curves.json \\
      --frequency 5 --per-wavelength 10 -o mesh.msh --report report.json
  meshopt-jax quality mesh.msh --model model2
  meshopt-jax examples
  meshopt-jax figures docs/figures                        # thesis figures 5-2 ... 5-15

curves file (JSON): a list of objects, one per curve, in metres (x right, z = depth down):
  [{"name": "domain", "closed": true,  "points": [[0, 500], [4000, 500], [4000, 2000], [0, 2000]]},
   {"name": "horizon", "closed": false, "points": [[0, 900], [2000, 950], [4000, 900]]}]
The first closed curve bounds the domain; open ones are interfaces or faults.

exit status: 0 done; 1 mesh written but the optimiser's status is not ok (on stderr);
2 bad input (one line on stderr).
"""

# flag -> (argparse dest, the option's flat name for Options.replace, value from args).
# Only flags the user gave are passed, so the defaults are Options()'s.
_OPTION_FLAGS = {
    "--weights": ("weights", "weights", tuple),
    "--solver": ("solver", "solver", str),
    "--gradient": ("gradient", "gradient", str),
    "--no-snap": ("no_snap", "snap", lambda given: not given),
    "--seed": ("seed", "seed", int),
    "--max-steps": ("max_steps", "max_steps", int),
    "--max-rounds": ("max_rounds", "max_rounds", int),
    "--allow-large": ("allow_large", "allow_large", bool),
}


def options_from_args(args: argparse.Namespace) -> Options:
    """The pipeline's `Options` from the ``run`` flags: the one place flags meet options.

    A value the options refuse raises `MeshoptError` naming the flag, not the option.
    """
    options = Options()
    for flag, (dest, name, convert) in _OPTION_FLAGS.items():
        given = getattr(args, dest, None)
        if given is None or given is False:
            continue  # not given: the option's default
        try:
            options = options.replace(**{name: convert(given)})
        except MeshoptError as err:
            msg = str(err)
            raise MeshoptError(flag + msg[len(name) :] if msg.startswith(name) else f"{flag}: {msg}") from None
    return options


def _positive(value: float | None, flag: str, unit: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise MeshoptError(f"{flag} must be a finite number > 0 ({unit}), got {value:g}")


def _load_problem(args):
    """(model, curves, scaleref-or-None, size-or-None, name) from the arguments."""
    from . import _examples as examples, _sizing as sizing
    from ._io import read_curves

    _positive(args.water_velocity, "--water-velocity", "m/s")
    for v in args.spacing or ():
        _positive(v, "--spacing", "metres")
    if args.velocity:
        if args.model:
            raise MeshoptError("give either a built-in MODEL or --velocity, not both")
        if not args.curves:
            raise MeshoptError("--velocity needs --curves FILE (the domain curve at least)")
        path = Path(args.velocity)
        if not path.exists():
            raise MeshoptError(f"velocity file not found: {path}")
        model = sizing.VelocityModel.from_file(
            path, spacing=tuple(args.spacing) if args.spacing else None, water_velocity=args.water_velocity
        )
        curves = read_curves(args.curves)
        name, scaleref = path.stem, None
    else:
        ex = examples.load(args.model or "model2")
        model, curves, name, scaleref = ex.model, list(ex.curves), ex.name, ex.scaleref
        if args.curves:
            curves = read_curves(args.curves)
    if args.scaleref is not None:
        scaleref = args.scaleref
    if args.frequency is not None or args.per_wavelength is not None:
        if args.frequency is None or args.per_wavelength is None:
            raise MeshoptError("--frequency and --per-wavelength go together")
        _positive(args.frequency, "--frequency", "Hz")
        _positive(args.per_wavelength, "--per-wavelength", "elements")
        size = sizing.size_field(model, frequency=args.frequency, per_wavelength=args.per_wavelength)
        return model, curves, None, size, name
    if scaleref is None:
        raise MeshoptError("give --scaleref S or --frequency F --per-wavelength N for a velocity file")
    if not scaleref > 0:
        raise MeshoptError(f"--scaleref must be > 0 metres, got {scaleref}")
    return model, curves, scaleref, None, name


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever sys.stderr is at the time (so redirection after start-up works)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def _progress_logger() -> logging.Logger:
    logger = logging.getLogger("meshopt_jax.cli")
    if not logger.handlers:
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
        logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    return logger


def _write_report(report, path: str | None, log: logging.Logger | None = None) -> None:
    if path:
        Path(path).write_text(json.dumps(dict(report), indent=1, default=float))
        if log:
            log.info("wrote %s", path)


def _cmd_run(args) -> int:
    import meshopt_jax

    from ._io import mesh_format, write_mesh
    from ._quality import quality_report
    from ._sizing import size_field

    options = options_from_args(args)  # every flag checked before the model is loaded
    mesh_format(args.output)  # an unknown output type is refused before the run, not after
    model, curves, scaleref, size, name = _load_problem(args)
    if size is None:
        size = size_field(model, scaleref=scaleref)
    log = _progress_logger()
    log.info("meshing %s: %d curves, solver %s, gradient %s", name, len(curves), options.solve.solver, options.energy.gradient)
    t0 = time.perf_counter()
    # Looked up on the package so the public mesh_model runs, wherever it lives.
    result = meshopt_jax.mesh_model(model, curves, size=size, options=options, progress=log)
    log.info("finished in %.1f s: %d triangles, status %s", time.perf_counter() - t0, result.mesh.n_triangles, result.status)
    out = Path(args.output)
    write_mesh(out, result.mesh, layer=result.layer, curve_edges=result.curve_edges)
    log.info("wrote %s", out)
    report = quality_report(result.mesh, model, curves, size=size)
    print(report)
    _write_report(report, args.report, log)
    if args.plot:
        from ._plotting import plot_mesh

        fig = plot_mesh(result.mesh, model, curves, color_by="layer", layer=result.layer).figure
        fig.savefig(args.plot, dpi=150, bbox_inches="tight")
        log.info("wrote %s", args.plot)
    if result.status != "ok":
        print(f"meshopt-jax: status {result.status}: {out} holds the best valid mesh, not a converged one",
              file=sys.stderr)
        return 1
    return 0


def _cmd_quality(args) -> int:
    from ._io import read_mesh
    from ._quality import quality_report

    model, curves, scaleref, size, _ = _load_problem(args)
    mesh, _, _ = read_mesh(args.mesh)
    report = quality_report(mesh, model, curves, size=size, scaleref=scaleref)
    print(report)
    _write_report(report, args.report)
    return 0


def _cmd_examples(args) -> int:
    from . import _examples as examples

    for n in examples.names():
        ex = examples.load(n)
        print(f"{n:15s} scaleref {ex.scaleref:g} m, {len(ex.interfaces)} interfaces: {ex.description}")
    return 0


def _cmd_figures(args) -> int:
    from ._cli_figures import thesis_figures

    log = _progress_logger()
    for path in thesis_figures(args.outdir, progress=lambda msg: log.info("figures: %s", msg)):
        print(path)
    return 0


def _add_problem_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--velocity", metavar="FILE", help="vp grid: .npy, .npz (vp, spacing, origin) or SEG-Y")
    p.add_argument("--spacing", type=float, nargs=2, metavar=("DX", "DZ"), help="grid spacing in metres")
    p.add_argument("--water-velocity", type=float, default=None, help="fill vp == 0 (water markers) with this")
    p.add_argument("--curves", metavar="FILE", help="curves JSON file (see below)")
    p.add_argument("--scaleref", type=float, help="scl = scaleref * vp / 1500 (thesis eq. 5-1), metres")
    p.add_argument("--frequency", type=float, help="peak frequency (Hz) for the wavelength rule")
    p.add_argument("--per-wavelength", type=float, help="elements per wavelength for the wavelength rule")


def _add_option_args(run: argparse.ArgumentParser) -> None:
    """The flags of `options_from_args`; defaults None (not given), shown from Options()."""
    d = Options()
    run.add_argument("--weights", type=float, nargs=3, metavar=("W1", "W2", "W3"),
                     help=f"w1 (size), w2 (shape), w3 (fit) of eq. 5-18a (default {' '.join(map(str, d.energy.weights))})")
    run.add_argument("--solver", choices=("lbfgs", "bfgs"), help=f"inner minimiser (default {d.solve.solver})")
    run.add_argument("--gradient", choices=("exact", "thesis"),
                     help=f"gradient of f3: exact, or the thesis's partial one (default {d.energy.gradient})")
    run.add_argument("--no-snap", action="store_true", help="keep the thesis's result (no vertices moved onto curves)")
    run.add_argument("--seed", type=int, help=f"seed of the initial mesh (default {d.initial.seed})")
    run.add_argument("--max-steps", type=int, metavar="N",
                     help="step limit of each inner solve (default 200, or 400 with --no-snap); more is slower, rarely better")
    run.add_argument("--max-rounds", type=int, metavar="N",
                     help=f"at most N stage-2 rounds (crossings, solve, flips) (default {d.stage2.max_rounds})")
    run.add_argument("--allow-large", action="store_true",
                     help=f"allow more than {d.initial.max_triangles:.0e} expected triangles")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="meshopt-jax",
        description="Triangular meshes for seismic modelling whose sizes follow the velocity "
        "and whose edges follow the curves, by optimisation (JAX).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="mesh a model", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("model", nargs="?", help="built-in model (default model2); see 'meshopt-jax examples'")
    _add_problem_args(run)
    _add_option_args(run)
    run.add_argument("-o", "--output", default="mesh.msh", help="mesh file (.msh Gmsh 2.2, .vtu, .xdmf)")
    run.add_argument("--plot", metavar="PNG", help="picture of the mesh over the velocity model")
    run.add_argument("--report", metavar="JSON", help="quality report as JSON")
    run.set_defaults(func=_cmd_run)
    q = sub.add_parser("quality", help="quality report of a mesh file")
    q.add_argument("mesh")
    q.add_argument("--model", help="built-in model the mesh was made for (default model2)")
    _add_problem_args(q)
    q.add_argument("--report", metavar="JSON")
    q.set_defaults(func=_cmd_quality)
    ex = sub.add_parser("examples", help="list the built-in models")
    ex.set_defaults(func=_cmd_examples)
    fg = sub.add_parser("figures", help="regenerate the thesis's figures for the built-in models (PNGs)")
    fg.add_argument("outdir", nargs="?", default="figures")
    fg.set_defaults(func=_cmd_figures)
    return ap


def _configure_jax() -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    # The command line is an application: keep compiled solves between runs (most of a
    # small run is compilation). MESHOPT_JAX_CACHE="" switches it off.
    cache = os.environ.get("MESHOPT_JAX_CACHE", str(Path.home() / ".cache" / "meshopt_jax" / "jax"))
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def main(argv=None) -> int:
    """Run the command line; returns the exit status (see the module notes)."""
    args = build_parser().parse_args(argv)
    _configure_jax()
    try:
        return args.func(args)
    except (MeshoptError, OSError) as err:  # bad input or the user's files; anything else is a bug
        print(f"meshopt-jax: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
