"""Large panels: a carver's 600 x 400 mm panel at 0.05 mm a pixel in one ``relief run``.

A 12000 x 8000 (96 MP) 16-bit PNG height field goes through ``load_height -> carve ->
toolpath -> mesh (simplify_mm 0.05)`` with a 3.175 mm ball (stepover 10% of it), writing the
G-code, the material left (TIFF), the simplified STL and both tables, into an empty cache
folder (what a first run stores): the command's wall
clock and peak resident memory as the user sees them (kernels loaded from numba's cache, as
after ``make``), and per node its seconds, the resident memory it added at its peak and that
as bytes per pixel (bench/probe_steps.py samples it in the same process). The baseline is the
same recipe at a sixteenth of the pixels (3000 x 2000, the plate 150 mm wide, so the pixel and
tool are the same), run first: a cost linear in the pixels gives a ratio of 16. ``--big``
adds the 15468 x 8192 (127 MP) render with ``--max-pixels`` raised for it.

The height field is a field of 60 domes of random sizes on a flat ground, with a fine ripple
on them (seeded, so every run carves the same panel). Goals: 96 MP within 12 GB and 10
minutes; 127 MP within 20 GB.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import ROOT, table, write_section  # noqa: E402

PIXEL_MM = 0.05
SIZES = {"baseline": (2000, 3000), "96 MP": (8000, 12000), "127 MP": (8192, 15468)}
GOALS = {"96 MP": (12.0, 600.0), "127 MP": (20.0, None)}  # GB of peak RSS, seconds


def panel(h: int, w: int) -> np.ndarray:
    """The seeded test panel as 16-bit heights (each dome drawn in its own bounding box)."""
    rng = np.random.default_rng(7)
    z = np.zeros((h, w), np.float32)
    for _ in range(60):
        cy, cx = rng.uniform(0.05, 0.95) * h, rng.uniform(0.05, 0.95) * w
        r, a = rng.uniform(0.03, 0.2) * h, rng.uniform(0.3, 1.0)
        r0, r1 = int(max(cy - r, 0)), int(min(cy + r + 1, h))
        c0, c1 = int(max(cx - r, 0)), int(min(cx + r + 1, w))
        yy = (np.arange(r0, r1, dtype=np.float32)[:, None] - cy) / r
        xx = (np.arange(c0, c1, dtype=np.float32)[None, :] - cx) / r
        dome = np.sqrt(np.clip(1.0 - yy * yy - xx * xx, 0.0, None))
        np.maximum(z[r0:r1, c0:c1], a * dome, out=z[r0:r1, c0:c1])
    for r0 in range(0, h, 1024):  # the ripple, by bands
        rows = np.arange(r0, min(r0 + 1024, h), dtype=np.float32)[:, None]
        cols = np.arange(w, dtype=np.float32)[None, :]
        band = z[r0:r0 + 1024]
        band += 0.01 * np.sin(cols * 0.05) * np.cos(rows * 0.04) * (band > 0)
    z -= z.min()
    z *= 65535.0 / z.max()
    return np.rint(z).astype(np.uint16)


def recipe(width_mm: float) -> str:
    place = f"width_mm: {width_mm:g}, depth_mm: 8, base_mm: 4"
    return f"""version: 1
name: panel
nodes:
  height:
    type: load_height
    params: {{path: panel.png}}
  reach:
    type: carve
    in: {{height: height.height, mask: height.mask}}
    params: {{{place}, tool: ball, tool_mm: 3.175}}
  path:
    type: toolpath
    in: {{height: height.height, mask: height.mask}}
    params: {{{place}, tool: ball, tool_mm: 3.175}}
  solid:
    type: mesh
    in: {{height: height.height}}
    params: {{{place}, simplify_mm: 0.05}}
outputs:
  relief.nc: path.gcode
  left.tif: reach.left
  relief.stl: solid.mesh
  reach.csv: reach.table
  toolpath.csv: path.table
"""


def run(name: str, work: pathlib.Path) -> dict:
    """Make the panel, run the recipe on it; the figures of the run."""
    import cv2

    h, w = SIZES[name]
    folder = work / name.replace(" ", "")
    folder.mkdir()
    t0 = time.perf_counter()
    cv2.imwrite(str(folder / "panel.png"), panel(h, w))
    made = time.perf_counter() - t0
    (folder / "panel.yaml").write_text(recipe(w * PIXEL_MM))
    probe = folder / "probe.json"
    cmd = [sys.executable, str(ROOT / "bench" / "probe_steps.py"), str(probe), "run",
           "panel.yaml", "--out", "out", "--cache-dir", "cache", "-q",
           "--max-pixels", str(max(h * w, 100_000_000))]
    t0 = time.perf_counter()
    code = subprocess.call(cmd, cwd=folder)
    wall = time.perf_counter() - t0
    got = json.loads(probe.read_text()) if probe.exists() else {"steps": [], "peak": 0}
    files = {p.name: p.stat().st_size for p in (folder / "out").glob("*")} \
        if (folder / "out").is_dir() else {}
    print(f"{name}: exit {code}, {wall:.1f} s, peak {got['peak'] / 1e9:.2f} GB "
          f"(panel made in {made:.1f} s)", flush=True)
    return {"name": name, "pixels": h * w, "exit": code, "wall": wall, "peak": got["peak"],
            "steps": got["steps"], "files": files}


def main(argv: list[str]) -> int:
    names = ["baseline", "96 MP"] + (["127 MP"] if "--big" in argv else [])
    runs = []
    with tempfile.TemporaryDirectory(prefix="relief-panel-") as tmp:
        for name in names:
            runs.append(run(name, pathlib.Path(tmp)))
    base = runs[0]
    rows = []
    for r in runs:
        gb, seconds = GOALS.get(r["name"], (None, None))
        ok = r["exit"] == 0 and (gb is None or r["peak"] <= gb * 1e9) and \
            (seconds is None or r["wall"] <= seconds)
        rows.append([r["name"], f"{r['pixels'] / 1e6:.0f} MP", r["exit"], r["wall"],
                     r["wall"] / base["wall"], r["peak"] / 1e9, r["peak"] / r["pixels"],
                     "-" if gb is None else ("met" if ok else "missed")])
    node_rows = []
    for r in runs:
        for s in r["steps"]:
            rise = s["rss_peak"] - s["rss_before"]
            node_rows.append([r["name"], s["id"], s["type"], s["seconds"],
                              s["rss_peak"] / 1e9, rise / 1e9, rise / r["pixels"],
                              s["rss_peak"] / r["pixels"]])
    text = f"""A 600 x 400 mm panel at {PIXEL_MM} mm a pixel (12000 x 8000, 96 MP, 16-bit PNG) through
`load_height -> carve -> toolpath -> mesh (simplify_mm 0.05)` in one `relief run` with a
3.175 mm ball, writing the G-code, the material left (TIFF), the simplified STL and the
tables; the baseline is the same recipe at 3000 x 2000 (same pixel and tool) run first, so a
cost linear in the pixels shows a ratio of 16. Wall clock of the command as typed (kernels
from numba's cache), peak resident memory (VmHWM). Goals: 96 MP within 12 GB and 10 min;
127 MP (`--big`) within 20 GB.

{table(["run", "pixels", "exit", "wall s", "x baseline", "peak GB", "bytes/px at peak",
        "goal"], rows)}

Per node: its seconds, the process's resident memory at the node's peak, what the node added
to it (over the resident memory when it started: the values still held by the run, its
inputs among them, are in the latter), and both per pixel of the panel.

{table(["run", "node", "type", "seconds", "peak GB", "added GB", "added bytes/px",
        "peak bytes/px"], node_rows)}
"""
    write_section("panel", "Large panels (bench_panel.py)", text)
    return 0 if all(r["exit"] == 0 for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
