"""The generic ``table`` value type: checked cells, cached without pickle, summarised in the
run report (its CSV and JSON files: tests/nodes/test_table_io.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graph.cache import DiskStore
from graph.execute import NodeResult, _summaries
from graph.report import build_report
from graph.types import MAX_TABLE_CELLS, TYPES, Table

T = Table(("method", "range", "n"), (("a", 1.5, 3), ("b", float("nan"), None)))


def test_cells_are_canonical():
    assert T.rows[1] == ("b", None, None)  # NaN has no JSON form: kept as none
    assert T.column("range") == [1.5, None]
    t = Table(["x"], [(np.float32(0.25),), (np.int64(4),)])
    assert t.rows == ((0.25,), (4,)) and isinstance(t.rows[1][0], int)
    with pytest.raises(ValueError):
        Table(("a", "b"), (("only one",),))
    with pytest.raises(ValueError):
        Table(("a", "a"), ())
    with pytest.raises(ValueError):
        Table(("a",), ((object(),),))
    with pytest.raises(ValueError):
        Table(("a",), [(1,)] * (MAX_TABLE_CELLS + 1))
    with pytest.raises(TypeError):
        TYPES["table"].coerce({"columns": []})


def test_cached_and_read_back(tmp_path):
    store = DiskStore(tmp_path)
    store.put("k" * 64, {"t": "table"}, {"t": T})
    back = store.get("k" * 64, {"t": "table"})["t"]
    assert back == T
    assert not TYPES["table"].is_map


def test_summary_goes_into_the_report():
    summary = _summaries({"t": "table"}, {"t": T})
    assert summary == {"t": {"columns": ["method", "range", "n"],
                             "rows": [["a", 1.5, 3], ["b", None, None]]}}
    r = NodeResult("m", "relief_metrics", "computed", 0.1, "key", results=summary)
    report = build_report(recipe_path="x.yaml", name="x", results={"m": r})
    assert report["nodes"]["m"]["results"] == summary
    json.dumps(report, allow_nan=False)  # strict JSON
    big = Table(("a",), [(1,)] * 5000)
    assert _summaries({"t": "table"}, {"t": big}) == {}  # too big for a report: left out
