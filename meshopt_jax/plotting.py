"""Matplotlib figures (host). For now only the velocity model with its curves (figure 5-1)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .curves import Curve
from .sizing import VelocityModel

__all__ = ["plot_model"]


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
