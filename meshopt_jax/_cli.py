"""The command line, ``meshopt-jax`` (host).

Every failure the user can cause (a missing file, an unknown model, a NaN velocity, a
curve outside the model) ends in one line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "read_curves", "write_curves"]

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
"""


class UserError(Exception):
    """A problem with the user's input, reported as one line."""


def read_curves(path) -> list:
    """Curves from a JSON file: a list of {"points": [[x, z], ...], "closed": bool, "name": str}."""
    from ._curves import Curve

    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"curves file not found: {path}") from None
    except json.JSONDecodeError as err:
        raise UserError(f"curves file {path} is not valid JSON: {err}") from None
    if isinstance(data, dict) and "curves" in data:
        data = data["curves"]
    if not isinstance(data, list) or not data:
        raise UserError(f"curves file {path} must hold a non-empty list of curve objects")
    curves = []
    for k, item in enumerate(data):
        if not isinstance(item, dict) or "points" not in item:
            raise UserError(f"curve {k} in {path} needs a 'points' list of [x, z] pairs")
        curves.append(
            Curve(np.asarray(item["points"], dtype=float), closed=bool(item.get("closed", False)), name=item.get("name", f"curve_{k}"))
        )
    return curves


def write_curves(path, curves) -> None:
    """Write curves in the format :func:`read_curves` reads."""
    items = [{"name": c.name, "closed": bool(c.closed), "points": np.asarray(c.points).tolist()} for c in curves]
    Path(path).write_text(json.dumps(items, indent=1))


def _load_problem(args):
    """(model, curves, scaleref-or-None, size-or-None, name) from the arguments."""
    from . import _examples as examples, _sizing as sizing

    if args.velocity:
        if args.model:
            raise UserError("give either a built-in MODEL or --velocity, not both")
        if not args.curves:
            raise UserError("--velocity needs --curves FILE (the domain curve at least)")
        path = Path(args.velocity)
        if not path.exists():
            raise UserError(f"velocity file not found: {path}")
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
            raise UserError("--frequency and --per-wavelength go together")
        size = sizing.size_field(model, frequency=args.frequency, per_wavelength=args.per_wavelength)
        return model, curves, None, size, name
    if scaleref is None:
        raise UserError("give --scaleref S or --frequency F --per-wavelength N for a velocity file")
    if not scaleref > 0:
        raise UserError(f"--scaleref must be > 0 metres, got {scaleref}")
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


def _cmd_run(args) -> int:
    if args.max_steps is not None and args.max_steps < 1:
        raise UserError(f"--max-steps must be >= 1, got {args.max_steps}")
    from . import _io as io, _quality as quality
    from ._optimize import mesh_model
    from ._sizing import size_field

    model, curves, scaleref, size, name = _load_problem(args)
    if size is None:
        size = size_field(model, scaleref=scaleref)
    log = _progress_logger()
    log.info("meshing %s: %d curves, solver %s, gradient %s", name, len(curves), args.solver, args.gradient)
    t0 = time.perf_counter()
    result = mesh_model(
        model,
        curves,
        size=size,
        weights=tuple(args.weights),
        solver=args.solver,
        gradient=args.gradient,
        snap=not args.no_snap,
        seed=args.seed,
        max_steps=args.max_steps,
        allow_large=args.allow_large,
        progress=log,
    )
    log.info("finished in %.1f s: %d triangles, status %s", time.perf_counter() - t0, result.mesh.n_triangles, result.status)
    out = Path(args.output)
    io.write_mesh(out, result.mesh, layer=result.layer, curve_edges=result.curve_edges)
    log.info("wrote %s", out)
    report = quality.quality_report(result.mesh, model, curves, size=size)
    print(report)
    if args.report:
        Path(args.report).write_text(json.dumps(dict(report), indent=1, default=float))
        log.info("wrote %s", args.report)
    if args.plot:
        from . import _plotting as plotting

        fig = plotting.plot_mesh(result.mesh, model, curves, color_by="layer", layer=result.layer).figure
        fig.savefig(args.plot, dpi=150, bbox_inches="tight")
        log.info("wrote %s", args.plot)
    return 0


def _cmd_quality(args) -> int:
    from . import _io as io, _quality as quality

    path = Path(args.mesh)
    if not path.exists():
        raise UserError(f"mesh file not found: {path}")
    model, curves, scaleref, size, _ = _load_problem(args)
    mesh, _, _ = io.read_mesh(path)
    report = quality.quality_report(mesh, model, curves, size=size, scaleref=scaleref)
    print(report)
    if args.report:
        Path(args.report).write_text(json.dumps(dict(report), indent=1, default=float))
    return 0


def _cmd_examples(args) -> int:
    from . import _examples as examples

    for n in examples.names():
        ex = examples.load(n)
        print(f"{n:15s} scaleref {ex.scaleref:g} m, {len(ex.interfaces)} interfaces: {ex.description}")
    return 0


def _cmd_figures(args) -> int:
    from ._figures import thesis_figures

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
    run.add_argument("--weights", type=float, nargs=3, default=(1.0, 15.0, 1.0), metavar=("W1", "W2", "W3"))
    run.add_argument("--solver", choices=("lbfgs", "bfgs"), default="lbfgs")
    run.add_argument("--gradient", choices=("exact", "thesis"), default="exact")
    run.add_argument("--no-snap", action="store_true", help="keep the thesis's result (no vertices moved onto curves)")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument(
        "--max-steps",
        type=int,
        default=None,
        metavar="N",
        help="step limit of each inner solve (default 200, or 400 with --no-snap); more is slower, rarely better",
    )
    run.add_argument("--allow-large", action="store_true", help="allow more than 2 million triangles")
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


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    # The command line is an application: keep compiled solves between runs (most of a
    # small run is compilation). MESHOPT_JAX_CACHE="" switches it off.
    cache = os.environ.get("MESHOPT_JAX_CACHE", str(Path.home() / ".cache" / "meshopt_jax" / "jax"))
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    try:
        return args.func(args)
    except (UserError, ValueError, FileNotFoundError, OSError) as err:
        print(f"meshopt-jax: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
