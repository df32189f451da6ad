"""graph.files: atomic replacement and file digests."""

import glob
import hashlib
import os

import pytest

from graph.files import atomic_path, sha256_file


def test_the_final_file_appears_only_whole(tmp_path):
    final = tmp_path / "sub" / "out.png"
    with atomic_path(final) as tmp:
        assert tmp.parent == final.parent and tmp.suffix == ".png" and tmp != final
        tmp.write_bytes(b"part")
        assert not final.exists()
    assert final.read_bytes() == b"part" and sorted(p.name for p in final.parent.iterdir()) == ["out.png"]


def test_a_failing_body_leaves_the_old_file_and_no_temporary(tmp_path):
    final = tmp_path / "out.txt"
    final.write_text("old")
    with pytest.raises(ValueError):
        with atomic_path(final) as tmp:
            tmp.write_text("new, half")
            raise ValueError("writer failed")
    assert final.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_a_body_that_writes_nothing_is_named(tmp_path):
    final = tmp_path / "out.npy"
    final.write_text("old")
    named = r"^nothing was written at \.out\.tmp-\S+\.npy for \S+/out\.npy$"
    with pytest.raises(RuntimeError, match=named):
        with atomic_path(final) as tmp:
            (tmp.parent / (tmp.name + ".npy")).write_text("a writer that appends its suffix")
    assert final.read_text() == "old"


def test_sha256_of_a_file_matches_hashlib(tmp_path):
    data = bytes(range(256)) * 9000  # more than one 1 MiB chunk
    p = tmp_path / "x.bin"
    p.write_bytes(data)
    assert sha256_file(p) == hashlib.sha256(data).hexdigest()


def _specials(tmp_path):
    """A FIFO, a link (to a file) and, as root, a character device (a copy of /dev/null's
    numbers): the things a target may be that are never replaced."""
    import stat

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    (tmp_path / "real.txt").write_text("mine")
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "real.txt")
    found = {"FIFO": fifo, "link": link}
    if os.geteuid() == 0:
        dev = tmp_path / "null"
        os.mknod(dev, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        found["device"] = dev
    return found


def _same_thing(path, before):
    st = os.lstat(path)
    return (st.st_mode, st.st_ino, st.st_rdev) == before


def test_kind_of_names_what_stands_there(tmp_path):
    from graph.files import kind_of

    assert kind_of(tmp_path / "absent") is None
    (tmp_path / "f").write_text("x")
    assert kind_of(tmp_path / "f") == "file" and kind_of(tmp_path) == "folder"
    for kind, path in _specials(tmp_path).items():
        assert kind_of(path) == kind


def test_only_a_regular_file_is_ever_replaced(tmp_path):
    from graph.files import atomic_path

    for kind, path in _specials(tmp_path).items():
        st = os.lstat(path)
        before = (st.st_mode, st.st_ino, st.st_rdev)
        with pytest.raises(FileExistsError, match=kind):
            with atomic_path(path) as tmp:
                tmp.write_text("replacement")
        assert _same_thing(path, before)
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
    assert (tmp_path / "real.txt").read_text() == "mine"


def test_a_special_file_appearing_while_writing_is_not_replaced(tmp_path):
    from graph.files import atomic_path

    final = tmp_path / "out.txt"
    with pytest.raises(FileExistsError):
        with atomic_path(final) as tmp:
            tmp.write_text("new")
            os.mkfifo(final)
    assert os.path.exists(final) and not final.is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def _tree(root):
    """Folders two deep with files, hidden names among them."""
    for folder in ["a", "a/b", "a/.hidden", "c", "c/d/e"]:
        (root / folder).mkdir(parents=True, exist_ok=True)
    for name in ["x.npy", "a/y.npy", "a/b/z.npy", "a/b/w.txt", "a/.hidden/h.npy", "c/d/e/v.npy",
                 ".dot.npy", "a/.y.npy"]:
        (root / name).write_bytes(b"1")


@pytest.mark.parametrize("pattern", ["*.npy", "**/*.npy", "a/**/*.npy", "*/*.npy", "**",
                                     "a/b/z.npy", "a/**", "**/b/*", "c/**/e/*.npy", ".*.npy",
                                     "a/.*.npy", "**/.hidden/*", "[ac]/*.npy", "nothing/*"])
def test_bounded_glob_finds_what_glob_finds(tmp_path, pattern):
    from graph.files import bounded_glob

    _tree(tmp_path)
    full = str(tmp_path / pattern)
    expected = sorted(p for p in glob.glob(full, recursive=True) if os.path.isfile(p))
    assert bounded_glob(full) == expected


@pytest.mark.parametrize("pattern", ["*.npy", "**/*.npy", "a/*.npy", "a/**", "**/", "a/"])
def test_bounded_glob_names_relative_matches_as_glob_does(tmp_path, monkeypatch, pattern):
    from graph.files import bounded_glob

    _tree(tmp_path)
    monkeypatch.chdir(tmp_path)
    expected = sorted(p for p in glob.glob(pattern, recursive=True) if os.path.isfile(p))
    assert bounded_glob(pattern) == expected


def test_bounded_glob_ends_on_links_to_folders_above(tmp_path):
    """Two links to the folder itself: glob's ** walks them without end (a path grows by
    one link a level); the bounded walk does not enter them and ends at once."""
    from graph.files import bounded_glob

    _tree(tmp_path)
    (tmp_path / "a" / "up1").symlink_to(tmp_path)
    (tmp_path / "a" / "up2").symlink_to(tmp_path / "a")
    found = bounded_glob(str(tmp_path / "**" / "*.npy"))
    assert found == sorted(str(tmp_path / n) for n in ["x.npy", "a/y.npy", "a/b/z.npy",
                                                      "c/d/e/v.npy"])


def test_bounded_glob_refuses_past_its_bounds(tmp_path):
    from graph.files import GlobTooLarge, bounded_glob

    for i in range(30):
        (tmp_path / f"f{i}.npy").write_bytes(b"1")
    assert len(bounded_glob(str(tmp_path / "*.npy"), matches=30)) == 30
    with pytest.raises(GlobTooLarge, match="more than 29 files"):
        bounded_glob(str(tmp_path / "*.npy"), matches=29)
    with pytest.raises(GlobTooLarge, match="more than 10 folder entries"):
        bounded_glob(str(tmp_path / "**" / "*.txt"), entries=10)
    with pytest.raises(GlobTooLarge, match="more than 0 s"):
        for i in range(1100):
            (tmp_path / f"g{i}").write_bytes(b"")
        bounded_glob(str(tmp_path / "*.txt"), seconds=0)


def test_path_text_limits_are_the_documented_ones(tmp_path):
    # docs/cli.md: names of at most 200 bytes; a whole path of at most 4000
    from graph.errors import SettingError
    from graph.files import check_path_text

    check_path_text(tmp_path / ("a" * 200), "--out")
    check_path_text(tmp_path / ("é" * 100), "--out")  # 200 bytes in UTF-8
    for bad in (tmp_path / ("a" * 201), tmp_path / ("é" * 100 + "a")):
        with pytest.raises(SettingError) as e:
            check_path_text(bad, "--out")
        assert e.value.field == "--out" and "200 bytes" in str(e.value)
    deep = "/" + "/".join(["d" * 99] * 41)  # 4100 bytes, every name short
    with pytest.raises(SettingError) as e:
        check_path_text(deep, "--report")
    assert "4000 bytes" in str(e.value) and e.value.field == "--report"


def test_a_system_error_is_said_in_its_own_words_or_as_its_text(tmp_path):
    import errno

    from graph.outputs import _writing

    full = _writing(tmp_path / "x.stl", OSError(errno.EACCES, "Permission denied"))
    assert str(full).endswith("Permission denied") and "Errno" not in str(full)
    plain = _writing(tmp_path / "x.stl", OSError("the writer gave up"))
    assert str(plain).endswith("the writer gave up")
    disk = _writing(tmp_path / "x.stl", OSError(errno.ENOSPC, "No space left on device"))
    assert str(disk).endswith("no space left on the device")


def test_a_path_that_is_no_utf8_or_holds_a_nul_byte_is_refused(tmp_path):
    from graph.errors import SettingError
    from graph.files import check_path_text

    bad = os.fsdecode(bytes(tmp_path) + b"/caf\xe9.png")  # Latin-1 bytes: no UTF-8
    with pytest.raises(SettingError) as e:
        check_path_text(bad, "--out")
    assert e.value.message == (f"the path {bad[:80]!a} is not valid UTF-8 (some file formats "
                               "cannot be written to it)")
    assert e.value.field == "--out"
    with pytest.raises(SettingError) as e:
        check_path_text(str(tmp_path / "a\0b"), "--report")
    assert e.value.message == "the path contains a NUL byte" and e.value.field == "--report"


def test_a_path_of_exactly_4000_bytes_is_taken():
    from graph.errors import SettingError
    from graph.files import check_path_text

    names = ["d" * 99] * 39  # 39 x 100 bytes with their slashes
    path = "/" + "/".join(names)
    path += "/" + "e" * (4000 - len(path) - 1)
    assert len(path) == 4000
    check_path_text(path, "--out")
    with pytest.raises(SettingError, match="longer than 4000 bytes"):
        check_path_text(path + "e", "--out")


def test_a_temporary_name_is_hidden_beside_the_file_and_keeps_its_extension(tmp_path):
    from graph.files import tmp_name

    a, b = tmp_name(tmp_path / "out.tar.png"), tmp_name(tmp_path / "out.tar.png")
    assert a != b and a.parent == tmp_path
    assert a.name.startswith(f".out.tar.tmp-{os.getpid()}-") and a.suffix == ".png"
    assert len(a.name) == len(f".out.tar.tmp-{os.getpid()}-") + 8 + len(".png")


def test_kind_of_a_socket_and_of_a_path_that_cannot_be_looked_at(tmp_path):
    import socket

    from graph.files import kind_of, special_kind

    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(str(tmp_path / "s"))
        assert kind_of(tmp_path / "s") == "socket" == special_kind(tmp_path / "s")
    finally:
        sock.close()
    assert kind_of("a\0b") == "path that cannot be read"
    (tmp_path / "f").write_text("x")
    assert special_kind(tmp_path / "f") is None and special_kind(tmp_path / "none") is None
    assert special_kind(tmp_path) == "folder"


def test_bounded_glob_of_no_pattern_a_folder_or_an_absent_file_is_empty(tmp_path):
    from graph.files import bounded_glob

    _tree(tmp_path)
    assert bounded_glob("") == []
    assert bounded_glob(str(tmp_path) + os.sep) == []
    assert bounded_glob(str(tmp_path / "a" / "absent.npy")) == []
    assert bounded_glob(str(tmp_path / "a")) == []  # a folder, not a file
    assert bounded_glob(str(tmp_path / "a" / "y.npy")) == [str(tmp_path / "a" / "y.npy")]
    assert bounded_glob(str(tmp_path / "**" / "**" / "z.npy")) == [
        str(tmp_path / "a" / "b" / "z.npy")]  # found once, however many ways


def test_bounded_glob_checks_the_clock_every_1024_entries(tmp_path, monkeypatch):
    from graph import files
    from graph.files import GlobTooLarge, bounded_glob

    for i in range(1023):
        (tmp_path / f"g{i}").write_bytes(b"")
    assert bounded_glob(str(tmp_path / "*.txt"), seconds=0) == []  # never looked at the clock
    (tmp_path / "g1023").write_bytes(b"")
    with pytest.raises(GlobTooLarge) as e:
        bounded_glob(str(tmp_path / "*.txt"), seconds=0)
    assert str(e.value) == "it takes more than 0 s"
    import types

    for ticks, late in (([0.0, 2.0], False), ([0.0, 2.5], True)):  # started, then at 1024
        clock = iter(ticks)
        monkeypatch.setattr(files, "time", types.SimpleNamespace(monotonic=lambda: next(clock)))
        if late:
            with pytest.raises(GlobTooLarge, match=r"^it takes more than 2 s$"):
                bounded_glob(str(tmp_path / "*.txt"), seconds=2)
        else:  # exactly the time allowed: goes on
            assert bounded_glob(str(tmp_path / "*.txt"), seconds=2) == []
    assert files.GLOB_SECONDS == 10.0 and files.GLOB_MATCHES == 10_000
    assert files.GLOB_ENTRIES == 200_000


def test_bounded_glob_takes_exactly_its_bounds(tmp_path):
    from graph.files import GlobTooLarge, bounded_glob

    for i in range(5):
        (tmp_path / f"f{i}.npy").write_bytes(b"1")
    assert len(bounded_glob(str(tmp_path / "*.npy"), entries=5)) == 5
    with pytest.raises(GlobTooLarge, match=r"^it looks at more than 4 folder entries$"):
        bounded_glob(str(tmp_path / "*.npy"), entries=4)
    with pytest.raises(GlobTooLarge, match=r"^it matches more than 4 files$"):
        bounded_glob(str(tmp_path / "*.npy"), matches=4)


def test_the_folders_of_a_file_are_made_however_deep(tmp_path):
    final = tmp_path / "a" / "b" / "c" / "f.txt"
    with atomic_path(final) as tmp:
        tmp.write_text("deep")
    assert final.read_text() == "deep"
