"""Built-in synthetic models after the thesis's figures 5-1, 5-10, 5-14 and 5-15, and one in
the spirit of real data (``faulted``) whose horizons come from the velocity grid (host, NumPy).

All share a 4000 m x 2000 m grid (x right, z depth down) and a domain closed by three
straight sides on the model's left, right and bottom edges, below a topography. The
domain curve runs left to right along the topography, then down, back along the bottom
and up, a positive shoelace area in (x, z).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ._contours import curves_from_velocity
from ._curves import Curve
from ._errors import MeshoptError
from ._sizing import VelocityModel

__all__ = ["Example", "names", "load"]

WATER = 1500.0
WIDTH, DEPTH = 4000.0, 2000.0


@dataclasses.dataclass(frozen=True, eq=False)
class Example:
    """A velocity model with its closed domain curve, open interfaces and a recommended scaleref.

    `padding` is a suggested width (metres) of the box around the domain the initial mesh
    should cover (thesis 5-1).
    """

    name: str
    model: VelocityModel
    domain: Curve
    interfaces: tuple[Curve, ...]
    scaleref: float
    description: str
    padding: float = 0.0

    @property
    def curves(self) -> tuple[Curve, ...]:
        """(domain, *interfaces)."""
        return (self.domain, *self.interfaces)

    @property
    def box(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, zmin, zmax) of the domain's bounding box grown by `padding`."""
        lo = self.domain.points.min(axis=0) - self.padding
        hi = self.domain.points.max(axis=0) + self.padding
        return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _topography(x: np.ndarray) -> np.ndarray:
    """Smooth topography of model 1: a sum of two sines, depth 340 to 660 m."""
    return 500.0 - 110.0 * np.sin(2 * np.pi * x / 2600.0 + 0.3) + 50.0 * np.sin(2 * np.pi * x / 900.0 + 1.0)


def _zigzag(x: np.ndarray, period: float = 40.0, amplitude: float = 12.0) -> np.ndarray:
    """Model 1's topography plus a triangle wave with corners much smaller than the elements."""
    phase = (x / period + 0.25) % 1.0
    tri = 4.0 * np.abs(phase - 0.5) - 1.0  # -1..1, 0 at x = 0, corners at x = period/4 + k period/2
    return _topography(x) + amplitude * tri


def _grid(spacing: float):
    x = np.arange(0.0, WIDTH + spacing / 2, spacing)
    z = np.arange(0.0, DEPTH + spacing / 2, spacing)
    return x, z, *np.meshgrid(x, z)


def _domain(top: np.ndarray, name: str = "domain") -> Curve:
    """The closed domain: `top` from left to right, then the right, bottom and left sides."""
    corners = np.array([[WIDTH, DEPTH], [0.0, DEPTH]])
    return Curve(np.vstack([top, corners]), closed=True, name=name)


def _open(x: np.ndarray, z: np.ndarray, name: str) -> Curve:
    return Curve(np.column_stack([x, z]), name=name)


def _model1(spacing: float = 8.0) -> VelocityModel:
    x, z, X, Z = _grid(spacing)
    topo = _topography(X)
    # water above, a 1500 -> 2200 m/s jump at the sea floor, then a gradient of 0.5 /s
    vp = np.where(Z < topo, WATER, 2200.0 + 0.5 * (Z - topo))
    return VelocityModel(vp, (spacing, spacing))


def _example_model1() -> Example:
    xc = np.linspace(0.0, WIDTH, 201)  # 20 m apart, under the smallest element (scl 32 m, edge 55 m)
    return Example(
        name="model1",
        model=_model1(),
        domain=_domain(np.column_stack([xc, _topography(xc)])),
        interfaces=(),
        scaleref=32.0,
        description="figure 5-1: smooth topography, water above, velocity increasing with depth below",
        padding=128.0,
    )


_M2_BASE = (900.0, 1120.0, 1340.0)  # mean depths of the three interfaces
_M2_VP = (2200.0, 2700.0, 3200.0, 3700.0)  # at the top of each layer below the sea floor


def _m2_interfaces(x: np.ndarray) -> list[np.ndarray]:
    # gently undulating, roughly parallel; 220 m mean gap, never under 2 scl
    return [
        base + 60.0 * np.sin(2 * np.pi * x / 3000.0 + k) + 25.0 * np.sin(2 * np.pi * x / 1100.0 - 0.7 * k)
        for k, base in enumerate(_M2_BASE)
    ]


def _example_model2() -> Example:
    spacing = 8.0
    x, z, X, Z = _grid(spacing)
    topo = _topography(X)
    layers = _m2_interfaces(X)
    vp = np.where(Z < topo, WATER, _M2_VP[0] + 0.3 * (Z - topo))
    for zk, v in zip(layers, _M2_VP[1:]):
        vp = np.where(Z >= zk, v + 0.3 * (Z - zk), vp)
    xc = np.linspace(0.0, WIDTH, 201)
    return Example(
        name="model2",
        model=VelocityModel(vp, (spacing, spacing)),
        domain=_domain(np.column_stack([xc, _topography(xc)])),
        interfaces=tuple(_open(xc, zk, f"interface{k + 1}") for k, zk in enumerate(_m2_interfaces(xc))),
        scaleref=28.0,
        description="figure 5-10: model 1's domain with three close interfaces and velocity jumps across them",
        padding=112.0,
    )


def _zigzag_top() -> Curve:
    # the ends (on model 1's topography) and the triangle wave's corners, every half period
    xc = np.concatenate([[0.0], np.arange(10.0, WIDTH, 20.0), [WIDTH]])
    return _open(xc, _zigzag(xc), "topography")


def _example_zigzag() -> Example:
    base = _example_model1()
    return dataclasses.replace(
        base,
        name="zigzag",
        domain=_domain(_zigzag_top().points),
        description="figure 5-14: model 1 with a topography of sharp corners (40 m period) smaller than the elements",
    )


def _example_zigzag_smooth() -> Example:
    base = _example_model1()
    # the same polyline with its segment midpoints added (4 vertices a period), then a
    # Gaussian of 40 m of arc length, about 26 m of x as the zigzag is 1.56 times longer
    # than its run: it damps the 40 m wave by ~exp(-2 pi^2 (26/40)^2) ~ 3e-4 and model 1's
    # 900 m undulation by under 2 %. The thesis's moving average (`smooth`) of 9 vertices
    # would leave 1/9 of the wave. Smoothing the open topography keeps its ends on the sides.
    rough = _zigzag_top().points
    dense = np.empty((2 * len(rough) - 1, 2))
    dense[0::2] = rough
    dense[1::2] = 0.5 * (rough[:-1] + rough[1:])
    top = _open(dense[:, 0], dense[:, 1], "topography").smooth_gaussian(40.0)
    return dataclasses.replace(
        base,
        name="zigzag_smooth",
        domain=_domain(top.points),
        description="figure 5-15: the zigzag topography smoothed (Gaussian, 40 m of arc length)",
    )


# ----------------------------------------------------------------------------- faulted

_F_FAULT = (2700.0, 500.0, 65.0, 90.0)  # a normal fault: through (x, z), dip (degrees), throw (m)
_F_PINCH = 900.0  # layer 2 thins to nothing towards this x (from 160 m at x = 2500)


def _rough_topography(x: np.ndarray) -> np.ndarray:
    """A rough sea floor, depth about 310 to 530 m: wavelengths 2900 m down to 130 m
    (under 3 element edges at the water's scl of 28 m)."""
    return (420.0 + 70.0 * np.sin(2 * np.pi * x / 2900.0 + 0.4) + 25.0 * np.sin(2 * np.pi * x / 610.0 + 1.3)
            + 12.0 * np.sin(2 * np.pi * x / 270.0 + 0.2) + 6.0 * np.sin(2 * np.pi * x / 130.0 + 2.1))


def _fold(x: np.ndarray) -> np.ndarray:
    """An anticline 140 m high at x = 1800 on a gentle 2500 m undulation (negative is up)."""
    return -140.0 * np.exp(-(((x - 1800.0) / 700.0) ** 2)) + 40.0 * np.sin(2 * np.pi * x / 2500.0)


def _f_horizons(X: np.ndarray, Z: np.ndarray) -> list[np.ndarray]:
    """Depths of the four horizons below each node (the hanging wall's moved down by the throw)."""
    x0, z0, dip, throw = _F_FAULT
    hanging = X > x0 + (Z - z0) / np.tan(np.radians(dip))  # right of the fault plane
    h1 = 820.0 + _fold(X)
    h2 = h1 + 160.0 * np.clip((X - _F_PINCH) / 1600.0, 0.0, 1.0)  # the pinch-out: layer 2's base
    h3 = h1 + 420.0
    h4 = 1560.0 + 0.6 * _fold(X)
    return [np.where(hanging, h + throw, h) for h in (h1, h2, h3, h4)]


def _faulted_model(spacing: float = 8.0) -> VelocityModel:
    x, z, X, Z = _grid(spacing)
    top = _rough_topography(X)
    h1, h2, h3, h4 = _f_horizons(X, Z)
    # jumps of 20 % (sea floor), 23 %, 12 %, 15 % and 13 % (the base), gradients inside
    vp = np.full(X.shape, 3900.0)
    vp = np.where(Z < h4, 3300.0 + 0.2 * (Z - h3), vp)
    vp = np.where(Z < h3, 2750.0 + 0.3 * (Z - h2), vp)
    vp = np.where(Z < h2, 2450.0, vp)
    vp = np.where(Z < h1, 1800.0 + 0.5 * (Z - top), vp)
    return VelocityModel(np.where(Z < top, WATER, vp), (spacing, spacing))


def _example_faulted() -> Example:
    model = _faulted_model()
    found = curves_from_velocity(model, scaleref=28.0)
    # the lowest level is the sea floor's (water over 1800 m/s): the domain's top, drawn
    # from the topography itself; the others are the horizons
    floor = found[0].name
    horizons = tuple(c for c in found if c.name != floor and not c.name.startswith(f"{floor}_"))
    xc = np.linspace(0.0, WIDTH, 401)  # 10 m apart: the 130 m roughness keeps its shape
    return Example(
        name="faulted",
        model=model,
        domain=_domain(np.column_stack([xc, _rough_topography(xc)])),
        interfaces=horizons,
        scaleref=28.0,
        description="rough sea floor over folded layers cut by a normal fault, a pinch-out; "
        "horizons from curves_from_velocity",
        padding=112.0,
    )


_BUILDERS = {
    "model1": _example_model1,
    "model2": _example_model2,
    "zigzag": _example_zigzag,
    "zigzag_smooth": _example_zigzag_smooth,
    "faulted": _example_faulted,
}


def names() -> list[str]:
    """Names of the built-in examples."""
    return list(_BUILDERS)


@functools.lru_cache(maxsize=None)
def load(name: str) -> Example:
    """The built-in example `name` (immutable, so cached)."""
    if name not in _BUILDERS:
        raise MeshoptError(f"unknown example {name!r}; the built-in ones are {', '.join(names())}")
    return _BUILDERS[name]()
