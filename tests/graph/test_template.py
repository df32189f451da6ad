"""${node.param} in a text param quotes the value the run resolved for that param."""

from __future__ import annotations

import pytest

from graph.errors import ParamError
from graph.params import resolve
from graph.recipe import load_recipe
from graph.registry import default_registry
from graph.template import expand_references
from tests.helpers import run_cli, write_recipe

# the bounds docs/recipes.md gives: a text param at most 65,536 characters once expanded, a
# recipe's expanded texts at most 1 MiB together
TEXT_CHARS = 65_536
TOTAL_CHARS = 1 << 20

RECIPE = """
version: 1
nodes:
  src: {type: sample, params: {name: torus, size: 32}}
  att: {type: attenuate_gradient, in: {gradient: g}, params: {a: 2.5}}
  g: {type: height_to_gradient, in: {height: src.height}}
  look: {type: shade, in: {height: src.height}}
  cap: {type: caption, in: {image: look}, params: {text: "a ${att.a}, bands ${att.bands}\\n${src.name} $${x}"}}
"""


def test_quotes_resolved_values(tmp_path):
    path = write_recipe(tmp_path, RECIPE)
    reg = default_registry()
    text = resolve(load_recipe(path), reg).values["cap"]["text"]
    assert text == "a 2.5, bands []\ntorus $${x}"
    text = resolve(load_recipe(path), reg,
                   sets=["att.a=7", "att.bands=[2, 1]"]).values["cap"]["text"]
    assert text.startswith("a 7, bands [2, 1]\n")


def test_one_pass_only():
    values = {"a": {"t": "${b.t}"}, "b": {"t": "${a.t}"}}
    expand_references(values, {"a": {"t": "str"}, "b": {"t": "str"}})
    assert values == {"a": {"t": "${a.t}"}, "b": {"t": "${b.t}"}}


def test_unknown_reference_is_a_user_error(tmp_path, capsys):
    path = write_recipe(tmp_path, RECIPE.replace("${att.a}", "${att.nope}"))
    with pytest.raises(ParamError):
        resolve(load_recipe(path), default_registry())
    code, _, err = run_cli(["validate", path], capsys)
    assert code == 2 and err.startswith("error:") and "cap" in err and "text" in err


def _quoting(tmp_path, long_chars: int, references: int, captions: int = 1):
    """A recipe whose captions quote a ``long_chars`` text ``references`` times each."""
    refs = " ".join(["${src_cap.text}"] * references)
    lines = ["version: 1", "nodes:",
             "  src: {type: sample, params: {name: torus, size: 32}}",
             "  look: {type: shade, in: {height: src.height}}",
             f"  src_cap: {{type: caption, in: {{image: look}}, params: {{text: '{'x' * long_chars}'}}}}"]
    lines += [f"  cap{i}: {{type: caption, in: {{image: look}}, params: {{text: '{refs}'}}}}"
              for i in range(captions)]
    return write_recipe(tmp_path, "\n".join(lines) + "\n")


def test_expansion_within_bounds_is_exact(tmp_path):
    n = TEXT_CHARS // 1001  # n quotes of 1000 characters and n - 1 spaces fit
    path = _quoting(tmp_path, 1000, n)
    text = resolve(load_recipe(path), default_registry()).values["cap0"]["text"]
    assert text == " ".join(["x" * 1000] * n)


def test_one_text_past_its_bound_is_refused(tmp_path, capsys):
    path = _quoting(tmp_path, 1000, TEXT_CHARS // 1000 + 1)
    with pytest.raises(ParamError, match=f"past {TEXT_CHARS} characters"):
        resolve(load_recipe(path), default_registry())
    code, out, err = run_cli(["validate", path], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:")
    assert "cap0" in err and "text" in err and len(err) < 400


def test_a_bomb_is_refused_before_it_grows(tmp_path):
    """2000 references to a 2000-character text would be 4 MB a caption: the first caption is
    refused as soon as its pieces pass the bound, long before the whole text exists."""
    import tracemalloc

    path = _quoting(tmp_path, 2000, 2000)
    recipe = load_recipe(path)
    tracemalloc.start()
    try:
        with pytest.raises(ParamError):
            resolve(recipe, default_registry())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2_000_000


def test_many_texts_together_are_bounded(tmp_path):
    per = TEXT_CHARS // 1001  # each caption is within its own bound
    captions = TOTAL_CHARS // (per * 1001) + 1  # but together they pass the recipe's
    path = _quoting(tmp_path, 1000, per, captions)
    with pytest.raises(ParamError, match="together"):
        resolve(load_recipe(path), default_registry())
    fewer = _quoting(tmp_path, 1000, per, captions - 1)
    resolve(load_recipe(fewer), default_registry())  # just within: accepted


# -- in process: the quoting and the bounds, character by character --------------------------
def _expand(values, kinds=None):
    kinds = kinds or {nid: {p: "str" for p in ps} for nid, ps in values.items()}
    expand_references(values, kinds, file="r.yaml")
    return values


@pytest.mark.parametrize("value, text", [(True, "true"), (False, "false"), (2.5, "2.5"),
                                         (1e-7, "1e-07"), (3.0, "3"), (7, "7"), (None, "none"),
                                         ([1, 2.5, True], "[1, 2.5, true]"), ((), "[]"),
                                         ("word", "word")])
def test_each_kind_of_value_is_quoted_as_a_recipe_writes_it(value, text):
    values = _expand({"a": {"v": value}, "c": {"t": "<${a.v}>"}},
                     {"a": {"v": "other"}, "c": {"t": "str"}})
    assert values["c"]["t"] == f"<{text}>"
    assert values["a"]["v"] == value  # not a text param: left as it is


def test_only_text_params_holding_a_reference_are_expanded():
    values = {"a": {"n": 3, "t": "${a.n} and ${a.n}", "u": "${a.n}", "w": "$ {a.n}"}}
    _expand(values, {"a": {"n": "int", "t": "str", "u": "path", "w": "str"}})
    assert values["a"] == {"n": 3, "t": "3 and 3", "u": "${a.n}", "w": "$ {a.n}"}
    values = {"a": {"t": 5}}  # a text param's value that is no text (refused elsewhere)
    _expand(values, {"a": {"t": "str"}})
    assert values == {"a": {"t": 5}}


def test_a_reference_to_an_unknown_node_or_param_names_itself_and_its_place():
    for ref in ("${nope.t}", "${a.nope}"):
        with pytest.raises(ParamError) as e:
            _expand({"a": {"t": "x"}, "c": {"t": f"say {ref}"}})
        assert e.value.message == f"{ref} names no param of a node of the recipe"
        assert (e.value.node, e.value.field, e.value.file) == ("c", "params.t", "r.yaml")


def test_a_long_unknown_reference_is_quoted_in_part():
    ref = "${a." + "p" * 100 + "}"
    with pytest.raises(ParamError) as e:
        _expand({"a": {"t": "x"}, "c": {"t": ref}})
    assert e.value.message == f"{ref[:60]} names no param of a node of the recipe"


@pytest.mark.parametrize("before, after", [(0, 0), (3, 0), (0, 3), (2, 5)])
def test_a_text_of_exactly_the_bound_is_taken_and_one_more_character_is_refused(before, after):
    quoted = "q" * (TEXT_CHARS - before - after)
    text = "b" * before + "${a.t}" + "e" * after
    values = _expand({"a": {"t": quoted}, "c": {"t": text}})
    assert values["c"]["t"] == "b" * before + quoted + "e" * after
    for longer in (text + "!", "!" + text):
        with pytest.raises(ParamError) as e:
            _expand({"a": {"t": quoted}, "c": {"t": longer}})
        assert e.value.message == f"the text expands past {TEXT_CHARS} characters"
        assert (e.value.node, e.value.field) == ("c", "params.t")


def test_the_recipes_texts_together_are_bounded_to_the_character():
    quoted = "q" * (TEXT_CHARS - 6)
    n = TOTAL_CHARS // TEXT_CHARS  # n texts of exactly TEXT_CHARS characters fill the bound
    values = {"a": {"t": quoted}, "b": {"t": "y"}}
    values.update({f"c{i}": {"t": "${a.t}123456"} for i in range(n)})
    _expand(values)
    assert all(len(values[f"c{i}"]["t"]) == TEXT_CHARS for i in range(n))
    values = {"a": {"t": quoted}, "b": {"t": "y"}}
    values.update({f"c{i}": {"t": "${a.t}123456"} for i in range(n)})
    values["z"] = {"t": "${b.t}"}  # one character more
    with pytest.raises(ParamError) as e:
        _expand(values)
    assert e.value.message == (f"the recipe's expanded texts pass {TOTAL_CHARS} characters "
                               "together")
    assert (e.value.node, e.value.field) == ("z", "params.t")


def test_texts_without_references_do_not_count_toward_the_recipes_bound():
    n = TOTAL_CHARS // TEXT_CHARS
    values = {f"p{i}": {"t": "p" * TEXT_CHARS} for i in range(n + 2)}  # plain: never expanded
    values["c"] = {"t": "${p0.t}"}
    _expand(values)
    assert values["c"]["t"] == "p" * TEXT_CHARS


def test_a_text_quoted_many_times_is_quoted_once_from_the_values_before_expansion():
    values = {"a": {"t": "${b.t}!"}, "b": {"t": "x"}, "c": {"t": "${a.t}${a.t}${b.t}"}}
    _expand(values)
    assert values == {"a": {"t": "x!"}, "b": {"t": "x"}, "c": {"t": "${b.t}!${b.t}!x"}}
