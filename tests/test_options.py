"""The grouped options: frozen, validated on construction, routed by flat name."""

import dataclasses

import numpy as np
import pytest

import meshopt_jax as mj


def test_replace_routes_each_flat_name_to_its_group_and_keeps_the_rest():
    base = mj.Options()
    new = base.replace(weights=(1, 2, 3), max_steps=7, max_rounds=2, snap=False, seed=np.int64(5), keep_meshes=True)
    assert new.energy.weights == (1.0, 2.0, 3.0) and new.solve.max_steps == 7
    assert new.stage2.max_rounds == 2 and new.polish.snap is False and new.initial.seed == 5 and new.keep_meshes
    # everything not named keeps its default, and the original is untouched (frozen)
    assert new.energy.gradient == base.energy.gradient and new.polish.polish_rounds == base.polish.polish_rounds
    assert base.energy.weights == mj.DEFAULT_WEIGHTS
    with pytest.raises(dataclasses.FrozenInstanceError):
        base.energy.weights = (0, 0, 0)


def test_options_are_hashable_and_equal_by_value():
    a, b = mj.Options().replace(max_steps=9), mj.Options().replace(max_steps=9)
    assert a == b and hash(a) == hash(b) and a != mj.Options()


def test_the_step_budget_default_depends_on_snapping():
    s = mj.SolveOptions()
    assert (s.steps(True), s.steps(False)) == (200, 400)
    assert mj.SolveOptions(max_steps=11).steps(True) == 11


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(foo=1), "unknown option 'foo'"),
        (dict(snap="no"), "snap must be True or False"),
        (dict(seed=1.5), "seed must be an integer >= 0"),
        (dict(seed=float("inf")), "seed must be an integer >= 0"),
        (dict(polish_rounds=float("nan")), "polish_rounds must be an integer >= 0"),
        (dict(max_steps=0), "max_steps must be an integer >= 1"),
        (dict(q_guard=0.0), "q_guard must be a finite number > 0"),
        (dict(flip_trade=(0.5, 0.8)), "flip_trade must be"),
        (dict(energy=mj.EnergyOptions(), weights=(1, 1, 1)), "either the group 'energy' or fields of it"),
    ],
)
def test_bad_values_are_refused_with_the_name(changes, message):
    with pytest.raises(mj.MeshoptError, match=message):
        mj.Options().replace(**changes)


def test_a_group_of_the_wrong_type_is_refused():
    with pytest.raises(mj.MeshoptError, match="options.energy must be a EnergyOptions"):
        mj.Options(energy=mj.SolveOptions())


def test_optimize_refuses_a_fixed_mask_of_the_wrong_shape(random_mesh):
    ex = mj.examples.load("model2")
    mesh = random_mesh(50, seed=0)
    with pytest.raises(mj.MeshoptError, match="fixed must be a"):
        mj.optimize(mesh, ex.model, ex.curves, scaleref=ex.scaleref, fixed=np.zeros(3, bool))
