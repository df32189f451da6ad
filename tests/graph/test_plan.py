"""Planning: steps in dependency order, skipped nodes, wiring, the plan-time refusals (with the
cycle itself named), output names, and the mermaid and dot drawings of the graph."""

from __future__ import annotations

import pytest

from graph.errors import (CycleError, DanglingReferenceError, InputFileError, MissingInputError,
                          OutputError, PortTypeError)
from graph.params import resolve
from graph.plan import Source, build_plan, safe_output_name, to_dot, to_mermaid
from graph.recipe import load_recipe
from graph.registry import default_registry
from tests.helpers import write_recipe

RECIPE = """
version: 1
name: probe
nodes:
  src: {type: load_normals, params: {path: n.png}}
  split: {type: bilateral_split, in: {normals: src}}
  unused: {type: bilateral_split, in: {normals: src}}
  back: {type: compose, in: {detail: split.detail, base: split.base}}
outputs:
  detail.png: split.detail
  sub/back.npy: back
"""


def _plan(folder, text=RECIPE, check_files=False):
    recipe = load_recipe(write_recipe(folder, text))
    reg = default_registry()
    return build_plan(recipe, resolve(recipe, reg, cwd=folder), reg, check_files=check_files)


def _error(folder, text, cls, check_files=False):
    with pytest.raises(cls) as err:
        _plan(folder, text, check_files)
    return err.value


def test_steps_follow_the_wires_and_skip_what_no_output_needs(tmp_path):
    plan = _plan(tmp_path)
    assert [s.id for s in plan.steps] == ["src", "split", "back"]
    assert plan.skipped == ["unused"]
    back = plan.steps[2]
    assert back.inputs == {"detail": Source("split", "detail"), "base": Source("split", "base")}
    assert plan.steps[1].inputs == {"normals": Source("src", "normals")}  # first output port
    assert plan.wiring["unused"] == {"normals": Source("src", "normals")}
    assert plan.steps[1].params == plan.resolved.values["split"]
    # a node's step by its id; none for a skipped node or an unknown name
    assert [plan.step(n) for n in ("src", "split", "back")] == plan.steps
    assert plan.step("unused") is None and plan.step("nothing") is None
    assert [(o.name, o.ref, o.type, o.writer.ext) for o in plan.outputs] == [
        ("detail.png", "split.detail", "normals", "png"), ("sub/back.npy", "back.normals",
                                                            "normals", "npy")]
    assert set(plan.graph.edges) == {("src", "split"), ("src", "unused"), ("split", "back")}


def test_order_is_topological_and_then_by_name(tmp_path):
    text = """
version: 1
nodes:
  z: {type: compose, in: {detail: b, base: a}}
  b: {type: load_normals, params: {path: n.png}}
  a: {type: load_normals, params: {path: n.png}}
"""
    plan = _plan(tmp_path, text)
    assert [s.id for s in plan.steps] == ["a", "b", "z"] and plan.skipped == []


def test_only_the_ancestors_of_outputs_run(tmp_path):
    text = RECIPE.split("outputs:")[0] + "outputs:\n  m.png: src.mask\n"
    plan = _plan(tmp_path, text)
    assert [s.id for s in plan.steps] == ["src"]
    assert plan.skipped == ["split", "back", "unused"]  # in the order they would have run


def test_cycle_error_names_the_cycle(tmp_path):
    text = """
version: 1
nodes:
  src: {type: load_normals, params: {path: n.png}}
  a: {type: compose, in: {detail: c, base: src}}
  b: {type: compose, in: {detail: a, base: src}}
  c: {type: compose, in: {detail: b, base: src}}
outputs:
  x.png: a
"""
    e = _error(tmp_path, text, CycleError)
    # the cycle is named once round, closing on the node it starts from
    path = e.message.split("cycle: ")[1]
    nodes = path.split(" -> ")
    assert len(nodes) == 4 and nodes[0] == nodes[-1] and sorted(nodes[:3]) == ["a", "b", "c"]
    for x, y in zip(nodes, nodes[1:]):  # each arrow is a wire: y reads x
        assert {"a": "c", "b": "a", "c": "b"}[y] == x
    assert e.node == nodes[1] and e.field == "in"
    assert e.line == {"a": 4, "b": 5, "c": 6}[e.node]


def test_a_node_wired_to_itself_is_a_cycle(tmp_path):
    text = """
version: 1
nodes:
  src: {type: load_normals, params: {path: n.png}}
  a: {type: compose, in: {detail: a, base: src}}
"""
    e = _error(tmp_path, text, CycleError)
    assert e.message.endswith("cycle: a -> a") and e.node == "a"


@pytest.mark.parametrize("wire, cls, words", [
    ("{normals: nowhere}", DanglingReferenceError, ["names no node"]),
    ("{normals: src.masks}", DanglingReferenceError,
     ["has no output 'masks'", "did you mean 'mask'", "outputs: normals, mask"]),
    ("{normal: src}", DanglingReferenceError, ["has no input 'normal'", "inputs: normals"]),
    ("{normals: src.mask}", PortTypeError, ["'src.mask' is mask", "takes normals"]),
    ("{}", MissingInputError, ["required input 'normals' (normals) is not connected"]),
])
def test_wiring_mistakes(tmp_path, wire, cls, words):
    text = f"""
version: 1
nodes:
  src: {{type: load_normals, params: {{path: n.png}}}}
  split: {{type: bilateral_split, in: {wire}}}
"""
    e = _error(tmp_path, text, cls)
    assert e.node == "split" and e.line == 4
    assert all(w in e.message for w in words), e.message


def test_a_node_without_inputs_says_so(tmp_path):
    text = """
version: 1
nodes:
  src: {type: load_normals, params: {path: n.png}, in: {normals: src}}
"""
    e = _error(tmp_path, text, DanglingReferenceError)
    assert "it takes no inputs" in e.message and e.field == "in.normals"


def test_optional_inputs_may_stay_open_and_any_takes_every_type(tmp_path):
    text = """
version: 1
nodes:
  src: {type: load_normals, params: {path: n.png}}
  t: {type: transfer_patch, in: {base: src, detail: src}}
"""
    plan = _plan(tmp_path, text)
    assert set(plan.steps[1].inputs) == {"base", "detail"}


@pytest.mark.parametrize("name, ok", [
    ("a.png", "a.png"), ("sub/./a.png", "sub/a.png"), ("sub//a.png", "sub/a.png"),
    ("x/../a.png", None), ("../a.png", None), ("/a.png", None), ("~/a.png", None),
    ("\\a.png", None), ("a\\b.png", None), ("c:a.png", None), ("", None), (".", None),
    ("..", None), ("sub/..", None), ("..a.png", None),
])
def test_safe_output_names(name, ok):
    assert safe_output_name(name) == ok


@pytest.mark.parametrize("outputs, words", [
    ("  ../d.png: split.detail\n", ["must be a relative path inside the output folder"]),
    ("  d.png: split.detail\n  ./d.png: split.base\n", ["output './d.png' is named twice"]),
    ("  d.npy: split.detail\n  d.npy/b.npy: split.base\n", ["'d.npy/b.npy' and output 'd.npy'"]),
    ("  d/b.npy: split.detail\n  d: split.base\n", ["'d' and output 'd/b.npy'"]),
    ("  d.stl: split.detail\n", ["is normals, which cannot be written as '.stl'", ".png",
                                 ".npy", ".exr"]),
    ("  d: split.detail\n", ["output 'd' needs an extension (.", ".png"]),
])
def test_output_mistakes(tmp_path, outputs, words):
    text = RECIPE.split("outputs:")[0] + "outputs:\n" + outputs
    e = _error(tmp_path, text, OutputError)
    assert all(w in e.message for w in words), e.message
    assert e.line == text.lstrip().splitlines().index(outputs.splitlines()[-1]) + 1


def test_names_that_only_share_a_prefix_do_not_clash(tmp_path):
    text = RECIPE.split("outputs:")[0] + ("outputs:\n  d.npy: split.detail\n"
                                         "  d.npyx/b.npy: split.base\n  d.npy.png: back\n")
    assert [o.name for o in _plan(tmp_path, text).outputs] == ["d.npy", "d.npyx/b.npy",
                                                               "d.npy.png"]


def test_input_files_checked_only_when_asked(tmp_path):
    e = _error(tmp_path, RECIPE, InputFileError, check_files=True)
    assert e.message.startswith("file not found:") and e.node == "src" and e.line == 4
    assert e.field == "params.path"
    (tmp_path / "n.png").mkdir()
    e = _error(tmp_path, RECIPE, InputFileError, check_files=True)
    assert e.message.startswith("not a file:") and e.line == 4
    (tmp_path / "n.png").rmdir()
    (tmp_path / "n.png").write_bytes(b"x")
    assert [s.id for s in _plan(tmp_path, RECIPE, check_files=True).steps] == ["src", "split",
                                                                              "back"]
    # a skipped node's files are not needed
    text = RECIPE.replace("unused: {type: bilateral_split, in: {normals: src}}",
                          "unused: {type: load_normals, params: {path: gone.png}}")
    assert _plan(tmp_path, text, check_files=True).skipped == ["unused"]


def test_mermaid_draws_every_node_wire_and_output(tmp_path):
    lines = to_mermaid(_plan(tmp_path)).splitlines()
    assert lines == [
        "flowchart LR",
        '    src["src<br/>load_normals"]',
        '    split["split<br/>bilateral_split"]',
        '    unused["unused<br/>bilateral_split"]',
        '    back["back<br/>compose"]',
        '    src -- "normals → normals" --> split',
        '    src -- "normals → normals" --> unused',
        '    split -- "detail → detail" --> back',
        '    split -- "base → base" --> back',
        '    out_detail_png[/"detail.png"/]',
        "    split -- detail --> out_detail_png",
        '    out_sub_back_npy[/"sub/back.npy"/]',
        "    back -- normals --> out_sub_back_npy",
    ]


def test_dot_draws_every_node_wire_and_output(tmp_path):
    text = to_dot(_plan(tmp_path))
    assert text.endswith("}\n")
    assert text.splitlines() == [
        'digraph "probe" {',
        "    rankdir=LR;",
        "    node [shape=box];",
        '    "src" [label="src\\nload_normals"];',
        '    "split" [label="split\\nbilateral_split"];',
        '    "unused" [label="unused\\nbilateral_split", style=dashed];',
        '    "back" [label="back\\ncompose"];',
        '    "src" -> "split" [label="normals → normals"];',
        '    "src" -> "unused" [label="normals → normals"];',
        '    "split" -> "back" [label="detail → detail"];',
        '    "split" -> "back" [label="base → base"];',
        '    "detail.png" [shape=note];',
        '    "split" -> "detail.png" [label="detail"];',
        '    "sub/back.npy" [shape=note];',
        '    "back" -> "sub/back.npy" [label="normals"];',
        "}",
    ]


def test_build_plan_checks_input_files_unless_told_not_to(tmp_path):
    recipe = load_recipe(write_recipe(tmp_path, RECIPE))
    reg = default_registry()
    resolved = resolve(recipe, reg, cwd=tmp_path)
    with pytest.raises(InputFileError):
        build_plan(recipe, resolved, reg)  # n.png is absent
    assert build_plan(recipe, resolved, reg, check_files=False).skipped == ["unused"]


# -- nodes declared here: a plan-time check, a probe, references by default port ------------------
import numpy as np  # noqa: E402

from graph.errors import ParamError, UserError  # noqa: E402
from graph.node import In, Int, Out, Path, declare  # noqa: E402
from graph.plan import prepare  # noqa: E402
from graph.registry import Registry  # noqa: E402


def _check_pair(params, connected):
    if params["lo"] > params["hi"]:
        raise ParamError("lo must not pass hi", field="lo")
    if params["lo"] < 0 and "b" not in connected:
        raise ParamError("a negative lo needs b", field="b")


def _probe(path, max_pixels):
    if max_pixels < 100:
        raise UserError(f"too many pixels for {max_pixels}")


@declare("_pair", version="1", inputs=[In("a", "height"), In("b", "height", optional=True)],
         outputs=[Out("height", "height"), Out("mask", "mask")],
         params=[Int("lo", 0, "low"), Int("hi", 1, "high")], check=_check_pair)
def _pair(a, b, lo, hi, ctx):
    return {"height": a, "mask": a > 0}


@declare("_file", version="1", outputs=[Out("height", "height")],
         params=[Path("path", "a file", probe=_probe)])
def _file(path, ctx):
    return np.load(path)


def _reg():
    base = default_registry()
    return Registry(list(base.specs.values()) + [_pair.spec, _file.spec],
                    list(base.writers.values()))


def _mine(tmp_path, nodes, outputs="", **kw):
    text = "version: 1\nnodes:\n" + nodes + ("outputs:\n" + outputs if outputs else "")
    return prepare(write_recipe(tmp_path, text), _reg(), **kw)


SRC = "  s: {type: _file, params: {path: h.npy}}\n"


def test_a_plan_time_check_refuses_at_the_params_line_naming_its_place(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    with pytest.raises(ParamError) as e:
        _mine(tmp_path, SRC + "  p:\n    type: _pair\n    in: {a: s}\n    params:\n"
                              "      hi: 1\n      lo: 5\n")
    assert (e.value.field, e.value.node, e.value.line) == ("params.lo", "p", 9)
    assert e.value.message == "lo must not pass hi" and e.value.file.endswith("recipe.yaml")
    with pytest.raises(ParamError) as e:
        _mine(tmp_path, SRC + "  p: {type: _pair, in: {a: s}, params: {lo: -1}}\n")
    assert (e.value.field, e.value.line) == ("in.b", 4)  # no line of its own: the node's
    plan = _mine(tmp_path, SRC + "  p: {type: _pair, in: {a: s, b: s}, params: {lo: -1}}\n")
    assert [s.id for s in plan.steps] == ["s", "p"]


def test_a_probe_checks_an_input_files_header_only_with_a_pixel_limit(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    _mine(tmp_path, SRC)  # no limit: not probed
    _mine(tmp_path, SRC, max_pixels=100)
    with pytest.raises(UserError) as e:
        _mine(tmp_path, "  s:\n    type: _file\n    params:\n      path: h.npy\n",
              max_pixels=99)
    assert e.value.message == "too many pixels for 99"
    assert (e.value.node, e.value.field, e.value.line) == ("s", "params.path", 6)
    _mine(tmp_path, SRC, max_pixels=99, check_files=False)  # files not checked: not probed


def test_a_reference_without_a_port_means_the_first_output(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    plan = _mine(tmp_path, SRC + "  p: {type: _pair, in: {a: s}}\n"
                                 "  q: {type: _pair, in: {a: p, b: p.height}}\n",
                 "  q.npy: q\n  m.png: p.mask\n")
    q = next(st for st in plan.steps if st.id == "q")
    assert q.inputs == {"a": Source("p", "height"), "b": Source("p", "height")}
    assert [(o.name, o.source, o.type) for o in plan.outputs] == [
        ("q.npy", Source("q", "height"), "height"), ("m.png", Source("p", "mask"), "mask")]


def test_a_reference_to_no_node_suggests_the_nearest_one(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    with pytest.raises(DanglingReferenceError) as e:
        _mine(tmp_path, SRC + "  p: {type: _pair, in: {a: ss}}\n")
    assert e.value.message == "reference 'ss' names no node (did you mean 's'?)"
    assert (e.value.node, e.value.field, e.value.line) == ("p", "in.a", 4)
    with pytest.raises(DanglingReferenceError) as e:
        _mine(tmp_path, SRC, "  a.npy: nothing\n")
    assert e.value.message == "reference 'nothing' names no node"
    assert (e.value.node, e.value.field, e.value.line) == (None, "outputs.a.npy", 5)


def test_without_outputs_every_node_is_a_step(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    plan = _mine(tmp_path, SRC + "  p: {type: _pair, in: {a: s}}\n  z: {type: _file, "
                                 "params: {path: h.npy}}\n")
    assert [s.id for s in plan.steps] == ["s", "p", "z"] and plan.skipped == []
    assert plan.wiring == {"s": {}, "p": {"a": Source("s", "height")}, "z": {}}
    plan = _mine(tmp_path, SRC + "  p: {type: _pair, in: {a: s}}\n  z: {type: _file, "
                                 "params: {path: h.npy}}\n", "  z.npy: z\n")
    assert [s.id for s in plan.steps] == ["z"] and plan.skipped == ["s", "p"]
    assert plan.wiring["p"] == {"a": Source("s", "height")}  # skipped ones wired too
    assert set(plan.graph.edges) == {("s", "p")}


@pytest.mark.parametrize("name, says", [
    ('"a\\0b.npy"', "an output name contains a NUL byte"),
    ("'" + "n" * 201 + ".npy'", "is longer than 200 bytes"),
    ("'d/" + "\u00e9" * 99 + "xyz.npy'", "is longer than 200 bytes"),
    (".relief-outputs.json", ".relief-outputs.json is the output folder's record of what it "
                             "holds; name the output otherwise"),
])
def test_output_names_the_folder_cannot_hold(tmp_path, name, says):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    with pytest.raises(OutputError) as e:
        _mine(tmp_path, SRC, f"  {name}: s\n")
    assert says in e.value.message and e.value.line == 5
    if "\\0" in name:
        assert e.value.field == "outputs.a\\0b.npy"


def test_an_output_name_of_exactly_200_bytes_a_part_is_taken(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    name = "n" * 196 + ".npy"
    plan = _mine(tmp_path, SRC, f"  d/{name}: s\n")
    assert plan.outputs[0].name == f"d/{name}"


def test_output_extensions_are_read_without_case(tmp_path):
    np.save(tmp_path / "h.npy", np.zeros((2, 2), np.float32))
    plan = _mine(tmp_path, SRC, "  A.NPY: s\n")
    assert plan.outputs[0].writer.ext == "npy" and plan.outputs[0].name == "A.NPY"
