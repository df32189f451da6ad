"""The ``table`` type's files: CSV and JSON, through the writers the registry picks."""

from __future__ import annotations

import csv
import json
import math

from graph.registry import default_registry
from graph.types import Table

T = Table(("method", "range", "n"), (("a", 1.5, 3), ("b", float("nan"), None)))


def test_csv_and_json_writers(tmp_path):
    reg = default_registry()
    reg.writer_for("table", "csv").func(str(tmp_path / "t.csv"), T, {})
    rows = list(csv.reader(open(tmp_path / "t.csv", newline="")))
    assert rows == [["method", "range", "n"], ["a", "1.5", "3"], ["b", "", ""]]
    reg.writer_for("table", "json").func(str(tmp_path / "t.json"), T, {})
    data = json.loads((tmp_path / "t.json").read_text())
    assert Table.from_json(data) == T and not math.isnan(data["rows"][0][1])


def test_csv_floats_are_rounded_to_9_decimals_and_json_ends_its_line(tmp_path):
    reg = default_registry()
    t = Table(("x", "y"), ((1 / 3, 2.0), (0.1 + 0.2, -1e-12)))
    reg.writer_for("table", "csv").func(str(tmp_path / "t.csv"), t, {})
    text = (tmp_path / "t.csv").read_text()
    assert text == "x,y\n0.333333333,2.0\n0.3,-0.0\n"
    reg.writer_for("table", "json").func(str(tmp_path / "t.json"), t, {})
    text = (tmp_path / "t.json").read_text()
    assert text.endswith("}\n") and json.loads(text)["rows"][0] == [1 / 3, 2.0]
