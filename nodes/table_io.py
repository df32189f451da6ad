"""Table files: the ``table`` type's writers, CSV and JSON.

Registered with :func:`graph.registry.writer` (the engine picks one by an output's type and
extension). CSV: a header row of the column names, then one line per row; a missing value
(None) is an empty cell, a float its ``repr`` rounded to 9 decimals. JSON: ``{"columns": [...],
"rows": [[...], ...]}`` (:meth:`graph.types.Table.to_json`), a missing value ``null``.
"""

from __future__ import annotations

from graph.registry import writer


def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(round(v, 9))
    return str(v)


@writer("table", "csv", doc="comma-separated, a header row then one line per row; empty = none")
def write_table_csv(path, table, meta):
    import csv

    with open(path, "w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh, lineterminator="\n")
        out.writerow(table.columns)
        for row in table.rows:
            out.writerow([_csv_cell(v) for v in row])


@writer("table", "json", doc='{"columns": [...], "rows": [[...], ...]}, null = none')
def write_table_json(path, table, meta):
    import json

    with open(path, "w", encoding="utf-8") as fh:
        json.dump(table.to_json(), fh, indent=1)
        fh.write("\n")
