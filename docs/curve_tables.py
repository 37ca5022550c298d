"""Print the README's rows for "Curves below the element size" and "Close curves and pinch-outs".

The zigzag under each `follow` mode (refine, smooth, off) and the bench's closing layer
(`benchmarks.bench_curves.closing_layer`) under `across` 0, 1 and 2, each scored by
`quality_report` against the velocity's size field. One run each (the refine row is
also in `benchmarks/RESULTS.md`, Real curves against Gmsh).

Run from the repository root: python docs/curve_tables.py
"""

import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository root: benchmarks

import meshopt_jax as mj  # noqa: E402
from benchmarks.bench_curves import _score, closing_layer  # noqa: E402


def zigzag_rows() -> None:
    ex = mj.examples.load("zigzag")
    field = mj.size_field(ex.model, scaleref=ex.scaleref)
    for follow in ("refine", "smooth", "off"):
        res = mj.mesh_model(ex.model, ex.curves, scaleref=ex.scaleref, options=mj.Options().replace(follow=follow))
        s = _score(res.mesh, ex, field)
        extra = ""
        if follow == "smooth":  # the distance to the smoothed curves the mesh follows
            rep = mj.quality_report(res.mesh, ex.model, list(res.curves), size=field)
            extra = " smoothed %.3f" % max(c["max"] for c in rep["curves"].values())
        print("zigzag", follow, "%d q min %.3f q mean %.3f teeth %.3f di %.3f dt %.2f ms status %s%s" % (
            s["triangles"], s["q_min"], s["q_mean"], s["fit"], s["di_min"], s["dt_ms"], res.status, extra), flush=True)


def closing_rows() -> None:
    cl = closing_layer()
    field = mj.size_field(cl.model, scaleref=cl.scaleref)
    for across in (0, 1, 2):
        res = mj.mesh_model(cl.model, cl.curves, scaleref=cl.scaleref, options=mj.Options().replace(across=across))
        rep = mj.quality_report(res.mesh, cl.model, cl.curves, size=field)
        fit = max(c["max"] for n, c in rep["curves"].items() if n != cl.domain.name)
        print("closing", across, "%d q min %.3f fit %.3f di %.3f dt_el %.1f ms dt_as %.1f ms %s" % (
            res.mesh.n_triangles, rep["q"]["min"], fit, rep["di_over_scl"]["min"],
            1e3 * rep["time_step"]["dt_element"], 1e3 * rep["time_step"]["dt_assembled"], res.status), flush=True)


if __name__ == "__main__":
    zigzag_rows()
    closing_rows()
