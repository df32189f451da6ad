"""The run report (graph/report.py, docs/report.md): its fields, the nodes in the recipe's
order, and the file written whole, on disk before it is renamed into place."""

from __future__ import annotations

import json
import os

import pytest

from graph import report as report_module
from graph.execute import NodeResult
from graph.report import build_report, write_report


def _r(nid, status="computed", seconds=0.5, failed=False, results=None):
    return NodeResult(nid, f"t_{nid}", status, seconds, f"key-{nid}", failed=failed,
                      results=results or {})


def test_an_empty_report_has_every_field_and_says_ok():
    rep = build_report(recipe_path="r.yaml", name="r")
    assert rep == {"recipe": "r.yaml", "name": "r", "ok": True, "nodes": {}, "outputs": {},
                   "warnings": [], "seconds": {}, "error": None}


def test_a_failed_run_is_not_ok_and_keeps_its_error():
    err = {"message": "boom", "node": "b"}
    rep = build_report(recipe_path="r.yaml", name=None, error=err, warnings=("w1", "w2"))
    assert rep["ok"] is False and rep["error"] == err and rep["name"] is None
    assert rep["warnings"] == ["w1", "w2"] and isinstance(rep["warnings"], list)


def test_nodes_follow_the_given_order_then_the_rest_as_they_came():
    results = {n: _r(n) for n in ("c", "a", "d", "b")}
    rep = build_report(recipe_path="r", name="r", results=results, order=["b", "x", "a"])
    assert list(rep["nodes"]) == ["b", "a", "c", "d"]  # x ran not: left out
    assert list(build_report(recipe_path="r", name="r", results=results)["nodes"]) == \
        ["c", "a", "d", "b"]


def test_a_node_entry_has_its_type_status_rounded_seconds_and_key():
    results = {"a": _r("a", seconds=1.23456789), "b": _r("b", "skipped", 0.0, failed=True),
               "c": _r("c", "cached", 2e-7, results={"t": {"columns": [], "rows": []}})}
    nodes = build_report(recipe_path="r", name="r", results=results)["nodes"]
    assert nodes["a"] == {"type": "t_a", "status": "computed", "seconds": 1.234568,
                          "key": "key-a"}
    assert nodes["b"] == {"type": "t_b", "status": "skipped", "seconds": 0.0, "key": "key-b",
                          "failed": True}
    assert nodes["c"]["seconds"] == 0.0 and nodes["c"]["results"] == {
        "t": {"columns": [], "rows": []}}
    assert "failed" not in nodes["a"] and "results" not in nodes["a"]


def test_stage_seconds_are_rounded_to_the_microsecond_and_outputs_kept():
    outs = {"h.npy": {"ref": "a.height", "path": "o/h.npy", "sha256": "x"}}
    rep = build_report(recipe_path="r", name="r", outputs=outs,
                       timing={"execute": 1.0000004, "outputs": 0.1234567})
    assert rep["seconds"] == {"execute": 1.0, "outputs": 0.123457}
    assert rep["outputs"] == outs


def test_the_report_file_is_indented_json_ending_in_a_newline(tmp_path):
    rep = build_report(recipe_path="r.yaml", name="r", results={"a": _r("a")})
    path = tmp_path / "deep" / "report.json"
    write_report(rep, path)
    text = path.read_text()
    assert text == json.dumps(rep, indent=2) + "\n"  # laid out as docs/report.md shows it
    assert json.loads(text) == rep
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]  # no temporary left


def test_the_report_is_on_disk_whole_before_it_replaces_the_old_one(tmp_path, monkeypatch):
    path = tmp_path / "report.json"
    path.write_text("old")
    synced = []
    real = os.fsync

    def fsync(fd):
        synced.append((os.fstat(fd).st_size, path.read_text()))
        return real(fd)

    monkeypatch.setattr(report_module.os, "fsync", fsync)
    rep = build_report(recipe_path="r.yaml", name="r", warnings=["w" * 5000])
    write_report(rep, path)
    whole = len(path.read_bytes())
    assert synced == [(whole, "old")]  # every byte written, then synced, then renamed


def test_a_report_over_a_folder_is_refused_and_leaves_it(tmp_path):
    (tmp_path / "r.json").mkdir()
    with pytest.raises(Exception):
        write_report(build_report(recipe_path="r", name="r"), tmp_path / "r.json")
    assert (tmp_path / "r.json").is_dir()
