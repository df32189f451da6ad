"""The stores' base class (graph/cache/base.py): what a store with only ``get`` and ``put``
gets by default, and that the engine behaves with it as it does with a store that cannot tell
a hit unread, knows no map sizes and records no side files."""

from __future__ import annotations

import numpy as np
import pytest

from graph.cache import DiskStore, MemoryStore, NullStore, Store
from graph.cache import keys
from graph.cache.inflight import InflightStore
from graph.context import Context
from graph.execute import execute
from graph.node import In, Out, Path, declare
from graph.plan import prepare
from graph.registry import Registry, default_registry
from tests.helpers import write_recipe

PORTS = {"height": "height"}


class DictStore(Store):
    """Only what a store must do."""

    def __init__(self):
        self.entries = {}
        self.gets = 0

    def get(self, key, ports):
        self.gets += 1
        return self.entries.get(key)

    def put(self, key, ports, values):
        self.entries[key] = dict(values)


@declare("_with_side", version="1", outputs=[Out("height", "height")],
         params=[Path("path", "the main file"), Path("side", "a file read beside it")])
def _with_side(path, side, ctx):
    ctx.read_file(side)  # read beside the main file, as a glTF reads its buffers
    return np.load(path) + np.load(side)


@declare("_double", version="1", inputs=[In("height", "height")],
         outputs=[Out("height", "height")])
def _double(height, ctx):
    return height * 2


@pytest.fixture()
def registry():
    base = default_registry()
    return Registry(list(base.specs.values()) + [_with_side.spec, _double.spec],
                    list(base.writers.values()))


@pytest.fixture()
def plan(tmp_path, registry):
    np.save(tmp_path / "main.npy", np.ones((4, 5), np.float32))
    np.save(tmp_path / "side.npy", np.full((4, 5), 2, np.float32))
    recipe = write_recipe(tmp_path, """
        version: 1
        nodes:
          src: {type: _with_side, params: {path: main.npy, side: side.npy}}
          twice: {type: _double, in: {height: src}}
        outputs:
          h.npy: twice
        """)
    return prepare(recipe, registry)


def _statuses(plan, store, **ctx):
    ex = execute(plan, store, Context(quiet=True, **ctx))
    return {nid: r.status for nid, r in ex.results.items()}, ex


def test_the_base_class_needs_get_and_put():
    with pytest.raises(TypeError):
        Store()

    class OnlyGet(Store):
        def get(self, key, ports):
            return None

    with pytest.raises(TypeError):
        OnlyGet()


def test_the_defaults_of_a_store_with_only_get_and_put(tmp_path):
    s = DictStore()
    assert s.enabled is True and s.root is None
    assert s.has("ab" * 32, PORTS) is False  # "cannot tell": the engine calls get
    assert s.map_sizes("ab" * 32, PORTS) == []
    assert s.put_side_files("ab" * 32, [{"path": "/x", "name": "x"}]) is None
    assert s.get_side_files("ab" * 32) is None  # nothing was recorded
    assert s.flush() is True and s.flush(timeout=0.01) is True
    assert s.pause_writes() is None and s.resume_writes(0.5) is None
    assert s.memory() == {"bytes": 0, "hits": 0, "misses": 0}  # holds nothing in memory
    func = _double.spec.func
    assert s.code_fingerprint(func) == keys.code_fingerprint(func)
    assert s.code_fingerprint(func) == DiskStore(tmp_path / "c").code_fingerprint(func)
    assert NullStore().code_fingerprint(func) == keys.code_fingerprint(func)
    assert NullStore().enabled is False and NullStore().has("ab" * 32, PORTS) is False


def test_a_plain_store_is_read_through_get_and_keys_as_the_disk_cache(plan, tmp_path):
    s = DictStore()
    first, ex1 = _statuses(plan, s)
    assert first == {"src": "computed", "twice": "computed"}
    reads = s.gets
    again, ex2 = _statuses(plan, s)
    assert again["twice"] == "cached" and s.gets > reads  # found by get (has said no)
    disk, ex3 = _statuses(plan, DiskStore(tmp_path / "cache"))
    assert ex3.keys["twice"] == ex1.keys["twice"]  # the same code fingerprints


def test_without_side_file_records_a_loader_that_read_one_computes_again(plan, tmp_path):
    s = DictStore()
    _statuses(plan, s)
    again, _ = _statuses(plan, s)
    assert again["src"] == "computed"  # no record of its side file: its entry is not found
    assert again["twice"] == "cached"  # the same side file: the same effective key
    disk = DiskStore(tmp_path / "cache")
    _statuses(plan, disk)
    again, ex = _statuses(plan, disk)
    assert again == {"src": "cached", "twice": "cached"}
    assert ex.files_read["src"][0]["name"] == "side.npy"


def test_a_memory_layer_keeps_the_side_files_and_the_map_sizes(plan, tmp_path):
    """Over a disk store, the memory layer finds a loader's side files (its entry is found,
    not recomputed) and refuses a held map larger than --max-pixels, as the disk store does."""
    mem = MemoryStore(DiskStore(tmp_path / "cache"))
    _statuses(plan, mem)
    again, _ = _statuses(plan, mem)
    assert again == {"src": "cached", "twice": "cached"}
    again, _ = _statuses(plan, mem, max_pixels=4)
    assert again["twice"] == "computed"


def test_without_map_sizes_a_cached_map_is_handed_out_whatever_its_size(plan, tmp_path):
    s = DictStore()
    _statuses(plan, s)
    again, _ = _statuses(plan, s, max_pixels=4)
    assert again["twice"] == "cached"
    disk = DiskStore(tmp_path / "cache")
    _statuses(plan, disk)
    again, _ = _statuses(plan, disk, max_pixels=4)  # 4 x 5 > 4: the node runs again
    assert again["twice"] == "computed"


def test_layers_pass_the_optional_methods_to_the_store_they_wrap(tmp_path):
    disk = DiskStore(tmp_path / "cache")
    values = {"height": np.ones((3, 2), np.float32)}
    disk.put("cd" * 32, PORTS, values)
    disk.put_side_files("cd" * 32, [{"path": "/a", "name": "a"}])
    inflight = InflightStore(disk)
    assert inflight.root == disk.root and inflight.enabled is True
    assert inflight.has("cd" * 32, PORTS) and not inflight.has("ef" * 32, PORTS)
    assert inflight.map_sizes("cd" * 32, PORTS) == [(3, 2)]
    assert inflight.get_side_files("cd" * 32) == [{"path": "/a", "name": "a"}]
    inflight.put_side_files("ef" * 32, [{"path": "/b", "name": "b"}])
    assert disk.get_side_files("ef" * 32) == [{"path": "/b", "name": "b"}]
    func = _double.spec.func
    assert inflight.code_fingerprint(func) == disk.code_fingerprint(func)
    assert inflight.flush() is True

    mem = MemoryStore(disk)
    assert mem.root == disk.root and mem.enabled is True
    assert mem.has("cd" * 32, PORTS)  # the wrapped store's check
    assert mem.map_sizes("cd" * 32, PORTS) == [(3, 2)]  # the wrapped store's, unread
    assert mem.get_side_files("cd" * 32) == [{"path": "/a", "name": "a"}]
    mem.put_side_files("gh" * 32, [{"path": "/c", "name": "c"}])
    assert disk.get_side_files("gh" * 32) == [{"path": "/c", "name": "c"}]
    held = MemoryStore(DictStore())
    held.put("ab" * 32, PORTS, {"height": np.ones((5, 7), np.float32)})
    assert held.map_sizes("ab" * 32, PORTS) == [(5, 7)]  # from the held arrays
    assert mem.code_fingerprint(func) == disk.code_fingerprint(func)
    plain = MemoryStore(DictStore())
    assert plain.root is None and not plain.has("cd" * 32, PORTS)
    plain.put("cd" * 32, PORTS, values)
    assert plain.has("cd" * 32, PORTS)  # held in memory
    assert MemoryStore(NullStore()).enabled is False
