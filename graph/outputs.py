"""Writing a run's outputs: every file to a temporary name in its own folder, then renamed.

All outputs of a run are first written to temporary files; only when every one of them is
complete are they renamed into place, so a failing run leaves no output file behind (and
never a half-written one).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pathlib
import uuid

from .errors import OutputError
from .plan import OutputPlan


def _tmp_name(final: pathlib.Path) -> pathlib.Path:
    # keep the extension last: some writers pick the format from it
    return final.with_name(f".{final.stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{final.suffix}")


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def atomic_path(final):
    """Yield a temporary path beside ``final``; on success it is renamed to ``final``."""
    final = pathlib.Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(final)
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_outputs(outputs: list[OutputPlan], values: dict, out_dir, meta: dict,
                  keys: dict) -> dict:
    """Write every output, all or nothing. ``meta`` is the text metadata embedded where the
    format allows (plus the output's name, reference and node key). Returns
    ``{name: {"ref", "path", "sha256"}}``."""
    out_dir = pathlib.Path(out_dir)
    root = out_dir.resolve()
    staged: list[tuple[OutputPlan, pathlib.Path, pathlib.Path]] = []
    try:
        for o in outputs:
            final = out_dir / o.name
            if root not in (final.parent.resolve(), *final.parent.resolve().parents):
                raise OutputError(f"output '{o.name}' would leave the output folder",
                                  field=f"outputs.{o.name}")
            if final.is_dir():
                raise OutputError(f"output path {final} is a folder", field=f"outputs.{o.name}")
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = _tmp_name(final)
            staged.append((o, tmp, final))
            o.writer.func(str(tmp), values[(o.source.node, o.source.port)],
                          dict(meta, **{"relief:output": o.name, "relief:ref": o.ref,
                                        "relief:key": keys[o.source.node]}))
            if not tmp.is_file():
                raise RuntimeError(f"the {o.type} writer for .{final.suffix} wrote no file")
        report = {}
        for o, tmp, final in staged:
            digest = sha256_file(tmp)
            os.replace(tmp, final)
            report[o.name] = {"ref": o.ref, "path": str(final), "sha256": digest}
        return report
    finally:
        for _, tmp, _ in staged:
            if tmp.exists():
                tmp.unlink()
