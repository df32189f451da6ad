"""Files the engine writes and reads: atomic replacement, and the digest of a file's bytes.

Only a regular file (not a link) is ever replaced: a device, a FIFO, a socket or a link at a
target stays as it is, however the run was started, since renaming over ``/dev/null`` as root
would replace the device itself.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import pathlib
import stat
import uuid


def tmp_name(final: pathlib.Path) -> pathlib.Path:
    """A fresh hidden name beside ``final``, keeping its extension last (some writers pick the
    format from it)."""
    return final.with_name(f".{final.stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{final.suffix}")


def kind_of(path) -> str | None:
    """What stands at ``path`` without following a link: ``None`` (nothing), ``"file"`` (a
    regular file), ``"folder"``, ``"link"``, ``"device"``, ``"FIFO"``, ``"socket"``."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return "unreadable path"
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "folder"
    if stat.S_ISLNK(mode):
        return "link"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "device"
    return "FIFO" if stat.S_ISFIFO(mode) else "socket"


def check_replaceable(final) -> None:
    """Raise :class:`FileExistsError` unless ``final`` is absent or a regular file."""
    kind = kind_of(final)
    if kind not in (None, "file"):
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
