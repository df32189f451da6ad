"""The install step's warm-up runs every shipped recipe and its own at a small size: all of
them must stay valid, or their kernels would be compiled at a user's first run instead."""

from __future__ import annotations

from graph.registry import default_registry
from graph.plan import prepare
from nodes import warm


def test_every_warm_up_recipe_is_valid_and_small(tmp_path):
    registry = default_registry()
    recipes = list(warm._recipes(tmp_path))
    assert len(recipes) >= 2 and recipes[-1].name == "warm.yaml"
    for path in recipes:
        sets = warm._small(path, registry)
        plan = prepare(path, registry, sets=sets, preset_search=[warm.ROOT / "graphs" / "presets"])
        for step in plan.steps:
            if step.spec.param("size"):
                assert step.params["size"] == warm.SIZE, (path.name, step.id)


def test_the_extra_recipe_takes_the_paths_the_shipped_ones_may_not(tmp_path):
    registry = default_registry()
    path = list(warm._recipes(tmp_path))[-1]
    plan = prepare(path, registry, sets=warm._small(path, registry))
    steps = {(s.spec.type, s.id): (s.params, set(s.inputs)) for s in plan.steps}
    solves = [v for (t, _), v in steps.items() if t == "solve"]
    kinds = {(p["boundary"], p["lambda"] > 0, "mask" in inputs) for p, inputs in solves}
    assert {("free", False, True), ("free", True, True), ("zero", True, True),
            ("zero", False, False), ("free", True, False)} <= kinds
    assert any(t == "bilateral_split" and v[0]["method"] == "direct" for (t, _), v in steps.items())
    assert any(t == "mesh" and v[0]["crop"] == "mask" and v[0]["simplify_mm"] > 0
               for (t, _), v in steps.items())
    assert any(t == "sketch_to_base" for t, _ in steps)


def test_the_exact_sums_are_warmed_in_their_compiled_form(monkeypatch):
    """No 48 px recipe needs more than FEW_TERMS exact terms, so the warm-up calls the filter
    on a whole picture of foreground: the compiled kernel (not the numpy path) must run."""
    from nodes.bilateral import exact

    real, calls = exact.exact_kernel, []

    def spy(*args):
        calls.append(args[5].size)
        return real(*args)

    monkeypatch.setattr(exact, "exact_kernel", spy)
    warm._exact_sums()
    assert calls and calls[0] == warm.SIZE * warm.SIZE


def test_the_solve_s_row_bands_are_warmed(monkeypatch):
    """No 48 px recipe has a grid large enough for row bands, so the warm-up solves a larger
    disc: every banded kernel must run, with separators, on level 0 and a coarser level (else
    a user's first 1024 px solve compiled them, about 10 s)."""
    from nodes.solve import multigrid

    calls = {}
    for name in ("_gs0_forward", "_gs0_backward", "_gs9_bands", "_residual9_bands",
                 "_restrict_bands", "_prolong_bands"):
        real = getattr(multigrid, name)

        def spy(*args, _real=real, _name=name):
            calls.setdefault(_name, []).append(args)
            return _real(*args)

        monkeypatch.setattr(multigrid, name, spy)
    warm._banded_solve()
    assert set(calls) == {"_gs0_forward", "_gs0_backward", "_gs9_bands", "_residual9_bands",
                          "_restrict_bands", "_prolong_bands"}
    assert all(args[2].shape[0] > 0 for args in calls["_gs0_forward"])  # its separators
    assert any(len(args[8]) > 0 for args in calls["_gs9_bands"])  # a level in bands, with
    # separators (the one-band levels run in the same kernel, without a parallel launch)
