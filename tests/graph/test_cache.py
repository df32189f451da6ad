"""The persistent cache: reuse across runs and recipes, invalidation, damage, concurrency,
crashes and pruning."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from graph.cache import DiskStore
from graph.cache import evict
from graph.cache.keys import code_fingerprint, code_units, function_fingerprint, node_key
from graph.registry import default_registry
from tests.helpers import run_cli, sphere_normals, write_normal_png, write_recipe

CHAIN = """
version: 1
name: chain
nodes:
  {src}: {{type: load_normals, params: {{path: n.png}}}}
  {split}: {{type: bilateral_split, in: {{normals: {src}}}, params: {{sigma_c: 2}}}}
  {tune}: {{type: tune_detail, in: {{detail: {split}.detail}}, params: {{beta: 1.0, gamma: 0.5}}}}
  {merge}: {{type: compose, in: {{detail: {tune}, base: {split}.base}}}}
outputs:
  merged.npy: {merge}
  merged.png: {merge}
  detail.exr: {split}.detail
"""
IDS = dict(src="src", split="split", tune="tune", merge="merge")
OTHER_IDS = dict(src="input", split="bands", tune="boost", merge="result")


@pytest.fixture()
def folder(tmp_path):
    write_normal_png(tmp_path / "n.png", sphere_normals(40, 56)[0])
    return tmp_path


def _run(folder, capsys, *extra, ids=IDS, name="recipe.yaml", out="out"):
    recipe = write_recipe(folder, CHAIN.format(**ids), name)
    report = folder / f"{name}.report.json"
    code, _, err = run_cli(["run", recipe, "--out", folder / out, "--cache-dir",
                            folder / "cache", "--report", report, "-q", *extra], capsys)
    assert code == 0, err
    return json.loads(report.read_text()), err


def _statuses(rep):
    return {n: r["status"] for n, r in rep["nodes"].items()}


def _hashes(rep):
    return {n: o["sha256"] for n, o in rep["outputs"].items()}


def test_second_run_is_all_cached_with_same_bytes(folder, capsys):
    first, _ = _run(folder, capsys)
    second, _ = _run(folder, capsys)
    assert set(_statuses(first).values()) == {"computed"}
    assert set(_statuses(second).values()) == {"cached"}
    assert _hashes(first) == _hashes(second)
    assert [r["key"] for r in first["nodes"].values()] == \
        [r["key"] for r in second["nodes"].values()]


def test_late_change_recomputes_only_what_follows(folder, capsys):
    _run(folder, capsys)
    rep, _ = _run(folder, capsys, "--set", "tune.gamma=2")
    assert _statuses(rep) == {"src": "cached", "split": "cached", "tune": "computed",
                              "merge": "computed"}
    back, _ = _run(folder, capsys)  # the original value is still stored
    assert set(_statuses(back).values()) == {"cached"}


def test_other_recipe_with_other_ids_shares_results(folder, capsys):
    first, _ = _run(folder, capsys)
    other, _ = _run(folder, capsys, ids=OTHER_IDS, name="other.yaml", out="out2")
    assert set(_statuses(other).values()) == {"cached"}
    assert [r["key"] for r in first["nodes"].values()] == \
        [r["key"] for r in other["nodes"].values()]
    # the arrays are the same; PNG/EXR metadata names the recipe, so only .npy is compared
    assert _hashes(first)["merged.npy"] == _hashes(other)["merged.npy"]


def test_input_bytes_not_mtime_decide(folder, capsys):
    _run(folder, capsys)
    later = time.time() + 100
    os.utime(folder / "n.png", (later, later))
    rep, _ = _run(folder, capsys)
    assert set(_statuses(rep).values()) == {"cached"}  # same bytes, new mtime: reused
    write_normal_png(folder / "n.png", sphere_normals(40, 56, radius=15)[0])
    rep, _ = _run(folder, capsys)
    assert set(_statuses(rep).values()) == {"computed"}  # new bytes: all recompute


def test_damaged_entries_are_recomputed_never_used(folder, capsys):
    first, _ = _run(folder, capsys)
    store = DiskStore(folder / "cache")
    damaged = 0
    for key, _, _ in store.entries_info():
        for f in sorted(store.path_of(key).iterdir()):
            data = bytearray(f.read_bytes())
            if f.name == "manifest.json":
                continue
            data[len(data) // 2] ^= 0xFF  # flip a byte in the middle of every array file
            f.write_bytes(bytes(data))
            damaged += 1
    assert damaged >= 5
    # the outputs are kept, so nothing reads an entry: none is trusted, none is used
    kept, err = _run(folder, capsys)
    assert _hashes(kept) == _hashes(first) and "warning" not in err
    # new outputs read the entries: each damaged one is found then, and recomputed
    rep, err = _run(folder, capsys, out="out2")
    assert _hashes(rep) == _hashes(first)
    assert err.count("warning:") >= 1 and "damaged" in err
    assert "computed" in _statuses(rep).values()
    clean, err = _run(folder, capsys, out="out3")  # the entries were replaced
    assert set(_statuses(clean).values()) == {"cached"} and "warning" not in err


def test_truncated_and_missing_manifest(folder, capsys):
    first, _ = _run(folder, capsys)
    store = DiskStore(folder / "cache")
    entries = store.entries_info()
    for i, (key, _, _) in enumerate(entries):
        folder_ = store.path_of(key)
        if i % 2:
            (folder_ / "manifest.json").write_text("{trunc")
        else:
            arr = next(p for p in folder_.iterdir() if p.suffix == ".npy")
            arr.write_bytes(arr.read_bytes()[:40])
    rep, err = _run(folder, capsys)
    assert _hashes(rep) == _hashes(first) and "damaged" in err


def test_cached_values_are_read_only(folder, capsys):
    _run(folder, capsys)
    store = DiskStore(folder / "cache")
    key, _, _ = store.entries_info()[0]
    manifest = json.loads((store.path_of(key) / "manifest.json").read_text())
    ports = {p: info["type"] for p, info in manifest["outputs"].items()}
    values = store.get(key, ports)
    for v in values.values():
        assert not v.flags.writeable


def test_cached_meshes_are_read_only_and_exact(tmp_path):
    from graph.types import Mesh

    store = DiskStore(tmp_path)
    mesh = Mesh(np.random.default_rng(0).random((5, 3)), np.array([[0, 1, 2], [2, 3, 4]]))
    store.put("cd" * 32, {"mesh": "mesh"}, {"mesh": mesh})
    back = store.get("cd" * 32, {"mesh": "mesh"})["mesh"]
    assert back.faces.dtype == np.int64 and (back.faces == mesh.faces).all()
    assert (back.vertices == mesh.vertices).all()
    assert not back.faces.flags.writeable and not back.vertices.flags.writeable


def test_prune_and_clear(folder, capsys):
    _run(folder, capsys)
    store = DiskStore(folder / "cache")
    assert evict.info(store)["entries"] == 4
    code, out, _ = run_cli(["cache", "info", "--cache-dir", folder / "cache"], capsys)
    assert code == 0 and "4 entries" in out
    # least recently used first: touch one entry, prune to its size, it survives
    entries = sorted(store.entries_info(), key=lambda e: e[1])
    keep_key, _, keep_size = entries[0]
    os.utime(store.path_of(keep_key) / "manifest.json")
    removed, kept = evict.prune(store, keep_size)
    assert removed == 3 and kept == keep_size
    assert [e[0] for e in store.entries_info()] == [keep_key]
    code, out, _ = run_cli(["cache", "prune", "--max-bytes", "0", "--cache-dir",
                            folder / "cache"], capsys)
    assert code == 0 and evict.info(store)["entries"] == 0
    rep, _ = _run(folder, capsys)
    assert set(_statuses(rep).values()) == {"computed"}
    code, out, _ = run_cli(["cache", "clear", "--cache-dir", folder / "cache"], capsys)
    assert code == 0 and evict.info(store)["entries"] == 0


def test_code_change_invalidates(monkeypatch):
    spec = default_registry().get("compose")
    params = {p.name: p.default for p in spec.params}
    inputs = {"detail": "a/normals", "base": "b/normals"}
    before = node_key(spec, params, inputs)
    assert node_key(spec, params, inputs) == before
    import dataclasses

    bumped = dataclasses.replace(spec, version=spec.version + "-next")
    assert node_key(bumped, params, inputs) != before
    import graph.cache.keys as keys

    monkeypatch.setattr(keys, "code_fingerprint", lambda module: "edited source")
    assert node_key(spec, params, inputs) != before


def test_fingerprint_follows_local_imports():
    # the loader's node reaches the file-format module's reader: that code is part of its
    # fingerprint, while the reader's own fingerprint ignores the loader
    spec = default_registry().get("load_normals")
    units = code_units(spec.func.__module__, spec.func.__qualname__)
    assert ("nodes.imageio", "read_raster") in units
    assert not any(mod == "nodes.load" for mod, _ in code_units("nodes.imageio", "read_raster"))
    fp = code_fingerprint(spec.func)
    assert len(fp) == 64 and fp != function_fingerprint("nodes.imageio", "read_raster")


def test_env_var_selects_the_cache_folder(folder, capsys, monkeypatch):
    monkeypatch.setenv("RELIEF_CACHE_DIR", str(folder / "envcache"))
    recipe = write_recipe(folder, CHAIN.format(**IDS))
    code, _, err = run_cli(["run", recipe, "--out", folder / "o", "-q"], capsys)
    assert code == 0, err
    assert evict.info(DiskStore(folder / "envcache"))["entries"] == 4


# -- several processes ----------------------------------------------------------------------

def _cli(repo_root, *args, **kw):
    return subprocess.Popen([sys.executable, str(repo_root / "cli.py"), *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.fixture()
def big(tmp_path):
    write_normal_png(tmp_path / "n.png", sphere_normals(320, 320)[0])
    write_recipe(tmp_path, CHAIN.format(**IDS).replace("sigma_c: 2", "sigma_c: 6"))
    return tmp_path


def test_two_concurrent_runs_share_one_cache(big, repo_root):
    procs = [_cli(repo_root, "run", big / "recipe.yaml", "--out", big / f"out{i}", "--cache-dir",
                  big / "cache", "--report", big / f"r{i}.json", "-q") for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    r0, r1 = (json.loads((big / f"r{i}.json").read_text()) for i in range(2))
    assert _hashes(r0) == _hashes(r1)
    for name in r0["outputs"]:
        assert (big / "out0" / name).read_bytes() == (big / "out1" / name).read_bytes()
    assert evict.info(DiskStore(big / "cache"))["entries"] == 4


def test_sigkill_leaves_cache_usable(big, repo_root):
    ref = _cli(repo_root, "run", big / "recipe.yaml", "--out", big / "ref", "--no-cache",
               "--report", big / "ref.json", "-q")
    assert ref.wait(timeout=300) == 0
    killed = 0
    for target in (1, 2, 3):  # kill once 1, 2, then 3 of the 4 entries are stored
        p = _cli(repo_root, "run", big / "recipe.yaml", "--out", big / "out", "--cache-dir",
                 big / "cache", "-q")
        deadline = time.time() + 120
        while p.poll() is None and time.time() < deadline:
            if evict.info(DiskStore(big / "cache"))["entries"] >= target:
                break
            time.sleep(0.005)
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=60)
        killed += p.returncode == -signal.SIGKILL
        for f in (big / "out").glob("*") if (big / "out").exists() else []:
            # outputs are renamed into place complete, or not at all
            assert f.name in ("merged.npy", "merged.png", "detail.exr", ".relief-outputs.json") \
                or ".tmp-" in f.name
            if f.name == "merged.npy":
                assert np.load(f).shape == (320, 320, 3)
    assert killed >= 2, "the runs finished before they could be killed mid-way"
    clean = _cli(repo_root, "run", big / "recipe.yaml", "--out", big / "out", "--cache-dir",
                 big / "cache", "--report", big / "clean.json", "-q")
    _, err = clean.communicate(timeout=300)
    assert clean.returncode == 0, err
    assert "damaged" not in err
    ref_rep = json.loads((big / "ref.json").read_text())
    assert _hashes(json.loads((big / "clean.json").read_text())) == _hashes(ref_rep)
    store = DiskStore(big / "cache")
    for key, _, _ in store.entries_info():  # every entry verifies
        manifest = json.loads((store.path_of(key) / "manifest.json").read_text())
        ports = {p: info["type"] for p, info in manifest["outputs"].items()}
        assert store.get(key, ports) is not None
    np.testing.assert_array_equal(np.load(big / "out" / "merged.npy"),
                                  np.load(big / "ref" / "merged.npy"))


@pytest.mark.parametrize("how", ["prune", "clear"])
def test_maintenance_sweeps_temporary_folders_of_dead_runs_and_keeps_fresh_ones(tmp_path, how):
    store = DiskStore(tmp_path / "cache")
    old, fresh = store.tmp / "k1.123.dead", store.tmp / "k2.456.live"
    for folder in (old, fresh):
        (folder / "deep").mkdir(parents=True)
        (folder / "deep" / "height.npy").write_bytes(b"x" * 100)
    past = time.time() - 2 * evict.STALE_SECONDS
    os.utime(old, (past, past))
    if how == "prune":
        evict.prune(store, 1 << 30)
    else:
        evict.clear(store)
    assert not old.exists()  # a run that died an hour ago: its whole folder goes
    assert (fresh / "deep" / "height.npy").read_bytes() == b"x" * 100  # a run under way
