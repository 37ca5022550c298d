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
# # The exact gradient of f3 against the thesis's partial one
#
# The thesis (section 5-2-3, eqs. 5-16 and 5-17) differentiates the curve-fit energy f3
# only through the polygon nodes that are mesh vertices: the points where a curve crosses
# a triangle edge are treated as constants, although they move with the edge's vertices.
# Chapter 6 reports that the triangles then degenerate unless the weights are chosen with
# care (figures 5-12 and 5-13). `meshopt_jax` differentiates f3 exactly (autodiff through
# the crossing points, `gradient="exact"`) and can reproduce the thesis's partial g3
# (`gradient="thesis"`). This notebook runs both on the thesis's experiments:
#
# * model 1 and model 2, model 2 with the weights (1, 15, 1.1) and (1, 15, 1) (figures 5-12, 5-13);
# * the zigzag topography with and without smoothing (figures 5-14, 5-15);
# * a scaleref sweep on model 2 (figure A-6);
# * the dense BFGS solver on coarser meshes, next to L-BFGS;
#
# and measures the gradient error itself (angle and relative norm of the thesis gradient
# against the exact one) along each run.
#
# All runs use `snap=False`, i.e. the thesis's result as it is (the conforming snap step
# of `mesh_model` is not in the thesis and would hide what the gradients did); one case is
# shown with `snap=True` at the end. Every number in the tables and in the conclusions is
# computed below; nothing is typed in by hand.
#
# **Committed outputs:** from a full run (`MESHOPT_NOTEBOOK_SMALL` unset) unless the
# parameter cell below prints `SMALL = True`. The test suite runs it with
# `MESHOPT_NOTEBOOK_SMALL=1`: coarser meshes (scaleref doubled) and fewer cases.

# %%
import os

SMALL = os.environ.get("MESHOPT_NOTEBOOK_SMALL") == "1"
COARSEN = 2.0 if SMALL else 1.0  # scaleref multiplier
DEGENERATE_Q = 0.3  # "nearly degenerate": radius ratio q below this
BFGS_COARSEN = 2.0  # BFGS is dense: its runs use scaleref * COARSEN * BFGS_COARSEN
SWEEP = (1.0, 2.0) if SMALL else (1.0, 1.4, 2.0, 2.8)  # model-2 scaleref multipliers (figure A-6)
RUN_ZIGZAG = not SMALL
RUN_SNAP = not SMALL
print(f"SMALL = {SMALL}: scaleref x {COARSEN}, sweep {SWEEP}, snap case: {RUN_SNAP}")

# %%
import time

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

import meshopt_jax as mj
from meshopt_jax import examples
from meshopt_jax._gradient_check import gradient_errors_along
from meshopt_jax._quality import triangle_quality

plt.rcParams["figure.dpi"] = 64

# %%
T_START = time.perf_counter()

# %% [markdown]
# ## Running the cases
#
# `run_case` builds the initial mesh, optimises it (stage 1: f1 + f2; stage 2: all
# three terms with the outer crossing loop), and collects: the quality report of the
# trimmed mesh, the minimum q and the number of triangles with q < 0.3, the curve-fit
# distances (in units of the local scl), the work done (function evaluations, wall time),
# and the gradient error (thesis against exact, of f3 alone and of the stage-2 total
# w1 f1 + w2 f2 + w3n f3) at every mesh the run stored (`keep_meshes=True`).

# %%
RESULTS = {}


def run_case(key, name, scaleref, gradient, weights=(1.0, 15.0, 1.0), solver="lbfgs", snap=False):
    ex = examples.load(name)
    size = mj.size_field(ex.model, scaleref=scaleref)
    t0 = time.perf_counter()
    # on_curves=False: the thesis's start (no vertices placed on the curves), so that
    # stage 2's f3 does all the fitting and the two gradients can show what they do.
    # follow="off": the velocity's size only, as in the thesis; "refine" would lower it near
    # the curves and, on a result that misses one, run the whole job again on a smaller
    # size (the refit), so the two gradients would end on different meshes.
    options = mj.Options().replace(weights=weights, solver=solver, gradient=gradient, snap=snap,
                                   keep_meshes=True, padding=ex.padding, on_curves=False, follow="off")
    res = mj.mesh_model(ex.model, ex.curves, scaleref=scaleref, options=options)
    wall = time.perf_counter() - t0
    rep = mj.quality_report(res.mesh, ex.model, ex.curves, size=size)
    qv = triangle_quality(res.mesh)["q"]
    t1 = time.perf_counter()
    err_f3 = gradient_errors_along(res.records, ex.curves)
    err_tot = gradient_errors_along(res.records, ex.curves, size, weights, of="total")
    t_err = time.perf_counter() - t1
    stage2 = [h for h in res.records if h.stage == "stage2"]
    curves = rep["curves"]
    RESULTS[key] = dict(
        key=key, name=name, scaleref=scaleref, gradient=gradient, weights=tuple(weights), solver=solver,
        snap=snap, result=res, example=ex, size=size, report=rep, q=qv,
        min_q=float(qv.min()), n_degenerate=int(np.sum(qv < DEGENERATE_Q)), n_triangles=res.mesh.n_triangles,
        f1=rep["f1"], f2=rep["f2"], f3=rep["f3"],
        fit_max=max(c["max"] for c in curves.values()),
        fit_mean=float(np.mean([c["mean"] for c in curves.values()])),
        fit_within=float(np.mean([c["frac_within_0.05"] for c in curves.values()])),
        evaluations=int(sum(h.evaluations for h in res.records)),
        stage2_evaluations=int(sum(h.evaluations for h in stage2)),
        stage2_rounds=len(stage2), stage2_s=float(sum(h.wall_s for h in stage2)),
        wall_s=wall, status=res.status, err_f3=err_f3, err_total=err_tot, err_s=t_err,
    )
    r = RESULTS[key]
    print(f"{key:>28}: {r['n_triangles']:5d} tri, min q {r['min_q']:.3f}, q<{DEGENERATE_Q}: {r['n_degenerate']:3d}, "
          f"f3 {r['f3']:.3g}, fit max {r['fit_max']:.3f} scl, {r['evaluations']} evals, {wall:.1f} s "
          f"(+{t_err:.1f} s gradient check), {res.status}")
    return r


def pair(prefix, name, scaleref, **kw):
    """Both gradient modes of one case; returns (exact, thesis)."""
    return tuple(run_case(f"{prefix}/{g}", name, scaleref, g, **kw) for g in ("exact", "thesis"))


SR1 = examples.load("model1").scaleref * COARSEN
SR2 = examples.load("model2").scaleref * COARSEN
CASES = {}  # case label -> (exact key, thesis key)

CASES["model1"] = tuple(r["key"] for r in pair("model1", "model1", SR1))
CASES["model2 w3=1"] = tuple(r["key"] for r in pair("model2 w3=1", "model2", SR2, weights=(1, 15, 1)))
CASES["model2 w3=1.1"] = tuple(r["key"] for r in pair("model2 w3=1.1", "model2", SR2, weights=(1, 15, 1.1)))
if RUN_ZIGZAG:
    for zname in ("zigzag", "zigzag_smooth"):
        CASES[zname] = tuple(r["key"] for r in pair(zname, zname, examples.load(zname).scaleref * COARSEN))
SWEEP_CASES = {1.0: "model2 w3=1"}
for m in SWEEP[1:]:
    label = f"model2 scaleref x{m:g}"
    CASES[label] = tuple(r["key"] for r in pair(label, "model2", SR2 * m))
    SWEEP_CASES[m] = label
BFGS_CASES = {}
for label, name, sr in (("model1", "model1", SR1), ("model2 w3=1", "model2", SR2)):
    if SMALL and name == "model2":
        continue
    blabel = f"{label} BFGS"
    srb = sr * BFGS_COARSEN
    CASES[blabel] = tuple(r["key"] for r in pair(blabel, name, srb, solver="bfgs"))
    # the same coarse mesh with L-BFGS, for a like-for-like solver comparison (full run only)
    llabel = None if SMALL else f"{label} L-BFGS (BFGS size)"
    if name == "model2" and BFGS_COARSEN in SWEEP_CASES:
        llabel = SWEEP_CASES[BFGS_COARSEN]  # the sweep already ran L-BFGS at this size
    elif llabel:
        CASES[llabel] = tuple(r["key"] for r in pair(llabel, name, srb))
    BFGS_CASES[label] = (blabel, llabel)
print(f"{len(RESULTS)} runs in {time.perf_counter() - T_START:.0f} s")

# %% [markdown]
# ## Energy against function evaluations
#
# The total w1 f1 + w2 f2 + w3n f3 (solver units) and f3 alone, per function evaluation,
# the inner solves one after another (stage 1, then the stage-2 rounds, separated by the
# vertical lines of the exact run). Stage 1 does not involve f3, so both modes start
# stage 2 from the same mesh with the same w3n.

# %%
def series(res, key):
    xs, ys, bounds, n = [], [], [], 0
    for h in res.records:
        v = np.asarray(getattr(h, key), float)
        xs.append(n + np.arange(1, len(v) + 1))
        ys.append(v)
        n += len(v)
        bounds.append(n)
    return np.concatenate(xs), np.concatenate(ys), bounds[:-1]


def plot_energy(label):
    ke, kt = CASES[label]
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.2))
    for k, style in ((ke, "-"), (kt, "--")):
        r = RESULTS[k]
        for ax, f in zip(axes, ("total", "f3")):
            x, y, b = series(r["result"], f)
            y = np.where(np.isfinite(y), y, np.nan)
            if f == "f3":
                keep = x > (b[0] if b else 0)  # f3 is only evaluated from stage 2 on
                x, y = x[keep], y[keep]
            ax.plot(x, y, style, label=r["gradient"])
            if k == ke:
                for xb in b:
                    ax.axvline(xb, color="0.7", ls=":", lw=0.8)
            ax.set_yscale("log")
            ax.set_xlabel("function evaluations")
            ax.set_ylabel(f)
        mj.plot_history(r["result"].records, ax=axes[2]) if k == ke else None
    axes[0].legend()
    axes[2].set_title("exact run: f1, f2, f3 by stage", fontsize="small")
    fig.suptitle(label)
    plt.show()


for label in CASES:
    plot_energy(label)

# %% [markdown]
# ## Final meshes side by side
#
# The trimmed meshes coloured by the radius ratio q (dark: poor triangles), exact gradient
# on the left, thesis gradient on the right.

# %%
def plot_meshes(label, color_by="q"):
    ke, kt = CASES[label]
    re, rt = RESULTS[ke], RESULTS[kt]
    axes = mj.plot_comparison({"exact": re["result"], "thesis": rt["result"]}, re["example"].model,
                              re["example"].curves, color_by=color_by, size=re["size"])
    for ax, r in zip(axes, (re, rt)):
        ax.set_title(f"{label}, {r['gradient']}: min q {r['min_q']:.2f}, {r['n_degenerate']} with q < {DEGENERATE_Q}",
                     fontsize="small")
    plt.show()


for label in CASES:
    plot_meshes(label)

# %% [markdown]
# A closer look at the top of model 2 with the weights (1, 15, 1.1), where the thesis
# observed the worst triangles (figure 5-12).

# %%
def zoom(label, box=(1000.0, 2000.0, 250.0, 1500.0)):
    ke, kt = CASES[label]
    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    for ax, k in zip(axes, (ke, kt)):
        r = RESULTS[k]
        mj.plot_mesh(r["result"].mesh, None, r["example"].curves, color_by="q", ax=ax)
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[3], box[2])
        ax.set_title(f"{label}, {r['gradient']}", fontsize="small")
    plt.show()


zoom("model2 w3=1.1")

# %% [markdown]
# ## q and di / scl histograms

# %%
def plot_hists(label):
    ke, kt = CASES[label]
    fig, axes = plt.subplots(1, 4, figsize=(16, 2.8))
    for i, k in enumerate((ke, kt)):
        r = RESULTS[k]
        mj.plot_histograms(r["result"].mesh, r["size"], axes=axes[2 * i : 2 * i + 2])
        axes[2 * i].set_title(f"{r['gradient']}: q, " + axes[2 * i].get_title(), fontsize="small")
        axes[2 * i + 1].set_title(f"{r['gradient']}: di/scl, " + axes[2 * i + 1].get_title(), fontsize="small")
    fig.suptitle(label)
    plt.show()


for label in CASES:
    plot_hists(label)

# %% [markdown]
# ## The gradient error along the run
#
# At every mesh stored after an inner solve (the end of stage 1, then the end of each
# stage-2 round), the angle between the thesis gradient and the exact one, and
# |g_thesis - g_exact| / |g_exact|: of f3 alone (solid) and of the stage-2 total (dashed),
# evaluated on the meshes of the exact run (blue) and of the thesis run (orange).

# %%
def plot_errors(labels):
    fig, axes = plt.subplots(len(labels), 2, figsize=(12, 2.6 * len(labels)), squeeze=False)
    for row, label in zip(axes, labels):
        for k, color in zip(CASES[label], ("C0", "C1")):
            r = RESULTS[k]
            for errs, style in ((r["err_f3"], "o-"), (r["err_total"], "s--")):
                x = [e["evaluations"] for e in errs]
                row[0].plot(x, [e["angle_deg"] for e in errs], style, color=color, ms=4,
                            label=f"{r['gradient']} run, {'f3' if errs is r['err_f3'] else 'total'}")
                row[1].plot(x, [e["relative_norm"] for e in errs], style, color=color, ms=4)
        row[0].set_ylabel("angle (deg)")
        row[1].set_ylabel("relative norm")
        row[0].set_title(label, fontsize="small")
        row[1].set_yscale("log")
    axes[0][0].legend(fontsize="x-small")
    for ax in axes[-1]:
        ax.set_xlabel("function evaluations (cumulative)")
    plt.tight_layout()
    plt.show()


plot_errors([lb for lb in CASES if "BFGS" not in lb])

# %% [markdown]
# ## Summary table

# %%
def final_err(r, which="err_f3"):
    e = [x for x in r[which] if x["stage"] == "stage2"] or r[which]
    return e[-1] if e else {"angle_deg": np.nan, "relative_norm": np.nan}


def mean_err(r, which="err_f3"):
    e = r[which]
    return float(np.nanmean([x["angle_deg"] for x in e])), float(np.nanmean([x["relative_norm"] for x in e]))


HEAD = ("case", "grad", "solver", "tri", "f1", "f2", "f3", "fit max/scl", "fit mean/scl", "min q",
        f"q<{DEGENERATE_Q}", "evals (st.2)", "rounds", "st.2 s", "angle f3 (deg)", "rel f3", "angle total (deg)")
rows = []
for label, keys in CASES.items():
    for k in keys:
        r = RESULTS[k]
        ef, et = final_err(r), final_err(r, "err_total")
        rows.append((label, r["gradient"], r["solver"], r["n_triangles"], f"{r['f1']:.3f}", f"{r['f2']:.3f}",
                     f"{r['f3']:.3g}", f"{r['fit_max']:.3f}", f"{r['fit_mean']:.4f}", f"{r['min_q']:.3f}",
                     r["n_degenerate"], f"{r['evaluations']} ({r['stage2_evaluations']})", r["stage2_rounds"],
                     f"{r['stage2_s']:.1f}", f"{ef['angle_deg']:.1f}", f"{ef['relative_norm']:.2f}",
                     f"{et['angle_deg']:.1f}"))
table = "| " + " | ".join(HEAD) + " |\n|" + "---|" * len(HEAD) + "\n"
table += "\n".join("| " + " | ".join(str(c) for c in row) + " |" for row in rows)
display(Markdown(table))
display(Markdown("f1, f2, f3 of the trimmed mesh (f3 in m^4); fit distances over all curves, in units of "
                 "the local scl; the gradient errors at the final stage-2 mesh of each run."))

# %% [markdown]
# ### The scaleref sweep (figure A-6)

# %%
fig, axes = plt.subplots(1, 4, figsize=(16, 3))
for g, style in (("exact", "o-"), ("thesis", "s--")):
    ms = sorted(SWEEP_CASES)
    rs = [RESULTS[CASES[SWEEP_CASES[m]][0 if g == "exact" else 1]] for m in ms]
    srs = [r["scaleref"] for r in rs]
    for ax, key, lab in zip(axes, ("fit_max", "min_q", "n_degenerate", "f2"),
                            ("fit max / scl", "min q", f"triangles with q < {DEGENERATE_Q}", "f2")):
        ax.plot(srs, [r[key] for r in rs], style, label=g)
        ax.set_xlabel("scaleref (m)")
        ax.set_ylabel(lab)
axes[0].legend()
plt.tight_layout()
plt.show()

# %% [markdown]
# ### With snapping (not in the thesis)
#
# `snap=True` moves the vertices along each curve onto it and re-solves f1 + f2 with
# them sliding along the curves; the table gives the fit before and after, for each
# gradient stage 2 used.

# %%
if RUN_SNAP:
    snap_pair = pair("model2 w3=1.1 snap", "model2", SR2, weights=(1, 15, 1.1), snap=True)
    snap_table = "| grad | fit max/scl before snap | fit max/scl | min q | q<0.3 | f2 |\n|---|---|---|---|---|---|\n"
    for r in snap_pair:
        snap_table += (f"| {r['gradient']} | {r['result'].fit_before_snap:.3f} | {r['fit_max']:.2e} | "
                       f"{r['min_q']:.3f} | {r['n_degenerate']} | {r['f2']:.3f} |\n")
    display(Markdown(snap_table))
    CASES["model2 w3=1.1 snap"] = tuple(r["key"] for r in snap_pair)
    plot_meshes("model2 w3=1.1 snap")
else:
    print("snap case skipped (SMALL)")

# %% [markdown]
# ## Conclusions
#
# Written from the numbers above.

# %%
main = [lb for lb in CASES if "snap" not in lb]


def cmp(label, key):
    ke, kt = CASES[label]
    return RESULTS[ke][key], RESULTS[kt][key]


lower_f3 = [lb for lb in main if cmp(lb, "f3")[0] < cmp(lb, "f3")[1]]
better_fit = [lb for lb in main if cmp(lb, "fit_max")[0] < cmp(lb, "fit_max")[1]]
better_minq = [lb for lb in main if cmp(lb, "min_q")[0] > cmp(lb, "min_q")[1]]
fewer_deg = [lb for lb in main if cmp(lb, "n_degenerate")[0] < cmp(lb, "n_degenerate")[1]]
more_deg = [lb for lb in main if cmp(lb, "n_degenerate")[0] > cmp(lb, "n_degenerate")[1]]
ev_ratio = np.array([cmp(lb, "stage2_evaluations")[0] / max(cmp(lb, "stage2_evaluations")[1], 1) for lb in main])
t_ratio = np.array([cmp(lb, "stage2_s")[0] / max(cmp(lb, "stage2_s")[1], 1e-9) for lb in main])
ang_all = np.array([e["angle_deg"] for lb in main for k in CASES[lb] for e in RESULTS[k]["err_f3"]])
rel_all = np.array([e["relative_norm"] for lb in main for k in CASES[lb] for e in RESULTS[k]["err_f3"]])
ang_tot = np.array([e["angle_deg"] for lb in main for k in CASES[lb] for e in RESULTS[k]["err_total"]])


def names(xs):
    return ", ".join(xs) if xs else "none"


w11, w1 = CASES["model2 w3=1.1"], CASES["model2 w3=1"]
text = f"""
**Gradient error.** Over the {len(ang_all)} stored meshes of the {len(main)} case pairs, the thesis's
g3 is {np.nanmin(ang_all):.0f} to {np.nanmax(ang_all):.0f} degrees (median {np.nanmedian(ang_all):.0f}) away
from the exact gradient of f3, with a relative error |g_t - g_e| / |g_e| of {np.nanmin(rel_all):.2f} to
{np.nanmax(rel_all):.2f} (median {np.nanmedian(rel_all):.2f}): the dropped part (the crossing points moving with
the edge vertices) is not a small correction. In the stage-2 total, where f1 and f2 are the same in both modes,
the angle is {np.nanmedian(ang_tot):.0f} degrees (median; range {np.nanmin(ang_tot):.0f} to {np.nanmax(ang_tot):.0f}).

**f3 and curve fit.** The exact gradient reached the lower final f3 in {len(lower_f3)} of {len(main)} cases
({names(lower_f3)}), and the smaller maximum curve distance in {len(better_fit)} of {len(main)}
({names(better_fit)}).

**Shapes.** The exact gradient gave the larger minimum q in {len(better_minq)} of {len(main)} cases
({names(better_minq)}); fewer triangles with q < {DEGENERATE_Q} in {len(fewer_deg)} ({names(fewer_deg)}),
more in {len(more_deg)} ({names(more_deg)}). In total over all cases: {sum(cmp(lb, 'n_degenerate')[0] for lb in main)}
nearly degenerate triangles with the exact gradient, {sum(cmp(lb, 'n_degenerate')[1] for lb in main)} with the thesis's.

**Cost.** Stage 2 with the exact gradient used {np.median(ev_ratio):.2f} times the function evaluations of the
thesis mode (median over cases; range {ev_ratio.min():.2f} to {ev_ratio.max():.2f}) and {np.median(t_ratio):.2f}
times its stage-2 wall time (range {t_ratio.min():.2f} to {t_ratio.max():.2f}; wall times include compilations).

**Weights (figures 5-12, 5-13).** Model 2 with w3 = 1.1 against w3 = 1: exact gradient min q
{RESULTS[w11[0]]['min_q']:.3f} vs {RESULTS[w1[0]]['min_q']:.3f}, {RESULTS[w11[0]]['n_degenerate']} vs
{RESULTS[w1[0]]['n_degenerate']} triangles with q < {DEGENERATE_Q}, fit max {RESULTS[w11[0]]['fit_max']:.3f} vs
{RESULTS[w1[0]]['fit_max']:.3f} scl; thesis gradient min q {RESULTS[w11[1]]['min_q']:.3f} vs
{RESULTS[w1[1]]['min_q']:.3f}, {RESULTS[w11[1]]['n_degenerate']} vs {RESULTS[w1[1]]['n_degenerate']} triangles with
q < {DEGENERATE_Q}, fit max {RESULTS[w11[1]]['fit_max']:.3f} vs {RESULTS[w1[1]]['fit_max']:.3f} scl.
Changing w3 by 10 % changed the exact run's min q by {abs(RESULTS[w11[0]]['min_q'] - RESULTS[w1[0]]['min_q']):.3f}
and the thesis run's by {abs(RESULTS[w11[1]]['min_q'] - RESULTS[w1[1]]['min_q']):.3f}.
"""
if RUN_ZIGZAG:
    z, zs = CASES["zigzag"], CASES["zigzag_smooth"]
    text += f"""
**Zigzag (figures 5-14, 5-15).** Maximum distance of the topography from the mesh: unsmoothed
{RESULTS[z[0]]['fit_max']:.3f} (exact) / {RESULTS[z[1]]['fit_max']:.3f} (thesis) scl, smoothed
{RESULTS[zs[0]]['fit_max']:.3f} / {RESULTS[zs[1]]['fit_max']:.3f} scl (distances to the curve each mesh was fitted
to); min q {RESULTS[z[0]]['min_q']:.3f} / {RESULTS[z[1]]['min_q']:.3f} unsmoothed, {RESULTS[zs[0]]['min_q']:.3f} /
{RESULTS[zs[1]]['min_q']:.3f} smoothed.
"""
ms = sorted(SWEEP_CASES)
sw = [CASES[SWEEP_CASES[m]] for m in ms]
text += f"""
**scaleref (figure A-6).** Model 2 at scaleref {', '.join(f"{RESULTS[k[0]]['scaleref']:g}" for k in sw)} m: min q
{', '.join(f"{RESULTS[k[0]]['min_q']:.3f}" for k in sw)} (exact), {', '.join(f"{RESULTS[k[1]]['min_q']:.3f}" for k in sw)}
(thesis); fit max {', '.join(f"{RESULTS[k[0]]['fit_max']:.3f}" for k in sw)} (exact),
{', '.join(f"{RESULTS[k[1]]['fit_max']:.3f}" for k in sw)} (thesis) scl.
"""
for label, (blabel, llabel) in BFGS_CASES.items():
    runs = [("BFGS", CASES[blabel])] + ([("L-BFGS", CASES[llabel])] if llabel else [])
    b = CASES[blabel]
    parts = "; ".join(
        f"{sv}: final f3 {RESULTS[k[0]]['f3']:.3g} / {RESULTS[k[1]]['f3']:.3g}, min q {RESULTS[k[0]]['min_q']:.3f} / "
        f"{RESULTS[k[1]]['min_q']:.3f}, stage-2 evaluations {RESULTS[k[0]]['stage2_evaluations']} / "
        f"{RESULTS[k[1]]['stage2_evaluations']}, stage-2 time {RESULTS[k[0]]['stage2_s']:.1f} / {RESULTS[k[1]]['stage2_s']:.1f} s"
        for sv, k in runs)
    text += f"""
**Solvers ({label}, scaleref {RESULTS[b[0]]['scaleref']:g} m; exact / thesis).** {parts}.
"""
solves = [h for r in RESULTS.values() for h in r["result"].records]
at_budget = sum(h.result in (mj.RESULTS.max_steps_reached, mj.RESULTS.nonlinear_max_steps_reached) for h in solves)
if RUN_SNAP:
    text += "\n**Snapping.** Largest distance from the curves after snapping: " + ", ".join(
        f"{r['fit_max']:.3f} scl ({r['gradient']})" for r in snap_pair) + ".\n"
text += f"""
Runs whose status is not ok: {names([k for k, r in RESULTS.items() if r['status'] != 'ok'])}.
Inner solves that ran to their step budget: {at_budget} of {len(solves)}; the others ended
{', '.join(sorted({h.result.value for h in solves if not h.result.value.endswith('max_steps_reached')}))}.
Total time of this notebook: {time.perf_counter() - T_START:.0f} s for {len(RESULTS)} runs.
"""
display(Markdown(text))
