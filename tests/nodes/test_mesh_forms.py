"""The mesh node's forms: sunken reliefs, shaped and fitted plates, offset outlines, rims."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

from nodes.mesh import check_solid, map_heights, relief_mesh, top_surface
from tests.helpers import run_cli, write_recipe
from tests.nodes._plan import assert_refused

H, W = 48, 64
WIDTH, DEPTH, BASE = 64.0, 4.0, 2.0  # 1 mm per pixel


def _scene():
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = (yy - 24.0) ** 2 / 15.0 ** 2 + (xx - 30.0) ** 2 / 20.0 ** 2
    mask = r2 < 1
    z = np.where(mask, 12 * np.sqrt(np.clip(1 - r2, 0, 1)) + np.sin(xx / 2.0), 0.0)
    return z.astype(np.float32), mask


def _solid(mesh):
    """Read back by trimesh and manifold3d: closed, consistently wound, outward (positive
    volume), every edge used once each way."""
    t = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
    assert t.is_watertight and t.is_winding_consistent
    assert t.volume > 0
    check_solid(mesh)
    e = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    assert len(set(map(tuple, e.tolist()))) == len(e)
    return t


FORMS = [dict(crop=c, plate=p, style=s, margin_mm=m, rim_mm=r, simplify_mm=t)
         for c, p, s, m, r, t in itertools.product(
             ("plate", "fit", "mask"), ("rectangle", "rounded", "ellipse"),
             ("raised", "sunken"), (0.0, 3.0), (0.0, 2.5), (0.0, 0.05))
         if not (c == "mask" and p != "rectangle")
         and not (c == "mask" and s == "sunken" and m == 0)]


@pytest.mark.parametrize("form", FORMS, ids=lambda f: "-".join(str(v) for v in f.values()))
def test_every_form_is_a_closed_outward_solid_in_mm(form):
    z, mask = _scene()
    groove = 1.5 if form["style"] == "sunken" else 0.0
    m = relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE, corner_mm=6.0,
                    groove_mm=groove, **form)
    t = _solid(m)
    (x0, y0, z0), (x1, y1, z1) = t.bounds
    assert z0 == 0.0
    rim_top = (BASE + DEPTH if form["style"] == "sunken" else BASE) + DEPTH
    assert z1 <= (rim_top if form["rim_mm"] else BASE + DEPTH) + 1e-9
    if form["crop"] == "plate":
        # inscribed in the picture: 64 x 48 mm
        assert x0 >= -1e-9 and y0 >= -1e-9 and x1 <= WIDTH + 1e-9 and y1 <= H + 1e-9
        assert x1 - x0 == pytest.approx(WIDTH, abs=0.02)
        assert y1 - y0 == pytest.approx(H, abs=0.02)
    elif form["crop"] == "fit":
        assert x1 - x0 == pytest.approx(WIDTH, abs=0.02)  # width_mm is the plate's width
        assert (x0, y0) == pytest.approx((0.0, 0.0), abs=0.02)
    else:
        # the outline offset by the margin: the mask's box (40 x 30 px) plus 2 margins; the
        # picture's width is width_mm (1 mm per pixel)
        rows, cols = np.nonzero(mask)
        bw, bh = cols.max() - cols.min() + 1, rows.max() - rows.min() + 1
        m_ = form["margin_mm"]
        assert x1 - x0 == pytest.approx(bw + 2 * m_, abs=1.0)
        assert y1 - y0 == pytest.approx(bh + 2 * m_, abs=1.0)


def test_fit_sizes_the_plate_to_the_box_plus_margin():
    z, mask = _scene()
    rows, cols = np.nonzero(mask)
    bw, bh = cols.max() - cols.min() + 1, rows.max() - rows.min() + 1
    m = relief_mesh(z, mask, width_mm=50.0, crop="fit", margin_mm=5.0)
    (x0, y0, _), (x1, y1, _) = _solid(m).bounds
    s = (50.0 - 10.0) / bw  # the box spans width_mm minus the two margins
    assert (x0, x1) == pytest.approx((0.0, 50.0), abs=1e-9)
    assert y1 - y0 == pytest.approx(bh * s + 10.0, abs=1e-9)


def test_ellipse_on_a_square_plate_is_a_circle():
    z = np.zeros((40, 40), np.float32)  # flat: a plain disc base_mm thick
    m = relief_mesh(z, width_mm=40.0, plate="ellipse")
    v = np.asarray(m.vertices)
    r = np.hypot(v[:, 0] - 20.0, v[:, 1] - 20.0)
    assert r.max() == pytest.approx(20.0, abs=0.01)  # outline points lie on the circle
    outline = v[(v[:, 2] == 0) & (r > 19.5)]
    assert len(outline) > 100 and np.abs(np.hypot(outline[:, 0] - 20, outline[:, 1] - 20)
                                         - 20.0).max() < 0.01
    assert _solid(m).volume == pytest.approx(np.pi * 20 ** 2 * 2.0, rel=0.01)


def test_sunken_lies_below_the_top_and_its_depth_map_is_the_height_field():
    z, mask = _scene()
    m = relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE, style="sunken")
    t = _solid(m)
    top = BASE + DEPTH
    assert t.bounds[1][2] == pytest.approx(top)
    assert (np.asarray(m.vertices)[:, 2] <= top + 1e-12).all()
    got = top_surface(m, (H, W), WIDTH)
    # the raised relief's mapping (background at 0) is the object's heights in the carving
    want = map_heights(np.where(mask, z, 0.0), BASE, DEPTH)
    np.testing.assert_allclose(got[mask], want[mask], atol=1e-9)
    np.testing.assert_allclose(got[~mask], top, atol=1e-9)
    depth = top - got
    np.testing.assert_allclose(depth[mask], DEPTH - (want[mask] - BASE), atol=1e-9)
    # carved: the solid has less volume than the full block
    assert t.volume < WIDTH * H * top - 100


def test_groove_lowers_the_plate_around_the_outline():
    z, mask = _scene()
    m = relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE, style="sunken",
                    groove_mm=3.0)
    _solid(m)
    got = top_surface(m, (H, W), WIDTH)
    from scipy import ndimage

    d = ndimage.distance_transform_edt(~mask)  # px = mm here
    ground = map_heights(np.append(z[mask], 0.0), BASE, DEPTH)[-1]
    np.testing.assert_allclose(got[~mask & (d - 0.5 <= 3.0)], ground, atol=1e-9)
    np.testing.assert_allclose(got[~mask & (d - 0.5 > 3.0)], BASE + DEPTH, atol=1e-9)


def test_rim_rises_along_the_plate_edge():
    z, mask = _scene()
    m = relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE, rim_mm=4.0,
                    rim_height_mm=1.5)
    _solid(m)
    got = top_surface(m, (H, W), WIDTH)
    edge = np.zeros((H, W), bool)
    edge[:4, :] = edge[-4:, :] = True
    edge[:, :4] = edge[:, -4:] = True  # pixel centres within 4 mm of the plate's edge
    np.testing.assert_allclose(got[edge], BASE + 1.5, atol=1e-9)
    inner = ~edge
    inner[4, :] = inner[-5, :] = inner[:, 4] = inner[:, -5] = False
    assert got[inner].max() == pytest.approx(BASE + DEPTH)


def test_plain_forms_are_the_plain_solid():
    """The defaults of the new params keep the raised relief exactly as before."""
    from nodes.mesh import build_solid

    z, mask = _scene()
    for crop in ("plate", "mask"):
        a = relief_mesh(z, mask, width_mm=WIDTH, crop=crop)
        b = build_solid(z, mask, width_mm=WIDTH, crop=crop)
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


NODE = "  z: {{type: h_function, params: {{width: 8, height_px: 8}}}}\n" \
       "  m: {{type: mesh, in: {{height: z}}, params: {{{p}}}}}\n"


@pytest.mark.parametrize("params, fragments", [
    ("rim_mm: 30, width_mm: 50", ["rim_mm", "wider than the plate"]),
    ("groove_mm: 1", ["groove_mm", "sunken"]),
    ("crop: mask, plate: ellipse", ["plate", "crop"]),
    ("crop: mask, style: sunken", ["margin_mm", "sunken"]),
    ("crop: fit, margin_mm: 60", ["margin_mm"]),
    ("plate: rounded, corner_mm: 60", ["corner_mm"]),
    ("rim_mm: -1", ["rim_mm"]),
    ("rim_height_mm: 1e9", ["rim_height_mm"]),
])
def test_bad_combinations_are_refused_when_planning(tmp_path, params, fragments):
    assert_refused(tmp_path, NODE.format(p=params), "node 'm'", *fragments)


def test_validate_refuses_a_rim_wider_than_the_plate_with_one_error_line(tmp_path, capsys):
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n" + NODE.format(p="rim_mm: 60"))
    code, _, err = run_cli(["validate", recipe], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:")
    assert "rim_mm" in lines[0] and "Traceback" not in err


def test_every_numeric_param_is_bounded():
    from nodes.mesh import mesh_node

    for p in mesh_node.spec.params:
        if p.kind == "float":
            assert (p.ge is not None or p.gt is not None) and p.le is not None, p.name


@pytest.mark.parametrize("form", [
    dict(crop="plate", plate="ellipse", rim_mm=2.5),
    dict(crop="fit", plate="rounded", margin_mm=3.0, style="sunken", groove_mm=1.0),
    dict(crop="mask", margin_mm=3.0, style="sunken"),
], ids=["ellipse-rim", "fit-rounded-sunken", "mask-margin-sunken"])
def test_forms_read_back_from_stl_are_solids_in_mm(form, tmp_path):
    """Written as binary STL (float32, unshared vertices) and read back: trimesh welds it into
    a closed outward solid, manifold3d accepts it, and its size is the asked one in mm."""
    import manifold3d

    from nodes.mesh_io import stl_bytes

    z, mask = _scene()
    m = relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE, **form)
    path = tmp_path / "form.stl"
    path.write_bytes(stl_bytes(m))
    t = trimesh.load(path, force="mesh")  # merges the STL's repeated vertices
    assert t.is_watertight and t.is_winding_consistent and t.volume > 0
    back = manifold3d.Manifold(manifold3d.Mesh64(np.require(t.vertices, np.float64, ["C", "W"]),
                                                 np.require(t.faces, np.uint64, ["C", "W"])))
    assert back.status() == manifold3d.Error.NoError
    assert back.volume() == pytest.approx(_solid(m).volume, rel=1e-4)
    ext = t.bounds[1] - t.bounds[0]
    assert ext[2] == pytest.approx(BASE + DEPTH, abs=1e-4)
    if form["crop"] != "mask":
        assert ext[0] == pytest.approx(WIDTH, abs=0.02)


@pytest.mark.parametrize("params", [{"crop": "fit", "width_mm": 60, "margin_mm": 29.9},
                                    {"crop": "fit", "plate": "ellipse", "width_mm": 60,
                                     "margin_mm": 29.99},
                                    {"crop": "mask", "width_mm": 10, "margin_mm": 5000}])
def test_a_margin_that_dwarfs_the_relief_is_refused_before_the_grid(params, monkeypatch):
    """The plate's grid at the relief's spacing would be billions of samples: refused with a
    message naming margin_mm before any array of that size exists."""
    import tracemalloc

    from graph.errors import InputDataError

    yy, xx = np.mgrid[0:64, 0:64]
    mask = (xx - 32) ** 2 + (yy - 32) ** 2 < 20 ** 2
    z = np.where(mask, 5.0, 0.0)
    tracemalloc.start()
    try:
        with pytest.raises(InputDataError, match="samples") as info:
            relief_mesh(z, mask, **params)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.field == "margin_mm" and peak < 50e6


def test_the_grid_bound_counts_what_the_plate_samples():
    from nodes.mesh.forms import GRID_EXTRA, GRID_FACTOR, check_grid

    from graph.errors import InputDataError

    pixels = 100 * 100
    limit = GRID_FACTOR * pixels + GRID_EXTRA
    side = (limit ** 0.5 - 3) * 0.1  # mm of a square plate at 0.1 mm with just `limit` samples
    check_grid(side * 0.999, side * 0.999, 0.1, pixels)
    with pytest.raises(InputDataError):
        check_grid(side * 1.01, side * 1.01, 0.1, pixels)


@pytest.mark.parametrize("plate", ["ellipse", "rectangle", "rounded"])
def test_fit_box_is_the_smallest_plate_of_the_box_proportions_holding_the_foreground(plate):
    """crop: fit: the plate's rectangle is the foreground's bounding box (an ellipse: the
    smallest ellipse of the box's proportions holding every foreground pixel's corners) plus
    margin_mm on every side, width_mm wide; picture mm: x right from the left edge, y up from
    the bottom edge."""
    from nodes.mesh.forms import _fit_box

    h, w = 30, 40
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (xx >= 6) & (yy >= 3) & (xx - 6 < 1.6 * (yy - 3)) & (yy < 25)  # a slanted wedge
    mask |= (xx - 30) ** 2 + (yy - 8) ** 2 < 12  # and a blob up to the right
    rows, cols = np.nonzero(mask)
    bw, bh = cols.max() + 1 - cols.min(), rows.max() + 1 - rows.min()
    assert bw != bh
    margin, width = 2.5, 50.0
    s, (x0, x1, y0, y1) = _fit_box(mask, plate, margin, width)
    assert x1 - x0 == pytest.approx(width, abs=1e-9)
    A, B = 0.5 * (x1 - x0) - margin, 0.5 * (y1 - y0) - margin
    assert A / B == pytest.approx(bw / bh, rel=1e-12)  # the box's proportions
    # every foreground pixel's corners, in picture mm
    px = np.concatenate([cols, cols + 1, cols, cols + 1]) * s
    py = (h - np.concatenate([rows, rows, rows + 1, rows + 1])) * s
    # the box's centre is the plate's
    assert 0.5 * (px.min() + px.max()) == pytest.approx(0.5 * (x0 + x1), abs=1e-9)
    assert 0.5 * (py.min() + py.max()) == pytest.approx(0.5 * (y0 + y1), abs=1e-9)
    if plate == "ellipse":
        reach = np.hypot((px - 0.5 * (x0 + x1)) / A, (py - 0.5 * (y0 + y1)) / B)
        assert reach.max() == pytest.approx(1.0, abs=1e-12)  # held, and no smaller
        assert A > 0.5 * bw * s * 1.01  # larger than the box itself (its corners stick out)
    else:
        assert s == pytest.approx((width - 2 * margin) / bw, rel=1e-12)
        assert (px.min() - x0, x1 - px.max()) == pytest.approx((margin, margin), abs=1e-9)
        assert (py.min() - y0, y1 - py.max()) == pytest.approx((margin, margin), abs=1e-9)


def test_a_fitted_ellipse_solid_has_the_fitted_outline():
    """The solid of crop: fit, plate: ellipse is cut along that ellipse: its outline points
    lie on it, and the relief's samples sit at the fitted spacing."""
    from nodes.mesh.forms import _fit_box

    z, mask = _scene()
    mask = mask & (np.arange(W) < 40)  # lopsided
    m = relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE, crop="fit",
                    plate="ellipse", margin_mm=3.0)
    t = _solid(m)
    s, (x0, x1, y0, y1) = _fit_box(mask, "ellipse", 3.0, WIDTH)
    a, b = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
    v = np.asarray(m.vertices)
    rim = v[v[:, 2] == 0]
    reach = np.hypot((rim[:, 0] - a) / a, (rim[:, 1] - b) / b)
    assert reach.max() == pytest.approx(1.0, abs=1e-6) and (reach > 0.99).sum() > 50
    assert t.bounds[1][1] - t.bounds[0][1] == pytest.approx(2 * b, abs=0.01)
    # the relief's pixel centres sit on the fitted spacing
    raised = np.unique(np.round(v[v[:, 2] > BASE + 1e-6, 0], 9))
    assert np.diff(raised).min() == pytest.approx(s, rel=1e-6)


@pytest.mark.parametrize("params, refused", [
    # sunken cut along the mask needs a margin: any positive one
    ("style: sunken, crop: mask, margin_mm: 0.5", None),
    ("style: sunken, crop: mask, margin_mm: 0", "margin_mm"),
    # a fitted margin on both sides must leave part of width_mm to the relief
    ("crop: fit, width_mm: 50, margin_mm: 24.9", None),
    ("crop: fit, width_mm: 50, margin_mm: 25", "margin_mm"),
    ("crop: plate, width_mm: 50, margin_mm: 25", None),  # no fit: not this bound
    # a rim on both sides narrower than the plate
    ("rim_mm: 24.9, width_mm: 50", None),
    ("rim_mm: 25, width_mm: 50", "rim_mm"),
    # corners of at most half the width
    ("plate: rounded, corner_mm: 25, width_mm: 50", None),
    ("plate: rounded, corner_mm: 25.1, width_mm: 50", "corner_mm"),
    ("plate: rectangle, corner_mm: 60, width_mm: 50", None),  # corners unused
    ("style: sunken, groove_mm: 1", None),
    ("crop: mask, plate: rectangle", None),
])
def test_plan_time_bounds_refuse_only_past_their_limits(tmp_path, params, refused):
    from tests.nodes._plan import plan_error

    err = plan_error(tmp_path, NODE.format(p=params))
    if refused is None:
        assert err is None, err
    else:
        assert err is not None and refused in err and "node 'm'" in err, err


def _boundary_distance(x, y, outline):
    """Distance from each point to a densely sampled closed outline (k x 2)."""
    from scipy.spatial import cKDTree

    return cKDTree(outline).query(np.stack([x.ravel(), y.ravel()], 1))[0].reshape(x.shape)


@pytest.mark.parametrize("radius", [0.0, 1.5])
def test_rounded_rect_sdf_is_the_signed_distance_to_the_outline(radius):
    from nodes.mesh.forms import rounded_rect_sdf

    x0, x1, y0, y1 = 2.0, 9.0, -3.0, 4.5  # off the origin, not square
    t = np.linspace(0, 1, 4001)[:-1]
    sides = [np.c_[x0 + radius + t * (x1 - x0 - 2 * radius), np.full_like(t, y)] for y in (y0, y1)]
    sides += [np.c_[np.full_like(t, x), y0 + radius + t * (y1 - y0 - 2 * radius)] for x in (x0, x1)]
    a = t * 0.5 * np.pi
    corners = ((x0 + radius, y0 + radius, -1, -1), (x1 - radius, y0 + radius, 1, -1),
               (x0 + radius, y1 - radius, -1, 1), (x1 - radius, y1 - radius, 1, 1))
    for cx, cy, sx, sy in corners:  # the quarter circles
        sides.append(np.c_[cx + sx * radius * np.cos(a), cy + sy * radius * np.sin(a)])
    outline = np.concatenate(sides)
    yy, xx = np.mgrid[-5:7:0.37, 0:11:0.41]
    got = rounded_rect_sdf(xx, yy, x0, x1, y0, y1, radius)
    inside = (xx > x0) & (xx < x1) & (yy > y0) & (yy < y1)
    for cx, cy, sx, sy in corners:
        corner = ((xx - cx) * sx > 0) & ((yy - cy) * sy > 0)
        inside &= ~corner | (np.hypot(xx - cx, yy - cy) < radius)
    want = np.where(inside, -1, 1) * _boundary_distance(xx, yy, outline)
    np.testing.assert_allclose(got, want, atol=5e-3)


def test_ellipse_sdf_is_zero_on_the_outline_and_signed_by_side():
    from nodes.mesh.forms import ellipse_sdf

    cx, cy, a, b = 3.0, -2.0, 5.0, 2.0
    t = np.linspace(0, 2 * np.pi, 97)
    on = ellipse_sdf(cx + a * np.cos(t), cy + b * np.sin(t), cx, cy, a, b)
    np.testing.assert_allclose(on, 0.0, atol=1e-12)
    for k in (0.5, 1.3):
        v = ellipse_sdf(cx + k * a * np.cos(t), cy + k * b * np.sin(t), cx, cy, a, b)
        np.testing.assert_allclose(v, (k - 1) * min(a, b), atol=1e-12)  # the radial scale
    # on the axes the radial scale is the true distance along the shorter one
    assert ellipse_sdf(cx, cy + b + 0.3, cx, cy, a, b) == pytest.approx(0.3)


def test_sample_reads_the_picture_at_its_pixels_and_fills_outside():
    from nodes.mesh.forms import _sample

    a = np.arange(4 * 5, dtype=float).reshape(4, 5)
    rows = np.array([-1, 0, 1, 3, 4, 2])
    cols = np.array([-1, 0, 4, 2, 5, 3, 1])
    got = _sample(a, rows, cols, -7.0)
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            want = a[r, c] if 0 <= r < 4 and 0 <= c < 5 else -7.0
            assert got[i, j] == want, (r, c)
    assert np.array_equal(_sample(a, np.arange(4), np.arange(5), 0.0), a)


def test_what_only_the_data_can_refuse_is_one_user_error_naming_its_param():
    from graph.errors import InputDataError

    z, mask = _scene()  # 64 x 48 mm
    cases = [
        # a rim narrower than half the width (so planned) but covering the 48 mm height
        (dict(rim_mm=24.5), "rim_mm 24.5 covers the whole plate", "rim_mm"),
        (dict(mask=np.zeros((H, W), bool), crop="fit"),
         "the mask is empty: there is nothing to cut out or fit", "mask"),
        (dict(mask=np.zeros((H, W), bool), crop="mask", margin_mm=1.0),
         "the mask is empty: there is nothing to cut out or fit", "mask"),
        (dict(style="carved"), "unknown style 'carved'", "style"),
        (dict(plate="oval"), "unknown plate 'oval'", "plate"),
        (dict(crop="box"), "unknown crop 'box'", "crop"),
    ]
    for kw, says, field in cases:
        kw = {"mask": mask, **kw}
        with pytest.raises(InputDataError) as e:
            relief_mesh(z, kw.pop("mask"), width_mm=WIDTH, margin_mm=kw.pop("margin_mm", 0.5),
                        **kw)
        assert says in str(e.value) and e.value.field == field, (kw, str(e.value))
    # a rim just short of that leaves a plate inside it
    _solid(relief_mesh(z, mask, width_mm=WIDTH, rim_mm=23.0))


def test_corners_larger_than_half_the_plate_are_cut_down_with_a_warning():
    z, mask = _scene()  # 64 x 48 mm
    said = []
    m = relief_mesh(z, mask, width_mm=WIDTH, plate="rounded", corner_mm=30.0, warn=said.append)
    assert said == ["corner_mm 30 is more than half the plate's smaller side: 24 mm used"]
    v = np.asarray(m.vertices)
    # the 48 mm sides are whole half circles: the outline points lie on circles of 24 mm
    # about (24, 24) and (40, 24)
    rim = v[v[:, 2] == 0]
    left, right = rim[rim[:, 0] < 24.0], rim[rim[:, 0] > 40.0]
    for part, cx in ((left, 24.0), (right, 40.0)):
        assert len(part) > 20
        # (cut where the linearly interpolated distance crosses zero: within s^2 / 8r)
        np.testing.assert_allclose(np.hypot(part[:, 0] - cx, part[:, 1] - 24.0), 24.0,
                                   atol=0.01)
    said.clear()
    relief_mesh(z, mask, width_mm=WIDTH, plate="rounded", corner_mm=24.0, warn=said.append)
    assert said == []
