"""The registry (graph/registry.py): node declarations and writers gathered from a package,
looked up by name (with a did-you-mean), writers by type and extension, and the hooks run
before a run's first computing step."""

from __future__ import annotations

import numpy as np
import pytest

from graph import registry as reg_mod
from graph.errors import UnknownNodeTypeError
from graph.node import Out, declare
from graph.registry import Registry, Writer, before_compute, before_compute_hooks, writer


@declare("_reg_one", version="1", outputs=[Out("height", "height")])
def _reg_one(ctx):
    return np.zeros((1, 1))


def test_a_hook_is_registered_and_handed_back_as_it_was(monkeypatch):
    monkeypatch.setattr(reg_mod, "_BEFORE_COMPUTE", [])

    def hook(plan, steps):
        pass

    assert before_compute(hook) is hook
    hooks = before_compute_hooks()
    assert hooks == [hook]
    hooks.append("x")  # a copy: the registered list is unchanged
    assert before_compute_hooks() == [hook]


def test_a_writer_is_registered_for_each_extension_as_lower_case_without_its_dot(monkeypatch):
    monkeypatch.setattr(reg_mod, "_WRITERS", [])

    def write(path, value, meta):
        pass

    assert writer("height", ".TIF", "tiff", doc="a tiff")(write) is write
    assert reg_mod._WRITERS == [Writer("height", "tif", write, "a tiff"),
                                Writer("height", "tiff", write, "a tiff")]


def test_a_registry_looks_up_types_and_writers_and_refuses_a_type_twice():
    w = Writer("height", "npy", print, "")
    w2 = Writer("height", "exr", print, "")
    r = Registry([_reg_one.spec], [w, w2, Writer("mask", "png", print, "")])
    assert r.get("_reg_one") is _reg_one.spec
    with pytest.raises(UnknownNodeTypeError) as e:
        r.get("_reg_onee")
    assert e.value.message == "unknown node type '_reg_onee' (did you mean '_reg_one'?)"
    with pytest.raises(UnknownNodeTypeError) as e:
        r.get("zzz")
    assert e.value.message == "unknown node type 'zzz'"
    assert r.writer_for("height", ".NPY") is w and r.writer_for("height", "png") is None
    assert r.extensions("height") == ["exr", "npy"] and r.extensions("labels") == []
    assert r.describe() == {"_reg_one": _reg_one.spec.describe()}
    with pytest.raises(ValueError, match="node type '_reg_one' is declared twice"):
        Registry([_reg_one.spec, _reg_one.spec], [])


def test_a_package_registry_holds_its_own_declarations_only(tmp_path, monkeypatch):
    import sys
    import uuid

    name = "regpkg_" + uuid.uuid4().hex[:8]
    (tmp_path / name / "sub").mkdir(parents=True)
    (tmp_path / name / "__init__.py").write_text("")
    (tmp_path / name / "sub" / "__init__.py").write_text("")
    node = ("from graph.node import Out, declare\n\n\n"
            "@declare('{t}', version='1', outputs=[Out('height', 'height')])\n"
            "def f(ctx):\n    return None\n")
    (tmp_path / name / "sub" / "deep.py").write_text(node.format(t=name + "_deep"))
    (tmp_path / name / "top.py").write_text(
        node.format(t=name + "_top") + "\n\nfrom graph.registry import writer\n\n\n"
        f"@writer('mask', '{name}')\ndef w(path, value, meta):\n    pass\n")
    (tmp_path / (name + "x.py")).write_text(node.format(t=name + "_beside"))
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        __import__(name + "x")  # declared too, by a module whose name only starts alike
        r = Registry.from_package(name)
        assert sorted(r.specs) == [name + "_deep", name + "_top"]
        assert "_reg_one" not in r.specs and "solve" not in r.specs
        assert r.writer_for("mask", name) is not None  # the writers declared so far
    finally:
        for mod in [m for m in sys.modules if m.startswith(name)]:
            del sys.modules[mod]


def test_the_default_registry_is_built_once(monkeypatch):
    monkeypatch.setattr(reg_mod, "_DEFAULT", None)
    first = reg_mod.default_registry()
    assert reg_mod.default_registry() is first and "solve" in first.specs
