"""graph.targets: every place a run writes is checked before any work; a target that is not a
regular file (a device, a FIFO, a link) is refused with one line and exit code 2, and stays."""

from __future__ import annotations

import os
import pathlib
import stat

import pytest

from tests.helpers import files_in, run_cli, write_recipe

RECIPE = """
version: 1
nodes:
  src: {type: sample, params: {name: torus, size: 24}}
  look: {type: shade, in: {height: src.height}}
outputs:
  preview.png: look
"""


def _special(tmp_path, kind):
    path = tmp_path / f"target-{kind}"
    if kind == "FIFO":
        os.mkfifo(path)
    elif kind == "link":
        (tmp_path / "mine.txt").write_text("mine")
        path.symlink_to(tmp_path / "mine.txt")
    else:
        if os.geteuid() != 0:
            pytest.skip("making a device node needs root")
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # /dev/null's numbers
    st = os.lstat(path)
    return path, (st.st_mode, st.st_ino, st.st_rdev)


def _refused(code, err, path, before, field):
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
    assert field in err and "never replaced" in err
    st = os.lstat(path)
    assert (st.st_mode, st.st_ino, st.st_rdev) == before


@pytest.mark.parametrize("kind", ["FIFO", "link", "device"])
@pytest.mark.parametrize("flag", ["--report", "--sheet"])
def test_report_and_sheet_targets_are_never_replaced(tmp_path, capsys, kind, flag):
    recipe = write_recipe(tmp_path, RECIPE)
    path, before = _special(tmp_path, kind)
    out = tmp_path / "out"
    code, _, err = run_cli(["run", recipe, "--out", out, flag, path], capsys)
    _refused(code, err, path, before, flag)
    assert files_in(out) == []  # refused before any work


@pytest.mark.parametrize("kind", ["FIFO", "link", "device"])
def test_an_output_path_that_is_special_is_refused(tmp_path, capsys, kind):
    recipe = write_recipe(tmp_path, RECIPE)
    out = tmp_path / "out"
    out.mkdir()
    path, before = _special(out, kind)
    os.rename(path, out / "preview.png")
    code, _, err = run_cli(["run", recipe, "--out", out], capsys)
    _refused(code, err, out / "preview.png", before, "outputs.preview.png")


def test_validate_report_target_is_checked_too(tmp_path, capsys):
    recipe = write_recipe(tmp_path, RECIPE)
    path, before = _special(tmp_path, "FIFO")
    code, _, err = run_cli(["validate", recipe, "--report", path], capsys)
    _refused(code, err, path, before, "--report")


def test_a_regular_earlier_output_is_still_replaced(tmp_path, capsys):
    recipe = write_recipe(tmp_path, RECIPE)
    out = tmp_path / "out"
    out.mkdir()
    (out / "preview.png").write_bytes(b"old")
    code, _, err = run_cli(["run", recipe, "--out", out, "--report", tmp_path / "r.json"],
                           capsys)
    assert code == 0, err
    assert (out / "preview.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "r.json").is_file()


def test_an_output_named_as_the_folders_record_is_refused(tmp_path, capsys):
    recipe = write_recipe(tmp_path, RECIPE.replace("preview.png: look",
                                                   ".relief-outputs.json: look"))
    code, _, err = run_cli(["validate", recipe, "--out", tmp_path / "o"], capsys)
    assert code == 2 and "record" in err and "outputs..relief-outputs.json" in err, err


# -- in process, on a plan of plain objects ---------------------------------------------------
from types import SimpleNamespace as NS  # noqa: E402

from graph import targets  # noqa: E402
from graph.errors import OutputError, SettingError  # noqa: E402


def _plan(tmp_path, *names, presets=(), steps=()):
    recipe = NS(path=str(tmp_path / "r.yaml"), file="r.yaml")
    return NS(recipe=recipe, outputs=[NS(name=n) for n in names], steps=list(steps),
              resolved=NS(presets=[NS(path=p) for p in presets]))


def _step(**params):
    kinds = {"path": "path", "other": "path", "text": "str", "n": "int"}
    return NS(spec=NS(params=[NS(name=k, kind=kinds[k]) for k in params]), params=params)


def test_the_inputs_of_a_run_are_its_recipe_presets_and_path_params(tmp_path):
    plan = _plan(tmp_path, presets=["/p/a.yaml"],
                 steps=[_step(path="/d/h.npy", text="/not/a/path", n=3),
                        _step(path=None, other="/d/m.png")])
    assert targets.input_files(plan) == [tmp_path / "r.yaml", pathlib.Path("/p/a.yaml"),
                                         pathlib.Path("/d/h.npy"), pathlib.Path("/d/m.png")]


def test_two_paths_are_the_same_file_by_name_link_or_hard_link(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("x")
    (tmp_path / "link").symlink_to(a)
    os.link(a, tmp_path / "hard")
    assert targets._same(a, tmp_path / "sub" / ".." / "a.txt")
    assert targets._same(a, tmp_path / "link") and targets._same(tmp_path / "hard", a)
    assert not targets._same(a, tmp_path / "b.txt")
    (tmp_path / "b.txt").write_text("x")
    assert not targets._same(a, tmp_path / "b.txt")  # the same bytes, another file
    assert not targets._same(a, pathlib.Path("bad\0name"))


def test_a_folder_to_be_made_is_checked_where_it_would_start(tmp_path):
    deep = tmp_path / "x" / "y" / "z"
    targets.writable_folder(deep, "--out", "the output folder")
    assert not (tmp_path / "x").exists()  # nothing made, no probe left
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "f").write_text("x")
    with pytest.raises(SettingError) as e:
        targets.writable_folder(tmp_path / "f" / "sub", "--out", "the output folder")
    assert e.value.message == (f"cannot write the output folder {tmp_path / 'f' / 'sub'}: "
                               f"{tmp_path / 'f'} is a file")
    assert e.value.field == "--out"
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    with pytest.raises(SettingError) as e:
        targets.writable_folder(tmp_path / "dangling" / "o", "--report", "the report")
    assert e.value.message == (f"cannot write the report {tmp_path / 'dangling' / 'o'}: "
                               f"{tmp_path / 'dangling'} is a broken link")
    assert e.value.field == "--report"


def test_a_folder_where_no_file_can_be_made_is_refused(tmp_path, monkeypatch):
    import errno

    def read_only(**kw):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(targets.tempfile, "TemporaryFile", read_only)
    with pytest.raises(SettingError) as e:
        targets.writable_folder(tmp_path / "o", "--out", "the output folder")
    assert e.value.message == f"cannot write the output folder in {tmp_path} (Read-only file " \
                              "system)"


def test_a_single_target_file_is_checked_for_what_stands_there_and_what_it_is(tmp_path):
    targets.check_file_target(tmp_path / "new" / "r.json", "--report", "the report")
    with pytest.raises(SettingError) as e:
        targets.check_file_target(tmp_path, "--report", "the report")
    assert e.value.message == f"{tmp_path} is a folder" and e.value.field == "--report"
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(SettingError) as e:
        targets.check_file_target(tmp_path / "fifo", "--sheet", "the contact sheet")
    assert e.value.message == (f"the contact sheet {tmp_path / 'fifo'} is a FIFO; it is never "
                               "replaced")
    recipe = tmp_path / "r.yaml"
    recipe.write_text("x")
    with pytest.raises(SettingError) as e:
        targets.check_file_target(recipe, "--report", "the report", [tmp_path / "o", recipe])
    assert e.value.message == (f"the report {recipe} is an input of this run ({recipe}); it "
                               "would be overwritten")
    with pytest.raises(SettingError, match="NUL"):
        targets.check_file_target(str(tmp_path / "a\0b"), "--report", "the report")


def test_every_output_is_checked_before_any_work(tmp_path):
    out = tmp_path / "out"
    targets.check_targets(_plan(tmp_path, "a.npy", "x/b.npy"), out, inputs=[])
    assert not out.exists()
    out.mkdir()
    (out / "a.npy").mkdir()
    with pytest.raises(OutputError) as e:
        targets.check_targets(_plan(tmp_path, "a.npy"), out, inputs=[])
    assert e.value.message == f"output path {out / 'a.npy'} is a folder"
    assert (e.value.field, e.value.file) == ("outputs.a.npy", "r.yaml")
    (out / "x").write_text("a file")
    with pytest.raises(OutputError) as e:
        targets.check_targets(_plan(tmp_path, "ok.npy", "x/y/b.npy"), out, inputs=[])
    assert e.value.message == f"cannot write {out / 'x' / 'y' / 'b.npy'}: {out / 'x'} is a file"
    assert e.value.field == "outputs.x/y/b.npy"
    os.mkfifo(out / "f.npy")
    with pytest.raises(OutputError) as e:
        targets.check_targets(_plan(tmp_path, "f.npy"), out, inputs=[])
    assert e.value.message == f"output path {out / 'f.npy'} is a FIFO; it is never replaced"
    src = out / "src.npy"
    src.write_text("input")
    with pytest.raises(OutputError) as e:
        targets.check_targets(_plan(tmp_path, "src.npy"), out, inputs=[src])
    assert e.value.message == (f"output {src} is an input of this run ({src}); it would be "
                               "overwritten")


def test_the_output_folder_must_be_a_folder_only_when_there_are_outputs(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(SettingError) as e:
        targets.check_targets(_plan(tmp_path, "a.npy"), f, inputs=[])
    assert e.value.message == f"the output folder {f} is a file" and e.value.field == "--out"
    targets.check_targets(_plan(tmp_path), f, inputs=[])  # nothing to write there
    with pytest.raises(SettingError, match="NUL"):
        targets.check_targets(_plan(tmp_path, "a.npy"), str(tmp_path / "o\0"), inputs=[])


def test_the_inputs_default_to_what_the_plan_reads(tmp_path):
    plan = _plan(tmp_path, "r.yaml")
    (tmp_path / "r.yaml").write_text("recipe")
    with pytest.raises(OutputError, match="is an input of this run"):
        targets.check_targets(plan, tmp_path)


@pytest.mark.parametrize("report, sheet, says", [
    ("out/a.npy", None, "the report {r} is also written as outputs.a.npy"),
    ("out/.relief-outputs.json", None, "the report {r} is also written as the output "
                                       "folder's index"),
    ("r.json", "r.json", "the contact sheet {s} is also written as --report"),
    (None, "out/a.npy", "the contact sheet {s} is also written as outputs.a.npy"),
])
def test_the_report_and_the_sheet_are_never_written_twice(tmp_path, report, sheet, says):
    r = tmp_path / report if report else None
    s = tmp_path / sheet if sheet else None
    with pytest.raises(SettingError) as e:
        targets.check_targets(_plan(tmp_path, "a.npy"), tmp_path / "out", report=r, sheet=s,
                              inputs=[])
    assert e.value.message == says.format(r=r, s=s)
    targets.check_targets(_plan(tmp_path, "a.npy"), tmp_path / "out",
                          report=tmp_path / "r.json", sheet=tmp_path / "s.png", inputs=[])


def test_an_output_that_is_a_side_file_read_is_refused_after_the_run(tmp_path):
    plan = _plan(tmp_path, "a.bin")
    side = tmp_path / "out" / "a.bin"
    read = {"load": [{"path": str(side), "name": "a.bin"}]}
    targets.refuse_overwriting_read_files(plan, tmp_path / "out", [], {})
    targets.refuse_overwriting_read_files(plan, tmp_path / "out", [], {"load": []})
    with pytest.raises(OutputError) as e:
        targets.refuse_overwriting_read_files(plan, tmp_path / "out", [], read)
    assert e.value.message == f"{side} is a file this run read ({side}); it would be overwritten"
    assert (e.value.field, e.value.file) == ("outputs.a.bin", "r.yaml")
    with pytest.raises(OutputError) as e:
        targets.refuse_overwriting_read_files(_plan(tmp_path), tmp_path, [None, side], read)
    assert e.value.field == "the report or sheet"
    targets.refuse_overwriting_read_files(_plan(tmp_path, "b.bin"), tmp_path / "out",
                                          [None, tmp_path / "r.json"], read)
