"""The top raster's smooth normals (nodes.mesh.raster.hit_normals) against barycentric weights
solved here independently."""

from __future__ import annotations

import numpy as np

from nodes.mesh.raster import hit_normals


def test_hit_normals_are_the_unit_barycentric_mix_of_the_corner_normals():
    rng = np.random.default_rng(4)
    verts = np.array([[0.0, 0.0, 1.0], [6.0, 0.5, 2.0], [1.0, 5.0, 0.0], [7.0, 6.0, 1.0]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    # corner normals far apart, so their mix is shorter than 1 inside the triangle
    corner = rng.normal(0, 1, (2, 3, 3)) + [0, 0, 1.5]
    corner /= np.linalg.norm(corner, axis=2, keepdims=True)
    xs, ys = np.linspace(0.3, 6.5, 9), np.linspace(5.5, 0.2, 7)
    ids = np.zeros((7, 9), np.int64)
    ids[:, 5:] = 1
    hit = rng.random((7, 9)) < 0.8
    out = hit_normals(verts, faces, corner, ids, hit, xs, ys)
    assert out.shape == (7, 9, 3)
    assert np.all(out[~hit] == 0)
    shortest = 1.0
    for r, c in zip(*np.nonzero(hit)):
        f = faces[ids[r, c]]
        a, b, d = verts[f, :2]
        # barycentric weights: p = l0 a + l1 b + l2 d, l0 + l1 + l2 = 1
        lam = np.linalg.solve(np.array([[a[0], b[0], d[0]], [a[1], b[1], d[1]], [1, 1, 1]]),
                              [xs[c], ys[r], 1.0])
        mix = lam @ corner[ids[r, c]]
        shortest = min(shortest, np.linalg.norm(mix))
        np.testing.assert_allclose(out[r, c], mix / np.linalg.norm(mix), atol=1e-12)
    assert shortest < 0.9  # the normalisation mattered
