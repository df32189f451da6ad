"""Execution: a cached step's values read only when something needs them, what a node's
function may return, the report's failed node and times, intermediate values let go."""

from __future__ import annotations

import json
import weakref

import numpy as np
import pytest

from graph import api
from graph.cache import NullStore
from graph.cache.store import DiskStore
from graph.context import Context
from graph.execute import NodeFailed, execute
from graph.node import Choice, In, Out, declare
from graph.plan import prepare
from graph.registry import Registry, default_registry
from tests.helpers import run_cli, sphere_normals, write_normal_png, write_recipe

CHAIN = """
version: 1
name: chain
nodes:
  src: {type: load_normals, params: {path: n.png}}
  split: {type: bilateral_split, in: {normals: src}, params: {sigma_c: 2}}
  tune: {type: tune_detail, in: {detail: split.detail}, params: {beta: 1.0, gamma: 0.5}}
  merge: {type: compose, in: {detail: tune, base: split.base}}
outputs:
  merged.npy: merge
  detail.exr: split.detail
"""


@pytest.fixture()
def reads(monkeypatch):
    """The keys of the cache entries whose arrays were read (and checked)."""
    seen = []
    real = DiskStore._read

    def counted(self, folder, ports):
        seen.append(folder.name)
        return real(self, folder, ports)

    monkeypatch.setattr(DiskStore, "_read", counted)
    return seen


def _run(tmp_path, capsys, *extra, out="out"):
    recipe = write_recipe(tmp_path, CHAIN)
    report = tmp_path / "r.json"
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / out, "--cache-dir",
                            tmp_path / "cache", "--report", report, "-q", *extra], capsys)
    assert code == 0, err
    rep = json.loads(report.read_text())
    return rep, {n: r["key"] for n, r in rep["nodes"].items()}


def _bytes(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if not p.name.startswith(".")}


def test_fully_cached_run_reads_no_entry(tmp_path, capsys, reads):
    write_normal_png(tmp_path / "n.png", sphere_normals(40, 56)[0])
    first, keys = _run(tmp_path, capsys)
    before = _bytes(tmp_path / "out")
    reads.clear()
    second, keys2 = _run(tmp_path, capsys)
    assert {r["status"] for r in second["nodes"].values()} == {"cached"}
    assert keys2 == keys
    assert reads == []  # every output kept: no value is needed, no entry is read
    assert _bytes(tmp_path / "out") == before
    assert {n: o["sha256"] for n, o in second["outputs"].items()} == \
        {n: o["sha256"] for n, o in first["outputs"].items()}


def test_cached_run_reads_only_the_entries_it_needs(tmp_path, capsys, reads):
    write_normal_png(tmp_path / "n.png", sphere_normals(40, 56)[0])
    _, keys = _run(tmp_path, capsys)
    before = _bytes(tmp_path / "out")
    (tmp_path / "out" / "merged.npy").unlink()  # one output to write again
    reads.clear()
    _run(tmp_path, capsys)
    assert reads == [keys["merge"]]  # not src, split or tune: only what is written
    assert _bytes(tmp_path / "out") == before
    reads.clear()
    _run(tmp_path, capsys, "--sheet", tmp_path / "sheet.png")  # the sheet shows every step
    assert sorted(reads) == sorted(keys.values())


def test_a_damaged_entry_is_found_when_read(tmp_path, capsys, reads):
    write_normal_png(tmp_path / "n.png", sphere_normals(40, 56)[0])
    first, keys = _run(tmp_path, capsys)
    store = DiskStore(tmp_path / "cache")
    for nid in ("split", "merge"):  # flip a byte of every array: only a read can tell
        for f in store.path_of(keys[nid]).glob("*.npy"):
            data = bytearray(f.read_bytes())
            data[-1] ^= 0xFF
            f.write_bytes(bytes(data))
    reads.clear()
    rep, _ = _run(tmp_path, capsys, out="out2")  # new outputs: the entries are read
    statuses = {n: r["status"] for n, r in rep["nodes"].items()}
    assert statuses["merge"] == "computed" and statuses["split"] == "computed"
    assert keys["merge"] in reads and keys["split"] in reads
    assert _bytes(tmp_path / "out2") == _bytes(tmp_path / "out")


# -- what a node's function may return ------------------------------------------------------

@declare("_two_out", version="1", outputs=[Out("a", "height"), Out("b", "height")],
         params=[Choice("how", "dict", ["dict", "tuple", "short", "three", "list"],
                         "what to return")])
def _two_out(how, ctx):
    a, b = np.zeros((2, 3), np.float32), np.ones((2, 3), np.float32)
    return {"dict": {"a": a, "b": b}, "tuple": (a, b), "short": {"a": a},
            "three": (a, b, a), "list": [a, b]}[how]


def _plan(tmp_path, how):
    base = default_registry()
    reg = Registry(list(base.specs.values()) + [_two_out.spec], list(base.writers.values()))
    recipe = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          t: {{type: _two_out, params: {{how: {how}}}}}
        outputs:
          b.npy: t.b
        """, name=f"{how}.yaml")
    return prepare(recipe, reg)


@pytest.mark.parametrize("how", ["dict", "tuple"])
def test_a_dict_or_a_tuple_names_the_outputs(tmp_path, how):
    ex = execute(_plan(tmp_path, how), DiskStore(tmp_path / "c"), Context(quiet=True))
    assert float(ex.outputs[("t", "b")][0, 0]) == 1.0


@pytest.mark.parametrize("how, says", [("short", "returned no value for output(s) b"),
                                       ("three", "returned 3 values for 2 outputs"),
                                       ("list", "must return a dict of its outputs a, b")])
def test_what_does_not_name_every_output_is_a_failure_of_the_node(tmp_path, how, says):
    with pytest.raises(NodeFailed) as e:
        execute(_plan(tmp_path, how), DiskStore(tmp_path / "c"), Context(quiet=True))
    assert says in str(e.value.__cause__ or e.value)


def test_a_cached_step_hands_on_its_ports_unread_until_looked_up(tmp_path, reads):
    plan = _plan(tmp_path, "dict")
    store = DiskStore(tmp_path / "c")
    execute(plan, store, Context(quiet=True))
    seen = {}
    execute(plan, store, Context(quiet=True),
            on_done=lambda step, result, values: seen.update(r=result, v=values))
    assert seen["r"].status == "cached"
    values = seen["v"]
    before = len(reads)
    assert len(values) == 2 and sorted(values) == ["a", "b"]
    assert len(reads) == before  # counting and listing the ports reads nothing
    assert float(values["a"].max()) == 0.0 and len(reads) == before + 1


def test_the_report_marks_the_node_that_failed_and_only_it(tmp_path):
    normals = np.zeros((6, 8, 3), np.float32)
    normals[..., 2] = 1.0
    np.save(tmp_path / "n.npy", normals)
    np.save(tmp_path / "m.npy", np.zeros((6, 8), bool))  # no foreground: the solve refuses it
    recipe = write_recipe(tmp_path, """
        version: 1
        nodes:
          src: {type: load_normals, params: {path: n.npy}}
          mask: {type: load_mask, params: {path: m.npy}}
          grad: {type: gradient, in: {normals: src}}
          relief: {type: solve, in: {gradient: grad, mask: mask}}
          look: {type: shade, in: {height: relief}}
        outputs:
          look.png: look
        """)
    res = api.run(str(recipe), cache_dir=tmp_path / "c", check=False)
    assert not res.ok
    nodes = res.report["nodes"]
    assert nodes["relief"].get("failed") is True and nodes["relief"]["status"] == "skipped"
    assert all("failed" not in nodes[n] for n in ("src", "mask", "grad"))
    assert nodes["src"]["status"] == "computed"


_ALIVE: dict = {}  # node -> a weak reference to its value
_SEEN: list = []  # which of them were alive as each _inc step ran


@declare("_make", version="1", outputs=[Out("height", "height")])
def _make(ctx):
    return np.ones((64, 64), np.float32)


@declare("_inc", version="1", inputs=[In("height", "height")], outputs=[Out("height", "height")])
def _inc(height, ctx):
    _SEEN.append({n: ref() is not None for n, ref in _ALIVE.items()})
    return height + 1


def test_an_intermediate_value_is_let_go_once_its_last_reader_has_run(tmp_path):
    base = default_registry()
    reg = Registry(list(base.specs.values()) + [_make.spec, _inc.spec],
                   list(base.writers.values()))
    recipe = write_recipe(tmp_path, """
        version: 1
        nodes:
          a: {type: _make}
          b: {type: _inc, in: {height: a}}
          c: {type: _inc, in: {height: b}}
          d: {type: _inc, in: {height: c}}
        outputs:
          d.npy: d
        """, name="chain.yaml")
    _ALIVE.clear()
    _SEEN.clear()

    def done(step, result, values):
        if step.id in ("a", "b"):
            _ALIVE[step.id] = weakref.ref(values["height"])

    ex = execute(prepare(recipe, reg), NullStore(), Context(quiet=True), on_done=done)
    seen = _SEEN  # what was alive when b, c and d computed
    assert seen[0] == {"a": True}  # b reads a
    assert seen[1] == {"a": False, "b": True}  # a's only reader has run
    assert seen[2] == {"a": False, "b": False}
    assert float(ex.outputs[("d", "height")][0, 0]) == 4.0


def test_the_report_gives_each_stage_and_each_node_to_the_microsecond(tmp_path):
    normals = np.zeros((6, 8, 3), np.float32)
    normals[..., 2] = 1.0
    np.save(tmp_path / "n.npy", normals)
    recipe = write_recipe(tmp_path, """
        version: 1
        nodes:
          src: {type: load_normals, params: {path: n.npy}}
          grad: {type: gradient, in: {normals: src}}
          relief: {type: solve, in: {gradient: grad}}
        outputs:
          height.npy: relief
        """, name="small.yaml")
    res = api.run(str(recipe), cache_dir=tmp_path / "c", out=tmp_path / "out")
    stages = res.report["seconds"]
    assert set(stages) == {"execute", "outputs"} and all(v >= 0 for v in stages.values())
    assert (tmp_path / "out" / "height.npy").is_file()
    for node in res.report["nodes"].values():
        assert node["seconds"] >= 0 and node["seconds"] == round(node["seconds"], 6)
    assert any(node["seconds"] > 0 for node in res.report["nodes"].values())
