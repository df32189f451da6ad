"""The value types that flow along the edges of a graph.

Each port of a node declaration names one of these types. A type knows how to check a value
(shape and dtype), how to tell its picture size (so that the engine can refuse maps of different
sizes meeting in one node) and how to turn a value into plain arrays and back (so that the
cache can store it as ``.npy`` files without pickle).

Besides maps, meshes and tables, a ``toolpath`` is a program for a machine as plain ASCII text,
one instruction a line (G-code, for one): the engine stores and writes it as it is and reads
nothing in it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: ``vertices`` (V x 3 float64) and ``faces`` (F x 3 int64, counter-clockwise
    seen from outside)."""

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"mesh arrays must be V x 3 and F x 3, got {v.shape} and {f.shape}")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and the largest coordinate of (N, D) points along each axis; zeros for no
    points (an extent of 0, which the callers refuse or skip).

    The same values as ``points.min(axis=0)`` and ``points.max(axis=0)``, reduced one column at
    a time: numpy's axis-0 reduction of a C array of three columns is ~25 times slower (it
    steps through the rows three values at a time).
    """
    p = np.asarray(points)
    if len(p) == 0:
        return np.zeros(p.shape[1], p.dtype), np.zeros(p.shape[1], p.dtype)
    lo = np.array([p[:, k].min() for k in range(p.shape[1])], dtype=p.dtype)
    hi = np.array([p[:, k].max() for k in range(p.shape[1])], dtype=p.dtype)
    return lo, hi


MAX_TABLE_CELLS = 100_000  # a table is a small summary, never a data set
REPORT_TABLE_CELLS = 2_000  # tables up to this size are copied into the run report


@dataclass(frozen=True)
class Table:
    """A small table of results: ``columns`` (names) and ``rows`` (tuples of str, int, float or
    None, one cell per column). Non-finite floats are kept as None (JSON has no NaN)."""

    columns: tuple
    rows: tuple

    def __post_init__(self):
        cols = tuple(str(c) for c in self.columns)
        if len(set(cols)) != len(cols):
            raise ValueError(f"table column names must be distinct, got {list(cols)[:8]}")
        rows = []
        for row in self.rows:
            row = tuple(row)
            if len(row) != len(cols):
                raise ValueError(f"a table row has {len(row)} cells for {len(cols)} columns")
            rows.append(tuple(_cell(v) for v in row))
        if len(cols) * max(1, len(rows)) > MAX_TABLE_CELLS:
            raise ValueError(f"a table holds at most {MAX_TABLE_CELLS} cells")
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "rows", tuple(rows))

    def to_json(self) -> dict:
        return {"columns": list(self.columns), "rows": [list(r) for r in self.rows]}

    @classmethod
    def from_json(cls, data: dict) -> "Table":
        return cls(tuple(data["columns"]), tuple(tuple(r) for r in data["rows"]))

    def column(self, name: str) -> list:
        k = self.columns.index(name)
        return [r[k] for r in self.rows]


def _cell(v):
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    raise ValueError(f"a table cell must be a string, number or null, got {type(v).__name__}")


@dataclass(frozen=True)
class PortType:
    """A named value type: ``coerce`` checks a value (raising ``TypeError`` with a reason) and
    returns it in canonical form."""

    name: str
    doc: str
    coerce: Callable[[object], object]
    is_map: bool = True  # an H x W picture whose size must agree with its neighbours'
    # a small JSON-able summary of a value for the run report, or None (too big, or not wanted)
    report: Callable[[object], object] | None = None

    def size(self, value) -> tuple[int, int] | None:
        return tuple(value.shape[:2]) if self.is_map else None

    def to_arrays(self, value) -> dict[str, np.ndarray]:
        if isinstance(value, Mesh):
            faces = value.faces
            if len(value.vertices) < 2**31:  # int32 indices halve the largest array stored
                faces = faces.astype(np.int32)
            return {"vertices": value.vertices, "faces": faces}
        if isinstance(value, Table):  # stored as its canonical JSON text, never pickled
            text = json.dumps(value.to_json(), sort_keys=True, separators=(",", ":"))
            return {"json": np.frombuffer(text.encode(), dtype=np.uint8)}
        if isinstance(value, str):  # a program's text, its bytes as they are
            return {"text": np.frombuffer(value.encode("ascii"), dtype=np.uint8)}
        return {"": np.asarray(value)}

    def from_arrays(self, arrays: dict[str, np.ndarray]):
        """The value back from :meth:`to_arrays`'s arrays, checked as a node's output is: an
        array of another shape or dtype than the type's raises ``TypeError``."""
        if self.name == "mesh":
            return Mesh(arrays["vertices"], arrays["faces"])
        if self.name == "table":
            return Table.from_json(json.loads(np.asarray(arrays["json"], np.uint8).tobytes()))
        if self.name == "toolpath":
            return self.coerce(np.asarray(arrays["text"], np.uint8).tobytes().decode("ascii"))
        arr = arrays[""]
        value = self.coerce(arr)
        if value.dtype != arr.dtype:  # what was stored came out of coerce: it is canonical
            raise TypeError(f"stored as {arr.dtype}, not {value.dtype}")
        return value


def _array(value, dtype, ndims, channels=None, what=""):
    if not isinstance(value, np.ndarray):
        raise TypeError(f"expected a numpy array for {what}, got {type(value).__name__}")
    if value.ndim not in ndims:
        raise TypeError(f"{what} must have {' or '.join(map(str, ndims))} dimensions, "
                        f"got shape {value.shape}")
    if channels is not None and value.ndim == 3 and value.shape[2] not in channels:
        raise TypeError(f"{what} must have {' or '.join(map(str, channels))} channels, "
                        f"got shape {value.shape}")
    if value.shape[0] < 1 or value.shape[1] < 1:
        raise TypeError(f"{what} is empty: shape {value.shape}")
    return np.ascontiguousarray(value, dtype=dtype)


def _float_map(channels, name):
    def coerce(value):
        arr = _array(value, np.float32, (3,) if channels else (2,), channels and (channels,), name)
        return arr
    return coerce


def _image(value):
    arr = _array(value, np.float32, (2, 3), (3,), "image")
    return arr


def _mask(value):
    if isinstance(value, np.ndarray) and value.dtype != bool:
        raise TypeError(f"mask must be boolean, got {value.dtype}")
    return _array(value, bool, (2,), None, "mask")


def _labels(value):
    if isinstance(value, np.ndarray) and not np.issubdtype(value.dtype, np.integer):
        raise TypeError(f"labels must be integers, got {value.dtype}")
    return _array(value, np.int32, (2,), None, "labels")


def _table(value):
    if not isinstance(value, Table):
        raise TypeError(f"expected a Table, got {type(value).__name__}")
    return value


def _table_report(value: Table):
    if len(value.columns) * max(1, len(value.rows)) > REPORT_TABLE_CELLS:
        return None
    return value.to_json()


def _program(value):
    if not isinstance(value, str):
        raise TypeError(f"expected a program's text (str), got {type(value).__name__}")
    if not value.isascii():
        raise TypeError("a program's text must be ASCII")
    return value


def _mesh(value):
    if not isinstance(value, Mesh):
        raise TypeError(f"expected a Mesh, got {type(value).__name__}")
    return value


TYPES: dict[str, PortType] = {
    t.name: t
    for t in [
        PortType("normals", "H x W x 3 float32 unit vectors; background = (0, 0, 0)",
                 _float_map(3, "normals")),
        PortType("height", "H x W float32 height field in pixel units", _float_map(0, "height")),
        PortType("gradient", "H x W x 2 float32 (dz/dx, dz/dy)", _float_map(2, "gradient")),
        PortType("mask", "H x W bool, true = foreground", _mask),
        PortType("labels", "H x W int32 labels 0..K-1", _labels),
        PortType("image", "H x W x 3 or H x W float32 in [0, 1]", _image),
        PortType("mesh", "triangle mesh in millimetres", _mesh, is_map=False),
        PortType("table", "a small table of named columns (numbers, text)", _table,
                 is_map=False, report=_table_report),
        PortType("toolpath", "a program for a machine: ASCII text, one instruction a line",
                 _program, is_map=False),
    ]
}


ANY = "any"  # an input port that takes a value of any type (e.g. only its size is used)


def freeze(value):
    """Make a value read-only in place (arrays, and the arrays of a mesh); returns it."""
    if isinstance(value, Mesh):
        value.vertices.setflags(write=False)
        value.faces.setflags(write=False)
    elif isinstance(value, np.ndarray):
        value.setflags(write=False)
    return value
