"""Code fingerprints per node function: a node is re-keyed by edits to its own code and to the
code it reaches, never by edits elsewhere in its module or package."""

from __future__ import annotations

import importlib
import sys
import textwrap
import uuid

import pytest

from graph.cache import keys
from graph.cache.keys import (FingerprintMemo, clear_fingerprints, code_units,
                              function_fingerprint, node_key)
from graph.node import NodeSpec, Out

FILES = {
    "__init__.py": "",
    "ops.py": '''
        """Two nodes in one module."""
        SCALE = 2


        def helper(x):
            return x * SCALE


        def a_node(x):
            return helper(x) + 1


        def b_node(x):
            # an unrelated node
            return x - 1
        ''',
    "kern/__init__.py": '''
        from .impl import kernel
        ''',
    "kern/impl.py": '''
        def kernel(x):
            return x + 1


        def other(x):
            return x
        ''',
    "uses.py": '''
        from .kern import kernel


        def c_node(x):
            return kernel(x)


        def d_node(x):
            from . import ops

            return ops.helper(x)


        def e_node(x):
            from .ops import a_node as first

            return first(x)
        ''',
}


@pytest.fixture()
def pkg(tmp_path, monkeypatch):
    name = "fp_" + uuid.uuid4().hex[:8]
    root = tmp_path / name
    for rel, text in FILES.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    monkeypatch.syspath_prepend(str(tmp_path))
    clear_fingerprints()
    importlib.invalidate_caches()
    yield name, root
    clear_fingerprints()
    for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[mod]


def _fps(name):
    clear_fingerprints()
    return {f: function_fingerprint(f"{name}.{mod}", f)
            for mod, f in (("ops", "a_node"), ("ops", "b_node"), ("ops", "helper"),
                           ("uses", "c_node"), ("uses", "d_node"), ("uses", "e_node"))}


def _edit(path, old, new):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


def _changed(before, after):
    return {f for f in before if before[f] != after[f]}


def test_editing_a_node_function_rekeys_it_and_what_calls_it_only(pkg):
    name, root = pkg
    before = _fps(name)
    _edit(root / "ops.py", "return helper(x) + 1", "return helper(x) + 2")
    assert _changed(before, _fps(name)) == {"a_node", "e_node"}  # e_node calls a_node


def test_editing_a_helper_rekeys_the_nodes_that_call_it(pkg):
    name, root = pkg
    before = _fps(name)
    _edit(root / "ops.py", "return x * SCALE", "return x * SCALE * 1.5")
    # d_node reaches the helper through an import inside its body
    assert _changed(before, _fps(name)) == {"helper", "a_node", "d_node", "e_node"}


def test_editing_a_module_constant_rekeys_its_users(pkg):
    name, root = pkg
    before = _fps(name)
    _edit(root / "ops.py", "SCALE = 2", "SCALE = 3")
    assert _changed(before, _fps(name)) == {"helper", "a_node", "d_node", "e_node"}


def test_comments_elsewhere_and_unrelated_nodes_change_nothing(pkg):
    name, root = pkg
    before = _fps(name)
    _edit(root / "ops.py", "# an unrelated node", "# an unrelated node, reworded")
    _edit(root / "ops.py", '"""Two nodes in one module."""', '"""Two nodes."""\n# a comment')
    after = _fps(name)
    assert _changed(before, after) == {"b_node"}  # its own text changed, nothing else
    _edit(root / "ops.py", "return x - 1", "return x - 10")  # code of the unrelated node
    assert _changed(after, _fps(name)) == {"b_node"}


def test_a_subpackage_kernel_file_is_part_of_the_fingerprint(pkg):
    """``from .impl import kernel`` in a package's ``__init__.py`` is relative to that package
    (not its parent): the kernel's file must be followed."""
    name, root = pkg
    assert (f"{name}.kern.impl", "kernel") in code_units(f"{name}.uses", "c_node")
    before = _fps(name)
    _edit(root / "kern" / "impl.py", "return x + 1", "return x + 3")
    assert _changed(before, _fps(name)) == {"c_node"}
    before = _fps(name)
    _edit(root / "kern" / "impl.py", "def other(x):\n    return x", "def other(x):\n    return -x")
    assert _changed(before, _fps(name)) == set()


def _spec(func, type_):
    return NodeSpec(type=type_, func=func, inputs=(), outputs=(Out("out", "height"),),
                    params=(), version="1", doc="", module=func.__module__)


def test_node_keys_follow_the_code_through_the_graph(pkg):
    """a -> b (b's input is a's output) and an unrelated c: editing a's function re-keys a and
    b, never c."""
    name, root = pkg
    ops = importlib.import_module(f"{name}.ops")
    uses = importlib.import_module(f"{name}.uses")

    def keys_now():
        clear_fingerprints()
        ka = node_key(_spec(ops.a_node, "a"), {}, {})
        kb = node_key(_spec(ops.b_node, "b"), {}, {"x": ka + "/out"})
        kc = node_key(_spec(uses.c_node, "c"), {}, {})
        return ka, kb, kc

    before = keys_now()
    assert keys_now() == before
    _edit(root / "ops.py", "return helper(x) + 1", "return helper(x) - 1")
    after = keys_now()
    assert after[0] != before[0] and after[1] != before[1] and after[2] == before[2]


def test_the_real_nodes_reach_their_kernels_and_nothing_else():
    solve = code_units("nodes.solve.node", "solve_node")
    assert ("nodes.solve.multigrid", "Multigrid") in solve
    assert ("nodes.solve.transforms", "_tridiagonal_columns") in solve
    assert ("nodes.solve.cg", "pcg") in solve
    compose = code_units("nodes.normal_ops", "compose_node")
    assert ("nodes.normal_algebra", "_rotate_rows") in compose
    assert not any(mod.split(".")[:2] == ["nodes", "bilateral"] for mod, _ in compose)
    assert ("nodes.normal_ops", "tune_detail") not in compose
    split = code_units("nodes.bilateral.node", "bilateral_split_node")
    assert ("nodes.normal_algebra", "ominus") in split
    assert ("nodes.bilateral.kernels", "contract_kernel") in split
    assert not any(mod == "nodes.normal_ops" for mod, _ in split)


def test_memo_is_reused_across_processes_until_a_source_file_changes(pkg, tmp_path,
                                                                     monkeypatch):
    name, root = pkg
    ops = importlib.import_module(f"{name}.ops")
    first = FingerprintMemo(tmp_path / "memo")(ops.a_node)
    assert first == function_fingerprint(f"{name}.ops", "a_node")

    def no_parse(*a):
        raise AssertionError("parsed although the memo holds the fingerprint")

    monkeypatch.setattr(keys, "function_fingerprint", no_parse)
    assert FingerprintMemo(tmp_path / "memo")(ops.a_node) == first  # a new process, same files
    monkeypatch.undo()
    monkeypatch.syspath_prepend(str(root.parent))
    _edit(root / "kern" / "impl.py", "return x + 1", "return x + 11")  # any file of the package
    clear_fingerprints()
    assert FingerprintMemo(tmp_path / "memo")(ops.a_node) == first  # recomputed: a is the same
    _edit(root / "ops.py", "return helper(x) + 1", "return helper(x) + 40")
    clear_fingerprints()
    assert FingerprintMemo(tmp_path / "memo")(ops.a_node) != first
