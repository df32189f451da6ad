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
