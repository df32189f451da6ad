"""One path from a recipe to its plan (graph/plan.py: ``prepare``): the command line, the
Python API, a run, the studio's session and a sweep's case plan a recipe alike, with the same
presets, overrides and ``cwd`` (the folder relative ``--set`` paths are read from)."""

from __future__ import annotations

import argparse
import pathlib

import pytest

import cli
from graph import api, plan, sweep
from graph.cache import NullStore
from graph.errors import InputFileError
from graph.live import Session
from graph.params import PRESET_DIR, overrides
from graph.registry import default_registry
from tests.helpers import sphere_normals, write_normal_png, write_recipe

RECIPE = """
version: 1
name: probe
nodes:
  src: {type: load_normals, params: {path: n.png}}
  split: {type: bilateral_split, in: {normals: src}, params: {sigma_c: 2}}
  grad: {type: gradient, in: {normals: split.base}}
  relief: {type: solve, in: {gradient: grad, mask: src.mask}, params: {lambda: 0.1}}
  unused: {type: gradient, in: {normals: src}}
outputs:
  height.npy: relief
"""

# a preset given as a path (relative to cwd), then a --set path relative to cwd
PRESETS = ["style.yaml"]
SETS = ["src.path=other.png", "relief.lambda=0.25"]


@pytest.fixture()
def project(tmp_path):
    """The recipe in ``proj/`` (with its own n.png) and, in ``elsewhere/``, the working folder
    of the command: a preset file and the other.png that the --set names."""
    proj, elsewhere = tmp_path / "proj", tmp_path / "elsewhere"
    proj.mkdir()
    elsewhere.mkdir()
    write_normal_png(proj / "n.png", sphere_normals(24, 32)[0])
    write_normal_png(elsewhere / "other.png", sphere_normals(24, 32, radius=9)[0])
    (elsewhere / "style.yaml").write_text("params: {bilateral_split: {sigma_c: 3}}\n")
    return write_recipe(proj, RECIPE), elsewhere


def shape(p) -> dict:
    """What a plan decides: steps and their params, where each value came from, the wiring,
    the outputs and the warnings."""
    return {"steps": [(s.id, s.spec.type, s.params) for s in p.steps],
            "sources": p.resolved.sources, "values": p.resolved.values,
            "wiring": {n: {port: (s.node, s.port) for port, s in w.items()}
                       for n, w in p.wiring.items()},
            "outputs": [(o.name, o.ref, o.type) for o in p.outputs],
            "skipped": p.skipped, "warnings": p.resolved.warnings,
            "search": [pr.path for pr in p.resolved.presets]}


def test_every_caller_gives_the_same_plan(project, tmp_path, monkeypatch):
    recipe, elsewhere = project
    registry = default_registry()
    monkeypatch.chdir(tmp_path)  # neither the recipe's folder nor cwd: cwd is passed

    direct = plan.prepare(recipe, registry, presets=PRESETS, sets=SETS, cwd=elsewhere)
    assert direct.resolved.values["src"]["path"] == str(elsewhere / "other.png")
    assert direct.resolved.values["split"]["sigma_c"] == 3
    assert direct.resolved.sources["src"]["path"] == "--set"

    by_api = api.prepare(recipe, presets=PRESETS, cwd=elsewhere,
                         sets={"src.path": "other.png", "relief.lambda": 0.25})
    assert api.prepare is plan.prepare

    run = api.run(recipe, presets=PRESETS, sets=SETS, cwd=elsewhere, store=NullStore())
    assert run.ok

    session = Session(recipe, registry, NullStore(), presets=PRESETS, sets=SETS, cwd=elsewhere)
    try:
        exported = session.export_plan()
        live = session.plan
    finally:
        session.close()

    case = sweep.expand([sweep.parse_grid("relief.lambda=0.25")])[0]
    swept = plan.prepare(recipe, registry, presets=PRESETS, cwd=elsewhere,
                         sets=sweep.case_overrides(["src.path=other.png"], case.params))

    monkeypatch.chdir(elsewhere)  # the command line reads relative paths from its cwd
    args = argparse.Namespace(recipe=str(recipe), preset=PRESETS, set=SETS)
    by_cli = cli._prepare(args)

    expected = shape(direct)
    for name, got in (("api", by_api), ("run", run.plan), ("studio export", exported),
                      ("sweep case", swept), ("cli", by_cli)):
        assert shape(got) == expected, name
    # the live plan has every node a step (a preview may show any), with the same params
    assert live.resolved.values == direct.resolved.values
    assert [s.id for s in live.steps] == ["src", "split", "grad", "relief", "unused"]


def test_cwd_defaults_to_the_working_folder_at_the_call(project, monkeypatch):
    recipe, elsewhere = project
    monkeypatch.chdir(elsewhere)
    p = plan.prepare(recipe, sets=["src.path=other.png"])
    assert p.resolved.values["src"]["path"] == str(elsewhere / "other.png")
    monkeypatch.chdir(recipe.parent)
    with pytest.raises(InputFileError, match="other.png"):
        plan.prepare(recipe, sets=["src.path=other.png"])  # not in the recipe's folder


def test_paths_in_the_recipe_do_not_follow_cwd(project):
    recipe, elsewhere = project
    p = plan.prepare(recipe, cwd=elsewhere)
    assert p.resolved.values["src"]["path"] == str(recipe.parent / "n.png")


def test_defaults_are_the_project_registry_and_presets(project):
    recipe, _ = project
    p = plan.prepare(recipe, presets=["flattened"], check_files=False)
    assert p.resolved.presets[0].path.parent == PRESET_DIR
    assert PRESET_DIR == pathlib.Path(cli.__file__).resolve().parent / "graphs" / "presets"
    session = Session(recipe, default_registry(), NullStore(), presets=["flattened"])
    try:
        assert session.plan.resolved.presets[0].path.parent == PRESET_DIR
    finally:
        session.close()


def test_a_recipe_already_read_is_planned_as_its_file(project):
    from graph.recipe import load_recipe

    recipe, elsewhere = project
    assert shape(plan.prepare(load_recipe(recipe), cwd=elsewhere, sets=SETS)) == \
        shape(plan.prepare(recipe, cwd=elsewhere, sets=SETS))


def test_overrides_take_every_form():
    from graph.params import Override

    one = overrides({"relief.lambda": 0.5})
    assert [(o.node, o.param, o.value) for o in one] == [("relief", "lambda", 0.5)]
    assert overrides("relief.lambda=0.5")[0].value == 0.5
    assert overrides([Override("a", "b", 1, "a.b=1"), "c.d=2"])[1].value == 2
    assert overrides(None) == []
    assert api.overrides is overrides
