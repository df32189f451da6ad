"""`relief sweep` and `relief batch`: grids, batches, the index, shared upstream work, errors,
and the local pool and Dask LocalCluster giving the bytes of sequential `relief run` runs."""

from __future__ import annotations

import json
import pathlib
import types

import pytest

import graph.sweep as sweep
from graph.errors import OverrideError
from graph.sweep import expand, parse_grid, parse_over, split_top
from tests.helpers import digests, files_in, run_cli, write_recipe

RECIPE = """
version: 1
name: tiny
nodes:
  src: {type: sample, params: {name: golf, size: 64}}
  split: {type: bilateral_split, in: {normals: src.normals}}
  boost: {type: tune_detail, in: {detail: split.detail}}
  merged: {type: compose, in: {detail: boost, base: split.base}}
  grad: {type: gradient, in: {normals: merged}}
  relief: {type: solve, in: {gradient: grad, mask: src.mask}}
  look: {type: shade, in: {height: relief}}
outputs:
  height.npy: relief
  preview.png: look
"""


def _index(out):
    return json.loads((out / "index.json").read_text())


# -- parsing and naming ----------------------------------------------------------------------

def test_grid_values_split_on_top_level_commas_only():
    axis = parse_grid("patch.source=[0,0,64,64],[10,10,64,64]")
    assert axis.values == [[0, 0, 64, 64], [10, 10, 64, 64]]
    assert split_top("{a: 1, b: [2,3]},'x,y',4") == ["{a: 1, b: [2,3]}", "'x,y'", "4"]
    assert parse_grid("relief.lambda=0, 0.1 ,1e-3").values == [0, 0.1, 0.001]
    for bad in ("relief.lambda=", "relief.lambda=1,,2", "lambda=1", "relief.lambda=[1,"):
        with pytest.raises(OverrideError):
            parse_grid(bad)


def test_case_folders_name_their_params_and_files(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for p in ("a/x.obj", "b/x.obj", "a/y.obj"):
        (tmp_path / p).write_text("")
    over = parse_over("src.path=*/*.obj", cwd=tmp_path)
    grid = parse_grid("relief.lambda=0,0.5")
    cases = expand([over, grid])
    assert [c.folder for c in cases] == ["a-x_lambda=0", "a-x_lambda=0.5", "y_lambda=0",
                                         "y_lambda=0.5", "b-x_lambda=0", "b-x_lambda=0.5"]
    assert cases[1].params == {"src.path": str(tmp_path / "a" / "x.obj"), "relief.lambda": 0.5}
    same = expand([parse_grid("a.sigma=1,2"), parse_grid("b.sigma=3")])
    assert [c.folder for c in same] == ["a.sigma=1_b.sigma=3", "a.sigma=2_b.sigma=3"]
    rect = expand([parse_grid("patch.source=[0,0,64,64],[10,10,64,64]")])
    assert [c.folder for c in rect] == ["source=0,0,64,64", "source=10,10,64,64"]
    with pytest.raises(OverrideError):
        parse_over("src.path=nothing/*.obj", cwd=tmp_path)


# -- running ---------------------------------------------------------------------------------

CASES = {"lambda=0_alpha=0": ["relief.lambda=0", "grad.alpha=0"],
         "lambda=0_alpha=1": ["relief.lambda=0", "grad.alpha=1"],
         "lambda=0.5_alpha=0": ["relief.lambda=0.5", "grad.alpha=0"],
         "lambda=0.5_alpha=1": ["relief.lambda=0.5", "grad.alpha=1"]}
GRID = ["--grid", "relief.lambda=0,0.5", "--grid", "grad.alpha=0,1"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The recipe, and the digests of sequential `relief run --set` runs, one per case."""
    import cli

    folder = tmp_path_factory.mktemp("seq")
    recipe = write_recipe(folder, RECIPE)
    ref = {}
    for name, sets in CASES.items():
        argv = ["run", recipe, "--out", folder / name, "--cache-dir", folder / "cache", "-q"]
        for s in sets:
            argv += ["--set", s]
        assert cli.main([str(a) for a in argv]) == 0
        ref[name] = digests(folder / name)
    return recipe, ref


def _check_like_reference(out, ref):
    idx = _index(out)
    assert [e["folder"] for e in idx["cases"]] == list(ref)
    for e in idx["cases"]:
        assert e["status"] == "ok" and e["error"] is None, e
        got = digests(out / e["folder"])
        assert got == ref[e["folder"]], e["folder"]
        assert sorted(e["outputs"]) == ["height.npy", "preview.png"]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_local_pool_gives_the_bytes_of_sequential_runs(tmp_path, capsys, jobs, reference):
    recipe, ref = reference
    out = tmp_path / "out"
    code, _, err = run_cli(["sweep", recipe, *GRID, "--out", out, "--cache-dir", tmp_path / "c",
                            "--jobs", jobs, "--sheet", tmp_path / "sheet.png", "--show",
                            "look", "-q"], capsys)
    assert code == 0, err
    _check_like_reference(out, ref)
    idx = _index(out)
    assert idx["complete"] is True
    # the shared upstream (src, split, boost, merged) is computed once in all: every node's
    # distinct result is computed exactly once across the cases
    assert sum(e["computed"] for e in idx["cases"]) == 4 + 2 + 4 + 4
    assert all(e["computed"] + e["cached"] == 7 for e in idx["cases"])
    csv_lines = (out / "index.csv").read_text().splitlines()
    assert csv_lines[0] == "case,folder,params,status,seconds,outputs,error,computed"
    assert len(csv_lines) == 5 and csv_lines[1].startswith("1,lambda=0_alpha=0,")
    from PIL import Image

    with Image.open(tmp_path / "sheet.png") as im:  # a 2 x 2 table with labels around it
        assert im.width > 2 * 256 and im.height > 2 * 256


def test_bad_grid_value_is_one_error_line_before_any_work(tmp_path, capsys):
    recipe = write_recipe(tmp_path, RECIPE)
    out = tmp_path / "out"
    code, _, err = run_cli(["sweep", recipe, "--grid", "relief.lambda=0,-1", "--out", out,
                            "--cache-dir", tmp_path / "c"], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert "node 'relief'" in lines[0] and "--grid relief.lambda" in lines[0]
    assert "case 2" in lines[0]
    assert not out.exists() and not (tmp_path / "c").exists()
    code, _, err = run_cli(["sweep", recipe, "--grid", "relief.lamda=0,1", "--out", out], capsys)
    assert code == 2 and "did you mean 'lambda'" in err and not out.exists()
    code, _, err = run_cli(["sweep", recipe, "--out", out], capsys)
    assert code == 2 and err.startswith("error: ")


MESH_RECIPE = """
version: 1
name: meshes
nodes:
  src: {type: render_mesh, params: {path: placeholder.obj, size: 64}}
  grad: {type: gradient, in: {normals: src.normals}}
  relief: {type: solve, in: {gradient: grad, mask: src.mask}}
  look: {type: shade, in: {height: relief}}
outputs:
  height.npy: relief
  preview.png: look
"""


def test_batch_one_bad_file_among_good_ones(tmp_path, capsys, shared_data):
    recipe = write_recipe(tmp_path, MESH_RECIPE)
    (tmp_path / "placeholder.obj").write_text("")
    models = tmp_path / "models"
    models.mkdir()
    for name in ("spot.obj", "teapot.obj"):
        (models / name).symlink_to(shared_data / "meshes" / name)
    (models / "broken.obj").write_text("v 0 0 0\nthis is not an OBJ file\n")
    out = tmp_path / "out"
    code, _, err = run_cli(["batch", recipe, "--over", f"src.path={models}/*.obj", "--grid",
                            "relief.lambda=0,0.5", "--out", out, "--cache-dir", tmp_path / "c",
                            "--jobs", "2", "--sheet", tmp_path / "s.png", "--show",
                            "preview.png", "-q"], capsys)
    assert code == 2, err
    idx = _index(out)
    status = {e["folder"]: e["status"] for e in idx["cases"]}
    assert status == {"broken_lambda=0": "failed", "broken_lambda=0.5": "failed",
                      "spot_lambda=0": "ok", "spot_lambda=0.5": "ok",
                      "teapot_lambda=0": "ok", "teapot_lambda=0.5": "ok"}
    bad = [e for e in idx["cases"] if e["status"] == "failed"]
    assert all("broken.obj" in e["error"] and "\n" not in e["error"] for e in bad)
    assert all(e["error_kind"] == "user" for e in bad)
    assert not (out / "broken_lambda=0").exists() or not files_in(out / "broken_lambda=0")
    assert err.count("failed: case") == 2
    for e in idx["cases"]:
        if e["status"] == "ok":
            assert (out / e["folder"] / "height.npy").is_file()
    # the render is shared by the two lambdas of a file
    spot = {e["folder"]: e for e in idx["cases"]}
    assert spot["spot_lambda=0"]["computed"] + spot["spot_lambda=0.5"]["computed"] == 1 + 1 + 2 * 2
    assert (tmp_path / "s.png").is_file()


def test_a_2_worker_local_cluster_gives_the_bytes_of_sequential_runs(tmp_path, capsys,
                                                                     reference):
    """A LocalCluster on loopback, reached as an existing cluster by its address (the
    `--scheduler dask` path that makes one is run by the worker-killing test)."""
    pytest.importorskip("distributed")
    from graph.sweep import dask_cluster

    recipe, ref = reference
    out = tmp_path / "out"
    with dask_cluster(2) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")  # loopback only
        assert len(cluster.workers) == 2
        assert all(w.address.startswith("tcp://127.0.0.1:") for w in cluster.workers.values())
        code, _, err = run_cli(["sweep", recipe, *GRID, "--out", out, "--cache-dir",
                                tmp_path / "c", "--scheduler", addr, "-q"], capsys)
    assert code == 0, err
    _check_like_reference(out, ref)
    idx = _index(out)
    assert idx["scheduler"] == addr
    assert sum(e["computed"] for e in idx["cases"]) == 14


def test_workers_of_a_cluster_the_sweep_makes_take_the_memory_settings():
    """What `relief sweep --scheduler dask` does to the LocalCluster it makes: every worker
    process ends up with glibc's settings of graph/runtime.py (as the pool's workers)."""
    pytest.importorskip("distributed")
    from distributed import Client

    from graph import runtime
    from graph.sweep import dask_cluster, keep_memory_on_workers

    def applied():
        return runtime._applied

    expected = runtime.keep_freed_memory()  # what this platform allows (and RELIEF_KEEP_MEMORY)
    with dask_cluster(2) as cluster, Client(cluster) as client:
        assert set(client.run(applied).values()) == {None}  # nothing set before
        got = keep_memory_on_workers(client)
        assert len(got) == 2 and set(got.values()) == {expected}
        assert set(client.run(applied).values()) == {expected}


def test_no_cache_keeps_nothing_but_cases_still_share_work(tmp_path, capsys, monkeypatch,
                                                           reference):
    recipe, ref = reference
    monkeypatch.setenv("RELIEF_CACHE_DIR", str(tmp_path / "user-cache"))
    out = tmp_path / "out"
    code, _, err = run_cli(["sweep", recipe, *GRID, "--out", out, "--no-cache", "--jobs", "1",
                            "-q"], capsys)
    assert code == 0, err
    _check_like_reference(out, ref)
    assert sum(e["computed"] for e in _index(out)["cases"]) == 14  # shared, as with a cache
    assert sorted(p.name for p in out.iterdir()) == sorted(list(ref) + ["index.csv",
                                                                       "index.json"])
    assert not (tmp_path / "user-cache").exists()


def test_an_over_pattern_past_its_bounds_is_one_line(tmp_path, capsys, monkeypatch):
    import graph.files

    models = tmp_path / "m"
    models.mkdir()
    for i in range(5):
        (models / f"p{i}.obj").write_text("v 0 0 0\n")
    (models / "loop").symlink_to(models)  # a ** never enters it
    monkeypatch.setattr(graph.files, "GLOB_MATCHES", 4)
    with pytest.raises(OverrideError, match="more than 4 files") as info:
        parse_over(f"src.path={models}/**/*.obj")
    assert "src.path" in str(info.value) and "narrower" in str(info.value)


# -- what a sweep writes, checked before any work ----------------------------------------------

TINY = """
version: 1
name: tiny
nodes:
  src: {type: sample, params: {name: golf, size: 24}}
  look: {type: shade, in: {height: src.height}}
outputs:
  preview.png: look
"""


def _refused(code, err, *words):
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("index", ["index.json", "index.csv"])
def test_an_index_that_is_the_recipe_or_a_preset_is_refused(tmp_path, capsys, index):
    out = tmp_path / "d"
    out.mkdir()
    recipe = write_recipe(out, TINY, name=index)
    before = recipe.read_bytes()
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.azimuth=0,90", "--out", out],
                           capsys)
    _refused(code, err, "input")
    assert recipe.read_bytes() == before and sorted(p.name for p in out.iterdir()) == [index]
    recipe2 = write_recipe(tmp_path, TINY)
    preset = out / index
    preset.write_text("description: x\nparams: {shade: {elevation: 30}}\n")
    before = preset.read_bytes()
    code, _, err = run_cli(["sweep", recipe2, "--grid", "look.azimuth=0,90", "--out", out,
                            "--preset", preset], capsys)
    _refused(code, err, "input")
    assert preset.read_bytes() == before


@pytest.mark.parametrize("sheet", ["index.json", "index.csv", "azimuth=0/preview.png",
                                   "azimuth=0"])
def test_a_sheet_at_the_index_a_case_output_or_a_case_folder_is_refused(tmp_path, capsys,
                                                                        sheet):
    recipe = write_recipe(tmp_path, TINY)
    out = tmp_path / "o"
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.azimuth=0,90", "--out", out,
                            "--sheet", out / sheet], capsys)
    _refused(code, err, "--sheet")
    assert not out.exists() or files_in(out) == []


def test_a_run_report_at_the_output_folders_index_is_refused(tmp_path, capsys):
    recipe = write_recipe(tmp_path, TINY)
    out = tmp_path / "o"
    code, _, err = run_cli(["run", recipe, "--out", out, "--report",
                            out / ".relief-outputs.json"], capsys)
    _refused(code, err, "--report", "index")


def test_a_second_sweep_over_other_axes_into_one_folder_is_refused(tmp_path, capsys):
    recipe = write_recipe(tmp_path, TINY)
    out = tmp_path / "o"
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.azimuth=0,90", "--out", out, "-q"],
                           capsys)
    assert code == 0, err
    before = (out / "index.json").read_bytes()
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.elevation=10,20", "--out", out],
                           capsys)
    _refused(code, err, "another sweep", "look.azimuth")
    assert (out / "index.json").read_bytes() == before
    # the same sweep again is a rerun into its own folder
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.azimuth=0,90", "--out", out, "-q"],
                           capsys)
    assert code == 0, err


# -- workers and schedulers ------------------------------------------------------------------

def test_worker_count_is_capped_by_cases_memory_and_a_ceiling(monkeypatch):
    import graph.sweep as sweep
    from graph.errors import SettingError

    said = []
    monkeypatch.setattr(sweep, "available_memory", lambda: 64 << 30)
    assert sweep.worker_count(1000, 2, warn=said.append) == 2 and "2 cases" in said[-1]
    assert sweep.worker_count(1000, 5000, warn=said.append) == sweep.MAX_WORKERS
    monkeypatch.setattr(sweep, "available_memory", lambda: 3 * sweep.WORKER_BYTES + 1)
    assert sweep.worker_count(1000, 5000, warn=said.append) == 3 and "memory" in said[-1]
    monkeypatch.setattr(sweep, "available_memory", lambda: 1)
    assert sweep.worker_count(8, 50, warn=said.append) == 1
    assert sweep.worker_count(2, 3, warn=said.append) == 1
    assert sweep.worker_count(8, 50, warn=said.append, local=False) == 8  # another machine's
    said.clear()
    monkeypatch.setattr(sweep, "available_memory", lambda: None)
    assert sweep.worker_count(3, 10, warn=said.append) == 3 and said == []
    for bad in (0, -4):
        with pytest.raises(SettingError, match="at least 1"):
            sweep.worker_count(bad, 3)


@pytest.mark.parametrize("scheduler", ["local", "dask"])
def test_a_thousand_jobs_for_two_cases_start_two_workers(tmp_path, capsys, monkeypatch,
                                                          scheduler):
    import graph.sweep as sweep

    started = {}

    def fake_local(jobs, workers, on_result, on_retry=None):
        started["workers"] = workers
        sweep.run_inline(jobs, on_result)

    def fake_dask(jobs, on_result, *, address=None, workers=2, on_retry=None):
        started["workers"] = workers
        sweep.run_inline(jobs, on_result)

    monkeypatch.setattr(sweep, "run_local", fake_local)
    monkeypatch.setattr(sweep, "run_dask", fake_dask)
    recipe = write_recipe(tmp_path, TINY)
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.azimuth=0,90", "--out",
                            tmp_path / "o", "--jobs", "1000", "--scheduler", scheduler, "-q"],
                           capsys)
    assert code == 0, err
    assert started["workers"] == 2 and "--jobs 1000: 2 workers" in err


@pytest.mark.parametrize("text", ["tcp://[::zz]:abc", "tcp://host", "tcp://:8786",
                                  "tcp://h:99999", "udp://h:1", "tcp://h:1/x", "tcp://h:0",
                                  "tcp://u@h:1", "tcp://h:1#x"])
def test_a_malformed_scheduler_address_is_one_line(tmp_path, capsys, text):
    recipe = write_recipe(tmp_path, TINY)
    code, _, err = run_cli(["sweep", recipe, "--grid", "look.azimuth=0,90", "--out",
                            tmp_path / "o", "--scheduler", text], capsys)
    _refused(code, err, "--scheduler")
    assert not (tmp_path / "o").exists()


def test_scheduler_addresses_that_parse():
    from graph.sweep import parse_scheduler

    assert parse_scheduler(None) == "local"
    for ok in ("local", "dask", "tcp://127.0.0.1:8786", "tcp://[::1]:8786", "tcp://host:1"):
        assert parse_scheduler(ok) == ok


def test_expand_counts_the_product_of_the_axes_against_the_cap():
    from graph.sweep import MAX_CASES, expand, parse_grid

    ten = ",".join(str(i) for i in range(10))
    cases = expand([parse_grid(f"a.x={ten}"), parse_grid(f"b.y={ten}"), parse_grid("c.z=1,2")])
    assert len(cases) == 200  # 10 x 10 x 2, the first axis outermost
    axes = [parse_grid(f"{n}.p={ten}") for n in "abcd"]  # 10^4: the cap (docs/sweeps.md)
    assert len(expand(axes)) == MAX_CASES
    with pytest.raises(OverrideError) as e:
        expand(axes + [parse_grid("e.p=1,2")])
    assert e.value.field == "--grid" and "20000 cases is more than 10000" in str(e.value)


def test_the_same_param_on_two_axes_is_refused():
    from graph.sweep import expand, parse_grid

    with pytest.raises(OverrideError) as e:
        expand([parse_grid("relief.lambda=0,1"), parse_grid("boost.beta=1"),
                parse_grid("relief.lambda=2")])
    assert "relief.lambda is given twice" in str(e.value) and e.value.field == "--grid"
    with pytest.raises(OverrideError):
        expand([])


# -- in process: parsing, naming, counting, the index ------------------------------------------


@pytest.mark.parametrize("text, parts", [
    ("1,2,3", ["1", "2", "3"]),
    ("[[1,2],[3]],4", ["[[1,2],[3]]", "4"]),
    ("{a: [1,2]},{b: 3}", ["{a: [1,2]}", "{b: 3}"]),
    ("'a],b',c", ["'a],b'", "c"]),  # a bracket or a comma in quotes is text
    ('"x,[y",z', ['"x,[y"', "z"]),
    ("'it\"s',1", ["'it\"s'", "1"]),  # the other quote inside a quoted text
    ("", [""]), ("1,", ["1", ""]), (",", ["", ""]),
])
def test_split_top_splits_on_commas_outside_brackets_and_quotes_keeping_every_character(
        text, parts):
    assert sweep.split_top(text) == parts
    assert ",".join(parts) == text


@pytest.mark.parametrize("flag, parse", [("--grid", sweep.parse_grid),
                                         ("--over", sweep.parse_over)])
@pytest.mark.parametrize("text", ["relief.lambda", "lambda=1", "a.b.c=1", "Relief.x=1",
                                  "relief.=1", "1a.x=1", ".x=1"])
def test_a_malformed_left_side_names_the_flag_and_the_form(flag, parse, text):
    with pytest.raises(OverrideError) as e:
        parse(text)
    assert e.value.message == f"{flag} {text!r}: expected ID.PARAM=..."
    assert e.value.field == flag


def test_a_long_malformed_override_is_quoted_in_part():
    text = "x" * 200
    with pytest.raises(OverrideError) as e:
        sweep.parse_grid(text)
    assert e.value.message == f"--grid {text[:80]!r}: expected ID.PARAM=..."


def test_grid_values_are_yaml_labelled_by_their_text_around_a_spaced_name():
    axis = sweep.parse_grid(" relief.lambda = 0.5, true ,[1, 2], 'a,b', off")
    assert (axis.node, axis.param, axis.kind, axis.name) == ("relief", "lambda", "grid",
                                                             "relief.lambda")
    assert axis.values == [0.5, True, [1, 2], "a,b", False]
    assert axis.labels == ["0.5", "true", "[1, 2]", "'a,b'", "off"]


@pytest.mark.parametrize("text", ["a.b=", "a.b=  ", "a.b=1,,2", "a.b=1, ", "a.b=,1"])
def test_an_empty_grid_value_is_refused(text):
    with pytest.raises(OverrideError) as e:
        sweep.parse_grid(text)
    assert e.value.message == (f"--grid {text!r}: an empty value (values are separated by "
                               "commas outside brackets)")
    assert e.value.field == "--grid"


def test_a_grid_value_that_is_not_yaml_says_which():
    with pytest.raises(OverrideError) as e:
        sweep.parse_grid("a.b=1,[2")
    assert e.value.message.startswith("--grid a.b: value '[2' is not valid YAML (")
    assert e.value.field == "--grid"


def test_over_takes_files_sorted_as_absolute_paths_labelled_by_their_stems(tmp_path,
                                                                           monkeypatch):
    for name in ("b.png", "a.png", "c.txt"):
        (tmp_path / name).write_text("")
    axis = sweep.parse_over("src.path=*.png", cwd=tmp_path)
    assert (axis.node, axis.param, axis.kind) == ("src", "path", "over")
    assert axis.values == [str(tmp_path / "a.png"), str(tmp_path / "b.png")]
    assert axis.labels == ["a", "b"]
    assert sweep.parse_over(f"src.path= {tmp_path}/c.* ", cwd=pathlib.Path("/")).values == \
        [str(tmp_path / "c.txt")]  # an absolute pattern: cwd does not matter
    monkeypatch.chdir(tmp_path)
    assert sweep.parse_over("src.path=a.*").values == [str(tmp_path / "a.png")]
    monkeypatch.setenv("HOME", str(tmp_path))
    assert sweep.parse_over("src.path=~/b.png", cwd=pathlib.Path("/")).values == \
        [str(tmp_path / "b.png")]


def test_over_without_a_match_or_past_its_bounds_is_refused(tmp_path, monkeypatch):
    with pytest.raises(OverrideError) as e:
        sweep.parse_over("src.path=none/*.png", cwd=tmp_path)
    assert e.value.message == "--over src.path: no file matches 'none/*.png'"
    assert e.value.field == "--over"

    def too_large(pattern):
        raise sweep.GlobTooLarge("over 100 folders")

    monkeypatch.setattr(sweep, "bounded_glob", too_large)
    with pytest.raises(OverrideError) as e:
        sweep.parse_over("src.path=**/*.png", cwd=tmp_path)
    assert e.value.message == ("--over src.path: the pattern '**/*.png' is too large (over 100 "
                               "folders); name a smaller folder or a narrower pattern")
    assert e.value.field == "--over"


@pytest.mark.parametrize("text, clean", [
    ("lambda=0.5", "lambda=0.5"), ("source=[0, 0, 64, 64]", "source=0,0,64,64"),
    ("t={a: 'x y'}", "t=a-xy"), ("a/b\\c", "a-b-c"), ("a/-/b", "a-b"),
    ("-a-", "a"), ("..hidden", "hidden"), ("///", "x"), ("", "x"), ("x" * 100, "x" * 60),
    ("a+b,c=d_e", "a+b,c=d_e"), ("caf\u00e9", "caf"),
])
def test_a_folder_name_keeps_safe_characters_only(text, clean):
    assert sweep._clean(text) == clean


def test_case_folders_that_differ_only_in_case_or_are_an_index_file_are_numbered(tmp_path):
    for name in ("A.png", "a.txt", "index.json.png", "index.csv.obj"):
        (tmp_path / name).write_text("")
    cases = sweep.expand([sweep.parse_over("src.path=*", cwd=tmp_path)])
    assert [c.folder for c in cases] == ["A", "a-2", "index.csv-2", "index.json-2"]
    grid = sweep.expand([sweep.parse_grid("n.t=X,x,'x',X")])
    assert [c.folder for c in grid] == ["t=X", "t=x-2", "t=x-3", "t=X-4"]


def test_cases_number_from_one_with_their_coordinates_labels_and_params():
    cases = sweep.expand([sweep.parse_grid("a.x=1,2"), sweep.parse_grid("b.y=u,v,w")])
    assert [c.index for c in cases] == [1, 2, 3, 4, 5, 6]
    assert [c.coords for c in cases] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    assert cases[4].labels == ("2", "v") and cases[4].params == {"a.x": 2, "b.y": "v"}
    assert cases[4].folder == "x=2_y=v"


def test_a_job_describes_its_case_with_plain_absolute_values(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    case = sweep.Case(3, "x=1", {"n.x": 1}, (0,), ("1",))
    job = sweep.job_for(case, recipe="r.yaml", out="o", presets=("p",), sets=("a.b=2",),
                        cache_dir="c", max_pixels=99)
    assert job == {"index": 3, "folder": "x=1", "recipe": str(tmp_path / "r.yaml"),
                   "out": str(tmp_path / "o" / "x=1"), "presets": ["p"], "sets": ["a.b=2"],
                   "params": {"n.x": 1}, "cache_dir": str(tmp_path / "c"), "max_pixels": 99,
                   "cwd": str(tmp_path)}
    json.dumps(job)
    bare = sweep.job_for(case, recipe="r.yaml", out="o", cwd="/elsewhere")
    assert bare["cache_dir"] is None and bare["cwd"] == "/elsewhere"
    assert bare["presets"] == [] and bare["sets"] == [] and bare["max_pixels"] is None


def test_a_cases_own_params_come_after_the_sweeps_sets():
    got = sweep.case_overrides(["a.x=1", "b.y=2"], {"a.x": 5})
    assert [(o.node, o.param, o.value) for o in got] == [("a", "x", 1), ("b", "y", 2),
                                                         ("a", "x", 5)]
    assert sweep.case_overrides((), {}) == []


def test_a_case_whose_worker_kept_dying_is_an_internal_failure():
    lost = sweep._lost({"index": 1}, "signal 9")
    assert lost["status"] == "failed" and lost["error_kind"] == "internal"
    assert lost["error"] == "the worker running this case died (signal 9) 3 times"
    assert sweep.MAX_RETRIES == 2  # run again at most twice: three tries in all
    assert (lost["outputs"], lost["nodes"], lost["computed"], lost["cached"],
            lost["seconds"], lost["warnings"]) == ({}, {}, 0, 0, 0.0, [])


@pytest.mark.parametrize("text, why", [
    ("udp://h:1", "use local, dask or tcp://HOST:PORT"),
    ("tcp://h", "a host and a port from 1 to 65535, and nothing else, are needed; use local, "
                "dask or tcp://HOST:PORT"),
    ("tcp://h:1/x", "a host and a port"), ("tcp://h:1?q", "a host and a port"),
    ("tcp://h:1#f", "a host and a port"), ("tcp://u@h:1", "a host and a port"),
    ("tcp://:1", "a host and a port"), ("tcp://h:0", "a host and a port"),
    ("tcp://h:99999", "out of range"),
])
def test_a_scheduler_address_refused_says_why(text, why):
    from graph.errors import SettingError

    with pytest.raises(SettingError) as e:
        sweep.parse_scheduler(text)
    assert e.value.message.startswith(f"--scheduler {text!r}: ") and why in e.value.message
    assert e.value.message.endswith("use local, dask or tcp://HOST:PORT")
    assert e.value.field == "--scheduler"
    assert sweep.parse_scheduler("") == "local" and sweep.parse_scheduler("tcp://h:1/") == \
        "tcp://h:1/"


def test_available_memory_is_memavailable_in_bytes(monkeypatch):
    import io as _io

    meminfo = "MemTotal:  8000 kB\nMemFree:  100 kB\nMemAvailable:   2048 kB\n"
    monkeypatch.setattr(sweep, "open", lambda path: _io.StringIO(meminfo), raising=False)
    assert sweep.available_memory() == 2048 * 1024
    monkeypatch.setattr(sweep, "open", lambda path: _io.StringIO("MemTotal: 1 kB\n"),
                        raising=False)
    assert sweep.available_memory() is None
    monkeypatch.setattr(sweep, "open", lambda path: _io.StringIO("MemAvailable: lots\n"),
                        raising=False)
    assert sweep.available_memory() is None

    def missing(path):
        raise FileNotFoundError(path)

    monkeypatch.setattr(sweep, "open", missing, raising=False)
    assert sweep.available_memory() is None


def test_worker_count_says_which_limit_it_met(monkeypatch):
    said = []
    monkeypatch.setattr(sweep, "available_memory", lambda: 3 * sweep.WORKER_BYTES + 5)
    assert sweep.WORKER_BYTES == 512 << 20 and sweep.MAX_WORKERS == 64
    assert sweep.worker_count(10, 100, warn=said.append) == 3
    assert said == ["--jobs 10: 3 workers started (1.5 GiB of memory free, 512 MiB a worker)"]
    said.clear()
    assert sweep.worker_count(10, 2, warn=said.append) == 2
    assert said == ["--jobs 10: 2 workers started (2 cases)"]
    said.clear()
    monkeypatch.setattr(sweep, "available_memory", lambda: None)
    assert sweep.worker_count(100, 1000, warn=said.append) == 64
    assert said == ["--jobs 100: 64 workers started (the most one sweep starts)"]
    said.clear()
    assert sweep.worker_count(3, 3, warn=said.append) == 3 and said == []  # as many as cases
    assert sweep.worker_count(4, 0, warn=said.append) == 1  # no case: still one worker
    said.clear()
    monkeypatch.setattr(sweep.os, "cpu_count", lambda: 6)
    assert sweep.worker_count(None, 100, warn=said.append) == 6
    assert sweep.worker_count(None, 2, warn=said.append) == 2
    assert said == []  # fewer than the cores, but none were asked for: nothing said
    monkeypatch.setattr(sweep.os, "cpu_count", lambda: None)
    assert sweep.worker_count(None, 100) == 1


def test_run_inline_hands_on_each_job_with_its_record(monkeypatch):
    monkeypatch.setattr(sweep, "run_case", lambda job: {"ran": job["index"]})
    got = []
    sweep.run_inline([{"index": 1}, {"index": 2}], lambda job, rec: got.append((job, rec)))
    assert got == [({"index": 1}, {"ran": 1}), ({"index": 2}, {"ran": 2})]


def test_an_index_entry_fills_what_a_record_lacks():
    case = sweep.Case(2, "x=1", {"n.x": 1}, (0,), ("1",))
    assert sweep.entry(case, {"status": "failed"}) == {
        "case": 2, "folder": "x=1", "params": {"n.x": 1}, "status": "failed", "seconds": 0.0,
        "outputs": {}, "error": None, "error_kind": None, "computed": 0, "cached": 0,
        "nodes": {}}
    rec = {"status": "ok", "seconds": 1.5, "outputs": {"a.png": "x=1/a.png"}, "error": None,
           "error_kind": None, "computed": 2, "cached": 1,
           "nodes": {"a": {"status": "computed", "key": "k"}, "b": {"status": "cached"}}}
    e = sweep.entry(case, rec)
    assert e["nodes"] == {"a": "computed", "b": "cached"} and e["seconds"] == 1.5
    assert (e["computed"], e["cached"], e["outputs"]) == (2, 1, {"a.png": "x=1/a.png"})


def test_the_index_lists_the_cases_in_order_as_json_and_csv(tmp_path):
    entries = [{"case": 2, "folder": "x=2", "params": {"n.x": 2, "n.s": "a b"},
                "status": "failed", "seconds": 0.5, "outputs": {}, "error": "it, broke",
                "error_kind": "user", "computed": 0, "cached": 1, "nodes": {}},
               {"case": 1, "folder": "x=1", "params": {"n.x": 1, "n.s": "a"}, "status": "ok",
                "seconds": 1.25, "outputs": {"a.png": "x=1/a.png", "b.npy": "x=1/b.npy"},
                "error": None, "error_kind": None, "computed": 3, "cached": 0, "nodes": {}}]
    out = tmp_path / "deep" / "o"
    sweep.write_index(out, entries, {"recipe": "r.yaml", "axes": [{"path": pathlib.Path("p")}]})
    text = (out / "index.json").read_text()
    doc = json.loads(text)
    assert text == json.dumps(doc, indent=2) + "\n"
    assert [c["case"] for c in doc["cases"]] == [1, 2] and doc["recipe"] == "r.yaml"
    assert doc["axes"] == [{"path": "p"}]  # paths as text
    import csv as _csv

    rows = list(_csv.reader((out / "index.csv").read_text().splitlines()))
    assert rows == [["case", "folder", "params", "status", "seconds", "outputs", "error",
                     "computed"],
                    ["1", "x=1", 'n.x=1; n.s="a"', "ok", "1.25", "x=1/a.png; x=1/b.npy", "",
                     "3"],
                    ["2", "x=2", 'n.x=2; n.s="a b"', "failed", "0.5", "", "it, broke", "0"]]
    assert "\r" not in (out / "index.csv").read_text()
    assert sorted(p.name for p in out.iterdir()) == sorted(sweep.INDEX_FILES)


def test_the_axes_of_an_earlier_index_are_read_back_only_from_a_sweeps_index(tmp_path):
    path = tmp_path / "index.json"
    assert sweep._index_axes(path) is None
    for doc, axes in [({"axes": [{"name": "a.x"}]}, [{"name": "a.x"}]), ({"axes": []}, []),
                      ([1], None), ({"axes": {"a": 1}}, None), ({"axes": [1]}, None),
                      ({"cases": []}, None)]:
        path.write_text(json.dumps(doc))
        assert sweep._index_axes(path) == axes
    path.write_text("{not json")
    assert sweep._index_axes(path) is None
    path.unlink()
    path.mkdir()
    assert sweep._index_axes(path) is None


class _Sized(type(pathlib.Path())):
    """A path whose file claims ``size`` bytes."""

    size = 0

    def stat(self, **kw):
        return types.SimpleNamespace(st_mode=super().stat(**kw).st_mode, st_size=self.size)


def test_an_index_past_64_mib_is_not_read(tmp_path):
    path = _Sized(tmp_path / "index.json")
    path.write_text(json.dumps({"axes": [{"name": "a.x"}]}))
    path.size = 64 << 20
    assert sweep._index_axes(path) == [{"name": "a.x"}]
    path.size = (64 << 20) + 1
    assert sweep._index_axes(path) is None


@pytest.mark.parametrize("kinds, code", [((), 0), ((None,), 0), (("user",), 2),
                                         (("user", "internal"), 1), (("internal",), 1)])
def test_a_sweeps_exit_code_is_its_worst_failure(kinds, code):
    entries = [{"status": "ok", "error_kind": None}]
    entries += [{"status": "failed" if k else "ok", "error_kind": k} for k in kinds]
    assert sweep.SweepSummary(entries).exit_code == code


@pytest.mark.parametrize("flag, parse", [("--grid", parse_grid), ("--over", parse_over)])
def test_a_long_bad_assignment_is_quoted_to_its_first_80_characters(flag, parse):
    for text in ("q" * 300, "a.b.c" + "q" * 300 + "=1"):  # no '=', then no ID.PARAM
        with pytest.raises(OverrideError) as err:
            parse(text)
        assert f"{flag} {text[:80]!r}: expected ID.PARAM=" in str(err.value)
