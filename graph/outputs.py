"""Writing a run's outputs: every file to a temporary name in its own folder, then renamed.

All outputs of a run are first written to temporary files; only when every one of them is
complete are they renamed into place, so a failing run leaves no output file behind (and
never a half-written one). Each output is written by the writer registered for its port's
type and its file's extension (:func:`graph.registry.writer`, looked up when the run is
planned); the engine itself knows no file format.

An output whose content cannot have changed is not written again: ``.relief-outputs.json`` in
the output folder records, per output, what made it (the writer and its code, the node's key,
the port and the metadata) and the file's size, modification time and sha256. When all of that
still matches, the file is kept as it is; a file changed or removed by anyone is rewritten.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib

from .cache.keys import canonical_json, code_fingerprint
from .errors import OutputError, SettingError, clip
from .files import OUTPUT_INDEX, atomic_path, check_replaceable, sha256_file, tmp_name
from .plan import OutputPlan

INDEX = OUTPUT_INDEX


def _write_index(out_dir: pathlib.Path, index: dict):
    try:
        with atomic_path(out_dir / INDEX) as tmp:
            tmp.write_text(json.dumps(index, sort_keys=True, indent=1))
    except OSError:
        pass  # only an optimisation: the next run rewrites what it cannot vouch for


def _read_index(out_dir: pathlib.Path) -> dict:
    try:
        data = json.loads((out_dir / INDEX).read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _unchanged(entry, identity: str, final: pathlib.Path) -> bool:
    """True if ``final`` is still exactly what the index says was written: same identity,
    size, modification time and sha256 (the bytes are read again: a file edited in place
    with its size and time restored is rewritten, not trusted)."""
    if not isinstance(entry, dict) or entry.get("identity") != identity:
        return False
    try:
        st = final.stat()
        if st.st_size != entry.get("size") or st.st_mtime_ns != entry.get("mtime_ns"):
            return False
        return sha256_file(final) == entry.get("sha256")
    except OSError:
        return False


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def remove_stale_temporaries(final: pathlib.Path):
    """Remove ``.NAME.tmp-PID-*`` files beside ``final`` (the pattern of
    :func:`graph.files.tmp_name`) left by a run that was killed while staging: their process
    no longer exists."""
    import glob
    import re

    pattern = re.compile(re.escape(f".{final.stem}.tmp-") + r"(\d+)-[0-9a-f]{8}"
                         + re.escape(final.suffix) + "$")
    try:
        found = list(final.parent.glob(glob.escape(f".{final.stem}.tmp-") + "*"))
    except OSError:
        return
    for path in found:
        m = pattern.match(path.name)
        if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            try:
                path.unlink()
            except OSError:
                pass


def _writing(final: pathlib.Path, exc: BaseException) -> OutputError:
    """The one-line error of a writer that failed on ``final`` for a reason of the system
    (a full disk, a quota, permissions)."""
    import errno

    why = getattr(exc, "strerror", None) or str(exc)
    if getattr(exc, "errno", None) == errno.ENOSPC or _disk_full(final.parent):
        why = "no space left on the device"
    return OutputError(f"cannot write {clip(final)}: {why}", field="--out")


def write_outputs(outputs: list[OutputPlan], values: dict, out_dir, meta: dict,
                  keys: dict, extras=(), fingerprint=code_fingerprint) -> dict:
    """Write every output, all or nothing. ``meta`` is the text metadata embedded where the
    format allows (plus the output's name, reference and node key). Returns
    ``{name: {"ref", "path", "sha256"}}``.

    ``extras`` are more files written in the same all-or-nothing step, as ``(path, write)``
    pairs: ``write(tmp, outputs_report)`` writes the file to ``tmp`` once every output is
    staged (the run report and the contact sheet). Nothing is renamed into place until every
    file is complete. ``fingerprint(func)`` gives a writer's code fingerprint (a store's
    memo, so that nothing is parsed when all outputs are unchanged)."""
    out_dir = pathlib.Path(out_dir)
    if not outputs:
        return _commit_extras([], extras, {})
    if out_dir.exists() and not out_dir.is_dir():
        raise SettingError(f"the output folder {clip(out_dir)} is a file", field="--out")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SettingError(f"cannot create the output folder {clip(out_dir)} "
                           f"({exc.strerror})",
                           field="--out") from None
    root = out_dir.resolve()
    staged: list[tuple[OutputPlan, pathlib.Path, pathlib.Path]] = []
    index = _read_index(out_dir)
    kept: dict[str, dict] = {}
    identities: dict[str, str] = {}
    try:
        for o in outputs:
            final = out_dir / o.name
            if root not in (final.parent.resolve(), *final.parent.resolve().parents):
                raise OutputError(f"output '{clip(o.name, 80)}' would leave the output folder",
                                  field=f"outputs.{clip(o.name, 80)}")
            if final.is_dir():
                raise OutputError(f"output path {clip(final)} is a folder",
                                  field=f"outputs.{clip(o.name, 80)}")
            ometa = dict(meta, **{"relief:output": o.name, "relief:ref": o.ref,
                                  "relief:key": keys[o.source.node]})
            identity = hashlib.sha256(canonical_json({
                "writer": [o.type, o.writer.ext, o.writer.func.__qualname__,
                           fingerprint(o.writer.func)],
                "port": o.source.port, "meta": ometa}).encode()).hexdigest()
            identities[o.name] = identity
            if _unchanged(index.get(o.name), identity, final):
                kept[o.name] = index[o.name]
                continue
            try:
                final.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise _writing(final, exc) from None
            remove_stale_temporaries(final)
            tmp = tmp_name(final)
            staged.append((o, tmp, final))
            try:
                o.writer.func(str(tmp), values[(o.source.node, o.source.port)], ometa)
            except OSError as exc:
                raise _writing(final, exc) from None
            except Exception:
                if _disk_full(final.parent):
                    raise _writing(final, OSError(28, "no space left on the device")) from None
                raise
            if not tmp.is_file():
                raise RuntimeError(f"the {o.type} writer for .{final.suffix} wrote no file")
        report = {}
        digests = {o.name: sha256_file(tmp) for o, tmp, _ in staged}
        for o in outputs:
            final = out_dir / o.name
            digest = digests.get(o.name) or kept[o.name]["sha256"]
            report[o.name] = {"ref": o.ref, "path": str(final), "sha256": digest}
            if o.name not in digests:
                report[o.name]["kept"] = True  # unchanged since the last run: not rewritten
        fresh = {}
        renames = [(tmp, final) for _, tmp, final in staged]
        _commit_extras(renames, extras, report)
        for o, tmp, final in staged:
            st = final.stat()
            fresh[o.name] = {"identity": identities[o.name], "sha256": digests[o.name],
                             "size": st.st_size, "mtime_ns": st.st_mtime_ns}
        remove_stale_temporaries(out_dir / INDEX)
        if fresh:  # a kept output's record is the index's own: nothing new to say of it
            index.update(fresh)
            _write_index(out_dir, index)
        return report
    finally:
        for _, tmp, _ in staged:
            if tmp.exists():
                tmp.unlink()


def _disk_full(folder: pathlib.Path) -> bool:
    import shutil

    try:
        return shutil.disk_usage(folder).free < (1 << 16)
    except OSError:
        return False


def _commit_extras(renames: list, extras, report: dict) -> dict:
    """Stage every extra file, then rename the staged outputs (``renames``) and the extras
    into place; on any failure, remove every temporary file and rename nothing."""
    staged = []
    try:
        for path, write in extras:
            final = pathlib.Path(path)
            try:
                final.parent.mkdir(parents=True, exist_ok=True)
                remove_stale_temporaries(final)
                tmp = tmp_name(final)
                staged.append((tmp, final))
                write(str(tmp), report)
            except OSError as exc:
                raise _writing(final, exc) from None
            if not tmp.is_file():
                raise RuntimeError(f"nothing was written for {clip(final)}")
        moves = list(renames) + staged
        for _, final in moves:  # before the first rename: all or nothing
            try:
                check_replaceable(final)
            except OSError as exc:
                raise _writing(final, exc) from None
        for tmp, final in moves:
            try:
                check_replaceable(final)  # and again just before it: nothing slipped in
                os.replace(tmp, final)
            except OSError as exc:
                raise _writing(final, exc) from None
        return report
    finally:
        for tmp, _ in staged:
            if tmp.exists():
                tmp.unlink()
