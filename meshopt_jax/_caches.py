"""One switch for the package's caches (equinox's ``_caches.py`` pattern)."""

from __future__ import annotations

from . import _energy as energy, _solvers as solvers

__all__ = ["clear_caches"]


def clear_caches() -> None:
    """Forget the cached energy functions and compiled solves (the next solve compiles
    again). Per-mesh connectivity is cached on each ``Mesh`` and goes with it."""
    energy.clear_caches()
    solvers.clear_caches()
