"""The contract's nodes are declared with the contract's ports and defaults.

docs/nodes.md is generated from the declarations, and the contract (restated in
docs/nodes.md and docs/recipes.md) fixes, for each node of the paper's steps, its inputs, its
outputs and the defaults of the params it names. The project's own further params are free;
these are not."""

from __future__ import annotations

import pytest

import nodes.bilateral.node
import nodes.gradient
import nodes.h_function
import nodes.load
import nodes.mesh.node
import nodes.normal_ops
import nodes.photo
import nodes.render_mesh
import nodes.shade
import nodes.solve.node
from graph.registry import default_registry

MODULES = (nodes.bilateral.node, nodes.gradient, nodes.h_function, nodes.load, nodes.mesh.node,
           nodes.normal_ops, nodes.photo, nodes.render_mesh, nodes.shade, nodes.solve.node)

#: node type: (inputs, outputs, {param: default}) as the contract gives them ("?": optional;
#: a required path has no default)
CONTRACT = {
    "load_normals": ([], ["normals", "mask"], {"path": None}),
    "load_mask": ([], ["mask"], {"path": None}),
    "load_labels": ([], ["labels"], {"path": None}),
    "load_height": ([], ["height", "mask"], {"path": None, "scale": 1.0, "key": None}),
    "render_mesh": ([], ["normals", "height", "mask"],
                    {"path": None, "size": 512, "up": "y", "yaw": 0.0, "pitch": 0.0,
                     "roll": 0.0, "margin": 0.05, "smooth": True}),
    "height_to_normals": (["height", "mask?"], ["normals"], {}),
    "bilateral_split": (["normals"], ["base", "detail"],
                        {"sigma_c": 3.0, "sigma_s": 0.9, "pre_sigma_c": 0.0, "pre_sigma_s": 0.9}),
    "subtract": (["a", "b"], ["normals"], {}),
    "compose": (["detail", "base"], ["normals"], {}),
    "tune_detail": (["detail"], ["detail"], {"beta": 1.0, "gamma": 1.0, "theta_max": 0.0}),
    "transfer_patch": (["base", "detail", "patch_mask?"], ["normals"],
                       {"target": [0, 0], "mode": "transfer"}),
    "edit_region": (["normals", "mask"], ["normals"],
                    {"op": "smooth", "sigma": 8.0, "strength": 1.0}),
    "select": (["a", "b", "mask"], ["normals"], {"feather": 0.0}),
    "image_to_normals": (["image"], ["normals"], {"alpha1": 1.0, "ksize": 3}),
    "sketch": (["image", "erase?"], ["mask"],
               {"low": 50.0, "high": 150.0, "blur": 1.0, "min_length": 0}),
    "sketch_to_base": (["sketch"], ["normals"], {"iterations": 500}),
    "gradient": (["normals"], ["gradient"], {"alpha": 1.0}),
    "h_function": (["like?", "labels?", "image?", "mask?"], ["height"],
                   {"kind": "constant", "value": 0.0, "angle": 0.0, "low": 0.0, "high": 1.0,
                    "height": 1.0, "levels": [], "scale": 1.0, "blur": 0.0}),
    "solve": (["gradient", "h?", "mask?"], ["height"], {"lambda": 0.0, "boundary": "zero"}),
    "mesh": (["height", "mask?"], ["mesh"],
             {"width_mm": 100.0, "depth_mm": 5.0, "base_mm": 2.0, "crop": "plate",
              "simplify_mm": 0.0}),
    "shade": (["height"], ["image"], {"azimuth": 315.0, "elevation": 45.0,
                                      "exaggeration": 1.0}),
}


@pytest.mark.parametrize("node", sorted(CONTRACT))
def test_ports_and_defaults_are_the_contract_s(node):
    spec = default_registry().get(node)
    inputs, outputs, defaults = CONTRACT[node]
    names = [p.name for p in spec.inputs]
    assert [n for n in names if n in {x.rstrip("?") for x in inputs}] == [
        x.rstrip("?") for x in inputs]  # in the contract's order
    for x in inputs:  # what the contract makes optional is optional (the project may relax
        if x.endswith("?"):  # a required one, as edit_region's mask beside its region)
            assert spec.input(x[:-1]).optional
    assert [p.name for p in spec.outputs][:len(outputs)] == outputs
    declared = {p.name: p.default for p in spec.params}
    assert {k: declared.get(k, "absent") for k in defaults} == defaults
    assert spec.func.__module__ in {m.__name__ for m in MODULES}
