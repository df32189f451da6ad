"""The README is a short start for a newcomer: both commands, the gallery, links that resolve.

The node reference, once a table in the README, is generated from the declarations when the
documentation site is built (tests/test_docs.py checks it).
"""

from __future__ import annotations

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))


def test_readme_shows_both_commands():
    text = (ROOT / "README.md").read_text()
    assert "make demo" in text and "make test" in text


def test_readme_stays_short():
    """Everything beyond a first relief lives in docs/."""
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, len(lines)


def test_readme_links_resolve_inside_the_repository():
    text = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    assert links
    for link in links:
        assert "://" not in link, link
        path = (ROOT / link.split("#")[0]).resolve()
        assert path.is_relative_to(ROOT) and path.exists(), link


def test_gallery_has_every_recipe():
    text = (ROOT / "README.md").read_text()
    for recipe in sorted((ROOT / "graphs").glob("*.yaml")):
        image = ROOT / "docs" / "gallery" / f"{recipe.stem}.png"
        assert image.is_file(), image
        assert f"docs/gallery/{recipe.stem}.png" in text


def test_gallery_pictures_are_what_the_recipes_make():
    """`make gallery` reproduces the committed pictures exactly (checked here on the photograph
    recipe and the fraction-region recipe; `make gallery-check` checks every one)."""
    import make_gallery

    assert make_gallery.differences(["from_image", "hybrid"]) == {}
