"""The resident in-memory layer: hits without the disk, write-through, LRU in bytes."""

from __future__ import annotations

import numpy as np
import pytest

from graph.cache import DiskStore, MemoryStore, Store
from graph.cache.memory import value_bytes
from graph.types import Mesh, freeze

PORTS = {"height": "height"}


def _val(n, fill=1.0):
    return {"height": freeze(np.full((n, n), fill, np.float32))}


def test_put_writes_through_and_get_hits_memory(tmp_path):
    disk = DiskStore(tmp_path)
    mem = MemoryStore(disk, max_bytes=1 << 20)
    v = _val(8)
    mem.put("a" * 32, PORTS, v)
    assert disk.get("a" * 32, PORTS) is not None  # shared with relief run
    got = mem.get("a" * 32, PORTS)
    assert got["height"] is v["height"]  # the same read-only array, no copy, no disk read
    assert mem.hits == 1 and mem.misses == 0


def test_miss_reads_the_disk_once_then_holds(tmp_path):
    disk = DiskStore(tmp_path)
    disk.put("b" * 32, PORTS, _val(8, 3.0))  # written by another process
    mem = MemoryStore(disk, max_bytes=1 << 20)
    first = mem.get("b" * 32, PORTS)
    assert float(first["height"][0, 0]) == 3.0 and mem.misses == 1
    assert "b" * 32 in mem
    second = mem.get("b" * 32, PORTS)
    assert second["height"] is first["height"] and mem.hits == 1


def test_least_recently_used_dropped_past_the_budget(tmp_path):
    one = value_bytes(_val(16))  # 1024 bytes
    mem = MemoryStore(DiskStore(tmp_path), max_bytes=3 * one)
    for k in "abc":
        mem.put(k * 32, PORTS, _val(16))
    mem.get("a" * 32, PORTS)  # a is now the most recent
    mem.put("d" * 32, PORTS, _val(16))
    assert "b" * 32 not in mem and all(k * 32 in mem for k in "acd")
    assert mem.bytes == 3 * one
    mem.put("e" * 32, PORTS, _val(64))  # larger than the whole budget: not held, still stored
    assert "e" * 32 not in mem and mem.bytes <= 3 * one
    assert mem.get("e" * 32, PORTS) is not None  # from disk


def test_mesh_bytes_and_null_inner(tmp_path):
    from graph.cache import NullStore

    m = Mesh(np.zeros((4, 3)), np.zeros((2, 3), np.int64))
    assert value_bytes({"mesh": m}) == 4 * 3 * 8 + 2 * 3 * 8
    mem = MemoryStore(NullStore(), max_bytes=1 << 20)
    assert mem.get("x" * 32, PORTS) is None
    mem.put("x" * 32, PORTS, _val(4))
    assert mem.get("x" * 32, PORTS) is not None and not mem.enabled


class _SlowStore(Store):
    """A wrapped store whose writes wait for a signal: the write happens behind the put."""

    enabled = True

    def __init__(self):
        import threading

        self.go = threading.Event()
        self.stored = {}

    def get(self, key, ports):
        return self.stored.get(key)

    def put(self, key, ports, values):
        self.go.wait(30)
        self.stored[key] = values


def test_write_behind_returns_at_once_and_flush_waits_for_the_disk():
    inner = _SlowStore()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    v = _val(8)
    mem.put("w" * 32, PORTS, v)  # returns although the wrapped store is blocked
    assert mem.pending == 1 and "w" * 32 not in inner.stored
    assert mem.get("w" * 32, PORTS)["height"] is v["height"]
    assert mem.flush(timeout=0.05) is False
    inner.go.set()
    assert mem.flush(timeout=30) is True
    assert inner.stored["w" * 32]["height"] is v["height"] and mem.pending == 0
    mem.close()


def test_an_idle_writer_wakes_for_each_new_entry_without_a_flush():
    import time

    inner = _SlowStore()
    inner.go.set()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    for k in ("a", "b"):  # the second put finds the writer idle, waiting for work
        mem.put(k * 32, PORTS, _val(8))
        t0 = time.monotonic()
        while k * 32 not in inner.stored and time.monotonic() - t0 < 10:
            time.sleep(0.01)
        assert k * 32 in inner.stored and mem.pending == 0
    mem.close()


def test_write_behind_past_its_budget_writes_in_the_caller(tmp_path):
    one = value_bytes(_val(16))
    inner = _SlowStore()
    inner.go.set()
    mem = MemoryStore(inner, max_bytes=one, write_behind=True)  # half a value may wait
    mem.put("z" * 32, PORTS, _val(16))
    assert "z" * 32 in inner.stored  # written at once, not queued
    mem.close()


class _CountingStore(_SlowStore):
    def __init__(self):
        super().__init__()
        self.go.set()
        self.order = []

    def put(self, key, ports, values):
        self.order.append(key)
        super().put(key, ports, values)


def test_paused_writes_wait_until_resumed_and_its_delay():
    import time

    inner = _CountingStore()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    mem.pause_writes()
    mem.put("a" * 32, PORTS, _val(8))
    time.sleep(0.1)
    assert inner.order == [] and mem.pending == 1  # held back while paused
    mem.resume_writes(delay=0.3)
    t0 = time.monotonic()
    time.sleep(0.1)
    assert inner.order == []  # still within the delay
    while mem.pending and time.monotonic() - t0 < 30:
        time.sleep(0.01)
    assert inner.order == ["a" * 32] and time.monotonic() - t0 >= 0.3
    mem.close()


def test_flush_and_close_write_what_a_pause_holds_back():
    inner = _CountingStore()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    mem.pause_writes()
    mem.put("b" * 32, PORTS, _val(8))
    assert mem.flush(timeout=30) is True and inner.order == ["b" * 32]
    mem.put("c" * 32, PORTS, _val(8))  # still paused
    mem.close()
    assert inner.order == ["b" * 32, "c" * 32]


def test_a_full_queue_lets_the_oldest_unwritten_go_while_writes_wait():
    one = value_bytes(_val(16))
    inner = _CountingStore()
    mem = MemoryStore(inner, max_bytes=7 * one, write_behind=True)  # 3 may wait
    mem.pause_writes()
    keys = [c * 32 for c in "defgh"]
    for k in keys:
        mem.put(k, PORTS, _val(16))
    assert mem.dropped == 2 and mem.pending == 3
    assert all(k in mem for k in keys)  # all still held in memory
    mem.resume_writes()
    assert mem.flush(timeout=30)
    assert inner.order == keys[2:]  # the newest three, in order; nothing written twice
    # not paused: a full queue makes the caller write, nothing is let go
    more = [c * 32 for c in "ijklmn"]
    for k in more:
        mem.put(k, PORTS, _val(16))
    assert mem.flush(timeout=30) and mem.dropped == 2
    assert sorted(inner.order[3:]) == more
    mem.close()


def _two_let_go(letters):
    """A paused write-behind layer where 3 entries may wait and 7 are held, after five puts:
    the first two were let go unwritten."""
    one = value_bytes(_val(16))
    inner = _CountingStore()
    mem = MemoryStore(inner, max_bytes=7 * one, write_behind=True)
    mem.pause_writes()
    keys = [c * 32 for c in letters]
    for k in keys:
        mem.put(k, PORTS, _val(16))
    assert mem.dropped == 2
    return mem, inner, keys


def test_a_result_let_go_unwritten_is_queued_again_when_read_from_memory():
    mem, inner, keys = _two_let_go("pqrst")  # p and q let go unwritten
    assert mem.get(keys[0], PORTS) is not None  # back to the first value: p queued again,
    assert mem.dropped == 3  # which lets the oldest waiting one (r) go
    mem.resume_writes()
    assert mem.flush(timeout=30)
    assert inner.order == [keys[3], keys[4], keys[0]]  # q, r: never wanted again
    mem.close()


def test_a_result_let_go_unwritten_then_put_again_is_written_once():
    mem, inner, keys = _two_let_go("vwxyz")  # v and w let go unwritten
    mem.put(keys[0], PORTS, _val(16))  # v computed and put again: queued, no longer "let go"
    mem.resume_writes()
    assert mem.flush(timeout=30)
    assert inner.order.count(keys[0]) == 1
    assert mem.get(keys[0], PORTS) is not None  # read from memory: already written
    assert mem.flush(timeout=30) and mem.pending == 0
    assert inner.order.count(keys[0]) == 1 and keys[1] not in inner.order
    mem.close()


def test_a_pending_entry_no_longer_held_is_still_found():
    inner = _CountingStore()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    mem.pause_writes()
    mem.put("u" * 32, PORTS, _val(16, 3.0))
    mem.clear()  # out of memory, still waiting to be written
    assert "u" * 32 not in mem and mem.pending == 1
    assert mem.get("u" * 32, PORTS)["height"][0, 0] == 3.0
    mem.close()
    assert inner.order == ["u" * 32]


def test_memory_reports_what_is_held_and_the_plain_stores_hold_nothing(tmp_path):
    disk = DiskStore(tmp_path)
    assert disk.memory() == {"bytes": 0, "hits": 0, "misses": 0}
    mem = MemoryStore(disk, max_bytes=1 << 20)
    v = _val(16)
    mem.put("c" * 32, PORTS, v)
    mem.get("c" * 32, PORTS)
    mem.get("d" * 32, PORTS)
    assert mem.memory() == {"bytes": value_bytes(v), "hits": 1, "misses": 1}
    assert value_bytes(v) >= 16 * 16 * 4


# -- the layer's bookkeeping, one rule at a time -------------------------------------------------
class _Plain(Store):
    """A wrapped store that records what is asked of it."""

    enabled = True
    root = "somewhere"

    def __init__(self):
        self.stored, self.calls = {}, []

    def get(self, key, ports):
        self.calls.append(("get", key))
        return self.stored.get(key)

    def put(self, key, ports, values):
        self.calls.append(("put", key))
        self.stored[key] = dict(values)

    def has(self, key, ports):
        self.calls.append(("has", key))
        return key in self.stored

    def map_sizes(self, key, ports):
        return [(7, 9)] if key in self.stored else []

    def get_side_files(self, key):
        return [{"path": "/p", "name": key}]

    def put_side_files(self, key, files):
        self.calls.append(("side", key, files))

    def code_fingerprint(self, func):
        return "fp-" + func.__name__


def test_value_bytes_counts_arrays_meshes_and_texts():
    m = Mesh(np.zeros((2, 3)), np.zeros((1, 3), np.int64))
    values = {"a": np.zeros((4, 4), np.float32), "m": m, "t": "G0 X1\n", "n": None}
    assert value_bytes(values) == 64 + 2 * 3 * 8 + 1 * 3 * 8 + 6
    assert value_bytes({}) == 0


def test_the_layer_speaks_for_its_store(tmp_path):
    inner = _Plain()
    mem = MemoryStore(inner)
    assert mem.enabled is True and mem.root == "somewhere"
    assert mem.code_fingerprint(test_the_layer_speaks_for_its_store).startswith("fp-test_")
    assert mem.get_side_files("k") == [{"path": "/p", "name": "k"}]
    mem.put_side_files("k", [1])
    assert inner.calls == [("side", "k", [1])]
    assert mem.max_bytes == 1 << 30 and mem.memory() == {"bytes": 0, "hits": 0, "misses": 0}
    with pytest.raises(ValueError, match="max_bytes must be >= 0"):
        MemoryStore(inner, max_bytes=-1)
    assert MemoryStore(inner, max_bytes=0).max_bytes == 0


def test_a_held_entry_is_told_and_sized_from_memory_else_from_the_store():
    inner = _Plain()
    mem = MemoryStore(inner, max_bytes=1 << 20)
    mem.put("k", {"height": "height", "mask": "mask"},
            {"height": freeze(np.zeros((3, 5), np.float32)), "mask": freeze(np.ones((3, 5), bool))})
    inner.calls.clear()
    assert mem.has("k", {"height": "height"}) is True and inner.calls == []
    assert mem.map_sizes("k", {"height": "height", "mask": "mask"}) == [(3, 5), (3, 5)]
    inner.stored["o"] = _val(2)
    assert mem.has("o", PORTS) is True and inner.calls == [("has", "o")]
    assert mem.map_sizes("o", PORTS) == [(7, 9)]  # not held: the store's answer
    assert mem.has("none", PORTS) is False and mem.map_sizes("none", PORTS) == []


def test_an_entry_held_without_a_port_asked_for_is_looked_up_in_the_store():
    inner = _Plain()
    mem = MemoryStore(inner, max_bytes=1 << 20)
    mem.put("k", PORTS, _val(2))
    inner.calls.clear()
    ports = {"height": "height", "mask": "mask"}
    assert mem.has("k", ports) is True and inner.calls == [("has", "k")]  # the store has it
    assert mem.map_sizes("k", ports) == [(7, 9)]
    got = mem.get("k", ports)
    assert ("get", "k") in inner.calls and mem.misses == 1 and mem.hits == 0
    assert set(got) == {"height"}  # what the store holds


def test_a_hit_hands_out_only_the_ports_asked_for_and_counts():
    mem = MemoryStore(_Plain(), max_bytes=1 << 20)
    v = {"height": freeze(np.zeros((2, 2), np.float32)), "mask": freeze(np.ones((2, 2), bool))}
    mem.put("k", {"height": "height", "mask": "mask"}, v)
    got = mem.get("k", {"mask": "mask"})
    assert list(got) == ["mask"] and got["mask"] is v["mask"]
    assert mem.memory() == {"bytes": value_bytes(v), "hits": 1, "misses": 0}
    assert mem.get("none", PORTS) is None and mem.misses == 1


def test_putting_a_key_again_counts_its_bytes_once():
    mem = MemoryStore(_Plain(), max_bytes=1 << 20)
    mem.put("k", PORTS, _val(4))
    mem.put("k", PORTS, _val(8))
    assert mem.bytes == value_bytes(_val(8))
    mem.clear()
    assert mem.bytes == 0 and "k" not in mem


def test_an_entry_of_exactly_the_budget_is_held_and_the_rest_let_go():
    one = value_bytes(_val(4))
    mem = MemoryStore(_Plain(), max_bytes=2 * one)
    mem.put("a", PORTS, _val(4))
    mem.put("b", PORTS, _val(4))
    assert mem.bytes == 2 * one and "a" in mem and "b" in mem  # exactly full: both held
    big = {"height": freeze(np.zeros((2 * 4, 4), np.float32))}
    assert value_bytes(big) == 2 * one
    mem.put("c", PORTS, big)
    assert "c" in mem and "a" not in mem and "b" not in mem and mem.bytes == 2 * one


def test_a_write_that_fails_behind_does_not_stop_the_writer():
    class Failing(_Plain):
        def put(self, key, ports, values):
            if key == "bad":
                raise OSError("disk gone")
            super().put(key, ports, values)

    inner = Failing()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    mem.put("bad", PORTS, _val(2))
    mem.put("good", PORTS, _val(2))
    assert mem.flush(timeout=30) is True
    assert "good" in inner.stored and "bad" not in inner.stored and mem.pending == 0
    mem.close()
    mem.put("late", PORTS, _val(2))  # stopped: written by the caller
    assert "late" in inner.stored


def test_pauses_nest_and_a_resume_never_counts_below_none():
    import time

    inner = _CountingStore()
    mem = MemoryStore(inner, max_bytes=1 << 20, write_behind=True)
    mem.pause_writes()
    mem.pause_writes()
    mem.resume_writes()
    mem.put("a", PORTS, _val(2))
    time.sleep(0.1)
    assert inner.order == []  # still paused once
    mem.resume_writes(-5)  # a negative delay: none
    mem.resume_writes()  # one too many: no harm
    deadline = time.monotonic() + 10
    while inner.order != ["a"] and time.monotonic() < deadline:
        time.sleep(0.01)
    assert inner.order == ["a"]
    mem.pause_writes()
    mem.put("b", PORTS, _val(2))
    time.sleep(0.1)
    assert inner.order == ["a"]  # the extra resume did not leave it unpaused
    mem.close()
    assert inner.order == ["a", "b"]
