"""The node vocabulary as recipes see it: every node type's ports and its params' kinds,
defaults and ranges, against the record in tests/nodes/vocabulary.json.

A recipe that leaves a param out gets its default, so changing a default, a range or a port
changes what users' recipes do or accept. Such a change must be deliberate: after making it,
write the record again with ``python -m tests.nodes.test_vocabulary`` and say so in the
commit. (The docs' node reference is made from the declarations, so it always follows them.)
"""

from __future__ import annotations

import json
import pathlib

import nodes.bilateral.node
import nodes.carve.node
import nodes.classic.cignoni
import nodes.classic.compare
import nodes.classic.fields
import nodes.classic.ji2014
import nodes.classic.kerber
import nodes.classic.metrics
import nodes.classic.sun
import nodes.classic.weyrich
import nodes.gradient
import nodes.h_function
import nodes.labels
import nodes.load
import nodes.merge
import nodes.mesh.node
import nodes.normal_ops
import nodes.photo
import nodes.render_mesh
import nodes.samples
import nodes.shade
import nodes.solve.node
from graph.registry import default_registry

RECORD = pathlib.Path(__file__).with_name("vocabulary.json")
MODULES = (nodes.bilateral.node, nodes.carve.node, nodes.classic.cignoni, nodes.classic.compare,
           nodes.classic.fields, nodes.classic.ji2014, nodes.classic.kerber,
           nodes.classic.metrics, nodes.classic.sun, nodes.classic.weyrich, nodes.gradient,
           nodes.h_function, nodes.labels, nodes.load, nodes.merge, nodes.mesh.node,
           nodes.normal_ops, nodes.photo, nodes.render_mesh, nodes.samples, nodes.shade,
           nodes.solve.node)


def vocabulary() -> dict:
    """Node type -> its ports and params as a recipe meets them."""
    out = {}
    for name, spec in sorted(default_registry().specs.items()):
        out[name] = {
            "module": spec.func.__module__,
            "inputs": [[p.name, p.type, bool(p.optional)] for p in spec.inputs],
            "outputs": [[p.name, p.type] for p in spec.outputs],
            "params": [[p.name, p.kind, None if p.required else p.default, p.range_text()]
                       for p in spec.params],
        }
    return json.loads(json.dumps(out))  # tuples as lists, as the record holds them


def test_the_vocabulary_is_the_recorded_one():
    want = json.loads(RECORD.read_text())
    have = vocabulary()
    assert sorted(have) == sorted(want), "node types added or removed"
    for name in want:
        assert have[name] == want[name], (
            f"{name} changed: if that is deliberate, run python -m tests.nodes.test_vocabulary")


def test_every_module_declaring_nodes_is_listed_here():
    assert {s["module"] for s in vocabulary().values()} == {m.__name__ for m in MODULES}


if __name__ == "__main__":
    RECORD.write_text(json.dumps(vocabulary(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {RECORD}")
