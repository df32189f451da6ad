"""The bilateral filter on normals against a brute-force evaluation of the definition in
docs/nodes.md (written here, independently of nodes/bilateral/), on crops of real normal maps."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from PIL import Image

from nodes.bilateral import (CHECK_DEG, bands, bilateral_filter, bilateral_split,
                             bilateral_split_node, cost, evaluate, exact, filtering, node,
                             schedule, series, vectors)
from nodes.normal_ops import oplus


def load_normals(folder):
    rgb = np.asarray(Image.open(folder / "normal_map.png").convert("RGB"), dtype=np.float64)
    n = 2.0 * rgb / 255.0 - 1.0
    mask = np.asarray(Image.open(folder / "mask.png").convert("L")) > 127
    n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-9)
    n[~mask] = 0.0
    return n.astype(np.float32), mask


def brute_force(normals, sigma_c, sigma_s):
    """N_S(p) = normalize(sum over foreground q in the clipped window |p-q|_inf <= ceil(3 sc) of
    N(q) exp(-|p-q|^2 / 2 sc^2) exp(-|N(p)-N(q)|^2 / 2 ss^2)), foreground p only."""
    n = normals.astype(np.float64)
    h, w, _ = n.shape
    fg = np.linalg.norm(n, axis=2) > 0.5
    r = math.ceil(3 * sigma_c)
    acc = np.zeros_like(n)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            # q = p + (dy, dx); p ranges over the pixels where q is inside the image
            py0, py1 = max(0, -dy), min(h, h - dy)
            px0, px1 = max(0, -dx), min(w, w - dx)
            if py1 <= py0 or px1 <= px0:
                continue
            p = n[py0:py1, px0:px1]
            q = n[py0 + dy:py1 + dy, px0 + dx:px1 + dx]
            qfg = fg[py0 + dy:py1 + dy, px0 + dx:px1 + dx]
            d2 = np.sum((p - q) ** 2, axis=2)
            wgt = math.exp(-(dx * dx + dy * dy) / (2 * sigma_c ** 2)) * \
                np.exp(-d2 / (2 * sigma_s ** 2)) * qfg
            acc[py0:py1, px0:px1] += q * wgt[..., None]
    out = acc / np.maximum(np.linalg.norm(acc, axis=2, keepdims=True), 1e-300)
    out[~fg] = 0.0
    return out


def angle_deg(a, b):
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))


@pytest.fixture(scope="module")
def owl(shared_data):
    return load_normals(shared_data / "normals" / "Fig5_owl")


@pytest.fixture(scope="module")
def cat(shared_data):
    return load_normals(shared_data / "normals" / "diligent_cat")


def silhouette_crop(normals, mask, size, frac=0.5):
    """A size x size crop centred on a silhouette pixel (both object and background inside)."""
    edge = mask & ~np.roll(mask, 1, axis=1)
    ys, xs = np.nonzero(edge)
    k = int(len(ys) * frac)
    y = int(np.clip(ys[k] - size // 2, 0, mask.shape[0] - size))
    x = int(np.clip(xs[k] - size // 2, 0, mask.shape[1] - size))
    crop = normals[y:y + size, x:x + size]
    m = mask[y:y + size, x:x + size]
    assert m.any() and not m.all(), "crop must contain silhouette"
    return np.ascontiguousarray(crop)


@pytest.mark.parametrize("sigma_c,size", [(3, 40), (15, 56)])
@pytest.mark.parametrize("which", ["owl", "cat"])
def test_matches_brute_force_on_real_crops(which, sigma_c, size, request):
    normals, mask = request.getfixturevalue(which)
    for frac in (0.2, 0.7):
        crop = silhouette_crop(normals, mask, size, frac)
        ref = brute_force(crop, sigma_c, 0.9)
        got = bilateral_filter(crop, sigma_c, 0.9)
        fg = np.linalg.norm(crop, axis=2) > 0.5
        assert np.isfinite(got).all()
        assert np.all(got[~fg] == 0)
        err = angle_deg(got, ref)[fg]
        assert err.max() < 0.1, f"max deviation {err.max():.4f} deg"
        # border pixels of the crop (= image border for the filter) are among those checked
        assert fg[0].any() or fg[-1].any() or fg[:, 0].any() or fg[:, -1].any()
        # the filter does something: it differs from the input
        assert angle_deg(got, crop)[fg].max() > 1.0


def test_image_corner_and_extreme_sigmas(owl):
    normals, mask = owl
    # a crop whose top-left corner touches the real image's own silhouette region
    ys, xs = np.nonzero(mask)
    crop = np.ascontiguousarray(normals[ys.min():ys.min() + 32, xs.min() - 4:xs.min() + 28])
    fg = np.linalg.norm(crop, axis=2) > 0.5
    for sc in (1.0, 30.0):
        ref = brute_force(crop, sc, 0.9)
        got = bilateral_filter(crop, sc, 0.9)
        assert angle_deg(got, ref)[fg].max() < 0.1


def test_exact_paths(owl):
    normals, mask = owl
    crop = silhouette_crop(normals, mask, 32)
    fg = np.linalg.norm(crop, axis=2) > 0.5
    ref = brute_force(crop, 2.0, 0.9)
    direct = bilateral_filter(crop, 2.0, 0.9, method="direct")
    assert angle_deg(direct, ref)[fg].max() < 1e-3
    # a narrow range kernel (the series would need too high a degree): exact sum
    ref = brute_force(crop, 2.0, 0.25)
    got = bilateral_filter(crop, 2.0, 0.25)
    assert angle_deg(got, ref)[fg].max() < 1e-3
    # a moderately narrow one still goes through the series
    ref = brute_force(crop, 2.0, 0.6)
    got = bilateral_filter(crop, 2.0, 0.6, method="series")
    assert angle_deg(got, ref)[fg].max() < 0.1


def test_the_exact_kernel_and_the_numpy_sums_agree(owl, monkeypatch):
    """The two ways of the exact sums (numpy up to FEW_TERMS terms, the compiled kernel past
    it) give the same sums (float64 rounding apart), at the image border too."""
    normals, mask = owl
    crop = silhouette_crop(normals, mask, 64)
    unit, fg = vectors.foreground(crop)
    pixels = np.flatnonzero(fg.ravel())[::7]
    assert pixels.size > 100
    g, r = exact._kernel(5.0)
    numpy_sums = exact._direct_sums_few(unit, fg, g.astype(np.float64), r,
                                        1.0 / (2.0 * 0.9 ** 2), pixels)
    calls = []
    real = exact.exact_kernel
    monkeypatch.setattr(exact, "exact_kernel", lambda *a: calls.append(1) or real(*a))
    monkeypatch.setattr(exact, "FEW_TERMS", 0)
    kernel_sums = exact.direct_sums(unit, fg, 5.0, 0.9, pixels)
    assert calls == [1]
    np.testing.assert_allclose(kernel_sums, numpy_sums, rtol=1e-12, atol=1e-12)
    monkeypatch.setattr(exact, "FEW_TERMS", pixels.size * 31 ** 2)  # r = 15: numpy again
    assert np.array_equal(exact.direct_sums(unit, fg, 5.0, 0.9, pixels), numpy_sums)
    assert calls == [1]


def test_outlier_pixel_antiparallel_to_its_neighbours():
    # a pixel facing away from every neighbour: the weighted sum nearly cancels, the case where
    # a truncated series alone is worst; the result must still match the definition
    n = np.zeros((21, 21, 3), np.float32)
    n[..., 2] = 1.0
    n[10, 10] = (-0.6, -0.5, -0.62)
    n[10, 10] /= np.linalg.norm(n[10, 10])
    n[:3] = 0.0
    fg = np.linalg.norm(n, axis=2) > 0.5
    for sc in (1.0, 3.0):
        ref = brute_force(n, sc, 0.9)
        got = bilateral_filter(n, sc, 0.9)
        assert np.isfinite(got).all()
        assert angle_deg(got, ref)[fg].max() < 0.1


def test_background_and_empty():
    empty = np.zeros((8, 9, 3), np.float32)
    assert np.all(bilateral_filter(empty, 3.0) == 0)
    one = empty.copy()
    one[4, 4] = (0, 0, -1)  # a lone pixel with nz <= 0 stays itself
    out = bilateral_filter(one, 3.0)
    assert np.allclose(out[4, 4], (0, 0, -1), atol=1e-6)
    assert np.count_nonzero(np.linalg.norm(out, axis=2)) == 1


def test_split_detail_composes_back(cat):
    normals, mask = cat
    crop = silhouette_crop(normals, mask, 48)
    fg = np.linalg.norm(crop, axis=2) > 0.5
    base, detail = bilateral_split(crop, 3.0, 0.9)
    assert angle_deg(oplus(detail, base), crop)[fg].max() < 1e-3
    # the detail of a filtered image is near z0 in flat regions and zero on the background
    assert np.all(detail[~fg] == 0) and np.all(base[~fg] == 0)


def test_pre_filter_is_applied_first(cat):
    normals, mask = cat
    crop = silhouette_crop(normals, mask, 40)
    fg = np.linalg.norm(crop, axis=2) > 0.5
    out = bilateral_split_node.spec.call(normals=crop, sigma_c=4.0, sigma_s=0.9, pre_sigma_c=1.0, pre_sigma_s=0.9,
                               method="auto")
    pre = brute_force(crop, 1.0, 0.9).astype(np.float32)
    base = brute_force(pre, 4.0, 0.9)
    assert angle_deg(out["base"], base)[fg].max() < 0.1
    # detail is relative to the denoised input: detail (+) base = denoised
    assert angle_deg(oplus(out["detail"], out["base"]), pre)[fg].max() < 0.1


def test_error_bound_fallback_with_a_short_series(owl, monkeypatch):
    # with a degree-4 series alone the owl's back-facing outlier at row 81, column 404 is
    # ~1.2 degrees off at sigma_c 3; the per-pixel error bound must catch it and recompute it
    monkeypatch.setattr(series, "SERIES_TOL", 1e-3)
    assert series.series_degree(0.9)[0] == 4
    normals, _ = owl
    crop = np.ascontiguousarray(normals[61:101, 384:424])
    fg = np.linalg.norm(crop, axis=2) > 0.5
    assert crop[20, 20, 2] < 0  # the outlier
    ref = brute_force(crop, 3.0, 0.9)
    got = bilateral_filter(crop, 3.0, 0.9)
    assert angle_deg(got, ref)[fg].max() < 0.1


def test_non_finite_vectors_are_background():
    """A vector with an infinite or NaN component counts as background, as in the operators."""
    from nodes.bilateral import bilateral_filter

    n = np.zeros((12, 12, 3), np.float32)
    n[..., 2] = 1.0
    n[5, 5] = [np.inf, 0, 1]
    n[6, 6] = [np.nan, 0, 1]
    out = bilateral_filter(n, 2.0, 0.9)
    assert np.isfinite(out).all()
    assert (out[5, 5] == 0).all() and (out[6, 6] == 0).all()
    np.testing.assert_allclose(out[0, 0], [0, 0, 1], atol=1e-6)


def test_strips_with_halos_match_one_strip(owl, monkeypatch):
    """Large pictures are filtered in strips of rows with a halo of the window radius; forced
    onto a small crop (strips of 7 rows, radius 9), the result is the one-strip result."""
    normals, mask = owl
    crop = silhouette_crop(normals, mask, 48)
    fg = np.linalg.norm(crop, axis=2) > 0.5
    whole = bilateral_filter(crop, 3.0, 0.9)
    calls = []
    real = evaluate._strip_rows

    def seven(*args):
        calls.append(real(*args))
        return 7

    monkeypatch.setattr(evaluate, "_strip_rows", seven)
    strips = bilateral_filter(crop, 3.0, 0.9)
    assert calls and calls[0] >= crop.shape[0]  # unpatched, one strip would hold it all
    # the same floats: a blurred row depends only on its window, a pixel only on its own sums
    np.testing.assert_array_equal(strips, whole)
    assert angle_deg(strips, brute_force(crop, 3.0, 0.9))[fg].max() < 0.1
    assert np.all(strips[~fg] == 0)


def test_strips_without_foreground_are_skipped(monkeypatch):
    """A strip holding only background costs no blur, and its rows stay zero."""
    n = np.zeros((40, 30, 3), np.float32)
    n[25:, 5:25, 2] = 1.0
    n[25:, 5:25, 0] = np.linspace(-0.3, 0.3, 20)
    n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-9)
    fg = np.linalg.norm(n, axis=2) > 0.5
    monkeypatch.setattr(evaluate, "_strip_rows", lambda *a: 6)
    got = filtering._filter(*vectors.foreground(n), 1.0, 0.9, "auto", None)
    assert np.all(got[:25] == 0)
    assert angle_deg(got, brute_force(n, 1.0, 0.9))[fg].max() < 0.1


def test_progress_counts_one_step_per_group_and_strip(cat, monkeypatch):
    normals, mask = cat
    crop = np.ascontiguousarray(silhouette_crop(normals, mask, 40))

    class Count:
        n = 0

        def update(self, k=1):
            self.n += k

    for rows in (None, 9):
        if rows:
            monkeypatch.setattr(evaluate, "_strip_rows", lambda *a: rows)
        bar = Count()
        # the whole picture is filtered (no crop: the foreground reaches every border region)
        filtering._filter(*vectors.foreground(crop), 4.0, 0.9, "auto", bar)
        assert bar.n == node._strip_count(40, 40, 0.9, 4.0) > 0


def test_a_split_loads_only_its_blurs_and_contraction():
    """bilateral_split of an ordinary picture loads three small serial kernels (the two blur
    passes and the contraction), not the exact sums' parallel kernel nor any other (a new
    process pays only for what a split needs)."""
    import subprocess
    import sys

    code = ("import numpy as np; from nodes.bilateral import bilateral_split; "
            "from nodes.jit import KERNELS; "
            "n = np.zeros((64, 64, 3), np.float32); n[8:56, 8:56] = (0.1, -0.2, 0.97); "
            "n[30, 30] = (0.9, 0.1, 0.4); b, d = bilateral_split(n, 6.0, 0.9); "
            "assert np.isfinite(d).all() and (d[8:56, 8:56, 2] > 0).all(); "
            "print(sorted(k.__name__ for k in KERNELS if k._ready and k.compiled.signatures))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=str(__import__("pathlib").Path(__file__).parents[2]))
    assert out.stdout.strip() == "['contract_kernel', 'pass_cols', 'pass_rows']"


def test_one_thread_or_two_give_the_same_floats(owl, monkeypatch):
    """The threads share whole blurs and whole blocks of the contraction: a machine with one
    core gets the same bytes (reproducible caches)."""
    import cv2

    normals, mask = owl
    crop = np.ascontiguousarray(normals[40:240, 300:420])  # more than one contraction block
    assert crop.shape[0] * crop.shape[1] > evaluate.CONTRACT_BLOCK
    before = cv2.getNumThreads()
    monkeypatch.setattr(evaluate, "worker_count", lambda: 2)
    two = bilateral_filter(crop, 5.0, 0.9)
    assert cv2.getNumThreads() == before  # OpenCV's own threads are given back
    monkeypatch.setattr(evaluate, "worker_count", lambda: 1)
    one = bilateral_filter(crop, 5.0, 0.9)
    np.testing.assert_array_equal(one, two)


@pytest.mark.parametrize("where, sigma_c", [("outlier", 3.0), ("silhouette", 2.0)])
def test_the_bound_holds_where_the_series_is_kept(owl, where, sigma_c):
    """Every pixel the series keeps (its bound within CHECK_DEG) is within CHECK_DEG of the
    definition, with the short series (K = 4) whose errors reach past the threshold on the
    owl (its back-facing outlier, and a silhouette); those are the pixels flagged."""
    normals, mask = owl
    crop = (np.ascontiguousarray(normals[61:101, 384:424]) if where == "outlier"
            else silhouette_crop(normals, mask, 40, 0.1))
    unit, fg = vectors.foreground(crop)
    k, coeffs, err = series.series_degree(0.9, 1e-3)
    assert k == 4
    acc, flagged = evaluate.series_filter(unit, fg, sigma_c, coeffs, err)
    alone = vectors.normalise_result(acc, unit, fg)
    dev = angle_deg(alone, brute_force(crop, sigma_c, 0.9))
    kept = fg.ravel().copy()
    kept[flagged] = False
    kept = kept.reshape(fg.shape)
    assert flagged.size and kept.sum() > 0.9 * fg.sum()
    assert dev[kept].max() <= CHECK_DEG + 1e-3
    assert dev[fg].max() > 0.06  # the series alone is not within the threshold
    fixed = bilateral_filter(crop, sigma_c, 0.9)  # auto: K = 4 here, flagged recomputed
    assert angle_deg(fixed, brute_force(crop, sigma_c, 0.9))[fg].max() <= CHECK_DEG + 1e-3


def _dome(size, noise=0.0, seed=0):
    """Normals of a dome over 80% of a size x size picture, with optional normal noise."""
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float64)
    x, y = (cols - size / 2) / size, (size / 2 - rows) / size
    inside = x * x + y * y < 0.2
    n = np.dstack([3 * x, 3 * y, np.ones_like(x)])
    n += np.random.default_rng(seed).normal(0, noise, n.shape)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    n[~inside] = 0.0
    return n.astype(np.float32)


def _degrees_used(monkeypatch, normals, sigma_c):
    """The series degrees of the full-size filter passes of one bilateral_filter call."""
    seen = []
    real = evaluate.series_filter

    def spy(unit, fg, sc, coeffs, err, progress=None):
        if sc == sigma_c:
            seen.append(len(coeffs) - 1)
        return real(unit, fg, sc, coeffs, err, progress)

    monkeypatch.setattr(filtering, "series_filter", spy)
    out = bilateral_filter(normals, sigma_c, 0.9)
    monkeypatch.setattr(filtering, "series_filter", real)
    return seen, out


def test_a_large_window_takes_the_short_series_where_it_pays(monkeypatch):
    """sigma_c 9 (radius 27, past SMALL_WINDOW): on a smooth dome the pass at a quarter of the
    size predicts no pixel to recompute, so K = 4 (36 blurs) is used, and the result is still
    within the bound of the definition; on noisy normals the prediction is large and K = 5
    stays."""
    assert math.ceil(3 * 9.0) > cost.SMALL_WINDOW
    smooth = _dome(96)
    fg = np.linalg.norm(smooth, axis=2) > 0.5
    seen, got = _degrees_used(monkeypatch, smooth, 9.0)
    assert seen == [4]
    assert angle_deg(got, brute_force(smooth, 9.0, 0.9))[fg].max() <= CHECK_DEG + 1e-3
    noisy = _dome(96, noise=1.5)
    seen, got = _degrees_used(monkeypatch, noisy, 9.0)
    assert seen == [5]
    fg = np.linalg.norm(noisy, axis=2) > 0.5
    assert angle_deg(got, brute_force(noisy, 9.0, 0.9))[fg].max() <= CHECK_DEG + 1e-3
    # too small a picture to predict from: the long series
    assert _degrees_used(monkeypatch, _dome(40), 9.0)[0] == [5]
    # an explicit method: series keeps its planned degree
    assert cost.degree_for(0.9, 9.0)[0] == 5


def test_band_layout_covers_every_foreground_pixel_once():
    """The pieces of the vertical pass hold every foreground pixel exactly once, the
    horizontal pass of each band of rows covers its foreground with the window radius each
    side, on pictures of any width."""
    rng = np.random.default_rng(3)
    for trial in range(20):
        h, w = int(rng.integers(20, 200)), int(rng.integers(20, 220))
        fg = np.zeros((h, w), bool)
        for _ in range(int(rng.integers(1, 5))):  # a few blobs, some far apart
            y, x = int(rng.integers(0, h)), int(rng.integers(0, w))
            fg[y:y + int(rng.integers(1, 40)), x:x + int(rng.integers(1, 60))] = True
        r = int(rng.integers(1, 30))
        rows, pieces = bands.band_layout(fg, r)
        seen = np.zeros((h, w), int)
        for c0, c1, t, u in pieces:
            assert 0 <= c0 < c1 <= w and t < u
            seen[t:u, c0:c1] += 1
        assert (seen[fg] == 1).all() and seen.max() <= 1
        # a strip's pieces with their halo of r rows fit the strip's rows (what the buffer of
        # blurred channels is sized for): in one band of columns they do not overlap
        for rows_per_strip in (1, 7, h):
            for s0 in range(0, h, rows_per_strip):
                s1 = min(h, s0 + rows_per_strip)
                h0, h1 = max(0, s0 - r), min(h, s1 + r)
                used = np.zeros((h, w), int)
                for c0, c1, t, u in pieces:
                    t, u = max(t, s0), min(u, s1)
                    if t < u:
                        used[max(h0, t - r):min(h1, u + r), c0:c1] += 1
                assert used.max() <= 1
        covered = np.zeros((h, w), bool)
        for b0, b1, c0, c1 in rows:
            assert 0 <= c0 < c1 <= w
            covered[b0:b1, c0:c1] = True
        # every pixel within r columns of a foreground pixel of its row is covered
        near = np.zeros((h, w), bool)
        for dx in range(-r, r + 1):
            shifted = np.zeros_like(fg)
            if dx >= 0:
                shifted[:, dx:] = fg[:, :w - dx]
            else:
                shifted[:, :dx] = fg[:, -dx:]
            near |= shifted
        assert covered[near].all()


@pytest.mark.parametrize("sigma_c", [2.0, 4.5])
def test_blurs_by_bands_give_the_floats_of_the_whole_picture(owl, monkeypatch, sigma_c):
    """Blurring only where the foreground can be reached (bands of rows, pieces of columns)
    changes no float against blurring the whole picture, with strips and with one thread too,
    and stays within the bound of the definition."""
    normals, mask = owl
    crop = silhouette_crop(normals, mask, 72, 0.3)
    crop = np.ascontiguousarray(crop[:, :70])  # a width that is no whole number of vectors
    fg = np.linalg.norm(crop, axis=2) > 0.5
    monkeypatch.setattr(evaluate, "bands_pay", lambda *a: False)
    whole = bilateral_filter(crop, sigma_c, 0.9)
    monkeypatch.setattr(evaluate, "bands_pay", lambda *a: True)
    monkeypatch.setattr(bands, "BAND_ROWS", 8)
    monkeypatch.setattr(bands, "BAND_COLS", 16)
    layouts = []
    real_layout = bands.band_layout

    def spy(fg_, r):
        layouts.append(real_layout(fg_, r))
        return layouts[-1]

    monkeypatch.setattr(evaluate, "band_layout", spy)
    banded = bilateral_filter(crop, sigma_c, 0.9)
    assert len(layouts[0][0]) > 1 and len(layouts[0][1]) > 1
    np.testing.assert_array_equal(banded, whole)
    monkeypatch.setattr(evaluate, "worker_count", lambda: 1)
    np.testing.assert_array_equal(bilateral_filter(crop, sigma_c, 0.9), whole)
    monkeypatch.setattr(evaluate, "worker_count", lambda: 2)
    monkeypatch.setattr(evaluate, "_strip_rows", lambda *a: 11)
    np.testing.assert_array_equal(bilateral_filter(crop, sigma_c, 0.9), whole)
    assert angle_deg(banded, brute_force(crop, sigma_c, 0.9))[fg].max() < 0.1
    assert np.all(banded[~fg] == 0)


def test_bands_flag_the_same_pixels(owl, monkeypatch):
    """The pixels whose bound exceeds the threshold (the short series on the owl's back-facing
    outlier) are the same with the blurs by bands, and the sums are the same floats."""
    normals, _ = owl
    crop = np.ascontiguousarray(normals[51:111, 374:434])
    crop[:, :12] = 0.0  # some background to skip
    unit, fg = vectors.foreground(crop)
    k, coeffs, err = series.series_degree(0.9, 1e-3)
    monkeypatch.setattr(evaluate, "bands_pay", lambda *a: False)
    acc, flagged = evaluate.series_filter(unit, fg, 3.0, coeffs, err)
    monkeypatch.setattr(evaluate, "bands_pay", lambda *a: True)
    monkeypatch.setattr(bands, "BAND_ROWS", 8)
    monkeypatch.setattr(bands, "BAND_COLS", 16)
    acc_b, flagged_b = evaluate.series_filter(unit, fg, 3.0, coeffs, err)
    assert flagged.size
    np.testing.assert_array_equal(flagged_b, flagged)
    keep = fg.ravel()
    np.testing.assert_array_equal(acc_b[:, keep], acc[:, keep])


def test_blur_rounds_keep_the_groups_in_order_within_the_buffer():
    """The rounds hold every parity group once, in order, each within the buffer of the
    largest group; the constant channel's group is last, and K = 4's groups of 3 share
    rounds."""
    for tol in (1e-3, 1e-4):
        _, coeffs, _ = series.series_degree(0.9, tol)
        groups, const_idx = series.parity_groups(tuple(float(c) for c in coeffs))
        rounds = evaluate._blur_rounds(groups)
        size = max(len(g.exps) for g in groups)
        assert [g for batch in rounds for g, _ in batch] == groups
        for batch in rounds:
            at = 0
            for g, start in batch:
                assert start == at
                at += len(g.exps)
            assert at <= size
        assert rounds[-1][-1][0].exps[const_idx] == (0, 0, 0)
    _, coeffs, _ = series.series_degree(0.9, 1e-3)
    groups, _ = series.parity_groups(tuple(float(c) for c in coeffs))
    assert len(evaluate._blur_rounds(groups)) < len(groups)


def test_share_runs_every_job_once_and_passes_errors_on():
    import concurrent.futures
    import threading

    seen, lock = [], threading.Lock()

    def job(i, k):
        assert k in (0, 1)
        with lock:
            seen.append(i)

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        schedule.share(pool, [functools.partial(job, i) for i in range(50)], 2)
        assert sorted(seen) == list(range(50))

        def bad(k):
            raise RuntimeError("boom")

        with pytest.raises(RuntimeError, match="boom"):
            schedule.share(pool, [bad] + [functools.partial(job, i) for i in range(5)], 2)


@pytest.mark.parametrize("workers", [2, 3])
def test_share_gives_jobs_running_at_once_different_thread_indices(workers):
    """The thread index a job gets selects its scratch buffers: jobs that run at the same time
    never share one. The first ``workers`` jobs wait for each other, so they must be running
    at once on different threads."""
    import concurrent.futures
    import threading
    import time

    lock = threading.Lock()
    running = dict.fromkeys(range(workers), 0)
    seen = []
    barrier = threading.Barrier(workers, timeout=10)

    def job(i, k):
        with lock:
            running[k] += 1
            seen.append(k)
            assert running[k] == 1, f"two jobs at once with thread index {k}"
        if i < workers:
            barrier.wait()
        else:
            time.sleep(0.0005)
        with lock:
            running[k] -= 1

    with concurrent.futures.ThreadPoolExecutor(workers - 1) as pool:
        schedule.share(pool, [functools.partial(job, i) for i in range(40)], workers)
    assert len(seen) == 40
    assert set(seen[:workers]) == set(range(workers))
    assert set(seen) <= set(range(workers))


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_run_tasks_starts_a_task_only_after_those_it_waits_for(workers):
    """Every task runs once, after every task it waits for has finished; tasks running at once
    have different thread indices."""
    import concurrent.futures
    import threading
    import time

    rng = np.random.default_rng(workers)
    n = 60
    after = [sorted(set(rng.integers(0, i, size=min(i, 3)).tolist())) if i else []
             for i in range(n)]
    lock = threading.Lock()
    begun, ended, running = {}, {}, set()
    clock = iter(range(10 ** 6))

    def job(i, k):
        with lock:
            assert k not in running, f"two tasks at once with thread index {k}"
            running.add(k)
            begun[i] = next(clock)
        time.sleep(float(rng.random()) * 0.002)
        with lock:
            running.discard(k)
            ended[i] = next(clock)

    tasks = [(functools.partial(job, i), after[i]) for i in range(n)]
    with concurrent.futures.ThreadPoolExecutor(max(1, workers - 1)) as pool:
        schedule.run_tasks(pool, tasks, workers)
    assert sorted(begun) == list(range(n))
    for i in range(n):
        assert all(ended[a] < begun[i] for a in after[i]), i


def test_run_tasks_raises_the_first_error_and_starts_nothing_after_it():
    import concurrent.futures
    import threading

    ran, lock = [], threading.Lock()

    def job(i, k):
        with lock:
            ran.append(i)

    def bad(k):
        raise RuntimeError("boom")

    # task 2 fails; 3 and 4 wait for it (directly or not): they never start
    tasks = [(functools.partial(job, 0), []), (functools.partial(job, 1), [0]), (bad, [1]),
             (functools.partial(job, 3), [2]), (functools.partial(job, 4), [3])]
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        with pytest.raises(RuntimeError, match="boom"):
            schedule.run_tasks(pool, tasks, 2)
    assert sorted(ran) == [0, 1]


def test_the_rounds_fill_three_buffers_and_give_the_bytes_of_two(owl, monkeypatch):
    """With one buffer of blurred channels per round in flight less, the threads wait more but
    compute the same floats."""
    normals, mask = owl
    crop = silhouette_crop(normals, mask, 96)
    three = bilateral_filter(crop, 4.0, 0.9)
    monkeypatch.setattr(evaluate, "BUFFERS_OF_ROUNDS", 2)
    two = bilateral_filter(crop, 4.0, 0.9)
    monkeypatch.setattr(evaluate, "BUFFERS_OF_ROUNDS", 1)
    one = bilateral_filter(crop, 4.0, 0.9)
    assert three.tobytes() == two.tobytes() == one.tobytes()


def _random_picture(rng):
    """Unit normals (odd height and width, 21 to 75) on a foreground of random discs and bars,
    with runs touching all four edges of the picture."""
    h, w = (int(rng.integers(10, 38)) * 2 + 1 for _ in range(2))
    yy, xx = np.mgrid[:h, :w]
    fg = np.zeros((h, w), bool)
    for _ in range(int(rng.integers(2, 5))):
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        ry, rx = rng.uniform(2, h / 3), rng.uniform(2, w / 3)
        fg |= ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 < 1
    for edge in (fg[0], fg[-1], fg[:, 0], fg[:, -1]):
        a = int(rng.integers(0, edge.size - 3))
        edge[a:a + int(rng.integers(2, edge.size - a + 1))] = True
    n = rng.normal(size=(h, w, 3)) * 0.3
    n[..., 2] += 1.0
    n[rng.random((h, w)) < 0.02] *= -1.0  # some back-facing outliers
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    n[~fg] = 0.0
    return n.astype(np.float32), fg


def test_bands_give_the_floats_of_the_whole_picture_on_random_pictures(monkeypatch):
    """On random odd-shaped pictures whose foreground touches the edges, the blurs by bands
    (small bands, so many of them) give the bytes of the blurs over the whole picture, on two
    threads, on one, and in strips of a few rows; both are within 0.1 degree of the
    definition (docs/nodes.md)."""
    rng = np.random.default_rng(2024)
    real_layout = bands.band_layout
    pieces = []

    def spy(fg_, r):
        layout = real_layout(fg_, r)
        pieces.append(len(layout[1]))
        return layout

    for _ in range(8):
        normals, fg = _random_picture(rng)
        sigma_c = float(rng.uniform(0.5, 3.0))
        rows = int(rng.integers(3, 12))
        with monkeypatch.context() as m:
            m.setattr(evaluate, "bands_pay", lambda *a: False)
            whole = bilateral_filter(normals, sigma_c, 0.9)
        with monkeypatch.context() as m:
            m.setattr(evaluate, "bands_pay", lambda *a: True)
            m.setattr(bands, "BAND_ROWS", 8)
            m.setattr(bands, "BAND_COLS", 16)
            m.setattr(evaluate, "band_layout", spy)
            m.setattr(evaluate, "worker_count", lambda: 2)
            np.testing.assert_array_equal(bilateral_filter(normals, sigma_c, 0.9), whole)
            m.setattr(evaluate, "worker_count", lambda: 1)
            np.testing.assert_array_equal(bilateral_filter(normals, sigma_c, 0.9), whole)
            m.setattr(evaluate, "worker_count", lambda: 2)
            m.setattr(evaluate, "_strip_rows", lambda *a: rows)
            np.testing.assert_array_equal(bilateral_filter(normals, sigma_c, 0.9), whole)
        assert np.all(whole[~fg] == 0)
        assert angle_deg(whole, brute_force(normals, sigma_c, 0.9))[fg].max() < 0.1
    assert len(pieces) == 24 and min(pieces) > 1


def _split_recipe(tmp_path, size, params, edit=False):
    from tests.helpers import write_recipe

    smooth = ("  soft: {type: edit_region, in: {normals: src.normals},\n"
              f"         params: {{op: smooth, sigma: {params['sigma_c']}, "
              f"sigma_s: {params['sigma_s']}}}}}\n"
              "outputs: {b.npy: soft}\n") if edit else "outputs: {b.npy: split.base}\n"
    text = (f"version: 1\nnodes:\n  src: {{type: sample, params: {{name: torus, size: {size}}}}}\n"
            f"  split: {{type: bilateral_split, in: {{normals: src.normals}}, params: {params}}}\n"
            + smooth)
    return write_recipe(tmp_path, text)


@pytest.mark.parametrize("params,field", [
    ({"sigma_c": 500, "sigma_s": 0.01}, "sigma_c"),
    ({"sigma_c": 500, "sigma_s": 0.9, "method": "direct"}, "sigma_c"),
    ({"sigma_c": 1, "sigma_s": 0.9, "pre_sigma_c": 500, "pre_sigma_s": 0.01}, "pre_sigma_c"),
])
def test_exact_sums_that_would_take_minutes_are_refused_first(tmp_path, capsys, monkeypatch,
                                                              params, field):
    import nodes.bilateral.exact as exact
    from tests.helpers import run_cli

    ran = []
    monkeypatch.setattr(exact, "exact_kernel", lambda *a: ran.append(1))
    path = _split_recipe(tmp_path, 512, params)
    code, _, err = run_cli(["run", path, "--out", tmp_path / "o", "--no-cache"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "node 'split'" in err and f"{field}:" in err and "min" in err
    assert ran == [] and not (tmp_path / "o").exists()


def test_the_smooth_edit_names_its_own_sigma(tmp_path, capsys):
    from tests.helpers import run_cli

    path = _split_recipe(tmp_path, 512, {"sigma_c": 500, "sigma_s": 0.01}, edit=True)
    code, _, err = run_cli(["run", path, "--out", tmp_path / "o", "--no-cache"], capsys)
    assert code == 2 and "node 'soft'" in err and "sigma:" in err, err


def test_check_cost_counts_the_clipped_windows():
    from nodes.bilateral.exact import TERM_SECONDS, TooCostly, check_cost

    limit = 30.0
    # just under and just over the limit on a 512 x 512 region, windows clipped to it
    count = int(limit / TERM_SECONDS / 512 ** 2)
    check_cost((512, 512), count, 1500, 500.0, 0.01)
    with pytest.raises(TooCostly):
        check_cost((512, 512), count + 1, 1500, 500.0, 0.01)
    # an unclipped window of radius 10 is 21^2 terms a pixel
    count = int(limit / TERM_SECONDS / 21 ** 2)
    check_cost((512, 512), count, 10, 3.3, 0.01)
    with pytest.raises(TooCostly):
        check_cost((512, 512), count + 1, 10, 3.3, 0.01)
    # larger regions may take longer in proportion
    check_cost((1024, 1024), 4 * int(limit / TERM_SECONDS / 21 ** 2), 10, 3.3, 0.01)


def test_direct_on_usual_settings_is_accepted():
    """The direct method at the shipped recipes' sigmas on a whole 1024 px foreground, and at
    sigma_c 15 on 2048 px, stay within the limit."""
    from nodes.blur import radius
    from nodes.bilateral.exact import check_cost

    for sigma_c in (3.0, 6.2, 12.0):
        check_cost((1024, 1024), 1024 * 1024, radius(sigma_c), sigma_c, 0.01)
    check_cost((2048, 2048), 2048 * 2048, radius(15.0), 15.0, 0.01)


# -- the cost model: when the faster paths are taken (both paths give the same bound) -------

def test_bands_are_taken_only_when_their_passes_cost_less():
    from nodes.bilateral.bands import BANDS_PAY, bands_pay

    h, w, r = 400, 300, 10
    # one band over the whole picture, one piece over its whole height: both passes whole,
    # plus the halo: more than BANDS_PAY of two whole passes
    assert not bands_pay([(0, h, 0, w)], [(0, w, 0, h)], h, w, r)
    # a band of 40 rows: a tenth of the rows and the halo
    assert bands_pay([(100, 140, 0, w)], [(0, w, 100, 140)], h, w, r)
    # the bound itself: pieces and bands at exactly BANDS_PAY of the two passes pay
    rows = int(BANDS_PAY * h)
    assert bands_pay([(0, rows, 0, w)], [(0, w, r, rows - r)], h, w, r)
    assert not bands_pay([(0, rows + 1, 0, w)], [(0, w, r, rows - r)], h, w, r)


def test_the_short_series_pays_on_a_smooth_picture_with_a_large_window_only():
    from nodes.bilateral.cost import SERIES_TOL_SMALL_WINDOW, degree_for, short_series_pays
    from nodes.bilateral.series import series_degree

    from tests.helpers import sphere_normals

    n, m = sphere_normals(512, 512)
    unit = np.ascontiguousarray(np.moveaxis(n.astype(np.float32), 2, 0))
    short = series_degree(0.9, SERIES_TOL_SMALL_WINDOW)
    for sigma_c in (9.0, 15.0):  # windows past SMALL_WINDOW: the long series is longer
        k = degree_for(0.9, sigma_c)[0]
        assert short[0] < k and short_series_pays(unit, m, sigma_c, short, k)
    # forty sharp patches: a few pixels to recompute exactly, still far cheaper than the
    # blurs the short series saves
    rng = np.random.default_rng(40)
    patched = unit.copy()
    for _ in range(40):
        y, x = rng.integers(150, 360, 2)
        patched[:, y:y + 12, x:x + 12] = np.array([0.8, 0.0, 0.6], np.float32)[:, None, None]
    assert short_series_pays(patched, m, 9.0, short, degree_for(0.9, 9.0)[0])
    small = np.ascontiguousarray(unit[:, :48, :48])  # too small to predict: the long series
    assert not short_series_pays(small, m[:48, :48], 9.0, short, degree_for(0.9, 9.0)[0])


def test_the_plain_function_s_defaults_are_the_node_s():
    import inspect

    from nodes.bilateral import bilateral_split
    from nodes.bilateral.node import bilateral_split_node

    sig = inspect.signature(bilateral_split).parameters
    for p in bilateral_split_node.spec.params:
        assert sig[p.pyname].default == p.default, p.name


@pytest.mark.parametrize("sigma_s", [0.32, 0.35, 0.9])  # series degrees 11 (direct), 10, 4
def test_the_progress_bar_counts_exactly_the_steps_the_filter_makes(sigma_s):
    from graph.context import Context
    from nodes.bilateral.cost import MAX_DEGREE, degree_for
    from nodes.bilateral.node import bilateral_split_node
    from tests.helpers import sphere_normals

    n, _ = sphere_normals(64, 80)
    seen = []
    ctx = Context(node="split", quiet=True, on_progress=lambda *a: seen.append(a[1:]))
    bilateral_split_node(n.astype(np.float32), 3.0, sigma_s, 0.0, 0.9, "auto", ctx)
    done, total = seen[-1]
    assert done == total and all(d <= total for d, _ in seen)
    k = degree_for(sigma_s, 3.0)[0]
    assert (total == 1) == (k > MAX_DEGREE)  # the direct sums are one step


def test_past_the_largest_series_degree_the_filter_is_the_direct_sum():
    from nodes.bilateral import bilateral_split
    from nodes.bilateral.cost import degree_for
    from tests.helpers import sphere_normals

    n, _ = sphere_normals(40, 52)
    n = n.astype(np.float32)
    assert degree_for(0.32, 3.0)[0] == 11 and degree_for(0.35, 3.0)[0] == 10
    for s, same in ((0.32, True), (0.35, False)):  # degree 10 is still a series
        auto = bilateral_split(n, 3.0, s)[0]
        direct = bilateral_split(n, 3.0, s, method="direct")[0]
        assert np.array_equal(auto, direct) == same
        np.testing.assert_allclose(auto, direct, atol=2e-3)


def test_the_node_s_declared_bounds_at_their_edges():
    """As declared (``relief nodes``): sigma_c in (0, 500], sigma_s in [0.01, 100], pre_sigma_c
    in [0, 500] (0 = no denoising), pre_sigma_s in [0.01, 100]; the three methods; the
    paper's defaults."""
    from graph.errors import ParamError

    spec = bilateral_split_node.spec
    for name, ok, bad in (("sigma_c", [1e-9, 3.0, 500.0], [0.0, -1.0, 500.0 + 1e-9]),
                          ("sigma_s", [0.01, 0.9, 100.0], [0.01 - 1e-9, 100.0 + 1e-9]),
                          ("pre_sigma_c", [0.0, 500.0], [-1e-9, 500.0 + 1e-9]),
                          ("pre_sigma_s", [0.01, 100.0], [0.01 - 1e-9, 100.0 + 1e-9]),
                          ("method", ["auto", "series", "direct"], ["exact", ""])):
        for v in ok:
            assert spec.param(name).check(v) == v
        for v in bad:
            with pytest.raises(ParamError):
                spec.param(name).check(v)
    assert {p.name: p.default for p in spec.params} == {
        "sigma_c": 3.0, "sigma_s": 0.9, "pre_sigma_c": 0.0, "pre_sigma_s": 0.9,
        "method": "auto"}


@pytest.mark.parametrize("cores, threads", [(None, 1), (1, 1), (2, 2), (16, 2)])
def test_the_filter_runs_on_two_threads_where_there_are_two_cores(cores, threads, monkeypatch):
    monkeypatch.setattr(schedule.os, "cpu_count", lambda: cores)
    assert schedule.worker_count() == threads


def test_runs_more_than_2r_background_rows_apart_are_separate_pieces():
    """bands.band_layout: two runs of foreground rows in one band of columns make one piece
    when at most 2 r background rows lie between them (their halos meet), two beyond; each
    band of rows spans its foreground's columns grown by r, clipped to the picture."""
    r = 3
    for gap, count in ((2 * r - 1, 1), (2 * r, 1), (2 * r + 1, 2), (2 * r + 5, 2)):
        fg = np.zeros((40, 20), bool)
        fg[2:5, 6:9] = True
        fg[5 + gap:8 + gap, 10:12] = True
        rows, pieces = bands.band_layout(fg, r)
        if count == 1:
            assert pieces == [(0, 20, 2, 8 + gap)], gap
        else:
            assert pieces == [(0, 20, 2, 5), (0, 20, 5 + gap, 8 + gap)], gap
        assert rows == [(0, 40, 6 - r, 12 + r)]
    fg = np.zeros((10, 9), bool)
    fg[4, 1] = fg[4, 7] = True
    assert bands.band_layout(fg, 2)[0] == [(0, 10, 0, 9)]


def test_sigmas_that_are_not_positive_and_unknown_methods_are_refused():
    n = np.zeros((4, 5, 3), np.float32)
    n[..., 2] = 1.0
    for sc, ss in ((0.0, 0.9), (-1.0, 0.9), (3.0, 0.0), (3.0, -0.5)):
        with pytest.raises(ValueError) as e:
            bilateral_filter(n, sc, ss)
        assert str(e.value) == "sigma_c and sigma_s must be positive"
    with pytest.raises(ValueError) as e:
        bilateral_filter(n, 3.0, 0.9, method="exact")
    assert str(e.value) == "unknown method 'exact'"
    for method in ("auto", "series", "direct"):  # a flat picture stays flat
        assert np.array_equal(bilateral_filter(n, 1.0, 0.9, method), n)


def test_the_short_series_is_taken_exactly_where_its_predicted_cost_is_lower(monkeypatch):
    """cost.short_series_pays, by its cost model: the shorter series saves
    (k_long+2)^2 - (K+2)^2 blurs of 2r+1 taps a pixel, and recomputes the predicted pixels
    (those flagged at 1/PREDICT_SCALE of the size, times PREDICT_SCALE^2 and PREDICT_MARGIN)
    with (2r+1)^2 terms each, a term EXACT_OVER_BLUR taps; at most FEW_PIXELS of them. The
    pass at the reduced size is replaced by one flagging a chosen number of pixels, and the
    pictures straddle the break-even size."""
    f, margin = cost.PREDICT_SCALE, cost.PREDICT_MARGIN
    sigma_c, short, k_long = 9.0, (4, None, 1e-3), 5
    r = math.ceil(3 * sigma_c)
    calls = []

    def flags(count):
        def fake(unit, fg, sc, coeffs, err, progress=None):
            calls.append((unit.shape, fg.shape, sc))
            return None, np.arange(count)
        return fake

    def pays(h, w, count):
        unit = np.zeros((3, h, w), np.float32)
        unit[2] = 1.0
        monkeypatch.setattr(cost, "series_filter", flags(count))
        return cost.short_series_pays(unit, np.ones((h, w), bool), sigma_c, short, k_long)

    saved_per_pixel = ((k_long + 2) ** 2 - (short[0] + 2) ** 2) * (2 * r + 1)
    for count in (1, 2):
        terms = count * f * f * margin * (2 * r + 1) ** 2 * cost.EXACT_OVER_BLUR
        h = 64
        w = int(terms / saved_per_pixel / h)  # h w saved_per_pixel <= terms < h (w + 1) ...
        assert not pays(h, w, count) and pays(h, w + 1, count), count
        assert calls[-1] == ((3, h // f, (w + 1) // f), (h // f, (w + 1) // f), sigma_c / f)
    assert pays(64, 64, 0)
    # however large the picture, at most FEW_PIXELS predicted
    most = int(cost.FEW_PIXELS / (f * f * margin))
    assert pays(1024, 1024, most) and not pays(1024, 1024, most + 1)


def test_the_short_series_is_not_predicted_from_too_little(monkeypatch):
    """No prediction (the longer series) on a picture under 16 PREDICT_SCALE pixels a side, a
    spatial sigma under PREDICT_SCALE, or a foreground that vanishes at the reduced size."""
    called = []
    monkeypatch.setattr(cost, "series_filter", lambda *a: called.append(1) or (None, np.zeros(0)))
    f = cost.PREDICT_SCALE
    short = (4, None, 1e-3)

    def pays(h, w, sigma_c, fg=None):
        unit = np.zeros((3, h, w), np.float32)
        unit[2] = 1.0
        fg = np.ones((h, w), bool) if fg is None else fg
        return cost.short_series_pays(unit, fg, sigma_c, short, 5)

    assert not pays(16 * f - 1, 200, 9.0) and not pays(200, 16 * f - 1, 9.0)
    assert not pays(200, 200, f - 1e-9)
    assert called == []
    sparse = np.zeros((64, 64), bool)
    sparse[::2, ::2] = True  # a quarter of every 4 x 4 block: nothing at a quarter of the size
    assert not pays(64, 64, 9.0, sparse) and called == []
    assert pays(16 * f, 16 * f, float(f)) and called == [1]


@pytest.mark.parametrize("pre_sigma_c, pre_sigma_s, pre_steps", [(1.5, 0.9, None),
                                                                  (1.0, 0.32, 1)])
def test_the_progress_bar_counts_both_passes_of_a_denoised_split(pre_sigma_c, pre_sigma_s,
                                                                 pre_steps):
    """With pre_sigma_c > 0 the node makes two filter passes, the denoising one with its own
    sigmas (a range sigma past the series' degrees: the direct sums, one step), and the bar
    ends at its total."""
    from graph.context import Context
    from tests.helpers import sphere_normals

    n, _ = sphere_normals(64, 80)
    seen = []
    ctx = Context(node="split", quiet=True, on_progress=lambda *a: seen.append(a[1:]))
    bilateral_split_node(n.astype(np.float32), 3.0, 0.9, pre_sigma_c, pre_sigma_s, "auto", ctx)
    done, total = seen[-1]
    main = node._strip_count(64, 80, 0.9, 3.0)
    pre = node._strip_count(64, 80, pre_sigma_s, pre_sigma_c)
    assert pre == (pre_steps or pre)
    assert done == total == main + pre


@pytest.mark.parametrize("method, sigma_s, direct", [("direct", 0.9, True), ("series", 0.32, False),
                                                     ("auto", 0.32, True)])
def test_the_progress_bar_counts_the_steps_of_the_method_asked_for(method, sigma_s, direct):
    """The direct method is one step whatever the series degree would be; the series method
    keeps the series (one step a group) even past MAX_DEGREE."""
    from graph.context import Context
    from tests.helpers import sphere_normals

    n, _ = sphere_normals(40, 48)
    seen = []
    ctx = Context(node="split", quiet=True, on_progress=lambda *a: seen.append(a[1:]))
    bilateral_split_node(n.astype(np.float32), 2.0, sigma_s, 0.0, 0.9, method, ctx)
    done, total = seen[-1]
    assert done == total and (total == 1) == direct


def test_the_filter_works_on_the_foreground_s_box_grown_by_the_window_radius(monkeypatch):
    """filtering.bilateral_filter crops to the foreground's bounding box grown by r on every
    side and clipped to the picture, filters that crop only, and puts it back in place."""
    crops = []
    real = filtering._filter

    def spy(unit, fg, *rest):
        crops.append(fg.copy())
        return real(unit, fg, *rest)

    monkeypatch.setattr(filtering, "_filter", spy)
    sigma_c, r = 1.0, 3
    for (y0, y1, x0, x1) in ((10, 14, 12, 17), (0, 5, 0, 4), (20, 30, 25, 40), (2, 30, 1, 39)):
        n = np.zeros((30, 40, 3), np.float32)
        n[y0:y1, x0:x1] = _unit_rows(y1 - y0, x1 - x0)
        crops.clear()
        out = bilateral_filter(n, sigma_c, 0.9)
        (fg,) = crops
        top, left = max(0, y0 - r), max(0, x0 - r)
        assert fg.shape == (min(30, y1 + r) - top, min(40, x1 + r) - left)
        assert fg[y0 - top:y1 - top, x0 - left:x1 - left].all()
        assert fg.sum() == (y1 - y0) * (x1 - x0)
        assert angle_deg(out, brute_force(n, sigma_c, 0.9))[y0:y1, x0:x1].max() < 0.1
        assert np.all(out[~n.any(axis=2)] == 0)


def _unit_rows(h, w):
    """Unit normals tilting across a h x w patch (all foreground)."""
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    v = np.dstack([0.3 * np.sin(xx), 0.2 * np.cos(yy), np.ones((h, w))])
    return (v / np.linalg.norm(v, axis=2, keepdims=True)).astype(np.float32)


def test_normalise_result_keeps_the_input_where_the_sums_cancelled():
    """vectors.normalise_result: each foreground pixel's sum divided by its length; where a
    sum cancelled to zero (or is not finite) the pixel keeps its own unit normal; background
    stays zero; written into the given array, returned."""
    h, w = 3, 4
    rng = np.random.default_rng(2)
    unit = rng.normal(size=(3, h, w)).astype(np.float32)
    unit /= np.linalg.norm(unit, axis=0, keepdims=True)
    fg = np.ones((h, w), bool)
    fg[0, 0] = False
    unit[:, 0, 0] = 0.0
    acc = (rng.normal(size=(3, h * w)) * 5).astype(np.float32)
    acc[:, 5] = 0.0          # cancelled
    acc[:, 7] = np.nan       # not finite
    acc[:, 0] = 1.0          # background: its sum is ignored
    res = np.zeros((h, w, 3), np.float32)
    got = vectors.normalise_result(acc, unit, fg, res)
    assert got is res
    flat = acc.T.astype(np.float64)
    with np.errstate(invalid="ignore"):  # the cancelled and the NaN sums, replaced below
        want = flat / np.linalg.norm(flat, axis=1, keepdims=True)
    want[5] = unit[:, 1, 1]
    want[7] = unit[:, 1, 3]
    want[0] = 0.0
    np.testing.assert_allclose(got.reshape(-1, 3), want, rtol=1e-6, atol=1e-7)
    assert np.array_equal(vectors.normalise_result(acc, unit, fg), got)


def test_normals_of_any_length_are_renormalised_first():
    """The filter takes the directions of its input: normals scaled by any factor per pixel
    (down to just above FG_EPS) give the result of the unit normals; shorter ones are
    background, in the output too."""
    rng = np.random.default_rng(21)
    n = _unit_rows(14, 16)
    n[5, 7] = [0.0, 0.8, 0.6]  # an edge to keep
    scale = np.exp(rng.uniform(np.log(2e-3), np.log(50.0), (14, 16))).astype(np.float32)
    scaled = n * scale[..., None]
    for method in ("series", "direct"):
        want = bilateral_filter(n, 1.5, 0.9, method)
        got = bilateral_filter(scaled, 1.5, 0.9, method)
        np.testing.assert_allclose(got, want, atol=2e-6)
    short = scaled.copy()
    short[3, 4] = n[3, 4] * 5e-4  # shorter than FG_EPS: background
    got = bilateral_filter(short, 1.5, 0.9)
    bg = n.copy()
    bg[3, 4] = 0.0
    np.testing.assert_allclose(got, bilateral_filter(bg, 1.5, 0.9), atol=2e-6)
    assert np.all(got[3, 4] == 0)


def test_the_sphere_basis_holds_every_monomial_of_its_degree_once_and_no_more():
    from nodes.bilateral.series import _sphere_exponents

    for degree in range(0, 9):
        exps = _sphere_exponents(degree)
        assert len(exps) == len(set(exps)) == (degree + 1) ** 2
        want = {(a, b, c) for c in (0, 1) for a in range(degree + 1) for b in range(degree + 1)
                if a + b + c <= degree}  # z^2 = 1 - x^2 - y^2 on the sphere: c <= 1
        assert set(exps) == want
