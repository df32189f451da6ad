"""Every place a run will write, checked before any work: the output folder and files, the
report and the contact sheet.

A run that would fail to write, or would overwrite one of its own inputs (the recipe, a
preset, a file a node reads), is refused with exit code 2 before a node computes, so that a
failing run writes nothing and a run never destroys what it reads. A target where something
other than a regular file stands (a device such as ``/dev/null``, a FIFO, a socket, a link) is
refused too: it is never replaced (:func:`graph.files.check_replaceable`).
"""

from __future__ import annotations

import os
import pathlib
import tempfile

from .errors import OutputError, SettingError, clip
from .files import OUTPUT_INDEX, check_path_text, special_kind



def input_files(plan) -> list[pathlib.Path]:
    """The files a run reads that are known before it starts: the recipe, its presets and
    every ``path`` param of a node that runs."""
    files = [pathlib.Path(plan.recipe.path)]
    files += [pathlib.Path(p.path) for p in plan.resolved.presets]
    for step in plan.steps:
        for decl in step.spec.params:
            value = step.params.get(decl.name)
            if decl.kind == "path" and value is not None:
                files.append(pathlib.Path(value))
    return files


def _same(a: pathlib.Path, b: pathlib.Path) -> bool:
    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except (OSError, ValueError):
        return False



def writable_folder(folder: pathlib.Path, field: str, what: str):
    """Refuse ``folder`` unless it is, or can be created as, a folder we may write in: its
    nearest existing ancestor must be a folder where a file can be made (a probe file that is
    removed at once; permissions are not trusted alone, since root ignores them but not a
    read-only file system)."""
    folder = pathlib.Path(folder)
    probe = folder
    while not probe.exists() and probe != probe.parent:
        if probe.is_symlink():  # a dangling link
            raise SettingError(f"cannot write {what} {clip(folder)}: {clip(probe)} is a broken "
                               "link",
                               field=field)
        probe = probe.parent
    if not probe.is_dir():
        raise SettingError(f"cannot write {what} {clip(folder)}: {clip(probe)} is a file",
                           field=field)
    try:
        with tempfile.TemporaryFile(dir=probe, prefix=".relief-probe-"):
            pass
    except OSError as exc:
        raise SettingError(f"cannot write {what} in {clip(probe)} ({exc.strerror or exc})",
                           field=field) from None


def check_file_target(path, field: str, what: str, inputs=()):
    """A single file the run will write (``--report``, ``--sheet``)."""
    p = pathlib.Path(path)
    check_path_text(p, field)
    if p.is_dir():
        raise SettingError(f"{clip(path)} is a folder", field=field)
    kind = special_kind(p)
    if kind:
        raise SettingError(f"{what} {clip(path)} is a {kind}; it is never replaced", field=field)
    for inp in inputs:
        if _same(p, inp):
            raise SettingError(f"{what} {clip(path)} is an input of this run ({clip(inp)}); it "
                               "would be overwritten", field=field)
    writable_folder(p.parent, field, what)


def check_targets(plan, out_dir, *, report=None, sheet=None, inputs=None):
    """Everything the run will write, checked before any work; raises :class:`SettingError`
    or :class:`OutputError`."""
    inputs = list(input_files(plan) if inputs is None else inputs)
    out_dir = pathlib.Path(out_dir)
    written: dict[str, str] = {}
    if plan.outputs:
        check_path_text(out_dir, "--out")
        if out_dir.exists() and not out_dir.is_dir():
            raise SettingError(f"the output folder {clip(out_dir)} is a file", field="--out")
        writable_folder(out_dir, "--out", "the output folder")
        for o in plan.outputs:
            final = out_dir / o.name
            field = f"outputs.{clip(o.name, 80)}"
            # a file among its folders first: what stands at the output itself cannot be
            # looked at then
            for parent in final.parents:
                if parent == out_dir:
                    break
                if parent.exists() and not parent.is_dir():
                    raise OutputError(f"cannot write {clip(final)}: {clip(parent)} is a file",
                                      field=field, file=plan.recipe.file)
            if final.is_dir():
                raise OutputError(f"output path {clip(final)} is a folder", field=field,
                                  file=plan.recipe.file)
            kind = special_kind(final)
            if kind:
                raise OutputError(f"output path {clip(final)} is a {kind}; it is never "
                                  "replaced", field=field, file=plan.recipe.file)
            for inp in inputs:
                if _same(final, inp):
                    raise OutputError(f"output {clip(final)} is an input of this run "
                                      f"({clip(inp)}); it would be overwritten", field=field,
                                      file=plan.recipe.file)
            written[os.path.realpath(final)] = field
        written[os.path.realpath(out_dir / OUTPUT_INDEX)] = "the output folder's index"
    for path, field, what in ((report, "--report", "the report"),
                              (sheet, "--sheet", "the contact sheet")):
        if not path:
            continue
        check_file_target(path, field, what, inputs)
        other = written.get(os.path.realpath(path))
        if other:
            raise SettingError(f"{what} {clip(path)} is also written as {other}", field=field)
        written[os.path.realpath(path)] = field


def refuse_overwriting_read_files(plan, out_dir, others, read_files):
    """After the nodes ran and before anything is written: refuse an output (or ``others``,
    the report and the sheet) that is one of the side files the loaders read."""
    paths = [pathlib.Path(f["path"]) for files in read_files.values() for f in files]
    if not paths:
        return
    targets = [(pathlib.Path(out_dir) / o.name, f"outputs.{o.name}") for o in plan.outputs]
    targets += [(pathlib.Path(p), "the report or sheet") for p in others if p]
    for target, field in targets:
        for inp in paths:
            if _same(target, inp):
                raise OutputError(f"{target} is a file this run read ({inp}); it would be "
                                  "overwritten", field=field, file=plan.recipe.file)
