"""The on-disk store: one folder per entry, ``.npy`` files and a checksummed manifest.

Layout: ``<root>/v<scheme>/<key[:2]>/<key>/`` holding ``manifest.json`` and one ``.npy`` file per
array. An entry is assembled in ``<root>/tmp/`` and moved into place with one ``os.rename`` of
its folder, so readers see a whole entry or none, and two processes writing the same entry
both succeed (the second finds it present and drops its copy). Every file is verified against
the manifest's size and xxh3-128 checksum on read; a damaged entry is reported, removed and
recomputed by the caller. Arrays are parsed straight from the bytes read (no pickle, no copy)
and handed out read-only.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import shutil
import time
import uuid

import numpy as np
import xxhash

from ..types import TYPES, freeze
from .base import Store
from .keys import KEY_SCHEME, FingerprintMemo

_FMT = np.lib.format


def default_cache_dir() -> pathlib.Path:
    """``$RELIEF_CACHE_DIR``, else ``$XDG_CACHE_HOME/relief``, else ``~/.cache/relief``."""
    env = os.environ.get("RELIEF_CACHE_DIR")
    if env:
        return pathlib.Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = pathlib.Path(xdg).expanduser() if xdg else pathlib.Path.home() / ".cache"
    return base / "relief"


def _checksum(data: bytes) -> str:
    return xxhash.xxh3_128_hexdigest(data)


class _HashingFile:
    """A file being written that counts and checksums what goes through it."""

    def __init__(self, fh):
        self.fh, self.size, self.hash = fh, 0, xxhash.xxh3_128()

    def write(self, data) -> int:
        self.fh.write(data)
        self.hash.update(data)
        self.size += len(data)
        return len(data)


def _write_npy(path: pathlib.Path, arr: np.ndarray) -> tuple[int, str]:
    """Write ``arr`` as a ``.npy`` file, streamed (numpy writes it in chunks of 16 MiB, so no
    copy of a large map is made); its size and checksum."""
    with open(path, "wb") as fh:
        out = _HashingFile(fh)
        _FMT.write_array(out, np.ascontiguousarray(arr), allow_pickle=False)
    return out.size, out.hash.hexdigest()


def _parse_npy(data: bytes) -> np.ndarray:
    head = io.BytesIO(data[:65536])
    version = _FMT.read_magic(head)
    read_header = _FMT.read_array_header_1_0 if version == (1, 0) else _FMT.read_array_header_2_0
    shape, fortran, dtype = read_header(head)
    if dtype.hasobject:
        raise ValueError("object arrays are not stored")
    count = int(np.prod(shape, dtype=np.int64))
    arr = np.frombuffer(data, dtype=dtype, offset=head.tell(), count=count)
    return arr.reshape(shape, order="F" if fortran else "C")


class DamagedEntry(Exception):
    pass


_MANIFEST_BYTES = 1 << 20  # a manifest names a few files; anything bigger is damage


def _read_bounded(path: pathlib.Path, size) -> bytes:
    """At most ``size + 1`` bytes of a regular file (a manifest cannot make us read a device,
    nor wait on a FIFO: it is opened without blocking, then refused)."""
    import stat

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise DamagedEntry(f"file {path.name} is missing") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):  # before fdopen, which refuses a folder with its own error
        os.close(fd)
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise DamagedEntry(f"{path.name} is {kind}")
    with os.fdopen(fd, "rb") as fh:
        # never more than the file holds: a manifest claiming 2**40 - 1 bytes must not make
        # read() allocate them
        return fh.read(min(int(size), st.st_size) + 1)


def _read_manifest(folder: pathlib.Path) -> dict:
    """The entry's manifest, checked for shape: any deviation is :class:`DamagedEntry`."""
    data = _read_bounded(folder / "manifest.json", _MANIFEST_BYTES)
    if len(data) > _MANIFEST_BYTES:
        raise DamagedEntry("manifest too large")
    try:
        manifest = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise DamagedEntry(f"manifest unreadable ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("scheme") != KEY_SCHEME:
        raise DamagedEntry("manifest of another scheme")
    if not isinstance(manifest.get("outputs"), dict):
        raise DamagedEntry("manifest has no outputs mapping")
    return manifest


def _port_arrays(manifest: dict, port: str, ptype: str) -> dict:
    """``{part: {"file", "bytes", "xxh3_128"}}`` of one output, each checked for shape; a file
    name is a plain name inside the entry's folder."""
    info = manifest["outputs"].get(port)
    if not isinstance(info, dict) or info.get("type") != ptype:
        raise DamagedEntry(f"output '{port}' missing from the manifest")
    arrays = info.get("arrays")
    if not isinstance(arrays, dict):
        raise DamagedEntry(f"output '{port}' has no arrays mapping")
    for part, meta in arrays.items():
        ok = (isinstance(part, str) and isinstance(meta, dict)
              and isinstance(meta.get("file"), str) and isinstance(meta.get("xxh3_128"), str)
              and isinstance(meta.get("bytes"), int) and not isinstance(meta["bytes"], bool)
              and 0 <= meta["bytes"] < 2**40)
        name = meta.get("file") if ok else None
        if not ok or not name or "/" in name or "\\" in name or name in (".", "..") \
                or name == "manifest.json":
            raise DamagedEntry(f"output '{port}' lists a malformed array entry")
    return arrays


def _touch(folder: pathlib.Path) -> None:
    """Mark an entry as just used (its manifest's mtime: the least-recently-used order that
    prune follows); a failure only leaves the order as it was."""
    try:
        os.utime(folder / "manifest.json")
    except OSError:
        pass


class NullStore(Store):
    """No cache: every node computes (``--no-cache``)."""

    enabled = False

    def get(self, key: str, ports: dict[str, str]):
        return None

    def put(self, key: str, ports: dict[str, str], values: dict):
        pass


class DiskStore(Store):
    """The cache folder ``root`` (module docstring); ``warn(message)`` hears of damaged
    entries and failed writes. Code fingerprints are remembered in ``<root>/code``."""

    def __init__(self, root, warn=None):
        self.root = pathlib.Path(root).expanduser()
        self.entries = self.root / f"v{KEY_SCHEME}"
        self.tmp = self.root / "tmp"
        self.warn = warn or (lambda msg: None)
        self.fingerprints = FingerprintMemo(self.root / "code")

    def code_fingerprint(self, func) -> str:
        """The function's fingerprint, remembered across processes (``<root>/code``)."""
        return self.fingerprints(func)

    def path_of(self, key: str) -> pathlib.Path:
        return self.entries / key[:2] / key

    # -- reading ---------------------------------------------------------------------------
    def _read(self, folder: pathlib.Path, ports: dict[str, str]) -> dict:
        manifest = _read_manifest(folder)
        values = {}
        for port, ptype in ports.items():
            arrays = {}
            for part, meta in _port_arrays(manifest, port, ptype).items():
                data = _read_bounded(folder / meta["file"], meta["bytes"])
                if len(data) != meta["bytes"] or _checksum(data) != meta["xxh3_128"]:
                    raise DamagedEntry(f"file {meta['file']} fails its checksum")
                try:
                    arrays[part] = _parse_npy(data)
                except Exception as exc:  # noqa: BLE001 - any parse failure is damage
                    raise DamagedEntry(f"file {meta['file']} is not a valid array ({exc})") from None
            try:
                values[port] = freeze(TYPES[ptype].from_arrays(arrays))
            except Exception as exc:  # noqa: BLE001
                raise DamagedEntry(f"output '{port}' cannot be rebuilt ({exc})") from None
        return values

    def get(self, key: str, ports: dict[str, str]):
        """The stored values ``{port: value}`` of entry ``key``, or None (absent or damaged)."""
        folder = self.path_of(key)
        if not folder.is_dir():
            return None
        try:
            values = self._read(folder, ports)
        except Exception as exc:  # noqa: BLE001 - whatever is wrong with an entry is damage
            if not folder.exists():
                return None  # removed under us (prune or repair by another process): a miss
            self.warn(f"cache entry {key[:12]} is damaged ({exc}); recomputing")
            self.remove(key)
            return None
        _touch(folder)
        return values

    def has(self, key: str, ports: dict[str, str]) -> bool:
        """Whether entry ``key`` is there, whole, for ``ports``: its manifest checked as
        :meth:`get` checks it, and every array file a regular file of the listed size. The
        arrays' checksums are checked by :meth:`get` when the values are read (a damaged entry
        is repaired then); False sends the caller to :meth:`get`, which repairs it now."""
        import stat

        folder = self.path_of(key)
        try:
            manifest = _read_manifest(folder)
            for port, ptype in ports.items():
                for meta in _port_arrays(manifest, port, ptype).values():
                    st = os.stat(folder / meta["file"])
                    if not stat.S_ISREG(st.st_mode) or st.st_size != meta["bytes"]:
                        return False
        except Exception:  # noqa: BLE001 - absent or damaged: get() reports and repairs it
            return False
        _touch(folder)
        return True

    def map_sizes(self, key: str, ports: dict[str, str]) -> list[tuple[int, int]]:
        """(height, width) of every map entry ``key`` stores for ``ports``, read from the
        manifest and the arrays' headers only (nothing is checked or decoded: :meth:`get` does
        that); empty when the entry is absent or unreadable."""
        folder = self.path_of(key)
        try:
            stored = json.loads((folder / "manifest.json").read_bytes()).get("outputs", {})
            sizes = []
            for port, ptype in ports.items():
                if not TYPES[ptype].is_map:
                    continue
                for meta in stored[port]["arrays"].values():
                    with open(folder / meta["file"], "rb") as fh:
                        version = _FMT.read_magic(fh)
                        shape = (_FMT.read_array_header_1_0 if version == (1, 0)
                                 else _FMT.read_array_header_2_0)(fh)[0]
                    if len(shape) >= 2:
                        sizes.append((int(shape[0]), int(shape[1])))
            return sizes
        except Exception:  # noqa: BLE001 - absent or damaged: get() reports and repairs it
            return []

    # -- writing ---------------------------------------------------------------------------
    def put(self, key: str, ports: dict[str, str], values: dict):
        final = self.path_of(key)
        if final.is_dir():
            return
        self._clear_obstacles(final)
        work = self.tmp / f"{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        try:
            work.mkdir(parents=True)
            manifest = {"scheme": KEY_SCHEME, "key": key, "created": time.time(), "outputs": {}}
            for port, ptype in ports.items():
                arrays = TYPES[ptype].to_arrays(values[port])
                info = {"type": ptype, "arrays": {}}
                for part, arr in arrays.items():
                    name = f"{port}.{part}.npy" if part else f"{port}.npy"
                    size, digest = _write_npy(work / name, arr)
                    info["arrays"][part] = {"file": name, "bytes": size, "xxh3_128": digest}
                manifest["outputs"][port] = info
            (work / "manifest.json").write_text(json.dumps(manifest, sort_keys=True))
            final.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.rename(work, final)
            except OSError:
                if not final.is_dir():
                    raise
                # another process stored the same entry first: keep theirs
        except OSError as exc:
            self.warn(f"could not store cache entry {key[:12]} ({exc}); continuing without it")
        finally:
            if work.exists():
                shutil.rmtree(work, ignore_errors=True)

    def _clear_obstacles(self, final: pathlib.Path):
        """Remove a file standing where the store needs a folder (the tmp folder, ``v<N>``,
        the shard or the entry itself), so that a stray file is repaired once, not warned
        about on every run."""
        for path in (self.tmp, self.entries, final.parent, final):
            try:
                if path.is_symlink() or (path.exists() and not path.is_dir()):
                    path.unlink()
                    self.warn(f"removed the file {path} that stood where the cache keeps a "
                              "folder")
            except OSError:
                pass  # put() then fails and warns once for this entry

    # -- side files: what a loader read besides its path params -----------------------------
    def _side_path(self, key: str) -> pathlib.Path:
        return self.root / "sides" / key[:2] / f"{key}.json"

    def get_side_files(self, key: str) -> list | None:
        """The side files ``[{"path", "name"}]`` the node of key ``key`` read when it last
        computed, or None (never recorded, or a damaged record: the node recomputes)."""
        try:
            data = _read_bounded(self._side_path(key), _MANIFEST_BYTES)
            files = json.loads(data)
        except (DamagedEntry, OSError, ValueError, UnicodeDecodeError):
            return None
        if not isinstance(files, list) or not files or not all(
                isinstance(f, dict) and isinstance(f.get("path"), str)
                and isinstance(f.get("name"), str) for f in files):
            return None
        return [{"path": f["path"], "name": f["name"]} for f in files]

    def put_side_files(self, key: str, files: list):
        """Record (replacing any older record) the side files of the node of key ``key``."""
        final = self._side_path(key)
        tmp = final.with_name(f".{final.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}")
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(files, sort_keys=True))
            os.replace(tmp, final)
        except OSError as exc:
            self.warn(f"could not record the files read for cache entry {key[:12]} ({exc})")
        finally:
            if tmp.exists():
                tmp.unlink()

    def remove(self, key: str) -> bool:
        """Remove entry ``key``; True if it is gone (or was never there)."""
        folder = self.path_of(key)
        if not folder.exists() and not folder.is_symlink():
            return True
        trash = self.tmp / f"trash.{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        try:
            trash.parent.mkdir(parents=True, exist_ok=True)
            os.rename(folder, trash)
        except OSError:
            return not folder.exists()
        shutil.rmtree(trash, ignore_errors=True)
        return True

    # -- inspection --------------------------------------------------------------------------
    def entries_info(self) -> list[tuple[str, float, int]]:
        """``(key, last used, bytes)`` of every complete entry."""
        out = []
        if not self.entries.is_dir():
            return out
        for shard in self.entries.iterdir():
            if not shard.is_dir():
                continue
            for folder in shard.iterdir():
                try:
                    used = (folder / "manifest.json").stat().st_mtime
                    size = sum(f.stat().st_size for f in folder.iterdir())
                except OSError:
                    continue
                out.append((folder.name, used, size))
        return out


def open_store(cache_dir=None, *, no_cache: bool = False, warn=None) -> Store:
    """The store a run uses: none kept with ``no_cache``, else the cache folder ``cache_dir``
    (default :func:`default_cache_dir`). A folder path that is a file, holds a NUL byte or
    is otherwise unwritable as a path is refused (:class:`graph.errors.SettingError` naming
    ``--cache-dir``)."""
    from ..errors import SettingError, clip
    from ..files import check_path_text

    if no_cache:
        return NullStore()
    if cache_dir is not None and not isinstance(cache_dir, (str, os.PathLike)):
        raise SettingError(f"the cache folder must be a path, not {type(cache_dir).__name__}",
                           field="--cache-dir")
    root = pathlib.Path(cache_dir).expanduser() if cache_dir else default_cache_dir()
    check_path_text(root, "--cache-dir")
    if root.exists() and not root.is_dir():
        raise SettingError(f"the cache folder {clip(root)} is a file", field="--cache-dir")
    return DiskStore(root, warn=warn)
