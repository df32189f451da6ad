"""Parameter precedence: defaults < recipe presets < recipe params < --preset < --set."""

from __future__ import annotations

import pathlib

import pytest

from graph.errors import OverrideError, ParamError, PresetError, UserError
from graph.params import parse_set, resolve
from graph.recipe import load_recipe
from graph.registry import default_registry
from tests.helpers import write_recipe


def _setup(tmp_path, recipe_param: bool):
    presets = tmp_path / "presets"
    presets.mkdir()
    # recipe-level preset: sets sigma_c, sigma_s and pre_sigma_s
    (presets / "low.yaml").write_text(
        "description: recipe level\nparams:\n  bilateral_split: "
        "{sigma_c: 4.0, sigma_s: 0.5, pre_sigma_s: 0.7}\n")
    # command-line preset: sets sigma_c and sigma_s
    (presets / "high.yaml").write_text(
        "description: command line\nparams:\n  bilateral_split: {sigma_c: 6.0, sigma_s: 0.6}\n")
    params = "{sigma_c: 5.0, sigma_s: 0.55, pre_sigma_c: 1.5}" if recipe_param else "{}"
    return write_recipe(tmp_path, f"""
        version: 1
        presets: [low]
        nodes:
          src: {{type: load_normals, params: {{path: n.png}}}}
          split: {{type: bilateral_split, in: {{normals: src}}, params: {params}}}
        """)


def test_all_five_levels(tmp_path):
    path = _setup(tmp_path, recipe_param=True)
    res = resolve(load_recipe(path), default_registry(), cli_presets=["high"],
                  sets=["split.sigma_c=7"], cwd=tmp_path)
    v, src = res.values["split"], res.sources["split"]
    assert v["sigma_c"] == 7.0 and src["sigma_c"] == "--set"  # --set beats everything
    assert v["sigma_s"] == 0.6 and src["sigma_s"] == "preset high"  # --preset beats the recipe
    assert v["pre_sigma_c"] == 1.5 and src["pre_sigma_c"] == "recipe"  # recipe beats presets
    assert v["pre_sigma_s"] == 0.7 and src["pre_sigma_s"] == "preset low"  # preset beats default
    spec = default_registry().get("bilateral_split")
    assert src.get("sigma_s") and all(
        src[p.name] == "default" for p in spec.params
        if p.name not in ("sigma_c", "sigma_s", "pre_sigma_c", "pre_sigma_s"))


def test_recipe_preset_beneath_recipe_params(tmp_path):
    path = _setup(tmp_path, recipe_param=True)
    res = resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    assert res.values["split"]["sigma_c"] == 5.0
    assert res.values["split"]["pre_sigma_s"] == 0.7


def test_defaults_when_nothing_is_set(tmp_path):
    path = _setup(tmp_path, recipe_param=False)
    res = resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    assert res.values["split"]["sigma_c"] == 4.0  # the recipe's preset
    spec = default_registry().get("bilateral_split")
    assert res.values["split"]["pre_sigma_c"] == spec.param("pre_sigma_c").default


def test_set_value_is_yaml(tmp_path):
    ov = parse_set("patch.source=[0, 0, 64, 64]")
    assert ov.node == "patch" and ov.param == "source" and ov.value == [0, 0, 64, 64]
    assert parse_set("a.b=null").value is None
    assert parse_set("a.b=yes").value is True
    with pytest.raises(OverrideError):
        parse_set("nodot=3")


def test_path_params_resolve_against_their_file(tmp_path, monkeypatch):
    path = _setup(tmp_path, recipe_param=False)
    res = resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    assert pathlib.Path(res.values["src"]["path"]) == tmp_path / "n.png"
    other = tmp_path / "elsewhere"
    other.mkdir()
    res = resolve(load_recipe(path), default_registry(), sets=["src.path=x.png"], cwd=other)
    assert pathlib.Path(res.values["src"]["path"]) == other / "x.png"


def test_int_and_float_checks():
    spec = default_registry().get("bilateral_split")
    p = spec.param("sigma_c")
    assert p.check(3) == 3.0 and isinstance(p.check(3), float)
    with pytest.raises(ParamError):
        p.check(True)
    with pytest.raises(ParamError):
        p.check(float("nan"))


def test_exponent_numbers_are_numbers():
    """1e-3 is a number, as a user means it (YAML 1.1 alone would read a string)."""
    from graph.recipe import load_yaml

    assert load_yaml("a: 1e-3\nb: -2E+2\nc: 1.5e3\nd: abc1e3", "x") == \
        {"a": 0.001, "b": -200.0, "c": 1500.0, "d": "abc1e3"}
    assert parse_set("relief.lambda=1e-3").value == 0.001


def test_preset_for_absent_types_warns(tmp_path):
    path = _setup(tmp_path, recipe_param=False)
    (tmp_path / "presets" / "solver.yaml").write_text(
        "description: x\nparams:\n  solve: {lambda: 1.0}\n  bilateral_split: {sigma_c: 2.0}\n")
    res = resolve(load_recipe(path), default_registry(), cli_presets=["solver"], cwd=tmp_path)
    assert len(res.warnings) == 1 and "solve" in res.warnings[0] and "part" in res.warnings[0]
    res = resolve(load_recipe(path), default_registry(), cli_presets=["high"], cwd=tmp_path)
    assert res.warnings == []


HYBRID_OWL = """
    version: 1
    presets: [flattened]
    nodes:
      src: {type: load_normals, params: {path: n.png}}
      grad: {type: gradient, in: {normals: src}, params: {alpha: 1.0}}
      relief: {type: solve, in: {gradient: grad, mask: src.mask}, params: {lambda: 0.1}}
    """
PRESETS = pathlib.Path(__file__).resolve().parents[2] / "graphs" / "presets"


def test_a_preset_overridden_everywhere_it_applies_warns(tmp_path):
    """flattened sets gradient.alpha and solve.lambda; the recipe sets both: it changes
    nothing, and each node it is dead on is named."""
    path = write_recipe(tmp_path, HYBRID_OWL)
    res = resolve(load_recipe(path), default_registry(), preset_search=[PRESETS], cwd=tmp_path)
    assert res.values["grad"]["alpha"] == 1.0 and res.values["relief"]["lambda"] == 0.1
    assert len(res.warnings) == 2, res.warnings
    grad = next(w for w in res.warnings if "'grad'" in w)
    assert "preset flattened" in grad and "alpha" in grad and "recipe's params" in grad
    assert any("'relief'" in w and "lambda" in w for w in res.warnings)
    # one value left to the preset: it works there, no warning for that node
    path = write_recipe(tmp_path, HYBRID_OWL.replace(", params: {alpha: 1.0}", ""))
    res = resolve(load_recipe(path), default_registry(), preset_search=[PRESETS], cwd=tmp_path)
    assert res.values["grad"]["alpha"] == 2.0
    assert len(res.warnings) == 1 and "'relief'" in res.warnings[0]


def test_a_command_line_preset_overridden_by_set_warns(tmp_path):
    path = _setup(tmp_path, recipe_param=False)
    res = resolve(load_recipe(path), default_registry(), cli_presets=["high"],
                  sets=["split.sigma_c=7", "split.sigma_s=0.7"], cwd=tmp_path)
    assert len(res.warnings) == 1
    assert "preset high" in res.warnings[0] and "--set" in res.warnings[0]
    assert "'split'" in res.warnings[0] and "sigma_c, sigma_s are" in res.warnings[0]
    # partly overridden: the preset still sets sigma_s
    res = resolve(load_recipe(path), default_registry(), cli_presets=["high"],
                  sets=["split.sigma_c=7"], cwd=tmp_path)
    assert res.warnings == []


def test_the_readme_recipe_has_no_dead_preset(tmp_path):
    import re

    text = (PRESETS.parents[1] / "README.md").read_text()
    block = re.search(r"```yaml\n(.*?)```", text, re.S).group(1)
    assert "presets:" in block
    path = tmp_path / "owl.yaml"
    path.write_text(block)
    res = resolve(load_recipe(path), default_registry(), preset_search=[PRESETS], cwd=tmp_path)
    assert res.warnings == [], res.warnings


def test_set_value_may_contain_equals_signs():
    """Only the first '=' separates ID.PARAM from the value."""
    ov = parse_set("src.path=a=b.png")
    assert (ov.node, ov.param, ov.value) == ("src", "path", "a=b.png")
    assert parse_set("h.k=x=1").value == "x=1"
    ov = parse_set(" split.sigma_c = 3 ")  # spaces around the name and the value
    assert (ov.node, ov.param, ov.value, ov.text) == ("split", "sigma_c", 3, " split.sigma_c = 3 ")
    assert parse_set("a.b=").value is None and parse_set("a.b=  ").value is None


@pytest.mark.parametrize("text", ["a.b.c=1", "a=1", ".b=1", "a.=1", "A.b=1", "1a.b=1", "a b=1"])
def test_set_refuses_other_shapes(text):
    with pytest.raises(OverrideError) as err:
        parse_set(text)
    assert err.value.field == f"--set '{text}'" and err.value.message == "expected ID.PARAM=VALUE"
    assert str(err.value).count("--set") == 1


def test_set_value_that_is_not_yaml():
    with pytest.raises(OverrideError) as err:
        parse_set("a.b=[1, 2")
    assert err.value.message.startswith("the value is not valid YAML")
    assert err.value.field == "--set 'a.b=[1, 2'" and str(err.value).count("--set") == 1


def _two_node_recipe(folder, presets="[]"):
    return write_recipe(folder, f"""
        version: 1
        presets: {presets}
        nodes:
          src: {{type: load_normals, params: {{path: n.png}}}}
          split: {{type: bilateral_split, in: {{normals: src}}}}
        """)


def test_preset_paths_resolve_against_the_recipe_and_the_working_folder(tmp_path):
    """A preset named by a path: relative to the recipe's folder in the recipe, relative to the
    working folder on the command line; a bare name is looked up in presets/."""
    (tmp_path / "styles").mkdir()
    (tmp_path / "styles" / "soft.yaml").write_text(
        "params:\n  bilateral_split: {sigma_c: 3.5}\n")
    (tmp_path / "styles" / "flat.yml").write_text(
        "params:\n  bilateral_split: {sigma_s: 0.25}\n")
    work = tmp_path / "work"
    (work / "mine").mkdir(parents=True)
    (work / "mine" / "deep.yaml").write_text("params:\n  bilateral_split: {pre_sigma_c: 2.5}\n")
    path = _two_node_recipe(tmp_path, "[styles/soft.yaml, styles/flat.yml]")
    res = resolve(load_recipe(path), default_registry(), cli_presets=["mine/deep.yaml"],
                  cwd=work)
    v, src = res.values["split"], res.sources["split"]
    assert v["sigma_c"] == 3.5 and src["sigma_c"] == "preset soft"
    assert v["sigma_s"] == 0.25 and src["sigma_s"] == "preset flat"
    assert v["pre_sigma_c"] == 2.5 and src["pre_sigma_c"] == "preset deep"
    assert [p.path for p in res.presets] == [tmp_path / "styles" / "soft.yaml",
                                             tmp_path / "styles" / "flat.yml",
                                             work / "mine" / "deep.yaml"]
    # the command-line path is not looked for beside the recipe
    with pytest.raises(PresetError):
        resolve(load_recipe(path), default_registry(), cli_presets=["styles/soft.yaml"], cwd=work)
    # an absolute path is taken as it is
    res = resolve(load_recipe(_two_node_recipe(work)), default_registry(),
                  cli_presets=[str(tmp_path / "styles" / "soft.yaml")], cwd=work)
    assert res.values["split"]["sigma_c"] == 3.5


def test_find_preset_order(tmp_path):
    from graph.params import available_presets, find_preset

    first, second = tmp_path / "a", tmp_path / "b"
    first.mkdir()
    second.mkdir()
    (second / "look.yaml").write_text("params: {}\n")
    (second / "other.yml").write_text("params: {}\n")
    assert find_preset("look", [first, second], tmp_path) == second / "look.yaml"
    assert find_preset("other", [first, second], tmp_path) == second / "other.yml"
    (first / "look.yml").write_text("params: {}\n")
    assert find_preset("look", [first, second], tmp_path) == first / "look.yml"  # first folder
    (first / "look.yaml").write_text("params: {}\n")
    assert find_preset("look", [first, second], tmp_path) == first / "look.yaml"  # .yaml first
    assert find_preset("absent", [first, second], tmp_path) is None
    assert find_preset("b/other.yml", [], tmp_path) == second / "other.yml"
    assert find_preset("look.yaml", [], first) == first / "look.yaml"
    assert find_preset("a/absent.yaml", [], tmp_path) is None
    assert find_preset("a", [], tmp_path) is None  # a folder is not a preset
    found = available_presets([first, second, tmp_path / "none"])
    assert found == {"look": first / "look.yaml", "other": second / "other.yml"}


def test_unknown_preset_lists_the_available_ones(tmp_path):
    path = _two_node_recipe(tmp_path, "[sofft]")
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "soft.yaml").write_text("params: {}\n")
    (tmp_path / "presets" / "hard.yaml").write_text("params: {}\n")
    with pytest.raises(PresetError) as err:
        resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    msg = err.value.message
    assert "unknown preset 'sofft'" in msg and "did you mean 'soft'" in msg
    assert "available: hard, soft" in msg
    assert err.value.file == str(path) and err.value.line == 2 and err.value.field == "presets"


@pytest.mark.parametrize("body, field, line, words", [
    ("description: x\nparams: {}\nrecipe: [demo]\n", "recipe", 3, ["unknown key 'recipe'",
                                                                    "did you mean 'recipes'"]),
    ("params: {}\nrecipes: demo\n", "recipes", 2, ["list of recipe names"]),
    ("params: {}\nrecipes: [demo, 3]\n", "recipes", 2, ["list of recipe names"]),
    ("params:\n  bilateral_splitt: {sigma_c: 2}\n", "params.bilateral_splitt", 2,
     ["bilateral_splitt"]),
    ("params:\n  bilateral_split: 2\n", "params.bilateral_split", 2, ["must be a mapping"]),
    ("params:\n  bilateral_split:\n    sigma_cc: 2\n", "params.bilateral_split.sigma_cc", 3,
     ["has no param 'sigma_cc'", "did you mean 'sigma_c'"]),
    ("params:\n  bilateral_split:\n    sigma_s: 0.5\n    sigma_c: -1\n",
     "params.bilateral_split.sigma_c", 4, ["out of range"]),
    ("- params\n", None, 1, ["a preset is a mapping"]),
    ("params: [1]\n", None, 1, ["a preset is a mapping"]),
])
def test_malformed_presets_name_their_file_line_and_field(tmp_path, body, field, line, words):
    (tmp_path / "presets").mkdir()
    preset = tmp_path / "presets" / "bad.yaml"
    preset.write_text(body)
    path = _two_node_recipe(tmp_path, "[bad]")
    with pytest.raises(UserError) as err:
        resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    e = err.value
    assert (e.file, e.line, e.field) == (str(preset), line, field)
    assert all(w in e.message for w in words), e.message


def test_preset_keeps_its_description_and_recipes(tmp_path):
    from graph.params import load_preset

    (tmp_path / "p.yaml").write_text("description: soft look\nrecipes: [demo, relief]\n"
                                     "params:\n  bilateral_split: {sigma_c: 3}\n")
    pr = load_preset("p.yaml", [], tmp_path, default_registry())
    assert (pr.name, pr.description, pr.recipes) == ("p", "soft look", ["demo", "relief"])
    assert pr.params == {"bilateral_split": {"sigma_c": 3}}
    assert pr.lines == {("bilateral_split", "sigma_c"): 4}
    (tmp_path / "q.yaml").write_text("recipes: []\n")
    pr = load_preset("q.yaml", [], tmp_path, default_registry())
    assert (pr.description, pr.recipes, pr.params) == ("", [], {})


def test_set_names_a_node_and_a_param_that_exist(tmp_path):
    path = _two_node_recipe(tmp_path)
    recipe = load_recipe(path)
    with pytest.raises(OverrideError) as err:
        resolve(recipe, default_registry(), sets=["splt.sigma_c=2"], cwd=tmp_path)
    assert err.value.node == "splt" and "did you mean 'split'" in err.value.message
    with pytest.raises(OverrideError) as err:  # not ParamError: the mistake is on the command line
        resolve(recipe, default_registry(), sets=["split.sigma=2"], cwd=tmp_path)
    assert err.value.field == "--set split.sigma" and err.value.line is None
    with pytest.raises(ParamError) as err:
        resolve(recipe, default_registry(), sets=["split.sigma_c=-2"], cwd=tmp_path)
    assert err.value.field == "--set split.sigma_c" and err.value.node == "split"
    # several overrides of one node all apply, the last one of a param wins
    res = resolve(recipe, default_registry(), cwd=tmp_path,
                  sets=["split.sigma_c=2", "split.sigma_s=0.3", "split.sigma_c=2.5"])
    assert res.values["split"]["sigma_c"] == 2.5 and res.values["split"]["sigma_s"] == 0.3
    assert res.sources["split"]["sigma_s"] == "--set"


def test_recipe_param_mistakes_name_their_line(tmp_path):
    path = write_recipe(tmp_path, """
        version: 1
        nodes:
          src: {type: load_normals, params: {path: n.png}}
          split:
            type: bilateral_split
            in: {normals: src}
            params:
              sigma_c: 2
              sigma_cc: 3
        """)
    with pytest.raises(ParamError) as err:
        resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    e = err.value
    assert (e.node, e.field, e.line) == ("split", "params.sigma_cc", 9)


def test_required_param_missing(tmp_path):
    path = write_recipe(tmp_path, """
        version: 1
        nodes:
          src: {type: load_normals}
        """)
    with pytest.raises(ParamError) as err:
        resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    assert (err.value.node, err.value.field, err.value.line) == ("src", "params.path", 3)
    assert "required param 'path'" in err.value.message
    res = resolve(load_recipe(path), default_registry(), sets=["src.path=n.png"], cwd=tmp_path)
    assert res.values["src"]["path"] == str(tmp_path / "n.png")
    assert res.values["src"]["mask"] is None  # an optional path stays unset


def test_preset_path_params_resolve_against_the_preset(tmp_path):
    (tmp_path / "looks").mkdir()
    (tmp_path / "looks" / "p.yaml").write_text("params:\n  load_normals: {path: ~/n.png, "
                                               "mask: m.png}\n")
    path = _two_node_recipe(tmp_path, "[looks/p.yaml]")
    res = resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    assert res.values["src"]["path"] == str(tmp_path / "n.png")  # the recipe's own wins
    assert res.values["src"]["mask"] == str(tmp_path / "looks" / "m.png")
    assert res.sources["src"] == {"path": "recipe", "mask": "preset p",
                                  "convention": "default"} | {
        k: "default" for k in res.sources["src"] if k not in ("path", "mask", "convention")}


def test_preset_warning_says_how_much_applies(tmp_path):
    path = _two_node_recipe(tmp_path, "[none, part]")
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "none.yaml").write_text("params:\n  solve: {lambda: 1.0}\n"
                                                    "  compose: {}\n")
    (tmp_path / "presets" / "part.yaml").write_text("params:\n  solve: {lambda: 1.0}\n"
                                                    "  load_normals: {}\n")
    res = resolve(load_recipe(path), default_registry(), cwd=tmp_path)
    assert res.warnings == [
        "preset 'none' sets compose, solve, which this recipe does not use (nothing here "
        "applies)",
        "preset 'part' sets solve, which this recipe does not use (only part of it applies)"]


def test_a_long_unknown_node_in_a_set_is_quoted_in_part(tmp_path):
    from graph.errors import quote

    recipe = load_recipe(_setup(tmp_path, True))
    text = "n" * 60 + ".sigma_c=1"
    with pytest.raises(OverrideError) as e:
        resolve(recipe, default_registry(), sets=[text])
    assert e.value.message == f"no node '{'n' * 40}' in the recipe"
    assert e.value.node == "n" * 40 and e.value.field == f"--set {quote(text)}"
    with pytest.raises(OverrideError) as e:
        resolve(recipe, default_registry(), sets=["splitt.sigma_c=1"])
    assert e.value.message == "no node 'splitt' in the recipe (did you mean 'split'?)"


def test_parse_set_reads_the_value_as_yaml_or_none(tmp_path):
    ov = parse_set(" split.sigma_c = [1, 2]")
    assert (ov.node, ov.param, ov.value, ov.text) == ("split", "sigma_c", [1, 2],
                                                      " split.sigma_c = [1, 2]")
    assert parse_set("split.sigma_c=").value is None
    assert parse_set("split.sigma_c=  ").value is None
    with pytest.raises(OverrideError) as e:
        parse_set("split.sigma_c=[1")
    assert e.value.message.startswith("the value is not valid YAML (")
    assert e.value.field == "--set 'split.sigma_c=[1'"
    for bad in ("split", "split.a.b=1", "Split.a=1", "split.=1"):
        with pytest.raises(OverrideError) as e:
            parse_set(bad)
        assert e.value.message == "expected ID.PARAM=VALUE"


def test_nesting_counts_levels_of_lists_and_mappings():
    from graph.params import nesting

    assert nesting(1) == 0 and nesting("abc") == 0 and nesting([]) == 1
    assert nesting([1, [2, (3,)]]) == 3 and nesting({"a": {"b": [1]}}) == 3
    shared = [1]
    assert nesting([shared, [shared]]) == 3  # reached deeper the second time: counted so
    assert nesting([[[[1]]]], limit=2) == 3  # stops past the limit
