"""The public surface: the flat ``meshopt_jax`` namespace is all there is.

Every name in ``__all__`` imports; nothing private leaks into it or into ``dir()``;
every implementation module is private (``_name.py``). The one public submodule is
``examples`` (the built-in models, ``mj.examples.load``); an explicitly semi-public
``internal`` module, if one is added, is the only other exception.
"""

import importlib
import inspect
import pkgutil
import types
from pathlib import Path

import meshopt_jax

#: public names that are modules, on purpose
PUBLIC_SUBMODULES = {"examples"}
#: implementation modules allowed without a leading underscore
SEMI_PUBLIC_MODULES = {"internal"}

PACKAGE = Path(meshopt_jax.__file__).parent


def test_every_name_in_all_imports():
    assert len(set(meshopt_jax.__all__)) == len(meshopt_jax.__all__), "duplicates in __all__"
    for name in meshopt_jax.__all__:
        assert hasattr(meshopt_jax, name), name
    namespace = {}
    exec("from meshopt_jax import *", namespace)
    assert set(meshopt_jax.__all__) <= set(namespace)


def test_all_holds_no_private_name():
    assert [n for n in meshopt_jax.__all__ if n.startswith("_")] == []


def test_dir_holds_no_private_name_but_the_private_submodules():
    # Importing meshopt_jax._x sets the attribute _x on the package: those are allowed,
    # any other private name is a leak.
    leaks = []
    for name in dir(meshopt_jax):
        if name.startswith("__") and name.endswith("__"):
            continue
        obj = getattr(meshopt_jax, name)
        if name.startswith("_"):
            if not (isinstance(obj, types.ModuleType) and obj.__name__ == f"meshopt_jax.{name}"):
                leaks.append(name)
    assert leaks == []


def test_public_names_are_all_and_the_public_submodules():
    public = {n for n in dir(meshopt_jax) if not n.startswith("_")}
    assert public - set(meshopt_jax.__all__) <= SEMI_PUBLIC_MODULES, "public names missing from __all__"
    modules = {n for n in public if isinstance(getattr(meshopt_jax, n), types.ModuleType)}
    assert modules <= PUBLIC_SUBMODULES | SEMI_PUBLIC_MODULES
    assert PUBLIC_SUBMODULES <= set(meshopt_jax.__all__)


def test_public_objects_are_defined_in_the_package():
    # Nothing re-exported from a dependency by accident (numpy, jax, ...).
    for name in meshopt_jax.__all__:
        obj = getattr(meshopt_jax, name)
        if isinstance(obj, types.ModuleType):
            assert obj.__name__.startswith("meshopt_jax."), name
        elif inspect.isclass(obj) or inspect.isfunction(obj):
            assert obj.__module__.startswith("meshopt_jax"), (name, obj.__module__)


def test_every_implementation_module_is_private():
    public = []
    for info in pkgutil.iter_modules([str(PACKAGE)]):
        if not info.name.startswith("_") and info.name not in SEMI_PUBLIC_MODULES:
            public.append(info.name)
    assert public == [], f"implementation modules must be private (_name.py): {public}"
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        for part in rel.with_suffix("").parts:
            assert part.startswith("_") or part in SEMI_PUBLIC_MODULES, rel


def test_private_modules_import_on_their_own():
    for info in pkgutil.walk_packages([str(PACKAGE)], prefix="meshopt_jax."):
        importlib.import_module(info.name)


def test_the_package_error_is_a_value_error():
    assert issubclass(meshopt_jax.MeshoptError, ValueError)
    assert meshopt_jax.MeshoptError.__module__ == "meshopt_jax._errors"


def test_curves_from_velocity_is_public():
    # issue 20 item 4: interfaces from the velocity model, in the flat namespace
    for name in ("curves_from_velocity", "jump_levels"):
        assert name in meshopt_jax.__all__
        assert getattr(meshopt_jax, name).__module__ == "meshopt_jax._contours"


def test_the_assembled_time_step_is_public():
    # issue 21: the sharp time step of the assembled P1 operator, beside quality_report
    assert {"TimeStep", "stable_time_step"} <= set(meshopt_jax.__all__)
    assert meshopt_jax.stable_time_step.__module__ == "meshopt_jax._operator"
    assert meshopt_jax.TimeStep.__dataclass_params__.frozen
