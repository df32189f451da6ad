"""Tests of nodes/photo.py: photograph -> detail normals, sketch, base normals from strokes.

The relief chain is checked with small helpers written here (rotation operators by Rodrigues'
formula, the gradient of docs/conventions.md, a sparse least-squares integration with z = 0
outside the image),
independent of the project's own compose/gradient/solve.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.ndimage as ndi
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from graph.context import Context, null_context
from graph.errors import InputDataError
from nodes import photo
from nodes.photo import (SAMPLE_IMAGES, gvf, gvf_step_size, image_derivatives, image_to_normals,
                         sample_image, sketch, sketch_to_base)

# ----------------------------------------------------------------------------------------------
# independent helpers


def spec_gradient(n, alpha=1.0):
    """docs/nodes.md: g = -(nx, ny) * nz^alpha."""
    nz = np.clip(n[..., 2], 1e-6, None)
    return -n[..., :2] * (nz ** alpha)[..., None]


def integrate(g):
    """Least squares min sum |grad z - g|^2 with forward differences between pixel centres (the
    gradient averaged over each link), y up (toward row 0), z = 0 outside the image."""
    h, w = g.shape[:2]
    idx = np.arange(h * w).reshape(h, w)
    gx, gy = g[..., 0].astype(np.float64), g[..., 1].astype(np.float64)
    rows, cols, vals, rhs = [], [], [], []
    k = 0

    def links(plus, minus, target):
        nonlocal k
        m = target.size
        r = k + np.arange(m)
        if plus is not None:
            rows.append(r), cols.append(plus.ravel()), vals.append(np.ones(m))
        if minus is not None:
            rows.append(r), cols.append(minus.ravel()), vals.append(-np.ones(m))
        rhs.append(target.ravel())
        k += m

    links(idx[:, 1:], idx[:, :-1], 0.5 * (gx[:, 1:] + gx[:, :-1]))     # z(x+1) - z(x)
    links(idx[:-1, :], idx[1:, :], 0.5 * (gy[:-1, :] + gy[1:, :]))     # z(row-1) - z(row)
    links(idx[:, 0], None, gx[:, 0])                                    # z(0) - 0
    links(None, idx[:, -1], gx[:, -1])                                  # 0 - z(w-1)
    links(None, idx[0, :], gy[0, :])                                    # 0 - z(row 0)
    links(idx[-1, :], None, gy[-1, :])                                  # z(last row) - 0
    d = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(k, h * w))
    z = spl.spsolve((d.T @ d).tocsc(), d.T @ np.concatenate(rhs))
    return z.reshape(h, w)


def _rotate_from_z(b, d):
    """Q(z0, b) d by Rodrigues' formula with v = z0 x b (|v| = sin, bz = cos)."""
    v = np.stack([-b[..., 1], b[..., 0], np.zeros_like(b[..., 0])], -1)
    vd = np.cross(v, d)
    return d + vd + np.cross(v, vd) / (1 + b[..., 2:3])


def oplus(d, b):
    return _rotate_from_z(b, d)


def ominus(a, b):
    return _rotate_from_z(b * np.array([-1, -1, 1], np.float32), a)


def smooth_normals(n, sigma):
    s = cv2.GaussianBlur(n, (0, 0), sigma)
    return s / np.linalg.norm(s, axis=-1, keepdims=True)


def circle_mask(size, radius, centre=None, thickness=1):
    m = np.zeros((size, size), np.uint8)
    c = centre or (size // 2, size // 2)
    cv2.circle(m, c, radius, 1, thickness)
    return m > 0


# ----------------------------------------------------------------------------------------------
# image_to_normals


@pytest.mark.parametrize("ksize", [1, 3, 5, 7])
def test_sobel_derivatives_are_true_slopes_with_y_up(ksize):
    yy, xx = np.mgrid[0:40, 0:50].astype(np.float32)
    a, b = 0.013, -0.007                         # slope per pixel along columns and rows
    img = 0.5 + a * xx + b * yy
    dx, dy = image_derivatives(img, ksize)
    inner = (slice(5, -5), slice(5, -5))
    np.testing.assert_allclose(dx[inner], a, rtol=1e-4)
    np.testing.assert_allclose(dy[inner], -b, rtol=1e-4)   # y up = toward row 0


def test_image_to_normals_matches_the_formula():
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.random((48, 64)).astype(np.float32), (0, 0), 2)
    a1, a2, gain = 0.8, 1.4, 6.0
    n = image_to_normals(img, alpha1=a1, alpha2=a2, ksize=1, gain=gain)
    drow, dcol = np.gradient(img.astype(np.float64))      # Sobel ksize 1 = 2 x central diff.
    dx, dy = gain * 2 * dcol, -gain * 2 * drow
    dz = a1 * a2 ** np.hypot(dx, dy)
    ref = np.stack([-dx, -dy, dz], -1)
    ref /= np.linalg.norm(ref, axis=-1, keepdims=True)
    np.testing.assert_allclose(n[1:-1, 1:-1], ref[1:-1, 1:-1], atol=2e-5)
    assert n.dtype == np.float32 and np.all(n[..., 2] > 0)


def sobel_3x3(grey):
    """OpenCV's unnormalised 3 x 3 Sobel (x: [-1 0 1] across, [1 2 1] down), border reflected
    without repeating the edge pixel; returns (d/dcol, d/drow)."""
    g = np.pad(grey.astype(np.float64), 1, mode="reflect")
    c = lambda i, j: g[1 + i:g.shape[0] - 1 + i, 1 + j:g.shape[1] - 1 + j]  # noqa: E731
    dcol = (c(-1, 1) + 2 * c(0, 1) + c(1, 1)) - (c(-1, -1) + 2 * c(0, -1) + c(1, -1))
    drow = (c(1, -1) + 2 * c(1, 0) + c(1, 1)) - (c(-1, -1) + 2 * c(-1, 0) + c(-1, 1))
    return dcol, drow


@pytest.mark.parametrize("a1, a2", [(1.0, 1.6), (0.7, 2.2), (1.5, 1.0)])
def test_image_to_normals_defaults_are_the_literal_formula(a1, a2):
    """docs/nodes.md as written: dx, dy = Sobel of the grey image (unnormalised, ksize 3),
    dy toward row 0; dz = alpha1 * alpha2^|(dx, dy)|; n = normalize(-dx, -dy, dz)."""
    rng = np.random.default_rng(3)
    rgb = cv2.GaussianBlur(rng.random((40, 52, 3)).astype(np.float32), (0, 0), 1.5)
    grey = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
    dcol, drow = sobel_3x3(grey)
    dx, dy = dcol, -drow
    dz = a1 * a2 ** np.hypot(dx, dy)
    ref = np.stack([-dx, -dy, dz], -1)
    ref /= np.linalg.norm(ref, axis=-1, keepdims=True)
    n = image_to_normals(rgb, alpha1=a1, alpha2=a2)
    np.testing.assert_allclose(n, ref, atol=1e-5)
    node = photo.image_to_normals_node(rgb, a1, a2, 3, 1.0, null_context())
    np.testing.assert_allclose(node, ref, atol=1e-5)
    if (a1, a2) == (1.0, 1.6):                              # the node's declared defaults
        from graph.registry import default_registry

        spec = default_registry().get("image_to_normals")
        defaults = {p.name: p.default for p in spec.params}
        assert defaults == {"alpha1": 1.0, "alpha2": 1.6, "ksize": 3, "gain": 1.0}


def test_image_to_normals_ksize_choices_and_gain_bounds():
    from graph.errors import ParamError
    from graph.registry import default_registry

    spec = default_registry().get("image_to_normals")
    ks = spec.param("ksize")
    for k in (1, 3, 5, 7):
        assert ks.check(k) == k
    for k in (0, 2, 4, 9):
        with pytest.raises(ParamError):
            ks.check(k)
    # a larger aperture reads the same ramp steeper: |(dx, dy)| = 2 s, 8 s, 128 s, 2048 s
    yy, xx = np.mgrid[0:30, 0:30].astype(np.float32)
    ramp = 0.001 * xx
    for k, f in ((1, 2), (3, 8), (5, 128), (7, 2048)):
        n = image_to_normals(ramp, alpha2=1.0, ksize=k)
        np.testing.assert_allclose(-n[15, 15, 0] / n[15, 15, 2], 0.001 * f, rtol=1e-3)


def test_colour_is_converted_to_grey():
    rng = np.random.default_rng(1)
    rgb = rng.random((20, 30, 3)).astype(np.float32)
    grey = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
    np.testing.assert_allclose(image_to_normals(rgb), image_to_normals(grey), atol=1e-5)


def test_bright_blob_becomes_a_bump():
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float32)
    blob = np.exp(-((xx - 32) ** 2 + (yy - 32) ** 2) / (2 * 8.0 ** 2))
    n = image_to_normals(blob, alpha2=1.0)
    # normals lean away from the centre: right of it +x, above it (smaller row) +y
    assert n[32, 40, 0] > 0.1 and abs(n[32, 40, 1]) < 1e-3
    assert n[24, 32, 1] > 0.1 and abs(n[24, 32, 0]) < 1e-3
    assert n[40, 32, 1] < -0.1 and n[32, 24, 0] < -0.1
    z = integrate(spec_gradient(n, alpha=-1.0))
    assert np.unravel_index(np.argmax(z), z.shape) == (32, 32)
    # alpha2 = 1 is the plain height field of 8 * grey (the 3 x 3 Sobel's gain): the bump has
    # the blob's shape
    assert np.corrcoef(z.ravel(), blob.ravel())[0, 1] > 0.99
    assert z.max() - z.min() == pytest.approx(8.0, rel=0.15)


def test_alpha2_above_one_tames_steep_edges():
    img = np.zeros((20, 40), np.float32)
    img[:, 20:] = 1.0                                   # hard step
    soft = image_to_normals(img * 0.4)                  # a softer step: Sobel response 1.6
    hard = image_to_normals(img)
    tilt = lambda n: np.degrees(np.arccos(n[10, 19:21, 2])).max()  # noqa: E731
    assert tilt(hard) < tilt(soft)                      # non-monotone: the cliff is tamed
    plain = image_to_normals(img, alpha2=1.0)
    assert tilt(plain) > 75


def test_image_to_normals_node_refuses_bad_input():
    with pytest.raises(ValueError):
        image_to_normals(np.zeros((8, 8), np.float32), ksize=4)
    bad = np.zeros((8, 8), np.float32)
    bad[2, 2] = np.nan
    with pytest.raises(InputDataError):
        photo.image_to_normals_node(bad, 1.0, 1.6, 3, 1.0, null_context())
    huge = np.zeros((8, 8), np.float32)
    huge[:, 4:] = 1.0
    n = image_to_normals(huge, alpha2=3.0, ksize=7, gain=1e6)  # exponent capped, no overflow
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)


# ----------------------------------------------------------------------------------------------
# sketch


def _disc_image(size=96, radius=30, centre=(48, 48)):
    img = np.zeros((size, size), np.float32)
    cv2.circle(img, centre, radius, 1.0, -1)
    return img


def test_sketch_finds_the_outline_of_a_disc():
    s = sketch(_disc_image())
    assert s.dtype == bool and s.any()
    yy, xx = np.nonzero(s)
    r = np.hypot(xx - 48, yy - 48)
    assert np.all(np.abs(r - 30) < 2.5)
    assert s.sum() > 0.8 * 2 * np.pi * 30                # the whole circle is found


def test_sketch_erase_removes_strokes_inside_the_mask():
    img = _disc_image()
    erase = np.zeros(img.shape, bool)
    erase[:, :48] = True
    full = sketch(img)
    s = sketch(img, erase=erase)
    assert not s[:, :48].any()
    np.testing.assert_array_equal(s[:, 48:], full[:, 48:])


def test_sketch_min_length_drops_short_strokes_8_connected():
    img = _disc_image(128, 40, (64, 64))
    cv2.circle(img, (12, 12), 3, 1.0, -1)               # a speck: short outline
    cv2.circle(img, (115, 110), 4, 1.0, -1)
    full = sketch(img, blur=0.0)
    labels, k = ndi.label(full, structure=np.ones((3, 3)))
    sizes = ndi.sum(full, labels, np.arange(1, k + 1))
    assert k >= 3 and sizes.max() > 200 and sizes.min() < 40
    kept = sketch(img, blur=0.0, min_length=50)
    expect = np.isin(labels, 1 + np.nonzero(sizes >= 50)[0])
    np.testing.assert_array_equal(kept, expect)
    assert not kept[:30, :30].any() and kept.sum() == sizes.max()


def test_sketch_thresholds_on_the_8_bit_scale():
    img = np.zeros((40, 40), np.float32)
    img[:, 20:] = 30 / 255.0                            # a step of 30 grey levels
    assert sketch(img, low=20, high=40, blur=0).any()
    assert not sketch(img, low=200, high=400, blur=0).any()
    with pytest.raises(InputDataError):
        sketch(img, low=100, high=50)


# ----------------------------------------------------------------------------------------------
# sketch_to_base


def _roll_reference(ex, ey, omega, steps):
    """The update written with np.roll, replicated border: f += tau (lap f - c (f - grad e))."""
    c = omega * (ex ** 2 + ey ** 2)
    tau = gvf_step_size(omega, float((ex ** 2 + ey ** 2).max()))

    def lap(a):
        p = np.pad(a, 1, mode="edge")
        return p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:] - 4 * a

    u, v = ex.astype(np.float64), ey.astype(np.float64)
    for _ in range(steps):
        u, v = u + tau * (lap(u) - c * (u - ex)), v + tau * (lap(v) - c * (v - ey))
    return u, v


@pytest.mark.parametrize("steps, chunk", [(0, 40), (1, 40), (7, 3), (30, 4), (23, 23)])
def test_gvf_does_exactly_the_explicit_steps(steps, chunk):
    rng = np.random.default_rng(2)
    ex = cv2.GaussianBlur(rng.standard_normal((33, 41)).astype(np.float32), (0, 0), 2)
    ey = cv2.GaussianBlur(rng.standard_normal((33, 41)).astype(np.float32), (0, 0), 2)
    s = np.sqrt(ex ** 2 + ey ** 2).max()
    ex, ey = ex / s, ey / s
    u, v = gvf(ex, ey, 3.0, steps, chunk=chunk)
    ru, rv = _roll_reference(ex, ey, 3.0, steps)
    np.testing.assert_allclose(u, ru, atol=2e-5)
    np.testing.assert_allclose(v, rv, atol=2e-5)


def test_gvf_step_is_inside_the_stability_bound():
    for omega in (0.0, 1.0, 10.0, 1000.0):
        tau = gvf_step_size(omega)
        assert 0 < tau <= 1 / (4 + omega)               # convex update: no overshoot
    # many steps with a large omega stay bounded by the data
    ex = np.zeros((30, 30), np.float32)
    ex[10:20, 15] = 1.0
    u, v = gvf(ex, np.zeros_like(ex), 1000.0, 300)
    assert np.all(np.isfinite(u)) and np.abs(u).max() <= 1.0 + 1e-5


def _dome_stats(n, stroke, radius):
    z = integrate(spec_gradient(n))
    size = z.shape[0]
    yy, xx = np.mgrid[0:size, 0:size]
    r = np.hypot(xx - size // 2, yy - size // 2)
    centre = z[r < 2].mean()
    rim = z[stroke].mean()
    half = z[np.abs(r - radius / 2) < 1].mean()
    inside = r < radius
    # the steady state of the diffusion inside a circle is the linear field g ~ r: a paraboloid
    dome = 1 - (r / radius) ** 2
    gy, gx = np.gradient(z)
    return dict(z=z, rise=centre - rim,
                inner=(centre - half) / (centre - rim),    # share of the rise in the inner half
                plateau=(np.hypot(gx, gy)[r < 0.9 * radius] < 0.05).mean(),  # flat-topped share
                corr=np.corrcoef(z[inside], dome[inside])[0, 1])


def test_closed_stroke_yields_a_dome_rounder_with_more_iterations():
    stroke = circle_mask(128, 40)
    few = _dome_stats(sketch_to_base(stroke, iterations=100, work_size=0), stroke, 40)
    many = _dome_stats(sketch_to_base(stroke, iterations=1000, work_size=0), stroke, 40)
    for s in (few, many):                               # centre higher than the stroke
        assert s["rise"] > 2.0
    # 100 steps only bend the surface near the stroke: a flat-topped plateau; 1000 reach the
    # middle: the rise continues into the inner half and the profile is closer to a hemisphere
    assert few["inner"] < 0.05 and many["inner"] > 0.2
    assert few["plateau"] > 0.25 and many["plateau"] < 0.05
    assert many["rise"] > 1.5 * few["rise"]
    assert many["corr"] > 0.99 > 0.95 > few["corr"]
    # the dome is symmetric: the centre is the highest point inside
    z = many["z"]
    peak = np.unravel_index(np.argmax(np.where(circle_mask(128, 39, thickness=-1), z, -np.inf)),
                            z.shape)
    assert np.hypot(peak[0] - 64, peak[1] - 64) <= 2


def test_small_z_lifts_more():
    stroke = circle_mask(96, 30)
    lo = _dome_stats(sketch_to_base(stroke, iterations=300, z=0.25, work_size=0), stroke, 30)
    hi = _dome_stats(sketch_to_base(stroke, iterations=300, z=1.0, work_size=0), stroke, 30)
    assert lo["rise"] > 1.5 * hi["rise"] > 0


def test_disconnected_strokes_work():
    # a circle broken into four arcs, and a second, separate stroke far from it
    stroke = np.zeros((128, 128), np.uint8)
    for a0 in (10, 100, 190, 280):
        cv2.ellipse(stroke, (48, 64), (30, 30), 0, a0, a0 + 70, 1, 1)
    cv2.circle(stroke, (108, 20), 12, 1, 1)
    stroke = stroke > 0
    labels, k = ndi.label(stroke, structure=np.ones((3, 3)))
    assert k == 5
    n = sketch_to_base(stroke, iterations=600, work_size=0)
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)
    z = integrate(spec_gradient(n))
    yy, xx = np.mgrid[0:128, 0:128]
    r1 = np.hypot(xx - 48, yy - 64)
    assert z[r1 < 2].mean() - z[stroke & (r1 < 35)].mean() > 2.0     # dome under the dashes
    r2 = np.hypot(xx - 108, yy - 20)
    assert z[r2 < 2].mean() - z[stroke & (r2 < 15)].mean() > 0.5     # and under the small one
    # the broken circle gives nearly the dome of the unbroken one
    whole = integrate(spec_gradient(sketch_to_base(circle_mask(128, 30, (48, 64)),
                                                   iterations=600, work_size=0)))
    inside = r1 < 28
    assert np.corrcoef(z[inside], whole[inside])[0, 1] > 0.95


def test_region_inside_gives_a_dome_on_flat_ground():
    stroke = circle_mask(128, 30)
    stroke |= circle_mask(128, 10, (110, 110))
    arc = np.zeros((128, 128), np.uint8)
    cv2.ellipse(arc, (20, 100), (12, 12), 0, 0, 180, 1, 1)      # open: encloses nothing
    stroke |= arc > 0
    every = sketch_to_base(stroke, iterations=600, work_size=0)
    inner = sketch_to_base(stroke, iterations=600, work_size=0, region="inside")
    keep = photo.enclosed(stroke)
    assert keep[64, 64] and keep[110, 110] and not keep[100, 20] and not keep[5, 5]
    np.testing.assert_array_equal(inner[keep], every[keep])
    assert np.all(inner[~keep] == np.float32([0, 0, 1]))
    z = integrate(spec_gradient(inner))
    yy, xx = np.mgrid[0:128, 0:128]
    r = np.hypot(xx - 64, yy - 64)
    ground = z[(r > 34) & (np.hypot(xx - 110, yy - 110) > 14)]
    assert z[64, 64] - z[stroke & (r < 32)].mean() > 3.0        # the dome
    assert np.ptp(ground) < 0.05 * (z[64, 64] - ground.mean())   # flat around it
    za = integrate(spec_gradient(every))
    assert np.ptp(za[(r > 34) & (r < 50)]) > 10 * np.ptp(ground)  # unlike region "all"
    warnings = []
    ctx = Context(quiet=True, on_warning=warnings.append)
    photo.sketch_to_base_node(arc > 0, 1.0, 10, 0.5, 2.0, 128, "inside", ctx)
    assert warnings and "encloses" in warnings[0]


def test_long_diffusion_reports_progress():
    class Bar:
        def __init__(self, total):
            self.total, self.done, self.closed = total, 0, False

        def update(self, n=1):
            self.done += n

        def close(self):
            self.closed = True

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.close()

    class Ctx(Context):
        def progress(self, total, desc=""):
            self.bar = Bar(total)
            return self.bar

    ctx = Ctx(quiet=True)
    photo.sketch_to_base_node(circle_mask(40, 10), 1.0, 250, 0.5, 2.0, 128, "all", ctx)
    assert ctx.bar.total == 250 and ctx.bar.done == 250 and ctx.bar.closed


def test_no_strokes_give_a_flat_base_and_a_warning():
    empty = np.zeros((20, 30), bool)
    n = sketch_to_base(empty)
    np.testing.assert_array_equal(n, np.broadcast_to(np.float32([0, 0, 1]), (20, 30, 3)))
    warnings = []
    ctx = Context(quiet=True, on_warning=warnings.append)
    photo.sketch_to_base_node(empty, 1.0, 500, 0.5, 2.0, 128, "all", ctx)
    assert warnings and "no strokes" in warnings[0]


def test_work_grid_keeps_size_and_shape_of_the_base():
    stroke = circle_mask(200, 70)
    full = sketch_to_base(stroke, iterations=200, work_size=0)
    coarse = sketch_to_base(stroke, iterations=200, work_size=100, edge_blur=1.0)
    assert coarse.shape == full.shape and coarse.dtype == np.float32
    assert np.allclose(np.linalg.norm(coarse, axis=-1), 1, atol=1e-5)
    # on the half-size grid the same steps reach twice as far (in picture pixels)
    zf = integrate(spec_gradient(full))
    zc = integrate(spec_gradient(coarse))
    rise = lambda z: z[98:102, 98:102].mean() - z[stroke].mean()  # noqa: E731
    assert rise(zc) > rise(zf) > 0


# ----------------------------------------------------------------------------------------------
# sample_image and the whole chain


@pytest.mark.parametrize("name", SAMPLE_IMAGES)
def test_sample_images(name):
    img = sample_image(name, 160)
    assert img.dtype == np.float32 and img.ndim == 3 and img.shape[1] == 160
    assert img.min() >= 0 and img.max() <= 1 and img.std() > 0.05
    np.testing.assert_array_equal(img, sample_image(name, 160))      # deterministic
    assert sketch(img, low=30, high=90, blur=2.0, min_length=20).sum() > 100


def test_sample_image_node():
    img = photo.sample_image_node("portrait", 64, null_context())
    assert img.shape == (80, 64, 3)
    with pytest.raises(InputDataError):
        sample_image("nope", 64)


def relief_from_photo(img, iterations=300):
    """Fig. hulu with the helpers of this file: detail (normals (-) smoothed normals) planted on
    the base from the sketch, gradient, integration."""
    n = image_to_normals(img)
    detail = ominus(n, smooth_normals(n, 3.0))
    strokes = sketch(img, low=30, high=90, blur=2.0, min_length=20)
    base = sketch_to_base(strokes, iterations=iterations, work_size=64)
    merged = oplus(detail, base)
    assert np.allclose(np.linalg.norm(merged, axis=-1), 1, atol=1e-4)
    return integrate(spec_gradient(merged)), strokes


def _photographs(folder):
    for f in sorted(folder.glob("*.png")):
        raw = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        if raw.ndim == 3:
            raw = cv2.cvtColor(raw[..., :3], cv2.COLOR_BGR2RGB)
        img = raw.astype(np.float32) / (65535.0 if raw.dtype == np.uint16 else 255.0)
        f_ = 96 / max(img.shape[:2])
        yield f.stem, cv2.resize(img, None, fx=f_, fy=f_, interpolation=cv2.INTER_AREA)


def test_full_chain_on_photographs(shared_data):
    seen = 0
    for name, img in _photographs(shared_data / "images"):
        z, strokes = relief_from_photo(img)
        assert np.all(np.isfinite(z)), name
        assert strokes.any(), name
        assert z.std() > 0.3 and np.ptp(z) > 2.0, name            # not flat
        seen += 1
    assert seen >= 4


def _run_node(type_name, **kwargs):
    """Call a declared node's function by its declared type name, params at their defaults unless
    given (the way the engine calls it)."""
    from graph.registry import default_registry

    spec = default_registry().get(type_name)
    args = {p.pyname: p.default for p in spec.params}
    args.update({p.name: None for p in spec.inputs})
    args.update(kwargs)
    args["ctx"] = null_context()
    out = spec.func(**args)
    return out if not isinstance(out, dict) else out


def test_full_chain_with_the_project_nodes(shared_data):
    """Fig. hulu through the project's own bilateral_split, compose, gradient and solve, where
    those are declared (they are written alongside this module)."""
    try:
        from graph.registry import default_registry

        reg = default_registry()
        for t in ("bilateral_split", "compose", "gradient", "solve"):
            reg.get(t)
    except Exception as exc:  # pragma: no cover - depends on the other modules' progress
        pytest.skip(f"project nodes not available yet: {exc}")
    for name, img in _photographs(shared_data / "images"):
        n = _run_node("image_to_normals", image=img)
        split = _run_node("bilateral_split", normals=n)
        detail = split["detail"] if isinstance(split, dict) else split[1]
        strokes = _run_node("sketch", image=img, low=30.0, high=90.0, blur=2.0, min_length=20)
        base = _run_node("sketch_to_base", sketch=strokes, iterations=300, work_size=64)
        merged = _run_node("compose", detail=detail, base=base)
        g = _run_node("gradient", normals=merged)
        z = _run_node("solve", gradient=g)
        z = np.asarray(z["height"] if isinstance(z, dict) else z)
        assert np.all(np.isfinite(z)) and z.std() > 0.3 and np.ptp(z) > 2.0, name
        # and it agrees with the chain of this file's helpers
        zr, _ = relief_from_photo(img)
        assert np.corrcoef(z.ravel(), zr.ravel())[0, 1] > 0.8, name


def test_nodes_are_declared():
    from graph.node import declared
    types = {s.type: s for s in declared()}
    for t in ("image_to_normals", "sketch", "sketch_to_base", "sample_image"):
        assert t in types and types[t].version == "1"
    assert types["sketch_to_base"].param("iterations").default == 500
    assert types["sketch"].param("low").default == 50
    assert types["sketch"].param("high").default == 150
    assert types["sketch_to_base"].param("region").default == "all"
    assert types["image_to_normals"].param("alpha1").default == 1.0
    assert types["sample_image"].param("name").default == "portrait"


# ----------------------------------------------------------------------------------------------
# plan-time checks


def test_sketch_low_above_high_is_refused_while_planning(tmp_path):
    from tests.nodes._plan import assert_refused, plan_error

    src = "  i: {type: sample_image, params: {size: 32}}\n"
    assert_refused(tmp_path, src + "  s: {type: sketch, in: {image: i}, "
                   "params: {low: 200, high: 100}}\n", "node 's'", "params.low", "above high")
    assert plan_error(tmp_path, src + "  s: {type: sketch, in: {image: i}, "
                      "params: {low: 100, high: 100}}\n") is None
    with pytest.raises(InputDataError) as e:
        sketch(np.zeros((8, 8), np.float32), low=100, high=50)
    assert e.value.field == "low"


def test_image_to_normals_ksize_is_refused_while_planning(tmp_path):
    from tests.nodes._plan import assert_refused

    assert_refused(tmp_path, "  i: {type: sample_image, params: {size: 32}}\n"
                   "  n: {type: image_to_normals, in: {image: i}, params: {ksize: 4}}\n",
                   "params.ksize", "one of 1, 3, 5, 7")


# ----------------------------------------------------------------------------------------------
# the sample pictures' rendering, piece by piece


def test_shade_is_lambert_plus_blinn_of_the_height_field_y_up():
    """A plane z = a x + c y (x right, y up: row 0 on top) has n = (-a, -c, 1) / |.| everywhere
    (the Sobel derivative of a plane is exact inside the border)."""
    rows, cols = np.mgrid[0:12, 0:14].astype(np.float32)
    albedo = np.broadcast_to(np.array([0.8, 0.5, 0.2], np.float32), (12, 14, 3))
    light = np.array([-0.45, 0.55, 0.7])
    ld = light / np.linalg.norm(light)
    for a, c in ((0.0, 0.0), (0.3, -0.2), (-0.45 / 0.7, 0.55 / 0.7), (2.0, 1.0)):
        z = a * cols + c * (-rows)
        n = np.array([-a, -c, 1.0]) / np.hypot(np.hypot(a, c), 1.0)
        lam = max(0.0, float(n @ ld))
        out = photo._shade(z, albedo, ambient=0.2)
        want = albedo[0, 0] * (0.2 + 0.8 * lam)
        np.testing.assert_allclose(out[1:-1, 1:-1], np.broadcast_to(want, (10, 12, 3)),
                                   atol=1e-5, err_msg=str((a, c)))
        hv = (ld + [0, 0, 1]) / np.linalg.norm(ld + [0, 0, 1])
        shiny = photo._shade(z, albedo, spec=0.3, shininess=20.0)
        want = albedo[0, 0] * (0.25 + 0.75 * lam) + 0.3 * max(0.0, float(n @ hv)) ** 20
        np.testing.assert_allclose(shiny[5, 6], want, atol=1e-5, err_msg=str((a, c)))
    # the default light comes from the upper left; a missing height is flat ground
    z = np.where(cols < 7, np.nan, 0.0)
    np.testing.assert_allclose(photo._shade(z, albedo)[5, 2], photo._shade(0 * z, albedo)[5, 2])


def test_blob_is_a_half_ellipsoid_and_layers_are_a_z_buffer():
    x = np.array([[5.0, 7.0, 5.0, 9.0, 5.0]])
    y = np.array([[3.0, 3.0, 3.0 + 2 * np.sqrt(0.75), 3.0, 7.0]])
    b = photo._blob(x, y, 5.0, 3.0, 4.0, 2.0, 6.0)
    # centre rz; a quarter of rx off: rz sqrt(1 - 1/4); rim and beyond: -inf
    np.testing.assert_allclose(b[0, :3], [6.0, 6.0 * np.sqrt(0.75), 3.0])
    assert b[0, 3] == -np.inf and b[0, 4] == -np.inf
    assert photo._blob(x, y, 5.0, 3.0, 4.0, 2.0)[0, 0] == 1.0
    h = np.array([[1.0, 5.0, 3.0]])
    alb = np.zeros((1, 3, 3))
    h2, a2, on = photo._layer(h, alb, np.array([[2.0, 4.0, 3.0]]), np.ones((1, 3, 3)))
    assert h2.tolist() == [[2.0, 5.0, 3.0]] and on.tolist() == [[True, False, False]]
    assert a2[..., 0].tolist() == [[1.0, 0.0, 0.0]]


@pytest.mark.parametrize("sigma", [1.0, 3.0])
def test_noise_is_unit_gaussian_noise_blurred_by_sigma(sigma):
    """White noise blurred by a Gaussian of sigma s: correlation exp(-d^2 / (4 s^2)) at lag d."""
    n = photo._noise(np.random.default_rng(1), (300, 300), sigma)
    assert n.dtype == np.float32 and n.shape == (300, 300)
    assert abs(float(n.mean())) < 0.2 and float(n.std()) == pytest.approx(1.0, abs=1e-4)
    for d in (1, 2):
        corr = np.corrcoef(n[:, :-d].ravel(), n[:, d:].ravel())[0, 1]
        assert corr == pytest.approx(np.exp(-d * d / (4 * sigma * sigma)), abs=0.04), d
    fine = photo._noise(np.random.default_rng(1), (200, 200), 0.0)  # at least 0.3 px
    assert float(fine.std()) == pytest.approx(1.0, abs=1e-4)
    assert np.corrcoef(fine[:, :-1].ravel(), fine[:, 1:].ravel())[0, 1] < 0.1
    assert np.isfinite(photo._noise(np.random.default_rng(1), (1, 1), 2.0)).all()  # no spread


def _span(flags) -> tuple[int, int]:
    """First and last index of the longest run of True."""
    best, start, run = (0, -1), None, 0
    for i, f in enumerate(list(flags) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            if i - start > run:
                best, run = (start, i - 1), i - start
            start = None
    return best


def _chord(c, r, at, centre_at, radius_at):
    """Half-width of the ellipse with centre (c, centre_at) and radii (r, radius_at) on the
    line ``at`` (0 when the line misses it)."""
    t = 1 - ((at - centre_at) / radius_at) ** 2
    return r * np.sqrt(t) if t > 0 else 0.0


def _check_span(flags, lo, hi, what):
    a, b = _span(flags)
    assert abs(a - lo) <= 2 and abs(b + 1 - hi) <= 2, (what, (a, b + 1), (lo, hi))


def _order(p, *channels) -> bool:
    return all(p[i] > p[j] for i, j in zip(channels, channels[1:]))


def test_the_portrait_is_a_head_and_shoulders_lit_from_the_upper_left():
    img = sample_image("portrait", 128)
    h, w = img.shape[:2]
    cx = w / 2
    px = lambda fx, fy: img[int(fy * h), int(fx * w)]  # noqa: E731
    skin = lambda p: _order(p, 0, 1, 2) and p[0] > 1.2 * p[2]  # noqa: E731
    for corner in (px(0.03, 0.03), px(0.97, 0.03), px(0.03, 0.6)):
        assert _order(corner, 2, 1, 0) and corner.max() < 0.45  # a dim blue background
    assert skin(px(0.5, 0.45))  # the face
    # the nose stands out of it: lit on its left side, in its own shadow on the right
    assert px(0.48, 0.47).sum() > 1.5 * px(0.52, 0.47).sum()
    # the neck: skin 0.12 w either side of the centre, background beyond; its left side, facing
    # the light, brighter than its right
    row = img[int(0.66 * h)]
    _check_span([skin(p) for p in row], cx - 0.12 * w, cx + 0.12 * w, "neck")
    assert row[int(cx - 0.08 * w)].sum() > 1.1 * row[int(cx + 0.08 * w)].sum()
    # the head with its ears: 0.255 w either side at the ears' height
    row = img[int(0.44 * h)]
    _check_span([skin(p) or p[0] > 0.8 for p in row], cx - 0.255 * w, cx + 0.255 * w, "ears")
    # the hair on top of the head: brown strands (its colour times 0.6 to 1.2, shaded)
    hair = img[int(0.2 * h):int(0.3 * h), int(cx - 0.1 * w):int(cx + 0.1 * w)].reshape(-1, 3)
    assert (hair[:, 0] > hair[:, 1]).all() and (hair[:, 1] > hair[:, 2]).all()
    assert hair.max() < 0.5 and hair[:, 0].min() > 0.04 and hair[:, 0].std() > 0.02
    # white eyes with a dark iris, red lips
    for side in (-1, 1):
        ex = 0.5 + side * 0.085
        sclera = px(ex + side * 0.025, 0.415)
        assert sclera.min() > 0.5 and np.ptp(sclera) < 0.1, side
        iris = px(ex, 0.415)
        assert _order(iris, 2, 1, 0) and iris.max() < 0.4, side
    lips = px(0.5, 0.548)
    assert lips[0] > 1.6 * lips[1] and abs(lips[1] - lips[2]) < 0.03
    assert _order(px(0.5, 0.97), 2, 1, 0)  # the clothes


def test_the_gourd_is_three_ellipses_on_a_table_with_a_stem_a_leaf_and_a_shadow():
    img = sample_image("gourd", 128)
    h, w = img.shape[:2]
    cx = w / 2
    px = lambda fx, fy: img[int(fy * h), int(fx * w)]  # noqa: E731
    assert img.shape == (128, 128, 3)
    wall, table = px(0.05, 0.1), px(0.05, 0.9)
    assert _order(wall, 1, 2, 0) and wall.max() < 0.25  # dark green-grey wall
    assert _order(table, 0, 1, 2) and table[1] < 0.8 * table[0]  # brown wood
    body = lambda p: _order(p, 0, 1, 2) and p[1] > 0.55 * p[0] and p[2] < 0.5 * p[1]  # noqa
    for fy in (0.3, 0.43, 0.6, 0.75):  # the outline: the widest of the three ellipses
        y = int(fy * h)
        half = max(_chord(cx, 0.25 * w, y, 0.6 * h, 0.23 * h),
                   _chord(cx, 0.16 * w, y, 0.3 * h, 0.15 * h),
                   _chord(cx, 0.09 * w, y, 0.43 * h, 0.08 * h))
        _check_span([body(p) for p in img[y]], cx - half, cx + half, fy)
    assert body(px(0.5, 0.6)) and px(0.5, 0.6)[0] > 0.5  # a bright yellow skin
    leaf, stem = px(0.58, 0.13), px(0.51, 0.14)
    assert leaf[1] > 1.3 * leaf[0] and leaf[1] > 1.3 * leaf[2]
    assert _order(stem, 0, 1, 2)
    # the shadow falls to the lower right of the gourd
    right, left = px(0.77, 0.6).sum(), px(0.23, 0.6).sum()
    assert right < 0.85 * left
    assert px(0.97, 0.6).sum() > 0.95 * left  # and fades away from it


def test_the_still_life_is_five_fruits_and_a_vase_on_a_cloth():
    img = sample_image("still_life", 128)
    h, w = img.shape[:2]
    px = lambda fx, fy: img[int(fy * h), int(fx * w)]  # noqa: E731
    assert img.shape == (96, 128, 3)
    cloth = px(0.05, 0.05)
    assert _order(cloth, 0, 1, 2) and cloth.min() > 0.45
    apple, vase, orange, pear, plum = (px(0.25, 0.58), px(0.47, 0.4), px(0.68, 0.66),
                                       px(0.83, 0.55), px(0.38, 0.75))
    assert apple[0] > 2.5 * apple[1] and apple[0] > 2.5 * apple[2]
    assert _order(vase, 2, 1, 0)
    assert _order(orange, 0, 1, 2) and orange[2] < 0.3 * orange[1]
    assert _order(pear, 1, 0, 2)
    assert _order(plum, 0, 2, 1)
    # their hues: the albedo's channel ratios (shading scales all channels alike)
    assert 1.1 < vase[2] / vase[1] < 1.6 and 1.2 < vase[1] / vase[0] < 1.8  # 0.3 0.45 0.6
    assert 0.55 < orange[1] / orange[0] < 0.8  # 0.9 0.6 0.1
    assert 0.55 < pear[0] / pear[1] < 0.85  # 0.4 0.6 0.2
    assert 0.5 < plum[2] / plum[0] < 0.8  # 0.55 0.1 0.35
    red = [p[0] > 2.5 * p[1] and p[0] > 2.5 * p[2] for p in img[int(0.58 * h)]]
    _check_span(red, 0.13 * w, 0.37 * w, "apple")
    blue = [_order(p, 2, 1, 0) for p in img[:, int(0.47 * w)]]
    _check_span(blue, 0.02 * h, 0.78 * h, "vase")


def test_sample_pictures_carry_a_faint_pixel_noise():
    """The picture times (1 + 0.015 n), n unit Gaussian noise: neighbouring pixels of the
    smooth background differ by about 0.015 sqrt(2) in relative terms."""
    img = sample_image("portrait", 128)
    patch = img[2:30, 2:20, 2].astype(np.float64)  # background, blue channel
    rel = np.log(patch[:, 1:] / patch[:, :-1])
    assert 0.015 < rel.std() < 0.03


@pytest.mark.parametrize("name", SAMPLE_IMAGES)
def test_sample_image_node_holds_the_picture_to_the_pixel_limit(name):
    """The node counts the pixels of the picture it would make: exactly at the limit it is
    made, one pixel over it is refused naming the field."""
    img = sample_image(name, 20)
    pixels = img.shape[0] * img.shape[1]
    made = photo.sample_image_node(name, 20, Context(quiet=True, max_pixels=pixels))
    np.testing.assert_array_equal(made, img)
    with pytest.raises(InputDataError) as e:
        photo.sample_image_node(name, 20, Context(quiet=True, max_pixels=pixels - 1))
    assert e.value.field == "size"
    assert f"a {name} picture 20 px wide has {pixels} pixels, over the limit of {pixels - 1}" \
        in str(e.value)


def test_edge_map_gradient_points_up_the_edge_map_y_up_scaled_to_one():
    lines = np.zeros((20, 30), bool)
    lines[:, 10] = True  # a vertical stroke
    g, scale = photo.edge_map_gradient(lines, edge_blur=0.0)
    assert g.shape == (20, 30, 2) and g.dtype == np.float32 and scale == 2.0  # slope 1/2
    assert (g[:, 9, 0] == 1).all() and (g[:, 11, 0] == -1).all() and (g[..., 1] == 0).all()
    assert np.abs(g[:, 13:, 0]).max() == 0
    flat = np.zeros((20, 30), bool)
    flat[12, :] = True  # a horizontal stroke: up (toward row 0) is +y
    g, _ = photo.edge_map_gradient(flat, edge_blur=0.0)
    assert (g[11, :, 1] == -1).all() and (g[13, :, 1] == 1).all() and (g[..., 0] == 0).all()
    # blurred, then resampled so that the longer side has work_size px
    big = np.zeros((40, 60), bool)
    big[10:30, 20:40] = True
    g, scale = photo.edge_map_gradient(big, edge_blur=2.0, work_size=30)
    assert g.shape == (20, 30, 2) and np.sqrt((g ** 2).sum(-1)).max() == pytest.approx(1.0)
    assert scale > 0
    assert photo.edge_map_gradient(big, 2.0, work_size=60)[0].shape == (40, 60, 2)
    for nothing in (np.zeros((5, 6), bool), np.ones((1, 9), bool)):
        g, scale = photo.edge_map_gradient(nothing, edge_blur=0.0)
        assert scale == 0.0 and not g.any() and g.shape == nothing.shape + (2,)


def test_enclosed_areas_are_those_no_4_connected_path_leaves():
    ring = np.zeros((9, 9), bool)
    ring[2, 2:7] = ring[6, 2:7] = ring[2:7, 2] = ring[2:7, 6] = True
    inside = photo.enclosed(ring)
    assert inside[3:6, 3:6].all() and inside[ring].all() and not inside[0].any()
    assert inside.sum() == 25
    opened = ring.copy()
    opened[4, 6] = False
    assert (photo.enclosed(opened) == opened).all()
    diamond = np.zeros((7, 7), bool)  # an 8-connected stroke closes its middle
    for i, j in ((1, 3), (2, 2), (3, 1), (4, 2), (5, 3), (4, 4), (3, 5), (2, 4)):
        diamond[i, j] = True
    assert photo.enclosed(diamond)[3, 3] and photo.enclosed(diamond).sum() == 8 + 5  # + inside
    with pytest.raises(ValueError, match="region must be 'all' or 'inside', got 'some'"):
        sketch_to_base(ring, iterations=0, region="some")
