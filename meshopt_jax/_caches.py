"""One switch for the package's caches (equinox's ``_caches.py`` pattern)."""

from __future__ import annotations

from . import _energy as energy, _gradient_check as gradient_check, _quality as quality, _solvers as solvers
from . import _transitions as transitions, _walker as walker

__all__ = ["clear_caches"]


def clear_caches() -> None:
    """Forget the cached energy functions, compiled solves and jitted helpers (the next
    call compiles again, or loads a solve loop exported to disk: `_solve_store`) and the
    quality report's edge trees and the search meshes. Per-mesh connectivity is
    cached on each ``Mesh`` and goes with it."""
    energy.clear_caches()
    solvers.clear_caches()
    transitions.clear_caches()
    gradient_check.clear_caches()
    quality.clear_caches()
    walker.clear_caches()
