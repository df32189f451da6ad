"""The layout rules a new engineer can rely on: what two modules share is public, so no module
of the project imports a ``_`` name from another one (tests excepted), directly or as an
attribute of an imported module or of an object (``session._lock``): only ``self`` and ``cls``
reach private names, and a module may reach the private attributes it defines itself (a
function beside its class). Third-party modules' own names (``os._exit``) are theirs to
document; a line that must reach a library's internals says so with the comment
``# third-party internals``."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("graph", "nodes", "studio", "bench", "docs", "blender")
TOP = {"cli"} | set(PACKAGES)


def _sources():
    yield ROOT / "cli.py"
    for pkg in PACKAGES:
        if (ROOT / pkg).is_dir():
            yield from sorted((ROOT / pkg).rglob("*.py"))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _module_of(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(path: pathlib.Path, node: ast.ImportFrom) -> str:
    """The absolute module name an ``ImportFrom`` reads from."""
    if not node.level:
        return node.module or ""
    package = _module_of(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def private_imports(path: pathlib.Path) -> list[str]:
    """Every ``_`` name ``path`` takes from another module of the project."""
    tree = ast.parse(path.read_text(), str(path))
    own = _module_of(path)
    external: set[str] = set()  # names bound by importing a module outside the project
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            source = _resolve(path, node)
            if source.split(".")[0] not in TOP:
                external.update(alias.asname or alias.name for alias in node.names)
                continue
            for alias in node.names:
                if _private(alias.name) and source != own:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: "
                                 f"from {source} import {alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] not in TOP:
                    external.add(alias.asname or alias.name.split(".")[0])
    lines = path.read_text().splitlines()
    own_attrs = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                 and isinstance(n.ctx, ast.Store) and _private(n.attr)}
    own_attrs |= {t.id for n in ast.walk(tree) if isinstance(n, ast.ClassDef)
                  for t in ast.walk(n) if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store)
                  and _private(t.id)}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and _private(node.attr)
                and isinstance(node.value, ast.Name)
                and node.value.id not in external | {"self", "cls"}
                and node.attr not in own_attrs
                and "# third-party internals" not in lines[node.lineno - 1]):
            found.append(f"{path.relative_to(ROOT)}:{node.lineno}: "
                         f"{node.value.id}.{node.attr}")
    return found


def test_no_module_imports_a_private_name_of_another():
    found = [line for path in _sources() for line in private_imports(path)]
    assert found == [], "\n".join(found)


@pytest.mark.parametrize("text,expected", [
    ("from .solid import _grid, grid_solid\n", ["from nodes.mesh.solid import _grid"]),
    ("from nodes.mesh import solid\nsolid._grid(1)\n", ["solid._grid"]),
    ("import nodes.mesh.solid as s\ns._cut()\n", ["s._cut"]),
    ("from . import _helpers\n", ["from nodes.mesh import _helpers"]),
    ("from numpy import _core\nimport os\nos._exit(0)\n", []),
    ("def _own():\n    pass\n_own()\nfrom .wrap import __all__\n", []),
    ("def f(session):\n    with session._lock:\n        pass\n", ["session._lock"]),
    ("class A:\n    def f(self):\n        return self._x, type(self)._y\n", []),
    ("class K:\n    def __init__(self):\n        self._c = 1\ndef f(k):\n    return k._c\n", []),
    ("def f(d):\n    return d._cache, d._x  # third-party internals\n", []),
    ("def f(d):\n    return d._cache\n", ["d._cache"]),
])
def test_the_check_finds_what_it_should(tmp_path, monkeypatch, text, expected):
    folder = ROOT / "nodes" / "mesh"
    fake = folder / "_layout_probe_.py"
    monkeypatch.setattr(pathlib.Path, "read_text", lambda self, *a, **k: text)
    got = [line.split(": ", 1)[1] for line in private_imports(fake)]
    assert got == expected
