"""The pipeline's result record (host, frozen)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ._joins import Join
from ._mesh import Mesh
from ._records import SolveRecord

__all__ = ["MeshResult", "LastSolve"]


@dataclasses.dataclass(frozen=True, eq=False)
class LastSolve:
    """What the last polish solve held, on the untrimmed mesh (``relax`` takes its topology
    from it instead of finding it again).

    Attributes:
        fixed: ``(n,)`` the vertices it held still (box corners, key points, collapsed ones).
        at_key: ``(n,)`` the snapped vertices on a key point (corner, junction, curve end).
        slide_index, slide_curve: ``(k,)`` the vertices sliding along a curve, and its index
            in ``MeshResult.curves``.
        inside: ``(m,)`` the triangles f1, f2 and the floor counted (inside the domain).
        q_guard: its q guard.
        size_cap: ``(nz, nx)`` where its size field lay below the velocity's (narrow
            gaps, curve features), that size (metres); inf elsewhere.
    """

    fixed: np.ndarray
    at_key: np.ndarray
    slide_index: np.ndarray
    slide_curve: np.ndarray
    inside: np.ndarray
    q_guard: float
    size_cap: np.ndarray | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class MeshResult:
    """A finished mesh with what a simulation needs next.

    Attributes:
        mesh: the final (trimmed) Mesh; ``points (n, 2)`` and ``triangles (m, 3)`` below.
        layer: ``(m,)`` int32, the region between the curves each triangle lies in,
            numbered from the top (smallest mean depth) down.
        curve_edges: curve name -> ``(k, 2)`` int32 mesh edges (vertex pairs) along it,
            in curve order.
        records: one ``SolveRecord`` per inner solve, in order (stage, round, energies per
            evaluation, steps, result, guard, ...).
        status: "ok", or why the best valid mesh was returned instead of a converged one.
        untrimmed, untrimmed_layer: the mesh of the padded box before trimming, and its layers.
        scale: the length (m) the solver coordinates were divided by (a power of two).
        fit_before_snap: the largest curve-to-mesh distance (units of scl) before the
            snap (after stage 2, the thesis's result, or after stage 1 where stage 2 is
            skipped).
        joins: one ``Join`` per open-curve end moved onto another curve before meshing
            (``CurveOptions.join_tolerance``): curve, which end, the curve it now ends on,
            how far it moved.
        curves: the curves the mesh was made for (as joined; empty when not recorded):
            ``quality_report(mesh, model, result.curves)`` measures against them, the
            curves as given differ only by the joins.
    """

    mesh: Mesh
    layer: np.ndarray
    curve_edges: dict[str, np.ndarray]
    records: tuple[SolveRecord, ...]
    status: str
    untrimmed: Mesh
    untrimmed_layer: np.ndarray
    scale: float
    fit_before_snap: float | None = None
    joins: tuple[Join, ...] = ()
    curves: tuple = ()
    last_solve: LastSolve | None = None

    @property
    def points(self) -> np.ndarray:
        return self.mesh.points

    @property
    def triangles(self) -> np.ndarray:
        return self.mesh.triangles
