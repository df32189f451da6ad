"""PLY files whose surface is stored as triangle strips (element tristrips): not read, and
the message says so."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from graph.errors import InputFileError
from nodes.mesh_io import load_mesh

HEADER = ("ply\nformat {fmt} 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
          "property float z\nelement tristrips {n}\nproperty list int int vertex_indices\n"
          "end_header\n")
VERTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "<f4")


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_a_strip_ply_is_refused_saying_why(tmp_path, fmt):
    path = tmp_path / "strips.ply"
    if fmt == "ascii":
        body = "".join(" ".join(map(str, v)) + "\n" for v in VERTS.tolist()) + "4 0 1 2 3\n"
        path.write_text(HEADER.format(fmt=fmt, n=1) + body)
    else:
        body = VERTS.tobytes() + struct.pack("<i", 4) + np.arange(4, dtype="<i4").tobytes()
        path.write_bytes(HEADER.format(fmt=fmt, n=1).encode() + body)
    with pytest.raises(InputFileError) as info:
        load_mesh(path)
    text = str(info.value)
    assert "strips.ply" in text and "triangle strips" in text and "not supported" in text
    assert "holds no triangles" not in text


def test_a_ply_without_faces_or_strips_holds_no_triangles(tmp_path):
    path = tmp_path / "points.ply"
    head = HEADER.replace("element tristrips {n}\nproperty list int int vertex_indices\n", "")
    path.write_text(head.format(fmt="ascii")
                    + "".join(" ".join(map(str, v)) + "\n" for v in VERTS.tolist()))
    with pytest.raises(InputFileError, match="holds no triangles"):
        load_mesh(path)
