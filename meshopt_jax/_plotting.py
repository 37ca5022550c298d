"""Matplotlib figures (host): the model, the mesh over it, quality histograms, convergence.

Every function draws into given axes (``ax=None`` or ``axes=None`` makes a new figure
with pyplot; nothing is shown) and returns them. Use a non-interactive backend (Agg)
where there is no display."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._curves import Curve
from ._errors import MeshoptError
from ._mesh import Mesh
from ._sizing import SizeField, VelocityModel

__all__ = ["plot_model", "plot_mesh", "plot_histograms", "plot_history", "plot_comparison"]


def plot_model(model: VelocityModel, curves: Sequence[Curve] = (), ax=None):
    """Draw vp (m/s) as an image with depth downward, and the curves on top; returns the Axes.

    Each grid value fills the cell centred on its node. Closed curves are drawn closed.
    Without `ax` a new pyplot figure is made.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(8, 4.5))
    xmin, xmax, zmin, zmax = model.extent
    dx, dz = model.spacing
    im = ax.imshow(
        model.vp,
        extent=(xmin - dx / 2, xmax + dx / 2, zmax + dz / 2, zmin - dz / 2),  # row 0 at the top
        origin="upper",
        cmap="viridis",
        interpolation="nearest",
        aspect="equal",
    )
    ax.figure.colorbar(im, ax=ax, label="vp (m/s)", shrink=0.8)
    for i, c in enumerate(curves):
        pts = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
        ax.plot(pts[:, 0], pts[:, 1], "-", lw=1.2, color="k" if c.closed else f"C{(i % 9) + 1}",
                label=c.name or ("domain" if c.closed else f"curve {i}"))
    if len(curves):
        ax.legend(loc="lower right", fontsize="small")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("depth z (m)")
    return ax


def _new_axes(n: int = 1, figsize=None):
    import matplotlib.pyplot as plt

    _, axes = plt.subplots(1, n, figsize=figsize or (8 * n if n > 1 else 8, 4.5), squeeze=False)
    return list(axes[0])


def _draw_curves(ax, curves: Sequence[Curve]) -> None:
    for i, c in enumerate(curves):
        pts = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
        ax.plot(pts[:, 0], pts[:, 1], "-", lw=1.2, color="k" if c.closed else f"C{(i % 9) + 1}",
                label=c.name or ("domain" if c.closed else f"curve {i}"))


def plot_mesh(
    mesh: Mesh,
    model: VelocityModel | None = None,
    curves: Sequence[Curve] = (),
    color_by: str | None = None,
    layer=None,
    size: SizeField | None = None,
    ax=None,
):
    """The mesh edges over the velocity model with the curves (thesis figures 5-2, 5-9, 5-12).

    ``color_by`` None draws vp (if ``model`` is given) under the edges; ``"layer"`` fills
    the triangles by ``layer`` (one integer per triangle, required); ``"q"`` by the radius
    ratio (0 to 1); ``"di_over_scl"`` by di / scl, which needs ``size`` (a diverging map
    centred on 1). Returns the Axes.
    """
    from ._quality import triangle_quality

    if color_by not in (None, "layer", "q", "di_over_scl"):
        raise MeshoptError(f"color_by must be None, 'layer', 'q' or 'di_over_scl', got {color_by!r}")
    if ax is None:
        (ax,) = _new_axes(1)
    x, z = mesh.points[:, 0], mesh.points[:, 1]
    if color_by is None:
        if model is not None:
            plot_model(model, (), ax=ax)
    else:
        if color_by == "layer":
            if layer is None:
                raise MeshoptError("color_by='layer' needs layer=... (one integer per triangle)")
            values = np.asarray(layer)
            if values.shape != (mesh.n_triangles,):
                raise MeshoptError(f"layer must have shape ({mesh.n_triangles},), got {values.shape}")
            n = int(values.max()) + 1 if len(values) else 1
            kw = dict(cmap=_layer_colours(n), vmin=-0.5, vmax=n - 0.5)
            label = "layer"
        elif color_by == "q":
            values = triangle_quality(mesh)["q"]
            kw = dict(cmap="magma", vmin=0.0, vmax=1.0)
            label = "q = 2 di / do"
        else:
            if size is None:
                raise MeshoptError("color_by='di_over_scl' needs size=SizeField(...)")
            tq = triangle_quality(mesh)
            values = tq["di"] / size.sample(tq["centroids"])
            spread = max(float(np.max(np.abs(values - 1.0))), 1e-3)
            kw = dict(cmap="RdBu_r", vmin=1.0 - spread, vmax=1.0 + spread)
            label = "di / scl"
        pc = ax.tripcolor(x, z, mesh.triangles, facecolors=np.asarray(values, dtype=float), **kw)
        ticks = np.arange(n) if color_by == "layer" and n <= 20 else None  # one per layer
        ax.figure.colorbar(pc, ax=ax, label=label, shrink=0.8, ticks=ticks)
    lw = float(np.clip(60.0 / np.sqrt(max(mesh.n_triangles, 1)), 0.1, 0.8))
    ax.triplot(x, z, mesh.triangles, "-", color="w" if color_by is None and model is not None else "k",
               lw=lw, alpha=0.8)
    _draw_curves(ax, curves)
    if len(curves):
        ax.legend(loc="lower right", fontsize="small")
    ax.set_xlim(x.min(), x.max())
    ax.set_ylim(z.max(), z.min())  # depth downward
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("depth z (m)")
    ax.set_title(f"{mesh.n_points} points, {mesh.n_triangles} triangles", fontsize="small")
    return ax


def _layer_colours(n: int):
    """A colormap of n distinct light colours, one per layer tag 0..n-1, so that the curves
    (drawn in the saturated default colours) stand out on them."""
    import matplotlib
    from matplotlib.colors import ListedColormap

    base = matplotlib.colormaps["Pastel1" if n <= 9 else "Set3" if n <= 12 else "tab20"]
    return ListedColormap(base.colors[:n], name="layers") if n <= 20 else base.resampled(n)


def plot_histograms(mesh: Mesh, size: SizeField, axes=None):
    """Histograms of the radius ratio q and of di / scl (scl at the centroids); returns the two Axes."""
    from ._quality import triangle_quality

    if axes is None:
        axes = _new_axes(2, figsize=(10, 3.5))
    ax_q, ax_s = axes[0], axes[1]
    tq = triangle_quality(mesh)
    q = tq["q"]
    ratio = tq["di"] / size.sample(tq["centroids"])
    ax_q.hist(q, bins=np.linspace(0.0, 1.0, 41), color="C0")
    ax_q.axvline(0.5, color="k", ls=":", lw=1)
    ax_q.set_xlabel("q = 2 di / do")
    ax_q.set_ylabel("triangles")
    ax_q.set_title(f"min {q.min():.3f}, mean {q.mean():.3f}", fontsize="small")
    ax_s.hist(ratio, bins=40, color="C1")
    ax_s.axvline(1.0, color="k", ls=":", lw=1)
    ax_s.set_xlabel("di / scl")
    ax_s.set_title(f"median {np.median(ratio):.3f}", fontsize="small")
    return axes


def _as_list(v):
    if v is None:
        return None
    return np.atleast_1d(np.asarray(v, dtype=float)).ravel()


def plot_history(history, ax=None):
    """Convergence of f1, f2, f3 against function evaluations, stage by stage; returns the Axes.

    ``history`` is a list of records (dicts, or objects with those attributes), one per
    stage or outer round, in the order they ran:

    * ``stage`` (str) and ``round`` (int, optional) label the record;
    * ``evaluations``: the evaluation count at each recorded value, counted from the
      start of this record (a list as long as the values), or one int, the record's total
      (the values are then spread evenly up to it; a single value sits at the end);
      missing: 1, 2, 3, ... per value;
    * ``f1``, ``f2``, ``f3``: a list of values or one float each; any may be missing or None;
      inf values are left out and a series that is all zero is not drawn.

    This is the shape of ``MeshResult.records`` (values per evaluation, ``evaluations``
    the total).

    Records follow one another on the x axis (each starts where the previous ended),
    separated by dotted lines and labelled by stage and round. The y axis is logarithmic
    where all values are positive.
    """
    if ax is None:
        (ax,) = _new_axes(1, figsize=(8, 4))
    offset = 0.0
    labelled = set()
    all_positive = True
    for rec in history:
        get = (lambda k: rec.get(k)) if isinstance(rec, dict) else (lambda k: getattr(rec, k, None))
        series = {k: _as_list(get(k)) for k in ("f1", "f2", "f3")}
        n = max((len(v) for v in series.values() if v is not None), default=0)
        if n == 0:
            continue
        ev = get("evaluations")
        if ev is None:
            xs = np.arange(1, n + 1, dtype=float)
        elif np.ndim(ev) == 0:
            xs = np.linspace(float(ev) / n, float(ev), n)
        else:
            xs = np.asarray(ev, dtype=float).ravel()
            if len(xs) != n:
                raise MeshoptError(f"history record {get('stage')!r}: {len(xs)} evaluations for {n} values")
        for k, color in (("f1", "C0"), ("f2", "C1"), ("f3", "C2")):
            v = series[k]
            if v is None:
                continue
            if len(v) != n:
                v = np.full(n, v[-1]) if len(v) == 1 else np.interp(np.linspace(0, 1, n), np.linspace(0, 1, len(v)), v)
            v = np.where(np.isfinite(v), v, np.nan)  # rejected (inf) evaluations leave gaps
            if not np.any(np.nan_to_num(v) != 0):
                continue  # e.g. f3 in a stage without curves
            all_positive &= bool(np.all(v[np.isfinite(v)] > 0))
            ax.plot(offset + xs, v, "-" if n > 1 else "o", color=color, label=k if k not in labelled else None)
            labelled.add(k)
        end = offset + float(xs.max())
        stage, rnd = get("stage"), get("round")
        label = f"{stage}" + (f" ({rnd})" if rnd is not None else "") if stage is not None else None
        if label:
            ax.annotate(label, xy=(offset, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                        textcoords="offset points", fontsize="x-small", rotation=90, va="top")
        if offset > 0:
            ax.axvline(offset, color="0.6", ls=":", lw=1)
        offset = end
    if labelled and all_positive:
        ax.set_yscale("log")
    ax.set_xlabel("function evaluations")
    ax.set_ylabel("energy")
    if labelled:
        ax.legend(fontsize="small")
    return ax


def plot_comparison(results_or_meshes, model: VelocityModel | None = None, curves: Sequence[Curve] = (),
                    axes=None, color_by: str | None = None, size: SizeField | None = None):
    """Meshes side by side, one panel per entry of a dict name -> Mesh (or anything with a
    ``.mesh``, e.g. a result record), each drawn by `plot_mesh` with the same limits; returns
    the list of Axes. ``color_by="layer"`` takes each entry's ``.layer``."""
    items = list(dict(results_or_meshes).items())
    if not items:
        raise MeshoptError("plot_comparison needs at least one mesh")
    if axes is None:
        axes = _new_axes(len(items), figsize=(6.5 * len(items), 4))
    if len(axes) < len(items):
        raise MeshoptError(f"{len(items)} meshes but {len(axes)} axes")
    for ax, (name, item) in zip(axes, items):
        mesh = item if isinstance(item, Mesh) else getattr(item, "mesh", None)
        if not isinstance(mesh, Mesh):
            raise MeshoptError(f"entry {name!r} is neither a Mesh nor has a .mesh, got {type(item).__name__}")
        plot_mesh(mesh, model, curves, color_by=color_by, layer=getattr(item, "layer", None), size=size, ax=ax)
        ax.set_title(f"{name}: {mesh.n_triangles} triangles", fontsize="small")
    lo = np.min([a.get_xlim()[0] for a in axes[: len(items)]]), np.max([a.get_xlim()[1] for a in axes[: len(items)]])
    for ax in axes[: len(items)]:
        ax.set_xlim(*lo)
    return axes
