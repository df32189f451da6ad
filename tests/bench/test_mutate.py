"""Which tests judge a module's mutants (bench/mutate.py), on a small tree of its own."""

from __future__ import annotations

import bench.mutate as mutate


def _tree(root, files):
    for f, text in files.items():
        p = root / f
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_modules_are_found_in_the_tree_and_picked_by_pattern(tmp_path):
    _tree(tmp_path, {"graph/a.py": "", "graph/cache/b.py": "", "nodes/c.py": "",
                     "nodes/solve/d.py": "", "nodes/__pycache__/e.py": "", "other/f.py": "",
                     "studio/g.py": ""})
    found = mutate.discover(tmp_path)
    assert found == ["graph/a.py", "graph/cache/b.py", "nodes/c.py", "nodes/solve/d.py",
                     "studio/g.py"]
    assert mutate.pick(found, ["nodes/*.py"]) == ["nodes/c.py", "nodes/solve/d.py"]
    assert mutate.pick(found, ["graph/cache/*", "nodes/c.py"]) == ["graph/cache/b.py",
                                                                   "nodes/c.py"]


def test_tests_for_a_module(tmp_path):
    _tree(tmp_path, {
        "tests/graph/test_run.py": "", "tests/graph/cache/test_store.py": "",
        "tests/nodes/test_mesh_io.py": "", "tests/nodes/test_mesh_io_more.py": "",
        "tests/nodes/test_solve.py": "", "tests/nodes/solve/test_cg.py": "",
        "tests/nodes/test_other.py": "from nodes.mesh_io import mesh_bytes\n",
        "tests/nodes/test_third.py": "from nodes import gradient, mesh_io\n",
        "tests/nodes/test_not.py": "from nodes.mesh_iox import y\n# nodes.mesh_io\n",
        "tests/graphs/test_recipes.py": "import graph.params\n",
    })
    # an engine module: all of tests/graph, plus the files importing it
    assert mutate.tests_for("graph/params.py", tmp_path) == [
        "tests/graph/cache/test_store.py", "tests/graph/test_run.py",
        "tests/graphs/test_recipes.py"]
    # a node module: its mirrored file(s) and its importers, not the rest of tests/nodes
    assert mutate.tests_for("nodes/mesh_io.py", tmp_path) == [
        "tests/nodes/test_mesh_io.py", "tests/nodes/test_mesh_io_more.py",
        "tests/nodes/test_other.py", "tests/nodes/test_third.py"]
    # a module of a package: its own mirrored file, else the package's
    assert mutate.tests_for("nodes/solve/cg.py", tmp_path) == ["tests/nodes/solve/test_cg.py"]
    assert mutate.tests_for("nodes/solve/poisson.py", tmp_path) == [
        "tests/nodes/test_solve.py", "tests/nodes/solve/test_cg.py"]
    # nothing mirrored: every test of nodes/
    assert len(mutate.tests_for("nodes/lonely.py", tmp_path)) == 7


def test_studio_modules_are_judged_by_their_mirrored_tests(tmp_path):
    _tree(tmp_path, {"tests/studio/test_server.py": "", "tests/studio/test_cli.py": "",
                     "tests/graph/test_live.py": "from studio.previews import x\n"})
    assert mutate.tests_for("studio/server.py", tmp_path) == ["tests/studio/test_server.py"]
    assert mutate.tests_for("studio/previews.py", tmp_path) == [
        "tests/studio/test_cli.py", "tests/studio/test_server.py", "tests/graph/test_live.py"]


def test_the_default_seed_is_the_date():
    import datetime

    assert mutate.date_seed(datetime.date(2026, 12, 25)) == 20261225
    assert mutate.date_seed() >= 20261225


def test_the_summary_names_the_weakest_modules():
    import argparse

    rows = [("m/a.py", 10, 4, 4, 0, 0, 0, 1.0), ("m/b.py", 10, 4, 2, 2, 0, 0, 0.5),
            ("m/c.py", 10, 4, 3, 1, 0, 0, 0.75), ("m/d.py", 10, 0, 0, 0, 0, 0, float("nan"))]
    args = argparse.Namespace(seed=7, per_module=4, jobs=1)
    text = mutate.render(rows, [], args, 60.0, {m[0]: [0] * 10 for m in rows},
                         [m[0] for m in rows])
    assert "Weakest 3 modules: `m/b.py` 50%, `m/c.py` 75%, `m/a.py` 100%." in text
    assert "Seed 7" in text
