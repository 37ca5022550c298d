"""Progress reporting shared by the long-running steps (host): one callback shape,
``progress(stage, i, n, info)``, from a callable, a ``logging.Logger`` or None (quiet)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

__all__ = ["ProgressFn", "reporter"]

ProgressFn = Callable[[str, int, int, dict], Any]


def reporter(progress: ProgressFn | logging.Logger | None, label: str) -> ProgressFn:
    """A uniform ``progress(stage, i, n, info)``; a logger gets one INFO line per call."""
    if progress is None:
        return lambda stage, i, n, info: None
    if isinstance(progress, logging.Logger):
        logger = progress

        def log(stage, i, n, info):
            items = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items())
            logger.info("%s: %s %d/%d %s", label, stage, i, n, items)

        return log
    if not callable(progress):
        raise TypeError(f"progress must be a callable, a logging.Logger or None, got {progress!r}")
    return progress
