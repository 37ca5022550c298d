"""The command line, ``meshopt-jax`` (host).

Exit status: 0 when the mesh is made and its status is "ok"; 1 when the mesh is written
but the optimiser's status is not "ok" (the status goes to stderr: the file holds the
best valid mesh, not a converged one), or the mesh is degenerate (fewer than 10
triangles or an inverted one: nothing is written); 2 for bad input: every
failure the user can cause (a missing or unreadable file, an unknown model, a NaN
velocity, a curve outside the model, a flag out of range, an output folder that does not
exist, a size that gives too few or too many triangles) raises `MeshoptError` or a
file-system error and ends in one line on stderr, never a traceback; 130 on Ctrl-C (no
traceback). Any other exception is a bug and surfaces as one.

Nothing heavy is imported at module level: ``--help``, ``examples`` and argument errors
answer without JAX. The arguments live in ``_cli_args`` (the flags' mapping onto
`Options` in `options_from_args`), the size checks and the problem in ``_cli_problem``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

from ._cli_args import EXAMPLES, build_parser, check_output_file, check_outputs, options_from_args
from ._errors import MeshoptError

__all__ = ["main", "build_parser", "options_from_args"]


def _write_report(report, path: str | None) -> None:
    if path:
        Path(path).write_text(json.dumps(dict(report), indent=1, default=float))


def _degenerate(mesh) -> str | None:
    """Why a mesh is not a usable result (too few triangles, an inverted one), or None."""
    import numpy as np

    if mesh.n_triangles < 10:
        return f"degenerate mesh: {mesh.n_triangles} triangles"
    p = mesh.points[np.asarray(mesh.triangles)]
    area2 = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1])
    bad = int(np.sum(~(area2 > 0)))
    return f"degenerate mesh: {bad} inverted or flat triangles" if bad else None


def _display(args, options):
    from ._progress import Display

    return Display(verbosity=0 if args.quiet else 2 if args.verbose else 1, options=options)


def _cmd_run(args) -> int:
    options = options_from_args(args)  # every flag checked before the model is loaded
    check_outputs(args)  # every output path and format, before the run
    _configure_jax()
    import meshopt_jax

    from ._cli_problem import announce, check_size, expected_counts, load_problem

    problem = load_problem(args)
    counts = expected_counts(problem, options)  # once: a fine grid over the domain (0.4 s on model2)
    check_size(problem, options, counts)
    with _display(args, options) as display:
        display.line(announce(problem, options, counts))
        t0 = time.perf_counter()
        # Looked up on the package so the public mesh_model runs, wherever it lives.
        result = meshopt_jax.mesh_model(problem.model, problem.curves, size=problem.size, options=options,
                                        progress=display)
        display.close()
        if _Interrupted.seen:  # raised where Python drops it (a gc callback): still nothing written
            raise KeyboardInterrupt
        degenerate = _degenerate(result.mesh)
        if degenerate:  # never handed out, whatever the optimiser's status
            print(f"meshopt-jax: {degenerate}: nothing written", file=sys.stderr)
            return 1
        written = _write_outputs(args, problem, result)
        display.line(f"{'finished':<22} {time.perf_counter() - t0:.1f} s; wrote {', '.join(written)}")
    if result.status != "ok":
        print(f"meshopt-jax: status {result.status}: {args.output} holds the best valid mesh, not a converged one",
              file=sys.stderr)
        return 1
    return 0


def _write_outputs(args, problem, result) -> list[str]:
    """The mesh, the report (stdout and --report; with --specfem the quads' quality too)
    and the pictures; the paths written."""
    from ._cli_outputs import write_pictures, write_solver_files
    from ._quality import quality_report

    written = write_solver_files(args, problem, result)
    report = quality_report(result.mesh, problem.model, problem.curves, size=problem.size)
    if args.specfem:  # the quads SPECFEM2D gets, beside the triangles' shape
        from ._specfem import quad_report, triangles_to_quads

        report["specfem_quads"] = quad_report(*triangles_to_quads(result.mesh))
    print(report)
    _write_report(report, args.report)
    written += [args.report] if args.report else []
    return written + write_pictures(args, problem, result)


def _cmd_quality(args) -> int:
    if not (args.model or args.velocity):
        raise MeshoptError("quality needs --model NAME (a built-in model) or --velocity FILE --curves FILE")
    if args.report:
        check_output_file(args.report, "--report", (".json",))
    _configure_jax()
    from ._cli_problem import load_problem
    from ._io import read_mesh
    from ._quality import quality_report

    problem = load_problem(args)
    mesh, _, _ = read_mesh(args.mesh)
    report = quality_report(mesh, problem.model, problem.curves, size=problem.size)
    print(report)
    _write_report(report, args.report)
    return 0


def _cmd_examples(args) -> int:
    for name, (scaleref, interfaces, description) in EXAMPLES.items():
        print(f"{name:15s} scaleref {scaleref:g} m, {interfaces} interfaces: {description}")
    return 0


def _cmd_figures(args) -> int:
    _configure_jax()
    from ._cli_figures import thesis_figures

    for path in thesis_figures(args.outdir, progress=lambda msg: print(f"figures: {msg}", file=sys.stderr)):
        print(path)
    return 0


_COMMANDS = {"run": _cmd_run, "quality": _cmd_quality, "examples": _cmd_examples, "figures": _cmd_figures}


def _configure_jax() -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    # The command line is an application: keep compiled solves between runs (most of a
    # small run is compilation; `_solve_store` keeps the exported loops beside them), and
    # the small jits too: the 21 under 0.5 s compiled afresh took 0.48 s of a warm main job.
    # MESHOPT_JAX_CACHE="" switches it off.
    cache = os.environ.get("MESHOPT_JAX_CACHE", str(Path.home() / ".cache" / "meshopt_jax" / "jax"))
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


class _Interrupted:
    """SIGINT: remember it (an interrupt inside a JAX callback may surface wrapped in
    another exception) and raise KeyboardInterrupt as Python's own handler does."""

    seen = False
    active = False  # while main runs a command

    def __call__(self, signum, frame):
        _Interrupted.seen = True
        raise KeyboardInterrupt


def _unraisable_hook(previous):
    """``sys.unraisablehook`` while a command runs. A Ctrl-C that lands in a gc callback
    (JAX's ``_xla_gc_callback``) is an exception Python prints with its traceback and
    drops, and the run went on to its end (seen in CI). It is not printed; SIGINT is sent
    again from a timer thread, because a signal sent from here is handled at once, inside
    this hook, and dropped again; the handler then runs outside the callback."""

    def hook(unraisable):
        if _Interrupted.seen and issubclass(unraisable.exc_type, KeyboardInterrupt):
            threading.Timer(0.01, _interrupt_again).start()
            return
        previous(unraisable)

    return hook


def _interrupt_again() -> None:
    if _Interrupted.active:
        os.kill(os.getpid(), signal.SIGINT)


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so that the exit flush is silent."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _run(argv) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = _COMMANDS[args.command](args)
        sys.stdout.flush()  # a broken pipe shows here, not at exit
        return code
    except (MeshoptError, OSError) as err:  # bad input or the user's files; anything else is a bug
        if isinstance(err, BrokenPipeError):
            raise
        print(f"meshopt-jax: error: {err}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    """Run the command line; returns the exit status (see the module notes)."""
    _Interrupted.seen = False
    previous = signal.signal(signal.SIGINT, _Interrupted()) if _main_thread() else None
    hook = sys.unraisablehook
    if previous is not None:
        sys.unraisablehook, _Interrupted.active = _unraisable_hook(hook), True
    try:
        return _run(argv)
    except BrokenPipeError:  # e.g. meshopt-jax quality ... | head
        _quiet_stdout()
        return 141  # 128 + SIGPIPE, as a shell reports it
    except BaseException:
        if _Interrupted.seen:
            print("meshopt-jax: interrupted", file=sys.stderr)
            return 130
        raise
    finally:
        if previous is not None:
            _Interrupted.active, sys.unraisablehook = False, hook
            signal.signal(signal.SIGINT, previous)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
