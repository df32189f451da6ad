"""Write the sample photograph that graphs/from_image.yaml starts from.

    .venv/bin/python graphs/data/make_samples.py

``gourd.png`` is the procedural picture of the ``sample_image`` node (name gourd, 384 px wide)
saved as an 8-bit RGB PNG, so that the recipe starts from an ordinary image file that a user
can swap for a photograph of their own (``--set src.path=photo.jpg``). The picture is
deterministic; running this again rewrites the same pixels.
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


def main() -> None:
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
