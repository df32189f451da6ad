"""Make the gallery of README.md and the site's home page: a small preview of each shipped recipe.

    .venv/bin/python docs/make_gallery.py [RECIPE ...]          (or: make gallery)
    .venv/bin/python docs/make_gallery.py --check [RECIPE ...]  (or: make gallery-check)

Runs every ``graphs/*.yaml`` (or the named ones) with the project's own engine and saves, for
each, a strip of the shaded previews it writes (its ``shade`` outputs, in the order of its
``outputs``), 160 px high, as ``docs/gallery/<recipe>.png``; a recipe that writes a
``tile_images`` sheet is shown by that sheet instead (at most 640 px wide), and one that
writes solids and no preview by shaded pictures of its solids seen at an angle (drawn by the
project's own rasteriser, render_mesh). With ``--check``
nothing is written: each strip is compared pixel for pixel with the committed picture, and the
command exits 1 naming every picture that the recipes no longer reproduce (regenerate with
``make gallery`` after a change that alters a result on purpose).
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
from graph.plan import prepare  # noqa: E402
from nodes.imageio import write_png  # noqa: E402

OUT = ROOT / "docs" / "gallery"
HEIGHT = 160


def strip(recipe: pathlib.Path, store) -> np.ndarray:
    plan = prepare(recipe, default_registry(), preset_search=[ROOT / "graphs" / "presets"])
    shades = [o.source.node for o in plan.outputs
              if plan.recipe.nodes[o.source.node].type == "shade"]
    sheets = [o.source.node for o in plan.outputs
              if plan.recipe.nodes[o.source.node].type == "tile_images"]
    if sheets:  # a recipe that lays out its own labelled sheet is shown by it
        return _sheet(plan, store, sheets[0])
    solids = [o.source for o in plan.outputs if o.type == "mesh"]
    if not shades and solids:
        return _solids(plan, store, solids, VIEWS.get(recipe.stem, {}))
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


def _sheet(plan, store, nid: str, width: int = 640) -> np.ndarray:
    got = {}
    execute(plan, store, Context(quiet=True),
            on_done=lambda step, result, values: got.update(
                {step.id: np.asarray(values["image"])} if step.id == nid else {}))
    img = got[nid]
    h, w = img.shape[:2]
    if w > width:
        img = cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)


# how each recipe's solids are seen: render_mesh's up axis, yaw and pitch (degrees)
VIEWS = {"medallion": dict(up="y", yaw=-15.0, pitch=-45.0),
         "mug": dict(up="z", yaw=90.0, pitch=15.0),
         "emboss_object": dict(up="z", yaw=-25.0, pitch=15.0)}
LIGHT = np.array([-0.8, 0.5, 0.35])  # toward the light, in the picture (x right, y up)


def solid_picture(mesh, size: int, up: str = "y", yaw: float = 0.0,
                  pitch: float = -40.0) -> np.ndarray:
    """A grey picture (floats, white background) of a solid seen at an angle: flat-shaded
    faces, Lambert light from the upper left."""
    from nodes.render_mesh import render_mesh

    r = render_mesh(mesh.vertices, mesh.faces, size=size, up=up, yaw=yaw, pitch=pitch,
                    margin=0.03, smooth=False)
    light = LIGHT / np.linalg.norm(LIGHT)
    grey = 0.12 + 0.85 * np.clip(r.normals @ light, 0.0, 1.0)
    return np.where(r.mask, grey, 1.0).astype(np.float32)


def _solids(plan, store, sources, view) -> np.ndarray:
    got = {}
    wanted = {(s.node, s.port) for s in sources}

    def keep(step, result, values):
        for port, value in values.items():
            if (step.id, port) in wanted:
                got[(step.id, port)] = value

    execute(plan, store, Context(quiet=True), on_done=keep)
    tiles = []
    for s in sources:
        img = solid_picture(got[(s.node, s.port)], 3 * HEIGHT, **view)
        h, w = img.shape[:2]
        tiles.append(cv2.resize(img, (max(1, round(w * HEIGHT / h)), HEIGHT),
                                interpolation=cv2.INTER_AREA))
        tiles.append(np.ones((HEIGHT, 4), np.float32))
    row = np.hstack(tiles[:-1])
    return np.clip(np.rint(row * 255), 0, 255).astype(np.uint8)


def recipes(names=()) -> list[pathlib.Path]:
    found = sorted((ROOT / "graphs").glob("*.yaml"))
    if not names:
        return found
    unknown = sorted(set(names) - {r.stem for r in found})
    if unknown:
        raise SystemExit(f"no recipe graphs/{unknown[0]}.yaml")
    return [r for r in found if r.stem in names]


def differences(names=()) -> dict[str, str]:
    """{recipe: what differs} for every gallery picture its recipe no longer reproduces."""
    from nodes.imageio import read_raster

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        store = DiskStore(tmp)
        for recipe in recipes(names):
            img = strip(recipe, store)
            path = OUT / f"{recipe.stem}.png"
            if not path.is_file():
                out[recipe.stem] = "missing"
                continue
            ref = read_raster(path, 10**9)
            if ref.shape != img.shape:
                out[recipe.stem] = f"size {ref.shape} committed, {img.shape} made"
            elif not np.array_equal(ref, img):
                d = np.abs(ref.astype(np.int16) - img.astype(np.int16))
                out[recipe.stem] = (f"up to {int(d.max())} grey levels on "
                                    f"{100 * float((d > 0).mean()):.1f}% of the pixels")
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    check = "--check" in argv
    names = [a for a in argv if a != "--check"]
    if check:
        diff = differences(names)
        for name, what in diff.items():
            print(f"docs/gallery/{name}.png is not what graphs/{name}.yaml makes: {what}")
        if diff:
            print("run `make gallery` (after checking that the change is meant)")
            return 1
        print("the gallery is what the recipes make")
        return 0
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        store = DiskStore(tmp)
        for recipe in recipes(names):
            img = strip(recipe, store)
            path = OUT / f"{recipe.stem}.png"
            write_png(path, img)
            print(f"{path.relative_to(ROOT)}: {img.shape[1]} x {img.shape[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
