"""The Python API: the same values as the files `relief run` writes, overrides and presets,
kept intermediate values, errors raised or returned."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graph import api
from graph.errors import InputFileError, OverrideError, ParamError
from graph.types import Mesh
from tests.helpers import run_cli, sphere_normals, write_normal_png, write_recipe

RECIPE = """
version: 1
name: probe
nodes:
  src: {type: load_normals, params: {path: n.png}}
  split: {type: bilateral_split, in: {normals: src}, params: {sigma_c: 2}}
  grad: {type: gradient, in: {normals: split.base}}
  relief: {type: solve, in: {gradient: grad, mask: src.mask}, params: {lambda: 0.1}}
  solid: {type: mesh, in: {height: relief, mask: src.mask}, params: {width_mm: 30}}
outputs:
  height.npy: relief
  base.npy: split.base
  mask.npy: src.mask
  solid.stl: solid
"""


@pytest.fixture()
def recipe(tmp_path):
    write_normal_png(tmp_path / "n.png", sphere_normals(40, 56)[0])
    return write_recipe(tmp_path, RECIPE)


def test_api_arrays_equal_the_files_relief_run_writes(recipe, tmp_path, capsys):
    code, _, err = run_cli(["run", recipe, "--set", "relief.lambda=0.5", "--out",
                            tmp_path / "cli", "--cache-dir", tmp_path / "c1", "-q"], capsys)
    assert code == 0, err
    res = api.run(recipe, sets={"relief.lambda": 0.5}, cache_dir=tmp_path / "c2")
    assert res.ok and res.report["ok"] and res.files == {}
    for name in ("height.npy", "base.npy", "mask.npy"):
        on_disk = np.load(tmp_path / "cli" / name)
        assert res[name].dtype == on_disk.dtype and res[name].shape == on_disk.shape
        assert np.array_equal(res[name], on_disk), name
    mesh = res["solid.stl"]
    assert isinstance(mesh, Mesh) and len(mesh.faces) > 0
    assert res["relief.height"] is res["height.npy"]
    # a different override gives a different relief: the override reached the solve
    other = api.run(recipe, sets=["relief.lambda=0"], cache_dir=tmp_path / "c2")
    assert not np.allclose(other["height.npy"], res["height.npy"])


def test_api_writes_the_same_bytes_and_reports_cache_use(recipe, tmp_path, capsys):
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "cli", "--cache-dir",
                            tmp_path / "c", "-q"], capsys)
    assert code == 0, err
    res = api.run(recipe, out=tmp_path / "api", cache_dir=tmp_path / "c")
    assert res.computed == 0 and res.count("cached") == 5
    for name, path in res.files.items():
        assert open(path, "rb").read() == (tmp_path / "cli" / name).read_bytes(), name


def test_keep_intermediate_values_and_all(recipe, tmp_path):
    res = api.run(recipe, keep=["grad", "split.detail"], no_cache=True)
    assert res["grad"].shape == (40, 56, 2) and res["grad.gradient"] is res["grad"]
    assert res["split.detail"].shape == (40, 56, 3)
    with pytest.raises(KeyError):
        res["nothing"]
    every = api.run(recipe, keep="all", no_cache=True)
    assert {"src.normals", "src.mask", "split.base", "split.detail", "grad.gradient",
            "relief.height", "solid.mesh"} <= set(every.values)


def test_presets_apply_beneath_sets(recipe, tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text("params: {solve: {lambda: 1.0}, bilateral_split: {sigma_c: 1}}\n")
    a = api.run(recipe, presets=[str(preset)], no_cache=True)
    b = api.run(recipe, sets={"relief.lambda": 1.0, "split.sigma_c": 1}, no_cache=True)
    assert np.array_equal(a["height.npy"], b["height.npy"])
    c = api.run(recipe, presets=[str(preset)], sets={"relief.lambda": 0.1}, no_cache=True)
    assert not np.array_equal(a["height.npy"], c["height.npy"])


def test_errors_are_raised_or_returned(recipe, tmp_path):
    with pytest.raises(ParamError):
        api.run(recipe, sets={"relief.lambda": -1}, no_cache=True)
    with pytest.raises(OverrideError):
        api.run(recipe, sets={"nope.lambda": 1}, no_cache=True)
    with pytest.raises(InputFileError):  # found from the header, before any work
        (tmp_path / "bad.png").write_bytes(b"not a png")
        api.run(recipe, sets={"src.path": str(tmp_path / "bad.png")}, no_cache=True,
                check=False)
    png = (tmp_path / "n.png").read_bytes()
    (tmp_path / "n.png").write_bytes(png[:80])  # a sound header, a truncated picture
    res = api.run(recipe, no_cache=True, check=False)
    assert not res.ok and res.report["ok"] is False and res.outputs == {}
    assert res.report["error"]["node"] == "src"


def _deep(levels):
    top = cur = []
    for _ in range(levels):
        cur.append([])
        cur = cur[0]
    return top


@pytest.mark.parametrize("kw, cls, words", [
    ({"sets": {"relief.lambda": _deep(100_000)}}, "OverrideError", "nested more than 64"),
    ({"sets": {"scene.name": ({"a": _deep(70)},)}}, "OverrideError", "nested more than 64"),
    ({"cache_dir": "/tmp/a\0b"}, "SettingError", "NUL"),
    ({"cache_dir": 3}, "SettingError", "a path"),
])
def test_api_mistakes_are_the_documented_errors(kw, cls, words):
    """A value nested deeper than any recipe can hold, or a cache path that cannot be a
    folder, raises the engine's error class (not RecursionError or ValueError)."""
    from graph import api
    from graph.errors import UserError

    import pathlib

    demo = pathlib.Path(__file__).resolve().parents[2] / "graphs" / "demo.yaml"
    with pytest.raises(UserError) as info:
        api.run(demo, **kw)
    assert type(info.value).__name__ == cls and words in str(info.value)
    assert len(str(info.value)) < 300


def test_nesting_is_counted_without_recursion():
    from graph.params import nesting

    assert nesting(1) == 0 and nesting([]) == 1 and nesting([1, [2, {"a": (3,)}]]) == 4
    assert nesting(_deep(10 ** 6), limit=64) == 65  # stops counting past the limit


def test_nesting_of_shared_sublists_is_counted_quickly():
    """a = [a, a] forty times over has 2^40 paths, but only 41 lists."""
    from graph.params import nesting

    a = []
    for _ in range(40):
        a = [a, a]
    assert nesting(a, limit=64) == 41
    for _ in range(30):
        a = [a, a]
    assert nesting(a, limit=64) == 65


def test_huge_integers_for_numeric_params_are_user_errors(capsys):
    import pathlib

    from tests.helpers import run_cli

    demo = pathlib.Path(__file__).resolve().parents[2] / "graphs" / "demo.yaml"
    for sets in (["--set", "relief.lambda=1" + "0" * 400], ["--set", "scene.size=1" + "0" * 400]):
        code, _, err = run_cli(["validate", demo, *sets], capsys)
        assert code == 2 and "401 digits" in err and len(err) < 300, err


# -- in process, with small nodes declared here ---------------------------------------------------
from graph.cache import NullStore  # noqa: E402
from graph.errors import UserError  # noqa: E402
from graph.execute import NodeFailed  # noqa: E402
from graph.node import In, Out, declare  # noqa: E402
from graph.registry import Registry, default_registry  # noqa: E402


@declare("_a_src", version="1", outputs=[Out("height", "height"), Out("mask", "mask")])
def _a_src(ctx):
    ctx.warn("from the node")
    return {"height": np.full((2, 2), 3.0, np.float32), "mask": np.ones((2, 2), bool)}


@declare("_a_inc", version="1", inputs=[In("height", "height")],
         outputs=[Out("height", "height")])
def _a_inc(height, ctx):
    return height + 1


@declare("_a_boom", version="1", inputs=[In("height", "height")],
         outputs=[Out("height", "height")])
def _a_boom(height, ctx):
    raise ZeroDivisionError("boom")


def _small(tmp_path):
    reg = Registry(list(default_registry().specs.values())
                   + [_a_src.spec, _a_inc.spec, _a_boom.spec],
                   list(default_registry().writers.values()))
    recipe = write_recipe(tmp_path, """
        version: 1
        nodes:
          s: {type: _a_src}
          a: {type: _a_inc, in: {height: s}}
          b: {type: _a_inc, in: {height: a}}
          idle: {type: _a_inc, in: {height: s}}
        outputs:
          b.npy: b
        """, name="small.yaml")
    return recipe, reg


def test_a_result_finds_an_output_a_kept_value_or_a_nodes_first_output(tmp_path):
    recipe, reg = _small(tmp_path)
    res = api.run(recipe, registry=reg, store=NullStore(), keep=["a", "s.mask"])
    assert res.ok and res.error is None and res.computed == 3 and res.count("skipped") == 1
    assert float(res["b.npy"][0, 0]) == 5.0 and res["b.npy"] is res["b.height"]
    assert float(res["a.height"][0, 0]) == 4.0 and float(res["a"][0, 0]) == 4.0
    assert res["s.mask"].dtype == bool
    assert set(res.values) == {"a.height", "s.mask", "b.height"}
    assert res.files == {} and res.plan is not None
    for missing in ("s", "idle", "nothing", "s.height"):
        with pytest.raises(KeyError) as e:
            res[missing]
        assert "is neither an output nor a kept value; outputs: b.npy (keep=[...] keeps " \
               "others)" in str(e.value)


def test_keep_all_keeps_every_port_of_every_node_run(tmp_path):
    recipe, reg = _small(tmp_path)
    res = api.run(recipe, registry=reg, store=NullStore(), keep="all")
    assert set(res.values) == {"s.height", "s.mask", "a.height", "b.height"}
    assert float(res["s"][0, 0]) == 3.0  # a node's first output
    plain = api.run(recipe, registry=reg, store=NullStore())
    assert set(plain.values) == {"b.height"}
    none = api.run(recipe, registry=reg, store=NullStore(), keep=None)
    assert set(none.values) == {"b.height"}


@pytest.mark.parametrize("keep, says, node", [
    (["idle"], "keep: 'idle' names no node that this run computes", None),
    (["nothing.height"], "keep: 'nothing.height' names no node that this run computes", None),
    (["a.mask"], "keep: node 'a' has no output 'mask'", "a"),
])
def test_keep_naming_what_the_run_does_not_make_is_refused(tmp_path, keep, says, node):
    recipe, reg = _small(tmp_path)
    with pytest.raises(UserError) as e:
        api.run(recipe, registry=reg, store=NullStore(), keep=keep)
    assert e.value.message == says and e.value.field == "keep" and e.value.node == node
    assert e.value.file == str(recipe)


def test_a_run_with_an_output_folder_names_its_files_and_hears_its_warnings(tmp_path):
    recipe, reg = _small(tmp_path)
    heard, done, started = [], [], []
    res = api.run(recipe, registry=reg, cache_dir=tmp_path / "c", out=tmp_path / "o",
                  on_warning=heard.append, on_start=lambda s: started.append(s.id),
                  on_done=lambda s, r, v: done.append(s.id), report_path=tmp_path / "r.json")
    assert res.files == {"b.npy": str(tmp_path / "o" / "b.npy")}
    assert heard == ["node 's': from the node"] and res.report["warnings"] == heard
    assert started == done == ["s", "a", "b"]
    assert json.loads((tmp_path / "r.json").read_text())["ok"] is True
    again = api.run(recipe, registry=reg, cache_dir=tmp_path / "c")
    assert again.count("cached") == 3 and again.computed == 0
    assert float(again["b.npy"][1, 1]) == 5.0


def test_a_report_alone_is_checked_before_the_run(tmp_path):
    recipe, reg = _small(tmp_path)
    with pytest.raises(UserError, match="is an input of this run"):
        api.run(recipe, registry=reg, store=NullStore(), report_path=recipe)
    api.run(recipe, registry=reg, store=NullStore(), report_path=tmp_path / "r.json")
    assert json.loads((tmp_path / "r.json").read_text())["ok"] is True


def test_a_failed_run_is_raised_or_handed_back_with_what_ran_before(tmp_path):
    recipe, reg = _small(tmp_path)
    text = recipe.read_text().replace("b: {type: _a_inc", "b: {type: _a_boom")
    recipe.write_text(text)
    with pytest.raises(NodeFailed) as e:
        api.run(recipe, registry=reg, store=NullStore())
    assert e.value.node == "b"
    res = api.run(recipe, registry=reg, store=NullStore(), check=False, keep=["a"],
                  out=tmp_path / "o")
    assert not res.ok and isinstance(res.error, NodeFailed) and res.error.node == "b"
    assert res.outputs == {} and res.files == {} and list(res.values) == ["a.height"]
    assert res.report["ok"] is False and res.report["error"]["node"] == "b"
    assert not (tmp_path / "o" / "b.npy").exists()


def test_the_api_hands_on_the_planners_and_the_mesh_type():
    from graph.params import overrides as ov
    from graph.plan import prepare as prep
    from graph.types import Mesh as M

    assert api.prepare is prep and api.overrides is ov and api.Mesh is M
    assert set(api.__all__) == {"run", "prepare", "overrides", "Result", "Mesh"}


def test_a_result_made_without_a_plan_looks_up_outputs_and_values_only():
    r = api.Result(report={"nodes": {"a": {"status": "cached"}}}, outputs={"o.npy": 1},
                   values={"a.height": 2})
    assert r["o.npy"] == 1 and r["a.height"] == 2 and r.ok and r.count("cached") == 1
    with pytest.raises(KeyError, match="'a' is neither an output nor a kept value; outputs: "
                                       "o.npy"):
        r["a"]
    with pytest.raises(KeyError, match="outputs: none"):
        api.Result(report={"nodes": {}})["x"]


@declare("_a_bar", version="1", outputs=[Out("height", "height")])
def _a_bar(ctx):
    with ctx.progress(3, "work") as bar:
        bar.update(3)
    return np.zeros((1, 1), np.float32)


def test_a_run_draws_no_progress_bar_unless_asked(tmp_path, monkeypatch):
    import io
    import sys

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    reg = Registry(list(default_registry().specs.values()) + [_a_bar.spec],
                   list(default_registry().writers.values()))
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n  b: {type: _a_bar}\n"
                          "outputs:\n  b.npy: b\n", name="bar.yaml")
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    api.run(recipe, registry=reg, store=NullStore())
    assert term.getvalue() == ""  # quiet by default
    api.run(recipe, registry=reg, store=NullStore(), quiet=False)
    assert "b: work" in term.getvalue()
