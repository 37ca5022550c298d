"""Property-based end to end (issue 22 item 6): random layered models with random open
interfaces and a random topography, each meshed coarsely with few steps. Every run gives
either a valid mesh (no inverted triangle, every curve within FIT_TOLERANCE scl of the
mesh edges by `quality_report`) or a `MeshoptError`, never another exception.

Bounded: MAX_EXAMPLES cases of 260 to 1,100 triangles, 40 steps a solve, one polish
round, no shrinking (about 9 s a case on 2 cores, 51 s in all)."""

import jax
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, given, settings, strategies as st  # noqa: E402

import meshopt_jax as mj  # noqa: E402
from meshopt_jax._mesh import radius_ratios_host  # noqa: E402
from meshopt_jax._boundary_check import boundary_check  # noqa: E402

jax.config.update("jax_enable_x64", True)

MAX_EXAMPLES = 6
#: the largest curve-to-mesh distance accepted, in units of scl. With 40 steps a solve and
#: one polish round, 12 drawn cases gave at most 0.025 scl on the interfaces and 0.16 on
#: one domain curve (1061 triangles; 0.007 or less on the other 11), hence 0.2
FIT_TOLERANCE = 0.2
WIDTH, DX = 1200.0, 10.0
#: the largest element is scaleref 32 x 3000 / 1500 = 64 m; curves stay 2 x that apart
MIN_GAP, AMPLITUDE = 130.0, 30.0


@st.composite
def layered_problems(draw):
    """(model, curves, scaleref): 2-4 layers of random thicknesses and velocities, an open
    smooth interface across the model at each layer boundary, a smooth random topography
    on top of a rectangle. Neighbouring curves stay at least MIN_GAP apart (about two of
    the largest elements): closer than one element, two curves cannot both lie on edges
    (an interface 60 m under the topography at scl 50 m was 0.3 and the domain 0.6 scl off)."""
    n_layers = draw(st.integers(2, 4))
    speeds = draw(st.lists(st.floats(1500.0, 3000.0), min_size=n_layers, max_size=n_layers))
    scaleref = draw(st.floats(20.0, 32.0))
    x = np.linspace(0.0, WIDTH, 25)
    top_amp = draw(st.floats(0.0, AMPLITUDE))
    top = np.c_[x, 2 * AMPLITUDE + top_amp * np.sin(2 * np.pi * x / WIDTH + draw(st.floats(0.0, 6.28)))]
    z0, interfaces = 2 * AMPLITUDE, []
    for k in range(n_layers - 1):
        z0 += draw(st.floats(MIN_GAP + 2 * AMPLITUDE, MIN_GAP + 4 * AMPLITUDE))
        amp, phase, waves = draw(st.floats(0.0, AMPLITUDE)), draw(st.floats(0.0, 2 * np.pi)), draw(st.integers(1, 3))
        interfaces.append(mj.Curve(np.c_[x, z0 + amp * np.sin(waves * np.pi * x / WIDTH + phase)], name=f"i{k}"))
    bottom = z0 + MIN_GAP + 2 * AMPLITUDE
    domain = mj.Curve(np.vstack([top, [[WIDTH, bottom], [0.0, bottom]]]), closed=True, name="domain")
    # the velocity grid: each node takes the velocity of the layer it lies in
    gx, gz = np.arange(0.0, WIDTH + DX / 2, DX), np.arange(0.0, bottom + 2 * DX, DX)
    vp = np.full((len(gz), len(gx)), speeds[0])
    for c, v in zip(interfaces, speeds[1:]):
        vp[gz[:, None] > np.interp(gx, c.points[:, 0], c.points[:, 1])[None, :]] = v
    return mj.VelocityModel.from_array(vp, spacing=(DX, DX)), [domain, *interfaces], scaleref


@pytest.mark.slow
@settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, phases=(Phase.generate,),
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(layered_problems())
def test_a_random_layered_model_gives_a_valid_mesh_or_our_error(problem):
    model, curves, scaleref = problem
    options = mj.Options().replace(max_steps=40, polish_rounds=1)
    try:
        result = mj.mesh_model(model, curves, scaleref=scaleref, options=options)
    except mj.MeshoptError:
        return  # a clear refusal is an allowed outcome; any other exception fails the test
    mesh = result.mesh
    assert mesh.n_triangles >= 10
    assert (radius_ratios_host(mesh.points, mesh.triangles) > 0).all(), "an inverted triangle"
    report = mj.quality_report(mesh, model, result.curves or curves, scaleref=scaleref)
    fits = {name: d["max"] for name, d in report["curves"].items()}
    assert len(fits) == len(curves)
    assert max(fits.values()) <= FIT_TOLERANCE, fits
    # issue 20: no vertex outside the domain curve, no boundary vertex with one triangle
    # but at a corner sharper than 100 degrees (`boundary_check`)
    edge = boundary_check(mesh, curves[0])
    assert edge["outside"] == 0 and edge["single"] == 0, edge
