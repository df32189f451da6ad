"""Writing changed values into a recipe's text: only those bytes change, and the file reads
back with the new values."""

from __future__ import annotations

import pytest
import yaml

from graph.recipe import load_yaml
from studio.recipe_edit import edit_nodes, edit_values, format_value

TEXT = """\
# top comment
version: 1
nodes:
  a:   # node a
    type: sample
    params: {name: scene, size: 96}  # trailing
  b:
    type: gradient
    in: {normals: a}
    params:
      alpha: 1.0    # keep me
      # between
      nz_min: 0.01
  c:
    type: shade
    in: {height: b}
  d: {type: shade, in: {height: b}}
  e:
    type: solve
    params:
outputs:
  x.png: c
"""


def _params(text):
    return {nid: (n.get("params") or {}) for nid, n in yaml.safe_load(text)["nodes"].items()}


def test_replaced_values_keep_every_other_byte():
    new = edit_values(TEXT, {("a", "size"): 128, ("b", "alpha"): 0.5})
    assert new == TEXT.replace("size: 96}", "size: 128}").replace("alpha: 1.0 ", "alpha: 0.5 ")


def test_added_params_follow_the_mappings_style():
    new = edit_values(TEXT, {("a", "up"): "z", ("b", "crease"): 30.0, ("c", "azimuth"): 90.0,
                             ("d", "elevation"): 10.0, ("e", "lambda"): 0.1})
    assert "params: {name: scene, size: 96, up: z}  # trailing" in new
    assert "      nz_min: 0.01\n      crease: 30.0\n" in new
    assert "    in: {height: b}\n    params: {azimuth: 90.0}\n  d:" in new
    assert "d: {type: shade, in: {height: b}, params: {elevation: 10.0}}" in new
    assert "    params: {lambda: 0.1}\noutputs:" in new
    p = _params(new)
    assert p["a"]["up"] == "z" and p["b"]["crease"] == 30.0 and p["c"]["azimuth"] == 90.0
    assert p["d"]["elevation"] == 10.0 and p["e"]["lambda"] == 0.1 and p["b"]["alpha"] == 1.0
    assert new.startswith("# top comment\n") and "# between" in new and "# keep me" in new


@pytest.mark.parametrize("value", [True, False, None, 3, -2.5, 1e-07, 0.1 + 0.2, "plain",
                                   "needs: quoting", "yes", "12", "", [1, 2, 3],
                                   {"frac": [0.1, 0.2, 0.5, 0.25]}, "a/b.png"])
def test_formatted_values_read_back_the_same(value):
    text = format_value(value)
    assert "\n" not in text
    assert yaml.safe_load(f"k: {text}")["k"] == value
    assert load_yaml(f"k: {text}", "t.yaml")["k"] == value  # and as the recipe loader reads it


def test_unknown_node_is_refused():
    with pytest.raises(ValueError, match="'zz'"):
        edit_values(TEXT, {("zz", "x"): 1})


# -- nodes and wires ---------------------------------------------------------------------------
def _entries(text):
    from graph.recipe import NodeEntry

    return {nid: NodeEntry(nid, n["type"], dict(n.get("in") or {}), dict(n.get("params") or {}))
            for nid, n in yaml.safe_load(text)["nodes"].items()}


def _with(entries, **changes):
    """``entries`` with new nodes inserted before the named ones and inputs replaced:
    changes = {id: ("before", reader, entry)} or {id: ("in", {port: ref or None})}."""
    out = {}
    for nid, e in entries.items():
        for new, (how, *rest) in changes.items():
            if how == "before" and rest[0] == nid:
                out[new] = rest[1]
        if nid in changes and changes[nid][0] == "in":
            ins = dict(e.inputs)
            for port, ref in changes[nid][1].items():
                if ref is None:
                    ins.pop(port, None)
                else:
                    ins[port] = ref
            e = type(e)(e.id, e.type, ins, e.params)
        out[nid] = e
    return out


def _loader(nid, path):
    from graph.recipe import NodeEntry

    return NodeEntry(nid, "load_mask", {}, {"path": path})


def test_unchanged_nodes_keep_the_text():
    assert edit_nodes(TEXT, _entries(TEXT)) == TEXT


def test_added_nodes_and_wires_follow_the_style_around_them_and_go_back():
    live = _with(_entries(TEXT), c_m=("before", "c", _loader("c_m", "c.png")),
                 d_m=("before", "d", _loader("d_m", "d m.png")),
                 a=("in", {"mask": "c_m"}), b=("in", {"normals": "d_m"}),
                 d=("in", {"mask": "d_m"}), e=("in", {"mask": "c_m"}))
    new = edit_nodes(TEXT, live)
    # block nodes get a block node, a flow line a flow line; `in` goes after `type`
    assert "  c_m:\n    type: load_mask\n    params: {path: c.png}\n  c:\n" in new
    assert '  d_m: {type: load_mask, params: {path: d m.png}}\n  d: {type: shade, ' \
           "in: {height: b, mask: d_m}}\n" in new
    assert "  a:   # node a\n    type: sample\n    in: {mask: c_m}\n    params: {name:" in new
    assert "    in: {normals: d_m}\n" in new
    assert "    type: solve\n    in: {mask: c_m}\n    params:\n" in new
    back = _entries(new)
    assert list(back) == list(live)
    for nid, e in live.items():
        assert (back[nid].type, back[nid].inputs, back[nid].params) == (e.type, e.inputs,
                                                                        e.params), nid
    # and from there back to the text as it was, byte for byte
    assert edit_nodes(new, _entries(TEXT)) == TEXT


def test_block_inputs_and_removed_nodes():
    text = ("nodes:\n  a: {type: sample}\n  # the mask\n  m: {type: load_mask, params: {path: "
            "m.png}}\n  b:\n    type: edit_region\n    in:\n      normals: a   # keep\n"
            "      mask: m\n    params: {op: flatten}\n")
    live = _entries(text)
    del live["m"]
    live["b"].inputs = {"normals": "a", "mask": "a.mask"}
    new = edit_nodes(text, live)
    assert new == ("nodes:\n  a: {type: sample}\n  # the mask\n  b:\n    type: edit_region\n"
                   "    in:\n      normals: a   # keep\n      mask: a.mask\n"
                   "    params: {op: flatten}\n")
    live["b"].inputs = {"normals": "a"}
    assert "    in:\n      normals: a   # keep\n    params:" in edit_nodes(text, live)
    live["b"].inputs = {}
    assert "  b:\n    type: edit_region\n    params: {op: flatten}\n" in edit_nodes(text, live)
    # a flow `in` that loses an item is written anew, the kept values as they were written
    flow = "nodes:\n  b: {type: select, in: {a: x, b: 'y', mask: m}}\n"
    live = _entries(flow)
    live["b"].inputs = {"a": "x", "b": "y"}
    assert edit_nodes(flow, live) == "nodes:\n  b: {type: select, in: {a: x, b: 'y'}}\n"


def test_a_node_added_last_and_in_a_flow_nodes_mapping():
    live = _entries(TEXT)
    live["z"] = _loader("z", "z.png")
    new = edit_nodes(TEXT, live)
    assert "    params:\n  z:\n    type: load_mask\n    params: {path: z.png}\noutputs:" in new
    flow = "version: 1\nnodes: {a: {type: sample}, b: {type: shade, in: {height: a}}}\n"
    live = _with(_entries(flow), m=("before", "b", _loader("m", "m.png")),
                 b=("in", {"mask": "m"}))
    new = edit_nodes(flow, live)
    assert new == ("version: 1\nnodes: {a: {type: sample}, m: {type: load_mask, params: "
                   "{path: m.png}}, b: {type: shade, in: {height: a, mask: m}}}\n")
    assert edit_nodes(new, _entries(flow)) == flow


def test_values_that_cannot_be_written_are_refused():
    for bad in (float("inf"), float("nan")):
        with pytest.raises(ValueError, match="only finite numbers"):
            format_value(bad)
    with pytest.raises(ValueError, match="cannot write a set value"):
        format_value({1, 2})
    assert format_value((1, "a b", None)) == "[1, a b, null]"
    assert format_value(" padded") == '" padded"' and format_value("1.5") == '"1.5"'
    assert format_value(2.0) == "2.0" and format_value(1e20) == "1.0e+20"


@pytest.mark.parametrize("text,why", [("- a\n- b\n", "not a mapping"),
                                      ("version: 1\n", "no nodes mapping"),
                                      ("nodes: [a, b]\n", "no nodes mapping")])
def test_a_recipe_that_is_no_mapping_of_nodes_is_refused(text, why):
    with pytest.raises(ValueError, match=why):
        edit_values(text, {("a", "x"): 1})
    with pytest.raises(ValueError, match=why):
        edit_nodes(text, {})


def test_params_written_where_params_is_null_or_missing_or_not_a_mapping():
    text = "nodes:\n  a:\n    type: blur\n    params: ~\n  b:\n    type: blur\n"
    new = edit_values(text, {("a", "sigma"): 2.0, ("b", "sigma"): 3.0})
    assert new == ("nodes:\n  a:\n    type: blur\n    params: {sigma: 2.0}\n  b:\n"
                   "    type: blur\n    params: {sigma: 3.0}\n")
    # the last line without its newline, and a node whose last item is a block mapping
    text = "nodes:\n  a:\n    type: blur\n    params:\n      sigma: 1.0"
    assert edit_values(text, {("a", "truncate"): 4.0}) == text + "\n      truncate: 4.0\n"
    text = "nodes:\n  a:\n    type: blur\n    in:\n      image: b\n  b: {type: sample}\n"
    assert edit_values(text, {("a", "sigma"): 1.5}) == (
        "nodes:\n  a:\n    type: blur\n    in:\n      image: b\n    params: {sigma: 1.5}\n"
        "  b: {type: sample}\n")
    with pytest.raises(ValueError, match="node 'a': params is not a mapping"):
        edit_values("nodes:\n  a: {type: blur, params: [1]}\n", {("a", "sigma"): 1.0})
    with pytest.raises(ValueError, match="node 'a' is not a mapping"):
        edit_nodes("nodes:\n  a: 3\n", _entries("nodes:\n  a: {type: blur}\n"))


def test_inputs_written_into_every_form_of_a_node():
    from graph.recipe import NodeEntry

    def entry(nid, t, ins):
        return NodeEntry(nid, t, ins, {})

    # `in:` with nothing after it, and `in: {}`
    text = "nodes:\n  a:\n    type: blur\n    in:\n  b:\n    type: blur\n    in: {}\n"
    new = edit_nodes(text, {"a": entry("a", "blur", {"image": "b"}),
                            "b": entry("b", "blur", {"image": "a"})})
    assert new == ("nodes:\n  a:\n    type: blur\n    in: {image: b}\n  b:\n    type: blur\n"
                   "    in: {image: a}\n")
    # a flow node: `in` after its type; a node not starting with its type: `in` at its end
    text = "nodes:\n  a: {type: blur, params: {sigma: 1}}\n  b:\n    params: {x: 1}\n" \
           "    type: blur\n"
    new = edit_nodes(text, {"a": entry("a", "blur", {"image": "b"}),
                            "b": entry("b", "blur", {"image": "a"})})
    assert new == ("nodes:\n  a: {type: blur, in: {image: b}, params: {sigma: 1}}\n  b:\n"
                   "    params: {x: 1}\n    type: blur\n    in: {image: a}\n")
    # a block `in` gains an item at its end; a flow `in` loses its first item
    text = "nodes:\n  a:\n    type: merge\n    in:\n      x: b\n  b: {type: m, in: {p: a, q: a}}\n"
    new = edit_nodes(text, {"a": entry("a", "merge", {"x": "b", "y": "b.mask"}),
                            "b": entry("b", "m", {"q": "a"})})
    assert new == ("nodes:\n  a:\n    type: merge\n    in:\n      x: b\n      y: b.mask\n"
                   "  b: {type: m, in: {q: a}}\n")
    back = edit_nodes(new, _entries(text))  # and back: the lost item added at the end
    assert back == text.replace("{p: a, q: a}", "{q: a, p: a}")


def test_nodes_added_in_a_flow_mapping_last_and_after_comments():
    from graph.recipe import NodeEntry

    flow = "nodes: {a: {type: sample}}\n"
    live = {**_entries(flow), "z": NodeEntry("z", "blur", {"image": "a"}, {"sigma": 2.0})}
    assert edit_nodes(flow, live) == ("nodes: {a: {type: sample}, z: {type: blur, in: "
                                      "{image: a}, params: {sigma: 2.0}}}\n")
    text = "nodes:\n  a: {type: sample}\n  # the blur\n  # of a\n  b: {type: blur}\n"
    live = _with(_entries(text), m=("before", "b", _loader("m", "m.png")))
    assert edit_nodes(text, live) == ("nodes:\n  a: {type: sample}\n  m: {type: load_mask, "
                                      "params: {path: m.png}}\n  # the blur\n  # of a\n"
                                      "  b: {type: blur}\n")
    text = "nodes:\n  a:\n    type: sample"  # no final newline
    live = {**_entries(text), "b": _loader("b", "b.png")}
    assert edit_nodes(text, live) == text + "\n  b:\n    type: load_mask\n    params: {path: " \
                                            "b.png}\n"


def test_a_flow_input_mapping_that_loses_one_item_and_gains_another():
    from graph.recipe import NodeEntry

    text = "nodes:\n  b: {type: merge, in: {p: a, q: 'a'}}\n  a: {type: sample}\n"
    new = edit_nodes(text, {"b": NodeEntry("b", "merge", {"q": "a", "r": "a.mask"}, {}),
                            "a": NodeEntry("a", "sample", {}, {})})
    assert new == "nodes:\n  b: {type: merge, in: {q: 'a', r: a.mask}}\n  a: {type: sample}\n"


def test_a_node_added_before_one_goes_above_its_comments_at_any_indentation():
    text = "nodes:\n  a: {type: sample}\n# about b, at the margin\n  # and indented\n" \
           "  b: {type: blur}\n"
    live = _with(_entries(text), m=("before", "b", _loader("m", "m.png")))
    assert edit_nodes(text, live) == text.replace(
        "# about b", "  m: {type: load_mask, params: {path: m.png}}\n# about b")


def test_a_param_added_after_a_block_scalar_and_the_first_node_of_a_flow_mapping_removed():
    text = "nodes:\n  a:\n    type: t\n    params:\n      note: |\n        hello\n  b: {type: s}\n"
    assert edit_values(text, {("a", "x"): 1}) == text.replace("hello\n", "hello\n      x: 1\n")
    flow = "nodes: {a: {type: sample}, b: {type: shade}, c: {type: blur}}\n"
    live = _entries(flow)
    del live["a"]
    assert edit_nodes(flow, live) == "nodes: {b: {type: shade}, c: {type: blur}}\n"
    del live["c"]
    assert edit_nodes(flow, live) == "nodes: {b: {type: shade}}\n"
