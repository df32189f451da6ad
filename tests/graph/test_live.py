"""Cancellation through ctx, and the live session: re-planning, only the upstream nodes,
superseded work cancelled and run again with the newest params, concurrent changes."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from graph.cache import DiskStore, MemoryStore, NullStore, Store
from graph.context import Cancelled, Context
from graph.errors import OverrideError, ParamError, UserError
from graph.execute import execute
from graph.live import Session
from graph.node import Bool, Float, In, Out, declare
from graph.plan import prepare
from graph.registry import Registry, default_registry
from tests.helpers import write_recipe

CALLS: list = []
STARTED = threading.Event()


@declare("_hold", version="1", inputs=[In("height", "height")],
         outputs=[Out("height", "height")],
         params=[Bool("hold", False, "wait until cancelled"), Float("k", 1.0, ge=0, le=10)])
def _hold_node(height, hold, k, ctx):
    CALLS.append(("start", hold, k))
    STARTED.set()
    with ctx.progress(10**6, "hold") as bar:
        for _ in range(10**6 if hold else 1):
            threading.Event().wait(0.001)
            try:
                bar.update(1)
            except Cancelled:
                CALLS.append(("cancelled", hold, k))
                raise
    CALLS.append(("done", hold, k))
    return height * k


@pytest.fixture()
def registry():
    base = default_registry()
    return Registry(list(base.specs.values()) + [_hold_node.spec], list(base.writers.values()))


RECIPE = """
version: 1
nodes:
  flat: {type: load_height, params: {path: h.npy}}
  held: {type: _hold, in: {height: flat}}
  look: {type: shade, in: {height: held}}
  other: {type: shade, in: {height: flat}}
outputs:
  look.png: look
"""


@pytest.fixture()
def recipe(tmp_path):
    np.save(tmp_path / "h.npy", np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8))
    return write_recipe(tmp_path, RECIPE)


def test_cancel_flag_stops_before_the_next_node(recipe, registry):
    plan = prepare(recipe, registry)
    event = threading.Event()
    event.set()
    started = []
    with pytest.raises(Cancelled):
        execute(plan, NullStore(), Context(quiet=True, cancel=event),
                on_start=lambda s: started.append(s.id))
    assert started == []


def test_progress_updates_check_the_flag_and_report():
    event = threading.Event()
    seen = []
    ctx = Context(quiet=True, cancel=event, on_progress=lambda *a: seen.append(a)).for_node("n")
    with ctx.progress(5, "work") as bar:
        bar.update(2)
        event.set()
        with pytest.raises(Cancelled):
            bar.update(1)
    assert seen == [("n", 2, 5), ("n", 3, 5)]
    ctx.cancel.clear()
    ctx.check_cancelled()  # no longer cancelled: nothing raised


def _session(recipe, registry, tmp_path, **kw):
    return Session(recipe, registry, MemoryStore(DiskStore(tmp_path / "cache")), **kw)


def test_only_the_nodes_upstream_of_the_preview_run(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        r = s.result("other", 0, timeout=60)
        states = s.status()["nodes"]
        assert r.types == {"image": "image"} and r.change == 0
        assert states["flat"]["state"] == "computed" and states["other"]["state"] == "computed"
        assert states["held"]["state"] == "idle" and states["look"]["state"] == "idle"
    finally:
        s.close()


def test_a_node_read_back_for_the_same_change_stays_computed(recipe, registry, tmp_path):
    """A second request of the same change reads the node from memory; its state stays
    what the change did to it (computed, with its seconds), not "cached"; a new change
    that finds it in the cache says cached."""
    s = _session(recipe, registry, tmp_path)
    try:
        s.result("other", 0, timeout=60)
        first = s.status()["nodes"]["flat"]
        assert first["state"] == "computed" and first["change"] == 0
        s.result("look", 0, timeout=60)  # reads flat back from memory
        again = s.status()["nodes"]["flat"]
        assert (again["state"], again["seconds"], again["change"]) == \
            ("computed", first["seconds"], 0)
        n = s.set("other", "azimuth", 30.0)
        s.result("other", n, timeout=60)
        later = s.status()["nodes"]["flat"]
        assert later["state"] == "cached" and later["change"] == n
    finally:
        s.close()


def test_change_cancels_running_work_and_reruns_with_newest_params(recipe, registry, tmp_path):
    CALLS.clear()
    STARTED.clear()
    s = _session(recipe, registry, tmp_path)
    try:
        n1 = s.set("held", "hold", True)
        fut = s.request("look", n1)
        assert STARTED.wait(30)
        n2 = s.set("held", "hold", False)
        n3 = s.set("held", "k", 2.0)  # a burst of changes: one more run, not one each
        r = fut.result(60)
        assert r.change == n3 == n2 + 1
        assert ("cancelled", True, 1.0) in CALLS
        assert CALLS[-1] == ("done", False, 2.0)
        assert [c for c in CALLS if c[0] == "start"][-1] == ("start", False, 2.0)
        assert len([c for c in CALLS if c[0] == "start"]) <= 3
        flat = np.load(tmp_path / "h.npy")
        from nodes.shade import lambert_shade
        assert np.allclose(r.values["image"], lambert_shade(flat * 2.0))
    finally:
        s.close()


class _Recorder(Store):
    """A wrapped store that only records what is written, and whether a node ran then."""

    enabled = True

    def __init__(self):
        self.written = []

    def get(self, key, ports):
        return None

    def put(self, key, ports, values):
        self.written.append((key, STARTED.is_set() and CALLS[-1][0] == "start"))


def test_results_reach_the_disk_cache_when_the_session_is_idle(recipe, registry, monkeypatch):
    import graph.live as live

    CALLS.clear()
    STARTED.clear()
    monkeypatch.setattr(live, "WRITE_AFTER_IDLE", 0.3)
    inner = _Recorder()
    mem = MemoryStore(inner, write_behind=True)
    s = Session(recipe, registry, mem)
    try:
        n1 = s.set("held", "hold", True)
        fut = s.request("look", n1)
        assert STARTED.wait(30)
        threading.Event().wait(0.5)
        assert inner.written == [] and mem.pending == 1  # `flat` waits while `held` runs
        s.set("held", "hold", False)
        fut.result(60)
        for _ in range(3000):  # written once the session has been idle for 0.3 s
            if len(inner.written) == 3:
                break
            threading.Event().wait(0.01)
        assert len(inner.written) == 3 and not any(running for _, running in inner.written)
        assert mem.dropped == 0
    finally:
        s.close()


def test_close_writes_what_waits_for_an_idle_moment(recipe, registry, monkeypatch):
    import graph.live as live

    monkeypatch.setattr(live, "WRITE_AFTER_IDLE", 600.0)
    inner = _Recorder()
    s = Session(recipe, registry, MemoryStore(inner, write_behind=True))
    s.result("look", 0, timeout=60)
    assert inner.written == []
    s.close()
    assert len(inner.written) == 3


def test_refused_value_changes_nothing_and_says_what_the_cli_says(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        with pytest.raises(ParamError) as err:
            s.set("held", "k", 11)
        assert s.change == 0 and s.value("held", "k") == 1.0
        assert str(err.value) == (f"{recipe}: node 'held': --set held.k: 11.0 is out of range: "
                                  "must be <= 10")
        with pytest.raises(OverrideError, match="did you mean 'hold'"):
            s.set("held", "holt", True)
    finally:
        s.close()


def test_concurrent_changes_are_numbered_once_each(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    got = []
    lock = threading.Lock()

    def worker(i):
        for j in range(10):
            n = s.set("held", "k", (i * 10 + j) / 10)
            with lock:
                got.append(n)

    try:
        threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(got) == list(range(1, 41))
        r = s.result("held", 40, timeout=60)
        assert r.change == 40
        assert np.allclose(r.values["height"], np.load(tmp_path / "h.npy") * s.value("held", "k"))
    finally:
        s.close()


def test_undo_redo(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        s.set("held", "k", 2.0)
        s.set("held", "k", 3.0)
        assert s.undo() == 3 and s.value("held", "k") == 2.0
        assert s.undo() == 4 and s.value("held", "k") == 1.0
        assert s.undo() is None
        assert s.redo() == 5 and s.value("held", "k") == 2.0
        s.set("held", "k", 5.0)
        assert s.redo() is None  # a new change forgets what was undone
    finally:
        s.close()


def test_a_gesture_is_one_step_that_undoes_to_before_it_and_redoes_to_its_last_value(
        recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        for k in (2.0, 3.0, 4.0):  # one slider drag
            s.set("held", "k", k, gesture="drag-1")
        s.set("held", "k", 6.0)  # a typed value: a step of its own
        for k in (7.0, 8.0):
            s.set("held", "k", k, gesture="drag-2")
        assert s.history() == {"done": ["held.k = 4.0", "held.k = 6.0", "held.k = 8.0"],
                               "undone": []}
        s.undo()
        assert s.value("held", "k") == 6.0  # before the second drag's first change
        s.goto(0)
        assert s.value("held", "k") == 1.0 and len(s.history()["undone"]) == 3
        s.redo()
        assert s.value("held", "k") == 4.0  # the drag's last value, not its first
        s.goto(3)
        assert s.value("held", "k") == 8.0 and s.history()["undone"] == []
        with pytest.raises(OverrideError):
            s.goto(4)
    finally:
        s.close()


def test_a_gesture_over_several_params_undoes_each_of_them(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)  # as a preset applied live: one step
    try:
        az_look, az_other = s.value("look", "azimuth"), s.value("other", "azimuth")
        s.set("held", "k", 2.0, gesture="preset")
        s.set("look", "azimuth", 100.0, gesture="preset")
        s.set("look", "azimuth", 110.0, gesture="preset")  # the same param again: merged
        s.set("other", "azimuth", 120.0, gesture="preset")  # same name, another node
        assert s.history()["done"] == ["3 changes"]
        s.undo()
        assert (s.value("held", "k"), s.value("look", "azimuth"),
                s.value("other", "azimuth")) == (1.0, az_look, az_other)
        s.redo()
        assert (s.value("held", "k"), s.value("look", "azimuth"),
                s.value("other", "azimuth")) == (2.0, 110.0, 120.0)
    finally:
        s.close()


def test_restructure_adds_wires_and_undoes_a_node(recipe, registry, tmp_path):
    import dataclasses

    from graph.errors import DanglingReferenceError
    from graph.recipe import NodeEntry, load_recipe
    from graph.plan import build_plan
    from graph.params import resolve

    np.save(tmp_path / "h2.npy", np.full((8, 8), 3.0, np.float32))
    s = _session(recipe, registry, tmp_path)
    try:
        first = s.result("other", 0, timeout=60).values["image"]
        other = s.entry("other")
        added = NodeEntry("flat2", "load_height", {}, {"path": "h2.npy"})
        n = s.restructure({"flat2": added, "other": dataclasses.replace(
            other, inputs={"height": "flat2"})})
        assert n == 1 and s.change == 1
        assert list(s.recipe.nodes) == ["flat", "held", "look", "flat2", "other"]
        assert s.file_recipe.nodes.keys() == {"flat", "held", "look", "other"}
        assert s.references("flat2") == ["other.in.height"]
        assert s.references("flat") == ["held.in.height"]
        assert s.references("look") == ["outputs.look.png"]
        assert s.status()["nodes"]["flat2"]["state"] == "idle"
        flat_now = s.result("other", n, timeout=60).values["image"]
        assert not np.array_equal(flat_now, first)  # a constant height shades flat
        assert np.ptp(flat_now) == 0
        # a param of the new node changes like any other; undoing the node drops it
        s.set("flat2", "path", str(tmp_path / "h.npy"))
        assert s.undo() == 3 and s.value("flat2", "path") == str(tmp_path / "h2.npy")
        assert s.undo() == 4 and "flat2" not in s.recipe.nodes
        assert "flat2" not in s.status()["nodes"]
        assert s.entry("other").inputs == {"height": "flat"}
        assert np.array_equal(s.result("other", 4, timeout=60).values["image"], first)
        assert s.redo() == 5 and s.entry("other").inputs == {"height": "flat2"}
        assert s.redo() == 6 and s.value("flat2", "path") == str(tmp_path / "h.npy")
        # a refused structure changes nothing and says what a recipe file with it gets
        bad = dataclasses.replace(other, inputs={"height": "flat3"})
        with pytest.raises(DanglingReferenceError) as got:
            s.restructure({"other": bad})
        assert s.change == 6 and s.entry("other").inputs == {"height": "flat2"}
        broken = dataclasses.replace(load_recipe(recipe), nodes={
            **load_recipe(recipe).nodes, "other": bad})
        with pytest.raises(DanglingReferenceError) as cli:
            build_plan(broken, resolve(broken, registry), registry)
        assert str(got.value) == str(cli.value) and "flat3" in str(got.value)
        # reading the file again: the live recipe is the file's
        assert s.reload() == 7
        assert "flat2" not in s.recipe.nodes and "flat2" not in s.status()["nodes"]
        assert s.recipe is s.file_recipe
    finally:
        s.close()


def test_wire_reader_adds_a_reader_then_reuses_it(recipe, registry, tmp_path):
    np.save(tmp_path / "g.npy", np.full((8, 8), 2.0, np.float32))
    np.save(tmp_path / "h2.npy", np.full((8, 8), 3.0, np.float32))
    s = _session(recipe, registry, tmp_path)
    try:
        done = s.wire_reader("look", "height", "load_height", "path", "g.npy")
        assert done.added and done.node == "look_height" and done.replaced == "held"
        assert done.change == 1 == s.change
        assert s.entry("look").inputs == {"height": "look_height"}
        assert s.value("look_height", "path") == str(tmp_path / "g.npy")
        # the reader feeds only this input: it is given the new value (one change)
        again = s.wire_reader("look", "height", "load_height", "path", "h2.npy")
        assert not again.added and again.node == "look_height" and again.change == 2
        assert s.value("look_height", "path") == str(tmp_path / "h2.npy")
        # refused by reuse(params): another reader, with a fresh id
        other = s.wire_reader("look", "height", "load_height", "path", "g.npy",
                              reuse=lambda params: params["path"].endswith("g.npy"))
        assert other.added and other.node == "look_height_2" and other.replaced == "look_height"
        # the flat reader feeds two nodes: it is never changed for one of them
        shared = s.wire_reader("held", "height", "load_height", "path", "h2.npy")
        assert shared.added and s.value("flat", "path") == str(tmp_path / "h.npy")
        assert s.undo() == 5 and s.entry("held").inputs == {"height": "flat"}  # one step
        with pytest.raises(OverrideError, match="no node 'nope'"):
            s.wire_reader("nope", "height", "load_height", "path", "g.npy")
        with pytest.raises(UserError, match="file not found"):
            s.wire_reader("other", "height", "load_height", "path", "absent.npy")
        assert s.change == 5 and s.entry("other").inputs == {"height": "flat"}
    finally:
        s.close()


def test_snapshot_changed_params_and_save(recipe, registry, tmp_path):
    np.save(tmp_path / "g.npy", np.full((8, 8), 2.0, np.float32))
    s = _session(recipe, registry, tmp_path, sets=["held.k=2"])
    try:
        s.set("flat", "path", "g.npy")
        now = s.snapshot()
        assert now.change == 1 and now.recipe is s.recipe and now.plan is s.plan
        assert [st.id for st in now.plan.steps] == ["flat", "held", "look", "other"]
        assert s.changed_params() == {("held", "k"): 2.0, ("flat", "path"): "g.npy"}
        seen = {}

        def edit(text, nodes, values):
            seen.update(nodes=list(nodes), values=values)
            return text.replace("h.npy", "g.npy").replace(
                "_hold, in: {height: flat}}", "_hold, in: {height: flat}, params: {k: 2.0}}")

        dest = s.save(tmp_path / "saved.yaml", edit)
        assert dest == tmp_path / "saved.yaml" and "g.npy" in dest.read_text()
        assert seen == {"nodes": ["flat", "held", "look", "other"],
                        "values": {("held", "k"): 2.0, ("flat", "path"): "g.npy"}}
        # the saved file is now the session's recipe, holding the changes
        assert s.recipe.path == dest and s.recipe is s.file_recipe and s.changes == {}
        assert s.changed_params() == {}
        assert s.value("flat", "path") == str(tmp_path / "g.npy") and s.value("held", "k") == 2
    finally:
        s.close()


# -- in process: the session's small parts ------------------------------------------------------
from concurrent.futures import Future  # noqa: E402

from graph import live  # noqa: E402
from graph.execute import NodeFailed  # noqa: E402
from graph.recipe import NodeEntry  # noqa: E402


def _e(nid, **inputs):
    return NodeEntry(id=nid, type="t", inputs=dict(inputs), params={})


def test_error_info_of_a_users_mistake_an_internal_fault_and_anything_else():
    e = ParamError("too big", file="r.yaml", line=3, node="a", field="params.k")
    assert live.error_info(e) == {"error": str(e), "kind": "ParamError", "node": "a",
                                  "field": "params.k", "line": 3}
    f = NodeFailed("b", ValueError("boom"))
    assert live.error_info(f) == {"error": "internal error: node 'b' failed: ValueError: boom",
                                  "kind": "NodeFailed", "node": "b", "field": None, "line": None}
    assert live.error_info(KeyError("k")) == {"error": "internal error: KeyError: 'k'",
                                              "kind": "KeyError", "node": None, "field": None,
                                              "line": None}


def test_a_node_state_is_plain_data():
    st = live.NodeState(state="running", seconds=1.5, done=2, total=4, change=3)
    assert st.as_dict() == {"state": "running", "seconds": 1.5, "done": 2, "total": 4,
                            "change": 3, "error": None}
    assert live.NodeState().as_dict()["state"] == "idle"


@pytest.mark.parametrize("item, label", [
    (("param", "a", "k", 1, 2.5), "a.k = 2.5"),
    (("param", "a", "t", "x", "y" * 40), "a.t = " + "y" * 40),
    (("param", "a", "t", "x", "y" * 41), "a.t = " + "y" * 37 + "..."),
    (("param", "a", "v", None, [1, 2]), "a.v = [1, 2]"),
    (("param", "a", "v", None, None), "a.v = null"),
    (("nodes", {"n": None, "m": None}, {"n": "E", "m": "F"}), "add n, m"),
    (("nodes", {"n": "E"}, {"n": None}), "remove n"),
    (("nodes", {"n": "E", "m": "F"}, {"n": "E2", "m": "F2"}), "rewire n, m"),
    (("nodes", {"n": "E", "m": None}, {"n": None, "m": "F"}), "add m"),
    (("group", [1, 2, 3], None), "3 changes"),
    (("group", [1, 2], "preset soft"), "preset soft"),
])
def test_each_undo_step_has_a_short_label(item, label):
    assert live._label(item) == label


def test_waiters_on_a_removed_node_are_told_so_once():
    done, waiting = Future(), Future()
    done.set_result("old")
    live._gone("n", [(0, done), (1, waiting)], "r.yaml")
    assert done.result() == "old"
    err = waiting.exception()
    assert isinstance(err, OverrideError)
    assert (err.message, err.node, err.field, err.file) == (
        "node 'n' was removed from the recipe", "n", "node", "r.yaml")


def test_place_replaces_removes_and_puts_a_new_node_before_its_first_reader():
    a, b, c = _e("a"), _e("b", x="a"), _e("c", x="b.out")
    nodes = {"a": a, "b": b, "c": c}
    assert list(live._place(nodes, {"b": None})) == ["a", "c"]
    b2 = _e("b", x="n")
    got = live._place(nodes, {"n": _e("n"), "b": b2})
    assert list(got) == ["a", "n", "b", "c"] and got["b"] is b2
    got = live._place(nodes, {"n": _e("n"), "c": _e("c", x="n.port")})
    assert list(got) == ["a", "b", "n", "c"]  # "n.port" reads n
    assert list(live._place(nodes, {"z": _e("z")})) == ["a", "b", "c", "z"]  # no reader: last
    assert list(live._place(nodes, {"z": None})) == ["a", "b", "c"]  # nothing to remove
    got = live._place(nodes, {"p": _e("p"), "q": _e("q", x="p"), "a": _e("a", x="q")})
    assert list(got) == ["q", "a", "b", "c", "p"]  # p: no reader among the nodes yet
    assert nodes == {"a": a, "b": b, "c": c}  # the old ones are left as they were


def test_a_fresh_id_is_the_base_or_the_first_free_number_after_it():
    assert live._fresh_id("relief_height", {"a"}, "load") == "relief_height"
    assert live._fresh_id("relief_height", {"relief_height"}, "load") == "relief_height_2"
    taken = {"r_h", "r_h_2", "r_h_3"}
    assert live._fresh_id("r_h", taken, "load") == "r_h_4"
    assert live._fresh_id("Bad-Id", set(), "load") == "load"  # not an id: the fallback
    assert live._fresh_id("Bad-Id", {"load"}, "load") == "load_2"
    long = "n" * 80
    assert live._fresh_id(long, set(), "load") == "n" * 60


def test_yaml_text_gives_text_as_it_is_and_other_values_as_json():
    assert live._yaml_text("a b") == "a b"
    assert live._yaml_text(1.5) == "1.5" and live._yaml_text(True) == "true"
    assert live._yaml_text([1, "x"]) == '[1, "x"]' and live._yaml_text(None) == "null"


# -- a session's views and refusals ------------------------------------------------------------------
def test_names_a_session_refuses_say_what_the_command_line_says(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        with pytest.raises(OverrideError) as e:
            s.set("hled", "k", 2.0)
        assert e.value.message == "no node 'hled' in the recipe (did you mean 'held'?)"
        assert (e.value.node, e.value.field) == ("hled", "--set hled.k=2.0")
        with pytest.raises(OverrideError) as e:
            s.check_name("held", "kk")
        assert e.value.message == "node type '_hold' has no param 'kk' (did you mean 'k'?)"
        assert (e.value.node, e.value.field) == ("held", "--set held.kk")
        with pytest.raises(OverrideError) as e:
            s.check_name(5, "k")
        assert e.value.message == "no node '5' in the recipe"
        with pytest.raises(OverrideError) as e:
            s.check_name("held", 5)
        assert e.value.message.startswith("node type '_hold' has no param '5'")
        deep = 1
        for _ in range(200):
            deep = [deep]
        with pytest.raises(OverrideError, match="nested more than"):
            s.set("held", "k", deep)
        assert s.change == 0
        assert s.check_name("held", "k").name == "k"
    finally:
        s.close()


def test_requests_for_no_node_or_a_change_not_made_are_refused(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        with pytest.raises(OverrideError) as e:
            s.request("lok")
        assert e.value.message == "no node 'lok' in the recipe (did you mean 'look'?)"
        assert e.value.field == "node"
        with pytest.raises(OverrideError) as e:
            s.request("look", 3)
        assert e.value.message == "change 3 has not been made (the last is 0)"
        assert e.value.field == "after"
        with pytest.raises(OverrideError) as e:
            s.goto(-1)
        assert e.value.message == "there is no step -1 in the history (0 to 0)"
        assert e.value.field == "steps"
        with pytest.raises(OverrideError):
            s.goto("1")
        assert s.goto(0) is None
    finally:
        s.close()


def test_the_status_lists_the_changes_the_history_and_the_nodes(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path, sets=["held.k=2"])
    try:
        v0 = s.status()["version"]
        s.set("held", "k", 3.0)
        s.set("look", "azimuth", 10.0)
        st = s.status()
        assert st["change"] == 2 and st["version"] > v0
        assert st["changed"] == [{"node": "held", "param": "k"},
                                 {"node": "look", "param": "azimuth"}]
        assert st["undo"] == 2 and st["redo"] == 0 and st["startup"] == ["held.k=2"]
        assert st["history"] == {"done": ["held.k = 3.0", "look.azimuth = 10.0"], "undone": []}
        s.undo()
        st = s.status()
        assert st["undo"] == 1 and st["redo"] == 1
        assert st["history"]["undone"] == ["look.azimuth = 10.0"] == s.history()["undone"]
        assert set(st["nodes"]) == {"flat", "held", "look", "other"}
        assert st["nodes"]["look"]["state"] == "idle" and st["running"] is None
        assert st["queued"] == [] and st["blocked"] == {} and st["warnings"] == []
        assert set(st["memory"]) == {"bytes", "hits", "misses"} and st["time"] > 0
        assert s.startup_sets() == ["held.k=2"]
        assert s.value("held", "k") == 3.0 and s.source("held", "k") == "--set"
        assert s.source("other", "azimuth") == "default"  # never changed
    finally:
        s.close()


def test_warnings_are_kept_once_each_and_only_the_last_fifty(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        v = s.version
        s.warn("a")
        s.warn("a")
        assert s.status()["warnings"] == ["a"] and s.version == v + 1
        for i in range(60):
            s.warn(f"w{i}")
        assert s.status()["warnings"] == [f"w{i}" for i in range(10, 60)]
    finally:
        s.close()


def test_a_failed_node_blocks_its_descendants_and_is_shown_with_its_error(recipe, registry,
                                                                         tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        np.save(tmp_path / "h.npy", np.zeros((2, 2, 2, 2), np.float32))  # the loader refuses it
        with pytest.raises(UserError):
            s.result("look", 0, timeout=60)
        st = s.status()
        assert st["nodes"]["flat"]["state"] == "failed"
        assert st["nodes"]["flat"]["error"]["node"] == "flat"
        assert st["blocked"] == {"held": "flat", "look": "flat", "other": "flat"}
        assert st["nodes"]["look"]["state"] == "idle"  # shown blocked, not queued
    finally:
        s.close()


def test_the_lineage_follows_what_a_node_depends_on(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        look, other, held = s.lineage("look"), s.lineage("other"), s.lineage("held")
        assert len(look) == 32 and look != other and s.lineage("nope") == ""
        s.set("held", "k", 2.0)
        assert s.lineage("look") != look and s.lineage("held") != held
        assert s.lineage("other") == other  # not downstream of held
        s.set("held", "k", 1.0)
        assert s.lineage("look") == look  # the same params: the same lineage
    finally:
        s.close()


def test_references_list_where_a_nodes_outputs_are_used(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        assert s.references("flat") == ["held.in.height", "other.in.height"]
        assert s.references("held") == ["look.in.height"]
        assert s.references("look") == ["outputs.look.png"]
        assert s.references("other") == []
        assert s.entry("held").type == "_hold" and s.entry("nope") is None
    finally:
        s.close()


def test_a_relative_path_set_live_is_read_from_the_recipes_folder(recipe, registry, tmp_path):
    np.save(tmp_path / "h2.npy", np.zeros((8, 8), np.float32))
    s = _session(recipe, registry, tmp_path)
    try:
        s.set("flat", "path", "h2.npy")
        assert s.value("flat", "path") == str(tmp_path / "h2.npy")
        assert s.changed_params() == {("flat", "path"): "h2.npy"}  # as a recipe holds it
        s.set("flat", "path", str(tmp_path / "h.npy"))
        assert s.changed_params() == {("flat", "path"): "h.npy"}
        outside = tmp_path.parent / f"{tmp_path.name}-out.npy"
        np.save(outside, np.zeros((8, 8), np.float32))
        try:
            s.set("flat", "path", str(outside))
            assert s.changed_params() == {("flat", "path"): str(outside)}
        finally:
            outside.unlink()
    finally:
        s.close()


def test_start_up_sets_count_as_changes_unless_left_out(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path, sets=["held.k=2"])
    try:
        s.set("look", "azimuth", 5.0)
        assert s.changed_params() == {("held", "k"): 2.0, ("look", "azimuth"): 5.0}
        assert s.changed_params(startup=False) == {("look", "azimuth"): 5.0}
    finally:
        s.close()


def test_several_values_are_one_step_and_a_refused_one_takes_back_the_rest(recipe, registry,
                                                                           tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        assert s.set_many([]) is None and s.history()["done"] == []
        n = s.set_many([("held", "k", 2.0), ("look", "azimuth", 30.0)], label="preset warm")
        assert n == 2 and s.history()["done"] == ["preset warm"]
        n = s.set_many([("held", "k", 3.0)], label="one")
        assert s.history()["done"] == ["preset warm", "one"]
        s.undo()
        assert s.value("held", "k") == 2.0
        s.undo()
        assert (s.value("held", "k"), s.value("look", "azimuth")) != (2.0, 30.0)
        s.redo()
        before = (s.value("held", "k"), s.value("look", "azimuth"))
        with pytest.raises(ParamError):
            s.set_many([("held", "k", 4.0), ("look", "azimuth", 5.0), ("held", "k", 99)])
        assert (s.value("held", "k"), s.value("look", "azimuth")) == before
        assert s.history()["done"] == ["preset warm"]
        n = s.set_many([("held", "k", 5.0), ("held", "k", 6.0)])
        assert s.history()["done"] == ["preset warm", "held.k = 6.0"]
    finally:
        s.close()


def test_work_submitted_runs_between_previews_and_hands_back_its_result_or_error(
        recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        assert s.submit(lambda: 42).result(30) == 42

        def boom():
            raise KeyError("x")

        with pytest.raises(KeyError):
            s.submit(boom).result(30)
    finally:
        s.close()


def test_closing_cancels_what_still_waits(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    s.set("held", "hold", True)
    STARTED.clear()
    running = s.request("look", s.change)
    assert STARTED.wait(30)
    waiting = s.request("other", s.change)
    s.close()
    assert waiting.cancelled() or waiting.done()
    assert running.done() or running.cancelled()


def test_removing_a_node_tells_those_waiting_for_it(recipe, registry, tmp_path):
    s = _session(recipe, registry, tmp_path)
    try:
        s.set("held", "hold", True)
        STARTED.clear()
        fut = s.request("look", s.change)
        assert STARTED.wait(30)
        look = s.entry("look")
        import dataclasses

        s.restructure({"look": None})
        err = fut.exception(30)
        assert isinstance(err, OverrideError)
        assert err.message == "node 'look' was removed from the recipe"
        assert "look" not in s.status()["nodes"]
        s.undo()
        assert s.entry("look") == look and "look" in s.status()["nodes"]
        assert dataclasses.is_dataclass(look)
    finally:
        s.close()


def test_wire_reader_names_a_fresh_node_when_the_reader_is_shared(recipe, registry, tmp_path):
    np.save(tmp_path / "h2.npy", np.zeros((8, 8), np.float32))
    s = _session(recipe, registry, tmp_path)
    try:
        with pytest.raises(OverrideError) as e:
            s.wire_reader("hled", "height", "load_height", "path", "h2.npy")
        assert e.value.message == "no node 'hled' in the recipe (did you mean 'held'?)"
        w = s.wire_reader("held", "height", "load_height", "path", "h2.npy")
        # flat also feeds other: a new reader, not a change to flat
        assert (w.node, w.added, w.replaced) == ("held_height", True, "flat")
        assert s.entry("held").inputs["height"] == "held_height"
        again = s.wire_reader("held", "height", "load_height", "path", str(tmp_path / "h.npy"))
        assert (again.node, again.added) == ("held_height", False)  # its own reader: reused
        other = s.wire_reader("held", "height", "load_height", "path", "h2.npy",
                              reuse=lambda params: False)
        assert (other.node, other.added, other.replaced) == ("held_height_2", True,
                                                             "held_height")
    finally:
        s.close()
