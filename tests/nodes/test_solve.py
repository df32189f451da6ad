"""The screened Poisson solve: against an independent least-squares solve of the energy, round
trips of analytic heights, the measured vase gradients, the paper's lambda / h behaviour and the
real normal maps."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from graph.context import Context
from graph.errors import InputDataError
from nodes.gradient import normals_to_gradient
from nodes.h_function import h_function
from nodes.solve import screened_poisson, solve_node, system_matrix, system_rhs
from tests.nodes.test_solve_multigrid import level_matrix


# ----------------------------------------------------------------------------- helpers

def normals_of(zx, zy, mask=None):
    """n = normalize(-dz/dx, -dz/dy, 1) from analytic derivatives (y up); background zero."""
    n = np.stack([-zx, -zy, np.ones_like(zx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    if mask is not None:
        n[~mask] = 0
    return n.astype(np.float32)


def energy_solution(g, mask, h, lam, boundary):
    """Minimise the energy by sparse least squares, written from the energy itself: one row per
    counted edge (z_q - z_p = mean gradient on the edge, or the foreground sample toward the
    background) and one row lambda (z_p - h_p) per foreground pixel."""
    H, W = mask.shape
    idx = -np.ones((H, W), int)
    idx[mask] = np.arange(mask.sum())
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    gx, gy = g[..., 0].astype(float), g[..., 1].astype(float)
    for i in range(H):
        for j in range(W):
            if not mask[i, j]:
                continue
            # edge to the right (+x) and edge to the row above (+y)
            for (qi, qj, comp) in ((i, j + 1, gx), (i - 1, j, gy)):
                inside = 0 <= qi < H and 0 <= qj < W
                if inside and mask[qi, qj]:
                    target = 0.5 * (comp[i, j] + comp[qi, qj])
                    rows += [r, r]; cols += [idx[qi, qj], idx[i, j]]; vals += [1.0, -1.0]
                elif boundary == "zero":
                    target = comp[i, j]
                    rows += [r]; cols += [idx[i, j]]; vals += [-1.0]
                else:
                    continue
                rhs.append(target); r += 1
            # edges to the left and below, toward the background only (others counted above)
            if boundary == "zero":
                for (qi, qj, comp) in ((i, j - 1, gx), (i + 1, j, gy)):
                    inside = 0 <= qi < H and 0 <= qj < W
                    if not (inside and mask[qi, qj]):
                        rows += [r]; cols += [idx[i, j]]; vals += [1.0]
                        rhs.append(comp[i, j]); r += 1
    if lam > 0:
        for i, j in zip(*np.nonzero(mask)):
            rows += [r]; cols += [idx[i, j]]; vals += [lam]
            rhs.append(lam * (0.0 if h is None else h[i, j])); r += 1
    D = sp.csr_matrix((vals, (rows, cols)), shape=(r, int(mask.sum())))
    sol = sla.lsqr(D, np.array(rhs), atol=1e-14, btol=1e-14, iter_lim=20000)[0]
    z = np.zeros((H, W))
    z[mask] = sol
    return z


def disc(n, radius, cx=None, cy=None):
    yy, xx = np.mgrid[:n, :n] + 0.5
    cx = n / 2 if cx is None else cx
    cy = n / 2 if cy is None else cy
    return (xx - cx) ** 2 + (yy - cy) ** 2 < radius ** 2


# ----------------------------------------------------------------------------- exactness

@pytest.mark.parametrize("boundary", ["zero", "free"])
@pytest.mark.parametrize("lam", [0.0, 0.3])
def test_matches_least_squares_of_the_energy(boundary, lam):
    rng = np.random.default_rng(3)
    H, W = 23, 30
    mask = disc(30, 11, 15, 11)[:H, :W] | (rng.random((H, W)) < 0.08)
    mask[20:, 2:9] = True  # a second component
    g = rng.normal(size=(H, W, 2))
    h = rng.normal(size=(H, W)) * 3
    z = screened_poisson(g, mask, h, lam, boundary, tol=1e-12)
    ref = energy_solution(g, mask, h, lam, boundary)
    if boundary == "free" and lam == 0:
        # defined up to a constant per component; the solver gives each a zero mean
        import scipy.ndimage as ndi
        lab, k = ndi.label(mask)
        for c in range(1, k + 1):
            sel = lab == c
            ref[sel] -= ref[sel].mean()
            assert abs(z[sel].mean()) < 1e-9
    np.testing.assert_allclose(z, ref, atol=1e-7 * max(1, np.abs(ref).max()))
    assert np.all(z[~mask] == 0)


@pytest.mark.parametrize("boundary", ["zero", "free"])
@pytest.mark.parametrize("lam", [0.0, 0.2])
def test_transform_path_equals_multigrid(boundary, lam):
    rng = np.random.default_rng(5)
    g = rng.normal(size=(40, 57, 2))
    h = rng.normal(size=(40, 57))
    info_t, info_m = {}, {}
    zt = screened_poisson(g, None, h, lam, boundary, method="transform", info=info_t)
    zm = screened_poisson(g, None, h, lam, boundary, method="multigrid", tol=1e-11, info=info_m)
    assert info_t["method"] == "transform" and info_m["method"] == "multigrid"
    np.testing.assert_allclose(zt, zm, atol=1e-7 * np.abs(zt).max())
    assert info_t["residual"] < 1e-10


# ----------------------------------------------------------------------------- round trips

def test_round_trip_bump_whole_image():
    n, peak, s = 128, 20.0, 14.0
    yy, xx = np.mgrid[:n, :n] + 0.5
    x, y = xx - n / 2, -(yy - n / 2)
    z = peak * np.exp(-(x ** 2 + y ** 2) / (2 * s * s))
    zx, zy = -x / s ** 2 * z, -y / s ** 2 * z
    g = normals_to_gradient(normals_of(zx, zy), alpha=-1)
    out = solve_node.spec.call(gradient=g, lambda_=0.0, boundary="zero")
    assert out.dtype == np.float32
    rmse = np.sqrt(np.mean((out - z) ** 2))
    assert rmse <= 0.01 * peak


def test_round_trip_bump_in_disc_zero_boundary():
    n, R, peak = 150, 60.0, 25.0
    mask = disc(n, R)
    yy, xx = np.mgrid[:n, :n] + 0.5
    x, y = xx - n / 2, -(yy - n / 2)
    t = np.clip(1 - (x ** 2 + y ** 2) / R ** 2, 0, None)
    z = peak * t ** 2
    zx, zy = peak * 2 * t * (-2 * x / R ** 2), peak * 2 * t * (-2 * y / R ** 2)
    nrm = normals_of(zx, zy, mask)
    g = normals_to_gradient(nrm, alpha=-1)
    out = solve_node.spec.call(gradient=g, mask=mask, lambda_=0.0, boundary="zero")
    rmse = np.sqrt(np.mean((out[mask] - z[mask]) ** 2))
    assert rmse <= 0.01 * peak
    assert np.all(out[~mask] == 0.0)


def test_round_trip_through_height_to_normals_style_differences():
    """Central differences of a sampled height (as the project's height_to_normals takes them)
    integrate back too."""
    n = 96
    yy, xx = np.mgrid[:n, :n] + 0.5
    z = 10 * np.sin(xx / 9.0) * np.cos(yy / 13.0)
    d_row, d_col = np.gradient(z)
    g = normals_to_gradient(normals_of(d_col, -d_row), alpha=-1)
    out = screened_poisson(g, None, None, 0.0, "free")
    err = (out - out.mean()) - (z - z.mean())
    assert np.sqrt(np.mean(err ** 2)) < 0.01 * np.ptp(z)


def test_vase_free_boundary(shared_data):
    import scipy.io

    d = scipy.io.loadmat(shared_data / "depth" / "vase.mat")
    u, p, q, mask = d["u"], d["p"], d["q"], d["mask"].astype(bool)
    # p = du/drow, q = du/dcol; the y of docs/conventions.md is up: dz/dx = q, dz/dy = -p
    nrm = normals_of(q, -p, mask)
    g = normals_to_gradient(nrm, alpha=-1)
    info = {}
    z = screened_poisson(g, mask, None, 0.0, "free", info=info)
    err = z[mask] - u[mask]
    err -= err.mean()
    rmse = float(np.sqrt(np.mean(err ** 2)))
    assert rmse <= 0.2, rmse
    assert info["method"] == "multigrid" and info["residual"] <= 1e-6
    # the zero boundary flattens the rim instead: a much larger error
    z0 = screened_poisson(g, mask, None, 0.0, "zero")
    e0 = z0[mask] - u[mask]
    assert np.sqrt(np.mean((e0 - e0.mean()) ** 2)) > 5 * rmse


# ----------------------------------------------------------------------------- the paper's behaviour

def sphere_normals(n, R):
    mask = disc(n, R)
    yy, xx = np.mgrid[:n, :n] + 0.5
    x, y = xx - n / 2, -(yy - n / 2)
    z2 = np.clip(R * R - x * x - y * y, 0, None)
    nrm = np.stack([x, y, np.sqrt(z2)], -1) / R
    nrm[~mask] = 0
    return nrm.astype(np.float32), mask


def test_height_range_shrinks_as_lambda_grows():
    nrm, mask = sphere_normals(96, 40)
    g = normals_to_gradient(nrm, alpha=1.0)
    h = h_function(mask.shape, "constant", value=0.0)
    ranges = [np.ptp(screened_poisson(g, mask, h, lam, "zero")[mask])
              for lam in (0.0, 0.1, 0.5, 1.0)]
    assert all(a > b for a, b in zip(ranges, ranges[1:])), ranges
    assert ranges[-1] < 0.2 * ranges[0]


def test_large_lambda_pulls_onto_a_dome():
    nrm, mask = sphere_normals(96, 40)
    g = normals_to_gradient(nrm, alpha=1.0)
    dome = h_function(mask.shape, "dome", height=30.0, radius=40)
    z = screened_poisson(g, mask, dome, 10.0, "zero")
    assert np.max(np.abs(z - dome)[mask]) < 0.05 * 30
    z_weak = screened_poisson(g, mask, dome, 0.01, "zero")
    assert np.mean(np.abs(z_weak - dome)[mask]) > 3 * np.mean(np.abs(z - dome)[mask])


def test_steps_make_distinct_layers():
    n = 80
    mask = np.zeros((n, n), bool)
    mask[8:72, 8:72] = True
    labels = np.zeros((n, n), np.int32)
    labels[8:72, 40:72] = 1
    labels[30:50, 15:30] = 2
    h = h_function((n, n), "steps", levels=[0.0, 10.0, 25.0], labels=labels, mask=mask)
    g = np.zeros((n, n, 2), np.float32)  # a flat normal image: the layers come from h alone
    z = screened_poisson(g, mask, h, 0.5, "free")
    means = [z[mask & (labels == k)].mean() for k in range(3)]
    assert means[0] < means[1] < means[2]
    assert means[1] - means[0] > 7 and means[2] - means[0] > 18
    # without h (lambda 0) everything is flat
    assert np.ptp(screened_poisson(g, mask, h, 0.0, "free")[mask]) < 1e-9


def test_larger_alpha_flattens():
    nrm, mask = sphere_normals(96, 40)
    ranges = [np.ptp(screened_poisson(normals_to_gradient(nrm, a), mask, None, 0, "zero"))
              for a in (-1.0, 0.0, 1.0, 2.0)]
    assert all(a > b for a, b in zip(ranges, ranges[1:])), ranges


def test_free_lambda_zero_fixes_each_component_mean_and_isolated_pixels():
    rng = np.random.default_rng(0)
    mask = np.zeros((40, 40), bool)
    mask[2:15, 2:15] = True
    mask[20:38, 18:35] = True
    mask[30, 5] = True  # an isolated pixel: no equation, set to 0
    g = rng.normal(size=(40, 40, 2))
    z = screened_poisson(g, mask, None, 0.0, "free")
    assert abs(z[2:15, 2:15].mean()) < 1e-9 and abs(z[20:38, 18:35].mean()) < 1e-9
    assert z[30, 5] == 0.0 and np.all(np.isfinite(z))


def test_free_with_lambda_takes_its_level_from_h():
    mask = disc(64, 25)
    g = np.zeros((64, 64, 2))
    h = np.full((64, 64), 7.0)
    z = screened_poisson(g, mask, h, 0.2, "free")
    np.testing.assert_allclose(z[mask], 7.0, atol=1e-4)


def test_thin_and_odd_shapes():
    rng = np.random.default_rng(1)
    for H, W in ((1, 50), (2, 300), (300, 3), (5, 1), (1, 1), (257, 129)):
        mask = rng.random((H, W)) < 0.7
        mask.flat[0] = True
        g = rng.normal(size=(H, W, 2))
        for boundary in ("zero", "free"):
            z = screened_poisson(g, mask, None, 0.0, boundary, tol=1e-10)
            ref = energy_solution(g, mask, None, 0.0, boundary) if H * W <= 700 else None
            assert np.all(np.isfinite(z))
            if ref is not None and boundary == "zero":
                np.testing.assert_allclose(z, ref, atol=1e-6 * max(1, np.abs(ref).max()))


# ----------------------------------------------------------------------------- node errors

def test_node_refuses_bad_data():
    g = np.zeros((8, 8, 2), np.float32)
    with pytest.raises(InputDataError) as e:
        solve_node.spec.call(gradient=g, mask=np.zeros((8, 8), bool))
    assert e.value.field == "mask"
    bad = g.copy()
    bad[3, 3, 0] = np.nan
    with pytest.raises(InputDataError) as e:
        solve_node.spec.call(gradient=bad)
    assert e.value.field == "gradient"
    m = np.ones((8, 8), bool)
    m[3, 3] = False
    solve_node.spec.call(gradient=bad, mask=m)  # NaN on the background is ignored
    hbad = np.zeros((8, 8), np.float32)
    hbad[0, 0] = np.inf
    with pytest.raises(InputDataError) as e:
        solve_node.spec.call(gradient=g, h=hbad, lambda_=0.5)
    assert e.value.field == "h" and "h has non-finite values" in str(e.value)
    with pytest.raises(InputDataError) as e:  # both: the gradient is named
        solve_node.spec.call(gradient=bad, h=hbad, lambda_=0.5)
    assert e.value.field == "gradient" and "the gradient has" in str(e.value)


def test_solve_is_declared_as_the_spec_says():
    spec = solve_node.spec
    assert [p.name for p in spec.inputs] == ["gradient", "h", "mask"]
    assert spec.param("lambda").default == 0.0 and spec.param("boundary").default == "zero"
    assert set(spec.param("boundary").choices) == {"zero", "free"}


# ----------------------------------------------------------------------------- real normal maps

def read_normal_map(folder, step):
    import cv2

    bgr = cv2.imread(str(folder / "normal_map.png"), cv2.IMREAD_UNCHANGED)
    rgb = bgr[..., ::-1][..., :3]
    cmax = 65535.0 if rgb.dtype == np.uint16 else 255.0
    n = 2.0 * rgb.astype(np.float64) / cmax - 1.0
    m = cv2.imread(str(folder / "mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    n, m = n[::step, ::step], m[::step, ::step]
    length = np.linalg.norm(n, axis=-1)
    m &= (length > 0.5) & (length < 1.5)
    n = np.where(m[..., None], n / np.maximum(length, 1e-12)[..., None], 0.0)
    return n.astype(np.float32), m


def test_real_normal_maps(shared_data):
    folders = sorted(p for p in (shared_data / "normals").iterdir()
                     if (p / "normal_map.png").exists())
    assert folders
    for folder in folders:
        n, m = read_normal_map(folder, 2 if folder.name.startswith("diligent") else 1)
        if max(m.shape) > 300:
            n, m = n[::2, ::2], m[::2, ::2]
        ctx = Context(quiet=True)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for alpha, boundary, lam in ((1.0, "zero", 0.0), (-1.0, "free", 0.0),
                                         (2.0, "free", 0.1)):
                g = normals_to_gradient(n, alpha)
                assert np.all(np.isfinite(g))
                z = solve_node.spec.call(gradient=g, mask=m, lambda_=lam, boundary=boundary, ctx=ctx)
                assert np.all(np.isfinite(z)), folder.name
                assert np.all(z[~m] == 0)
                assert np.ptp(z[m]) > 0
        assert ctx.warnings == [], (folder.name, ctx.warnings)


def test_many_small_components_with_a_weak_h_converge():
    """Free boundary, small lambda, a speckled mask of hundreds of tiny components: each
    component's constant is nearly free; the solve still converges (and to the right answer)."""
    rng = np.random.default_rng(7)
    mask = rng.random((96, 96)) < 0.5
    g = rng.normal(size=(96, 96, 2))
    h = rng.normal(size=(96, 96))
    info = {}
    z = screened_poisson(g, mask, h, 1e-3, "free", tol=1e-9, info=info)
    assert info["residual"] <= 1e-9 and info["iterations"] < 100
    A = system_matrix(mask, 1e-3, "free")
    b, _, fg = system_rhs(g, mask, h, 1e-3, "free")
    ref = sla.spsolve(A.tocsc(), b[fg])
    np.testing.assert_allclose(z[fg], ref, atol=1e-6 * np.abs(ref).max())


@pytest.mark.parametrize("boundary,lam", [("zero", 0.05), ("free", 0.3), ("free", 0.0)])
def test_a_kept_hierarchy_gives_the_cold_solve_bit_for_bit(boundary, lam):
    """The multigrid hierarchy is kept for the next solve of the same mask, boundary and
    lambda: that solve (another gradient) equals a solve from a new hierarchy exactly, and a
    new mask or lambda gets a hierarchy of its own."""
    from nodes.solve import poisson

    yy, xx = np.mgrid[0:61, 0:47]
    mask = (xx - 23) ** 2 + (yy - 30) ** 2 < 22 ** 2
    mask[5:9, 3:6] = True  # a second component
    rng = np.random.default_rng(3)
    g1, g2 = rng.normal(size=(2, 61, 47, 2)).astype(np.float32)
    poisson._HIERARCHIES.clear()
    screened_poisson(g1, mask, None, lam, boundary)
    kept = poisson._HIERARCHIES.get((poisson.digest(mask), boundary, float(lam) ** 2))
    assert kept is not None
    info = {}
    again = screened_poisson(g2, mask, None, lam, boundary, info=info)
    assert info["residual"] <= 1e-6
    assert poisson._HIERARCHIES.get((poisson.digest(mask), boundary, float(lam) ** 2)) is kept
    poisson._HIERARCHIES.clear()
    assert np.array_equal(again, screened_poisson(g2, mask, None, lam, boundary))
    # another mask, another lambda: other systems, solved as well as cold ones
    other = mask.copy()
    other[30, 23] = False
    for m, l in ((other, lam), (mask, lam + 0.1)):
        got = screened_poisson(g2, m, None, l, boundary)
        poisson._HIERARCHIES.clear()
        assert np.array_equal(got, screened_poisson(g2, m, None, l, boundary))


def test_a_new_system_lets_the_kept_hierarchies_go_first():
    """A solve that needs a new hierarchy drops the kept ones before building it (its arrays
    reuse their memory): afterwards only the new system's hierarchy is kept."""
    from nodes.solve import poisson

    mask = np.zeros((40, 30), bool)
    mask[5:35, 4:26] = True
    g = np.random.default_rng(4).normal(size=(40, 30, 2)).astype(np.float32)
    poisson._HIERARCHIES.clear()
    screened_poisson(g, mask, None, 0.1, "zero")
    screened_poisson(g, mask, None, 0.2, "zero")
    key = (poisson.digest(mask), "zero", 0.2 ** 2)
    assert list(poisson._HIERARCHIES._items) == [key]
    screened_poisson(g * 2, mask, None, 0.2, "zero")  # the same system: kept, not rebuilt
    assert list(poisson._HIERARCHIES._items) == [key]
    poisson._HIERARCHIES.clear()


def _small_hierarchy(boundary="zero", lam=0.1, bands=None):
    from nodes.solve.assembly import assemble_padded
    from nodes.solve.multigrid import Multigrid

    yy, xx = np.mgrid[0:57, 0:44]
    mask = ((xx - 20) ** 2 + (yy - 27) ** 2 < 19 ** 2) & ~((xx - 24) ** 2 + (yy - 20) ** 2 < 16)
    g = np.random.default_rng(11).normal(size=(57, 44, 2))
    act, diag, b, _ = assemble_padded(g, mask, None, lam, boundary)
    return Multigrid(act, diag, d0=4.0 + lam * lam, bands=bands), act, diag, b


@pytest.mark.parametrize("bands", [1, 2, 4])
def test_fused_level0_sweeps_equal_the_separate_steps(bands):
    """The first forward sweep (x taken as 0, the residual written behind it) and the first
    backward sweep (the coarse correction added row by row ahead of it) give exactly what
    clearing x, sweeping, computing the residual, and prolonging then sweeping give, also
    when the grid is swept in bands."""
    from nodes.solve import multigrid as M

    mg, act, diag, b = _small_hierarchy(bands=bands)
    assert len(mg.sep) == bands - 1
    lev, nxt = mg.levels[0], mg.levels[1]
    on = act > 0
    garbage = np.where(on, 7.5, 0.0)  # active values that must not be read
    x1, r1 = garbage.copy(), np.zeros_like(b)
    M._gs0_forward(mg.segs, mg.part, mg.sep, lev.idiag, diag, x1, b, r1, True, True)
    x2, r2 = np.zeros_like(b), np.zeros_like(b)
    M._gs0_forward(mg.segs, mg.part, mg.sep, lev.idiag, diag, x2, b, r2, False, False)
    assert np.array_equal(x1, x2)
    A = system_matrix(on[1:-1, 1:-1], 0.1)
    want = b[1:-1, 1:-1][on[1:-1, 1:-1]] - A @ x2[1:-1, 1:-1][on[1:-1, 1:-1]]
    np.testing.assert_allclose(r1[1:-1, 1:-1][on[1:-1, 1:-1]], want, rtol=0, atol=1e-12)
    assert np.all(r1[~on] == 0)
    xc = np.random.default_rng(2).normal(size=nxt.act.shape) * (nxt.act > 0)
    y1 = x2.copy()
    M._gs0_backward(mg.segs, mg.part, mg.sep, lev.idiag, y1, b, xc, lev.cy, lev.cx, True)
    y2 = x2.copy()
    M._prolong_rows(act, xc, y2, lev.cy, lev.cx, 1, act.shape[0] - 1)
    M._gs0_backward(mg.segs, mg.part, mg.sep, lev.idiag, y2, b, xc, lev.cy, lev.cx, False)
    assert np.array_equal(y1, y2)


def _gauss_seidel(A, b, x, order, inv=None):
    """Textbook Gauss-Seidel: x_k = (b_k - sum_{l != k} A_kl x_l) / A_kk, k in ``order``
    (``inv``: the inverse diagonal to use, as the kernel stores it)."""
    A = A.tocsr()
    x = x.copy()
    inv = 1.0 / A.diagonal() if inv is None else inv
    for k in order:
        row = A.getrow(k)
        off = row.dot(x)[0] - A[k, k] * x[k]
        x[k] = (b[k] - off) * inv[k]
    return x


@pytest.mark.parametrize("bands", [2, 4])
def test_banded_sweeps_are_gauss_seidel_in_band_then_separator_order(bands):
    """The bands' sweeps side by side are Gauss-Seidel in one order of the points: the bands in
    reading order, then the separator rows; the backward sweep is the exact reverse. Checked
    against a textbook sweep of the sparse matrix, on level 0 and on a 9-point level."""
    from nodes.solve import multigrid as M

    mg, act, diag, b = _small_hierarchy(bands=bands)
    lev = mg.levels[0]
    on = act > 0
    ii, jj = np.nonzero(on)  # reading order of the active points
    A = system_matrix(on[1:-1, 1:-1], 0.1)
    seps = set(lev.seps.tolist())
    order = [k for k in range(len(ii)) if ii[k] not in seps]
    order += [k for k in range(len(ii)) if ii[k] in seps]
    rng = np.random.default_rng(8)
    x0 = np.where(on, rng.normal(size=act.shape), 0.0)
    want = _gauss_seidel(A, b[on], x0[on], order)
    got = x0.copy()
    M._gs0_forward(mg.segs, mg.part, mg.sep, lev.idiag, diag, got, b, lev.r, False, False)
    np.testing.assert_allclose(got[on], want, rtol=0, atol=1e-12)
    want = _gauss_seidel(A, b[on], x0[on], order[::-1])
    got = x0.copy()
    M._gs0_backward(mg.segs, mg.part, mg.sep, lev.idiag, got, b, got, lev.cy, lev.cx, False)
    np.testing.assert_allclose(got[on], want, rtol=0, atol=1e-12)
    # a coarse level, 9-point, in bands when it has rows enough
    lv = mg.levels[1]
    assert len(lv.lo) == bands
    onc = lv.act > 0
    ci, cj = np.nonzero(onc)
    Ac = level_matrix(lv)  # unknowns in reading order, as ci, cj list them
    seps = set(lv.seps.tolist())
    order = [k for k in range(len(ci)) if ci[k] not in seps]
    order += [k for k in range(len(ci)) if ci[k] in seps]
    bc = np.where(onc, rng.normal(size=onc.shape), 0.0)
    for forward in (True, False):
        x0 = np.where(onc, rng.normal(size=onc.shape), 0.0)
        want = _gauss_seidel(Ac, bc[onc], x0[onc], order if forward else order[::-1],
                             lv.idiag[onc])
        got = x0.copy()
        mg._smooth(lv, got, bc, forward)
        np.testing.assert_allclose(got[onc], want, rtol=0, atol=1e-12)


def test_row_bands_split_the_points_evenly_and_keep_rows_apart():
    from nodes.solve.multigrid import BAND_POINTS, _row_parts

    rng = np.random.default_rng(3)
    counts = np.concatenate(([0], rng.integers(0, 900, size=400), [0]))
    for bands in (2, 4):
        lo, hi, seps = _row_parts(counts, bands)
        assert len(lo) == bands and np.array_equal(hi[:-1], seps)
        assert lo[0] == 1 and hi[-1] == len(counts) - 1
        assert np.all(lo[1:] == seps + 1) and np.all(hi - lo >= 3)
        share = np.array([counts[a:b].sum() for a, b in zip(lo, hi)]) / counts.sum()
        assert np.all(np.abs(share - 1 / bands) < 0.01)
    # by size alone: a small grid is one band, a large one four; too few rows, fewer bands
    assert len(_row_parts(np.full(12, 100))[0]) == 1
    assert len(_row_parts(np.full(402, 4 * BAND_POINTS // 400 + 1))[0]) == 4
    assert len(_row_parts(np.full(12, 10 ** 6))[0]) == 2
    assert len(_row_parts(np.full(6, 10 ** 6))[0]) == 1


def test_a_solve_gives_the_same_bytes_on_one_thread_or_two():
    """The bands and the conjugate gradients' pieces depend on the grid only: a large solve
    (four bands on its finest levels) is the same on any number of threads."""
    import numba

    yy, xx = np.mgrid[0:360, 0:320]
    mask = (xx - 160) ** 2 / 155 ** 2 + (yy - 180) ** 2 / 175 ** 2 < 1
    assert mask.sum() >= 4 * 16384
    g = np.random.default_rng(6).normal(size=(360, 320, 2)).astype(np.float32)
    before = numba.get_num_threads()
    out = []
    try:
        for n in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(n)
            out.append(screened_poisson(g, mask, None, 0.05, "zero"))
            out.append(screened_poisson(g, mask, None, 0.3, "free"))
    finally:
        numba.set_num_threads(before)
    assert all(np.array_equal(a, b) for a, b in zip(out[:2], out[2:]))


@pytest.mark.parametrize("boundary,lam", [("zero", 0.1), ("zero", 0.0), ("free", 0.5)])
@pytest.mark.parametrize("bands", [None, 2, 4])
def test_the_v_cycle_is_a_symmetric_positive_operator(boundary, lam, bands):
    """What conjugate gradients needs of its preconditioner: u . V v = v . V u (up to the
    rounding of the coarse stencils, stored in float32), u . V u > 0; also in bands."""
    mg, act, diag, b = _small_hierarchy(boundary, lam, bands)
    on = act > 0
    rng = np.random.default_rng(5)
    u, v = (np.where(on, rng.normal(size=act.shape), 0.0) for _ in range(2))
    Vu = mg.cycle(u, np.zeros_like(u)).copy()
    Vv = mg.cycle(v, np.zeros_like(v)).copy()
    assert abs(np.sum(u * Vv) - np.sum(v * Vu)) < 1e-6 * np.sqrt(np.sum(u * Vu) * np.sum(v * Vv))
    assert np.sum(u * Vu) > 0 and np.sum(v * Vv) > 0
    assert np.all(Vu[~on] == 0)


def test_node_refuses_a_mask_or_h_of_another_size():
    g = np.zeros((8, 9, 2), np.float32)
    for kw, field in (({"mask": np.ones((9, 8), bool)}, "mask"),
                      ({"h": np.zeros((8, 8), np.float32), "lambda_": 0.5}, "h")):
        with pytest.raises(InputDataError) as e:
            solve_node.spec.call(gradient=g, **kw)
        assert e.value.field == field and "9 x 8" in str(e.value)


def test_node_names_both_sizes_when_they_differ_and_bounds_its_params():
    from graph.errors import ParamError

    g = np.zeros((8, 9, 2), np.float32)
    with pytest.raises(InputDataError) as e:
        solve_node.spec.call(gradient=g, mask=np.ones((6, 7), bool))
    assert "mask is 7 x 6, the gradient 9 x 8" in str(e.value)
    spec = solve_node.spec
    for name, ok, bad in (("lambda", (0.0, 1e6), (-1e-9, 1e6 + 1e-3)),
                          ("tol", (1e-300, 0.999), (0.0, 1.0)),
                          ("maxiter", (1, 100_000), (0, 100_001))):
        for v in ok:
            spec.param(name).check(v)
        for v in bad:
            with pytest.raises(ParamError):
                spec.param(name).check(v)


def test_node_reads_h_only_when_lambda_weighs_it():
    """At lambda 0 h is not part of the energy: non-finite values in it are no error and the
    result is that of no h; off the foreground they never matter."""
    rng = np.random.default_rng(12)
    g = rng.normal(size=(9, 10, 2)).astype(np.float32)
    h = np.zeros((9, 10), np.float32)
    h[4, 4] = np.nan
    mask = np.ones((9, 10), bool)
    mask[0, 0] = False
    out = solve_node.spec.call(gradient=g, h=h, mask=mask, lambda_=0.0)
    assert np.array_equal(out, solve_node.spec.call(gradient=g, mask=mask))
    h[4, 4] = 0.0
    h[0, 0] = np.inf
    solve_node.spec.call(gradient=g, h=h, mask=mask, lambda_=0.5)
