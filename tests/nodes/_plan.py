"""Plan a small recipe (without computing or reading files) for the plan-time checks."""

from __future__ import annotations

import pytest

from graph.errors import UserError
from graph.registry import default_registry
from graph.plan import prepare


def plan_error(tmp_path, nodes: str) -> str | None:
    """The one-line error planning ``nodes`` (the YAML body of the recipe's nodes: section,
    indented by two spaces) raises, or None when it plans."""
    recipe = tmp_path / "r.yaml"
    recipe.write_text("version: 1\nnodes:\n" + nodes)
    try:
        prepare(recipe, default_registry(), check_files=False)
    except UserError as exc:
        return str(exc)
    return None


def assert_refused(tmp_path, nodes: str, *fragments: str):
    err = plan_error(tmp_path, nodes)
    if err is None:
        pytest.fail("the recipe planned, expected a refusal")
    for f in fragments:
        assert f in err, err
