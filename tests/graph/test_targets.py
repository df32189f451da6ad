"""graph.targets: every place a run writes is checked before any work; a target that is not a
regular file (a device, a FIFO, a link) is refused with one line and exit code 2, and stays."""

from __future__ import annotations

import os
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
