"""The assembled P1 acoustic operator and its stable explicit time step (host, NumPy/SciPy).

`stable_time_step` is what a real solver sees: the P1 stiffness matrix K (vp^2 per
triangle), the lumped mass m, and the largest eigenvalue of M_L^-1 K, so the stable
central-difference (leapfrog) step dt = 2 / sqrt(lambda_max). The element bounds of
`quality_report` (``time_step.dt_element``) are sufficient but not sharp; this one is.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from jaxtyping import Float
from scipy.sparse.linalg import ArpackNoConvergence, eigsh

from ._errors import MeshoptError
from ._mesh import Mesh
from ._sizing import VelocityModel

__all__ = ["TimeStep", "stable_time_step", "p1_operator"]

#: below this many vertices the scaled operator is solved densely (scipy.linalg.eigh):
#: ARPACK needs n > ncv + 1, and at 400 vertices the dense solve takes 5 ms.
DENSE_MAX = 400

#: Lanczos (ARPACK) vectors per restart: ARPACK's default 20, and 64 for the retry after
#: a failure (with ten times the iterations). 8 or 12 were no faster on Gmsh's 1e6-vertex
#: model2 mesh and up to 6 times slower on a uniform equilateral patch.
NCV, RETRY_NCV = 20, 64

#: ARPACK's tolerance: each Ritz pair's residual at most TOL * lambda. The Ritz value
#: converges faster than the residual; on the worst case we know, a uniform equilateral
#: patch (a dense cluster at the top of the spectrum; 9e4 vertices) 1e-4 gave lambda_max
#: to 1.4e-5 (dt to 7e-6) in 3 s, 1e-6 to 5e-10 in 19 s, 1e-3 to 1.2e-4 in 0.8 s; graded
#: meshes, whose top mode sits on a few small elements, converge in a few restarts.
TOL = 1e-4


@dataclasses.dataclass(frozen=True)
class TimeStep:
    """The stable explicit time step of the assembled P1 operator, and where its mode sits.

    Attributes:
        dt: 2 / sqrt(lambda_max) in seconds (leapfrog / central differences).
        lambda_max: the largest eigenvalue of M_L^-1 K in 1/s^2.
        vertex: the vertex of the largest |entry| of the mode (in the mass-scaled
            eigenvector sqrt(m) u, whose square is the vertex's share of the mode's energy).
        point: that vertex's (x, z) in metres.
        vertex_triangles: how many triangles meet at that vertex.
        vp: vp at that vertex (m/s).
        energy_share: that vertex's share (0-1] of the mode's mass-weighted energy.
        triangle: the triangle holding the largest share of the mode's strain energy.
        converged: whether the eigensolver met its tolerance (always for the dense path).
        method: ``"dense"`` (scipy.linalg.eigh) or ``"lanczos"`` (scipy.sparse.linalg.eigsh).
    """

    dt: float
    lambda_max: float
    vertex: int
    point: tuple[float, float]
    vertex_triangles: int
    vp: float
    energy_share: float
    triangle: int
    converged: bool
    method: str

    def as_dict(self) -> dict:
        """Plain JSON-serialisable values (``point`` as a list)."""
        d = dataclasses.asdict(self)
        d["point"] = list(self.point)
        return d


def _edge_weights(mesh: Mesh, model: VelocityModel) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3) off-diagonal element stiffness w[:, k] = K_e[k+1, k+2] and (m,) areas.

    grad phi_i is the edge e_i opposite corner i turned by 90 degrees over 2 A, so
    K_e[i, j] = vp^2 A grad phi_i . grad phi_j = vp^2 (e_i . e_j) / (4 A) (vp at the
    centroid, density 1). As sum_i e_i = 0 the rows sum to zero, so the diagonal is
    minus the row's off-diagonals and the three pair weights hold the whole element.
    """
    tri = mesh.triangles
    p0, p1, p2 = (mesh.points[tri[:, k]] for k in range(3))  # (m, 2) each
    e = (p2 - p1, p0 - p2, p1 - p0)  # (m, 2) each: the edge opposite corner k
    area = 0.5 * np.abs(e[2][:, 0] * (-e[1][:, 1]) - e[2][:, 1] * (-e[1][:, 0]))  # (m,)
    vp = model.sample((p0 + p1 + p2) / 3.0)  # (m,)
    scale = vp**2 / (4.0 * area)  # (m,)
    w = np.stack([np.sum(e[(k + 1) % 3] * e[(k + 2) % 3], axis=1) for k in range(3)], axis=1)  # (m, 3)
    return w * scale[:, None], area


def _pairs(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (3 m,) vertex pairs (k+1, k+2) of each triangle, in the order of `_edge_weights`."""
    return tri[:, [1, 2, 0]].ravel(), tri[:, [2, 0, 1]].ravel()


def _assemble(tri: np.ndarray, w: np.ndarray, n: int, s: np.ndarray | None = None) -> sp.csr_matrix:
    """The n x n CSR matrix of (m, 3) pair weights w on triangles tri, or with ``s``
    (n,) the scaled diag(s) K diag(s), built as it is assembled (no sparse products)."""
    i, j = _pairs(tri)  # (3 m,)
    off = w.ravel() if s is None else w.ravel() * s[i] * s[j]  # (3 m,)
    # K is symmetric: the strict upper triangle and the diagonal suffice (half the
    # time of summing all 9 m entries; 1e5 vertices: 0.05 s against 0.11 s)
    upper = sp.csr_matrix((off, (np.minimum(i, j), np.maximum(i, j))), shape=(n, n))  # duplicates summed
    diag = -(np.bincount(i, weights=w.ravel(), minlength=n) + np.bincount(j, weights=w.ravel(), minlength=n))
    if s is not None:
        diag *= s**2
    return (upper + upper.T + sp.diags(diag)).tocsr()


def _lumped_mass(tri: np.ndarray, area: np.ndarray, n: int) -> np.ndarray:
    """(n,) m_i = sum of A_e / 3 over the triangles at vertex i (row-sum lumping)."""
    return np.bincount(tri.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)


def p1_operator(mesh: Mesh, model: VelocityModel) -> tuple[sp.csr_matrix, Float[np.ndarray, " n"]]:
    """The P1 acoustic stiffness K (n x n CSR, 1/s^2 times m^2) and the lumped mass m (n,).

    K_ij = sum over triangles of vp_e^2 A_e grad phi_i . grad phi_j (vp at the
    centroids, density 1, natural boundaries), m_i = sum of A_e / 3 over the triangles
    at vertex i (row-sum lumping, exact for P1). Vertices in no triangle get zero rows
    and zero mass. Host.
    """
    w, area = _edge_weights(mesh, model)
    tri = mesh.triangles.astype(np.int64)
    return _assemble(tri, w, mesh.n_points), _lumped_mass(tri, area, mesh.n_points)


def _largest_dense(a: np.ndarray) -> tuple[float, np.ndarray]:
    w, v = scipy.linalg.eigh(a, subset_by_index=[len(a) - 1, len(a) - 1])
    return float(w[0]), v[:, 0]


def _largest_lanczos(a: sp.csr_matrix, tol: float) -> tuple[float, np.ndarray, bool]:
    """Largest eigenpair of a symmetric sparse matrix by ARPACK's Lanczos (which="LA").

    The start vector is random (seeded, so the result repeats) weighted by the diagonal,
    which is largest where the small, fast elements are and the top mode lives. On no
    convergence it retries with more Lanczos vectors and iterations, then returns the
    best Ritz pair found (a lower bound of lambda_max) with ``converged=False``.
    """
    n = a.shape[0]
    diag = a.diagonal()
    v0 = np.random.default_rng(0).standard_normal(n) * diag
    best = None
    for ncv, maxiter in ((NCV, 20 * n), (RETRY_NCV, 200 * n)):
        try:
            w, v = eigsh(a, k=1, which="LA", tol=tol, v0=v0, ncv=min(ncv, n - 1), maxiter=maxiter)
            return float(w[0]), v[:, 0], True
        except ArpackNoConvergence as err:
            if len(err.eigenvalues):
                best = (float(err.eigenvalues[-1]), err.eigenvectors[:, -1])
                v0 = best[1]
    if best is None:
        raise MeshoptError("the Lanczos eigensolver found no eigenvalue; pass a larger tol to stable_time_step")
    return best[0], best[1], False


def stable_time_step(mesh: Mesh, model: VelocityModel, *, tol: float = TOL) -> TimeStep:
    """The stable leapfrog time step dt = 2 / sqrt(lambda_max(M_L^-1 K)) of the P1 mesh. Host.

    K and the lumped mass m are those of `p1_operator`; lambda_max is the largest
    eigenvalue of the symmetric D^-1/2 K D^-1/2 (D = diag m), which has the same
    spectrum: densely (scipy.linalg.eigh) up to `DENSE_MAX` vertices, else by Lanczos
    (scipy.sparse.linalg.eigsh, which="LA") to the relative residual ``tol`` (`TOL`:
    dt to 1e-5 or better where we measured). A Lanczos value is a Rayleigh quotient,
    never above the true lambda_max, so dt errs, if at all, by that much on the long
    side: a solver takes a safety factor anyway (leapfrog at the limit itself is only
    marginally stable).

    Cost (2 shared cores, single-threaded BLAS): 0.1 s at model2's 5e4-vertex meshopt
    mesh, 0.24 s at Gmsh's 1e5-vertex one, 4.3-5.5 s at its 1e6-vertex one (assembly
    about a third, ~50 Lanczos steps with ARPACK's orthogonalisation the rest). A
    multi-threaded BLAS on an oversubscribed machine can make it 4 times slower
    (``OPENBLAS_NUM_THREADS=1`` there).

    The boundaries are natural (Neumann: a free surface). Why the condition matters
    little: fixing the boundary (Dirichlet) deletes its b vertices' rows and columns, a
    principal submatrix, so by Cauchy interlacing its lambda_max lies between the
    Neumann lambda_{n-b} and lambda_n: never above, and equal but for the modes that
    live on the boundary. The top mode is a grid-scale oscillation on the smallest,
    fastest elements; where those are inside (model2's 1e5-triangle meshes, ours and
    Gmsh's) both conditions give the same dt to 1e-15. Where the mode sits on a
    boundary vertex with one or two triangles (little lumped mass: the 1e4 meshes, a
    structured grid's corner) Dirichlet allows a larger dt, by 3.5 % (ours) and 15 %
    (Gmsh's) measured, so Neumann is the safe side. Absorbing (Stacey) boundaries add
    damping only, not stiffness.

    Unlike the element bounds of `quality_report` (``dt_element`` <= this dt always,
    by the element-by-element argument lambda_max <= max_e lambda_e) this is the step a
    solver with this operator can take; ``vertex``, ``point``, ``triangle`` say which
    part of the mesh limits it.
    """
    if not (isinstance(tol, float | int) and 0 < tol <= 0.1):
        raise MeshoptError(f"tol must be a relative tolerance in (0, 0.1], got {tol!r}")
    if mesh.n_triangles == 0:
        raise MeshoptError("the mesh has no triangles: no time step to compute")
    w, area = _edge_weights(mesh, model)
    tri = mesh.triangles.astype(np.int64)  # (m, 3)
    mass = _lumped_mass(tri, area, mesh.n_points)
    used = np.flatnonzero(mass > 0)  # (k,) vertices in some triangle
    if len(used) < mesh.n_points:
        renumber = np.cumsum(mass > 0) - 1  # (n,) old -> new index among the used
        tri = renumber[tri]
    s = 1.0 / np.sqrt(mass[used])  # (k,) D^-1/2
    a = _assemble(tri, w, len(used), s)  # (k, k) symmetric scaled operator
    if len(used) <= DENSE_MAX:
        lam, y = _largest_dense(a.toarray())
        converged, method = True, "dense"
    else:
        lam, y, converged = _largest_lanczos(a.tocsr(), tol)
        method = "lanczos"
    return _locate_mode(mesh, model, w, (lam, y, converged, method), used, s)


def _locate_mode(mesh, model, w, eig, used, s) -> TimeStep:
    """The `TimeStep` of eigenpair (lam, y) of the scaled operator on vertices ``used``
    (``s`` = D^-1/2 there, ``w`` the (m, 3) pair weights of `_edge_weights`)."""
    lam, y, converged, method = eig
    lam = max(lam, 0.0)
    k = int(np.argmax(np.abs(y)))
    vertex = int(used[k])
    u = np.zeros(mesh.n_points)
    u[used] = s * y  # (n,) the physical mode D^-1/2 y
    i, j = _pairs(mesh.triangles)
    # u_e^T K_e u_e = -sum over pairs of K_e[i, j] (u_i - u_j)^2 (zero row sums)
    strain = -np.sum(w * ((u[i] - u[j]) ** 2).reshape(-1, 3), axis=1)  # (m,) element strain energies
    point = mesh.points[vertex]
    return TimeStep(
        dt=2.0 / math.sqrt(lam) if lam > 0 else math.inf,
        lambda_max=float(lam),
        vertex=vertex,
        point=(float(point[0]), float(point[1])),
        vertex_triangles=int(np.count_nonzero(mesh.triangles == vertex)),
        vp=float(model.sample(point[None, :])[0]),
        energy_share=float(y[k] ** 2 / np.sum(y**2)),
        triangle=int(np.argmax(strain)),
        converged=bool(converged),
        method=method,
    )
