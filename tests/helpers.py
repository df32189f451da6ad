"""Small shared helpers for the tests: running the command line in-process, making inputs."""

from __future__ import annotations

import pathlib
import textwrap

import numpy as np

import cli
from nodes.imageio import write_png


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """Run ``relief ARGV`` in this process; returns (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def write_recipe(folder: pathlib.Path, text: str, name: str = "recipe.yaml") -> pathlib.Path:
    path = folder / name
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def sphere_normals(h: int = 48, w: int = 64, radius: float | None = None):
    """Unit normals of a hemisphere in the SPEC axes (x right, y up, z to the viewer) and its
    mask."""
    radius = radius or 0.45 * min(h, w)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    x = xx - (w - 1) / 2
    y = (h - 1) / 2 - yy
    r2 = x * x + y * y
    mask = r2 < radius * radius
    z = np.sqrt(np.clip(radius * radius - r2, 0, None))
    n = np.stack([x, y, z], axis=-1) / radius
    n[~mask] = 0
    return n.astype(np.float32), mask


def write_normal_png(path, normals, bits=8):
    """Encode normals as a PNG with the SPEC decoding (c = (n + 1) / 2 * c_max)."""
    top = 255 if bits == 8 else 65535
    fg = np.any(normals != 0, axis=2)
    codes = np.rint((normals + 1) / 2 * top)
    codes[~fg] = 0
    write_png(path, codes.astype(np.uint8 if bits == 8 else np.uint16))
    return path


def files_in(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []
