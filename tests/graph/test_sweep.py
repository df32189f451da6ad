"""`relief sweep` and `relief batch`: grids, batches, the index, shared upstream work, errors,
and the local pool and Dask LocalCluster giving the bytes of sequential `relief run` runs."""

from __future__ import annotations

import json

import pytest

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
