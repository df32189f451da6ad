"""The Blender extension against the command line: ``relief.make`` from the operator call to the
object in the scene, against ``relief run`` of the same recipe on the same exported model.

Two models at 1024 px: Suzanne under a Subdivision Surface modifier (about 126k faces once
evaluated: the export evaluates it) and the lion statue of ../shared/data (imported with
Blender's OBJ importer). For each, cold (an empty cache folder) and after a lambda change,
the operator (with ``wait=True``) and the command are timed in turns, on caches of their own.
Goals: the operator at most 1.3 times ``relief run`` cold, and at most ``relief run --set``'s
time after the change.

It needs Blender as a Python module (``bpy``): run it with ``.venv-blender/bin/python`` (made by
``make test-blender``). Run with another Python (``make bench``), it runs itself with
``.venv-blender``'s, or says it is skipped when there is none.
"""

from __future__ import annotations

import glob
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.common import SHARED_DATA, table, write_section  # noqa: E402

BLENDER_PYTHON = ROOT / ".venv-blender" / "bin" / "python"
RELIEF = ROOT / ".venv" / "bin" / "relief"
LION = SHARED_DATA / "meshes" / "lionstatue.obj"
SIZE = 1024
REPEAT = 5
PKG = "bl_ext.user_default.reliefgraph"


def _bpy_or_reexec():
    import importlib.util

    if importlib.util.find_spec("bpy") is not None:
        return True
    if BLENDER_PYTHON.exists() and pathlib.Path(sys.executable).resolve() != \
            BLENDER_PYTHON.resolve():
        print(f"bench_blender: running with {BLENDER_PYTHON} (Blender as a Python module)")
        raise SystemExit(subprocess.call([str(BLENDER_PYTHON), __file__] + sys.argv[1:]))
    print("bench_blender: skipped: bpy is absent (make test-blender installs it into "
          ".venv-blender); bench/RESULTS.md keeps the last section")
    return False


def _zip() -> str:
    """The extension's zip, built first if blender/ changed since (make blender-extension)."""
    if shutil.which("make"):
        subprocess.run(["make", "-s", "blender-extension"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
    return sorted(glob.glob(str(ROOT / "dist" / "reliefgraph-*.zip")))[-1]


def _front():
    import math

    from mathutils import Euler

    return tuple(Euler((math.radians(90), 0, 0)).to_quaternion())


def _scene_with(model: str):
    import bpy

    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for mesh in list(bpy.data.meshes):
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    if model == "suzanne":
        bpy.ops.mesh.primitive_monkey_add()
        obj = bpy.context.active_object
        mod = obj.modifiers.new("subdivide", "SUBSURF")
        mod.levels = 4
    else:
        bpy.ops.wm.obj_import(filepath=str(LION))
        obj = bpy.context.selected_objects[0]
        bpy.context.view_layer.objects.active = obj
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    mesh.calc_loop_triangles()
    faces = len(mesh.polygons), len(mesh.loop_triangles)
    ev.to_mesh_clear()
    return obj, faces


def _operator(cache: pathlib.Path, lam: float) -> tuple[float, dict]:
    import bpy

    os.environ["RELIEF_CACHE_DIR"] = str(cache)
    bpy.context.scene.relief.lambda_ = lam
    t0 = time.perf_counter()
    result = bpy.ops.relief.make(wait=True, view_quaternion=_front())
    wall = time.perf_counter() - t0
    assert result == {"FINISHED"}, result
    obj = [o for o in bpy.data.objects if o.name.endswith("_relief")][0]
    report = json.loads(obj["relief_report"])
    phases = {k[len("blender_"):]: v for k, v in obj["relief_seconds"].items()
              if k.startswith("blender_")}
    return wall, {"report": report, "phases": phases}


def _command(folder: pathlib.Path, cache: pathlib.Path, sets: list, lam: float | None) -> float:
    args = [str(RELIEF), "run", str(folder / "recipe.yaml")]
    for s in sets:
        args += ["--set", s]
    if lam is not None:
        args += ["--set", f"relief.lambda={lam}"]
    args += ["--out", str(folder / "out"), "--report", str(folder / "report.json")]
    env = dict(os.environ, RELIEF_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    subprocess.run(args, cwd=folder, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def run_model(model: str, tmp: pathlib.Path, mods: dict) -> list:
    import bpy

    meshes, recipe, controls, view = (mods[k] for k in ("meshes", "recipe", "controls", "view"))
    obj, (polys, tris) = _scene_with(model)
    settings = bpy.context.scene.relief
    settings.size = SIZE
    folder = tmp / f"{model}-cli"
    folder.mkdir()
    vertices, faces = meshes.evaluated_triangles(obj, bpy.context.evaluated_depsgraph_get())
    meshes.write_ply(str(folder / recipe.MESH_FILE), vertices, faces)
    (folder / "recipe.yaml").write_text(recipe.recipe_text())
    times = {k: [] for k in ("op_cold", "op_late", "cli_cold", "cli_late")}
    phases = []
    late_status = None
    for rep in range(REPEAT):
        lam0, lam1 = 0.05, 0.3 + 0.05 * rep
        values = {c.name: getattr(settings, c.name) for c in controls.CONTROLS}
        values = {k: controls.shortest_float32(v) if isinstance(v, float) else v
                  for k, v in values.items()}
        values["lambda_"] = lam0
        sets = recipe.run_sets(values, view.view_params(_front()),
                               str(folder / recipe.MESH_FILE))
        order = ("op", "cli") if rep % 2 == 0 else ("cli", "op")
        for who in order:
            cache = tmp / f"{model}-{who}-cache{rep}"
            if who == "op":
                wall, info = _operator(cache, lam0)
                times["op_cold"].append(wall)
                wall, info = _operator(cache, lam1)
                times["op_late"].append(wall)
                phases.append(info["phases"])
                late_status = {n: r["status"] for n, r in info["report"]["nodes"].items()}
            else:
                shutil.rmtree(folder / "out", ignore_errors=True)
                times["cli_cold"].append(_command(folder, cache, sets, None))
                times["cli_late"].append(_command(folder, cache, sets, lam1))
            shutil.rmtree(cache, ignore_errors=True)
        print(model, rep, {k: round(v[-1], 2) for k, v in times.items()}, flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    # the ratio of each turn's pair (timed back to back), then their median: the machine's
    # load drifts between turns more than within one
    cold = statistics.median(o / c for o, c in zip(times["op_cold"], times["cli_cold"]))
    late = statistics.median(o / c for o, c in zip(times["op_late"], times["cli_late"]))
    ph = {k: statistics.median(p[k] for p in phases) for k in phases[0]}
    assert [n for n, s in late_status.items() if s == "computed"] == ["relief", "solid"]
    name = "Suzanne, Subdivision Surface level 4" if model == "suzanne" else LION.name
    return [[name, f"{polys:,} ({tris:,} triangles)", med["cli_cold"], med["op_cold"],
             f"{cold:.2f}", med["cli_late"], med["op_late"], f"{late:.2f}",
             f"{ph['export']:.2f} / {ph['import']:.2f}"]]


def main() -> int:
    if not _bpy_or_reexec():
        return 0
    home = pathlib.Path(tempfile.mkdtemp(prefix="relief-bench-blender-"))
    os.environ["BLENDER_USER_RESOURCES"] = str(home / "blender")
    import bpy

    try:
        assert bpy.ops.extensions.package_install_files(filepath=_zip(),
                                                        repo="user_default") == {"FINISHED"}
        bpy.context.preferences.addons[PKG].preferences.relief_path = str(RELIEF)
        mods = {k: sys.modules[f"{PKG}.{k}"] for k in ("meshes", "recipe", "controls", "view")}
        rows = run_model("suzanne", home, mods)
        if LION.is_file():
            rows += run_model("lion", home, mods)
        else:
            print(f"bench_blender: {LION} is absent: the lion is left out")
    finally:
        shutil.rmtree(home, ignore_errors=True)
    body = (f"`relief.make(wait=True)` from the call to the object in the scene, against "
            f"`relief run` of the same recipe on the same exported model (its wall time as a "
            f"process), at {SIZE} px, front view; {REPEAT} turns, each timing the operator and "
            "the command (in alternating order) on caches of their own, cold (an empty cache "
            "folder) and then after `--set relief.lambda=...` (the solve and the mesh "
            "recompute). Seconds are medians over the turns; a ratio is the median of the "
            "turns' ratios. Goals: at most 1.3x `relief run` cold, at most 1.0x `relief run "
            "--set` after the change. The last column is the add-on's own work: exporting the "
            "evaluated model, and reading the solid and the height map into the scene, which "
            "starts as soon as the run's report says it succeeded (while the process still "
            "exits).\n\n"
            + table(["model", "faces", "relief run cold s", "operator cold s", "ratio (<= 1.3)",
                     "relief run --set s", "operator after change s", "ratio (<= 1.0)",
                     "export / import s"], rows))
    write_section("blender", "Blender extension: Make relief against relief run", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
