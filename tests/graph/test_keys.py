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


# -- the parts of a key ----------------------------------------------------------------------------
import ast  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402

from graph.cache.keys import canonical_json, file_digest  # noqa: E402
from graph.node import Param  # noqa: E402


def test_canonical_json_is_the_same_for_equal_values_and_tells_floats_from_ints():
    assert canonical_json({"b": 1, "a": [1.5, (2, 3)]}) == '{"a":[{"f":"1.5"},[2,3]],"b":1}'
    assert canonical_json({"a": 1, "b": 2}) == canonical_json({"b": 2, "a": 1})
    assert canonical_json(1.0) == '{"f":"1.0"}' != canonical_json(1)
    assert canonical_json({2: "x", 10: "y"}) == '{"10":"y","2":"x"}'
    assert canonical_json({"z": {"y": 0.1, "x": None}}) == '{"z":{"x":null,"y":{"f":"0.1"}}}'
    assert canonical_json([True, "s"]) == '[true,"s"]'


def test_a_files_digest_is_of_its_bytes_and_follows_a_change(tmp_path):
    p = tmp_path / "f.bin"
    p.write_bytes(b"one")
    assert file_digest(p) == hashlib.sha256(b"one").hexdigest() == file_digest(str(p))
    p.write_bytes(b"three")
    assert file_digest(p) == hashlib.sha256(b"three").hexdigest()
    st = p.stat()
    p.write_bytes(b"THREE")  # the same size: the time tells
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert file_digest(p) == hashlib.sha256(b"THREE").hexdigest()
    q = tmp_path / "g.bin"
    q.write_bytes(b"THREE")
    os.utime(q, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    os.replace(q, p)  # another file (inode) in its place, same size and time
    assert file_digest(p) == hashlib.sha256(b"THREE").hexdigest()


def test_relative_imports_resolve_from_the_right_package(tmp_path):
    assert keys._package_of("a.b.c", tmp_path / "c.py") == "a.b"
    assert keys._package_of("a.b", tmp_path / "__init__.py") == "a.b"
    assert keys._package_of("top", tmp_path / "top.py") == ""
    assert keys._absolute("a.b", 1, "c") == "a.b.c"
    assert keys._absolute("a.b", 2, "c") == "a.c"
    assert keys._absolute("a.b.d", 3, None) == "a"
    assert keys._absolute("", 1, "x") == "x"
    assert keys._absolute("a.b", 1, None) == "a.b"


def test_import_bindings_name_what_each_import_binds():
    tree = ast.parse(textwrap.dedent("""
        import numpy as np
        import os.path
        import json
        from . import ops
        from .kern import kernel as k, other
        from ..up import thing
        from pkg.abs import name
        from .star import *
        """))
    assert keys._bindings(tree.body, "p.q") == {
        "np": ("numpy", None), "os": ("os", None), "json": ("json", None),
        "ops": ("p.q", "ops"), "k": ("p.q.kern", "kernel"), "other": ("p.q.kern", "other"),
        "thing": ("p.up", "thing"), "name": ("pkg.abs", "name")}


def test_definitions_are_found_inside_if_and_try_blocks():
    tree = ast.parse(textwrap.dedent("""
        A = 1
        if A:
            B = 2
        else:
            def c(): pass
        try:
            D: int = 3
        except ImportError:
            E = 4
        else:
            F = 5
        finally:
            G = 6
        class H: pass
        I, (J, K) = 1, (2, 3)
        L += 1
        M.attr = 2
        """))
    names = [n for node in keys._top_statements(tree.body) for n in keys._bound_names(node)]
    assert names == ["A", "B", "c", "D", "F", "G", "E", "H", "I", "J", "K", "L", "M"]


def _kspec(version="1", params=(), type_="t"):
    return NodeSpec(type=type_, func=_kspec, inputs=(), outputs=(Out("h", "height"),),
                    params=tuple(params), version=version, doc="")


def test_a_node_key_changes_with_each_thing_that_made_the_result_and_nothing_else(tmp_path):
    f = tmp_path / "h.npy"
    f.write_bytes(b"data")
    params = [Param("k", "float", 1.0), Param("path", "path", None)]
    base = node_key(_kspec(params=params), {"k": 1.0, "path": str(f)}, {"a": "x/h", "b": "y/h"},
                    code="c")
    assert len(base) == 64
    assert node_key(_kspec(params=params), {"k": 1.0, "path": str(f)},
                    {"b": "y/h", "a": "x/h"}, code="c") == base  # the inputs' order: no matter
    changed = [node_key(_kspec(version="2", params=params), {"k": 1.0, "path": str(f)},
                        {"a": "x/h", "b": "y/h"}, code="c"),
               node_key(_kspec(params=params, type_="u"), {"k": 1.0, "path": str(f)},
                        {"a": "x/h", "b": "y/h"}, code="c"),
               node_key(_kspec(params=params), {"k": 1.0, "path": str(f)},
                        {"a": "x/h", "b": "y/h"}, code="d"),
               node_key(_kspec(params=params), {"k": 2.0, "path": str(f)},
                        {"a": "x/h", "b": "y/h"}, code="c"),
               node_key(_kspec(params=params), {"k": 1, "path": str(f)},
                        {"a": "x/h", "b": "y/h"}, code="c"),
               node_key(_kspec(params=params), {"k": 1.0, "path": str(f)},
                        {"a": "x/h", "b": "z/h"}, code="c"),
               node_key(_kspec(params=params), {"k": 1.0, "path": str(f)}, {"a": "x/h"},
                        code="c"),
               node_key(_kspec(params=params), {"k": 1.0, "path": None},
                        {"a": "x/h", "b": "y/h"}, code="c")]
    assert len(set(changed + [base])) == len(changed) + 1
    g = tmp_path / "elsewhere.npy"
    g.write_bytes(b"data")  # the same bytes under another name: the same key
    assert node_key(_kspec(params=params), {"k": 1.0, "path": str(g)},
                    {"a": "x/h", "b": "y/h"}, code="c") == base
    doc = {"scheme": keys.KEY_SCHEME, "type": "t", "version": "1", "code": "c",
           "params": {"k": 1.0, "path": {"file_sha256": hashlib.sha256(b"data").hexdigest()}},
           "inputs": {"a": "x/h", "b": "y/h"}}
    assert base == hashlib.sha256(canonical_json(doc).encode()).hexdigest()
    assert node_key(_kspec(), {}, {}) == node_key(_kspec(), {}, {},
                                                 code=keys.code_fingerprint(_kspec))


def test_a_memo_outside_a_package_or_in_an_unwritable_folder_still_fingerprints(pkg, tmp_path):
    name, root = pkg
    ops = importlib.import_module(f"{name}.ops")
    want = function_fingerprint(f"{name}.ops", "a_node")
    (tmp_path / "file").write_text("x")
    assert FingerprintMemo(tmp_path / "file" / "memo")(ops.a_node) == want  # cannot write
    top = tmp_path / f"single_{uuid.uuid4().hex[:6]}.py"
    top.write_text("def f(x):\n    return x\n")
    mod = importlib.import_module(top.stem)
    try:
        memo = FingerprintMemo(tmp_path / "m2")
        assert memo(mod.f) == function_fingerprint(top.stem, "f")
        assert not (tmp_path / "m2").exists()  # a lone module: nothing remembered
    finally:
        del sys.modules[top.stem]


@pytest.mark.parametrize("stored", ['{"signature": "other", "fingerprints": {}}',
                                    "not json", "[1, 2]", "SIG-LIST", "SIG-BADFP"])
def test_a_memo_of_another_state_of_the_package_is_not_trusted(pkg, tmp_path, stored):
    name, root = pkg
    ops = importlib.import_module(f"{name}.ops")
    want = function_fingerprint(f"{name}.ops", "a_node")
    memo = FingerprintMemo(tmp_path / "memo")
    assert memo(ops.a_node) == want
    (path,) = list((tmp_path / "memo").iterdir())
    good = json.loads(path.read_text())
    if stored == "SIG-LIST":
        stored = json.dumps({"signature": good["signature"], "fingerprints": ["x"]})
    elif stored == "SIG-BADFP":
        stored = json.dumps({"signature": good["signature"],
                             "fingerprints": {f"{name}.ops:a_node": 7}})
    elif stored.startswith('{"signature": "other"'):
        stored = json.dumps({"signature": "other",
                             "fingerprints": {f"{name}.ops:a_node": "forged"}})
    path.write_text(stored)
    assert FingerprintMemo(tmp_path / "memo")(ops.a_node) == want
    good_forged = dict(good, fingerprints={f"{name}.ops:a_node": "forged"})
    path.write_text(json.dumps(good_forged))
    assert FingerprintMemo(tmp_path / "memo")(ops.a_node) == "forged"  # trusted: same files
