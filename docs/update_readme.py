"""Regenerate the node vocabulary table in README.md from the node declarations.

    .venv/bin/python docs/update_readme.py      (or: make readme)
"""

from __future__ import annotations

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli import nodes_markdown  # noqa: E402
from graph.registry import default_registry  # noqa: E402

BEGIN, END = "<!-- nodes:begin -->", "<!-- nodes:end -->"


def updated(text: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    table = nodes_markdown(default_registry().describe())
    return f"{head}{BEGIN}\n{table}{END}{tail}"


def main() -> None:
    path = ROOT / "README.md"
    text = path.read_text()
    new = updated(text)
    if new != text:
        path.write_text(new)
        print("README.md: node table updated")
    else:
        print("README.md: node table current")


if __name__ == "__main__":
    main()
