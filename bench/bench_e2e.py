"""End to end at 1024 px from a real scan: render -> split -> tune -> edit -> compose ->
gradient -> solve -> mesh -> preview, cold, warm and after a late change of lambda."""

from __future__ import annotations

import pathlib
import statistics
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import SHARED_DATA, run_recipe, table, write_section  # noqa: E402
from graph.cache import DiskStore  # noqa: E402

MESH = SHARED_DATA / "meshes" / "lionstatue.obj"
SIZE = 1024

RECIPE = f"""
version: 1
name: e2e
nodes:
  scan: {{type: render_mesh, params: {{path: "{MESH}", size: {SIZE}, yaw: 30}}}}
  split: {{type: bilateral_split, in: {{normals: scan.normals}}, params: {{sigma_c: 8}}}}
  tune: {{type: tune_detail, in: {{detail: split.detail}}, params: {{beta: 1.0, gamma: 0.6}}}}
  body: {{type: edit_region, in: {{normals: split.base, mask: scan.mask}},
          params: {{op: flatten, strength: 0.5}}}}
  merged: {{type: compose, in: {{detail: tune, base: body}}}}
  grad: {{type: gradient, in: {{normals: merged}}, params: {{alpha: 1.0}}}}
  relief: {{type: solve, in: {{gradient: grad, mask: scan.mask}}, params: {{lambda: 0.05}}}}
  solid: {{type: mesh, in: {{height: relief, mask: scan.mask}}, params: {{width_mm: 120}}}}
  look: {{type: shade, in: {{height: relief}}}}
outputs:
  relief.stl: solid
  preview.png: look
  height.exr: relief
"""
LATE = ("relief", "solid", "look")


def main():
    if not MESH.is_file():
        write_section("e2e", "End to end", f"skipped: {MESH} is absent")
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        (folder / "recipe.yaml").write_text(RECIPE)
        triples = []
        for i in range(3):
            store = DiskStore(folder / f"cache{i}")
            cold = run_recipe(folder, store)
            warm = run_recipe(folder, store)
            late = run_recipe(folder, store, [f"relief.lambda={0.1 + 0.05 * i}"])
            recomputed = sorted(n for n, r in late[0]["nodes"].items()
                                if r["status"] == "computed")
            assert recomputed == sorted(LATE), recomputed
            assert {r["status"] for r in warm[0]["nodes"].values()} == {"cached"}
            triples.append((cold, warm, late))

    def node_total(rep, only=None):
        return sum(r["seconds"] for n, r in rep["nodes"].items() if only is None or n in only)

    med = statistics.median
    cold_nodes = med(node_total(c[0]) for c, _, _ in triples)
    cold_wall = med(c[1] for c, _, _ in triples)
    warm_nodes = med(node_total(w[0]) for _, w, _ in triples)
    warm_wall = med(w[1] for _, w, _ in triples)
    late_nodes = med(node_total(lt[0], LATE) for _, _, lt in triples)
    late_wall = med(lt[1] for _, _, lt in triples)
    late_cold = med(node_total(c[0], LATE) for c, _, _ in triples)
    outs = {k: med(t[i][0]["seconds"].get("outputs", 0.0) for t in triples)
            for i, k in enumerate(("cold", "warm", "late"))}
    rows = [["cold", cold_nodes, cold_wall, "1.00", "baseline"],
            ["warm (all cached)", warm_nodes, warm_wall, f"{warm_wall / cold_wall:.3f}",
             "<= 0.05"],
            ["late lambda change", late_nodes, late_wall, f"{late_wall / cold_wall:.3f}",
             "only solve, mesh, shade recompute"]]
    per_node = []
    first_cold = triples[len(triples) // 2][0][0]
    for nid, r in first_cold["nodes"].items():
        secs = med(c[0]["nodes"][nid]["seconds"] for c, _, _ in triples)
        per_node.append([nid, r["type"], secs, f"{secs / cold_nodes:.1%}"])
    body = (f"{MESH.name} (63k faces) at {SIZE} px; medians of 3 cold/warm/late triples, each on "
            f"a fresh cache. The late change recomputes {', '.join(LATE)} at "
            f"{late_nodes / late_cold:.2f}x their cold node time. Node seconds include each "
            "node's cache write. The rest of the wall time is writing the outputs: "
            f"{outs['cold']:.2f} s cold, {outs['warm']:.3f} s warm (unchanged outputs are kept), "
            f"{outs['late']:.2f} s after the late change, most of it the full-resolution STL "
            "(2.4 million triangles, about 115 MB; `simplify_mm` makes it a few MB).\n\n"
            + table(["run", "node seconds", "wall seconds", "of cold wall", "goal"], rows)
            + "\n\nCold run, per node:\n\n"
            + table(["node", "type", "seconds", "share"], per_node))
    write_section("e2e", "End to end: a real scan to a printable relief at 1024 px", body)


if __name__ == "__main__":
    main()
