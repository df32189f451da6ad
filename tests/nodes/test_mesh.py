"""The mesh node: closed solids at the asked size, the silhouette cut, simplification, errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graph.context import null_context
from graph.errors import InputDataError
from nodes.mesh import build_solid, check_solid, map_heights, mesh_node, relief_mesh


# the forms' params at their defaults (the plain raised relief)
_PLAIN_KW = dict(style="raised", groove_mm=0.0, plate="rectangle", corner_mm=10.0, margin_mm=0.0,
                 rim_mm=0.0, rim_height_mm=None)
_PLAIN = tuple(_PLAIN_KW.values())


def _tm(mesh):
    return trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)


def _assert_solid(mesh):
    t = _tm(mesh)
    assert t.is_watertight
    assert t.is_winding_consistent
    assert t.volume > 0  # outward-facing: a positive signed volume
    check_solid(mesh)  # manifold3d accepts it as a closed oriented 2-manifold
    # every edge is used exactly once in each direction
    e = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    fwd = set(map(tuple, e.tolist()))
    assert len(fwd) == len(e)
    assert all((b, a) in fwd for a, b in fwd)
    return t


def _field(h=30, w=40):
    yy, xx = np.mgrid[0:h, 0:w]
    return (4 * np.sin(xx / 6.0) * np.cos(yy / 5.0) + 3).astype(np.float32)


def _expected_top(z, base, depth):
    """Independent statement of the mapping docs/nodes.md gives for mesh."""
    z = z.astype(np.float64)
    lo, hi = min(0.0, z.min()), z.max()
    return base + depth * (z - lo) / (hi - lo)


def _sample_top(mesh, h, w, spacing):
    """Top surface z at the pixel centres: highest upward triangle over each (independent of
    the module's rasteriser)."""
    out = np.full((h, w), -np.inf)
    v = mesh.vertices
    tri = v[mesh.faces]
    A, B, C = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (B[:, 1] - A[:, 1])
    for k in np.nonzero(det > 1e-12)[0]:
        lo, hi = tri[k].min(axis=0), tri[k].max(axis=0)
        c0 = max(int(np.ceil(lo[0] / spacing - 0.5 - 1e-9)), 0)
        c1 = min(int(np.floor(hi[0] / spacing - 0.5 + 1e-9)), w - 1)
        r0 = max(int(np.ceil(h - 0.5 - hi[1] / spacing - 1e-9)), 0)
        r1 = min(int(np.floor(h - 0.5 - lo[1] / spacing + 1e-9)), h - 1)
        if c1 < c0 or r1 < r0:
            continue
        x = ((np.arange(c0, c1 + 1) + 0.5) * spacing)[None, :]
        y = ((h - np.arange(r0, r1 + 1) - 0.5) * spacing)[:, None]
        a, b, c = A[k], B[k], C[k]
        l1 = ((x - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (y - a[1])) / det[k]
        l2 = ((b[0] - a[0]) * (y - a[1]) - (x - a[0]) * (b[1] - a[1])) / det[k]
        ok = (l1 >= -1e-9) & (l2 >= -1e-9) & (1 - l1 - l2 >= -1e-9)
        zz = np.where(ok, a[2] + l1 * (b[2] - a[2]) + l2 * (c[2] - a[2]), -np.inf)
        view = out[r0:r1 + 1, c0:c1 + 1]
        np.maximum(view, zz, out=view)
    return out


def test_plate_is_closed_and_has_the_asked_size():
    z = _field()
    m = build_solid(z, width_mm=80.0, depth_mm=5.0, base_mm=2.0)
    t = _assert_solid(m)
    s = 80.0 / 40
    lo, hi = t.bounds
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(hi, [80.0, 30 * s, 7.0], atol=1e-9)  # Y by the aspect


def test_vertices_sit_at_pixel_centres_with_the_mapped_heights():
    z = _field(12, 17)
    m = build_solid(z, width_mm=34.0, depth_mm=6.0, base_mm=1.5)
    s = 2.0
    want = _expected_top(z, 1.5, 6.0)
    top = _sample_top(m, 12, 17, s)
    np.testing.assert_allclose(top, want, atol=1e-9)
    # the grid vertices are exactly there
    r, c = 4, 9
    p = np.array([(c + 0.5) * s, (12 - r - 0.5) * s, want[r, c]])
    assert np.min(np.linalg.norm(m.vertices - p, axis=1)) < 1e-9


def test_negative_heights_sit_on_the_base_and_zero_is_kept_for_positive_fields():
    z = np.linspace(-4, 6, 11 * 9, dtype=np.float32).reshape(9, 11)
    m = build_solid(z, width_mm=22.0, depth_mm=5.0, base_mm=2.0)
    top = _sample_top(m, 9, 11, 2.0)
    assert top.min() == pytest.approx(2.0)
    assert top.max() == pytest.approx(7.0)
    # positive field: min(0, min z) = 0 -> a field from 5 to 10 starts halfway up the depth
    z2 = np.linspace(5, 10, 99, dtype=np.float32).reshape(9, 11)
    top2 = _sample_top(build_solid(z2, width_mm=22.0, depth_mm=4.0, base_mm=1.0), 9, 11, 2.0)
    assert top2.min() == pytest.approx(1.0 + 4.0 * 0.5)
    assert top2.max() == pytest.approx(5.0)


def test_flat_field_is_a_plate_of_base_thickness():
    for value in (0.0, -3.0):
        m = build_solid(np.full((10, 20), value, np.float32), width_mm=40.0, base_mm=2.5)
        t = _assert_solid(m)
        assert t.volume == pytest.approx(40.0 * 20.0 * 2.5)
    m = build_solid(np.full((10, 20), 3.0, np.float32), width_mm=40.0, depth_mm=5.0, base_mm=2.5)
    assert _tm(m).volume == pytest.approx(40.0 * 20.0 * 7.5)  # 0 -> base, 3 = max -> top


def test_volume_matches_an_independent_integral():
    # a plane tilted in x: the top is exact on the pixel-centre grid; the border ring is flat
    h, w = 20, 30
    z = np.tile(np.arange(w, dtype=np.float32), (h, 1))
    m = build_solid(z, width_mm=30.0, depth_mm=29.0, base_mm=1.0)  # Z = 1 + x_centre(px) - 0.5
    s = 1.0
    # columns: ring [0, 0.5] at Z=1, ramp from 0.5 to 29.5 (Z 1 -> 30), ring at Z=30
    area_profile = 0.5 * 1.0 + 29.0 * (1.0 + 30.0) / 2 + 0.5 * 30.0
    assert _tm(m).volume == pytest.approx(area_profile * h * s, rel=1e-9)


def test_mask_crop_follows_the_silhouette():
    h, w = 40, 60
    yy, xx = np.mgrid[0:h, 0:w]
    mask = ((xx - 28) / 18.0) ** 2 + ((yy - 21) / 12.0) ** 2 <= 1
    z = np.where(mask, 5.0, 0.0).astype(np.float32)
    m = build_solid(z, mask, width_mm=120.0, depth_mm=5.0, base_mm=2.0, crop="mask")
    t = _assert_solid(m)
    s = 2.0
    rows, cols = np.nonzero(mask)
    lo, hi = t.bounds
    # pixel squares of the mask: columns c0..c1 cover [c0 s, (c1 + 1) s]
    np.testing.assert_allclose([lo[0], hi[0]], [cols.min() * s, (cols.max() + 1) * s], atol=1e-9)
    np.testing.assert_allclose([lo[1], hi[1]], [(h - rows.max() - 1) * s, (h - rows.min()) * s],
                               atol=1e-9)
    # footprint area: the pixel squares less half-pixel corner cuts along the outline
    area = t.volume / 7.0
    assert abs(area - mask.sum() * s * s) < 0.5 * s * s * (np.count_nonzero(
        mask ^ np.roll(mask, 1, 0)) + np.count_nonzero(mask ^ np.roll(mask, 1, 1)))
    assert area < mask.sum() * s * s
    # heights inside the mask are the mapped ones
    top = _sample_top(m, h, w, s)
    np.testing.assert_allclose(top[mask], 7.0)
    assert np.all(np.isinf(top[~mask]))


def test_hard_masks_still_give_closed_solids():
    h, w = 24, 24
    mask = np.zeros((h, w), bool)
    mask[0:10, 0:24] = True          # touches three borders
    mask[3:6, 5:8] = False           # a hole
    mask[14, 14] = mask[15, 15] = True  # diagonal contact only
    mask[20:24, 20:24] = True        # corner island
    mask[18, 2] = True               # single pixel
    z = np.random.default_rng(1).random((h, w)).astype(np.float32) * 10
    m = build_solid(z, mask, crop="mask", width_mm=48.0)
    t = _assert_solid(m)
    assert t.bounds[1][0] == pytest.approx(48.0)  # reaches the picture's right edge
    assert len(trimesh.graph.connected_components(t.face_adjacency)) >= 4


def test_background_of_plate_with_mask_is_ground_and_may_be_nan():
    z = np.full((10, 10), np.nan, np.float32)
    mask = np.zeros((10, 10), bool)
    mask[3:7, 3:7] = True
    z[mask] = 4.0
    m = build_solid(z, mask, width_mm=10.0, depth_mm=4.0, base_mm=1.0, crop="plate")
    t = _assert_solid(m)
    top = _sample_top(m, 10, 10, 1.0)
    assert top[0, 0] == pytest.approx(1.0) and top[5, 5] == pytest.approx(5.0)
    assert t.bounds[1][:2] == pytest.approx([10.0, 10.0])


def test_user_errors_are_input_data_errors():
    z = _field(8, 8)
    bad = z.copy()
    bad[3, 4] = np.nan
    with pytest.raises(InputDataError) as e:
        relief_mesh(bad)
    assert e.value.field == "height"
    with pytest.raises(InputDataError) as e:
        relief_mesh(z, np.zeros((8, 8), bool), crop="mask")
    assert e.value.field == "mask"
    inf = z.copy()
    inf[0, 0] = np.inf
    with pytest.raises(InputDataError):
        relief_mesh(inf)
    # NaN outside the mask is fine when cutting along it
    mask = np.ones((8, 8), bool)
    mask[3, 4] = False
    _assert_solid(relief_mesh(bad, mask, crop="mask"))


def test_simplification_keeps_the_solid_and_the_vertical_bound():
    h, w = 48, 64
    yy, xx = np.mgrid[0:h, 0:w]
    z = (20 * np.exp(-((xx - 30) ** 2 + (yy - 22) ** 2) / 300.0)).astype(np.float32)
    full = build_solid(z, width_mm=64.0, depth_mm=5.0, base_mm=2.0)
    ref = _expected_top(z, 2.0, 5.0)
    for tol in (0.02, 0.05):
        m = relief_mesh(z, width_mm=64.0, depth_mm=5.0, base_mm=2.0, simplify_mm=tol)
        t = _assert_solid(m)
        assert len(m.faces) < 0.5 * len(full.faces)
        top = _sample_top(m, h, w, 1.0)
        assert np.all(np.isfinite(top))
        assert np.max(np.abs(top - ref)) <= tol + 1e-9
        assert t.bounds[1] == pytest.approx([64.0, 48.0, 7.0], abs=1.0)  # within a pixel
        assert t.volume == pytest.approx(_tm(full).volume, rel=0.01)
    # the same input gives the same mesh
    a = relief_mesh(z, width_mm=64.0, simplify_mm=0.05)
    b = relief_mesh(z, width_mm=64.0, simplify_mm=0.05)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


def test_simplification_bound_holds_everywhere_on_odd_sizes():
    # steep detail right at the picture's edges, where the border ring is closer than a pixel
    rng = np.random.default_rng(3)
    for h, w in [(7, 13), (21, 16), (33, 40)]:
        yy, xx = np.mgrid[0:h, 0:w]
        z = (6 * np.sin(xx * 1.3) * np.cos(yy * 0.7) + 4 * (xx == 0) + 3 * (yy == h - 1)
             + rng.random((h, w))).astype(np.float32)
        mask = rng.random((h, w)) < 0.8
        for crop in ("plate", "mask"):
            for tol in (0.05, 0.3):
                m = relief_mesh(z, mask, width_mm=float(w), crop=crop, simplify_mm=tol)
                _assert_solid(m)
                top = _sample_top(m, h, w, 1.0)
                zz = np.where(mask, z, 0)
                ref = _expected_top(zz if crop == "plate" else z, 2.0, 5.0)
                if crop == "mask":
                    ref = _expected_top(np.where(mask, z, z[mask].min()), 2.0, 5.0)
                region = mask if crop == "mask" else np.ones_like(mask)
                assert np.max(np.abs(top - ref)[region]) <= tol + 1e-9


def test_simplification_bound_on_a_larger_relief():
    # large triangles reaching the border ring (half a pixel from the outer pixel centres)
    n = 256
    yy, xx = np.mgrid[0:n, 0:n] / n
    z = (120 * np.exp(-((xx - 0.5) ** 2 + (yy - 0.45) ** 2) / 0.05)
         + 12 * np.sin(xx * 40) * np.cos(yy * 27) + 25 * np.sin(3 * xx + 2 * yy))
    z = z.astype(np.float32)
    ref = _expected_top(z, 2.0, 5.0)
    m = relief_mesh(z, simplify_mm=0.05)
    _assert_solid(m)
    assert len(m.faces) < 0.1 * 2 * n * n
    assert np.max(np.abs(_sample_top(m, n, n, 100.0 / n) - ref)) <= 0.05 + 1e-9


def test_simplified_plate_is_the_same_on_one_thread_and_on_all():
    # the split flags of a level are set side by side in rows of blocks: any order, and any
    # number of threads, must give the same triangles
    import numba

    rng = np.random.default_rng(11)
    for h, w in [(129, 200), (300, 517)]:
        yy, xx = np.mgrid[0:h, 0:w]
        z = (8 * np.sin(xx / 9.0) * np.cos(yy / 13.0) + rng.normal(0, 0.02, (h, w)))
        z[h // 3:h // 2, w // 4:w // 2] = 3.0  # a flat patch: large triangles measured whole
        z = z.astype(np.float32)
        want = relief_mesh(z, simplify_mm=0.03)
        before = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            one = relief_mesh(z, simplify_mm=0.03)
        finally:
            numba.set_num_threads(before)
        np.testing.assert_array_equal(one.faces, want.faces)
        np.testing.assert_array_equal(one.vertices, want.vertices)
        assert len(want.faces) < 2 * h * w



@pytest.mark.parametrize("h, w", [(9, 9), (20, 33), (47, 64)])
def test_the_plates_levels_of_side_2_decide_as_the_measure_of_every_sample(h, w):
    """The plate's two levels of side 2 take a short way for triangles inside the grid; their
    split flags are those of the general measure (every covered sample, the grid's far edge
    clipped, the cells kept at full resolution, a split child splitting its parent), even
    where a plane misses a corner's height by a rounding (heights of many magnitudes,
    tolerances below them)."""
    from nodes.mesh import rtin

    rng = np.random.default_rng(h * w)
    z = 10.0 ** rng.uniform(-18, 2, (h, w))
    z[: h // 2, : w // 3] = 0.25  # a flat patch: its triangles stay whole
    n = 2
    while n < max(h, w) - 1:
        n *= 2
    n1 = n + 1
    xs = np.arange(n1, dtype=np.float64)
    fine = np.zeros((h - 1, w - 1), bool)
    r, c = h // 2, w // 2
    fine[r - 1:r + 1, c - 1:c + 1] = True  # kept at full resolution, as the highest sample's
    sat_fine = np.zeros((h, w), np.uint8)
    sat_fine[1:, 1:] = fine.cumsum(0).cumsum(1)
    sat_any = np.zeros((0, 0), np.int32)  # every cell of the surface
    nb_x, nb_y = min(n // 2, (w - 2) // 2 + 1), min(n // 2, (h - 2) // 2 + 1)
    outcomes = set()
    for tol in (1e-300, 1e-16, 0.5, 30.0):
        split = np.zeros(n1 * n1, np.uint8)
        want = np.zeros_like(split)
        for diagonal in (False, True):
            rtin._split_level(split, n, 2, diagonal, z, xs, h, w, sat_fine, sat_any, tol)
            before = want.copy()  # the level before, complete
            for bi in range(nb_y):
                for bj in range(nb_x):
                    for t in range(2 if diagonal else 4):
                        ax, ay, bx, by, cx, cy = rtin._level_triangle(bi, bj, 2, t, diagonal)
                        m = ((ay + by) // 2) * n1 + (ax + bx) // 2
                        kids = diagonal and (before[((ay + cy) // 2) * n1 + (ax + cx) // 2]
                                             or before[((by + cy) // 2) * n1 + (bx + cx) // 2])
                        if kids or rtin._tri_error(ax, ay, bx, by, cx, cy, z, xs, xs, h, w,
                                                   sat_fine, sat_any, True, tol) > tol:
                            want[m] = 1
            np.testing.assert_array_equal(split, want)
        outcomes.add((int(want.sum()) > 0, int(want.sum()) < 3 * nb_x * nb_y))
    assert (True, True) in outcomes  # some triangles split, some kept, at some tolerance


def test_simplified_mask_crop():
    h, w = 80, 80
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (xx - 40) ** 2 + (yy - 40) ** 2 < 35 ** 2
    z = np.where(mask, 10 * np.exp(-((xx - 40) ** 2 + (yy - 40) ** 2) / 400.0), 0)
    z = z.astype(np.float32)
    full = build_solid(z, mask, width_mm=40.0, crop="mask")
    m = relief_mesh(z, mask, width_mm=40.0, crop="mask", simplify_mm=0.05)
    t = _assert_solid(m)
    assert len(m.faces) < 0.6 * len(full.faces)
    np.testing.assert_allclose(t.bounds, _tm(full).bounds, atol=1e-9)  # the cut is kept
    top = _sample_top(m, h, w, 0.5)
    ref = _expected_top(np.where(mask, z, 0), 2.0, 5.0)
    assert np.max(np.abs(top - ref)[mask]) <= 0.05 + 1e-9
    assert np.all(np.isinf(top[~mask]))


def test_map_heights():
    np.testing.assert_allclose(map_heights(np.array([2.0, 4.0]), 1.0, 2.0), [2.0, 3.0])
    np.testing.assert_allclose(map_heights(np.array([-1.0, 1.0]), 1.0, 2.0), [1.0, 3.0])
    np.testing.assert_allclose(map_heights(np.array([0.0, 0.0]), 1.0, 2.0), [1.0, 1.0])


def test_map_heights_into_out_gives_the_same_bits():
    rng = np.random.default_rng(3)
    for z in (rng.normal(size=(7, 9)) * 3.0 + 1.0, np.abs(rng.normal(size=(4, 5))),
              np.zeros((3, 3)), np.zeros((0, 4))):
        if z.size:
            z0, z1 = min(0.0, z.min()), z.max()
            want = 1.5 + 4.0 * (z - z0) / (z1 - z0) if z1 > z0 else np.full(z.shape, 1.5)
        else:
            want = z.copy()
        np.testing.assert_array_equal(map_heights(z, 1.5, 4.0), want)
        out = np.empty(z.shape)
        assert map_heights(z, 1.5, 4.0, out=out) is out
        np.testing.assert_array_equal(out, want)
        zc = z.copy()
        assert map_heights(zc, 1.5, 4.0, out=zc) is zc  # in place
        np.testing.assert_array_equal(zc, want)
    with pytest.raises(ValueError):
        map_heights(np.ones((2, 2)), 1.0, 2.0, out=np.empty((2, 2), np.float32))


def test_checked_heights_leaves_the_callers_heights_alone():
    from nodes.mesh.solid import checked_heights

    rng = np.random.default_rng(4)
    z = rng.normal(size=(6, 8))
    keep = z.copy()
    mask = z > 0
    for m, crop in ((None, "plate"), (mask, "plate"), (mask, "mask")):
        zmm, used, _ = checked_heights(z, m, 10.0, 3.0, 1.0, crop)
        np.testing.assert_array_equal(z, keep)
        zmm32, _, _ = checked_heights(z.astype(np.float32), m, 10.0, 3.0, 1.0, crop)
        np.testing.assert_array_equal(
            zmm32, checked_heights(z.astype(np.float32).astype(np.float64), m, 10.0, 3.0, 1.0,
                                   crop)[0])
        assert used.all() == (crop == "plate")


def test_node_declaration_matches_the_spec():
    spec = mesh_node.spec
    assert spec.type == "mesh"
    assert [p.name for p in spec.inputs] == ["height", "mask"]
    assert spec.input("mask").optional
    defaults = {p.name: p.default for p in spec.params}
    assert defaults == {"width_mm": 100.0, "depth_mm": 5.0, "base_mm": 2.0, "crop": "plate",
                        "simplify_mm": 0.0, "style": "raised", "groove_mm": 0.0,
                        "plate": "rectangle", "corner_mm": 10.0, "margin_mm": 0.0,
                        "rim_mm": 0.0, "rim_height_mm": None}
    m = mesh_node(height=_field(6, 8), mask=None, width_mm=8.0, depth_mm=1.0, base_mm=1.0,
                  crop="plate", simplify_mm=0.0, **_PLAIN_KW, ctx=null_context())
    _assert_solid(m)


def test_crop_mask_without_a_mask_warns_and_uses_the_plate():
    from graph.context import Context

    ctx = Context(quiet=True)
    z = _field(6, 8)
    m = mesh_node(height=z, mask=None, width_mm=8.0, depth_mm=1.0, base_mm=1.0, crop="mask",
                  simplify_mm=0.0, **_PLAIN_KW, ctx=ctx)
    assert ctx.warnings and "mask" in ctx.warnings[0]
    assert _assert_solid(m).bounds[1][:2] == pytest.approx([8.0, 6.0])


@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (5, 1), (2, 2)])
def test_tiny_pictures(shape):
    z = np.arange(np.prod(shape), dtype=np.float32).reshape(shape)
    for crop in ("plate", "mask"):
        for tol in (0.0, 0.1):
            m = relief_mesh(z, np.ones(shape, bool), width_mm=10.0, crop=crop, simplify_mm=tol)
            t = _assert_solid(m)
            assert t.bounds[1][0] == pytest.approx(10.0)
            assert t.bounds[1][1] == pytest.approx(10.0 * shape[0] / shape[1])


def test_cut_solid_is_deterministic_and_its_bottom_has_no_inner_vertices():
    h, w = 40, 50
    yy, xx = np.mgrid[0:h, 0:w]
    mask = ((xx - 25) ** 2 + (yy - 20) ** 2 < 18 ** 2) & ~((xx - 25) ** 2 + (yy - 20) ** 2 < 5 ** 2)
    z = _field(h, w)
    for tol in (0.0, 0.05):
        a = relief_mesh(z, mask, width_mm=50.0, crop="mask", simplify_mm=tol)
        b = relief_mesh(z, mask, width_mm=50.0, crop="mask", simplify_mm=tol)
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
        t = _assert_solid(a)
        assert t.volume > 0
        bottom = a.faces[np.all(a.vertices[a.faces][:, :, 2] == 0, axis=1)]
        # every bottom vertex is on a wall: the bottom is the outline polygon, triangulated
        on_wall = np.zeros(len(a.vertices), bool)
        walls = a.faces[(a.vertices[a.faces][:, :, 2] > 0).any(1)
                        & (a.vertices[a.faces][:, :, 2] == 0).any(1)]
        on_wall[walls.ravel()] = True
        assert on_wall[bottom.ravel()].all()
        outline = len(np.unique(bottom))
        assert len(bottom) == outline  # n points in 2 loops (one hole): n + 2*1 - 2 triangles


@pytest.mark.parametrize("name, value", [("width_mm", 1e30), ("width_mm", 200000.0),
                                         ("width_mm", 0.01), ("depth_mm", 1e30),
                                         ("depth_mm", -1.0), ("base_mm", 1e30),
                                         ("base_mm", 0.0), ("simplify_mm", 1e30)])
def test_sizes_out_of_sane_ranges_are_refused(tmp_path, name, value):
    """1e30 mm used to write a broken STL: sizes are bounded by the declaration (found while
    planning) and by the function itself."""
    from tests.nodes._plan import assert_refused

    assert_refused(tmp_path, "  s: {type: sample, params: {size: 32}}\n"
                   f"  m: {{type: mesh, in: {{height: s.height}}, params: {{{name}: {value}}}}}\n",
                   "node 'm'", f"params.{name}", "out of range")
    if name != "simplify_mm":
        kw = {name: value}
        with pytest.raises(InputDataError) as e:
            relief_mesh(_field(6, 8), **kw)
        assert e.value.field == name


def test_largest_sizes_still_make_a_solid_and_tall_pictures_are_bounded():
    m = relief_mesh(_field(6, 8), width_mm=100000.0, depth_mm=100000.0, base_mm=100000.0)
    b = _assert_solid(m).bounds
    assert b[1][0] == pytest.approx(100000.0) and b[1][2] == pytest.approx(200000.0)
    with pytest.raises(InputDataError) as e:   # Y = 1e5 * 10 / 2 mm
        relief_mesh(np.ones((10, 2), np.float32), width_mm=100000.0)
    assert e.value.field == "width_mm" and "tall" in str(e.value)


def test_empty_mask_or_flat_height_on_a_plate_warns():
    from graph.context import Context
    from nodes.mesh import mesh_node

    ctx = Context(quiet=True)
    z = np.zeros((6, 8), np.float32)
    mesh_node(z + 1.0, np.zeros((6, 8), bool), 10.0, 2.0, 1.0, "plate", 0.0, *_PLAIN, ctx)
    assert ctx.warnings and "mask is empty" in ctx.warnings[-1]
    mesh_node(z, None, 10.0, 2.0, 1.0, "plate", 0.0, *_PLAIN, ctx)
    assert "flat" in ctx.warnings[-1]
    n = len(ctx.warnings)
    z[2, 3] = 1.0
    mesh_node(z, None, 10.0, 2.0, 1.0, "plate", 0.0, *_PLAIN, ctx)
    assert len(ctx.warnings) == n  # a real relief: no warning


def test_importing_the_mesh_package_loads_no_heavy_library():
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys, nodes.mesh, nodes.mesh.node\n"
            "print(sorted(m for m in ('numba', 'manifold3d', 'scipy', 'trimesh', 'cv2')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parents[2],
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_cell_cases_match_the_corner_flags():
    # each cell's marching-squares case: bit 0 its bottom-left corner (the row below), then
    # counter-clockwise; whole cells are case 15, cut cells any other but 0
    from nodes.mesh.grid import cell_cases

    rng = np.random.default_rng(4)
    for shape in [(2, 2), (3, 7), (40, 33)]:
        inside = rng.random(shape) < 0.6
        case, full, partial = cell_cases(inside)
        want = (inside[1:, :-1] * 1 + inside[1:, 1:] * 2 + inside[:-1, 1:] * 4
                + inside[:-1, :-1] * 8)
        assert np.array_equal(case, want)
        assert np.array_equal(full, want == 15)
        assert np.array_equal(partial, (want > 0) & (want < 15))


def test_a_solve_and_a_mask_cut_solid_import_no_scipy_ndimage():
    # a late change in a new process (the solve, the solid cut along the mask) pays for
    # importing what these steps use: the labelling of the mask's regions is OpenCV's
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys, numpy as np\n"
            "from nodes.solve import screened_poisson\n"
            "from nodes.mesh import relief_mesh\n"
            "m = np.zeros((40, 50), bool); m[5:20, 5:20] = True; m[25:35, 30:45] = True\n"
            "g = np.zeros((40, 50, 2)); g[..., 0] = 0.1\n"
            "z = screened_poisson(g, m, None, 0.3, 'free').astype(np.float32)\n"
            "s = relief_mesh(z, m, crop='mask')\n"
            "print(len(s.faces) > 0, 'scipy.ndimage' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parents[2],
                         capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False"]


def test_relief_mesh_defaults_are_the_nodes_declared_defaults():
    """Calling relief_mesh with only the heights makes what a recipe leaving every param out
    makes."""
    import inspect

    declared = {p.name: p.default for p in mesh_node.spec.params}
    sig = inspect.signature(relief_mesh).parameters
    assert {k: sig[k].default for k in declared} == declared


def test_sunken_without_a_foreground_warns():
    from graph.context import Context

    z = _field(6, 8)
    kw = dict(_PLAIN_KW, style="sunken")
    for mask in (None, np.zeros((6, 8), bool)):
        ctx = Context(quiet=True)
        mesh_node(z, mask, 10.0, 2.0, 1.0, "plate", 0.0, *kw.values(), ctx)
        assert any("style: sunken without a foreground" in w for w in ctx.warnings)
    ctx = Context(quiet=True)
    mask = np.zeros((6, 8), bool)
    mask[2:4, 3:6] = True
    mesh_node(z, mask, 10.0, 2.0, 1.0, "plate", 0.0, *kw.values(), ctx)
    assert not any("sunken" in w for w in ctx.warnings)


def test_an_adaptive_plate_missing_a_grid_corner_is_refused_as_a_program_error(monkeypatch):
    """The grid's four corners are always vertices of the adaptive top (the ledge and walls
    are built from them): a triangulation without one is the program's error, raised as such
    rather than made into a broken plate."""
    from nodes.mesh import rtin

    real = rtin._clip_to_grid

    def losing_a_corner(out, X, Y, z, faces, zright, zbottom):
        m = real(out, X, Y, z, faces, zright, zbottom)
        keep = ~(faces[:m] == 0).any(1)  # the triangles at the grid's first corner
        k = int(keep.sum())
        faces[:k] = faces[:m][keep]
        return k

    monkeypatch.setattr(rtin, "_clip_to_grid", losing_a_corner)
    with pytest.raises(AssertionError, match="a corner of the grid is no vertex of the plate"):
        relief_mesh(_field(9, 12), width_mm=12.0, simplify_mm=0.05)


def test_smallest_sizes_are_accepted_and_just_below_them_refused():
    """The function's own bounds are the declaration's (docs/nodes.md): width_mm >= 0.1,
    depth_mm >= 0 (a flat plate), base_mm >= 0.001."""
    from nodes.mesh.solid import MIN_BASE_MM, MIN_WIDTH_MM

    assert (MIN_WIDTH_MM, MIN_BASE_MM) == (0.1, 0.001)
    z = _field(6, 8)
    low = dict(width_mm=0.1, depth_mm=0.0, base_mm=0.001)
    m = relief_mesh(z, **low)
    b = _tm(m).bounds
    assert b[1][0] == pytest.approx(0.1) and b[1][2] == pytest.approx(0.001)
    spec = {p.name: p for p in mesh_node.spec.params}
    for name, value in low.items():
        assert spec[name].ge == value
        with pytest.raises(InputDataError) as e:
            relief_mesh(z, **dict(low, **{name: value - 1e-4 if value else -1e-9}))
        assert e.value.field == name


@pytest.mark.parametrize("shape", [(2, 40), (40, 2), (3, 40), (9, 17)])
def test_a_flat_picture_simplified_keeps_few_triangles_down_to_two_samples_a_side(shape):
    """A flat top needs few triangles (its outline's ledge and walls remain): from two samples
    a side up, a simplified flat plate keeps at most a third of the full one's triangles, and
    stays a solid of the same box."""
    z = np.zeros(shape, np.float32)
    full = relief_mesh(z, width_mm=40.0)
    simple = relief_mesh(z, width_mm=40.0, simplify_mm=0.1)
    assert len(simple.faces) <= len(full.faces) / 3
    t = _assert_solid(simple)
    np.testing.assert_allclose(t.bounds, _tm(full).bounds, atol=1e-9)
    assert t.volume == pytest.approx(_tm(full).volume, rel=1e-9)
