"""The one explicit state the pipeline's stages pass along (host, frozen)."""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping

import numpy as np
from jaxtyping import Bool, Float, Int

from ._mesh import Mesh

__all__ = ["MeshState", "frozen_array"]


def frozen_array(a):
    """A read-only array of ``a`` (None stays None): a copy, unless ``a`` already owns
    read-only data, which nothing can change (so a state passes it on without copying:
    every ``replace`` would otherwise copy the points, triangles and masks again)."""
    if a is None:
        return None
    if isinstance(a, np.ndarray) and a.flags.owndata and not a.flags.writeable:
        return a
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class MeshState:
    """Where the optimisation stands between two steps of the pipeline.

    Each stage takes a state and returns a new one (``state.replace(...)``); undoing a
    polish round is keeping the state before it. Arrays are read-only copies.

    Attributes:
        points: ``(n, 2)`` vertex positions in metres.
        triangles: ``(m, 3)`` the current connectivity (flips and collapses change it;
            never more than the start's count, to which every solve pads).
        fixed: ``(n,)`` the vertices the next solve holds still.
        snapped, at_key: ``(n,)`` after snapping, the vertices on their curve and those of
            them on a key point (corner, junction, curve end); None before.
        chains: curve name -> its ordered chain of mesh vertices (after snapping).
        inside: ``(m,)`` the triangles inside the domain, which the next solve's f1, f2 and
            floor count (the padding is trimmed off and must only stay valid); None: all.
        q_guard: the last polish solve's guard, which the next one holds (None before).
        poly_bucket, slide_bucket: the padded sizes of the crossing polygons and of the
            sliding vertices; they only grow, so one compiled solve serves all rounds.
        flips, collapses: edge flips and boundary collapses so far.
        fit_before_snap: the largest curve-to-mesh distance (units of scl) before the
            snap (after stage 2, or stage 1 where stage 2 is skipped).
    """

    points: Float[np.ndarray, "n 2"]
    triangles: Int[np.ndarray, "m 3"]
    fixed: Bool[np.ndarray, " n"]
    snapped: Bool[np.ndarray, " n"] | None = None
    at_key: Bool[np.ndarray, " n"] | None = None
    chains: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    inside: Bool[np.ndarray, " m"] | None = None
    q_guard: float | None = None
    poly_bucket: int = 64
    slide_bucket: int = 64
    flips: int = 0
    collapses: int = 0
    fit_before_snap: float | None = None

    def __post_init__(self):
        for name in ("points", "triangles", "fixed", "snapped", "at_key", "inside"):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))
        object.__setattr__(self, "chains", types.MappingProxyType({k: frozen_array(v) for k, v in dict(self.chains).items()}))

    def replace(self, **changes) -> MeshState:
        """A new state with ``changes``; while the triangles stay, the new state's Mesh
        takes over this one's cached connectivity (``Mesh.with_points``): at 1e6 triangles
        rebuilding it costs ~0.6 s per crossing search."""
        if "triangles" in changes and "inside" not in changes:
            changes["inside"] = None  # a per-triangle mask does not survive new triangles
        new = dataclasses.replace(self, **changes)
        if "triangles" not in changes:
            mesh = self.__dict__.get("_mesh") or self.__dict__.get("_parent_mesh")
            if mesh is not None:
                object.__setattr__(new, "_parent_mesh" if "points" in changes else "_mesh", mesh)
        return new

    @property
    def mesh(self) -> Mesh:
        """The current mesh (validated once per state, connectivity cached on it)."""
        mesh = self.__dict__.get("_mesh")
        if mesh is None:
            parent = self.__dict__.pop("_parent_mesh", None)
            mesh = parent.with_points(self.points) if parent is not None else Mesh(self.points, self.triangles)
            object.__setattr__(self, "_mesh", mesh)
        return mesh

    @property
    def sliding(self) -> Bool[np.ndarray, " n"]:
        """The snapped vertices that slide along their curve (not those on key points)."""
        if self.snapped is None:
            return np.zeros(len(self.points), bool)
        return self.snapped & ~self.at_key
