"""The on-disk store on its own: where it lives, what an entry holds, damage of every shape
(a warning, the entry removed, then a recompute), failed writes leave nothing behind."""

from __future__ import annotations

import json
import os
import pathlib

import numpy as np
import pytest

from graph.cache import store as store_mod
from graph.cache.keys import KEY_SCHEME
from graph.cache.store import DiskStore, NullStore, _parse_npy, default_cache_dir
from graph.types import Mesh

KEY = "ab" * 32
PORTS = {"normals": "normals", "mask": "mask"}


def _values():
    rng = np.random.default_rng(1)
    n = rng.normal(size=(6, 5, 3)).astype(np.float32)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return {"normals": n, "mask": rng.random((6, 5)) > 0.5}


@pytest.fixture()
def store(tmp_path):
    warnings = []
    s = DiskStore(tmp_path / "cache", warn=warnings.append)
    s.warnings = warnings
    return s


def test_cache_folder_env_then_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("RELIEF_CACHE_DIR", "~/mine")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "home" / "mine"
    monkeypatch.setenv("RELIEF_CACHE_DIR", "")  # empty means unset
    assert default_cache_dir() == tmp_path / "xdg" / "relief"
    monkeypatch.delenv("RELIEF_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", "~/x")
    assert default_cache_dir() == tmp_path / "home" / "x" / "relief"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "relief"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "relief"


def test_layout_and_round_trip(store):
    values = _values()
    store.put(KEY, PORTS, values)
    folder = store.path_of(KEY)
    assert folder == store.root / f"v{KEY_SCHEME}" / KEY[:2] / KEY and folder.is_dir()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["scheme"] == KEY_SCHEME and manifest["key"] == KEY
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", "mask.npy",
                                                        "normals.npy"]
    for port, info in manifest["outputs"].items():
        meta = info["arrays"][""]
        data = (folder / meta["file"]).read_bytes()
        assert info["type"] == PORTS[port] and meta["bytes"] == len(data)
        assert np.array_equal(np.load(folder / meta["file"]), values[port])
    back = store.get(KEY, PORTS)
    for port in PORTS:
        assert back[port].dtype == values[port].dtype
        assert np.array_equal(back[port], values[port]) and not back[port].flags.writeable
    assert not list((store.root / "tmp").iterdir())  # the work folder was moved, not copied
    assert store.warnings == []
    [(key, used, size)] = store.entries_info()
    assert key == KEY and size == sum(p.stat().st_size for p in folder.iterdir())
    assert used == (folder / "manifest.json").stat().st_mtime


def test_a_mesh_is_stored_in_two_parts(store):
    mesh = Mesh(np.arange(12.0).reshape(4, 3), np.array([[0, 1, 2], [0, 2, 3]]))
    store.put(KEY, {"m": "mesh"}, {"m": mesh})
    names = sorted(p.name for p in store.path_of(KEY).iterdir())
    assert names == ["m.faces.npy", "m.vertices.npy", "manifest.json"]
    back = store.get(KEY, {"m": "mesh"})["m"]
    assert np.array_equal(back.vertices, mesh.vertices) and np.array_equal(back.faces, mesh.faces)
    # an entry whose parts cannot make a mesh again is damaged
    mpath = store.path_of(KEY) / "manifest.json"
    m = json.loads(mpath.read_text())
    del m["outputs"]["m"]["arrays"]["faces"]
    mpath.write_text(json.dumps(m))
    assert store.get(KEY, {"m": "mesh"}) is None
    assert len(store.warnings) == 1 and "cannot be rebuilt" in store.warnings[0]
    assert not store.path_of(KEY).exists()


def test_reading_an_entry_marks_it_recently_used(store):
    store.put(KEY, PORTS, _values())
    manifest = store.path_of(KEY) / "manifest.json"
    os.utime(manifest, (1_000_000, 1_000_000))
    assert store.get(KEY, PORTS) is not None
    assert manifest.stat().st_mtime > 1_000_000


def test_a_second_put_keeps_the_first_entry(store):
    store.put(KEY, PORTS, _values())
    before = (store.path_of(KEY) / "manifest.json").read_bytes()
    other = {k: v.copy() for k, v in _values().items()}
    other["normals"][0, 0] = (0, 0, 1)
    store.put(KEY, PORTS, other)
    assert (store.path_of(KEY) / "manifest.json").read_bytes() == before
    assert np.array_equal(store.get(KEY, PORTS)["normals"], _values()["normals"])


def test_losing_the_race_to_store_an_entry_is_quiet(store, monkeypatch):
    """Another process renames its copy into place between our check and our rename."""
    def rename_taken(src, dst):
        pathlib.Path(dst).mkdir(parents=True)
        (pathlib.Path(dst) / "manifest.json").write_text("theirs")
        raise OSError(39, "Directory not empty")

    monkeypatch.setattr(store_mod.os, "rename", rename_taken)
    store.put(KEY, PORTS, _values())
    assert store.warnings == [] and not list((store.root / "tmp").iterdir())
    assert (store.path_of(KEY) / "manifest.json").read_text() == "theirs"


def test_a_failed_write_warns_and_leaves_no_temp_folder(store, monkeypatch):
    def full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store_mod.os, "rename", full)
    store.put(KEY, PORTS, _values())
    assert store.warnings == [f"could not store cache entry {KEY[:12]} ([Errno 28] No space "
                              "left on device); continuing without it"]
    assert list((store.root / "tmp").iterdir()) == []
    assert not store.path_of(KEY).exists()
    monkeypatch.undo()
    # a failure that is not the disk's still cleans up, and is not hidden
    with pytest.raises(KeyError):
        store.put(KEY, PORTS, {"normals": _values()["normals"]})
    assert list((store.root / "tmp").iterdir()) == []
    assert not store.path_of(KEY).exists()
    store.put(KEY, PORTS, _values())  # and the next write works
    assert store.get(KEY, PORTS) is not None and len(store.warnings) == 1


def _damage(folder: pathlib.Path, how: str):
    mpath = folder / "manifest.json"
    m = json.loads(mpath.read_text())
    if how == "outputs_list":
        m["outputs"] = []
    elif how == "arrays_text":
        m["outputs"]["normals"]["arrays"] = "x"
    elif how == "file_number":
        m["outputs"]["normals"]["arrays"][""]["file"] = 123
    elif how == "port_missing":
        del m["outputs"]["mask"]
    elif how == "port_type":
        m["outputs"]["mask"]["type"] = "labels"
    elif how == "scheme":
        m["scheme"] = KEY_SCHEME + 1
    elif how == "not_a_dict":
        m = [m]
    elif how == "bytes":
        m["outputs"]["mask"]["arrays"][""]["bytes"] += 1
    elif how == "checksum":
        m["outputs"]["mask"]["arrays"][""]["xxh3_128"] = "0" * 32
    elif how == "meta_missing":
        del m["outputs"]["mask"]["arrays"][""]["xxh3_128"]
    elif how == "file_is_folder":
        (folder / "mask.npy").unlink()
        (folder / "mask.npy").mkdir()
        return
    elif how == "file_missing":
        (folder / "mask.npy").unlink()
        return
    elif how == "bytes_huge":
        m["outputs"]["mask"]["arrays"][""]["bytes"] = 2**40
    elif how == "bytes_bool":
        m["outputs"]["mask"]["arrays"][""]["bytes"] = True
    elif how == "file_outside":
        m["outputs"]["mask"]["arrays"][""]["file"] = "../mask.npy"
    elif how == "file_is_manifest":
        m["outputs"]["mask"]["arrays"][""]["file"] = "manifest.json"
    elif how == "not_json":
        mpath.write_text("{trunc")
        return
    elif how == "not_utf8":
        mpath.write_bytes(b"\xff\xfe")
        return
    elif how in ("array_shape", "array_dtype"):
        # a valid, checksummed .npy of another shape (normals without their channel axis)
        # or dtype (float64 normals) than the port's type
        arr = np.load(folder / "normals.npy")
        arr = arr[..., 0] if how == "array_shape" else arr.astype(np.float64)
        import io

        buf = io.BytesIO()
        np.save(buf, arr)
        data = buf.getvalue()
        (folder / "normals.npy").write_bytes(data)
        m["outputs"]["normals"]["arrays"][""].update(
            bytes=len(data), xxh3_128=store_mod._checksum(data))
    elif how == "array_header":
        npy = folder / "mask.npy"
        data = b"\x93NUMPX" + npy.read_bytes()[6:]
        npy.write_bytes(data)
        m["outputs"]["mask"]["arrays"][""].update(
            bytes=len(data), xxh3_128=store_mod._checksum(data))
    mpath.write_text(json.dumps(m))


# how -> what the warning says the damage is
DAMAGE = {"outputs_list": "no outputs mapping", "arrays_text": "has no arrays mapping",
          "file_number": "malformed array entry", "port_missing": "missing from the manifest",
          "port_type": "missing from the manifest", "scheme": "another scheme",
          "not_a_dict": "another scheme", "bytes": "fails its checksum",
          "checksum": "fails its checksum", "meta_missing": "malformed array entry",
          "not_json": "manifest unreadable", "not_utf8": "manifest unreadable",
          "array_header": "is not a valid array", "file_is_folder": "mask.npy is a folder",
          "file_missing": "mask.npy is missing", "bytes_huge": "malformed array entry",
          "bytes_bool": "malformed array entry", "file_outside": "malformed array entry",
          "file_is_manifest": "malformed array entry",
          "array_shape": "output 'normals' cannot be rebuilt (normals must have 3 dimensions",
          "array_dtype": "output 'normals' cannot be rebuilt (stored as float64, not float32)"}


@pytest.mark.parametrize("how", DAMAGE)
def test_a_damaged_entry_is_a_warning_removed_then_stored_again(store, how):
    values = _values()
    store.put(KEY, PORTS, values)
    _damage(store.path_of(KEY), how)
    assert store.get(KEY, PORTS) is None
    assert len(store.warnings) == 1, store.warnings
    assert store.warnings[0].startswith(f"cache entry {KEY[:12]} is damaged (")
    assert store.warnings[0].endswith("); recomputing")
    assert DAMAGE[how] in store.warnings[0], store.warnings[0]
    assert not store.path_of(KEY).exists()
    assert list((store.root / "tmp").iterdir()) == []  # the trash is emptied
    store.put(KEY, PORTS, values)
    back = store.get(KEY, PORTS)
    assert np.array_equal(back["mask"], values["mask"]) and len(store.warnings) == 1


def test_an_absent_entry_is_a_quiet_miss(store):
    assert store.get(KEY, PORTS) is None and store.warnings == []
    store.remove(KEY)  # nothing to remove: no error
    assert not (store.root / "tmp").exists() or not list((store.root / "tmp").iterdir())


def test_entries_info_skips_stray_files(store):
    store.put(KEY, PORTS, _values())
    (store.entries / "zz").write_text("a stray file where a shard goes")
    (store.path_of(KEY).parent / ("ab" + "0" * 62)).mkdir()  # no manifest: not complete
    assert [e[0] for e in store.entries_info()] == [KEY]
    assert DiskStore(store.root / "elsewhere").entries_info() == []


def test_npy_headers_of_both_versions_and_orders():
    a = np.arange(24, dtype=np.float32).reshape(4, 6)
    import io

    for version in ((1, 0), (2, 0)):
        for arr in (a, np.asfortranarray(a)):
            bio = io.BytesIO()
            np.lib.format.write_array(bio, arr, version=version)
            back = _parse_npy(bio.getvalue())
            assert back.shape == (4, 6) and np.array_equal(back, a)
    bio = io.BytesIO()
    np.lib.format.write_array(bio, np.array([{}, None], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError):
        _parse_npy(bio.getvalue())


def test_the_null_store_keeps_nothing():
    s = NullStore()
    s.put(KEY, PORTS, _values())
    assert s.get(KEY, PORTS) is None and s.enabled is False and s.root is None
    assert DiskStore.enabled is True


def test_a_manifest_of_up_to_one_mebibyte_is_read(store):
    store.put(KEY, PORTS, _values())
    mpath = store.path_of(KEY) / "manifest.json"
    text = mpath.read_text()
    mpath.write_text(text + " " * ((1 << 20) - len(text)))  # JSON allows trailing spaces
    assert store.get(KEY, PORTS) is not None and store.warnings == []
    mpath.write_text(text + " " * ((1 << 20) + 1 - len(text)))
    assert store.get(KEY, PORTS) is None and "manifest too large" in store.warnings[0]


def test_an_array_entry_just_under_the_size_bound_is_checked_by_its_bytes(store):
    store.put(KEY, PORTS, _values())
    mpath = store.path_of(KEY) / "manifest.json"
    m = json.loads(mpath.read_text())
    m["outputs"]["mask"]["arrays"][""]["bytes"] = 2**40 - 1  # well formed, but not the file
    mpath.write_text(json.dumps(m))
    assert store.get(KEY, PORTS) is None and "fails its checksum" in store.warnings[0]


def test_map_sizes_read_from_the_headers(store, tmp_path):
    assert store.map_sizes(KEY, PORTS) == []  # absent
    store.put(KEY, PORTS, _values())
    assert store.map_sizes(KEY, PORTS) == [(6, 5), (6, 5)]
    assert store.map_sizes(KEY, {"mask": "mask"}) == [(6, 5)]
    # an array written with a version 2.0 header
    import io

    bio = io.BytesIO()
    np.lib.format.write_array(bio, np.zeros((7, 3), bool), version=(2, 0))
    (store.path_of(KEY) / "mask.npy").write_bytes(bio.getvalue())
    assert store.map_sizes(KEY, {"mask": "mask"}) == [(7, 3)]
    mesh = Mesh(np.arange(12.0).reshape(4, 3), np.array([[0, 1, 2], [0, 2, 3]]))
    store.put("cd" * 32, {"m": "mesh", "h": "height"}, {"m": mesh, "h": np.zeros((2, 9),
                                                                               np.float32)})
    assert store.map_sizes("cd" * 32, {"m": "mesh", "h": "height"}) == [(2, 9)]  # maps only
    (store.path_of(KEY) / "manifest.json").write_text("{trunc")
    assert store.map_sizes(KEY, PORTS) == []


def test_remove_says_whether_the_entry_is_gone(store, monkeypatch):
    store.put(KEY, PORTS, _values())
    assert store.remove(KEY) is True and not store.path_of(KEY).exists()
    assert store.remove(KEY) is True  # never there: gone
    store.put(KEY, PORTS, _values())

    def busy(src, dst):
        raise OSError(16, "Device or resource busy")

    monkeypatch.setattr(store_mod.os, "rename", busy)
    assert store.remove(KEY) is False and store.path_of(KEY).is_dir()


def test_side_files_are_recorded_and_read_back(store):
    files = [{"path": "/data/a.bin", "name": "a.bin"}, {"path": "/data/t.png", "name": "t.png"}]
    store.put_side_files(KEY, files)  # a fresh cache: every folder is made
    assert store.get_side_files(KEY) == files and store.warnings == []
    store.put_side_files(KEY, files[:1])  # replaced
    assert store.get_side_files(KEY) == files[:1]
    assert store.get_side_files("cd" * 32) is None
    side = store.root / "sides" / KEY[:2]
    assert [p.name for p in side.iterdir()] == [f"{KEY}.json"]  # no temporary left
    for text in ("{trunc", "[]", '{"path": "x"}', '[{"path": 1, "name": "a"}]', '["x"]'):
        (side / f"{KEY}.json").write_text(text)
        assert store.get_side_files(KEY) is None


def test_a_side_record_that_cannot_be_written_warns(store):
    store.root.mkdir(parents=True)
    (store.root / "sides").write_text("a file where the side records go")
    store.put_side_files(KEY, [{"path": "/a", "name": "a"}])
    assert len(store.warnings) == 1
    assert store.warnings[0].startswith(f"could not record the files read for cache entry "
                                        f"{KEY[:12]} (")
    assert store.get_side_files(KEY) is None


def test_an_entry_that_is_a_dangling_link_is_removed(store, tmp_path):
    link = store.path_of(KEY)
    link.parent.mkdir(parents=True)
    link.symlink_to(tmp_path / "gone")
    assert not link.exists() and link.is_symlink()
    assert store.remove(KEY) is True
    assert not link.is_symlink()


# -- telling a hit unread, stray files, opening a store ----------------------------------------------
def test_has_tells_a_whole_entry_from_its_manifest_and_file_sizes(store):
    assert store.has(KEY, PORTS) is False
    store.put(KEY, PORTS, _values())
    folder = store.path_of(KEY)
    os.utime(folder / "manifest.json", (1, 1))
    assert store.has(KEY, PORTS) is True and store.has(KEY, {"mask": "mask"}) is True
    assert (folder / "manifest.json").stat().st_mtime > 1  # told: marked as just used
    assert store.has(KEY, {"mask": "labels"}) is False  # another type than stored
    assert store.has(KEY, {"other": "mask"}) is False
    data = (folder / "mask.npy").read_bytes()
    (folder / "mask.npy").write_bytes(data + b"x")  # a size other than listed
    assert store.has(KEY, PORTS) is False
    (folder / "mask.npy").unlink()
    os.mkfifo(folder / "mask.npy")  # not a regular file
    assert store.has(KEY, PORTS) is False
    assert store.warnings == []  # has() only tells; get() reports and repairs


def test_an_array_file_that_is_no_regular_file_is_damage(store):
    store.put(KEY, PORTS, _values())
    folder = store.path_of(KEY)
    (folder / "mask.npy").unlink()
    os.mkfifo(folder / "mask.npy")
    assert store.get(KEY, PORTS) is None
    assert "mask.npy is not a regular file" in store.warnings[0]


def test_an_entry_removed_while_being_read_is_a_quiet_miss(store, monkeypatch):
    import shutil

    store.put(KEY, PORTS, _values())
    real = store_mod._read_manifest

    def vanish(folder):
        shutil.rmtree(folder)  # another process pruned it
        return real(folder)

    monkeypatch.setattr(store_mod, "_read_manifest", vanish)
    assert store.get(KEY, PORTS) is None and store.warnings == []


def test_an_output_of_several_arrays_names_a_file_per_part(store):
    mesh = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    store.put(KEY, {"m": "mesh", "t": "table"},
              {"m": mesh, "t": __import__("graph.types", fromlist=["Table"]).Table(("a",), ())})
    names = sorted(p.name for p in store.path_of(KEY).iterdir())
    assert names == ["m.faces.npy", "m.vertices.npy", "manifest.json", "t.json.npy"]
    manifest = json.loads((store.path_of(KEY) / "manifest.json").read_text())
    assert manifest["scheme"] == KEY_SCHEME and manifest["key"] == KEY
    assert manifest["outputs"]["m"]["type"] == "mesh"
    assert manifest["outputs"]["m"]["arrays"]["faces"]["file"] == "m.faces.npy"
    assert manifest["outputs"]["m"]["arrays"]["faces"]["bytes"] == (
        store.path_of(KEY) / "m.faces.npy").stat().st_size


@pytest.mark.parametrize("where", ["tmp", "entries", "shard", "entry"])
def test_a_stray_file_where_the_store_needs_a_folder_is_removed_once(store, where):
    store.root.mkdir(parents=True)
    path = {"tmp": store.tmp, "entries": store.entries, "shard": store.path_of(KEY).parent,
            "entry": store.path_of(KEY)}[where]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("in the way")
    store.put(KEY, PORTS, _values())
    assert store.warnings == [f"removed the file {path} that stood where the cache keeps a "
                              "folder"]
    assert store.get(KEY, PORTS) is not None


def test_a_link_where_the_store_needs_a_folder_is_removed(store, tmp_path):
    store.root.mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    store.tmp.symlink_to(tmp_path / "elsewhere")
    store.put(KEY, PORTS, _values())
    assert len(store.warnings) == 1 and list((tmp_path / "elsewhere").iterdir()) == []
    assert store.get(KEY, PORTS) is not None and not store.tmp.is_symlink()


def test_open_store_gives_none_a_folder_or_refuses(tmp_path, monkeypatch):
    from graph.errors import SettingError

    assert isinstance(store_mod.open_store(tmp_path, no_cache=True), NullStore)
    s = store_mod.open_store(tmp_path / "c")
    assert isinstance(s, DiskStore) and s.root == tmp_path / "c"
    monkeypatch.setenv("RELIEF_CACHE_DIR", str(tmp_path / "env"))
    assert store_mod.open_store().root == tmp_path / "env"
    assert store_mod.open_store("").root == tmp_path / "env"
    heard = []
    s = store_mod.open_store(tmp_path / "w", warn=heard.append)
    s.warn("x")
    assert heard == ["x"]
    (tmp_path / "f").write_text("x")
    with pytest.raises(SettingError) as e:
        store_mod.open_store(tmp_path / "f")
    assert e.value.message == f"the cache folder {tmp_path / 'f'} is a file"
    assert e.value.field == "--cache-dir"
    with pytest.raises(SettingError) as e:
        store_mod.open_store(5)
    assert e.value.message == "the cache folder must be a path, not int"
    with pytest.raises(SettingError, match="NUL"):
        store_mod.open_store(str(tmp_path / "a\0b"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert store_mod.open_store("~/c").root == tmp_path / "home" / "c"


def test_a_disk_store_root_is_expanded_and_keeps_its_layout(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    s = DiskStore("~/cache")
    assert s.root == tmp_path / "cache" and s.tmp == tmp_path / "cache" / "tmp"
    assert s.entries == tmp_path / "cache" / f"v{KEY_SCHEME}"
    assert s.path_of(KEY) == s.entries / KEY[:2] / KEY
    s.warn("nobody listens")  # the default: no error
