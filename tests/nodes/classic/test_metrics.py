"""relief_metrics: the definitions on known cases, plain-loop silhouette step, and the ranking
of a flattened relief below the unflattened one on detail kept."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.classic.cignoni import compress
from nodes.classic.fields import rescale
from nodes.classic.metrics import COLUMNS, metrics, silhouette_step
from tests.helpers import sphere_normals


def _row(table):
    assert table.columns == COLUMNS and len(table.rows) == 1
    return dict(zip(COLUMNS, table.rows[0]))


def _bumpy(h=64, w=72):
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    r = np.hypot(xx - w / 2, yy - h / 2)
    fg = r < 0.42 * min(h, w)
    z = np.where(fg, 20 * np.sqrt(np.clip(1 - (r / (0.45 * min(h, w))) ** 2, 0, 1))
                 + 0.7 * np.sin(xx / 1.2) * np.cos(yy / 1.5), 0.0)
    return z, fg


def test_the_input_against_itself():
    z, fg = _bumpy()
    row = _row(metrics(z, z, fg, "self"))
    assert row["method"] == "self"
    assert row["range"] == pytest.approx(np.ptp(z[fg]))
    assert row["compression"] == pytest.approx(1.0)
    assert row["detail_kept"] == pytest.approx(1.0)
    assert row["angle_median_deg"] == pytest.approx(0.0, abs=1e-4)
    assert row["angle_p90_deg"] == pytest.approx(0.0, abs=1e-4)


def test_linear_compression():
    z, fg = _bumpy()
    row = _row(metrics(compress(z, fg, 0.1, "linear"), z, fg))
    assert row["compression"] == pytest.approx(10.0, rel=1e-4)
    assert row["detail_kept"] > 0.9  # detail squeezed in depth, but all of it still there
    assert row["angle_median_deg"] > 1.0  # the normals seen head-on are flatter


def test_silhouette_step_matches_loops():
    rng = np.random.default_rng(9)
    z = rng.random((9, 10)) * 5
    fg = rng.random((9, 10)) > 0.4
    steps = []
    for i in range(9):
        for j in range(10):
            if not fg[i, j]:
                continue
            for di, dj in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                ii, jj = i + di, j + dj
                if 0 <= ii < 9 and 0 <= jj < 10 and not fg[ii, jj]:
                    steps.append(z[i, j] - 0.0)
    rng_ = np.ptp(z[fg])
    assert silhouette_step(z, fg, rng_) == pytest.approx(np.mean(steps) / rng_)
    box = np.zeros((8, 8))
    box[2:6, 2:6] = 5.0
    assert silhouette_step(box, box > 0, 0.0) is None  # no range, no ratio
    assert silhouette_step(box, box > 0, 5.0) == pytest.approx(1.0)
    box[3, 3] = 7.0
    assert silhouette_step(box, box > 0, 2.0) == pytest.approx(5.0 / 2.0)


def test_reference_given_as_normals():
    n, fg = sphere_normals(40, 48)
    yy, xx = np.mgrid[0:40, 0:48].astype(float)
    x, y = xx - 23.5, 19.5 - yy
    z = np.where(fg, np.sqrt(np.clip(18.0 ** 2 - x * x - y * y, 0, None)), 0.0)
    row = _row(metrics(z, n, fg, "sphere"))
    assert row["compression"] is None
    assert row["angle_median_deg"] < 3.0  # the height's normals are the given ones


def test_flattened_relief_keeps_less_detail():
    from nodes.bilateral import bilateral_split
    from nodes.gradient import normals_to_gradient
    from nodes.samples import build_sample
    from nodes.render_mesh import render_mesh
    from nodes.solve import screened_poisson

    mesh = build_sample("golf")
    r = render_mesh(mesh.vertices, mesh.faces, size=128)
    fg = np.asarray(r.mask)
    n = np.asarray(r.normals)
    base, _ = bilateral_split(n, 3.0, 0.9)
    full = screened_poisson(normals_to_gradient(n, 1.0), fg, None, 0.0, "zero")
    flat = screened_poisson(normals_to_gradient(base, 1.0), fg, None, 0.0, "zero")
    ref = np.asarray(r.height)
    a = _row(metrics(rescale(full, fg, 10.0), ref, fg, "unflattened"))
    b = _row(metrics(rescale(flat, fg, 10.0), ref, fg, "flattened"))
    assert a["detail_kept"] > b["detail_kept"] + 0.1


def test_pixels_without_a_reference_normal_are_left_out():
    """Zero normals in the reference are background: the row is that of the smaller mask."""
    n, fg = sphere_normals(40, 48)
    yy, xx = np.mgrid[0:40, 0:48].astype(float)
    z = np.where(fg, 0.3 * np.sin(xx / 2.0) + 0.02 * xx * yy, 0.0)
    holed = n.copy()
    holed[15:22, 18:30] = 0.0
    inner = fg & (np.abs(holed).sum(-1) > 0)
    assert inner.sum() < fg.sum()
    got = _row(metrics(z, holed, fg, "h"))
    want = _row(metrics(z, holed, inner, "h"))
    assert got == want
    assert got != _row(metrics(z, n, fg, "h"))


def test_the_node_takes_a_height_or_normals_and_refuses_anything_else():
    from graph.errors import InputDataError
    from nodes.classic.metrics import relief_metrics_node

    z, fg = _bumpy(20, 24)
    z = z.astype(np.float32)
    n, _ = sphere_normals(20, 24)
    row = _row(relief_metrics_node.spec.call(height=z, reference=z, mask=fg, label="m" * 300))
    assert row["method"] == "m" * 200 and row["compression"] == pytest.approx(1.0)
    assert _row(metrics(z, z, fg, "m" * 200)) == row
    row = _row(relief_metrics_node.spec.call(height=z, reference=n.astype(np.float32)))
    assert row["compression"] is None
    for bad in (np.zeros((20, 24, 4), np.float32), np.zeros((20, 24), np.int32),
                np.zeros((20, 24, 3), np.uint8), np.zeros(20, np.float32)):
        with pytest.raises(InputDataError) as e:
            relief_metrics_node.spec.call(height=z, reference=bad)
        assert e.value.field == "reference" and "height field or a normal image" in str(e.value)
    for h, ref in ((np.where(fg, np.nan, z), z), (z, np.where(fg, np.inf, z))):
        with pytest.raises(InputDataError) as e:
            relief_metrics_node.spec.call(height=h, reference=ref, mask=fg)
        assert e.value.field == "height" and "non-finite" in str(e.value)
    relief_metrics_node.spec.call(height=np.where(fg, z, np.nan), reference=z, mask=fg)
    with pytest.raises(InputDataError) as e:
        metrics(z, np.zeros((20, 24, 3)), fg)
    assert e.value.field == "mask" and "share no foreground" in str(e.value)


def test_join_tables_keeps_the_port_order_and_names_the_odd_table():
    from graph.errors import InputDataError, ParamError
    from graph.types import Table
    from nodes.classic.metrics import join_tables_node

    t = [Table(("m", "x"), ((k, float(i)),)) for i, k in enumerate("pqr")]
    got = join_tables_node.spec.call(l=t[0], b=t[1], a=t[2])
    assert got.columns == ("m", "x") and got.rows == (("r", 2.0), ("q", 1.0), ("p", 0.0))
    with pytest.raises(InputDataError) as e:
        join_tables_node.spec.call(a=t[0], d=Table(("m", "y"), (("s", 1.0),)))
    assert e.value.field == "in.d" and "table columns differ (m, y)" in str(e.value)
    with pytest.raises(ParamError) as e:
        join_tables_node.spec.check({}, set())
    assert e.value.field == "in"
    join_tables_node.spec.check({}, {"a"})


def test_no_detail_gives_no_correlation():
    """A flat relief has no high-pass: detail_kept is None (not a NaN), for either side."""
    from nodes.classic.metrics import detail_correlation, relief_normals

    yy, xx = np.mgrid[0:16, 0:18].astype(float)
    fg = np.ones((16, 18), bool)
    plane = relief_normals(np.full((16, 18), 2.0), fg)
    bumpy = relief_normals(np.sin(xx) * np.cos(yy / 2), fg)
    assert detail_correlation(plane, bumpy, fg) is None
    assert detail_correlation(bumpy, plane, fg) is None
    assert detail_correlation(bumpy, bumpy, fg) == pytest.approx(1.0)
    assert _row(metrics(np.zeros((16, 18)), 0.3 * xx, fg))["detail_kept"] is None


def test_detail_is_what_a_gaussian_of_two_pixels_removes_and_any_range_divides_the_step():
    """docs/classic.md: hp(n) = n minus its 2 px Gaussian; the silhouette step is divided by
    the relief's range, however small."""
    from nodes.classic.metrics import detail_correlation, relief_normals

    z, fg = _bumpy()
    ref = 0.5 * z + 2.0 * np.cos(np.arange(z.shape[1]) / 3.0)[None, :] * fg
    row = _row(metrics(z, ref, fg))
    want = detail_correlation(relief_normals(z, fg), relief_normals(ref, fg), fg, sigma=2.0)
    assert row["detail_kept"] == pytest.approx(want, rel=1e-12)
    other = detail_correlation(relief_normals(z, fg), relief_normals(ref, fg), fg, sigma=3.0)
    assert abs(other - want) > 1e-3
    box = np.zeros((8, 8))
    box[2:6, 2:6] = 0.25
    assert silhouette_step(box, box > 0, 0.5) == pytest.approx(0.5)
