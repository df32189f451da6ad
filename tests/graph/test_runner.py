"""One run start to end (graph/runner.py): outputs, report and extras in one step, the report
of a failed run (which node failed, which ran, which were not reached), the metadata the
writers get, and paths in it relative to the recipe."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graph.cache import DiskStore, NullStore
from graph.context import Context
from graph.errors import InputDataError, SettingError
from graph.execute import NodeResult
from graph.node import Choice, In, Out, Path, declare
from graph.plan import prepare
from graph.registry import Registry, Writer, default_registry
from graph.runner import _display_params, _partial_results, run_plan
from tests.helpers import write_recipe

SEEN_META: list = []


@declare("_r_src", version="1", outputs=[Out("height", "height")],
         params=[Path("path", "a file"), Path("other", "another file")])
def _r_src(path, other, ctx):
    ctx.warn("a warning")
    return np.load(path)


@declare("_r_step", version="1", inputs=[In("height", "height")],
         outputs=[Out("height", "height")],
         params=[Choice("how", "ok", ["ok", "internal", "user"], "how it goes")])
def _r_step(height, how, ctx):
    if how == "internal":
        raise ZeroDivisionError("oops")
    if how == "user":
        raise InputDataError("bad data")
    return height + 1


def _capture(path, value, meta):
    SEEN_META.append(dict(meta))
    with open(path, "wb") as fh:
        np.save(fh, value)


def _broken(path, value, meta):
    raise RuntimeError("the writer broke")


def _reg():
    base = default_registry()
    writers = list(base.writers.values()) + [Writer("height", "cap", _capture),
                                             Writer("height", "bad", _broken)]
    return Registry(list(base.specs.values()) + [_r_src.spec, _r_step.spec], writers)


def _plan(tmp_path, how="ok", ext="cap", other="null"):
    np.save(tmp_path / "h.npy", np.full((2, 3), 2.0, np.float32))
    text = f"""
        version: 1
        name: small
        nodes:
          late: {{type: _r_step, in: {{height: mid}}}}
          src: {{type: _r_src, params: {{path: h.npy, other: {other}}}}}
          mid: {{type: _r_step, in: {{height: src}}, params: {{how: {how}}}}}
          spare: {{type: _r_step, in: {{height: src}}}}
        outputs:
          out.{ext}: late
        """
    return prepare(write_recipe(tmp_path, text), _reg())


def test_a_run_writes_its_outputs_and_its_report_and_says_what_ran(tmp_path):
    plan = _plan(tmp_path)
    ctx = Context(quiet=True)
    seen = []
    outcome = run_plan(plan, DiskStore(tmp_path / "c"), ctx, tmp_path / "out",
                       report_path=tmp_path / "r.json",
                       on_done=lambda step, result, values: seen.append(step.id))
    assert outcome.error is None and seen == ["src", "mid", "late"]
    assert np.load(tmp_path / "out" / "out.cap").tolist() == [[4.0] * 3] * 2
    rep = outcome.report
    written = json.loads((tmp_path / "r.json").read_text())
    assert set(written["seconds"]) == {"execute", "outputs"}  # written while the step ends
    assert {**written, "seconds": {}} == {**rep, "seconds": {}}
    assert rep["ok"] is True and rep["error"] is None and rep["name"] == "small"
    assert list(rep["nodes"]) == ["late", "src", "mid", "spare"]  # the recipe's order
    assert rep["nodes"]["spare"]["status"] == "skipped"
    assert {rep["nodes"][n]["status"] for n in ("late", "src", "mid")} == {"computed"}
    assert set(rep["seconds"]) == {"execute", "outputs"}
    assert rep["outputs"]["out.cap"]["path"] == str(tmp_path / "out" / "out.cap")
    assert rep["warnings"] == ["node 'src': a warning"] == outcome.warnings
    assert outcome.warnings is not ctx.warnings
    assert outcome.execution.results["late"].status == "computed"


def test_the_writers_get_the_recipe_its_digest_and_its_params(tmp_path):
    SEEN_META.clear()
    plan = _plan(tmp_path)
    run_plan(plan, NullStore(), Context(quiet=True), tmp_path / "out")
    (meta,) = SEEN_META
    assert meta["relief:recipe"] == "small" and meta["relief:recipe_sha256"] == plan.recipe.sha256
    assert json.loads(meta["relief:params"]) == {
        "src": {"type": "_r_src", "params": {"path": "h.npy", "other": None}},
        "mid": {"type": "_r_step", "params": {"how": "ok"}},
        "late": {"type": "_r_step", "params": {"how": "ok"}}}
    assert meta["relief:output"] == "out.cap" and meta["relief:ref"] == "late.height"


def test_params_show_paths_inside_the_recipes_folder_relative_and_others_by_name(tmp_path):
    (tmp_path / "sub").mkdir()
    np.save(tmp_path / "sub" / "x.npy", np.zeros(1))
    outside = tmp_path.parent / f"{tmp_path.name}-elsewhere.npy"
    np.save(outside, np.zeros(1))
    try:
        plan = _plan(tmp_path, other=str(outside))
        shown = _display_params(plan)
        assert shown["src"]["params"] == {"path": "h.npy", "other": outside.name}
        plan = _plan(tmp_path, other="sub/x.npy")
        assert _display_params(plan)["src"]["params"]["other"] == "sub/x.npy"
        assert list(shown) == [s.id for s in plan.steps]
    finally:
        outside.unlink()


def test_a_node_that_fails_is_named_and_the_rest_marked_as_not_reached(tmp_path):
    plan = _plan(tmp_path, how="internal")
    outcome = run_plan(plan, NullStore(), Context(quiet=True), tmp_path / "out",
                       report_path=tmp_path / "r.json")
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep == outcome.report and rep["ok"] is False
    assert rep["error"] == {"message": "node 'mid' failed: ZeroDivisionError: oops",
                            "node": "mid"}
    assert rep["nodes"]["src"]["status"] == "computed" and "failed" not in rep["nodes"]["src"]
    assert rep["nodes"]["mid"] == {"type": "_r_step", "status": "skipped", "seconds": 0.0,
                                   "key": None, "failed": True}
    assert rep["nodes"]["late"]["status"] == "skipped" and "failed" not in rep["nodes"]["late"]
    assert rep["nodes"]["spare"]["status"] == "skipped"
    assert list(rep["nodes"]) == ["late", "src", "mid", "spare"]
    assert outcome.execution is None and rep["outputs"] == {} and rep["seconds"] == {}
    assert not (tmp_path / "out").exists()


def test_a_users_error_in_a_node_is_reported_as_its_line(tmp_path):
    plan = _plan(tmp_path, how="user")
    outcome = run_plan(plan, NullStore(), Context(quiet=True), None)
    assert isinstance(outcome.error, InputDataError)
    assert outcome.report["error"] == {"message": str(outcome.error), "node": "mid"}
    assert outcome.report["nodes"]["mid"]["failed"] is True


def test_a_writer_that_breaks_fails_the_run_without_a_node(tmp_path):
    plan = _plan(tmp_path, ext="bad")
    outcome = run_plan(plan, NullStore(), Context(quiet=True), tmp_path / "out",
                       report_path=tmp_path / "r.json")
    assert isinstance(outcome.error, RuntimeError)
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["error"] == {"message": "RuntimeError: the writer broke", "node": None}
    assert rep["nodes"]["late"]["status"] == "computed"  # every node ran
    assert outcome.execution is not None and list((tmp_path / "out").iterdir()) == []


def test_a_report_that_cannot_be_written_after_a_failure_is_a_settings_error(tmp_path):
    plan = _plan(tmp_path, how="internal")
    (tmp_path / "file").write_text("x")
    with pytest.raises(SettingError) as e:
        run_plan(plan, NullStore(), Context(quiet=True), None,
                 report_path=tmp_path / "file" / "r.json")
    assert e.value.message.startswith(f"cannot write the report {tmp_path / 'file' / 'r.json'} (")
    assert e.value.field == "--report"


def test_without_an_output_folder_only_the_report_and_extras_are_written(tmp_path):
    plan = _plan(tmp_path)
    got = {}

    def extra(tmp, outs):
        got["outs"] = outs
        open(tmp, "w").write("sheet")

    outcome = run_plan(plan, NullStore(), Context(quiet=True), None,
                       report_path=tmp_path / "r.json", extras=[(tmp_path / "s.txt", extra)])
    assert outcome.error is None and outcome.report["outputs"] == {} and got["outs"] == {}
    assert (tmp_path / "s.txt").read_text() == "sheet"
    assert json.loads((tmp_path / "r.json").read_text())["ok"] is True
    assert not (tmp_path / "out.cap").exists()


def test_partial_results_follow_the_recipe_and_mark_only_the_failed_node(tmp_path):
    plan = _plan(tmp_path)
    done = {"src": NodeResult("src", "_r_src", "computed", 0.1, "k")}
    res = _partial_results(plan, done, {"message": "m", "node": "mid"})
    assert list(res) == ["late", "src", "mid", "spare"]
    assert res["src"] is done["src"] and res["mid"].failed and res["mid"].status == "skipped"
    assert not res["late"].failed and not res["spare"].failed
    assert res["late"].type == "_r_step" and res["spare"].type == "_r_step"
    res = _partial_results(plan, {}, None)
    assert not any(r.failed for r in res.values())
    res = _partial_results(plan, {}, {"message": "m", "node": None})
    assert not any(r.failed for r in res.values())
