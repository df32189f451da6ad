"""Cache maintenance (graph/cache/evict.py): the size report, clearing, pruning the least
recently used entries first, sweeping what dead runs left in the temporary folder, and saying
so when entries cannot be removed."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from graph.cache import evict
from graph.cache.store import DiskStore
from graph.errors import SettingError

PORTS = {"h": "height"}


def _store(tmp_path, n):
    """A store of ``n`` entries of growing size, used in the order of their keys: the first
    the longest ago."""
    store = DiskStore(tmp_path / "cache")
    keys = [f"{i:02d}" + "a" * 62 for i in range(n)]
    now = time.time()
    for i, key in enumerate(keys):
        store.put(key, PORTS, {"h": np.zeros((4, 4 * (i + 1)), np.float32)})
        used = now - 1000 + 10 * i
        os.utime(store.path_of(key) / "manifest.json", (used, used))
    return store, keys


def _size(store, key):
    return sum(f.stat().st_size for f in store.path_of(key).iterdir())


def test_info_counts_the_entries_and_their_bytes(tmp_path):
    store, keys = _store(tmp_path, 3)
    assert evict.info(store) == {"path": str(store.root), "entries": 3,
                                 "bytes": sum(_size(store, k) for k in keys)}
    assert evict.info(DiskStore(tmp_path / "none")) == {
        "path": str(tmp_path / "none"), "entries": 0, "bytes": 0}


def test_prune_removes_the_least_recently_used_first_until_the_rest_fits(tmp_path):
    store, keys = _store(tmp_path, 4)
    sizes = [_size(store, k) for k in keys]
    os.utime(store.path_of(keys[0]) / "manifest.json")  # the oldest just used: kept
    limit = sizes[0] + sizes[3]  # room for two of them
    removed, kept = evict.prune(store, limit)
    assert removed == 2 and kept == sizes[0] + sizes[3]
    left = {k for k, _, _ in store.entries_info()}
    assert left == {keys[0], keys[3]}  # keys[1] and keys[2] were used longest ago


def test_prune_keeps_everything_that_fits_exactly_and_removes_all_for_zero(tmp_path):
    store, keys = _store(tmp_path, 3)
    sizes = [_size(store, k) for k in keys]
    total = sum(sizes)
    assert evict.prune(store, total) == (0, total)  # at the limit: nothing to do
    assert evict.prune(store, total - 1) == (1, total - sizes[0])  # one byte over: the oldest
    assert evict.prune(store, 0) == (2, 0)
    assert store.entries_info() == []


def test_clear_removes_every_entry_and_the_side_file_records(tmp_path):
    store, keys = _store(tmp_path, 3)
    store.put_side_files(keys[0], [{"path": "/x", "name": "x"}])
    assert evict.clear(store) == 3
    assert store.entries_info() == [] and not (store.root / "sides").exists()
    assert store.get_side_files(keys[0]) is None
    assert evict.clear(store) == 0  # an empty store: nothing removed, no error
    assert evict.clear(DiskStore(tmp_path / "never")) == 0


def _aged(folder, seconds):
    past = time.time() - seconds
    os.utime(folder, (past, past))


@pytest.mark.parametrize("how", ["prune", "clear"])
def test_a_temporary_folder_goes_once_it_is_as_old_as_a_dead_runs(tmp_path, how):
    store = DiskStore(tmp_path / "cache")
    old, young = store.tmp / "k1.1.dead", store.tmp / "k2.2.live"
    for folder in (old, young):
        folder.mkdir(parents=True)
        (folder / "h.npy").write_bytes(b"x")
    _aged(old, 3600.2)  # an hour: a run that died
    _aged(young, 3599)  # nearly an hour: a long run, still under way
    evict.clear(store) if how == "clear" else evict.prune(store, 1 << 30)
    assert not old.exists() and (young / "h.npy").is_file()


def test_a_stale_folder_is_removed_as_far_as_it_can_be(tmp_path, monkeypatch):
    """A file that cannot be removed leaves only itself (and its folders) behind, not the
    rest of the dead run's folder."""
    store = DiskStore(tmp_path / "cache")
    dead = store.tmp / "k1.1.dead"
    for sub in ("a", "b"):
        (dead / sub).mkdir(parents=True)
        (dead / sub / "stuck.npy").write_bytes(b"x")
        (dead / sub / "free.npy").write_bytes(b"x")
    _aged(dead, 2 * evict.STALE_SECONDS)
    real = os.unlink

    def unlink(path, *args, **kw):
        if os.path.basename(os.fspath(path)) == "stuck.npy":
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real(path, *args, **kw)

    monkeypatch.setattr(os, "unlink", unlink)
    evict.prune(store, 1 << 30)
    monkeypatch.setattr(os, "unlink", real)
    left = sorted(p.relative_to(dead).as_posix() for p in dead.rglob("*"))
    assert left == ["a", "a/stuck.npy", "b", "b/stuck.npy"]


@pytest.mark.parametrize("how", ["prune", "clear"])
def test_entries_that_cannot_be_removed_are_counted_in_the_refusal(tmp_path, monkeypatch, how):
    store, keys = _store(tmp_path, 3)
    real = store.remove
    monkeypatch.setattr(store, "remove", lambda key: key != keys[0] and real(key))
    with pytest.raises(SettingError) as e:
        evict.clear(store) if how == "clear" else evict.prune(store, 0)
    assert e.value.message.startswith(f"could not remove 1 of 3 entries from {store.root} (")
    assert e.value.message.endswith("; 2 removed") and e.value.field == "--cache-dir"
    assert "permission denied or a read-only file system" in str(e.value)
    assert [k for k, _, _ in store.entries_info()] == [keys[0]]


def test_a_refusal_says_when_the_cache_folder_is_not_writable(tmp_path, monkeypatch):
    store, keys = _store(tmp_path, 2)
    monkeypatch.setattr(store, "remove", lambda key: False)
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(SettingError, match=r"could not remove 2 of 2 entries .*\(the cache "
                                           r"folder is not writable\); 0 removed"):
        evict.prune(store, 0)


def test_prune_goes_on_past_an_entry_it_cannot_remove(tmp_path, monkeypatch):
    store, keys = _store(tmp_path, 3)
    sizes = [_size(store, k) for k in keys]
    real = store.remove
    monkeypatch.setattr(store, "remove", lambda key: key != keys[0] and real(key))
    with pytest.raises(SettingError, match="could not remove 1 of 2 entries .*; 1 removed"):
        evict.prune(store, sizes[0] + sizes[2])  # the oldest is stuck: the next one goes
    assert {k for k, _, _ in store.entries_info()} == {keys[0], keys[2]}
