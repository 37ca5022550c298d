"""The package's one error type for bad input (meshio's ``_exceptions.py`` pattern)."""

from __future__ import annotations

__all__ = ["MeshoptError"]


class MeshoptError(ValueError):
    """Bad input, found before any long work: the message names the problem and the
    argument (or command-line flag) to change.

    A subclass of ``ValueError``, so ``except ValueError`` still catches it; the command
    line turns it, and only it, into one line on stderr and exit code 2.
    """
