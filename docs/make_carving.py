"""The pictures of docs/carving.md: a relief before and after tuning it for a 3 mm ball.

    .venv/bin/python docs/make_carving.py

Runs ``graphs/carve.yaml`` with a 3 mm ball (``reach.tool_mm``, ``path.tool_mm``) twice, the
demo's ``split.sigma_c`` (6) and a wider one (:data:`TUNED`), and writes

- ``docs/carving_tuning.png``: each relief shaded, the material the ball leaves above
  ``tolerance_mm`` (the carve node's ``left``) drawn over it in colour, with a legend in mm and
  the table's ``area_left_pct``;
- ``docs/carving_path.png``: the toolpath node's preview of the tuned relief, and the surface
  its finishing program leaves (``cut``, scallops included), a part of it enlarged.

Every value comes from the project's own engine and the embedded sample scene.
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from graph import api  # noqa: E402
from graph.cache import DiskStore  # noqa: E402
from nodes.classic.compare import captioned, tiled  # noqa: E402
from nodes.imageio import write_png  # noqa: E402
from nodes.shade import lambert_shade  # noqa: E402

BALL = {"reach.tool_mm": 3.0, "path.tool_mm": 3.0}
BEFORE = {"split.sigma_c": 6.0}  # the demo's
TUNED = {"split.sigma_c": 20.0}
WIDTH = 320  # each panel's width in pixels


def run(sets: dict, store) -> dict:
    res = api.run(ROOT / "graphs" / "carve.yaml", sets={**BALL, **sets}, store=store,
                  keep=["relief.height", "reach.left", "reach.table", "path.preview",
                        "path.cut"])
    table = res["reach.table"]
    return {"height": res["relief.height"], "left": res["reach.left"],
            "preview": res["path.preview"], "cut": res["path.cut"],
            "figures": dict(zip(table.columns, table.rows[0]))}


def left_picture(height: np.ndarray, left: np.ndarray, tolerance: float, top: float):
    """The shaded relief, the material left above ``tolerance`` coloured (inferno, 0 to
    ``top`` mm), and a legend bar below."""
    grey = 0.2 + 0.75 * lambert_shade(height)
    rgb = np.repeat(grey[..., None], 3, axis=2).astype(np.float32)
    scale = np.clip(left / top, 0.0, 1.0)
    colour = cv2.applyColorMap((scale * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    colour = colour[..., ::-1].astype(np.float32) / 255.0
    over = (left > tolerance)[..., None]
    rgb = np.where(over, colour, rgb)
    return rgb, legend(rgb.shape[1], tolerance, top)


def legend(width: int, tolerance: float, top: float) -> np.ndarray:
    """A colour bar 0 to ``top`` mm with its ticks, grey up to ``tolerance``."""
    bar = np.linspace(0.0, 1.0, width)[None, :].repeat(10, axis=0)
    colour = cv2.applyColorMap((bar * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    colour = colour[..., ::-1].astype(np.float32) / 255.0
    colour[:, : int(round(width * tolerance / top))] = 0.55
    band = np.zeros((18, width, 3), np.uint8)
    for value in (0.0, 0.5 * top, top):
        text = f"{value:.2f} mm"
        (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        x = int(np.clip(value / top * width - tw / 2, 2, width - tw - 2))
        cv2.putText(band, text, (x, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return np.concatenate([colour, band.astype(np.float32) / 255.0], axis=0)


def fit(img: np.ndarray, width: int) -> np.ndarray:
    h, w = img.shape[:2]
    return cv2.resize(img, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)


def main():
    with tempfile.TemporaryDirectory() as tmp:
        store = DiskStore(tmp)
        before, after = run(BEFORE, store), run(TUNED, store)
    most = max(before["figures"]["max_left_mm"], after["figures"]["max_left_mm"])
    top = float(np.ceil(most / 0.05) * 0.05)  # the legend's end, a round number
    panels = []
    for got, sets in ((before, BEFORE), (after, TUNED)):
        rgb, bar = left_picture(got["height"], got["left"], 0.05, top)
        f = got["figures"]
        text = (f"sigma_c {sets['split.sigma_c']:g}: area_left_pct {f['area_left_pct']:.1f}\n"
                f"max_left_mm {f['max_left_mm']:.2f}, smallest ball {f['smallest_tool_mm']:.2f}")
        panels.append(captioned(np.concatenate([fit(rgb, WIDTH), bar], axis=0), text))
    sheet = tiled(panels, columns=2)
    write_png(ROOT / "docs" / "carving_tuning.png", np.rint(sheet * 255).astype(np.uint8))
    pic = after["preview"]
    h, w = pic.shape[:2]
    spacing = 80.0 / w  # the recipe's width_mm over the picture's width
    shaded = lambert_shade(after["cut"] / spacing, exaggeration=2.0)
    part = shaded[h // 3: h // 3 + h // 4, w // 10: w // 10 + w // 4]
    zoom = cv2.resize(part, (part.shape[1] * 4, part.shape[0] * 4),
                      interpolation=cv2.INTER_CUBIC)
    path = tiled([captioned(fit(pic, WIDTH), "the toolpath preview"),
                  captioned(fit(np.clip(zoom, 0, 1), WIDTH), "the cut it leaves (a part, 4x)")],
                 columns=2)
    write_png(ROOT / "docs" / "carving_path.png", np.rint(path * 255).astype(np.uint8))
    for name, got in (("before", before), ("after", after)):
        print(name, {k: round(v, 4) for k, v in got["figures"].items()})


if __name__ == "__main__":
    main()
