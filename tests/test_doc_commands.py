"""Every ``relief`` command shown in the README and the docs pages works as written.

The README's commands run for real, from a folder holding the repository's ``graphs/`` and
the model files they name, so their outputs land in the folders the README promises. The
docs pages' commands are checked without computing: ``run`` as ``validate`` (the same flags,
every check, no work), ``sweep`` and ``batch`` with ``--dry-run``; the others run. Only
``relief studio`` is not run here (it serves until stopped; tests/studio starts it).
"""

from __future__ import annotations

import os
import pathlib
import re
import shlex

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MODELS = ("my_model.obj", "bunny.obj")  # model files the examples name


def commands(page: pathlib.Path) -> list[list[str]]:
    """The ``relief`` commands of a page's ``sh`` blocks, continuations joined, comments
    dropped."""
    found = []
    for block in re.findall(r"```(?:sh|bash|console)\n(.*?)```", page.read_text(), re.S):
        text = re.sub(r"\\\n\s*", " ", block)
        for line in text.splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] in ("relief", ".venv/bin/relief"):
                found.append(["relief", *words[1:]])
    return found


def _cases():
    for page in PAGES:
        for i, words in enumerate(commands(page)):
            yield pytest.param(page, words, id=f"{page.name}-{i}-{words[1]}")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A folder with ``graphs/`` (a link to the repository's), sample models under the names
    the examples use, and ``models/`` of sample scenes; a cache of its own."""
    from nodes.samples import write_samples

    folder = tmp_path_factory.mktemp("doc-commands")
    (folder / "graphs").symlink_to(ROOT / "graphs")
    torus = write_samples(folder / "models", ["torus", "golf"])[0]
    for name in MODELS:
        (folder / name).write_bytes(torus.read_bytes())
    return folder


def test_the_pages_show_commands():
    readme = commands(ROOT / "README.md")
    assert any(w[1] == "run" for w in readme) and any(w[1] == "views" for w in readme)
    assert sum(len(commands(p)) for p in PAGES) >= 10


@pytest.mark.parametrize("page, words", list(_cases()))
def test_a_shown_command_works(page, words, workdir, capsys, monkeypatch):
    import cli

    command = words[1]
    if command == "studio":
        pytest.skip("relief studio serves until stopped (tests/studio starts it)")
    monkeypatch.chdir(workdir)
    monkeypatch.setenv("RELIEF_CACHE_DIR", str(workdir / "cache"))
    argv = words[1:]
    if page.name != "README.md":
        if command == "run":
            argv = ["validate", *argv[1:]]
        elif command in ("sweep", "batch"):
            argv = [*argv, "--dry-run"]
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 0, f"{' '.join(words)}\n{err}"
    if page.name == "README.md" and command == "run" and "graphs/demo.yaml" in argv:
        # the outputs the README's table lists, in the folder it names
        for name in ("demo.stl", "preview.png", "height.exr", "normals.png"):
            assert (workdir / "out" / "demo" / name).is_file(), name
    if command == "views":
        assert (workdir / argv[2]).is_file()


def test_a_wrong_example_would_fail(workdir, capsys, monkeypatch):
    """The check is not blind: the old sweep example's node id is no node of its recipe."""
    import cli

    monkeypatch.chdir(workdir)
    code = cli.main(["sweep", "graphs/transfer.yaml", "--grid",
                     "patch.source=[0,0,64,64],[10,10,64,64]", "--dry-run"])
    assert code == 2 and "patch" in capsys.readouterr().err
    assert not os.path.exists(workdir / "out" / "transfer-sweep")
