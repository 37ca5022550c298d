"""The package's shape (issue 17), read with ``ast``: every module in meshopt_jax/ at most
450 lines, every function at most 80, every public function at most 10 parameters, and
no module using another module's private names."""

import ast
from pathlib import Path

import meshopt_jax

PACKAGE = Path(meshopt_jax.__file__).parent
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 80
MAX_PUBLIC_PARAMETERS = 10



def _modules():
    """(dotted name relative to the package, path, tree) of every module."""
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        yield ".".join(rel.parts), path, ast.parse(path.read_text(), filename=str(path))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _functions(tree):
    """(qualified name, node, is_public) of every function, methods and nested ones included.
    Public: not underscored, at module level or a method (or ``__init__``) of a public class."""

    def visit(node, prefix, public_scope):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = f"{prefix}{child.name}"
                is_public = public_scope and (not child.name.startswith("_") or child.name == "__init__")
                yield name, child, is_public
                yield from visit(child, f"{name}.", False)  # nested functions are never public
            elif isinstance(child, ast.ClassDef):
                yield from visit(child, f"{prefix}{child.name}.", public_scope and not child.name.startswith("_"))
            else:
                yield from visit(child, prefix, public_scope)

    yield from visit(tree, "", True)


def test_modules_are_short():
    long = {name: len(path.read_text().splitlines()) for name, path, _ in _modules()}
    assert {k: n for k, n in long.items() if n > MAX_MODULE_LINES} == {}


def test_functions_are_short():
    long = {}
    for mod, _, tree in _modules():
        for name, node, _ in _functions(tree):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                long[f"{mod}.{name}"] = n
    assert long == {}


def _parameters(node) -> list[str]:
    a = node.args
    names = [p.arg for p in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
    names += [p.arg for p in (a.vararg, a.kwarg) if p is not None]
    return names[1:] if names[:1] in (["self"], ["cls"]) else names


def test_public_functions_take_at_most_ten_parameters():
    many = {}
    for mod, _, tree in _modules():
        for name, node, public in _functions(tree):
            if public and len(_parameters(node)) > MAX_PUBLIC_PARAMETERS:
                many[f"{mod}.{name}"] = len(_parameters(node))
    assert many == {}


def _is_module(package_dir: Path, dotted: str) -> bool:
    path = package_dir.joinpath(*dotted.split("."))
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def _sibling_aliases(tree, here: Path):
    """Names bound to a module of the package by this module's imports, and the
    ``from ._x import _name`` imports of private names (not modules)."""
    aliases, bad = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("meshopt_jax.") and a.asname:
                    aliases.add(a.asname)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.parent
                for _ in range(node.level - 1):
                    base = base.parent
                rel = (node.module or "").split(".") if node.module else []
            elif node.module and (node.module == "meshopt_jax" or node.module.startswith("meshopt_jax.")):
                base, rel = PACKAGE, node.module.split(".")[1:]
            else:
                continue
            for a in node.names:
                dotted = ".".join([*rel, a.name])
                if _is_module(base, dotted):
                    aliases.add(a.asname or a.name)
                elif _private(a.name):
                    bad.append(f"from {'.' * node.level}{node.module or ''} import {a.name}")
    return aliases, bad


def test_no_module_uses_another_modules_private_names():
    bad = []
    for mod, path, tree in _modules():
        aliases, imports = _sibling_aliases(tree, path)
        bad += [f"{mod}: {imp}" for imp in imports]
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases):
                bad.append(f"{mod}:{node.lineno}: {node.value.id}.{node.attr}")
    assert bad == []


def test_the_checks_see_what_they_should():
    # The walkers on a small module, so that a check passing means what it says.
    src = (
        "from . import _mesh as mesh\nfrom ._x import _hidden\nimport meshopt_jax._y as y\n"
        "def public(a, b, c, d, e, f, g, h, i, j, k):\n    def inner(*args, **kw):\n        pass\n"
        "    return mesh._cache, y._z, mesh.ok\n"
        "class C:\n    def method(self, a):\n        pass\n    def _private(self, *a):\n        pass\n"
    )
    tree = ast.parse(src)
    found = {name: public for name, _, public in _functions(tree)}
    assert found == {"public": True, "public.inner": False, "C.method": True, "C._private": False}
    nodes = {name: node for name, node, _ in _functions(tree)}
    assert len(_parameters(nodes["public"])) == 11 and _parameters(nodes["C.method"]) == ["a"]
    aliases, imports = _sibling_aliases(tree, PACKAGE / "_probe.py")
    assert {"mesh", "y"} <= aliases and imports == ["from ._x import _hidden"]
