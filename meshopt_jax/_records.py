"""What the pipeline tells about itself: result codes and one frozen record per inner solve.

Modelled on optimistix's ``RESULTS`` and ``Solution``: a record is plain data that plots,
the notebook, the benchmarks and the gradient checks read by attribute.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np
from jaxtyping import Float, Int

__all__ = ["RESULTS", "SolveRecord"]


class RESULTS(str, enum.Enum):
    """How an inner solve ended. The values are optimistix's names (plus ours), and a member
    compares equal to its name: ``record.result == "successful"``."""

    successful = "successful"
    max_steps_reached = "max_steps_reached"
    nonlinear_max_steps_reached = "nonlinear_max_steps_reached"
    nonlinear_divergence = "nonlinear_divergence"
    failed = "failed"
    #: the solve ended on a tangled mesh (the guard should make this impossible): its start is kept
    invalid_mesh_rejected = "invalid_mesh_rejected"

    @property
    def usable(self) -> bool:
        """Whether the mesh is still a good start for the next stage."""
        return self in (RESULTS.successful, RESULTS.max_steps_reached, RESULTS.nonlinear_max_steps_reached)

    def __str__(self) -> str:
        return self.value


@dataclasses.dataclass(frozen=True, eq=False)
class SolveRecord:
    """One inner solve of the pipeline (frozen).

    Attributes:
        stage: "stage1", "stage2" or "snap" (a polish solve after snapping).
        round: the round within its stage (0 for stage 1).
        values: ``(k, 4)`` (total, f1, f2, f3) at each accepted step, the start first (f3 is
            0 where its weight is: stage 1 does not evaluate it); read-only.
        steps: optimiser steps over all runs (one function evaluation each); runs: 1 + the
            restarts of a solve that stopped early; result: how it ended.
        stopped_by: "energy" (converged: the energy fell, but by at most
            ``SolveOptions.ftol`` of itself, over the last ``SolveOptions.window``
            evaluations), "tolerances" (optimistix's Cauchy test on y and f, or twice that
            window with no step accepted), "budget" (the step budget ran out) or "error".
        wall_s: wall time of the solve (with any compilation).
        compilations: traces of a solve loop in this pipeline call so far (a loop found in
            memory or on disk, `_solve_store`, counts none).
        flips, collapses: edge flips and boundary collapses in this call so far.
        weights: (w1, w2, w3) as used (w3 normalised).
        q_start, q_guard, q_min: the worst radius ratio at the start, the guard below which
            the energy is +inf, and the worst q of the counted triangles at the end.
        reverted: the round's mesh was thrown away (its energy was not lower than the
            round before's), and the pipeline kept the earlier one.
        trace: ``(steps,)`` the last accepted total after each evaluation, over the runs
            (what the energy test reads); read-only.
        points, triangles: the mesh after the solve, in metres (``keep_meshes=True`` only).
    """

    stage: str
    round: int
    values: Float[np.ndarray, "k 4"]
    steps: int
    runs: int
    result: RESULTS
    wall_s: float
    compilations: int
    flips: int
    collapses: int
    weights: tuple[float, float, float]
    q_start: float
    q_guard: float
    q_min: float
    stopped_by: str = "budget"
    reverted: bool = False
    trace: Float[np.ndarray, " e"] | None = None
    points: Float[np.ndarray, "n 2"] | None = None
    triangles: Int[np.ndarray, "m 3"] | None = None

    def __post_init__(self):
        values = np.array(self.values, dtype=np.float64).reshape(-1, 4)
        values.setflags(write=False)
        object.__setattr__(self, "values", values)
        if self.trace is not None:
            trace = np.array(self.trace, dtype=np.float64).reshape(-1)
            trace.setflags(write=False)
            object.__setattr__(self, "trace", trace)
        object.__setattr__(self, "result", RESULTS(self.result))

    @property
    def evaluations(self) -> int:
        """Function evaluations (one per optimiser step)."""
        return self.steps

    @property
    def converged(self) -> bool:
        """Whether the solve stopped on a convergence test rather than its budget."""
        return self.stopped_by in ("energy", "tolerances") and self.result == RESULTS.successful

    @property
    def total(self) -> Float[np.ndarray, " k"]:
        return self.values[:, 0]

    @property
    def f1(self) -> Float[np.ndarray, " k"]:
        return self.values[:, 1]

    @property
    def f2(self) -> Float[np.ndarray, " k"]:
        return self.values[:, 2]

    @property
    def f3(self) -> Float[np.ndarray, " k"]:
        return self.values[:, 3]

    @property
    def final_energy(self) -> float:
        """The lowest total energy the solve evaluated (inf if none): its end point's, since
        the line search accepts only decreases (within the Armijo margin of a rejected trial)."""
        finite = self.total[np.isfinite(self.total)]
        return float(finite.min()) if len(finite) else np.inf
