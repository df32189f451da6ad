"""The fault corpus: hostile or careless inputs and broken surroundings, run as a real
``relief`` process under an address-space limit. Every case asserts the exit code, exactly one
``error:`` line of bounded length (or none), the child's peak memory, that nothing was written
where the run failed, and for cache cases that the next run succeeds with the same bytes. The
cases about what a later run finds on disk (a damaged cache, a changed side file, an edited
output) bound no memory and cannot block: their runs go through ``cli.main`` in this process,
a second a run less.

Read-only folders are a read-only tmpfs where the tests run as root and may mount (root
ignores file permissions), else a folder made read-only with chmod; a full disk is a tiny
tmpfs, only as root.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import subprocess

import pytest

from tests.helpers import (LIGHT_RECIPE, alias_bomb, files_in, huge_image_headers,
                           relief_child, relief_in_process, write_recipe)

PEAK_MIB = 600  # no case here needs more than a small run does

LIGHT = LIGHT_RECIPE
_bomb = alias_bomb


@pytest.fixture
def relief_here(capsys, monkeypatch):
    """``relief_child``'s call, run in this process (the cases whose point is what a run
    finds on disk, not its memory or a blocking read)."""
    def run(*args, cwd):
        return relief_in_process(*args, cwd=cwd, capsys=capsys, monkeypatch=monkeypatch)
    return run


def _v(cache: pathlib.Path) -> pathlib.Path:
    from graph.cache.keys import KEY_SCHEME

    return cache / f"v{KEY_SCHEME}"


def _entries(cache: pathlib.Path) -> list[pathlib.Path]:
    v = _v(cache)
    return [p for p in v.glob("*/*") if p.is_dir()] if v.is_dir() else []


def _can_mount() -> bool:
    if os.geteuid() != 0:
        return False
    probe = pathlib.Path("/proc/self/mounts")
    return probe.exists()


@contextlib.contextmanager
def _tmpfs(path: pathlib.Path, size: str = "4m"):
    path.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                         capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({res.stderr.decode().strip()})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


@contextlib.contextmanager
def read_only(path: pathlib.Path, fill=None):
    """A folder nobody can write in: a read-only tmpfs as root, a chmod 555 folder otherwise.
    ``fill(path)`` puts content in it first."""
    if os.geteuid() == 0:
        if not _can_mount():
            pytest.skip("running as root without a way to mount a read-only folder")
        with _tmpfs(path) as p:
            if fill:
                fill(p)
            res = subprocess.run(["mount", "-o", "remount,ro", str(p)], capture_output=True)
            if res.returncode != 0:
                pytest.skip(f"cannot remount read-only ({res.stderr.decode().strip()})")
            yield p
    else:
        path.mkdir(parents=True, exist_ok=True)
        if fill:
            fill(path)
        modes = []
        for p in [path, *[q for q in path.rglob("*") if q.is_dir()]]:
            modes.append((p, p.stat().st_mode))
            p.chmod(0o555)
        try:
            yield path
        finally:
            for p, mode in reversed(modes):
                p.chmod(mode)


# -- recipes that cost more than they look ---------------------------------------------------

def test_alias_bomb_in_a_recipe(tmp_path):
    anchors, ref = _bomb(8)
    text = f"version: 1\nnodes:\n{anchors}\n  s: {{type: sample, params: {{name: {ref}}}}}\n"
    recipe = write_recipe(tmp_path, text)
    assert recipe.stat().st_size < 1000
    for cmd in ("validate", "run"):
        child = relief_child(cmd, recipe, "--out", tmp_path / "out", cwd=tmp_path) \
            if cmd == "run" else relief_child(cmd, recipe, cwd=tmp_path)
        assert child.code == 2
        assert "alias" in child.the_error(300)
        assert child.peak_mib < PEAK_MIB
    assert files_in(tmp_path / "out") == []


def test_alias_bomb_through_set(tmp_path):
    recipe = write_recipe(tmp_path, LIGHT)
    anchors, ref = _bomb(8)
    value = "{" + ", ".join(ln.strip() for ln in anchors.splitlines()) + f", x: {ref}" + "}"
    child = relief_child("run", recipe, "--set", f"h.value={value}", "--out", tmp_path / "out",
                         cwd=tmp_path)
    assert child.code == 2 and "alias" in child.the_error(600)
    assert child.peak_mib < PEAK_MIB
    assert files_in(tmp_path / "out") == []


def test_a_large_value_is_quoted_short(tmp_path):
    """Aliases within the bound still make a big value; the error quotes ~200 characters."""
    anchors, _ = _bomb(2)
    value = "[" + ", ".join(ln.split(": ", 1)[1] for ln in anchors.splitlines()) + "]"
    text = LIGHT.replace("kind: dome", f"kind: {value}")
    recipe = write_recipe(tmp_path, text)
    child = relief_child("validate", recipe, cwd=tmp_path)
    line = child.the_error(600)
    assert child.code == 2 and "params.kind" in line
    assert child.peak_mib < PEAK_MIB
    big = "x" * 100_000
    child = relief_child("validate", recipe, "--set", f"h.kind={big}", cwd=tmp_path)
    assert child.code == 2 and len(child.the_error(600)) < 600


def test_deep_nesting_is_a_user_error(tmp_path):
    recipe = write_recipe(tmp_path, "version: 1\nnodes: " + "[" * 300 + "]" * 300 + "\n")
    child = relief_child("validate", recipe, cwd=tmp_path)
    assert child.code == 2 and "nested" in child.the_error()
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n" + "".join(
        "  " * (i + 1) + f"k{i}:\n" for i in range(300)) + "  " * 301 + "x: 1\n")
    child = relief_child("validate", recipe, cwd=tmp_path)
    assert child.code == 2 and "nested" in child.the_error()


def test_a_recipe_that_is_not_a_regular_file(tmp_path):
    child = relief_child("run", "/dev/zero", "--out", tmp_path / "out", cwd=tmp_path)
    assert child.code == 2 and "not a regular file" in child.the_error()
    assert child.peak_mib < PEAK_MIB
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    child = relief_child("validate", fifo, cwd=tmp_path, timeout=60)
    assert child.code == 2 and "not a regular file" in child.the_error()
    huge = tmp_path / "huge.yaml"
    with open(huge, "w") as fh:
        fh.write("version: 1\n# " + "x" * (5 * 2**20) + "\n")
    child = relief_child("validate", huge, cwd=tmp_path)
    assert child.code == 2 and "limit" in child.the_error()
    assert child.peak_mib < PEAK_MIB


@pytest.mark.parametrize("setting", [
    "body.blend=1e8", "split.sigma_s=1e-300", "relief.lambda=1e300", "relief.maxiter=1e12",
])
def test_params_that_would_blow_up_are_refused_at_plan_time(tmp_path, setting, repo_root):
    child = relief_child("validate", repo_root / "graphs" / "demo.yaml", "--set", setting,
                         cwd=tmp_path)
    assert child.code == 2
    line = child.the_error()
    assert "out of range" in line and setting.split("=")[0].split(".")[1] in line


def test_a_sigma_larger_than_the_picture_costs_the_picture(tmp_path):
    """Kernels are clipped to the picture: huge (allowed) sigmas run in small memory."""
    text = """
version: 1
nodes:
  h: {type: h_function, params: {kind: dome, width: 48, height_px: 32, blur: 1000}}
  s: {type: sample, params: {name: torus, size: 48}}
  sel: {type: select, in: {a: s.normals, b: s.normals, mask: s.mask}, params: {feather: 1000}}
outputs:
  h.npy: h
  sel.npy: sel
"""
    recipe = write_recipe(tmp_path, text)
    child = relief_child("run", recipe, "--out", tmp_path / "out", "--no-cache", "-q",
                         cwd=tmp_path, limit_mib=3072)
    assert child.code == 0, child.stderr
    assert child.stderr == ""
    assert child.peak_mib < PEAK_MIB


def test_native_library_noise_never_reaches_stderr(tmp_path):
    """A corrupt PNG makes libpng/OpenCV print on file descriptor 2; only the error line may
    be seen."""
    from tests.helpers import sphere_normals, write_normal_png

    write_normal_png(tmp_path / "n.png", sphere_normals(24, 32)[0])
    good = (tmp_path / "n.png").read_bytes()
    (tmp_path / "bad.png").write_bytes(good[:40] + bytes(300) + good[-12:])
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n  n: {type: load_normals, params: "
                          "{path: bad.png}}\noutputs:\n  n.npy: n\n")
    child = relief_child("run", recipe, "--out", tmp_path / "out", "-q", cwd=tmp_path)
    assert child.code == 2 and "bad.png" in child.the_error()


# -- the cache repairs itself ------------------------------------------------------------------

DAMAGES = {
    "outputs_a_list": lambda e: _edit_manifest(e, lambda m: m.update(outputs=[])),
    "arrays_a_string": lambda e: _edit_manifest(
        e, lambda m: [o.update(arrays="x") for o in m["outputs"].values()]),
    "file_a_number": lambda e: _edit_manifest(
        e, lambda m: [a.update(file=123) for o in m["outputs"].values()
                      for a in o["arrays"].values()]),
    "file_a_device": lambda e: _edit_manifest(
        e, lambda m: [a.update(file="/dev/zero", bytes=10**12) for o in m["outputs"].values()
                      for a in o["arrays"].values()]),
    "npy_deleted": lambda e: next(e.glob("*.npy")).unlink(),
    "manifest_deleted": lambda e: (e / "manifest.json").unlink(),
    "entry_is_a_file": lambda e: (_rmtree(e), e.write_text("x")),
}


def _edit_manifest(entry, change):
    m = json.loads((entry / "manifest.json").read_text())
    change(m)
    (entry / "manifest.json").write_text(json.dumps(m))


def _rmtree(p):
    import shutil

    shutil.rmtree(p)


def _damage_recipe(n: int) -> str:
    nodes = "".join(f"  h{i}: {{type: h_function, params: {{kind: dome, width: 20, "
                    f"height_px: {10 + i}}}}}\n" for i in range(n))
    outs = "".join(f"  h{i}.npy: h{i}\n" for i in range(n))
    return f"version: 1\nnodes:\n{nodes}outputs:\n{outs}"


def _outputs(folder):
    return {p.name: p.read_bytes() for p in files_in(folder) if not p.name.startswith(".")}


def test_damaged_cache_entries_are_repaired(tmp_path, relief_here):
    names = sorted(DAMAGES)
    recipe = write_recipe(tmp_path, _damage_recipe(len(names)))
    cache, report = tmp_path / "cache", tmp_path / "r.json"
    args = ("run", recipe, "--out", tmp_path / "out", "--cache-dir", cache, "-q",
            "--report", report)
    first = relief_here(*args, cwd=tmp_path)
    assert first.code == 0, first.stderr
    before = _outputs(tmp_path / "out")
    keys = {nid: r["key"] for nid, r in json.loads(report.read_text())["nodes"].items()}
    for i, name in enumerate(names):
        DAMAGES[name](_v(cache) / keys[f"h{i}"][:2] / keys[f"h{i}"])
    second = relief_child(*args, cwd=tmp_path)
    assert second.code == 0, second.stderr
    assert second.peak_mib < PEAK_MIB
    warned = [ln for ln in second.lines if ln.startswith("warning:")]
    assert len(warned) == len(names), second.stderr
    assert all("damaged" in w or "removed the file" in w for w in warned), warned
    assert _outputs(tmp_path / "out") == before
    third = relief_here(*args, cwd=tmp_path)
    assert third.code == 0 and third.stderr == "", third.stderr
    statuses = {r["status"] for r in json.loads(report.read_text())["nodes"].values()}
    assert statuses == {"cached"}
    assert _outputs(tmp_path / "out") == before


@pytest.mark.parametrize("where", ["shard", "v1", "tmp"])
def test_a_file_where_the_cache_needs_a_folder_is_fixed_once(tmp_path, where, relief_here):
    recipe = write_recipe(tmp_path, LIGHT)
    cache, report = tmp_path / "cache", tmp_path / "r.json"
    args = ("run", recipe, "--out", tmp_path / "out", "--cache-dir", cache, "-q",
            "--report", report)
    assert relief_here(*args, cwd=tmp_path).code == 0
    before = _outputs(tmp_path / "out")
    key = json.loads(report.read_text())["nodes"]["h"]["key"]
    target = {"shard": _v(cache) / key[:2], "v1": _v(cache), "tmp": cache / "tmp"}[where]
    if target.exists():
        _rmtree(target)
    if where == "tmp":  # an entry to rewrite, so that the store needs its tmp folder
        _rmtree(_v(cache))
    target.write_text("not a folder")
    second = relief_here(*args, cwd=tmp_path)
    assert second.code == 0, second.stderr
    assert "removed the file" in second.stderr
    third = relief_here(*args, cwd=tmp_path)
    assert third.code == 0 and third.stderr == "", third.stderr
    assert {r["status"] for r in json.loads(report.read_text())["nodes"].values()} == {"cached"}
    assert _outputs(tmp_path / "out") == before


def test_prune_and_clear_on_a_read_only_cache_fail(tmp_path, relief_here):
    recipe = write_recipe(tmp_path, LIGHT)
    cache = tmp_path / "cache"
    assert relief_here("run", recipe, "--out", tmp_path / "out", "--cache-dir", cache, "-q",
                       cwd=tmp_path).code == 0
    import shutil

    def fill(p):
        shutil.copytree(cache, p, dirs_exist_ok=True)

    with read_only(tmp_path / "ro_cache", fill) as ro:
        count = len(_entries(ro))
        assert count == 2
        for action in (["clear"], ["prune", "--max-bytes", "0"]):
            child = relief_here("cache", *action, "--cache-dir", ro, cwd=tmp_path)
            assert child.code == 2, child.stdout + child.stderr
            assert "could not remove" in child.the_error()
            assert len(_entries(ro)) == count


# -- never the user's own files; every target checked before work ------------------------------

def _light_with_input(tmp_path):
    import numpy as np

    np.save(tmp_path / "in.npy", np.ones((6, 8), np.float32))
    return write_recipe(tmp_path, "version: 1\nnodes:\n  h: {type: load_height, params: "
                        "{path: in.npy}}\n  look: {type: shade, in: {height: h}}\noutputs:\n"
                        "  in.npy: h\n  look.png: look\n")


def test_an_output_that_is_an_input_is_refused(tmp_path):
    recipe = _light_with_input(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    child = relief_child("run", recipe, "--out", tmp_path, cwd=tmp_path)
    assert child.code == 2 and "in.npy" in child.the_error() and "input" in child.stderr
    for flag in ("--report", "--sheet"):
        child = relief_child("run", recipe, "--out", tmp_path / "out", flag, recipe,
                             cwd=tmp_path)
        assert child.code == 2 and flag in child.the_error()
        child = relief_child("run", recipe, "--out", tmp_path / "out", flag,
                             tmp_path / "in.npy", cwd=tmp_path)
        assert child.code == 2 and flag in child.the_error()
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before
    assert files_in(tmp_path / "out") == []


def _refused_before_work(child, tmp_path, *pieces):
    line = child.the_error()
    assert child.code == 2
    for piece in pieces:
        assert piece in line, (piece, line)
    assert _entries(tmp_path / "cache") == [], "a node ran before the target was checked"
    assert child.peak_mib < PEAK_MIB


def test_output_targets_are_checked_before_any_work(tmp_path):
    recipe = write_recipe(tmp_path, LIGHT)
    base = ("run", recipe, "--cache-dir", tmp_path / "cache", "-q")
    with read_only(tmp_path / "ro") as ro:
        child = relief_child(*base, "--out", ro / "out", cwd=tmp_path)
        _refused_before_work(child, tmp_path, "--out", "Read-only file system"
                             if os.geteuid() == 0 else "ermission")
        for flag, name in (("--sheet", "s.png"), ("--report", "r.json")):
            child = relief_child(*base, "--out", tmp_path / "out", flag, ro / name,
                                 cwd=tmp_path)
            _refused_before_work(child, tmp_path, flag)
            assert files_in(tmp_path / "out") == []
    nul = LIGHT.replace("  h.npy: h", '  "a\\0b.npy": h')
    recipe_nul = write_recipe(tmp_path, nul, "nul.yaml")
    child = relief_child("run", recipe_nul, "--cache-dir", tmp_path / "cache", "-q", "--out",
                         tmp_path / "out", cwd=tmp_path)
    _refused_before_work(child, tmp_path, "NUL")
    long = LIGHT.replace("  h.npy: h", f"  {'x' * 252}.npy: h")
    recipe_long = write_recipe(tmp_path, long, "long.yaml")
    child = relief_child("run", recipe_long, "--cache-dir", tmp_path / "cache", "-q", "--out",
                         tmp_path / "out", cwd=tmp_path)
    _refused_before_work(child, tmp_path, "longer than")
    bad = os.fsdecode(os.fsencode(str(tmp_path)) + b"/out\xff")
    child = relief_child(*base, "--out", bad, cwd=tmp_path)
    _refused_before_work(child, tmp_path, "UTF-8")
    assert files_in(tmp_path / "out") == []


def test_a_full_disk_names_the_file_and_writes_nothing(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("a full disk is a tiny tmpfs, which only root can mount here")
    text = ("version: 1\nnodes:\n  h: {type: h_function, params: {kind: dome, width: 400, "
            "height_px: 300}}\noutputs:\n  h.npy: h\n  h.exr: h\n")
    recipe = write_recipe(tmp_path, text)
    with _tmpfs(tmp_path / "full", size="200k") as full:
        child = relief_child("run", recipe, "--out", full / "out", "--no-cache", "-q",
                             "--report", full / "r.json", cwd=tmp_path)
        line = child.the_error()
        assert child.code == 2
        assert "no space left" in line.lower() and str(full / "out") in line
        assert [p.name for p in files_in(full / "out") if not p.name.startswith(".")] == []
        assert not [p for p in files_in(full) if ".tmp-" in p.name]


def test_stale_temporaries_of_a_killed_run_are_removed(tmp_path):
    recipe = write_recipe(tmp_path, LIGHT)
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = [out / f".h.tmp-{dead.pid}-0123abcd.npy", out / f".look.tmp-{dead.pid}-89abcdef.png"]
    mine = out / f".h.tmp-{os.getpid()}-0123abcd.npy"  # a live process: left alone
    other = out / ".h.tmp-notapid.npy"  # not the pattern: left alone
    for p in [*stale, mine, other]:
        p.write_bytes(b"half")
    child = relief_child("run", recipe, "--out", out, "--no-cache", "-q", cwd=tmp_path)
    assert child.code == 0, child.stderr
    assert not any(p.exists() for p in stale)
    assert mine.exists() and other.exists()


def test_an_output_edited_in_place_is_rewritten(tmp_path, relief_here):
    recipe = write_recipe(tmp_path, LIGHT)
    out, report = tmp_path / "out", tmp_path / "r.json"
    args = ("run", recipe, "--out", out, "--cache-dir", tmp_path / "cache", "-q", "--report",
            report)
    assert relief_here(*args, cwd=tmp_path).code == 0
    good = (out / "h.npy").read_bytes()
    st = (out / "h.npy").stat()
    edited = good[:-4] + b"\0\0\0\0" if good[-4:] != b"\0\0\0\0" else good[:-4] + b"\1\1\1\1"
    (out / "h.npy").write_bytes(edited)
    os.utime(out / "h.npy", ns=(st.st_atime_ns, st.st_mtime_ns))
    child = relief_here(*args, cwd=tmp_path)
    assert child.code == 0, child.stderr
    assert (out / "h.npy").read_bytes() == good
    import hashlib

    rep = json.loads(report.read_text())["outputs"]["h.npy"]
    assert rep["sha256"] == hashlib.sha256(good).hexdigest() and not rep.get("kept")


# -- loaders: keyed on every file they read, bounded by what the file really holds -------------

def _mesh_recipe(tmp_path, mesh, name="recipe.yaml"):
    return write_recipe(tmp_path, f"version: 1\nnodes:\n  m: {{type: render_mesh, params: "
                        f"{{path: {mesh}, size: 24}}}}\n  look: {{type: shade, in: {{height: "
                        f"m.height}}}}\noutputs:\n  n.npy: m.normals\n  look.png: look\n", name)


def test_a_changed_side_file_recomputes_the_loader_and_what_follows(tmp_path, relief_here):
    """A glTF's external buffer and an OBJ's material library enter the loader's key."""
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 0.6, 0.3))
    for k, v in box.export(file_type="gltf").items():
        (tmp_path / k).write_bytes(v)
    bins = sorted(tmp_path.glob("*.bin"))
    assert bins
    box.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.SimpleMaterial(diffuse=[200, 10, 10, 255]))
    text, extra = trimesh.exchange.obj.export_obj(box, include_texture=True,
                                                  return_texture=True, mtl_name="box.mtl")
    (tmp_path / "box.obj").write_text(text)
    for k, v in extra.items():
        (tmp_path / k).write_bytes(v)
    cache, report = tmp_path / "cache", tmp_path / "r.json"

    def run(recipe):
        child = relief_here("run", recipe, "--out", tmp_path / "out", "--cache-dir", cache,
                            "-q", "--report", report, cwd=tmp_path)
        assert child.code == 0, child.stderr
        rep = json.loads(report.read_text())["nodes"]
        return {n: (r["status"], r["key"]) for n, r in rep.items()}

    gltf = _mesh_recipe(tmp_path, "model.gltf", "g.yaml")
    first = run(gltf)
    assert run(gltf) == {n: ("cached", k) for n, (_, k) in first.items()}
    before = (tmp_path / "out" / "n.npy").read_bytes()
    positions = max(bins, key=lambda p: p.stat().st_size)
    data = bytearray(positions.read_bytes())
    import numpy as np

    coords = np.frombuffer(bytes(data), np.float32).copy()
    coords[::3] *= 0.5  # a narrower box
    positions.write_bytes(coords.tobytes() + bytes(len(data) - coords.nbytes))
    third = run(gltf)
    assert third["m"][0] == "computed" and third["m"][1] != first["m"][1]
    assert third["look"][0] == "computed" and third["look"][1] != first["look"][1]
    assert (tmp_path / "out" / "n.npy").read_bytes() != before
    assert run(gltf)["m"][0] == "cached"

    obj = _mesh_recipe(tmp_path, "box.obj", "o.yaml")
    key = run(obj)["m"][1]
    mtl = tmp_path / "box.mtl"
    mtl.write_text(mtl.read_text() + "\n# edited\n")
    again = run(obj)
    assert again["m"][0] == "computed" and again["m"][1] != key


@pytest.mark.parametrize("case", ["off", "glb", "stl"])
def test_mesh_files_that_promise_more_than_they_hold(tmp_path, case):
    import struct

    if case == "off":
        (tmp_path / "m.off").write_text("OFF\n4 10000000 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                                        "3 0 1 2\n")
    elif case == "glb":
        (tmp_path / "m.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 10**9)
                                         + struct.pack("<I", 28) + b"JSON"
                                         + b'{"asset":{"version":"2.0"}}\x20')
    else:
        (tmp_path / "m.stl").write_bytes(bytes(80) + struct.pack("<I", 1000) + bytes(150))
    recipe = _mesh_recipe(tmp_path, f"m.{case}")
    child = relief_child("run", recipe, "--out", tmp_path / "out", "--no-cache", cwd=tmp_path)
    line = child.the_error()
    assert child.code == 2 and f"m.{case}" in line and "params.path" in line
    assert {"off": "declares", "glb": "declares", "stl": "truncated"}[case] in line
    assert "charset" not in line
    assert child.peak_mib < PEAK_MIB
    assert files_in(tmp_path / "out") == []


def test_a_model_in_tiny_coordinates_renders(tmp_path, relief_here):
    (tmp_path / "tiny.obj").write_text("v 0 0 0\nv 1e-300 0 0\nv 0 1e-300 0\nv 0 0 1e-300\n"
                                       "f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
    recipe = _mesh_recipe(tmp_path, "tiny.obj")
    child = relief_here("run", recipe, "--out", tmp_path / "out", "--no-cache", "-q",
                        cwd=tmp_path)
    assert child.code == 0 and child.stderr == "", child.stderr
    import numpy as np

    n = np.load(tmp_path / "out" / "n.npy")
    assert np.isfinite(n).all() and (np.linalg.norm(n, axis=-1) > 0.5).any()


@pytest.mark.parametrize("name", ["big.png", "big.tif"])
def test_a_header_beyond_the_decoder_with_a_raised_limit(tmp_path, name):
    huge_image_headers(tmp_path)
    recipe = write_recipe(tmp_path, f"version: 1\nnodes:\n  i: {{type: load_image, params: "
                          f"{{path: {name}}}}}\noutputs:\n  i.npy: i\n")
    child = relief_child("run", recipe, "--out", tmp_path / "out", "--no-cache",
                         "--max-pixels", "100000000000", cwd=tmp_path)
    line = child.the_error()
    assert child.code == 2 and name in line and "pixels" in line
    assert child.peak_mib < PEAK_MIB
    assert files_in(tmp_path / "out") == []


def test_sample_image_is_held_to_max_pixels(tmp_path):
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n  i: {type: sample_image, params: "
                          "{name: portrait, size: 64}}\noutputs:\n  i.npy: i\n")
    child = relief_child("run", recipe, "--out", tmp_path / "out", "--no-cache",
                         "--max-pixels", "4000", cwd=tmp_path)
    assert child.code == 2 and "max-pixels" in child.the_error()
    assert files_in(tmp_path / "out") == []


def test_image_to_normals_extremes(tmp_path):
    """alpha1 = 1e-300 is refused from the recipe; the smallest allowed values give unit
    normals, never NaN."""
    text = ("version: 1\nnodes:\n  i: {type: sample_image, params: {name: gourd, size: 32}}\n"
            "  n: {type: image_to_normals, in: {image: i}, params: {alpha1: 1e-300}}\n"
            "outputs:\n  n.npy: n\n")
    recipe = write_recipe(tmp_path, text)
    child = relief_child("validate", recipe, cwd=tmp_path)
    assert child.code == 2 and "alpha1" in child.the_error()
    import numpy as np

    from graph.registry import default_registry
    from nodes.photo import image_to_normals, sample_image

    spec = default_registry().get("image_to_normals")
    lo = {p.name: p.ge for p in spec.params if p.name in ("alpha1", "alpha2")}
    img = sample_image("gourd", 32)
    for a1, a2 in ((lo["alpha1"], lo["alpha2"]), (lo["alpha1"], 100.0), (1e4, lo["alpha2"])):
        n = image_to_normals(img, alpha1=a1, alpha2=a2, ksize=7)
        assert np.isfinite(n).all()
        assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)


def test_a_side_file_that_is_a_fifo_is_refused_without_blocking(tmp_path):
    import trimesh

    files = trimesh.creation.box().export(file_type="gltf")
    for k, v in files.items():
        if k.endswith(".bin"):
            os.mkfifo(tmp_path / k)
        else:
            (tmp_path / k).write_bytes(v)
    recipe = _mesh_recipe(tmp_path, "model.gltf")
    child = relief_child("run", recipe, "--out", tmp_path / "out", "--no-cache", cwd=tmp_path,
                         timeout=60)
    assert child.code == 2 and "not a regular file" in child.the_error()
    assert files_in(tmp_path / "out") == []
