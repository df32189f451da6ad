"""The documentation site builds strictly, and its generated parts match the code.

The site is built once with ``mkdocs build --strict`` into a temporary folder, as ``make docs``
builds it: a broken link, a missing anchor or a page left out of the nav fails the build. The
node reference (generated from the declarations while the site builds) must list every
registered node type with every one of its params and ports.
"""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))

import build_hooks  # noqa: E402
from graph.registry import default_registry  # noqa: E402


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get(
                   "PYTHONPATH")] if p]))
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def _sections(html: str) -> dict[str, str]:
    """The node reference page's sections by heading id: the HTML from each h2 to the next."""
    parts = re.split(r'(<h2 id="[^"]+")', html)
    return {re.search(r'id="([^"]+)"', parts[k]).group(1): parts[k + 1]
            for k in range(1, len(parts) - 1, 2)}


def test_the_site_builds_strictly_with_every_page(site):
    pages = sorted(p.stem for p in (ROOT / "docs").glob("*.md"))
    assert "index" in pages and "nodes" in pages
    for stem in pages:
        page = site / ("index.html" if stem == "index" else f"{stem}/index.html")
        assert page.is_file(), page
    assert (site / "bench" / "RESULTS" / "index.html").is_file()
    assert not list(site.rglob("*.py")), "the scripts of docs/ are not part of the site"


def _rows(section_html: str) -> dict[tuple[str, str], list[str]]:
    """The table rows of one section by (table, first cell): the table is named by its first
    heading (input, output, param); the cells' text."""
    import lxml.html

    rows = {}
    for table in lxml.html.fragment_fromstring(section_html, create_parent="div").iter("table"):
        head = table.find(".//th")
        for tr in table.iter("tr"):
            cells = [" ".join(td.text_content().split()) for td in tr.findall("td")]
            if cells and head is not None:
                rows[(head.text_content().strip(), cells[0])] = cells
    return rows


def _shown(doc: str) -> str:
    """A declaration's text as the page shows it: code spans without their backticks."""
    return " ".join(re.sub(r"`+", "", doc).split())


def test_the_node_reference_lists_every_node_and_param(site):
    import json

    sections = _sections((site / "nodes" / "index.html").read_text())
    registry = default_registry()
    assert set(registry.specs) <= set(sections)
    for name, spec in registry.specs.items():
        rows = _rows(sections[name])
        for table, ports in (("input", spec.inputs), ("output", spec.outputs)):
            for port in ports:
                assert rows[(table, port.name)][1] == port.type, (name, port.name)
        for p in spec.params:
            assert ("param", p.name) in rows, (name, p.name)
            _, kind, default, bounds, doc = rows[("param", p.name)]
            assert kind.startswith("list of" if p.kind == "list" else p.kind), (name, p.name)
            assert default == ("required" if p.required else json.dumps(p.default)), \
                (name, p.name, default)
            assert bounds == p.range_text() and doc == _shown(p.doc), (name, p.name)


def test_the_generated_tables_cover_writers_and_presets(site):
    registry = default_registry()
    caching = (site / "caching" / "index.html").read_text()
    for w in registry.writers.values():
        assert f"<code>.{w.ext}</code>" in caching, (w.type, w.ext)
    tuning = (site / "tuning" / "index.html").read_text()
    for preset in sorted((ROOT / "graphs" / "presets").glob("*.yaml")):
        assert f"<code>{preset.stem}</code>" in tuning, preset.stem
    home = (site / "index.html").read_text()
    for recipe in sorted((ROOT / "graphs").glob("*.yaml")):
        assert f"gallery/{recipe.stem}.png" in home, recipe.stem


def test_a_generated_part_names_something_known():
    with pytest.raises(ValueError, match="unknown generated part"):
        build_hooks.expand("<!-- generated: nothing -->")


def test_the_pages_speak_of_the_repository_alone():
    """The docs restate what the project follows in its own words: no page cites a document
    or a path outside the repository."""
    pages = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
    for page in pages:
        text = page.read_text()
        assert not re.search(r"\bSPEC\b", text), page.name
        assert "../shared" not in text and "/work/" not in text, page.name
