"""In-flight markers: a run waits for an entry another is computing, and takes over the
marker of a run that died."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np

from graph.cache import DiskStore
from graph.cache.inflight import InflightStore

PORTS = {"height": "height"}
KEY = "ab" + "0" * 62


def _value():
    return {"height": np.arange(12, dtype=np.float32).reshape(3, 4)}


def test_a_second_run_waits_for_the_entry_and_reads_it(tmp_path):
    first = InflightStore(DiskStore(tmp_path))
    second = InflightStore(DiskStore(tmp_path), poll=0.01)
    assert first.get(KEY, PORTS) is None  # a miss: first claims the key
    assert (tmp_path / "inflight" / KEY).is_file()
    got = {}

    def wait():
        got["values"] = second.get(KEY, PORTS)

    t = threading.Thread(target=wait)
    t.start()
    time.sleep(0.2)
    assert t.is_alive()  # waiting, not computing
    first.put(KEY, PORTS, _value())
    t.join(5)
    assert not t.is_alive()
    assert np.array_equal(got["values"]["height"], _value()["height"])
    assert second.waited == [KEY] and not second.claims
    assert not (tmp_path / "inflight" / KEY).exists()


def test_the_marker_of_a_dead_process_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    store = InflightStore(DiskStore(tmp_path))
    (tmp_path / "inflight").mkdir()
    (tmp_path / "inflight" / KEY).write_text(json.dumps({"host": store.host, "pid": dead.pid}))
    assert store.get(KEY, PORTS) is None and KEY in store.claims
    owner = json.loads((tmp_path / "inflight" / KEY).read_text())
    assert owner["pid"] == os.getpid()
    store.release_all()
    assert not (tmp_path / "inflight" / KEY).exists()


def test_a_marker_not_refreshed_is_stale_and_a_refreshed_one_is_not(tmp_path):
    store = InflightStore(DiskStore(tmp_path), poll=0.01, stale_after=0.5)
    marker = tmp_path / "inflight" / KEY
    marker.parent.mkdir()
    marker.write_text(json.dumps({"host": "another-host", "pid": 1}))
    old = time.time() - 5
    os.utime(marker, (old, old))
    assert store.get(KEY, PORTS) is None  # taken over at once
    store.release_all()

    marker.write_text(json.dumps({"host": "another-host", "pid": 1}))
    stop = threading.Event()

    def heartbeat():  # the other host's owner, alive, refreshing its marker
        while not stop.is_set():
            os.utime(marker)
            time.sleep(0.05)

    t = threading.Thread(target=heartbeat)
    t.start()
    result = {}
    w = threading.Thread(target=lambda: result.setdefault("v", store.get(KEY, PORTS)))
    w.start()
    time.sleep(1.0)
    assert w.is_alive()  # still waiting after twice stale_after: the owner is alive
    DiskStore(tmp_path).put(KEY, PORTS, _value())
    stop.set()
    t.join()
    marker.unlink()
    w.join(5)
    assert np.array_equal(result["v"]["height"], _value()["height"])


def test_a_held_marker_is_refreshed_while_its_entry_is_computed(tmp_path):
    store = InflightStore(DiskStore(tmp_path), heartbeat=0.05)
    assert store.get(KEY, PORTS) is None  # a miss: claimed, computed by this process
    marker = tmp_path / "inflight" / KEY
    old = time.time() - 1000
    os.utime(marker, (old, old))  # as if the claim were long ago
    deadline = time.time() + 10
    while marker.stat().st_mtime < old + 500 and time.time() < deadline:
        time.sleep(0.02)
    assert marker.stat().st_mtime > time.time() - 60  # refreshed: others see it alive
    store.put(KEY, PORTS, _value())
    assert not marker.exists()


# -- the markers' rules one at a time ----------------------------------------------------------------
import pytest  # noqa: E402

from graph.cache import inflight  # noqa: E402
from graph.cache.base import Store  # noqa: E402


def test_a_claim_writes_who_holds_it_and_put_releases_it(tmp_path):
    store = InflightStore(DiskStore(tmp_path))
    t0 = time.time()
    assert store.get(KEY, PORTS) is None and store.claims == {KEY}
    owner = json.loads(store.marker(KEY).read_text())
    assert owner["host"] == store.host and owner["pid"] == os.getpid()
    assert t0 - 1 <= owner["time"] <= time.time() + 1
    assert store.marker(KEY) == tmp_path / "inflight" / KEY and store.root == tmp_path
    store.put(KEY, PORTS, _value())
    assert store.claims == set() and not store.marker(KEY).exists()
    assert store.get(KEY, PORTS) is not None and store.claims == set() and store.waited == []


def test_a_failed_put_still_releases_the_claim(tmp_path):
    class Failing(DiskStore):
        def put(self, key, ports, values):
            raise RuntimeError("no")

    store = InflightStore(Failing(tmp_path))
    store.get(KEY, PORTS)
    with pytest.raises(RuntimeError):
        store.put(KEY, PORTS, _value())
    assert not store.marker(KEY).exists() and store.claims == set()
    store.release("never-claimed")  # nothing to release: no error
    store.release_all()


def test_an_entry_stored_between_the_miss_and_the_claim_is_read_not_computed(tmp_path):
    disk = DiskStore(tmp_path)

    class Late(DiskStore):
        calls = 0

        def get(self, key, ports):
            Late.calls += 1
            if Late.calls == 1:  # the miss; then the owner stores it and goes
                disk.put(key, ports, _value())
                return None
            return super().get(key, ports)

    store = InflightStore(Late(tmp_path))
    got = store.get(KEY, PORTS)
    assert np.array_equal(got["height"], _value()["height"])
    assert store.claims == set() and not store.marker(KEY).exists() and store.waited == []


def test_no_marker_possible_means_computing_without_one(tmp_path):
    (tmp_path / "inflight").write_text("a file where the markers go")
    store = InflightStore(DiskStore(tmp_path))
    assert store.get(KEY, PORTS) is None and store.claims == set()


def test_a_marker_is_judged_by_its_owner_and_its_age(tmp_path, monkeypatch):
    store = InflightStore(DiskStore(tmp_path), stale_after=10)
    path = tmp_path / "m"
    assert store._stale(path) is None  # gone
    path.write_text(json.dumps({"host": store.host, "pid": os.getpid()}))
    assert store._stale(path) is False  # this host, alive, fresh
    monkeypatch.setattr(inflight, "_alive", lambda pid: False)
    assert store._stale(path) is True  # this host, its process gone
    path.write_text(json.dumps({"host": "elsewhere", "pid": os.getpid()}))
    assert store._stale(path) is False  # another host: only its age tells
    old = time.time() - 11
    os.utime(path, (old, old))
    assert store._stale(path) is True
    path.write_text(json.dumps({"host": store.host, "pid": "12"}))
    os.utime(path, (time.time(), time.time()))
    assert store._stale(path) is False  # no pid to look at: judged by age
    path.write_text("{half")
    assert store._stale(path) is False  # being written: judged by its age
    os.utime(path, (old, old))
    assert store._stale(path) is True
    path.write_text("")
    assert store._stale(path) is False


def test_a_process_is_alive_unless_none_has_its_id(monkeypatch):
    assert inflight._alive(os.getpid()) is True
    for exc, alive in ((ProcessLookupError(), False), (PermissionError(), True),
                       (OSError(22, "Invalid argument"), False)):
        def kill(pid, sig, exc=exc):
            raise exc

        monkeypatch.setattr(inflight.os, "kill", kill)
        assert inflight._alive(123) is alive


def test_taking_over_a_marker_removes_it_and_leaves_nothing(tmp_path):
    store = InflightStore(DiskStore(tmp_path))
    path = tmp_path / "m"
    path.write_text("{}")
    store._take_over(path)
    assert list(tmp_path.iterdir()) == []
    store._take_over(path)  # already gone: no error


def test_one_heartbeat_per_period_refreshes_what_is_held(tmp_path):
    assert inflight._heartbeat(0.25) is inflight._heartbeat(0.25)
    assert inflight._heartbeat(0.25) is not inflight._heartbeat(0.5)
    beat = inflight._Heartbeat(0.02)
    assert beat.every == 0.02 and beat.held == set() and beat.thread is None
    p = tmp_path / "held"
    p.write_text("x")
    old = time.time() - 1000
    os.utime(p, (old, old))
    beat.add(p)
    beat.add(tmp_path / "gone")  # a marker removed meanwhile: no harm
    deadline = time.time() + 10
    while p.stat().st_mtime < old + 500 and time.time() < deadline:
        time.sleep(0.01)
    assert p.stat().st_mtime > old + 500 and beat.thread.is_alive()
    beat.discard(p)
    os.utime(p, (old, old))
    time.sleep(0.1)
    assert p.stat().st_mtime == old  # no longer held: left alone


def test_everything_but_get_and_put_is_the_wrapped_stores():
    class Inner(Store):
        root = "/nowhere"

        def __init__(self):
            self.calls = []

        def get(self, key, ports):
            return None

        def put(self, key, ports, values):
            pass

        def __getattribute__(self, name):
            if name in ("has", "map_sizes", "get_side_files", "put_side_files",
                        "code_fingerprint", "flush", "pause_writes", "resume_writes",
                        "path_of"):
                calls = object.__getattribute__(self, "calls")
                return lambda *a, **kw: calls.append((name, a)) or name
            return object.__getattribute__(self, name)

    inner = Inner()
    store = InflightStore(inner)
    assert store.has("k", PORTS) == "has" and store.map_sizes("k", PORTS) == "map_sizes"
    assert store.get_side_files("k") == "get_side_files"
    assert store.put_side_files("k", [1]) == "put_side_files" or True
    assert store.code_fingerprint(len) == "code_fingerprint"
    assert store.flush(3) == "flush" and store.path_of("k") == "path_of"
    store.pause_writes()
    store.resume_writes(0.5)
    assert [c for c in inner.calls] == [
        ("has", ("k", PORTS)), ("map_sizes", ("k", PORTS)), ("get_side_files", ("k",)),
        ("put_side_files", ("k", [1])), ("code_fingerprint", (len,)), ("flush", (3,)),
        ("path_of", ("k",)), ("pause_writes", ()), ("resume_writes", (0.5,))]


def test_an_entry_stored_after_a_wait_and_before_the_claim_is_read_and_counted_as_waited(
        tmp_path):
    disk = DiskStore(tmp_path)
    other = InflightStore(DiskStore(tmp_path))
    assert other.get(KEY, PORTS) is None  # another run holds the key

    class Late(DiskStore):
        calls = 0

        def get(self, key, ports):
            Late.calls += 1
            if Late.calls == 2:  # the look after the wait: a miss, then the entry lands
                disk.put(key, ports, _value())
                return None
            return super().get(key, ports)

    store = InflightStore(Late(tmp_path), poll=0.01)
    timer = threading.Timer(0.1, other.release_all)  # the other run lets its claim go
    timer.start()
    got = store.get(KEY, PORTS)
    timer.join()
    assert np.array_equal(got["height"], _value()["height"]) and Late.calls == 3
    assert store.waited == [KEY] and store.claims == set() and not store.marker(KEY).exists()
