"""Write the sample inputs that recipes start from: a photograph and a 3D model.

    .venv/bin/python graphs/data/make_samples.py

``gourd.png`` is the procedural picture of the ``sample_image`` node (name gourd, 384 px wide)
saved as an 8-bit RGB PNG, so that the recipe starts from an ordinary image file that a user
can swap for a photograph of their own (``--set src.path=photo.jpg``). The picture is
deterministic; running this again rewrites the same pixels.

``pawn.ply`` is a chess pawn (binary PLY, millimetres, Z up) revolved from a profile with
manifold3d, the 3D model that graphs/from_model.yaml renders: an ordinary mesh file, so that
``--set model.path=my_model.obj`` takes any other. It is deterministic too.

``vase.ply`` is a vase (binary PLY, millimetres, Z up, 100 mm tall) revolved from a profile
with manifold3d, the object graphs/emboss_object.yaml puts a relief on.
"""

from __future__ import annotations

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from nodes.photo import sample_image  # noqa: E402

SAMPLES = {"gourd.png": ("gourd", 384)}


# (radius, height) in mm along the pawn's profile, bottom to top (the head is added as a sphere)
PAWN_PROFILE = [(0, 0), (15, 0), (15, 2.5), (13.5, 3.5), (13.5, 5), (11, 7), (8.5, 9),
                (7.2, 12), (6.2, 18), (5.6, 24), (5.4, 27), (8.5, 28.2), (8.5, 30), (4.6, 31.2),
                (0, 31.2)]


def make_pawn():
    """The pawn as a watertight trimesh: a revolved body and a sphere for the head."""
    import manifold3d as m

    body = m.CrossSection([PAWN_PROFILE]).revolve(72)
    head = m.Manifold.sphere(7.0, 48).translate([0, 0, 36.0])
    return _trimesh_of(body + head)


# (radius, height) in mm along the vase's profile, bottom to top (a closed solid: the mouth is
# not hollowed, so that a relief can be united with it)
VASE_PROFILE = [(0, 0), (22, 0), (27, 6), (31, 22), (32, 40), (29, 60), (20, 80), (15, 90),
                (17, 97), (17, 100), (0, 100)]


def _trimesh_of(manifold):
    import trimesh

    mesh = manifold.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3],
                           np.asarray(mesh.tri_verts), process=False)


def make_vase():
    """The vase as a watertight trimesh: a revolved profile."""
    import manifold3d as m

    return _trimesh_of(m.CrossSection([VASE_PROFILE]).revolve(128))


def main() -> None:
    for name, make in (("pawn.ply", make_pawn), ("vase.ply", make_vase)):
        path = HERE / name
        mesh = make()
        path.write_bytes(mesh.export(file_type="ply", encoding="binary"))
        print(f"{path.relative_to(ROOT)}: {len(mesh.faces)} faces, "
              f"{path.stat().st_size // 1024} KB")
    for file, (name, size) in SAMPLES.items():
        img = sample_image(name, size)
        codes = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
        path = HERE / file
        if not cv2.imwrite(str(path), codes[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9]):
            raise SystemExit(f"could not write {path}")
        print(f"{path.relative_to(ROOT)}: {codes.shape[1]} x {codes.shape[0]}, "
              f"{path.stat().st_size // 1024} KB")


if __name__ == "__main__":
    main()
