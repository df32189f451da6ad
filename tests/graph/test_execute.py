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


# -- in process: the parts of a run, with nodes declared here -----------------------------------
from graph import execute as ex_mod  # noqa: E402
from graph.errors import InputDataError, ParamError, UserError  # noqa: E402
from graph.execute import NodeResult, _check_sizes, _normalise_outputs, _Outputs, _Values  # noqa: E402,E501
from graph.node import Float, Int  # noqa: E402
from graph.plan import Source, Step  # noqa: E402

_LOG: list = []  # (node type, what) as the nodes declared here run


@declare("_src", version="1", outputs=[Out("height", "height")],
         params=[Int("h", 4, "rows", ge=1), Int("w", 5, "columns", ge=1),
                 Float("v", 1.0, "value")])
def _src(h, w, v, ctx):
    _LOG.append(("_src", v))
    return np.full((h, w), v, np.float32)


@declare("_add", version="1", inputs=[In("a", "height"), In("b", "height", optional=True)],
         outputs=[Out("height", "height")])
def _add(a, b, ctx):
    _LOG.append(("_add", None))
    return a + (0 if b is None else b)


@declare("_any", version="1", inputs=[In("a", "height"), In("x", "any")],
         outputs=[Out("height", "height")])
def _any(a, x, ctx):
    return a


@declare("_loose", version="1", inputs=[In("a", "height"), In("b", "height")],
         outputs=[Out("height", "height")], same_size=False)
def _loose(a, b, ctx):
    return a


@declare("_fail", version="1", inputs=[In("a", "height")], outputs=[Out("height", "height")],
         params=[Choice("how", "user", ["user", "memory", "internal", "interrupt", "field"],
                        "how it fails")])
def _fail(a, how, ctx):
    if how == "user":
        raise InputDataError("the data is bad", field="in")
    if how == "field":
        raise ParamError("the param is bad", field="how")
    if how == "memory":
        raise MemoryError("12 GiB")
    if how == "interrupt":
        raise KeyboardInterrupt
    raise ZeroDivisionError("oops")


@declare("_reader", version="1", outputs=[Out("height", "height")],
         params=[Int("n", 1, "files read")])
def _reader(n, ctx):
    total = 0.0
    for i in range(n):
        path = _SIDE / f"side{i}.bin"
        ctx.read_file(path, name=f"side{i}.bin")
        total += len(path.read_bytes())
    _LOG.append(("_reader", total))
    return np.full((2, 2), total, np.float32)


_SIDE = None  # the folder of the side files _reader reads


def _reg():
    base = default_registry()
    mine = [_src.spec, _add.spec, _any.spec, _loose.spec, _fail.spec, _reader.spec]
    return Registry(list(base.specs.values()) + mine, list(base.writers.values()))


def _prep(tmp_path, nodes, outputs="  out.npy: top\n", name="r.yaml"):
    text = "version: 1\nnodes:\n" + nodes + "outputs:\n" + outputs
    return prepare(write_recipe(tmp_path, text, name=name), _reg())


def _step(spec, inputs=()):
    return Step(id="n", spec=spec, params={}, inputs={p: Source(p, "height") for p in inputs})


def test_values_of_a_cached_step_are_loaded_once_and_only_when_looked_up():
    calls = []
    vals = _Values({"a": "height", "b": "mask"}, lambda: calls.append(1) or {"a": 1, "b": 2})
    assert len(vals) == 2 and list(vals) == ["a", "b"] and calls == []
    assert vals["a"] == 1 and vals["b"] == 2 and dict(vals) == {"a": 1, "b": 2}
    assert calls == [1]


def test_execution_outputs_read_a_cached_steps_port_when_looked_up():
    vals = _Values({"a": "height", "b": "height"}, lambda: {"a": "A", "b": "B"})
    outs = _Outputs()
    outs[("n", "b")] = vals
    outs[("m", "height")] = "plain"
    assert outs[("n", "b")] == "B" and outs.get(("m", "height")) == "plain"
    assert outs.get(("x", "y")) is None and outs.get(("x", "y"), 7) == 7
    assert outs.items() == [(("n", "b"), "B"), (("m", "height"), "plain")]
    assert outs.values() == ["B", "plain"]


def test_a_node_result_starts_computed_nothing_failed_nothing_summarised():
    r = NodeResult("n", "t", "computed")
    assert (r.seconds, r.key, r.failed, r.results) == (0.0, None, False, {})


def test_a_node_failure_names_the_node_and_the_fault():
    err = NodeFailed("relief", ValueError("bad"))
    assert str(err) == "node 'relief' failed: ValueError: bad"
    assert err.node == "relief" and isinstance(err.original, ValueError)


def test_inputs_of_different_sizes_are_refused_naming_each_width_by_height():
    step = _step(_add.spec, ["a", "b"])
    _check_sizes(step, {"a": np.zeros((2, 3), np.float32), "b": np.zeros((2, 3), np.float32)})
    _check_sizes(step, {"a": np.zeros((2, 3), np.float32), "b": None})  # unconnected
    with pytest.raises(InputDataError) as e:
        _check_sizes(step, {"a": np.zeros((2, 3), np.float32), "b": np.zeros((4, 3))})
    assert e.value.message == ("inputs of different sizes meet here (a is 3x2, b is 3x4, "
                               "width x height)")
    assert e.value.field == "in"


def test_an_input_of_any_type_counts_its_size_when_it_is_a_picture():
    step = _step(_any.spec, ["a", "x"])
    with pytest.raises(InputDataError, match=r"a is 3x2, x is 5x4"):
        _check_sizes(step, {"a": np.zeros((2, 3)), "x": np.zeros((4, 5, 3))})
    _check_sizes(step, {"a": np.zeros((2, 3)), "x": np.zeros(7)})  # a line of numbers: no size
    _check_sizes(step, {"a": np.zeros((2, 3)), "x": [[0] * 9] * 9})  # not an array: no size


def test_a_node_that_does_not_ask_for_one_size_takes_any_sizes():
    step = Step(id="n", spec=_loose.spec, params={},
                inputs={"a": Source("s", "height"), "b": Source("t", "height")})
    out = ex_mod.run_step(step, {"a": np.zeros((2, 3), np.float32),
                                 "b": np.zeros((5, 5), np.float32)}, Context(quiet=True))
    assert out["height"].shape == (2, 3)
    with pytest.raises(InputDataError):
        ex_mod.run_step(_step(_add.spec, ["a", "b"]), {"a": np.zeros((2, 3), np.float32),
                                                        "b": np.zeros((5, 5), np.float32)},
                        Context(quiet=True))


def test_outputs_are_checked_made_canonical_and_read_only():
    step = _step(_src.spec)
    out = _normalise_outputs(step, np.zeros((2, 2), np.float64))
    assert out["height"].dtype == np.float32 and not out["height"].flags.writeable
    out = _normalise_outputs(step, {"height": np.ones((2, 2)), "extra": 5})  # extras dropped
    assert list(out) == ["height"]
    with pytest.raises(TypeError) as e:
        _normalise_outputs(step, (np.zeros((2, 2)), np.zeros((2, 2))))  # one output: a value
    assert str(e.value).startswith("output 'height': expected a numpy array for height")
    with pytest.raises(TypeError, match="output 'height': height must have 2 dimensions"):
        _normalise_outputs(step, np.zeros(3))


def test_a_tuple_for_two_outputs_must_have_two_values():
    plan_step = Step(id="t", spec=_two_out.spec, params={}, inputs={})
    a, b = np.zeros((1, 1), np.float32), np.ones((1, 1), np.float32)
    out = _normalise_outputs(plan_step, (a, b))
    assert float(out["b"][0, 0]) == 1.0 and float(out["a"][0, 0]) == 0.0
    for bad in ((a,), (a, b, a)):
        with pytest.raises(TypeError, match=f"returned {len(bad)} values for 2 outputs"):
            _normalise_outputs(plan_step, bad)
    with pytest.raises(TypeError, match="returned no value for output.s. a, b"):
        _normalise_outputs(plan_step, {})


def test_a_step_gets_its_inputs_its_params_by_python_name_and_ctx():
    seen = {}

    @declare("_kw", version="1", inputs=[In("a", "height", optional=True)],
             outputs=[Out("height", "height")], params=[Float("lambda", 0.5, "weight")])
    def _kw(a, lambda_, ctx):
        seen.update(a=a, lam=lambda_, ctx=ctx)
        return np.zeros((1, 1))

    ctx = Context(quiet=True)
    ex_mod.run_step(Step(id="k", spec=_kw.spec, params={"lambda": 2.0}, inputs={}), {}, ctx)
    assert seen == {"a": None, "lam": 2.0, "ctx": ctx}


def test_a_stored_map_over_the_pixel_limit_is_not_handed_out(tmp_path):
    store = DiskStore(tmp_path / "c")
    store.put("k" * 64, {"h": "height", "m": "mesh"},
              {"h": np.zeros((4, 5), np.float32), "m": _mesh()})
    ports = {"h": "height", "m": "mesh"}
    assert ex_mod._over_limit(store, "k" * 64, ports, 19) is True
    assert ex_mod._over_limit(store, "k" * 64, ports, 20) is False  # 4 x 5 is allowed
    assert ex_mod._over_limit(store, "x" * 64, ports, 1) is False  # absent


def _mesh():
    from graph.types import Mesh

    return Mesh(np.zeros((3, 3)), [[0, 1, 2]])


def test_a_side_key_covers_each_side_files_name_and_bytes_in_any_order(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    a.write_bytes(b"one")
    b.write_bytes(b"two")
    files = [{"path": str(a), "name": "a.bin"}, {"path": str(b), "name": "b.bin"}]
    key = ex_mod.side_key("k0", files)
    assert len(key) == 64 and key != "k0"
    assert ex_mod.side_key("k0", files[::-1]) == key  # the order they were read in: no matter
    assert ex_mod.side_key("k1", files) != key
    assert ex_mod.side_key("k0", [files[0], {**files[1], "name": "c.bin"}]) != key
    b.write_bytes(b"TWO")
    assert ex_mod.side_key("k0", files) != key
    b.unlink()
    assert ex_mod.side_key("k0", files) is None  # gone: the node computes again
    assert ex_mod.side_key("k0", [{"name": "x"}]) is None  # a record without a path


def test_a_run_computes_then_finds_every_step_in_the_store(tmp_path):
    _LOG.clear()
    plan = _prep(tmp_path, "  s: {type: _src, params: {v: 2.0}}\n"
                           "  top: {type: _add, in: {a: s, b: s}}\n"
                           "  unused: {type: _src}\n")
    assert plan.skipped == ["unused"]
    store = DiskStore(tmp_path / "c")
    started, done = [], []
    ex = execute(plan, store, Context(quiet=True), on_start=lambda s: started.append(s.id),
                 on_done=lambda s, r, v: done.append((s.id, r.status, float(v["height"][0, 0]))))
    assert started == ["s", "top"] and done == [("s", "computed", 2.0), ("top", "computed", 4.0)]
    assert _LOG == [("_src", 2.0), ("_add", None)]
    assert ex.results["unused"].status == "skipped" and not ex.results["unused"].failed
    assert ex.results["unused"].type == "_src"
    assert all(not ex.results[n].failed and ex.results[n].key == ex.keys[n] for n in ("s", "top"))
    assert list(ex.outputs) == [("top", "height")] and float(ex.outputs[("top", "height")][0, 0]) == 4
    _LOG.clear()
    again = execute(plan, store, Context(quiet=True))
    assert _LOG == [] and {again.results[n].status for n in ("s", "top")} == {"cached"}
    assert again.keys == ex.keys
    assert float(again.outputs[("top", "height")][1, 1]) == 4.0
    other = _prep(tmp_path, "  s: {type: _src, params: {v: 3.0}}\n"
                            "  top: {type: _add, in: {a: s, b: s}}\n", name="r2.yaml")
    third = execute(other, store, Context(quiet=True))
    assert third.keys["s"] != ex.keys["s"] and third.keys["top"] != ex.keys["top"]
    assert float(third.outputs[("top", "height")][0, 0]) == 6.0


def test_a_stored_map_larger_than_the_runs_limit_is_computed_and_refused_again(tmp_path):
    plan = _prep(tmp_path, "  top: {type: _src, params: {h: 4, w: 5}}\n")
    store = DiskStore(tmp_path / "c")
    execute(plan, store, Context(quiet=True))
    _LOG.clear()
    ex = execute(plan, store, Context(quiet=True, max_pixels=19))
    assert ex.results["top"].status == "computed" and _LOG == [("_src", 1.0)]
    ex = execute(plan, store, Context(quiet=True, max_pixels=20))
    assert ex.results["top"].status == "cached"


def test_a_damaged_entry_read_later_is_computed_again_and_counted(tmp_path):
    plan = _prep(tmp_path, "  s: {type: _src}\n  top: {type: _add, in: {a: s}}\n")
    store = DiskStore(tmp_path / "c")
    first = execute(plan, store, Context(quiet=True))
    for f in store.path_of(first.keys["s"]).glob("*.npy"):
        data = bytearray(f.read_bytes())
        data[-1] ^= 0xFF
        f.write_bytes(bytes(data))
    store.remove(first.keys["top"])  # top computes: it reads s, whose entry is damaged
    _LOG.clear()
    ex = execute(plan, store, Context(quiet=True))
    assert _LOG == [("_src", 1.0), ("_add", None)]
    assert ex.results["s"].status == "computed" and not ex.results["s"].failed
    assert ex.results["s"].seconds > 0 and ex.results["top"].status == "computed"
    assert store.get(first.keys["s"], {"height": "height"}) is not None  # stored again


@pytest.mark.parametrize("how", ["user", "field"])
def test_a_users_error_in_a_node_is_located_at_the_node(tmp_path, how):
    plan = _prep(tmp_path, f"  s: {{type: _src}}\n  top: {{type: _fail, in: {{a: s}}, "
                           f"params: {{how: {how}}}}}\n")
    with pytest.raises(UserError) as e:
        execute(plan, NullStore(), Context(quiet=True))
    assert e.value.node == "top" and e.value.file == plan.recipe.file
    assert e.value.field == {"user": "in", "field": "params.how"}[how]


def test_running_out_of_memory_in_a_node_is_a_users_error_naming_it(tmp_path):
    plan = _prep(tmp_path, "  s: {type: _src}\n  top: {type: _fail, in: {a: s}, "
                           "params: {how: memory}}\n")
    with pytest.raises(InputDataError) as e:
        execute(plan, NullStore(), Context(quiet=True))
    assert e.value.message == ("not enough memory (12 GiB); are the sizes or params much "
                               "larger than intended?")
    assert e.value.node == "top" and e.value.file == plan.recipe.file
    assert e.value.__cause__ is None and e.value.__suppress_context__


def test_an_internal_fault_is_wrapped_with_its_node_and_an_interrupt_is_not(tmp_path):
    plan = _prep(tmp_path, "  s: {type: _src}\n  top: {type: _fail, in: {a: s}, "
                           "params: {how: internal}}\n")
    with pytest.raises(NodeFailed) as e:
        execute(plan, NullStore(), Context(quiet=True))
    assert e.value.node == "top" and isinstance(e.value.__cause__, ZeroDivisionError)
    plan = _prep(tmp_path, "  s: {type: _src}\n  top: {type: _fail, in: {a: s}, "
                           "params: {how: interrupt}}\n", name="i.yaml")
    with pytest.raises(KeyboardInterrupt):
        execute(plan, NullStore(), Context(quiet=True))


def test_a_key_that_cannot_read_its_input_file_is_a_users_error(tmp_path, monkeypatch):
    plan = _prep(tmp_path, "  top: {type: _src}\n")

    def unreadable(*a, **kw):
        raise PermissionError(13, "Permission denied", "h.npy")

    monkeypatch.setattr(ex_mod, "node_key", unreadable)
    with pytest.raises(UserError) as e:
        execute(plan, NullStore(), Context(quiet=True))
    assert e.value.message.startswith("cannot read an input file: ")
    assert "Permission denied" in e.value.message and e.value.node == "top"


def test_the_before_compute_hooks_run_once_before_the_first_step_that_computes(tmp_path,
                                                                              monkeypatch):
    calls = []
    monkeypatch.setattr(ex_mod, "before_compute_hooks",
                        lambda: [lambda plan, steps: calls.append([s.id for s in steps])])
    plan = _prep(tmp_path, "  s: {type: _src}\n  m: {type: _add, in: {a: s}}\n"
                           "  top: {type: _add, in: {a: m}}\n")
    store = DiskStore(tmp_path / "c")
    execute(prepare(write_recipe(tmp_path, "version: 1\nnodes:\n  s: {type: _src}\n"
                                 "outputs:\n  s.npy: s\n", name="s.yaml"), _reg()),
            store, Context(quiet=True))
    calls.clear()
    execute(plan, store, Context(quiet=True))
    assert calls == [["m", "top"]]  # s was cached: the first step computed is m
    calls.clear()
    execute(plan, store, Context(quiet=True))
    assert calls == []  # nothing computes: no hook


def test_a_cancelled_run_stops_before_its_next_node(tmp_path):
    import threading

    cancel = threading.Event()
    plan = _prep(tmp_path, "  s: {type: _src}\n  top: {type: _add, in: {a: s}}\n")
    seen = []

    def done(step, result, values):
        seen.append(step.id)
        cancel.set()

    from graph.context import Cancelled

    with pytest.raises(Cancelled):
        execute(plan, NullStore(), Context(quiet=True, cancel=cancel), on_done=done)
    assert seen == ["s"]


def test_a_node_that_read_side_files_is_found_again_under_their_bytes(tmp_path):
    global _SIDE
    _SIDE = tmp_path
    (tmp_path / "side0.bin").write_bytes(b"abc")
    plan = _prep(tmp_path, "  top: {type: _reader}\n")
    store = DiskStore(tmp_path / "c")
    _LOG.clear()
    first = execute(plan, store, Context(quiet=True))
    assert first.files_read["top"] == [{"path": str(tmp_path / "side0.bin"),
                                        "name": "side0.bin"}]
    assert float(first.outputs[("top", "height")][0, 0]) == 3.0
    key0 = ex_mod.node_key(plan.steps[0].spec, plan.steps[0].params, {},
                           code=store.code_fingerprint(_reader))
    assert first.keys["top"] == ex_mod.side_key(key0, first.files_read["top"]) != key0
    assert store.get_side_files(key0) == first.files_read["top"]
    _LOG.clear()
    again = execute(plan, store, Context(quiet=True))
    assert _LOG == [] and again.results["top"].status == "cached"
    assert again.keys["top"] == first.keys["top"] and again.files_read == first.files_read
    (tmp_path / "side0.bin").write_bytes(b"abcdefg")  # a side file changed: computed again
    third = execute(plan, store, Context(quiet=True))
    assert _LOG == [("_reader", 7.0)] and third.results["top"].status == "computed"
    assert third.keys["top"] != first.keys["top"]
    assert float(third.outputs[("top", "height")][0, 0]) == 7.0
    (tmp_path / "side0.bin").unlink()  # unreadable now: the node runs (and fails) again
    with pytest.raises(NodeFailed):
        execute(plan, store, Context(quiet=True))


def test_a_node_that_read_no_side_file_keeps_its_own_key(tmp_path):
    global _SIDE
    _SIDE = tmp_path
    plan = _prep(tmp_path, "  top: {type: _reader, params: {n: 0}}\n")
    store = DiskStore(tmp_path / "c")
    ex = execute(plan, store, Context(quiet=True))
    key0 = ex_mod.node_key(plan.steps[0].spec, plan.steps[0].params, {},
                           code=store.code_fingerprint(_reader))
    assert ex.keys["top"] == key0 and ex.files_read == {}
    assert store.get_side_files(key0) is None


def test_summaries_of_table_outputs_go_into_the_result(tmp_path):
    from graph.types import Table

    @declare("_tab", version="1", outputs=[Out("t", "table"), Out("h", "height")])
    def _tab(ctx):
        return {"t": Table(("a",), ((1,),)), "h": np.zeros((1, 1))}

    base = _reg()
    reg = Registry(list(base.specs.values()) + [_tab.spec], list(base.writers.values()))
    plan = prepare(write_recipe(tmp_path, "version: 1\nnodes:\n  top: {type: _tab}\n"
                                "outputs:\n  h.npy: top.h\n", name="t.yaml"), reg)
    store = DiskStore(tmp_path / "c")
    for status in ("computed", "cached"):
        ex = execute(plan, store, Context(quiet=True))
        assert ex.results["top"].status == status
        assert ex.results["top"].results == {"t": {"columns": ["a"], "rows": [[1]]}}
