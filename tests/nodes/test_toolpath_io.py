"""Program files (nodes/toolpath_io.py) and the ``toolpath`` value type (graph/types.py): the
text written as it is under every extension, the same bytes twice, stored by the cache
unchanged."""

from __future__ import annotations

import pytest

from graph.registry import default_registry
from graph.types import TYPES, Table
from nodes.carve.gcode import IDLE
from nodes.toolpath_io import EXTENSIONS
from tests.nodes._run import run_node


def _program():
    import numpy as np

    z = np.add.outer(np.linspace(0, 3, 24), np.linspace(0, 2, 32)).astype(np.float32)
    return run_node("toolpath", {"height": z}, width_mm=16.0, tool_mm=2.0,
                    stepover_mm=0.8)["gcode"]


def test_the_same_program_gives_the_same_bytes_in_every_file(tmp_path):
    text = _program()
    assert text == _program() and text.isascii() and text.startswith("G21\n")
    registry = default_registry()
    assert registry.extensions("toolpath") == sorted(EXTENSIONS)
    data = set()
    for ext in EXTENSIONS:
        for k in range(2):
            path = tmp_path / f"p{k}.{ext}"
            registry.writer_for("toolpath", ext).func(str(path), text, {"relief:recipe": "r"})
            data.add(path.read_bytes())
    assert data == {text.encode("ascii")}


def test_the_toolpath_type_is_text_stored_as_it_is():
    from graph.cache.memory import value_bytes

    kind = TYPES["toolpath"]
    assert not kind.is_map and kind.size("G21\n") is None
    text = "G21\nG90\nG0 Z5\nM30\n"
    arrays = kind.to_arrays(text)
    assert kind.from_arrays(arrays) == text and value_bytes({"g": text}) == len(text)
    for bad in (b"G21\n", 3, "G21 \u00b5\n"):
        with pytest.raises(TypeError):
            kind.coerce(bad)


def test_a_program_goes_through_the_cache_unchanged(tmp_path):
    from graph.cache import DiskStore

    store = DiskStore(tmp_path / "cache")
    text = IDLE + "G0 X1.5\n"
    ports = {"gcode": "toolpath", "table": "table"}
    store.put("ab" * 32, ports, {"gcode": text, "table": Table(("a",), ((1.0,),))})
    got = store.get("ab" * 32, ports)
    assert got["gcode"] == text and store.map_sizes("ab" * 32, ports) == []
