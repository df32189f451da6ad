"""Operators, detail tuning, transfer, selection, regional edits and normals from heights."""

from __future__ import annotations

import numpy as np
import pytest

from graph.errors import InputDataError, ParamError
from nodes import normal_ops as ops
from nodes.normal_ops import (edit_region, height_to_normals, ominus, oplus, region_mask, select,
                              transfer_patch, tune_detail)

Z = np.array([0.0, 0.0, 1.0])


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_units(rng, n, min_z=-1.0):
    v = unit(rng.normal(size=(n, 3)))
    while True:
        bad = v[:, 2] < min_z
        if not bad.any():
            return v
        v[bad] = unit(rng.normal(size=(bad.sum(), 3)))


def rnm(d, b):
    """Reoriented normal mapping (Barre-Brisebois and Hill): the closed form of d (+) b."""
    t = b + Z
    u = d * np.array([-1.0, -1.0, 1.0])
    r = t * (np.sum(t * u, axis=-1) / t[:, 2])[:, None] - u
    return unit(r)


def angle(a, b):
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


# ------------------------------------------------------------------------------ operators

def test_oplus_matches_reoriented_normal_mapping():
    rng = np.random.default_rng(1)
    b = random_units(rng, 5000, min_z=-0.95)
    d = random_units(rng, 5000)  # any direction, nz <= 0 included
    got = oplus(d.astype(np.float32), b.astype(np.float32))
    assert got.dtype == np.float32
    assert angle(got, rnm(d, b)).max() < 1e-5


def test_ominus_is_the_inverse():
    rng = np.random.default_rng(2)
    b = random_units(rng, 5000)
    a = random_units(rng, 5000)
    # near-antiparallel and exactly antiparallel bases too
    b[:3] = [(0, 0, -1), unit((1e-5, 0, -1)), unit((0, -3e-4, -1))]
    back = oplus(ominus(a, b), b)
    assert angle(back, a).max() < 1e-5
    again = ominus(oplus(a, b), b)
    assert angle(again, a).max() < 1e-5
    # a (-) a = z0 and z0 (+) b = b
    assert angle(ominus(b, b), np.broadcast_to(Z, b.shape)).max() < 1e-5
    assert angle(oplus(np.broadcast_to(Z, b.shape), b), b).max() < 1e-5


def test_ominus_closed_form_is_rnm_inverse():
    # a (-) b is the detail d with rnm(d, b) = a
    rng = np.random.default_rng(3)
    b = random_units(rng, 2000, min_z=-0.9)
    a = random_units(rng, 2000)
    d = ominus(a, b).astype(np.float64)
    assert angle(rnm(d, b), a).max() < 1e-5


def test_rotation_axis_is_b_cross_z():
    # a vector along the axis b x z0 is unchanged; b itself goes to z0
    b = unit(np.array([[0.3, -0.4, 0.5]]))
    axis = unit(np.cross(b, Z))
    assert angle(ominus(axis, b), axis).max() < 1e-6
    assert angle(ominus(b, b), Z[None]).max() < 1e-6


def test_zero_operands_and_extremes():
    rng = np.random.default_rng(4)
    a = random_units(rng, 10)
    zero = np.zeros_like(a)
    for f in (ominus, oplus):
        assert np.all(f(a, zero) == 0) and np.all(f(zero, a) == 0)
    # b antiparallel to z0: the rotation by pi about x, no NaN
    minus_z = np.broadcast_to(-Z, a.shape)
    out = ominus(a, minus_z)
    assert np.allclose(out, a * [1, -1, -1], atol=1e-6)
    assert np.allclose(oplus(out, minus_z), a, atol=1e-6)
    # grazing and back-facing normals, tiny and huge lengths, whole images
    img = np.zeros((4, 5, 3), np.float32)
    img[0, :] = (1, 0, 0)
    img[1, :] = (0, -1, 0)
    img[2, :] = (0.2, 0.3, -0.9)
    img[3, :] = (1e30, 0, 1e30)
    img[3, 0] = (1e-9, 0, 0)  # shorter than the background threshold: background
    for f in (ominus, oplus):
        for x, y in ((img, img[::-1]), (img[::-1], img)):
            r = f(x, y)
            assert np.isfinite(r).all()
            length = np.linalg.norm(r, axis=-1)
            fg = (np.linalg.norm(x.astype(np.float64), axis=-1) > 1e-3) & \
                (np.linalg.norm(y.astype(np.float64), axis=-1) > 1e-3)
            assert np.allclose(length[fg], 1, atol=1e-5) and np.all(length[~fg] == 0)


# ------------------------------------------------------------------------------ tune_detail

def detail_image(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                     np.cos(theta)], axis=-1).astype(np.float32)


@pytest.mark.parametrize("beta,gamma", [(1.0, 0.5), (0.5, 2.0), (1.5, 1.0), (1.0, 1.0)])
def test_tune_detail_theta_mapping_and_azimuth(beta, gamma):
    rng = np.random.default_rng(5)
    theta = rng.uniform(0, 0.8, (20, 30))
    theta[0, 0] = 0.9  # theta_m
    phi = rng.uniform(-np.pi, np.pi, (20, 30))
    d = detail_image(theta, phi)
    d[5:8, 5:8] = 0  # background
    fg = np.linalg.norm(d, axis=-1) > 0
    out = tune_detail(d, beta, gamma).astype(np.float64)
    tm = 0.9
    want = beta * tm * (theta / tm) ** gamma
    got_theta = np.arctan2(np.hypot(out[..., 0], out[..., 1]), out[..., 2])
    assert np.abs(got_theta - want)[fg].max() < 1e-5
    got_phi = np.arctan2(out[..., 1], out[..., 0])
    dphi = np.angle(np.exp(1j * (got_phi - phi)))
    assert np.abs(dphi)[fg & (theta > 1e-3)].max() < 1e-4
    assert np.all(out[~fg] == 0)


def test_tune_detail_explicit_theta_max_and_clamp():
    theta = np.array([[0.1, 0.4, 1.2, 0.0]])
    phi = np.array([[0.3, -2.0, 1.0, 0.0]])
    d = detail_image(theta, phi)
    out = tune_detail(d, beta=1.0, gamma=2.0, theta_max=0.4).astype(np.float64)
    got = np.arctan2(np.hypot(out[..., 0], out[..., 1]), out[..., 2])
    assert np.allclose(got, np.minimum(0.4 * (theta / 0.4) ** 2, np.pi), atol=1e-5)
    # theta' clamped to pi: a big gain turns the normal to -z0, no NaN
    out = tune_detail(d, beta=10.0, gamma=1.0)
    assert np.isfinite(out).all()
    assert np.allclose(out[0, 2], (0, 0, -1), atol=1e-5)
    # flat detail (theta_m = 0) is returned unchanged
    flat = detail_image(np.zeros((3, 3)), np.zeros((3, 3)))
    assert np.allclose(tune_detail(flat, 2.0, 0.5), flat)


# ------------------------------------------------------------------------------ transfer

def dome(h, w, cx, cy, r):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = (xx - cx) / r, -(yy - cy) / r
    rho2 = x * x + y * y
    n = np.stack([x, y, np.sqrt(np.clip(1 - rho2, 0, 1))], -1)
    n[rho2 >= 1] = 0
    return n.astype(np.float32)


def bumpy_detail(h, w, seed=6):
    rng = np.random.default_rng(seed)
    v = rng.normal(0, 0.3, (h, w, 3))
    v[..., 2] = 1
    return unit(v).astype(np.float32)


def test_transfer_inside_and_outside_the_target():
    base = dome(60, 80, 40, 30, 28)
    detail = bumpy_detail(60, 80)
    out = transfer_patch(base, detail, None, source=[5, 10, 20, 15], target=[30, 20])
    inside = np.zeros((60, 80), bool)
    inside[20:35, 30:50] = True
    want = oplus(detail[10:25, 5:25], base[20:35, 30:50])
    assert angle(out[inside].reshape(15, 20, 3), want).max() < 1e-6
    assert np.array_equal(out[~inside], base[~inside])
    # where the base is background, the transferred patch stays background
    assert np.all(out[np.linalg.norm(base, axis=-1) == 0] == 0)


def test_transfer_with_patch_mask_and_overlay():
    base = dome(40, 40, 20, 20, 19)
    detail = bumpy_detail(40, 40)
    pm = np.zeros((40, 40), bool)
    pm[0:10, 0:5] = True  # only the left half of the 10 x 10 source patch
    out = transfer_patch(base, detail, pm, source=[0, 0, 10, 10], target=[15, 15])
    assert angle(out[15:25, 15:20], oplus(detail[0:10, 0:5], base[15:25, 15:20])).max() < 1e-6
    assert np.array_equal(out[15:25, 20:25], base[15:25, 20:25])
    ov = transfer_patch(base, detail, None, source=[0, 0, 10, 10], target=[15, 15],
                        mode="overlay")
    assert np.allclose(ov[15:25, 15:25], detail[0:10, 0:10], atol=1e-6)
    outside = np.ones((40, 40), bool)
    outside[15:25, 15:25] = False
    assert np.array_equal(ov[outside], base[outside])
    # the two modes differ: overlay ignores the base's orientation
    assert angle(ov[15:25, 15:25], out[15:25, 15:25]).max() > 0.05


def test_transfer_clipping_and_errors():
    base = _tilted_base(30, 30)  # foreground where the patch lands: the check can fail
    detail = bumpy_detail(30, 30)
    out = transfer_patch(base, detail, None, source=[0, 0, 10, 10], target=[25, -5])
    assert angle(out[0:5, 25:30], oplus(detail[5:10, 0:5], base[0:5, 25:30])).max() < 1e-6
    assert angle(out[0:5, 25:30], base[0:5, 25:30]).min() > 1e-3
    with pytest.raises(InputDataError):
        transfer_patch(base, detail, None, source=[25, 25, 10, 10])
    with pytest.raises(InputDataError):
        transfer_patch(base, detail, None, source=[0, 0, 5, 5], target=[40, 0])


# ------------------------------------------------------------------------------ select

def test_select_hard_and_feathered():
    a = np.broadcast_to(unit([0.5, 0.0, 1.0]), (40, 60, 3)).astype(np.float32).copy()
    b = np.broadcast_to(unit([-0.5, 0.2, 1.0]), (40, 60, 3)).astype(np.float32).copy()
    b[:, 55:] = 0  # background in b, on the right
    mask = np.zeros((40, 60), bool)
    mask[:, :30] = True
    hard = select(a, b, mask)
    assert np.array_equal(hard[mask], a[mask])
    assert np.array_equal(hard[~mask], b[~mask])
    soft = select(a, b, mask, feather=3.0)
    assert np.allclose(soft[:, :18], a[:, :18], atol=1e-6)  # > 4 sigma inside
    assert np.allclose(soft[:, 42:], b[:, 42:], atol=1e-6)
    ab = angle(a[0, 0], b[0, 0])
    ta, tb = angle(soft[0], a[0]), angle(soft[0], b[0])
    mid = slice(27, 33)
    assert np.all(ta[mid] > 1e-3) and np.all(tb[mid] > 1e-3)
    assert np.all(ta[mid] + tb[mid] < ab + 1e-6)  # between a and b
    assert np.all(np.diff(ta[20:40]) >= -1e-7)  # moves monotonically from a toward b
    assert np.all(soft[:, 55:] == 0)


# ------------------------------------------------------------------------------ edit_region

def test_edit_region_flatten_and_smooth():
    n = dome(50, 50, 25, 25, 24)
    mask = np.zeros((50, 50), bool)
    mask[10:40, 10:25] = True
    flat = edit_region(n, mask, op="flatten", strength=1.0, blend=0.0)
    fg = np.linalg.norm(n, axis=-1) > 0
    assert np.allclose(flat[mask & fg], (0, 0, 1), atol=1e-6)
    assert np.array_equal(flat[~mask], n[~mask])
    half = edit_region(n, mask, op="flatten", strength=0.5, blend=0.0)
    th = np.arccos(np.clip(n[..., 2], -1, 1))
    assert np.allclose(np.arccos(np.clip(half[..., 2], -1, 1))[mask & fg],
                       0.5 * th[mask & fg], atol=1e-3)
    bumpy = oplus(bumpy_detail(50, 50), n)
    sm = edit_region(bumpy, mask, op="smooth", sigma=3.0, blend=2.0)
    far = np.ones((50, 50), bool)
    far[2:48, 2:33] = False
    assert np.array_equal(sm[far], bumpy[far])  # far from the region: untouched
    core = np.zeros((50, 50), bool)
    core[16:34, 16:20] = True
    # inside: smoother (closer to the underlying dome) than the input
    assert angle(sm[core], n[core]).mean() < 0.5 * angle(bumpy[core], n[core]).mean()
    # region rectangle, no mask
    rect = edit_region(n, None, op="flatten", region=[10, 10, 15, 30], blend=0.0)
    assert np.array_equal(rect, flat)
    with pytest.raises(InputDataError):
        edit_region(n, np.zeros((50, 50), bool))
    inv = ops.edit_region_node.spec.call(normals=n, mask=mask, op="flatten", sigma=8.0, strength=1.0, blend=0.0,
                               sigma_s=0.9, region=None, invert=True)
    assert np.array_equal(inv[mask], n[mask])


def test_normals_without_azimuth_stay_unit():
    """n = (0, 0, -1) (theta = pi, no azimuth) must stay a foreground unit vector in every
    operation that turns or mixes normals; it turns through +x."""
    n = np.zeros((4, 4, 3), np.float32)
    n[..., 2] = -1.0
    n[0, 0] = 0.0  # one background pixel
    fg = np.ones((4, 4), bool)
    fg[0, 0] = False
    mask = np.ones((4, 4), bool)
    for s in (0.25, 0.5, 1.0):
        out = edit_region(n, mask, op="flatten", strength=s, blend=0.0)
        assert np.allclose(np.linalg.norm(out[fg], axis=-1), 1.0, atol=1e-6)
        assert np.array_equal(out[~fg], np.zeros((1, 3)))
        # angle from z0 is pi (1 - s), in the x-z plane
        want = np.array([np.sin(np.pi * (1 - s)), 0.0, np.cos(np.pi * (1 - s))])
        assert np.allclose(out[fg], want, atol=1e-6)
    # tune_detail with theta = pi, scaled down to pi / 2
    t = tune_detail(n, beta=0.5, gamma=1.0, theta_max=np.pi)
    assert np.allclose(t[fg], (1, 0, 0), atol=1e-6)
    assert np.allclose(tune_detail(n, beta=0.25)[fg],
                       (np.sin(np.pi / 4), 0, np.cos(np.pi / 4)), atol=1e-6)
    # select feathered between two opposite normals: the sum is zero where w = 1/2
    a = np.zeros((1, 8, 3), np.float32)
    a[..., 2] = 1.0
    b = -a
    m = np.zeros((1, 8), bool)
    m[:, :4] = True
    sel = select(a, b, m, feather=2.0)
    assert np.allclose(np.linalg.norm(sel, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.isfinite(sel))


def test_edit_region_smooth_keeps_a_cancelled_normal(monkeypatch):
    """Where the filtered sum cancels to zero, the pixel keeps its own normal."""

    n = dome(20, 20, 10, 10, 9)
    fg = np.linalg.norm(n, axis=-1) > 0
    monkeypatch.setattr(ops, "bilateral_filter", lambda u, *a, **k: np.zeros_like(u))
    out = edit_region(n, np.ones((20, 20), bool), op="smooth", sigma=2.0, blend=0.0)
    assert np.allclose(np.linalg.norm(out[fg], axis=-1), 1.0, atol=1e-6)
    assert np.allclose(out[fg], n[fg], atol=1e-6)
    assert np.array_equal(out[~fg], n[~fg])


# ------------------------------------------------------------------------------ heights

def test_height_to_normals_analytic_quadratic():
    h, w = 40, 50
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = cols, -rows  # y up, toward row 0
    z = 0.02 * x * x - 0.01 * x * y + 0.03 * y * y + 0.5 * x - 0.25 * y
    n = height_to_normals(z.astype(np.float32))
    # central differences are exact for a quadratic
    gx = 0.04 * x - 0.01 * y + 0.5
    gy = -0.01 * x + 0.06 * y - 0.25
    want = unit(np.stack([-gx, -gy, np.ones_like(z)], -1))
    inner = np.s_[1:-1, 1:-1]
    assert angle(n[inner], want[inner]).max() < 1e-4
    # border: one-sided differences, still finite unit vectors
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)


def test_height_to_normals_mask_and_plane():
    rows, cols = np.mgrid[0:20, 0:20].astype(np.float64)
    z = 2.0 * cols + 3.0 * (-rows)  # dz/dx = 2, dz/dy = 3
    mask = np.zeros((20, 20), bool)
    mask[5:15, 5:15] = True
    z[~mask] = 1e6  # garbage outside must not leak in
    n = height_to_normals(z.astype(np.float32), mask)
    want = unit([-2.0, -3.0, 1.0])
    assert angle(n[mask], np.broadcast_to(want, (mask.sum(), 3))).max() < 1e-5
    assert np.all(n[~mask] == 0)
    z2 = z.copy()
    z2[7, 7] = np.nan
    n2 = height_to_normals(z2.astype(np.float32), mask)
    assert np.isfinite(n2).all() and np.all(n2[7, 7] == 0)


def test_nodes_are_declared():
    for f, name in ((ops.subtract_node, "subtract"), (ops.compose_node, "compose"),
                    (ops.tune_detail_node, "tune_detail"),
                    (ops.transfer_patch_node, "transfer_patch"),
                    (ops.edit_region_node, "edit_region"), (ops.select_node, "select"),
                    (ops.height_to_normals_node, "height_to_normals")):
        assert f.spec.type == name and f.spec.version == "1"
    assert ops.edit_region_node.spec.input("mask").optional


def test_edit_region_smooth_equals_the_filter_inside():
    # with a hard border, pixels inside the region are exactly the bilateral filter of the whole
    # image (the node only filters the region's neighbourhood)
    from nodes.bilateral import bilateral_filter

    n = oplus(bumpy_detail(60, 70, seed=9), dome(60, 70, 35, 30, 29))
    mask = np.zeros((60, 70), bool)
    mask[30:50, 40:60] = True
    out = edit_region(n, mask, op="smooth", sigma=2.0, blend=0.0)
    full = bilateral_filter(n, 2.0, 0.9)
    fg = mask & (np.linalg.norm(n, axis=-1) > 0)
    assert angle(out[fg], full[fg]).max() < 1e-5
    assert np.array_equal(out[~mask], n[~mask])


def test_rectangles_refused_while_planning(tmp_path):
    from tests.nodes._plan import assert_refused, plan_error

    src = "  s: {type: sample, params: {size: 32}}\n"
    tp = "  t: {type: transfer_patch, in: {base: s.normals, detail: s.normals}, "
    for bad in ("[0, 0, 0, 5]", "[0, 0, 5, -1]", "[-1, 0, 5, 5]", "[0, -3, 5, 5]"):
        assert_refused(tmp_path, src + tp + f"params: {{source: {bad}}}}}\n",
                       "node 't'", "params.source")
    assert_refused(tmp_path, src + tp + "params: {source: [0, 0, 5]}}\n", "params.source")
    assert plan_error(tmp_path, src + tp + "params: {source: [0, 0, 5, 5], "
                      "target: [-2, -2]}}\n") is None
    er = "  e: {type: edit_region, in: {normals: s.normals}, "
    assert_refused(tmp_path, src + er + "params: {region: [0, 0, 0, 4]}}\n", "params.region")
    assert plan_error(tmp_path, src + er + "params: {region: [-4, -4, 10, 10]}}\n") is None


def _tilted_base(h, w, seed=11):
    """Foreground everywhere, no two neighbours alike: every pixel shows what was planted."""
    rng = np.random.default_rng(seed)
    v = rng.normal(0, 0.2, (h, w, 3))
    v[..., 2] = 1
    v[..., 0] += 0.4
    return unit(v).astype(np.float32)


@pytest.mark.parametrize("target, src_rows, src_cols, dst_rows, dst_cols", [
    ([25, -5], (5, 10), (0, 5), (0, 5), (25, 30)),      # past the top and the right edge
    ([-3, -4], (4, 10), (3, 10), (0, 6), (0, 7)),       # past the left and the top edge
    ([-6, 24], (0, 6), (6, 10), (24, 30), (0, 4)),      # past the left and the bottom edge
    ([22, 26], (0, 4), (0, 8), (26, 30), (22, 30)),     # past the bottom and the right edge
])
def test_transfer_clips_the_patch_at_every_edge(target, src_rows, src_cols, dst_rows, dst_cols):
    """Only the part of the patch inside the base is planted, at the right offset; every other
    pixel of the base is kept as it was."""
    base = _tilted_base(30, 30)
    detail = bumpy_detail(30, 30)
    out = transfer_patch(base, detail, None, source=[0, 0, 10, 10], target=target)
    dst = np.s_[dst_rows[0]:dst_rows[1], dst_cols[0]:dst_cols[1]]
    src = np.s_[src_rows[0]:src_rows[1], src_cols[0]:src_cols[1]]
    planted = oplus(detail[src], base[dst])
    assert angle(out[dst], planted).max() < 1e-6
    assert angle(out[dst], base[dst]).min() > 1e-3  # something was planted on every pixel
    rest = np.ones((30, 30), bool)
    rest[dst] = False
    assert np.array_equal(out[rest], base[rest])
    over = transfer_patch(base, detail, None, source=[0, 0, 10, 10], target=target,
                          mode="overlay")
    assert angle(over[dst], detail[src]).max() < 1e-6
    assert np.array_equal(over[rest], base[rest])


@pytest.mark.parametrize("region", [[100, 0, 5, 5], [0, 100, 5, 5], [-10, 0, 5, 5],
                                    [0, -10, 5, 10], [10, 2, 3, 3], [2, 10, 3, 3]])
def test_a_region_that_misses_the_image_on_one_axis_is_refused(region):
    with pytest.raises(InputDataError) as e:
        region_mask((10, 10), None, region)
    assert e.value.field == "region" and "does not overlap" in e.value.message


def test_a_region_is_clipped_and_intersected_with_the_mask():
    m = region_mask((10, 12), None, [-2, -3, 5, 6])
    expect = np.zeros((10, 12), bool)
    expect[0:3, 0:3] = True
    assert np.array_equal(m, expect)
    m = region_mask((10, 12), None, [9, 8, 5, 5])
    expect = np.zeros((10, 12), bool)
    expect[8:10, 9:12] = True
    assert np.array_equal(m, expect)
    mask = np.zeros((10, 12), bool)
    mask[:, 10:] = True
    both = region_mask((10, 12), mask, [9, 8, 5, 5])
    expect[:, 9] = False
    assert np.array_equal(both, expect)
    assert not mask[:, 9].any() and mask[:, 10:].all()  # the input mask is not changed
    assert region_mask((4, 5)).all() and region_mask((4, 5)).shape == (4, 5)


def test_tune_detail_defaults_keep_the_detail():
    """beta = gamma = 1 and theta_m the image's own maximum: theta' = theta, every normal kept."""
    d = bumpy_detail(12, 14)
    np.testing.assert_allclose(tune_detail(d), d, atol=2e-6)
    from tests.nodes._run import run_node

    np.testing.assert_allclose(run_node("tune_detail", {"detail": d})["detail"], d, atol=2e-6)


def test_transfer_and_select_through_their_declarations():
    """Declared defaults: the whole detail image at the base's top-left corner, planted with
    (+); select without feather is the hard choice."""
    from tests.nodes._run import run_node

    base = _tilted_base(20, 24)
    detail = bumpy_detail(20, 24)
    out = run_node("transfer_patch", {"base": base, "detail": detail})["normals"]
    assert angle(out, oplus(detail, base)).max() < 1e-6
    small = bumpy_detail(8, 10)
    part = transfer_patch(base, small)  # source None = all of it, at [0, 0]
    assert angle(part[:8, :10], oplus(small, base[:8, :10])).max() < 1e-6
    assert np.array_equal(part[8:], base[8:]) and np.array_equal(part[:, 10:], base[:, 10:])
    with pytest.raises(ValueError, match="unknown mode"):
        transfer_patch(base, detail, mode="paste")
    mask = np.zeros((20, 24), bool)
    mask[:, :12] = True
    other = _tilted_base(20, 24, seed=12)
    sel = run_node("select", {"a": base, "b": other, "mask": mask})["normals"]
    assert np.array_equal(sel[:, :12], base[:, :12]) and np.array_equal(sel[:, 12:],
                                                                       other[:, 12:])


@pytest.mark.parametrize("node, field, rect", [
    ("edit_region", "region", [0, 0, 5, 0]), ("edit_region", "region", [0, 0, 0, 5]),
    ("transfer_patch", "source", [0, 0, 4, 0]), ("transfer_patch", "source", [0, 0, 0, 4]),
    ("transfer_patch", "source", [-1, 0, 4, 4]), ("transfer_patch", "source", [0, -1, 4, 4]),
])
def test_rectangles_without_area_are_refused_while_planning(tmp_path, node, field, rect):
    from tests.nodes._plan import assert_refused, plan_error

    src = "  s: {type: sample, params: {name: torus, size: 32}}\n"
    wires = "{normals: s}" if node == "edit_region" else "{base: s, detail: s}"
    assert_refused(tmp_path, src + f"  e: {{type: {node}, in: {wires}, params: "
                   f"{{{field}: {rect}}}}}\n", "node 'e'", f"params.{field}")
    ok = [0, 0, 4, 4]
    assert plan_error(tmp_path, src + f"  e: {{type: {node}, in: {wires}, params: "
                      f"{{{field}: {ok}}}}}\n") is None


@pytest.mark.parametrize("node, name, ok, bad", [
    ("tune_detail", "beta", [0.0, 1.0, 100.0], [-1e-9, 100.0 + 1e-9]),
    ("tune_detail", "gamma", [0.01, 1.0, 100.0], [0.01 - 1e-9, 0.0, 100.0 + 1e-9]),
    ("tune_detail", "theta_max", [0.0, np.pi], [-1e-9, np.pi + 1e-9]),
    ("edit_region", "sigma", [1e-9, 8.0, 500.0], [0.0, 500.0 + 1e-9]),
    ("edit_region", "strength", [0.0, 1.0], [-1e-9, 1.0 + 1e-9]),
    ("edit_region", "blend", [0.0, 1000.0], [-1e-9, 1000.0 + 1e-9]),
    ("edit_region", "sigma_s", [0.01, 100.0], [0.01 - 1e-9, 100.0 + 1e-9]),
    ("edit_region", "region", [None, [-10**6, -10**6, 10**6, 10**6]],
     [[0, 0, 10**6 + 1, 1], [-10**6 - 1, 0, 1, 1], [0, 0, 1]]),
    ("transfer_patch", "source", [None, [0, 0, 10**6, 10**6]], [[0, 0, 10**6 + 1, 1]]),
    ("transfer_patch", "target", [[-10**6, 10**6], [0, 0]], [[10**6 + 1, 0], [0, 0, 0]]),
    ("select", "feather", [0.0, 1000.0], [-1e-9, 1000.0 + 1e-9]),
])
def test_declared_bounds_at_their_edges(node, name, ok, bad):
    from graph.registry import default_registry

    decl = default_registry().get(node).param(name)
    for v in ok:
        assert decl.check(v) == v
    for v in bad:
        with pytest.raises(ParamError):
            decl.check(v)


def test_declared_defaults_of_the_edits():
    from graph.registry import default_registry

    reg = default_registry()
    want = {"tune_detail": {"beta": 1.0, "gamma": 1.0, "theta_max": 0.0},
            "edit_region": {"op": "smooth", "sigma": 8.0, "strength": 1.0, "blend": 4.0,
                            "sigma_s": 0.9, "region": None, "invert": False},
            "transfer_patch": {"source": None, "target": [0, 0], "mode": "transfer"},
            "select": {"feather": 0.0}}
    for node, defaults in want.items():
        assert {p.name: p.default for p in reg.get(node).params} == defaults, node
    # the plain functions' defaults are the declarations'
    import inspect

    for fn, node in ((ops.edit_region, "edit_region"), (ops.tune_detail, "tune_detail"),
                     (ops.select, "select")):
        sig = inspect.signature(fn).parameters
        for name, value in want[node].items():
            if name in sig:
                assert sig[name].default == value, (node, name)
