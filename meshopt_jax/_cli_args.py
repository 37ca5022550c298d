"""The command line's arguments (host, standard library only: no JAX, no NumPy).

The parser, the mapping of the tuning flags onto `Options` (`options_from_args`, the one
place flags meet options) and the checks of every output path, all before any heavy
import: ``meshopt-jax --help``, ``examples`` and argument errors answer at once.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from ._errors import MeshoptError
from ._options import Options

__all__ = [
    "EPILOG", "EXAMPLES", "MESH_FORMATS", "IMAGE_TYPES", "build_parser", "options_from_args", "check_outputs", "check_output_file", "positive",
    "version",
]

EPILOG = """\
examples:
  meshopt-jax run -o mesh.msh --plot mesh.png            # built-in model2, the thesis's weights
  meshopt-jax run model1 --gradient thesis -o m1.msh     # the thesis's partial gradient of f3
  meshopt-jax run --velocity vp.npy --spacing 10 10 --curves curves.json \\
      --frequency 5 --per-wavelength 10 -o mesh.msh --report report.json
  meshopt-jax quality mesh.msh --model model2
  meshopt-jax examples
  meshopt-jax figures docs/figures                        # thesis figures 5-2 ... 5-15

velocity file: vp[iz, ix] in m/s (rows are depth, top row first; columns are x);
  --transpose reads an array stored as vp[ix, iz].
curves file (JSON): a list of objects, one per curve, in metres (x right, z = depth down):
  [{"name": "domain", "closed": true,  "points": [[0, 500], [4000, 500], [4000, 2000], [0, 2000]]},
   {"name": "horizon", "closed": false, "points": [[0, 900], [2000, 950], [4000, 900]]}]
The first closed curve bounds the domain; open ones are interfaces or faults.
{"curves": [...], "sides": {"top": "free_surface", "left": "absorbing_left", ...}} names
  the domain's sides (keys top, bottom, left, right: the way each faces) in the files.

exit status: 0 done; 1 mesh written but the optimiser's status is not ok, or the mesh is
degenerate and not written (on stderr); 2 bad input (one line on stderr); 130 interrupted (Ctrl-C).
"""

#: the built-in models as ``meshopt-jax examples`` lists them, without loading them (which
#: would import JAX): name -> (scaleref, interfaces, description); tests/test_cli.py checks
#: it against ``examples.load``
EXAMPLES = {
    "model1": (32.0, 0, "figure 5-1: smooth topography, water above, velocity increasing with depth below"),
    "model2": (28.0, 3, "figure 5-10: model 1's domain with three close interfaces and velocity jumps across them"),
    "zigzag": (32.0, 0, "figure 5-14: model 1 with a topography of sharp corners (40 m period) smaller than the elements"),
    "zigzag_smooth": (32.0, 0, "figure 5-15: the zigzag topography smoothed (Gaussian, 40 m of arc length)"),
    "faulted": (28.0, 4, "rough sea floor over folded layers cut by a normal fault, a pinch-out; "
                "horizons from curves_from_velocity"),
}

#: the mesh formats of ``--format`` and the extension that picks each (``_io.mesh_format``'s)
MESH_FORMATS = {"gmsh22": ".msh", "gmsh41": ".msh", "vtu": ".vtu", "xdmf": ".xdmf"}
#: picture types matplotlib writes
IMAGE_TYPES = (".png", ".pdf", ".svg", ".svgz", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp", ".pgf")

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
    "--absorbing-width": ("absorbing_width", "absorbing_width", float),
    "--across": ("across", "across", float),
    "--curve-tolerance": ("curve_tolerance", "tolerance", float),
    "--follow": ("follow", "follow", str),
}


def version() -> str:
    from importlib.metadata import PackageNotFoundError, version as dist_version

    try:
        return dist_version("meshopt_jax")
    except PackageNotFoundError:  # a source tree that is not installed
        return "unknown"


def options_from_args(args: argparse.Namespace) -> Options:
    """The pipeline's `Options` from the ``run`` flags: the one place flags meet options.

    A value the options refuse raises `MeshoptError` naming the flag, not the option.
    """
    # Solves padded to shape buckets: the command line keeps compiled solves between runs
    # (`_cli._configure_jax`), which then serve nearby sizes too (`SolveOptions.bucket`).
    options = Options().replace(bucket=True)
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


def positive(value: float | None, flag: str, unit: str) -> None:
    """MeshoptError naming ``flag`` unless ``value`` is None or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise MeshoptError(f"{flag} must be a finite number > 0 ({unit}), got {value:g}")


def _writable_folder(folder: Path, flag: str, path) -> None:
    shown = str(folder) if str(folder) else "."
    if not folder.is_dir():
        raise MeshoptError(f"{flag} {path}: the folder {shown} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise MeshoptError(f"{flag} {path}: the folder {shown} is not writable")


def check_output_file(path: str, flag: str, types) -> None:
    """MeshoptError naming ``flag`` unless ``path`` can be written: a known type (``types``,
    None: any), an existing writable folder, not a folder itself, not a read-only file."""
    p = Path(path)
    if p.is_dir():
        raise MeshoptError(f"{flag} {path}: is a folder, not a file")
    if types is not None and p.suffix.lower() not in types:
        raise MeshoptError(f"{flag} {path}: unknown file type {p.suffix.lower()!r}; use {', '.join(types)}")
    _writable_folder(p.parent, flag, path)
    if p.exists() and not os.access(p, os.W_OK):
        raise MeshoptError(f"{flag} {path}: the file exists and is not writable")


def check_outputs(args: argparse.Namespace) -> None:
    """Every output path and format of ``run`` checked before any work: a known type, an
    existing writable folder, no folder in a file's place. MeshoptError names the flag."""
    fmt = getattr(args, "format", None)
    if fmt is None:
        check_output_file(args.output, "-o", sorted(set(MESH_FORMATS.values())))
    else:
        check_output_file(args.output, "-o", None)  # --format says what it is
    for flag, dest, types in (("--plot", "plot", IMAGE_TYPES), ("--plot-quality", "plot_quality", IMAGE_TYPES),
                              ("--report", "report", (".json",))):
        if getattr(args, dest, None):
            check_output_file(getattr(args, dest), flag, types)
    folder = getattr(args, "specfem", None)
    if folder:
        p = Path(folder)
        if p.exists() and not p.is_dir():
            raise MeshoptError(f"--specfem {folder}: exists and is not a folder")
        _writable_folder(p if p.exists() else p.parent, "--specfem", folder)


def _add_problem_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--velocity", metavar="FILE",
                   help="vp[iz, ix] grid in m/s: .npy, .npz (vp, spacing, origin) or SEG-Y")
    p.add_argument("--spacing", type=float, nargs=2, metavar=("DX", "DZ"), help="grid spacing in metres")
    p.add_argument("--transpose", action="store_true", help="the array is stored as vp[ix, iz]")
    p.add_argument("--water-velocity", type=float, default=None, metavar="VP",
                   help="fill vp == 0 (water markers) with this (m/s)")
    p.add_argument("--curves", metavar="FILE", help="curves JSON file (see below)")
    p.add_argument("--interfaces-from-velocity", nargs="*", type=float, metavar="VP",
                   help="add interfaces contoured from the velocity grid: at these levels (m/s), "
                   "or with no level where vp jumps (see --jump)")
    p.add_argument("--jump", type=float, metavar="R",
                   help="relative velocity jump between grid nodes that counts as an interface (default 0.05)")
    p.add_argument("--scaleref", type=float, metavar="S",
                   help="scl = S * vp / 1500 (thesis eq. 5-1), metres; a built-in model has its own")
    p.add_argument("--frequency", type=float, metavar="F", help="peak frequency (Hz) for the wavelength rule")
    p.add_argument("--per-wavelength", type=float, metavar="N", help="element edges per wavelength")
    p.add_argument("--hmin", type=float, metavar="M", help="smallest target size scl (inscribed diameter, metres)")
    p.add_argument("--hmax", type=float, metavar="M", help="largest target size scl (inscribed diameter, metres)")
    p.add_argument("--grade", type=float, metavar="G",
                   help="limit the size gradient |grad scl| <= G (metres per metre, e.g. 0.3)")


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
                     help=f"at most N stage-2 rounds (crossings, solve, flips) (default {d.stage2.max_rounds}); "
                          "stage 2 is skipped on the default start, which has vertices on every curve")
    run.add_argument("--across", type=float, metavar="N",
                     help=f"elements across a gap where two curves come close, e.g. a pinch-out (default {d.curves.across:g}; 0: off)")
    run.add_argument("--follow", choices=("refine", "smooth", "off"),
                     help=f"curve features below the element size: refine the size until the edges follow them, "
                     f"smooth the curves first (the thesis), or neither (default {d.curves.follow})")
    run.add_argument("--curve-tolerance", type=float, metavar="T",
                     help=f"the edges must follow every curve within T scl: with --follow refine the size is lowered until they "
                     f"can, and run again where a mesh still misses one; the status is 'curves off' where a curve is "
                     f"farther (default {d.curves.tolerance:g})")
    run.add_argument("--allow-large", action="store_true",
                     help=f"allow more than {d.initial.max_triangles:,.0f} expected triangles")


def _add_output_args(run: argparse.ArgumentParser) -> None:
    run.add_argument("-o", "--output", default="mesh.msh", help="mesh file: .msh (Gmsh 2.2), .vtu, .xdmf")
    run.add_argument("--format", choices=sorted(MESH_FORMATS), help="mesh format, instead of the extension's")
    run.add_argument("--absorbing-width", type=float, metavar="M",
                     help="keep an absorbing layer M metres wide beside and below the domain, "
                     "written as the layer absorbing_layer; the boundary groups then bound it (default 0: none)")
    run.add_argument("--z-up", action="store_true", help="write y = -depth (for y-up tools) instead of y = depth")
    run.add_argument("--specfem", metavar="DIR", help="also write a SPECFEM2D external mesh into DIR")
    run.add_argument("--plot", metavar="PNG", help="picture of the mesh over the velocity model")
    run.add_argument("--plot-quality", metavar="PNG", help="histograms of q and di / scl")
    run.add_argument("--report", metavar="JSON", help="quality report as JSON")
    talk = run.add_mutually_exclusive_group()
    talk.add_argument("-q", "--quiet", action="store_true", help="no progress (errors and the report only)")
    talk.add_argument("-v", "--verbose", action="store_true", help="a line per solve and per progress event")


def build_parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    ap = argparse.ArgumentParser(
        prog="meshopt-jax",
        description="Triangular meshes for seismic modelling whose sizes follow the velocity "
        "and whose edges follow the curves, by optimisation (JAX).",
        epilog=EPILOG, formatter_class=raw,
    )
    ap.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="mesh a model", epilog=EPILOG, formatter_class=raw)
    run.add_argument("model", nargs="?", help="built-in model (default model2); see 'meshopt-jax examples'")
    _add_problem_args(run)
    _add_option_args(run)
    _add_output_args(run)
    q = sub.add_parser("quality", help="quality report of a mesh file", epilog=EPILOG, formatter_class=raw)
    q.add_argument("mesh")
    q.add_argument("--model", help="built-in model the mesh was made for (or give --velocity)")
    _add_problem_args(q)
    q.add_argument("--report", metavar="JSON")
    sub.add_parser("examples", help="list the built-in models")
    fg = sub.add_parser("figures", help="regenerate the thesis's figures for the built-in models (PNGs)")
    fg.add_argument("outdir", nargs="?", default="figures")
    return ap
