"""The command line's ``figures`` command: the thesis's figures for our built-in models,
as PNGs (host driver, matplotlib). Part of the command line, not of the library.

``meshopt-jax figures OUTDIR`` writes
fig5-2 (initial mesh), fig5-6/5-7 (stage 1 without and with the box boundary fixed),
fig5-8/5-9 (stage 2, and trimmed), fig5-12/5-13 (model2 with w3 = 1.1 and 1),
fig5-14/5-15 (zigzag without and with smoothing). As in the thesis these are runs
without snapping; ``conforming.png`` adds our snapped result for comparison.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._options import Options

__all__ = ["thesis_figures"]

#: the thesis's stage 1 alone: f3's weight w3 = 0
_NO_FIT = (1.0, 15.0, 0.0)


def _save(ax_or_axes, path: Path, title: str | None = None) -> Path:
    ax = ax_or_axes[0] if isinstance(ax_or_axes, (list, tuple, np.ndarray)) else ax_or_axes
    fig = ax.figure
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _run(start, ex, size, *, fixed=None, **flat):
    """`optimize` from ``start`` with ``Options().replace(**flat)`` (flat option names)."""
    import meshopt_jax  # the public optimize, wherever the pipeline keeps it

    extra = {} if fixed is None else {"fixed": fixed}
    return meshopt_jax.optimize(start, ex.model, ex.curves, size=size, options=Options().replace(**flat), **extra)


def thesis_figures(outdir, progress=None) -> list[Path]:
    """Regenerate the figures into ``outdir``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    from . import _examples as examples, _plotting as plotting, _sizing as sizing
    from ._initial import initial_mesh
    from ._options import InitialMeshOptions

    thesis_start = InitialMeshOptions(on_curves=False)  # MESH2D without the curves, as in 5-1

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    written = []

    ex = examples.load("model1")
    size = sizing.size_field(ex.model, scaleref=ex.scaleref)
    start = initial_mesh(ex.model, ex.curves, size=size, options=thesis_start)
    written.append(_save(plotting.plot_mesh(start, ex.model, ex.curves), out / "fig5-2_initial.png", "initial mesh (5-2)"))
    say("fig5-2")
    free = _run(start, ex, size, weights=_NO_FIT, snap=False, fixed=np.zeros(start.n_points, bool))
    written.append(_save(plotting.plot_mesh(free.untrimmed, ex.model, ex.curves), out / "fig5-6_stage1_free.png",
                         "stage 1, boundary free (5-6)"))
    fixed = _run(start, ex, size, weights=_NO_FIT, snap=False)
    written.append(_save(plotting.plot_mesh(fixed.untrimmed, ex.model, ex.curves), out / "fig5-7_stage1_fixed.png",
                         "stage 1, boundary fixed (5-7)"))
    say("fig5-6/5-7")
    full = _run(start, ex, size, snap=False)
    written.append(_save(plotting.plot_mesh(full.untrimmed, ex.model, ex.curves), out / "fig5-8_stage2.png",
                         "stage 2: f1 + f2 + f3 (5-8)"))
    written.append(_save(plotting.plot_mesh(full.mesh, ex.model, ex.curves), out / "fig5-9_trimmed.png",
                         "trimmed to the domain (5-9)"))
    snapped = _run(start, ex, size, snap=True)
    written.append(_save(plotting.plot_comparison({"thesis (snap=False)": full, "conforming (snap=True)": snapped},
                                                  ex.model, ex.curves, color_by="q"), out / "conforming.png"))
    say("fig5-8/5-9")

    m2 = examples.load("model2")
    size2 = sizing.size_field(m2.model, scaleref=m2.scaleref)
    start2 = initial_mesh(m2.model, m2.curves, size=size2, options=thesis_start)
    runs = {f"w3 = {w3:g}": _run(start2, m2, size2, weights=(1.0, 15.0, w3), snap=False) for w3 in (1.1, 1.0)}
    written.append(_save(plotting.plot_comparison(runs, m2.model, m2.curves, color_by="q"),
                         out / "fig5-12_5-13_model2_weights.png"))
    say("fig5-12/5-13")

    zig = {}
    for name in ("zigzag", "zigzag_smooth"):
        z = examples.load(name)
        sz = sizing.size_field(z.model, scaleref=z.scaleref)
        zig[name] = _run(initial_mesh(z.model, z.curves, size=sz, options=thesis_start), z, sz, snap=False)
    written.append(_save(plotting.plot_comparison(zig, examples.load("zigzag").model,
                                                  examples.load("zigzag").curves, color_by="q"),
                         out / "fig5-14_5-15_zigzag.png"))
    say("fig5-14/5-15")
    return written

