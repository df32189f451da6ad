"""The value types on a graph's edges (graph/types.py): what each type accepts and refuses
(with which message), its picture size, and its plain arrays for the cache and back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graph.types import (ANY, MAX_TABLE_CELLS, REPORT_TABLE_CELLS, TYPES, Mesh, Table, bounds,
                         freeze)

TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)


# -- meshes ------------------------------------------------------------------------------------
def test_a_mesh_keeps_its_arrays_as_float64_and_int64_contiguous():
    m = Mesh(TRI.astype(np.float32)[:, ::1], [[0, 1, 2]])
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    assert m.vertices.flags.c_contiguous and m.faces.flags.c_contiguous
    np.testing.assert_array_equal(m.vertices, TRI)



@pytest.mark.parametrize("shape, dtype", [((1, 3), np.float64), ((1000, 3), np.float64),
                                          ((777, 3), np.float32), ((50, 2), np.float64),
                                          ((40, 5), np.int64)])
def test_bounds_are_the_smallest_and_largest_coordinate_of_each_axis(shape, dtype):
    rng = np.random.default_rng(sum(shape))
    p = (rng.normal(0, 1e3, shape)).astype(dtype)
    lo, hi = bounds(p)
    assert lo.dtype == p.dtype and hi.dtype == p.dtype and lo.shape == (shape[1],)
    for k in range(shape[1]):  # one axis at a time, by sorting
        col = np.sort(p[:, k])
        assert lo[k] == col[0] and hi[k] == col[-1]
    # a NaN in one axis makes that axis NaN, as numpy's reductions do
    if p.dtype.kind == "f":
        p[len(p) // 2, 1] = np.nan
        lo, hi = bounds(p)
        assert np.isnan(lo[1]) and np.isnan(hi[1]) and np.isfinite(lo[0]) and np.isfinite(hi[0])
    # no points: zeros, an extent of 0
    lo, hi = bounds(p[:0])
    assert lo.dtype == hi.dtype == p.dtype and (lo == 0).all() and (hi == 0).all()
    assert lo.shape == hi.shape == (shape[1],)


@pytest.mark.parametrize("v, f", [
    (TRI.ravel(), [[0, 1, 2]]),  # vertices not 2-D
    (TRI[:, :2], [[0, 1, 2]]),  # vertices of 2 coordinates
    (TRI, [0, 1, 2]),  # faces not 2-D
    (TRI, [[0, 1, 2, 0]]),  # faces of 4 corners
])
def test_a_mesh_of_other_shapes_is_refused_naming_both(v, f):
    with pytest.raises(ValueError) as e:
        Mesh(v, f)
    shapes = (np.asarray(v).shape, np.asarray(f).shape)
    assert str(e.value) == f"mesh arrays must be V x 3 and F x 3, got {shapes[0]} and {shapes[1]}"


def test_an_empty_mesh_is_a_mesh():
    m = Mesh(np.zeros((0, 3)), np.zeros((0, 3)))
    assert m.vertices.shape == (0, 3) and m.faces.shape == (0, 3)


# -- tables ------------------------------------------------------------------------------------
def test_table_cells_of_every_kind_become_plain_python_values():
    t = Table(["s", "b", "i", "f"], [("x", np.bool_(True), np.int16(-3), np.float64(2.5)),
                                     (None, False, 7, float("inf")),
                                     ("y", True, 0, float("-inf"))])
    assert t.rows == (("x", True, -3, 2.5), (None, False, 7, None), ("y", True, 0, None))
    assert type(t.rows[0][1]) is bool and type(t.rows[1][1]) is bool  # not turned into ints
    assert type(t.rows[0][2]) is int and type(t.rows[0][3]) is float
    assert t.columns == ("s", "b", "i", "f") and isinstance(t.columns, tuple)


def test_table_column_names_become_text():
    t = Table((1, 2), ((3, 4),))
    assert t.columns == ("1", "2") and t.column("2") == [4]


def test_a_bad_cell_is_refused_naming_its_type():
    with pytest.raises(ValueError, match="a table cell must be a string, number or null, "
                                         "got list"):
        Table(("a",), (([1],),))


def test_a_row_of_another_length_says_how_many_cells_for_how_many_columns():
    with pytest.raises(ValueError, match="a table row has 3 cells for 2 columns"):
        Table(("a", "b"), ((1, 2), (1, 2, 3)))


def test_repeated_column_names_are_refused_and_listed():
    with pytest.raises(ValueError, match=r"distinct, got \['a', 'b', 'a'\]"):
        Table(("a", "b", "a"), ())


def test_a_table_holds_at_most_its_cells_counting_a_rowless_table_as_one_row():
    cols = MAX_TABLE_CELLS // 4
    full = Table([f"c{i}" for i in range(cols)], [(0,) * cols] * 4)
    assert len(full.rows) * len(full.columns) == MAX_TABLE_CELLS  # the limit itself is allowed
    with pytest.raises(ValueError, match=f"a table holds at most {MAX_TABLE_CELLS} cells"):
        Table([f"c{i}" for i in range(cols)], [(0,) * cols] * 5)
    # no rows: its header alone counts as one row of cells
    Table([f"c{i}" for i in range(MAX_TABLE_CELLS)], ())
    with pytest.raises(ValueError, match="at most"):
        Table([f"c{i}" for i in range(MAX_TABLE_CELLS + 1)], ())


def test_a_table_goes_to_json_and_back_unchanged():
    t = Table(("a", "b"), (("x", 1.5), (None, 2)))
    doc = t.to_json()
    assert doc == {"columns": ["a", "b"], "rows": [["x", 1.5], [None, 2]]}
    assert Table.from_json(json.loads(json.dumps(doc))) == t


def test_the_documented_table_bounds():
    # docs/conventions.md: a table holds at most 100 000 cells; the run report copies one of
    # at most 2 000 cells
    assert MAX_TABLE_CELLS == 100_000 and REPORT_TABLE_CELLS == 2_000


def test_the_report_copies_a_table_up_to_its_size_limit():
    report = TYPES["table"].report
    at = Table(("a", "b"), [(1, 2)] * (REPORT_TABLE_CELLS // 2))
    over = Table(("a", "b"), [(1, 2)] * (REPORT_TABLE_CELLS // 2 + 1))
    assert report(at) == at.to_json()
    assert report(over) is None
    wide = Table([f"c{i}" for i in range(REPORT_TABLE_CELLS + 1)], ())  # no rows: one row's worth
    assert report(wide) is None
    assert report(Table([f"c{i}" for i in range(REPORT_TABLE_CELLS)], ())) is not None


# -- maps: what each type accepts, and each refusal's message ---------------------------------
def test_every_type_is_named_by_its_key_and_only_maps_have_a_size():
    assert set(TYPES) == {"normals", "height", "gradient", "mask", "labels", "image", "mesh",
                          "table", "toolpath"}
    assert all(t.name == name and t.doc for name, t in TYPES.items())
    maps = {n for n, t in TYPES.items() if t.is_map}
    assert maps == {"normals", "height", "gradient", "mask", "labels", "image"}
    assert TYPES["height"].size(np.zeros((4, 7), np.float32)) == (4, 7)
    assert TYPES["normals"].size(np.zeros((4, 7, 3), np.float32)) == (4, 7)
    assert TYPES["mesh"].size(Mesh(TRI, [[0, 1, 2]])) is None
    assert ANY not in TYPES
    assert [n for n, t in TYPES.items() if t.report is not None] == ["table"]


@pytest.mark.parametrize("name, shape, dtype", [
    ("normals", (3, 4, 3), np.float32), ("height", (3, 4), np.float32),
    ("gradient", (3, 4, 2), np.float32), ("image", (3, 4, 3), np.float32),
    ("image", (3, 4), np.float32), ("mask", (3, 4), bool), ("labels", (3, 4), np.int32),
])
def test_each_map_type_takes_its_shapes_in_canonical_dtype_and_layout(name, shape, dtype):
    wide = np.arange(int(np.prod(shape)) * 2).reshape((shape[0], shape[1] * 2) + shape[2:])
    src = wide[:, ::2]  # every other column: not contiguous
    if dtype is bool:
        src = (src % 2).astype(bool)
    else:  # wider than the canonical dtype, of the same kind
        src = src.astype(np.int64 if dtype == np.int32 else np.float64)
    out = TYPES[name].coerce(src)
    assert out.shape == shape and out.dtype == dtype and out.flags.c_contiguous
    np.testing.assert_array_equal(out, src.astype(dtype))


@pytest.mark.parametrize("name, value, says", [
    ("height", [[1.0]], "expected a numpy array for height, got list"),
    ("normals", 3.0, "expected a numpy array for normals, got float"),
    ("height", np.zeros((2, 2, 1)), "height must have 2 dimensions, got shape (2, 2, 1)"),
    ("normals", np.zeros((2, 2)), "normals must have 3 dimensions, got shape (2, 2)"),
    ("image", np.zeros(4), "image must have 2 or 3 dimensions, got shape (4,)"),
    ("normals", np.zeros((2, 2, 2)), "normals must have 3 channels, got shape (2, 2, 2)"),
    ("gradient", np.zeros((2, 2, 3)), "gradient must have 2 channels, got shape (2, 2, 3)"),
    ("image", np.zeros((2, 2, 4)), "image must have 3 channels, got shape (2, 2, 4)"),
    ("image", np.zeros((2, 2, 1)), "image must have 3 channels, got shape (2, 2, 1)"),
    ("height", np.zeros((0, 5)), "height is empty: shape (0, 5)"),
    ("height", np.zeros((5, 0)), "height is empty: shape (5, 0)"),
    ("normals", np.zeros((0, 2, 3)), "normals is empty: shape (0, 2, 3)"),
    ("image", np.zeros((3, 0)), "image is empty: shape (3, 0)"),
    ("mask", np.zeros((0, 3), bool), "mask is empty: shape (0, 3)"),
    ("labels", np.zeros((3, 0), np.int32), "labels is empty: shape (3, 0)"),
    ("mask", np.zeros((2, 2)), "mask must be boolean, got float64"),
    ("mask", np.zeros((2, 2), np.uint8), "mask must be boolean, got uint8"),
    ("mask", [[True]], "expected a numpy array for mask, got list"),
    ("mask", np.zeros((2, 2, 1), bool), "mask must have 2 dimensions, got shape (2, 2, 1)"),
    ("labels", np.zeros((2, 2)), "labels must be integers, got float64"),
    ("labels", np.zeros((2, 2), bool), "labels must be integers, got bool"),
    ("labels", [[1, 2]], "expected a numpy array for labels, got list"),
    ("labels", np.zeros(3, np.int32), "labels must have 2 dimensions, got shape (3,)"),
    ("mesh", TRI, "expected a Mesh, got ndarray"),
    ("table", [], "expected a Table, got list"),
    ("toolpath", b"G0 X1\n", "expected a program's text (str), got bytes"),
    ("toolpath", "G0 X1 \u00b0\n", "a program's text must be ASCII"),
])
def test_a_value_of_the_wrong_kind_is_refused_saying_why(name, value, says):
    with pytest.raises(TypeError) as e:
        TYPES[name].coerce(value)
    assert str(e.value) == says


def test_a_single_pixel_is_a_picture():
    assert TYPES["height"].coerce(np.zeros((1, 1))).shape == (1, 1)
    assert TYPES["normals"].coerce(np.zeros((1, 1, 3))).shape == (1, 1, 3)


def test_labels_of_any_integer_dtype_become_int32():
    out = TYPES["labels"].coerce(np.array([[0, 3]], np.uint8))
    assert out.dtype == np.int32 and out.tolist() == [[0, 3]]


def test_non_map_types_hand_back_the_value_itself():
    m, t = Mesh(TRI, [[0, 1, 2]]), Table(("a",), ((1,),))
    assert TYPES["mesh"].coerce(m) is m and TYPES["table"].coerce(t) is t
    assert TYPES["toolpath"].coerce("G0 X1\n") == "G0 X1\n"


# -- plain arrays for the cache, and back -----------------------------------------------------
def test_a_mesh_is_stored_with_int32_faces_and_read_back_as_it_was():
    m = Mesh(TRI, [[0, 1, 2], [2, 1, 0]])
    arrays = TYPES["mesh"].to_arrays(m)
    assert set(arrays) == {"vertices", "faces"}
    assert arrays["faces"].dtype == np.int32 and arrays["vertices"].dtype == np.float64
    back = TYPES["mesh"].from_arrays(arrays)
    assert back.faces.dtype == np.int64
    np.testing.assert_array_equal(back.faces, m.faces)
    np.testing.assert_array_equal(back.vertices, m.vertices)


def test_a_table_is_stored_as_its_canonical_json_bytes():
    t = Table(("b", "a"), (("x", 1.5),))
    arrays = TYPES["table"].to_arrays(t)
    assert set(arrays) == {"json"} and arrays["json"].dtype == np.uint8
    text = arrays["json"].tobytes().decode()
    assert text == '{"columns":["b","a"],"rows":[["x",1.5]]}'  # sorted keys, no spaces
    assert TYPES["table"].from_arrays(arrays) == t


def test_a_program_is_stored_as_its_bytes():
    text = "G21\nG0 X1.5 Y2\n"
    arrays = TYPES["toolpath"].to_arrays(text)
    assert set(arrays) == {"text"} and arrays["text"].tobytes() == text.encode()
    assert TYPES["toolpath"].from_arrays(arrays) == text


def test_a_map_is_stored_as_itself_and_read_back_only_in_its_own_dtype():
    h = np.arange(6, dtype=np.float32).reshape(2, 3)
    arrays = TYPES["height"].to_arrays(h)
    assert set(arrays) == {""}
    back = TYPES["height"].from_arrays(arrays)
    assert back.dtype == np.float32 and np.array_equal(back, h)
    with pytest.raises(TypeError, match="stored as float64, not float32"):
        TYPES["height"].from_arrays({"": h.astype(np.float64)})
    with pytest.raises(TypeError, match="stored as int64, not int32"):
        TYPES["labels"].from_arrays({"": np.zeros((2, 2), np.int64)})
    with pytest.raises(TypeError, match="height must have 2 dimensions"):
        TYPES["height"].from_arrays({"": np.zeros((2, 2, 2), np.float32)})


def test_freeze_makes_arrays_and_meshes_read_only_in_place():
    a = np.zeros((2, 2))
    assert freeze(a) is a and not a.flags.writeable
    m = Mesh(TRI, [[0, 1, 2]])
    assert freeze(m) is m
    assert not m.vertices.flags.writeable and not m.faces.flags.writeable
    t = Table(("a",), ())
    assert freeze(t) is t and freeze("G0\n") == "G0\n"


def test_meshes_tables_and_types_are_frozen_values():
    import dataclasses

    m, t = Mesh(TRI, [[0, 1, 2]]), Table(("a",), ((1,),))
    for obj, field in ((m, "vertices"), (t, "rows"), (TYPES["height"], "is_map")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, field, None)
