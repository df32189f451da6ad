"""Every shipped recipe validates and runs on embedded data alone; every preset applies to
every recipe it names and gives the look its name says."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from scipy import ndimage

from graph.cache import DiskStore
from graph.context import Context
from graph.execute import execute
from graph.params import PRESET_DIR, available_presets, load_preset
from graph.plan import prepare
from graph.registry import default_registry
from graph.runner import run_plan

ROOT = pathlib.Path(__file__).resolve().parents[2]
RECIPES = sorted((ROOT / "graphs").glob("*.yaml"))
PRESETS = available_presets([PRESET_DIR])


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return DiskStore(tmp_path_factory.mktemp("recipe-cache"))


def _plan(recipe, presets=(), sets=()):
    return prepare(recipe, default_registry(), presets=list(presets), sets=list(sets),
                   preset_search=[PRESET_DIR])


def test_there_are_recipes_and_presets():
    names = {p.stem for p in RECIPES}
    assert {"demo", "hybrid", "transfer", "band_mixing", "detail_tuning", "from_image",
            "lambda_sweep", "layered", "smooth_h", "standard", "from_model", "compare"} <= names
    assert {"round", "flattened", "hybrid", "layered", "boost-details",
            "soften-details", "cignoni", "weyrich", "kerber", "sun", "ji2014"} <= set(PRESETS)


@pytest.mark.parametrize("recipe", RECIPES, ids=lambda p: p.stem)
def test_recipe_runs_on_embedded_data(recipe, store, tmp_path):
    text = recipe.read_text()
    assert text.lstrip().startswith("#"), "a recipe starts with a comment naming its figure"
    assert "../shared" not in text
    plan = _plan(recipe)
    for step in plan.steps:  # every input file is inside the repository
        for decl in step.spec.params:
            if decl.kind == "path" and step.params[decl.name]:
                path = pathlib.Path(step.params[decl.name]).resolve()
                assert ROOT in path.parents, path
    outcome = run_plan(plan, store, Context(quiet=True), tmp_path / "out")
    assert outcome.error is None, outcome.error
    assert outcome.report["ok"] and outcome.report["outputs"]
    assert not outcome.warnings, outcome.warnings
    for o in outcome.report["outputs"].values():
        assert pathlib.Path(o["path"]).stat().st_size > 0


def _values(recipe, store, presets=(), sets=()):
    """Every value of a run, by (node, port)."""
    plan = _plan(recipe, presets, sets)
    got = {}
    execute(plan, store, Context(quiet=True),
            on_done=lambda step, result, values: got.update(
                {(step.id, p): np.asarray(v) for p, v in values.items()
                 if isinstance(v, np.ndarray)}))
    return plan, got


def _relief(plan, values, through=None):
    """The height that the recipe's first mesh (else first shade) turns into its result;
    with ``through``, the first one downstream of a node of that type."""
    import networkx as nx

    for want in ("mesh", "shade"):
        for step in plan.steps:
            if step.spec.type != want:
                continue
            ups = {plan.recipe.nodes[n].type for n in nx.ancestors(plan.graph, step.id)}
            if through is None or through in ups:
                src = step.inputs["height"]
                return values[(src.node, src.port)]
    raise AssertionError(f"no mesh or shade (after {through}) in the recipe")


def _detail_energy(z):
    return float(np.std(z - ndimage.gaussian_filter(z, 3.0)))


PAIRS = [(name, recipe) for name, path in PRESETS.items()
         for recipe in load_preset(str(path), [], PRESET_DIR, default_registry()).recipes]


def test_presets_name_recipes_that_exist():
    names = {p.stem for p in RECIPES}
    for name, path in PRESETS.items():
        pr = load_preset(str(path), [], PRESET_DIR, default_registry())
        assert pr.description and pr.recipes, name
        assert set(pr.recipes) <= names, (name, pr.recipes)


@pytest.mark.parametrize("preset,recipe", PAIRS, ids=[f"{p}-{r}" for p, r in PAIRS])
def test_preset_gives_its_look(preset, recipe, store):
    path = ROOT / "graphs" / f"{recipe}.yaml"
    plan0, v0 = _values(path, store)
    plan1, v1 = _values(path, store, [preset])
    pr = load_preset(preset, [PRESET_DIR], PRESET_DIR, default_registry())
    for step in plan1.steps:  # the preset's params reach every node of its types
        for name, value in pr.params.get(step.spec.type, {}).items():
            assert step.params[name] == value, (step.id, name)
    through = {"boost-details": "tune_detail", "soften-details": "tune_detail",
               "hybrid": "edit_region", "cignoni": "compress_depth",
               "weyrich": "attenuate_gradient", "kerber": "unsharp_gradient",
               "sun": "equalize_height", "ji2014": "depth_normal_relief"}.get(preset)
    z0, z1 = _relief(plan0, v0, through), _relief(plan1, v1, through)
    assert np.isfinite(z1).all()
    range0, range1 = float(np.ptp(z0)), float(np.ptp(z1))
    if preset == "round":
        assert range1 > range0
    elif preset == "flattened":
        assert range1 < range0
    elif preset in ("boost-details", "soften-details"):
        # against the recipe with its detail untouched (every tune_detail at beta 1, gamma 1)
        plain = [f"{s.id}.{p}=1.0" for s in plan0.steps if s.spec.type == "tune_detail"
                 for p in ("beta", "gamma")]
        plan_i, vi = _values(path, store, sets=plain)
        zi = _relief(plan_i, vi, through)
        if preset == "boost-details":
            assert _detail_energy(z1) > _detail_energy(zi)
        else:
            assert _detail_energy(z1) < _detail_energy(zi)
    elif preset == "hybrid":  # flatter bodies, details prominent: more detail per depth
        assert _detail_energy(z1) / range1 > _detail_energy(z0) / range0
    elif preset == "layered":  # closer to the steps of h
        step = next(s for s in plan1.steps if s.spec.type == "solve" and "h" in s.inputs)
        h = v1[(step.inputs["h"].node, step.inputs["h"].port)]
        z0l, z1l = v0[(step.id, "height")], v1[(step.id, "height")]
        assert np.abs(z1l - h).mean() < np.abs(z0l - h).mean()
    elif preset in ("weyrich", "kerber"):  # the fine bands / fine part emphasised
        assert _detail_energy(z1) / range1 > 1.05 * _detail_energy(z0) / range0
    elif preset in ("cignoni", "sun", "ji2014"):
        src = next(s for s in plan1.steps if s.spec.type in ("sample", "render_mesh"))
        fg, zin = v1[(src.id, "mask")], v1[(src.id, "height")]
        unit = (zin - zin[fg].min()) / np.ptp(zin[fg])
        if preset == "cignoni":  # perspective: the nearest fifth of the depth takes most of it
            band = fg & (np.abs(unit - 0.8) < 0.02)
            assert (z1[band] / range1).mean() < 0.5 < (z0[band] / range0).mean()
        elif preset == "sun":  # the equalised heights spread more evenly than the input's

            def unevenness(v):
                h, _ = np.histogram((v[fg] - v[fg].min()) / np.ptp(v[fg]), bins=20,
                                    range=(0, 1))
                return np.abs(h / h.sum() - 1 / 20).sum()

            assert unevenness(z1) < unevenness(zin)
        else:  # lambda 1 ties the relief closer to its compressed depth base
            base = ndimage.gaussian_filter(np.where(fg, zin, 0.0), 4.0)
            assert (np.corrcoef(z1[fg], base[fg])[0, 1] > np.corrcoef(z0[fg], base[fg])[0, 1]
                    + 0.02)
    else:
        raise AssertionError(f"no look defined for preset {preset}")


PHOTOS = ["astronaut.png", "coffee.png", "coins.png", "horse.png"]


@pytest.mark.parametrize("photo", PHOTOS)
def test_from_image_on_real_photographs(photo, shared_data, store, tmp_path):
    """The shipped photograph recipe, pointed at real photographs with --set."""
    plan = prepare(ROOT / "graphs" / "from_image.yaml", default_registry(),
                   sets=[f"src.path={shared_data / 'images' / photo}"],
                   preset_search=[PRESET_DIR])
    got = {}

    def keep(step, result, values):
        if step.spec.type == "solve":
            got["z"] = np.asarray(values["height"])

    outcome = run_plan(plan, store, Context(quiet=True), tmp_path / "out", on_done=keep)
    assert outcome.error is None, outcome.error
    z = got["z"]
    assert np.isfinite(z).all()
    assert np.ptp(z) > 1.0 and _detail_energy(z) > 0.01  # a relief, with detail, not flat
