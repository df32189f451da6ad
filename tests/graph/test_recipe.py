"""Reading recipe files: safe YAML with lines, and every structural refusal naming its field
and line; what a good recipe is read into."""

from __future__ import annotations

import hashlib
import os

import pytest

from graph.errors import InputFileError, RecipeSchemaError, RecipeSyntaxError
from graph.recipe import load_recipe, load_yaml, parse_ref, read_text
from tests.helpers import write_recipe

NODE = "src: {type: load_normals, params: {path: n.png}}"


def test_a_good_recipe_is_read_with_its_lines(tmp_path):
    text = f"""\
version: 1
name: probe
description: a test
presets: soft
nodes:
  {NODE}
  split:
    type: bilateral_split
    in:
      normals: src
    params:
      sigma_c: 2
      sigma_s: 0.5
outputs:
  detail.png: split.detail
  base.npy: split.base
"""
    path = write_recipe(tmp_path, text, "r.yaml")
    r = load_recipe(path)
    assert (r.name, r.description, r.presets, r.presets_line) == ("probe", "a test", ["soft"], 4)
    assert r.sha256 == hashlib.sha256(text.encode()).hexdigest()
    assert r.file == str(path) and r.folder == tmp_path.resolve()
    assert list(r.nodes) == ["src", "split"]
    split = r.nodes["split"]
    assert (split.id, split.type, split.inputs, split.params, split.line) == (
        "split", "bilateral_split", {"normals": "src"}, {"sigma_c": 2, "sigma_s": 0.5}, 7)
    assert split.input_lines == {"normals": 10}
    assert split.param_lines == {"sigma_c": 12, "sigma_s": 13}
    assert r.nodes["src"].line == 6 and r.nodes["src"].inputs == {}
    assert [(o.name, o.ref, o.line) for o in r.outputs.values()] == [
        ("detail.png", "split.detail", 15), ("base.npy", "split.base", 16)]


def test_defaults_of_the_optional_sections(tmp_path):
    r = load_recipe(write_recipe(tmp_path, f"version: 1\nnodes:\n  {NODE}\n", "mine.yaml"))
    assert (r.name, r.description, r.presets, r.outputs, r.presets_line) == (
        "mine", "", [], {}, 1)
    r = load_recipe(write_recipe(tmp_path, f"version: 1\ndescription:\npresets:\noutputs:\n"
                                           f"nodes:\n  src: {{type: load_normals, in: , "
                                           f"params: }}\n"))
    assert (r.description, r.presets, r.outputs) == ("", [], {})
    assert r.nodes["src"].params == {} and r.nodes["src"].inputs == {}


V = "version: 1\n"
N = f"nodes:\n  {NODE}\n"
CASES = [
    # text, error class, field, line, fragment
    ("", RecipeSchemaError, None, None, "the recipe is empty"),
    ("- a\n", RecipeSchemaError, None, 1, "must be a mapping"),
    ("version: 1\nnodez: {}\n" + N, RecipeSchemaError, "nodez", 2, "did you mean 'nodes'"),
    (N, RecipeSchemaError, "version", 1, "'version: 1' is required"),
    ("version: 2\n" + N, RecipeSchemaError, "version", 1, "unsupported version 2"),
    ("version: true\n" + N, RecipeSchemaError, "version", 1, "unsupported version True"),
    ("version: '1'\n" + N, RecipeSchemaError, "version", 1, "unsupported version '1'"),
    (V + "name: a/b\n" + N, RecipeSchemaError, "name", 2, "without '/'"),
    (V + "name: ' '\n" + N, RecipeSchemaError, "name", 2, "non-empty"),
    (V + "name: '..'\n" + N, RecipeSchemaError, "name", 2, "non-empty"),
    (V + "name: '.'\n" + N, RecipeSchemaError, "name", 2, "non-empty"),
    (V + "name: 3\n" + N, RecipeSchemaError, "name", 2, "non-empty"),
    (V + "description: [a]\n" + N, RecipeSchemaError, "description", 2, "must be a string"),
    (V + "presets: {a: 1}\n" + N, RecipeSchemaError, "presets", 2, "list of preset names"),
    (V + "presets: [a, 3]\n" + N, RecipeSchemaError, "presets", 2, "list of preset names"),
    (V + "presets: [a, '']\n" + N, RecipeSchemaError, "presets", 2, "list of preset names"),
    (V + "outputs: {}\n", RecipeSchemaError, "nodes", 1, "has no 'nodes' section"),
    (V + "nodes: {}\n", RecipeSchemaError, "nodes", 2, "non-empty mapping"),
    (V + "nodes: [a]\n", RecipeSchemaError, "nodes", 2, "non-empty mapping"),
    (V + "nodes:\n  Src: {type: load_normals}\n", RecipeSchemaError, "id", 3, "bad node id 'Src'"),
    (V + "nodes:\n  1: {type: load_normals}\n", RecipeSchemaError, "id", 3, "bad node id 1"),
    (V + "nodes:\n  src: load_normals\n", RecipeSchemaError, None, 3, "a node must be a mapping"),
    (V + "nodes:\n  src:\n    type: load_normals\n    parms: {}\n", RecipeSchemaError, "parms",
     5, "did you mean 'params'"),
    (V + "nodes:\n  src: {params: {}}\n", RecipeSchemaError, "type", 3, "'type' is required"),
    (V + "nodes:\n  src: {type: ''}\n", RecipeSchemaError, "type", 3, "'type' is required"),
    (V + "nodes:\n  src:\n    type: 3\n", RecipeSchemaError, "type", 4, "'type' is required"),
    (V + "nodes:\n  src:\n    type: compose\n    in: [a]\n", RecipeSchemaError, "in", 5,
     "'in' must be a mapping"),
    (V + "nodes:\n  src:\n    type: compose\n    in:\n      1: a\n", RecipeSchemaError, "in", 6,
     "bad input port name 1"),
    (V + "nodes:\n  src:\n    type: compose\n    in:\n      a: b.c.d\n", RecipeSchemaError,
     "in.a", 6, "bad reference 'b.c.d'"),
    (V + "nodes:\n  src:\n    type: compose\n    params: [1]\n", RecipeSchemaError, "params", 5,
     "'params' must be a mapping"),
    (V + N + "outputs: [a.png]\n", RecipeSchemaError, "outputs", 4, "must be a mapping of file"),
    (V + N + "outputs:\n  3: src\n", RecipeSchemaError, "outputs", 5, "bad output name 3"),
    (V + N + "outputs:\n  a.png: Src\n", RecipeSchemaError, "outputs.a.png", 5, "bad reference"),
    (V + N + "outputs:\n  a.png: 3\n", RecipeSchemaError, "outputs.a.png", 5, "bad reference 3"),
    (V + N + "nodes: {}\n", RecipeSyntaxError, None, 4, "duplicate key 'nodes'"),
    (V + "nodes:\n  [a]: 1\n", RecipeSyntaxError, None, 3, "a mapping key must be a plain value"),
    (V + "nodes: !!python/name:os.system\n", RecipeSyntaxError, None, 2,
     "tag tag:yaml.org,2002:python/name:os.system is not allowed"),
    (V + "nodes: {a: [\n", RecipeSyntaxError, None, 3, "invalid YAML"),
]


@pytest.mark.parametrize("text, cls, field, line, fragment", CASES,
                         ids=[f"{i}-{c[4][:24]}" for i, c in enumerate(CASES)])
def test_structural_refusals(tmp_path, text, cls, field, line, fragment):
    path = tmp_path / "r.yaml"
    path.write_text(text)
    with pytest.raises(cls) as err:
        load_recipe(path)
    e = err.value
    assert type(e) is cls
    assert (e.file, e.field, e.line) == (str(path), field, line), str(e)
    assert fragment in e.message, e.message


def test_files_that_cannot_be_read(tmp_path):
    with pytest.raises(InputFileError) as err:
        read_text(tmp_path / "absent.yaml")
    assert err.value.message == "recipe file not found"
    with pytest.raises(InputFileError) as err:
        read_text(tmp_path, "preset")
    assert err.value.message == "preset path is a folder, not a file"
    (tmp_path / "latin.yaml").write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(RecipeSyntaxError) as err:
        read_text(tmp_path / "latin.yaml")
    assert err.value.message == "recipe file is not UTF-8 text"
    (tmp_path / "ok.yaml").write_bytes("name: café\n".encode())
    assert read_text(tmp_path / "ok.yaml") == ("name: café\n", "name: café\n".encode())
    locked = tmp_path / "locked.yaml"
    locked.write_text("x")
    real_open = os.open

    def refuse(path, *a, **kw):  # as a file without read permission does (also for root)
        if str(path) == str(locked):
            raise PermissionError(13, "Permission denied")
        return real_open(path, *a, **kw)

    import unittest.mock

    with unittest.mock.patch.object(os, "open", refuse):
        with pytest.raises(InputFileError) as err:
            read_text(locked)
    assert err.value.message == "cannot read recipe file: Permission denied"


def test_yaml_lines_and_numbers():
    doc = load_yaml("a: 1\nb:\n  c: 2e3\n  d: [1, 2]\n", "f.yaml")
    assert doc == {"a": 1, "b": {"c": 2000.0, "d": [1, 2]}}
    assert (doc.line, doc.line_of("a"), doc.line_of("b"), doc["b"].line_of("c")) == (1, 1, 2, 3)
    assert doc.line_of("absent") == 1 and doc["b"].line == 3
    assert load_yaml("x: 1e5\ny: 1_0e1\nz: .5e1\nw: e5\n", "f") == {"x": 1e5, "y": 100.0,
                                                                   "z": 5.0, "w": "e5"}
    assert load_yaml("", "f") is None
    with pytest.raises(RecipeSyntaxError) as err:
        load_yaml("a: 1\na: 2\n", "f.yaml")
    assert (err.value.file, err.value.line) == ("f.yaml", 2)
    with pytest.raises(RecipeSyntaxError) as err:
        load_yaml("a: [1,\n", "f.yaml")
    assert err.value.file == "f.yaml" and err.value.line == 2
    assert err.value.message.startswith("invalid YAML: ")


@pytest.mark.parametrize("ref, ok", [
    ("src", ("src", None)), ("src.mask", ("src", "mask")), ("a_1.b_2", ("a_1", "b_2")),
    ("Src", None), ("src.", None), (".mask", None), ("a.b.c", None), ("1a", None),
    ("src.Mask", None), (3, None), (None, None), ("src mask", None),
])
def test_references(ref, ok):
    if ok:
        assert parse_ref(ref, file="f", node="n", field="in.x", line=3) == ok
    else:
        with pytest.raises(RecipeSchemaError) as err:
            parse_ref(ref, file="f", node="n", field="in.x", line=3)
        assert (err.value.file, err.value.node, err.value.field, err.value.line) == (
            "f", "n", "in.x", 3)


def test_nesting_up_to_the_bound_is_read():
    from graph.recipe import MAX_DEPTH

    assert MAX_DEPTH == 64
    deep = "[" * 64 + "]" * 64
    value = load_yaml(deep, "f.yaml")
    for _ in range(63):
        value = value[0]
    assert value == []
    with pytest.raises(RecipeSyntaxError) as err:
        load_yaml("[" * 65 + "]" * 65, "f.yaml")
    assert "nested more than 64 levels deep" in err.value.message and err.value.line == 1


def test_an_alias_inside_its_own_collection_is_refused():
    for text in ("a: &x [1, *x]\n", "a: &x {b: *x}\n", "a: &x [[2, [*x]]]\n"):
        with pytest.raises(RecipeSyntaxError) as err:
            load_yaml(text, "f.yaml")
        assert "an alias refers to the collection that contains it" in err.value.message
    # an alias of a sibling is fine, and counted
    assert load_yaml("a: &x [1, 2]\nb: *x\nc: [*x, *x]\n", "f.yaml") == {
        "a": [1, 2], "b": [1, 2], "c": [[1, 2], [1, 2]]}


@pytest.mark.parametrize("where", ["recipe", "--set", "--grid"])
def test_an_integer_too_long_to_read_is_a_user_error(tmp_path, capsys, where):
    from tests.helpers import run_cli

    huge = "9" * 5000
    size = huge if where == "recipe" else 24
    path = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          src: {{type: sample, params: {{name: torus, size: {size}}}}}
          look: {{type: shade, in: {{height: src.height}}}}
        """)
    argv = {"recipe": ["validate", path], "--set": ["validate", path, "--set", f"src.size={huge}"],
            "--grid": ["sweep", path, "--grid", f"src.size=8,{huge}", "--out", tmp_path / "o"]}
    code, _, err = run_cli(argv[where], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
    assert "5000 digits" in err and len(err) < 1200
    assert not (tmp_path / "o").exists()
