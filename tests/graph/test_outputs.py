"""Writing outputs: atomic files, all or nothing, the index of what made each file, and files
kept only while nothing that made them changed."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib

import numpy as np
import pytest

from graph import outputs as out_mod
from graph.errors import OutputError, SettingError
from graph.outputs import INDEX, atomic_path, sha256_file, write_outputs
from graph.plan import OutputPlan, Source
from graph.registry import Writer


def _npy_writer(path, value, meta):
    with open(path, "wb") as fh:
        np.save(fh, value)


def _plans(*names, writer=None):
    w = writer or Writer("height", "npy", _npy_writer, "")
    return [OutputPlan(n, Source(f"node{i}", "height"), "height", w) for i, n in enumerate(names)]


def _values(n, scale=1.0):
    return {(f"node{i}", "height"): np.full((2, 3), scale * (i + 1), np.float32)
            for i in range(n)}


def _keys(n, tag="k"):
    return {f"node{i}": f"{tag}{i}" for i in range(n)}


def _no_temp_files(folder):
    return [p.name for p in pathlib.Path(folder).rglob("*") if ".tmp-" in p.name] == []


def test_atomic_path_replaces_only_on_success(tmp_path):
    final = tmp_path / "sub" / "f.txt"
    with atomic_path(final) as tmp:
        assert tmp.parent == final.parent and tmp.name.startswith(".f.tmp-")
        assert tmp.suffix == ".txt" and f"-{os.getpid()}-" in tmp.name
        tmp.write_text("one")
        assert not final.exists()
    assert final.read_text() == "one"
    with pytest.raises(RuntimeError):
        with atomic_path(final) as tmp:
            tmp.write_text("two")
            raise RuntimeError("writer failed")
    assert final.read_text() == "one" and _no_temp_files(tmp_path)


def test_sha256_of_a_file_larger_than_one_chunk(tmp_path):
    data = os.urandom((1 << 20) + 12345)
    (tmp_path / "big").write_bytes(data)
    assert sha256_file(tmp_path / "big") == hashlib.sha256(data).hexdigest()


def test_report_and_index(tmp_path):
    out = tmp_path / "out"
    rep = write_outputs(_plans("a.npy", "sub/b.npy"), _values(2), out, {"m": "1"}, _keys(2))
    assert set(rep) == {"a.npy", "sub/b.npy"}
    for name, r in rep.items():
        path = out / name
        assert r == {"ref": f"node{0 if name == 'a.npy' else 1}.height", "path": str(path),
                     "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    assert np.array_equal(np.load(out / "sub/b.npy"), np.full((2, 3), 2, np.float32))
    index = json.loads((out / INDEX).read_text())
    assert set(index) == {"a.npy", "sub/b.npy"}
    st = (out / "a.npy").stat()
    assert index["a.npy"]["size"] == st.st_size and index["a.npy"]["mtime_ns"] == st.st_mtime_ns
    assert index["a.npy"]["sha256"] == rep["a.npy"]["sha256"]
    assert index["a.npy"]["identity"] != index["sub/b.npy"]["identity"]
    assert _no_temp_files(out)


def test_unchanged_outputs_are_kept_and_the_index_left_alone(tmp_path):
    out = tmp_path / "out"
    plans = _plans("a.npy", "b.npy")
    write_outputs(plans, _values(2), out, {"m": "1"}, _keys(2))
    os.utime(out / INDEX, ns=(10**9, 10**9))
    stamp = (out / "a.npy").stat().st_mtime_ns
    rep = write_outputs(plans, _values(2), out, {"m": "1"}, _keys(2))
    assert rep["a.npy"]["kept"] is True and rep["b.npy"]["kept"] is True
    assert (out / "a.npy").stat().st_mtime_ns == stamp
    assert (out / INDEX).stat().st_mtime_ns == 10**9  # nothing new to record
    # a new key, new metadata or a file changed by someone rewrites that output only
    keys = _keys(2)
    keys["node1"] = "other"
    rep = write_outputs(plans, _values(2, 3.0), out, {"m": "1"}, keys)
    assert rep["a.npy"].get("kept") and "kept" not in rep["b.npy"]
    assert np.load(out / "b.npy")[0, 0] == 6.0 and np.load(out / "a.npy")[0, 0] == 1.0
    assert (out / INDEX).stat().st_mtime_ns != 10**9
    rep = write_outputs(plans, _values(2, 3.0), out, {"m": "2"}, keys)
    assert "kept" not in rep["a.npy"] and "kept" not in rep["b.npy"]
    size = (out / "a.npy").stat().st_size
    (out / "a.npy").write_bytes(b"x" * size)  # same size, new time
    rep = write_outputs(plans, _values(2, 3.0), out, {"m": "2"}, keys)
    assert "kept" not in rep["a.npy"] and rep["b.npy"].get("kept")
    (out / "b.npy").unlink()
    rep = write_outputs(plans, _values(2, 3.0), out, {"m": "2"}, keys)
    assert "kept" not in rep["b.npy"] and (out / "b.npy").is_file()
    st = (out / "a.npy").stat()
    os.utime(out / "a.npy", ns=(st.st_atime_ns, st.st_mtime_ns + 1000))  # touched only
    rep = write_outputs(plans, _values(2, 3.0), out, {"m": "2"}, keys)
    assert "kept" not in rep["a.npy"]


def test_an_index_of_another_shape_is_ignored(tmp_path):
    out = tmp_path / "out"
    plans = _plans("a.npy")
    for text in ("[1, 2]", "{trunc", '{"a.npy": 3}', '{"a.npy": {"identity": 1}}'):
        write_outputs(plans, _values(1), out, {}, _keys(1))
        (out / INDEX).write_text(text)
        rep = write_outputs(plans, _values(1), out, {}, _keys(1))
        assert "kept" not in rep["a.npy"]
        assert json.loads((out / INDEX).read_text())["a.npy"]["sha256"] == rep["a.npy"]["sha256"]


def test_an_index_that_cannot_be_written_is_no_failure(tmp_path):
    out = tmp_path / "out"
    (out / INDEX).mkdir(parents=True)  # a folder where the index goes
    rep = write_outputs(_plans("a.npy"), _values(1), out, {}, _keys(1))
    assert (out / "a.npy").is_file() and "kept" not in rep["a.npy"] and _no_temp_files(out)


def test_all_or_nothing(tmp_path):
    out = tmp_path / "out"
    calls = []

    def failing(path, value, meta):
        calls.append(path)
        if len(calls) == 2:
            raise RuntimeError("disk on fire")
        _npy_writer(path, value, meta)

    with pytest.raises(RuntimeError):
        write_outputs(_plans("a.npy", "b.npy", "c.npy", writer=Writer("height", "npy", failing,
                                                                          "")),
                      _values(3), out, {}, _keys(3))
    assert len(calls) == 2 and sorted(p.name for p in out.iterdir()) == []

    def lazy(path, value, meta):
        pass

    with pytest.raises(RuntimeError, match="wrote no file"):
        write_outputs(_plans("a.npy", writer=Writer("height", "npy", lazy, "")), _values(1),
                      out, {}, _keys(1))
    assert list(out.iterdir()) == []


def test_writers_get_the_metadata_of_their_output(tmp_path):
    seen = {}

    def spy(path, value, meta):
        seen[pathlib.Path(path).suffix] = dict(meta)
        _npy_writer(path, value, meta)

    write_outputs(_plans("x/a.npy", writer=Writer("height", "npy", spy, "")), _values(1),
                  tmp_path / "out", {"relief:recipe": "r"}, _keys(1, "key"))
    assert seen[".npy"] == {"relief:recipe": "r", "relief:output": "x/a.npy",
                            "relief:ref": "node0.height", "relief:key": "key0"}


def test_places_that_cannot_hold_outputs(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(SettingError) as err:
        write_outputs(_plans("a.npy"), _values(1), tmp_path / "file", {}, _keys(1))
    assert "is a file" in err.value.message and err.value.field == "--out"
    with pytest.raises(SettingError) as err:
        write_outputs(_plans("a.npy"), _values(1), tmp_path / "file" / "sub", {}, _keys(1))
    assert "cannot create the output folder" in err.value.message
    out = tmp_path / "out"
    (out / "a.npy").mkdir(parents=True)
    with pytest.raises(OutputError) as err:
        write_outputs(_plans("a.npy"), _values(1), out, {}, _keys(1))
    assert "is a folder" in err.value.message and err.value.field == "outputs.a.npy"
    (tmp_path / "outside").mkdir()
    (out / "link").symlink_to(tmp_path / "outside")
    with pytest.raises(OutputError) as err:
        write_outputs(_plans("link/a.npy"), _values(1), out, {}, _keys(1))
    assert "would leave the output folder" in err.value.message
    assert list((tmp_path / "outside").iterdir()) == []


def test_unchanged_needs_identity_size_time_and_hash(tmp_path):
    f = tmp_path / "f"
    f.write_bytes(b"abc")
    st = f.stat()
    entry = {"identity": "i", "size": 3, "mtime_ns": st.st_mtime_ns,
             "sha256": hashlib.sha256(b"abc").hexdigest()}
    assert out_mod._unchanged(entry, "i", f) is True
    assert out_mod._unchanged(entry, "j", f) is False
    assert out_mod._unchanged(dict(entry, size=4), "i", f) is False
    assert out_mod._unchanged(dict(entry, mtime_ns=1), "i", f) is False
    assert out_mod._unchanged(dict(entry, sha256="0" * 64), "i", f) is False
    assert out_mod._unchanged(entry, "i", tmp_path / "absent") is False
    assert out_mod._unchanged("i", "i", f) is False


def test_nested_output_folders_are_made(tmp_path):
    out = tmp_path / "out"
    rep = write_outputs(_plans("x/y/z.npy"), _values(1), out, {}, _keys(1))
    assert (out / "x" / "y" / "z.npy").is_file() and rep["x/y/z.npy"]["path"] == str(
        out / "x" / "y" / "z.npy")


def test_a_file_where_an_output_folder_goes_is_named(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "x").write_text("in the way")
    with pytest.raises(OutputError) as err:
        write_outputs(_plans("ok.npy", "x/a.npy"), _values(2), out, {}, _keys(2))
    assert err.value.message.startswith(f"cannot write {out / 'x' / 'a.npy'}: ")
    assert err.value.field == "--out"
    assert sorted(p.name for p in out.iterdir()) == ["x"]  # nothing written, nothing left


def test_a_writer_failing_on_a_full_disk_says_so(tmp_path, monkeypatch):
    def broken(path, value, meta):
        raise RuntimeError("encoder gave up")

    monkeypatch.setattr(out_mod, "_disk_full", lambda folder: True)
    with pytest.raises(OutputError) as err:
        write_outputs(_plans("a.npy", writer=Writer("height", "npy", broken, "")), _values(1),
                      tmp_path / "out", {}, _keys(1))
    assert err.value.message == f"cannot write {tmp_path / 'out' / 'a.npy'}: no space left on " \
                                "the device"
    monkeypatch.setattr(out_mod, "_disk_full", lambda folder: False)
    with pytest.raises(RuntimeError, match="encoder gave up"):  # not the disk: not hidden
        write_outputs(_plans("a.npy", writer=Writer("height", "npy", broken, "")), _values(1),
                      tmp_path / "out", {}, _keys(1))
    assert _no_temp_files(tmp_path)


def test_extras_are_written_in_the_same_step(tmp_path):
    out = tmp_path / "out"
    seen = {}

    def report(path, outputs_report):
        seen["report"] = dict(outputs_report)
        pathlib.Path(path).write_text(json.dumps(sorted(outputs_report)))

    rep = write_outputs(_plans("a.npy"), _values(1), out, {}, _keys(1),
                        extras=[(tmp_path / "r" / "s" / "report.json", report)])
    assert json.loads((tmp_path / "r" / "s" / "report.json").read_text()) == ["a.npy"]
    assert seen["report"] == rep
    # no outputs: the extras alone, and an empty report
    assert write_outputs([], {}, out, {}, {}, extras=[(tmp_path / "only.json", report)]) == {}
    assert (tmp_path / "only.json").read_text() == "[]"
    assert write_outputs([], {}, tmp_path / "never", {}, {}) == {}
    assert not (tmp_path / "never").exists()


def test_a_failing_extra_leaves_no_output_and_no_extra(tmp_path):
    out = tmp_path / "out"

    def good(path, rep):
        pathlib.Path(path).write_text("ok")

    def lazy(path, rep):
        pass

    def failing(path, rep):
        raise OSError(30, "Read-only file system")

    for bad, err_cls, words in ((lazy, RuntimeError, "nothing was written for"),
                                (failing, OutputError, "Read-only file system")):
        with pytest.raises(err_cls) as err:
            write_outputs(_plans("a.npy"), _values(1), out, {}, _keys(1),
                          extras=[(tmp_path / "e1.txt", good), (tmp_path / "e2.txt", bad)])
        assert words in str(err.value)
        assert not (out / "a.npy").exists() and not (tmp_path / "e1.txt").exists()
        assert _no_temp_files(tmp_path)


def _dead_pid():
    """A process id no process has (the largest ids are handed out last)."""
    for pid in range(4_194_303, 4_000_000, -1):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except OSError:
            continue
    pytest.skip("no free process id found")


def test_stale_temporaries_of_dead_runs_are_removed_and_nothing_else(tmp_path):
    dead, me = _dead_pid(), os.getpid()
    final = tmp_path / "a.npy"
    names = {f".a.tmp-{dead}-0123abcd.npy": False,  # a killed run's: removed
             f".a.tmp-{me}-0123abcd.npy": True,  # this run's own
             f".a.tmp-1-0123abcd.npy": True,  # a run still alive (pid 1 always is)
             f".a.tmp-{dead}-0123abcd.png": True,  # another output's extension
             f".a.tmp-{dead}-0123ABCD.npy": True,  # not a name tmp_name gives
             f".a.tmp-{dead}-0123abc.npy": True,
             f".a.tmp-{dead}-0123abcd.npy.x": True,
             f".b.tmp-{dead}-0123abcd.npy": True,  # another output's
             f".a.tmp-x{dead}-0123abcd.npy": True,
             "a.npy": True}
    for name in names:
        (tmp_path / name).write_text("x")
    out_mod.remove_stale_temporaries(final)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(n for n, k in names.items() if k)
    out_mod.remove_stale_temporaries(tmp_path / "none" / "a.npy")  # no folder: nothing to do


def test_a_process_is_alive_unless_the_system_says_there_is_none(monkeypatch):
    assert out_mod._pid_alive(os.getpid()) is True
    assert out_mod._pid_alive(_dead_pid()) is False

    def denied(pid, sig):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(out_mod.os, "kill", denied)
    assert out_mod._pid_alive(12345) is True  # another user's process: alive


def test_a_disk_is_full_below_64_kib_free(monkeypatch):
    import shutil
    import types

    for free, full in ((65535, True), (65536, False), (0, True)):
        monkeypatch.setattr(shutil, "disk_usage", lambda f, free=free: types.SimpleNamespace(
            free=free, total=1 << 30, used=0))
        assert out_mod._disk_full(pathlib.Path("/")) is full

    def gone(folder):
        raise FileNotFoundError(folder)

    monkeypatch.setattr(shutil, "disk_usage", gone)
    assert out_mod._disk_full(pathlib.Path("/none")) is False


def test_a_writer_failing_for_a_reason_of_the_system_is_one_line(tmp_path, monkeypatch):
    import errno

    def denied(path, value, meta):
        raise PermissionError(errno.EACCES, "Permission denied", path)

    monkeypatch.setattr(out_mod, "_disk_full", lambda folder: False)
    with pytest.raises(OutputError) as err:
        write_outputs(_plans("a.npy", writer=Writer("height", "npy", denied, "")), _values(1),
                      tmp_path / "out", {}, _keys(1))
    assert err.value.message == f"cannot write {tmp_path / 'out' / 'a.npy'}: Permission denied"
    assert err.value.field == "--out" and _no_temp_files(tmp_path)
    full = out_mod._writing(tmp_path / "x", OSError(errno.ENOSPC, "No space"))
    assert full.message == f"cannot write {tmp_path / 'x'}: no space left on the device"
    plain = out_mod._writing(tmp_path / "x", ValueError("odd"))
    assert plain.message == f"cannot write {tmp_path / 'x'}: odd"


def test_an_unchanged_output_is_kept_with_its_recorded_digest(tmp_path):
    out = tmp_path / "out"
    plans = _plans("a.npy", "b.npy")
    first = write_outputs(plans, _values(2), out, {}, _keys(2))
    keys = _keys(2)
    keys["node1"] = "new"
    second = write_outputs(plans, _values(2, 2.0), out, {}, keys)
    assert second["a.npy"] == dict(first["a.npy"], kept=True)
    assert second["b.npy"]["sha256"] == sha256_file(out / "b.npy") != first["b.npy"]["sha256"]
    index = json.loads((out / INDEX).read_text())
    assert index["b.npy"]["sha256"] == second["b.npy"]["sha256"]
    assert index["a.npy"]["sha256"] == first["a.npy"]["sha256"]


def test_a_stale_temporary_of_the_index_is_swept(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    stale = out / f"..relief-outputs.tmp-{_dead_pid()}-0123abcd.json"
    stale.write_text("{}")
    write_outputs(_plans("a.npy"), _values(1), out, {}, _keys(1))
    assert not stale.exists() and (out / INDEX).is_file()


def test_a_rename_that_fails_midway_is_one_line_naming_its_file(tmp_path, monkeypatch):
    import errno

    out = tmp_path / "out"
    real = os.replace
    moved = []

    def replace(src, dst):
        if moved:
            raise OSError(errno.EIO, "Input/output error")
        moved.append(dst)
        return real(src, dst)

    monkeypatch.setattr(out_mod.os, "replace", replace)
    with pytest.raises(OutputError) as err:
        write_outputs(_plans("a.npy", "b.npy"), _values(2), out, {}, _keys(2))
    assert err.value.message == f"cannot write {out / 'b.npy'}: Input/output error"
    assert _no_temp_files(out)
