"""Cache maintenance: size report, clearing, least-recently-used pruning."""

from __future__ import annotations

import shutil
import time

from .store import DiskStore

STALE_SECONDS = 3600.0  # a temporary folder this old belongs to a run that died


def info(store: DiskStore) -> dict:
    entries = store.entries_info()
    return {"path": str(store.root), "entries": len(entries),
            "bytes": sum(size for _, _, size in entries)}


def _sweep_tmp(store: DiskStore, older_than: float):
    if not store.tmp.is_dir():
        return
    now = time.time()
    for folder in store.tmp.iterdir():
        try:
            if now - folder.stat().st_mtime >= older_than:
                shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            pass


def clear(store: DiskStore) -> int:
    """Remove every entry; returns how many were removed."""
    entries = store.entries_info()
    for key, _, _ in entries:
        store.remove(key)
    _sweep_tmp(store, STALE_SECONDS)
    return len(entries)


def prune(store: DiskStore, max_bytes: int) -> tuple[int, int]:
    """Evict least recently used entries until the store holds at most ``max_bytes``.

    Returns (entries removed, bytes kept)."""
    entries = sorted(store.entries_info(), key=lambda e: e[1])
    total = sum(size for _, _, size in entries)
    removed = 0
    for key, _, size in entries:
        if total <= max_bytes:
            break
        store.remove(key)
        total -= size
        removed += 1
    _sweep_tmp(store, STALE_SECONDS)
    return removed, total
