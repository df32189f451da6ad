"""Make the README gallery: one small preview of each shipped recipe's result.

    .venv/bin/python docs/make_gallery.py       (or: make gallery)

Runs every ``graphs/*.yaml`` with the project's own engine and saves, for each, a strip of
the shaded previews it writes (its ``shade`` outputs, in the order of its ``outputs``), 160 px
high, as ``docs/gallery/<recipe>.png``.
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from graph.cache import DiskStore  # noqa: E402
from graph.context import Context  # noqa: E402
from graph.execute import execute  # noqa: E402
from graph.registry import default_registry  # noqa: E402
from graph.runner import prepare  # noqa: E402
from nodes.imageio import write_png  # noqa: E402

OUT = ROOT / "docs" / "gallery"
HEIGHT = 160


def strip(recipe: pathlib.Path, store) -> np.ndarray:
    plan = prepare(recipe, default_registry(), preset_search=[ROOT / "graphs" / "presets"])
    shades = [o.source.node for o in plan.outputs
              if plan.recipe.nodes[o.source.node].type == "shade"]
    if not shades:
        raise SystemExit(f"{recipe.name}: no shade output to show")
    got = {}

    def keep(step, result, values):
        if step.id in shades:
            got[step.id] = np.asarray(values["image"])

    execute(plan, store, Context(quiet=True), on_done=keep)
    tiles = []
    for nid in shades:
        img = got[nid]
        h, w = img.shape[:2]
        tiles.append(cv2.resize(img, (max(1, round(w * HEIGHT / h)), HEIGHT),
                                interpolation=cv2.INTER_AREA))
        tiles.append(np.ones((HEIGHT, 4), np.float32))  # a white gap
    row = np.hstack(tiles[:-1])
    return np.clip(np.rint(row * 255), 0, 255).astype(np.uint8)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        store = DiskStore(tmp)
        for recipe in sorted((ROOT / "graphs").glob("*.yaml")):
            img = strip(recipe, store)
            path = OUT / f"{recipe.stem}.png"
            write_png(path, img)
            print(f"{path.relative_to(ROOT)}: {img.shape[1]} x {img.shape[0]}")


if __name__ == "__main__":
    main()
