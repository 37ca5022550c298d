"""Validators of option fields (host): each returns the value in its canonical type or
raises one `MeshoptError` that names the field and the allowed values."""

from __future__ import annotations

import math
import numbers

import numpy as np

from ._errors import MeshoptError

__all__ = ["number", "integer", "flag", "choice", "trade", "set_fields"]


def number(value, name: str, *, low: float = 0.0, strict: bool = False, high: float | None = None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MeshoptError(f"{name} must be a number, got {value!r}") from None
    bad = not math.isfinite(v) or (v <= low if strict else v < low) or (high is not None and v > high)
    if bad:
        rel = ">" if strict else ">="
        upper = f" and <= {high:g}" if high is not None else ""
        raise MeshoptError(f"{name} must be a finite number {rel} {low:g}{upper}, got {value!r}")
    return v


def integer(value, name: str, *, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or int(value) != value:
        raise MeshoptError(f"{name} must be an integer >= {low}, got {value!r}")
    if value < low:
        raise MeshoptError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def flag(value, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise MeshoptError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(value, name: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise MeshoptError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def trade(value, name: str) -> tuple[float, float, float]:
    try:
        floor, keep, weight = value
    except (TypeError, ValueError):
        raise MeshoptError(f"{name} must be (q floor, kept fraction of q, q weight), got {value!r}") from None
    return (number(floor, f"{name}[0]", high=1.0), number(keep, f"{name}[1]", high=1.0), number(weight, f"{name}[2]"))


def set_fields(obj, **values) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)
