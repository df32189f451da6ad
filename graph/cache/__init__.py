"""The persistent cache of node results: keys, stores, eviction.

- :mod:`.base`: :class:`Store`, what every store offers (``get``/``put`` and the optional
  methods with their defaults); the engine uses stores through it alone.
- :mod:`.keys`: what identifies a result (node type, implementation version and code
  fingerprint, canonical params, input keys, input file bytes), never node ids.
- :mod:`.store`: entries as ``.npy`` files plus a checksummed manifest, written atomically.
- :mod:`.evict`: least-recently-used pruning to a byte budget.
- :mod:`.memory`: a resident in-memory layer over a store, bounded in bytes (long-lived
  processes such as ``relief studio``).
- :mod:`.inflight`: a layer that lets concurrent runs on one cache folder compute each entry
  once (sweeps).
"""

from .base import Store
from .keys import KEY_SCHEME, file_digest, node_key
from .memory import MemoryStore
from .store import DiskStore, NullStore, default_cache_dir, open_store

__all__ = ["KEY_SCHEME", "node_key", "file_digest", "Store", "DiskStore", "NullStore",
           "default_cache_dir", "open_store", "MemoryStore"]
