"""Compile every numba kernel once, so that the first real run loads compiled kernels from
numba's on-disk cache instead of compiling them (``python -m nodes.warm``; ``make`` runs it at
install).

Kernels are compiled for the argument types they are called with (dtype, dimensions, layout,
read-only or not), so they are warmed the way runs call them: every shipped recipe in
``graphs/`` runs through the engine at a small size (``size`` params set to 48), with no cache
and no output, followed by a small recipe of the solver, filter and mesh paths the shipped ones
do not take, and by the two kernels' paths that only larger pictures take (the filter's exact
sums in compiled form, the solve's row bands). Nothing is written except numba's cache.
"""

from __future__ import annotations

import math
import pathlib
import sys
import tempfile
import time

from graph.cache.base import Store

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIZE = 48

# the paths of the solver (free boundary with and without lambda, the whole image), of the
# filter (the exact sum), of the mesh (cut along the mask, simplified) and of the carve node
# that the shipped recipes may not take
EXTRA = """
version: 1
name: warm
nodes:
  scene: {type: sample, params: {name: torus, size: 48}}
  direct: {type: bilateral_split, in: {normals: scene.normals}, params: {sigma_c: 1, method: direct}}
  grad: {type: gradient, in: {normals: direct.base}}
  h: {type: h_function, in: {like: scene.mask}, params: {kind: dome, height: 2}}
  free0: {type: solve, in: {gradient: grad, mask: scene.mask}, params: {boundary: free}}
  free1: {type: solve, in: {gradient: grad, mask: scene.mask, h: h},
          params: {boundary: free, lambda: 0.3}}
  zero1: {type: solve, in: {gradient: grad, mask: scene.mask, h: h}, params: {lambda: 0.3}}
  whole0: {type: solve, in: {gradient: grad}}
  whole1: {type: solve, in: {gradient: grad}, params: {boundary: free, lambda: 0.2}}
  cut: {type: mesh, in: {height: zero1, mask: scene.mask},
        params: {crop: mask, simplify_mm: 0.05, width_mm: 20}}
  plate: {type: mesh, in: {height: whole0}, params: {width_mm: 20}}
  carved: {type: carve, in: {height: zero1, mask: scene.mask}, params: {width_mm: 20}}
  bumps: {type: height_to_normals, in: {height: free1, mask: scene.mask}}
  strokes: {type: sketch, in: {image: sample_look}}
  sample_look: {type: shade, in: {height: free0}}
  base: {type: sketch_to_base, in: {sketch: strokes}, params: {iterations: 20, work_size: 0}}
"""


def _recipes(folder: pathlib.Path):
    yield from sorted((ROOT / "graphs").glob("*.yaml"))
    extra = folder / "warm.yaml"
    extra.write_text(EXTRA)
    yield extra


def _small(path: pathlib.Path, registry) -> list[str]:
    """--set overrides that shrink every node with a ``size`` param."""
    from graph.recipe import load_recipe

    recipe = load_recipe(path)
    return [f"{nid}.size={SIZE}" for nid, node in recipe.nodes.items()
            if node.type in registry.specs and registry.get(node.type).param("size")]


class _Quiet(Store):
    """A store that keeps nothing and finds nothing."""

    def get(self, key, ports):
        return None

    def put(self, key, ports, values):
        pass


def _exact_sums():
    """The filter's exact sums in their compiled form: taken only for more than
    ``bilateral.FEW_TERMS`` terms, which no 48 px recipe reaches (a whole 48 x 48 picture of
    foreground at sigma_c 3 does)."""
    import numpy as np

    from . import bilateral

    side, sigma_c = SIZE, 3.0
    assert side * side * (2 * math.ceil(3 * sigma_c) + 1) ** 2 > bilateral.FEW_TERMS
    rng = np.random.default_rng(0)
    n = np.dstack([rng.normal(0, 0.2, (side, side)), rng.normal(0, 0.2, (side, side)),
                   np.ones((side, side))]).astype(np.float32)
    bilateral.bilateral_filter(n, sigma_c, 0.9, method="direct")


def _banded_solve():
    """The multigrid's kernels of row bands side by side: taken only on levels of at least
    ``2 * multigrid.BAND_POINTS`` active points, which no 48 px recipe reaches, so a masked
    solve of a disc large enough for bands on its two finest levels (about 0.05 s)."""
    import numpy as np

    from .solve import multigrid, screened_poisson

    side = 480
    yy, xx = np.mgrid[0:side, 0:side] - (side - 1) / 2.0
    mask = xx * xx + yy * yy < (0.47 * side) ** 2
    assert mask.sum() // 4 >= 2 * multigrid.BAND_POINTS  # level 1 has bands too
    g = np.random.default_rng(0).normal(0.0, 0.1, (side, side, 2)).astype(np.float32)
    info: dict = {}
    screened_poisson(g, mask, None, 0.05, "zero", info=info)
    assert info["iterations"] > 0


def warm(verbose: bool = True) -> int:
    """Run the recipes; returns how many failed (each is reported on stderr)."""
    from graph.context import Context  # the engine is imported only when warming
    from graph.execute import execute
    from graph.registry import default_registry
    from graph.plan import prepare

    registry = default_registry()
    failed = 0
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for path in _recipes(pathlib.Path(tmp)):
            t0 = time.perf_counter()
            try:
                plan = prepare(path, registry, sets=_small(path, registry),
                               preset_search=[ROOT / "graphs" / "presets"])
                execute(plan, _Quiet(), Context(quiet=True))
                status = "ok"
            except Exception as exc:  # noqa: BLE001 - warming is best effort; say what failed
                failed += 1
                status = f"failed ({type(exc).__name__}: {exc})"
            if verbose:
                print(f"warm: {path.name}: {status}, {time.perf_counter() - t0:.1f} s",
                      file=sys.stderr)
    for what, job in (("the filter's exact sums", _exact_sums),
                      ("the solve's row bands", _banded_solve)):
        try:
            job()
        except Exception as exc:  # noqa: BLE001 - best effort, as above
            failed += 1
            if verbose:
                print(f"warm: {what}: failed ({type(exc).__name__}: {exc})", file=sys.stderr)
    if verbose:
        print(f"warm: numba kernels compiled in {time.perf_counter() - t_all:.1f} s",
              file=sys.stderr)
    return failed


if __name__ == "__main__":
    warm()  # best effort: a recipe that fails here is reported, and compiles at its first run
