# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A differentiable mesh: sensitivity to a horizon's depth and a toy inverse problem
#
# `relax` (issue 19) re-solves the last polish solve of a `MeshResult` on its topology as
# a pure JAX function of the velocity grid, the curves' points, scaleref and the
# weights; its derivative is the implicit function theorem's (one preconditioned CG
# solve on Hessian-vector products). This notebook uses it on model2 for
#
# 1. the **sensitivity field** of the mesh to the depth of a horizon: d p / d d, the
#    velocity of every vertex when interface2 moves down by d (one JVP);
# 2. a **toy inverse problem**: recover the depth shift of interface2 from a target
#    cell-wise velocity by gradient descent through `relax`.
#
# The topology (triangles, which vertex slides on which curve segment) is that of the
# mesh at d = 0, held fixed: the shifts here are a fraction of an element.
#
# **Committed outputs:** from a full run (`MESHOPT_NOTEBOOK_SMALL` unset) unless the
# parameter cell below prints `SMALL = True`. The test suite runs it with
# `MESHOPT_NOTEBOOK_SMALL=1` (a coarser mesh, fewer descent steps).

# %%
import os

SMALL = os.environ.get("MESHOPT_NOTEBOOK_SMALL") == "1"
COARSEN = 3.0 if SMALL else 1.0  # times model2's scaleref
STEPS = 8 if SMALL else 10  # gradient-descent iterations (measured: 6 reach the rounding level)
D_TRUE = 25.0  # m: the depth shift of interface2 to recover
FIGURE = None if SMALL else "../docs/differentiable_mesh.png"  # the README's picture
print(f"SMALL = {SMALL}: scaleref x {COARSEN}, {STEPS} descent steps, true shift {D_TRUE} m")

# %%
import time

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

jax.config.update("jax_enable_x64", True)
import meshopt_jax as mj

ex = mj.examples.load("model2")
scaleref = COARSEN * ex.scaleref
K = 2  # interface2, the middle horizon
t0 = time.perf_counter()
result = mj.mesh_model(ex.model, ex.curves, scaleref=scaleref)
t1 = time.perf_counter()
topo = mj.relax_topology(result, ex.model, ex.curves, scaleref=scaleref)
t2 = time.perf_counter()
print(f"{result.mesh.n_triangles} triangles; mesh_model {t1 - t0:.1f} s, relax_topology {t2 - t1:.1f} s "
      f"(rounds of (L-BFGS, Newton, CG): {topo.steps})")


# %% [markdown]
# ## The mesh as a function of the horizon's depth
#
# `shifted(d)` moves interface2's points down by d (metres; z grows downwards). The
# curves are pytrees whose leaves are their points, so `jax.tree.map` moves them with a
# traced d, and `relax` gives the relaxed vertices (trimmed mesh, metres).

# %%
def shifted(d):
    curves = list(ex.curves)
    curves[K] = jax.tree.map(lambda p: p + jnp.stack([jnp.zeros(()), d]), curves[K])
    return curves


def mesh_at(d):
    return mj.relax(result, ex.model, shifted(d), scaleref=scaleref, topology=topo)


p0, dp = jax.jvp(mesh_at, (jnp.asarray(0.0),), (jnp.asarray(1.0),))
p0, dp = np.asarray(p0), np.asarray(dp)
on = ex.curves[K].project(p0).distance < 1e-6 * scaleref
print(f"vertices on interface2: {on.sum()}, their dz/dd: {dp[on, 1].min():.3f} to {dp[on, 1].max():.3f}; "
      f"median |dp/dd| elsewhere {np.median(np.linalg.norm(dp[~on], axis=1)):.3f}")

# %% [markdown]
# ## A toy inverse problem
#
# Each triangle takes the velocity of its layer, smoothed across interface2 over a
# width W (about one element): v_T(d) = v1 + (v2 - v1) s((z_T - h_d(x_T)) / W), with
# (x_T, z_T) the triangle's centroid on the relaxed mesh, h_d the shifted horizon and s
# the logistic function; v1, v2 the median velocities of the layers above and below.
# The target is the same smoothed field with the horizon at the true shift, sampled at
# the same centroids (a field fixed in space). The loss is the mean squared misfit over
# the two layers' triangles. Its gradient runs through the centroids (the vertices
# move with the horizon: `relax`'s derivative) and through h_d. The step size is fixed
# from the Gauss-Newton curvature at d = 0 (one JVP of the residuals), never from the
# answer.

# %%
tri = jnp.asarray(result.triangles)
layer = np.asarray(result.layer)
counted = jnp.asarray(np.isin(layer, (K - 1, K)))  # the layers above and below interface2
cx, cz = (jnp.asarray(ex.curves[K].points[:, i]) for i in range(2))
vp_t = mj.examples.load("model2").model  # the grid, to read the layers' velocities
cent0 = p0[np.asarray(tri)].mean(axis=1)
grid_v = vp_t.vp[np.clip((cent0[:, 1] / vp_t.spacing[1]).astype(int), 0, vp_t.shape[0] - 1),
                 np.clip((cent0[:, 0] / vp_t.spacing[0]).astype(int), 0, vp_t.shape[1] - 1)]
V1, V2 = float(np.median(grid_v[layer == K - 1])), float(np.median(grid_v[layer == K]))
W = 0.5 * scaleref * V1 / 1500.0  # half the element size at the interface (eq. 5-1)


def smoothed(cent, shift):
    h = jnp.interp(cent[:, 0], cx, cz + shift)
    return V1 + (V2 - V1) * jax.nn.sigmoid((cent[:, 1] - h) / W)


def residuals(d):
    cent = mesh_at(d)[tri].mean(axis=1)  # (m, 2) centroids of the relaxed mesh
    return jnp.where(counted, smoothed(cent, d) - smoothed(cent, D_TRUE), 0.0)


def loss(d):
    r = residuals(d)
    return jnp.sum(r**2) / jnp.sum(counted)


value_and_grad = jax.jit(jax.value_and_grad(loss))
_, j0 = jax.jvp(residuals, (jnp.asarray(0.0),), (jnp.asarray(1.0),))
step = 0.5 * float(jnp.sum(counted)) / float(jnp.sum(j0**2))  # 1 / (Gauss-Newton curvature of the loss)
h = 1e-3
fd = (float(loss(jnp.asarray(h))) - float(loss(jnp.asarray(-h)))) / (2 * h)
held = jax.grad(lambda d: jnp.sum(jnp.where(counted, smoothed(jnp.asarray(cent0), d)
                                                  - smoothed(jnp.asarray(cent0), D_TRUE), 0.0) ** 2) / jnp.sum(counted))
print(f"V1 {V1:.0f} m/s, V2 {V2:.0f} m/s, W {W:.1f} m; dL/dd at 0: relax {float(value_and_grad(0.0)[1]):.6e}, "
      f"finite difference {fd:.6e}; with the mesh held fixed {float(held(0.0)):.6e}")

# %%
d = jnp.asarray(0.0)
history = []
t0 = time.perf_counter()
for k in range(STEPS + 1):
    value, g = value_and_grad(d)
    history.append((float(d), float(value), float(g)))
    d = d - step * g
elapsed = time.perf_counter() - t0
d_hat = history[-1][0]
print(f"recovered shift {d_hat:.4f} m (true {D_TRUE} m), error {abs(d_hat - D_TRUE):.2e} m after {STEPS} steps; "
      f"loss {history[0][1]:.3e} -> {history[-1][1]:.3e}; {elapsed:.1f} s ({elapsed / (STEPS + 1):.2f} s a step: "
      "one relax solve and one adjoint CG solve, compiled)")

# %%
fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.2), gridspec_kw={"width_ratios": [2.2, 1]})
pc = ax.tripcolor(p0[:, 0], p0[:, 1], np.asarray(result.triangles), dp[:, 1], shading="gouraud", cmap="viridis",
                  vmin=min(0.0, dp[:, 1].min()), vmax=max(1.0, dp[:, 1].max()))
ax.triplot(p0[:, 0], p0[:, 1], np.asarray(result.triangles), lw=0.15, color="k", alpha=0.4)
for k, c in enumerate(ex.curves[1:], start=1):
    ax.plot(c.points[:, 0], c.points[:, 1], lw=1.2 if k == K else 0.6, color="w" if k == K else "0.8")
ax.set_aspect("equal")
ax.invert_yaxis()
ax.set(xlabel="x (m)", ylabel="z (m)", title="vertical velocity dz/dd of the vertices when interface2 moves down by d")
fig.colorbar(pc, ax=ax, shrink=0.8, label="dz / dd")
it = np.arange(len(history))
bx.semilogy(it, [abs(h_[0] - D_TRUE) for h_ in history], "o-", label="|d - d_true| (m)")
bx.semilogy(it, [h_[1] for h_ in history], "s-", label="loss ((m/s)^2)")
bx.set(xlabel="gradient-descent step", title=f"recovering a {D_TRUE:g} m shift through relax")
bx.legend()
fig.tight_layout()
if FIGURE:
    fig.savefig(FIGURE, dpi=110)
plt.show()

# %% [markdown]
# Reading the figure: the vertices on interface2 move with it (dz/dd = 1 up to their
# slide along the tilted horizon), those on the other horizons hardly at all, and the
# rest of the mesh re-balances smoothly between them (f1 and f2 are means over the
# whole mesh, so the response is global, not local). The descent converges linearly at
# the Gauss-Newton step; each step is one `relax` solve (Newton from the topology's
# minimiser) and one adjoint CG solve.
#
# What this toy shows and what it does not: the derivative through `relax` is right
# (it matches the finite difference of the whole loss), and descent through it
# recovers the shift. But the mesh's own part of this loss's gradient is small (compare
# the gradient with the mesh held fixed): the vertices follow the horizon, so the cells
# near it keep their place relative to it. A loss that measures the mesh itself (its
# quality, a time step, a misfit of cell-wise properties sampled on a fixed grid)
# depends on the vertices far more.
