"""The Python API: the same values as the files `relief run` writes, overrides and presets,
kept intermediate values, errors raised or returned."""

from __future__ import annotations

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
