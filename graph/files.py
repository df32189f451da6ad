"""Files the engine writes and reads: atomic replacement, and the digest of a file's bytes.

Only a regular file (not a link) is ever replaced: a device, a FIFO, a socket or a link at a
target stays as it is, however the run was started, since renaming over ``/dev/null`` as root
would replace the device itself.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import glob
import hashlib
import os
import pathlib
import stat
import time
import uuid

OUTPUT_INDEX = ".relief-outputs.json"  # an output folder's record of what a run wrote there
NAME_BYTES = 200  # longest file or folder name in a path written (temporary names add ~25)
PATH_BYTES = 4000  # longest whole path written
GLOB_MATCHES = 10_000  # files one pattern may match
GLOB_ENTRIES = 200_000  # folder entries one pattern may look at
GLOB_SECONDS = 10.0  # and the time it may take


def tmp_name(final: pathlib.Path) -> pathlib.Path:
    """A fresh hidden name beside ``final``, keeping its extension last (some writers pick the
    format from it)."""
    return final.with_name(f".{final.stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{final.suffix}")


def check_path_text(path, field: str) -> None:
    """Refuse (:class:`graph.errors.SettingError` naming ``field``) a path the engine cannot
    write to everywhere: not valid UTF-8 (some formats store it), a NUL byte, longer than
    :data:`PATH_BYTES`, or a name in it longer than :data:`NAME_BYTES`."""
    from .errors import SettingError

    text = os.fspath(path)
    try:
        raw = os.fsencode(text)
        raw.decode("utf-8")
    except (UnicodeError, ValueError):
        raise SettingError(f"the path {text[:80]!a} is not valid UTF-8 (some file formats "
                           "cannot be written to it)", field=field) from None
    if b"\0" in raw:
        raise SettingError("the path contains a NUL byte", field=field)
    if len(os.fsencode(os.path.abspath(text))) > PATH_BYTES:
        raise SettingError(f"the path is longer than {PATH_BYTES} bytes", field=field)
    for part in pathlib.Path(text).parts:
        if len(os.fsencode(part)) > NAME_BYTES:
            raise SettingError(f"a name in the path is longer than {NAME_BYTES} bytes",
                               field=field)


def kind_of(path) -> str | None:
    """What stands at ``path`` without following a link: ``None`` (nothing), ``"file"`` (a
    regular file), ``"folder"``, ``"link"``, ``"device"``, ``"FIFO"``, ``"socket"``."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return "path that cannot be read"
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "folder"
    if stat.S_ISLNK(mode):
        return "link"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "device"
    return "FIFO" if stat.S_ISFIFO(mode) else "socket"


def special_kind(path) -> str | None:
    """What stands at ``path`` if it is neither absent nor a regular file (see
    :func:`kind_of`), else ``None``: the things that are never replaced."""
    kind = kind_of(path)
    return None if kind in (None, "file") else kind


def check_replaceable(final) -> None:
    """Raise :class:`FileExistsError` unless ``final`` is absent or a regular file."""
    kind = special_kind(final)
    if kind:
        raise FileExistsError(errno.EEXIST, f"a {kind} is there, and it is never replaced",
                              str(final))


@contextlib.contextmanager
def atomic_path(final):
    """Yield a temporary path beside ``final``; on success it is renamed to ``final``.

    A body that writes nothing at the temporary path (a writer that appended its own extension,
    say) is a bug of the caller's: ``RuntimeError`` naming both paths, and ``final`` untouched.
    ``final`` must be absent or a regular file (:func:`check_replaceable`), before and after.
    """
    final = pathlib.Path(final)
    check_replaceable(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(final)
    try:
        yield tmp
        if not tmp.exists():
            raise RuntimeError(f"nothing was written at {tmp.name} for {final}")
        check_replaceable(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def sha256_file(path) -> str:
    """sha256 (hex) of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class GlobTooLarge(ValueError):
    """A pattern that matched or looked at more than its bounds allow."""


def bounded_glob(pattern: str, *, matches: int | None = None, entries: int | None = None,
                 seconds: float | None = None) -> list[str]:
    """The regular files that ``pattern`` matches, sorted, as :func:`glob.glob` with
    ``recursive=True`` finds them (``**`` is any number of folders; names starting with a dot
    match only a part that starts with one), but bounded: a ``**`` never enters a link to a
    folder (two links to ``.`` would make the walk endless), and past ``matches`` files,
    ``entries`` folder entries looked at or ``seconds`` (default :data:`GLOB_MATCHES`,
    :data:`GLOB_ENTRIES`, :data:`GLOB_SECONDS`), :class:`GlobTooLarge` says which."""
    matches = GLOB_MATCHES if matches is None else matches
    entries = GLOB_ENTRIES if entries is None else entries
    seconds = GLOB_SECONDS if seconds is None else seconds
    parts = pathlib.PurePath(pattern).parts
    if not parts or pattern.endswith(os.sep):  # a pattern of folders matches no file
        return []
    start = time.monotonic()
    found: set[str] = set()
    looked = 0

    def listing(folder: str):
        nonlocal looked
        try:
            with os.scandir(folder or os.curdir) as it:
                for entry in it:
                    looked += 1
                    if looked > entries:
                        raise GlobTooLarge(f"it looks at more than {entries} folder entries")
                    if looked % 1024 == 0 and time.monotonic() - start > seconds:
                        raise GlobTooLarge(f"it takes more than {seconds:g} s")
                    yield entry
        except OSError:  # gone, not a folder, unreadable, a name too long: nothing there
            return

    def add(path: str):
        if os.path.isfile(path) and path not in found:
            found.add(path)
            if len(found) > matches:
                raise GlobTooLarge(f"it matches more than {matches} files")

    def inside(folder: str, entry) -> str:  # as glob names it: no "./" for the working folder
        return os.path.join(folder, entry.name) if folder else entry.name

    def walk(folder: str, rest: tuple):
        head, rest = rest[0], rest[1:]
        if head == "**":
            if rest:
                walk(folder, rest)
            for entry in listing(folder):
                if entry.name.startswith("."):
                    continue
                if not rest:
                    add(inside(folder, entry))
                if entry.is_dir(follow_symlinks=False):
                    walk(inside(folder, entry), (head,) + rest)
        elif glob.has_magic(head):
            hidden = head.startswith(".")
            for entry in listing(folder):
                if (entry.name.startswith(".") and not hidden) or \
                        not fnmatch.fnmatchcase(entry.name, head):
                    continue
                if not rest:
                    add(inside(folder, entry))
                elif entry.is_dir():
                    walk(inside(folder, entry), rest)
        else:
            path = os.path.join(folder, head)
            if not rest:
                add(path)
            elif os.path.isdir(path):
                walk(path, rest)

    literal = 0
    while literal < len(parts) - 1 and not glob.has_magic(parts[literal]):
        literal += 1
    root = os.path.join(*parts[:literal]) if literal else ""
    walk(root, parts[literal:])
    return sorted(found)
