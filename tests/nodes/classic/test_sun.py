"""equalize_height (Sun et al. 2009): a plain-loop reference, and a flatter histogram."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.classic.fields import inner_slopes
from nodes.classic.sun import equalize, equalize_height_node
from tests.nodes.classic._ref import assert_bounds_are_the_records, assert_defaults_are_the_nodes


def _spline(t):
    t = abs(t)
    if t < 0.5:
        return 0.75 - t * t
    if t < 1.5:
        return 0.5 * (1.5 - t) ** 2
    return 0.0


def _ref(z, fg, bins, window, levels, sub, clip):
    H, W = z.shape
    pts = list(zip(*np.nonzero(fg)))
    lo = min(z[p] for p in pts)
    hi = max(z[p] for p in pts)
    gx, gy = inner_slopes(z, fg)
    slope = np.hypot(gx, gy)
    eps = 1e-3 * (sum(slope[p] for p in pts) / len(pts) + 1e-12)

    def bin_of(v):
        return min(bins - 1, max(0, int((v - lo) / (hi - lo) * bins)))

    cys = list(range(min(sub // 2, H - 1), H, sub))
    cxs = list(range(min(sub // 2, W - 1), W, sub))
    out = np.zeros((H, W))
    for k in range(levels):
        half = (window * 2 ** k) // 2
        cdfs = {}
        for yc in cys:
            for xc in cxs:
                hist = [0.0] * bins
                for i in range(max(0, yc - half), min(H, yc + half + 1)):
                    for j in range(max(0, xc - half), min(W, xc + half + 1)):
                        if fg[i, j]:
                            hist[bin_of(z[i, j])] += slope[i, j] + eps
                total = sum(hist)
                if total == 0:
                    continue
                limit = clip * total / bins
                hist = [min(h, limit) for h in hist]
                s = sum(hist)
                acc, cdf = 0.0, []
                for h in hist:
                    acc += h
                    cdf.append(acc / s)
                cdfs[(yc, xc)] = (cdf, total)
        for i, j in pts:
            num = den = 0.0
            for (yc, xc), (cdf, mass) in cdfs.items():
                # quadratic B-spline weights of the nearest centres, times each window's mass
                w = mass * _spline((i - yc) / sub) * _spline((j - xc) / sub)
                num += w * cdf[bin_of(z[i, j])]
                den += w
            out[i, j] += num / den if den > 0 else 0.0
    return np.where(fg, out / levels * (hi - lo), 0.0)


@pytest.mark.parametrize("bins,window,levels,sub,clip", [(16, 4, 2, 3, 1.0), (40, 6, 1, 5, 2.5)])
def test_matches_loops(bins, window, levels, sub, clip):
    rng = np.random.default_rng(8)
    yy, xx = np.mgrid[0:13, 0:15].astype(float)
    z = 10 * np.sin(xx / 3) + yy + rng.normal(size=(13, 15))
    fg = rng.random((13, 15)) > 0.15
    got = equalize(z, fg, bins, window, levels, sub, clip)
    np.testing.assert_allclose(got, _ref(z, fg, bins, window, levels, sub, clip), atol=1e-4)


def test_histogram_flatter_than_the_input():
    H, W = 96, 128
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    r = np.hypot(xx - 64, yy - 48)
    z = 0.05 * xx + 2 * np.sin(yy / 5)  # a far plate ...
    dome = r < 30
    z[dome] = 80 + 20 * np.sqrt(1 - (r[dome] / 30) ** 2)  # ... and a dome far in front of it
    fg = np.ones((H, W), bool)
    out = equalize(z, fg, bins=1000, window=16, levels=3, sub=8, clip=1.0)

    def unevenness(v):
        h, _ = np.histogram((v - v.min()) / np.ptp(v), bins=20, range=(0, 1))
        return np.abs(h / h.sum() - 1 / 20).sum()

    assert unevenness(out) < 0.5 * unevenness(z)
    # locally the order is kept: just inside the dome's rim stands above just outside it
    inside, outside = (r > 26) & (r < 30), (r > 30) & (r < 34)
    assert out[inside].mean() > out[outside].mean()


def _work_elements(shape, bins, window, levels, sub):
    """Windows and touched elements counted by walking the centres as equalize does."""
    H, W = shape
    from nodes.classic.sun import _centres

    windows = elements = 0
    reach = (3 * sub) // 2
    for k in range(levels):
        half = (window << k) // 2
        for yc in _centres(H, sub):
            for xc in _centres(W, sub):
                rows = min(H, yc + half + 1) - max(0, yc - half)
                cols = min(W, xc + half + 1) - max(0, xc - half)
                # the blend: weights, weighted mapping and weight sum over the centre's reach
                blend = ((min(H, yc + reach + 1) - max(0, yc - reach))
                         * (min(W, xc + reach + 1) - max(0, xc - reach)))
                windows += 1
                elements += rows * cols + 2 * bins + 3 * blend
    return windows, elements


@pytest.mark.parametrize("shape,args", [((40, 56), (100, 8, 2, 4)), ((33, 17), (10, 64, 3, 1)),
                                         ((64, 64), (1000, 32, 1, 16))])
def test_work_estimate_covers_every_window(shape, args):
    from nodes.classic.sun import ELEMENT_SECONDS, WINDOW_SECONDS, work_seconds

    windows, elements = _work_elements(shape, *args)
    # the estimate counts every window and at least every pixel and bin each one touches,
    # and the pixels of its blend
    assert work_seconds(shape, *args) >= windows * WINDOW_SECONDS + elements * ELEMENT_SECONDS


def test_combinations_that_would_run_for_minutes_are_refused_before_work(tmp_path, capsys,
                                                                        monkeypatch):
    import nodes.classic.sun as sun
    from tests.helpers import run_cli, write_recipe

    called = []
    monkeypatch.setattr(sun, "equalize", lambda *a, **k: called.append(1))
    path = write_recipe(tmp_path, """
        version: 1
        nodes:
          src: {type: sample, params: {name: torus, size: 256}}
          eq: {type: equalize_height, in: {height: src.height, mask: src.mask},
               params: {bins: 100000, window: 8192, levels: 8, sub: 1}}
        outputs: {h.npy: eq}
        """)
    code, _, err = run_cli(["run", path, "--out", tmp_path / "o", "--no-cache"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "node 'eq'" in err and "min" in err, err
    assert called == [] and not (tmp_path / "o").exists()


def test_shipped_settings_are_accepted_at_large_sizes():
    from nodes.classic.sun import work_limit, work_seconds

    for side in (256, 512, 1024, 2048, 4096):
        pixels = side * side
        # the sun preset and the compare recipe's settings
        assert work_seconds((side, side), 10000, 32, 4, 16) <= work_limit(pixels)
        assert work_seconds((side, side), 1000, 32, 2, 16) <= work_limit(pixels)
    assert work_limit(100) == work_limit(512 * 512) == 30.0
    assert work_limit(1024 * 1024) == 120.0


def test_the_function_defaults_are_the_nodes_and_the_papers():
    """B 10000, m0 32, n 4, l 16, K 1: the paper's setting, as the seed paper quotes it."""
    names = {"bins": "bins", "window": "window", "levels": "levels", "sub": "sub", "clip": "clip"}
    assert_defaults_are_the_nodes(equalize, equalize_height_node, names)
    spec = equalize_height_node.spec
    assert [spec.param(n).default for n in names] == [10000, 32, 4, 16, 1.0]


def test_the_params_are_bounded_as_recorded():
    assert_bounds_are_the_records(equalize_height_node)


def test_empty_windows_a_flat_foreground_and_the_progress():
    """Windows over the background alone are skipped (the loops agree on a mask with a wide
    empty part); a flat foreground is 0; the progress is told once per scale."""
    rng = np.random.default_rng(9)
    yy, xx = np.mgrid[0:14, 0:20].astype(float)
    z = 5 * np.cos(xx / 2) + yy + rng.normal(size=(14, 20))
    fg = np.zeros((14, 20), bool)
    fg[2:12, 1:8] = True
    fg[5, 17] = True

    class Count:
        n = 0

        def update(self, k=1):
            Count.n += k

    got = equalize(z, fg, 12, 4, 3, 3, 1.5, progress=Count())
    np.testing.assert_allclose(got, _ref(z, fg, 12, 4, 3, 3, 1.5), atol=1e-4)
    assert Count.n == 3 and got.dtype == np.float32
    flat = equalize(np.where(fg, 2.0, 9.0), fg, 12, 4, 2, 3, 1.0)
    assert flat.dtype == np.float32 and not flat.any()
