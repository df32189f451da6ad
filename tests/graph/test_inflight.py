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
