"""The Python API: run a recipe in-process and get its results back as values.

>>> from graph import api
>>> res = api.run("graphs/demo.yaml", sets={"relief.lambda": 0.5})   # doctest: +SKIP
>>> res["height.exr"].shape, res.report["ok"], res.computed            # doctest: +SKIP

``run`` does what ``relief run`` does (presets, overrides, the cache, the report) and hands back
the values of the recipe's outputs (numpy arrays; meshes as :class:`Mesh`, ``vertices`` and
``faces``) with or without writing files. The engine knows nothing about what the nodes do:
any registry of nodes can be given. ``prepare`` plans a recipe without running it (the one
path from a recipe to its plan, :func:`graph.plan.prepare`).
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field
from typing import Iterable

from .context import DEFAULT_MAX_PIXELS, Context
from .errors import UserError, quote
from .params import overrides
from .plan import Plan, prepare
from .targets import check_file_target, check_targets, input_files
from .types import Mesh

#: ``prepare`` (graph/plan.py) validates and plans a recipe without computing; ``overrides``
#: (graph/params.py) turns a mapping or strings into ``--set`` overrides.
__all__ = ["run", "prepare", "overrides", "Result", "Mesh"]


@dataclass
class Result:
    """What one :func:`run` gave.

    - ``outputs``: the recipe's outputs by name (``"height.exr"`` -> array), whether or not
      files were written;
    - ``values``: the same values and any kept ones by reference ``"node.port"``;
    - ``files``: output name -> path written (only when ``out`` was given);
    - ``report``: the run report (the JSON of ``relief run --report``);
    - ``error``: the exception of a failed run (``ok`` false), else None.

    ``result[name]`` looks up an output name, a ``"node.port"`` or a node id (its first
    output).
    """

    report: dict
    outputs: dict = field(default_factory=dict)
    values: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    error: BaseException | None = None
    plan: Plan | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def count(self, status: str) -> int:
        """How many nodes had ``status`` (``computed``, ``cached`` or ``skipped``)."""
        return sum(1 for n in self.report["nodes"].values() if n["status"] == status)

    @property
    def computed(self) -> int:
        return self.count("computed")

    def __getitem__(self, name: str):
        if name in self.outputs:
            return self.outputs[name]
        if name in self.values:
            return self.values[name]
        if self.plan is not None and name in self.plan.recipe.nodes:
            step = self.plan.step(name)
            if step is not None:
                ref = f"{name}.{step.spec.outputs[0].name}"
                if ref in self.values:
                    return self.values[ref]
        raise KeyError(f"{name!r} is neither an output nor a kept value; outputs: "
                       f"{', '.join(self.outputs) or 'none'} (keep=[...] keeps others)")



def run(recipe, *, presets: Iterable[str] = (), sets=None, out=None, cache_dir=None,
        no_cache: bool = False, store=None, max_pixels: int = DEFAULT_MAX_PIXELS,
        keep="outputs", quiet: bool = True, on_warning=None, registry=None,
        preset_search=None, cwd=None, check: bool = True, report_path=None,
        on_start=None, on_done=None) -> Result:
    """Run a recipe in this process, as ``relief run`` does, and return its values.

    Parameters
    ----------
    recipe : path of the recipe file.
    presets : preset names or paths, applied as ``--preset`` (above the recipe's params).
    sets : overrides as ``--set``: ``{"relief.lambda": 0.5}``, or ``["relief.lambda=0.5"]``.
    registry, preset_search, cwd : as :func:`graph.plan.prepare` (the node vocabulary, the
        folders of named presets, the folder relative ``--set`` paths are read from).
    out : folder to write the recipe's outputs into (default: write no file).
    cache_dir, no_cache : the cache folder (default ``$RELIEF_CACHE_DIR``, else
        ``$XDG_CACHE_HOME/relief``, else ``~/.cache/relief``), or no cache at all. ``store`` gives a store object instead.
    max_pixels : the largest image a loader decodes.
    keep : ``"outputs"`` (the recipe's outputs), ``"all"`` (every port of every node run) or
        a list of ``"node.port"`` / node ids to keep besides the outputs.
    quiet : no progress bars (default); warnings go to ``on_warning(msg)`` and the report.
    check : raise the error of a failed run (default); with False, return it in the result.
        Mistakes found before any work (the recipe, params, input files' headers, output
        targets) are raised either way.

    Returns
    -------
    Result
        ``outputs``, ``values``, ``files``, ``report`` and ``error``.
    """
    ctx = Context(quiet=quiet, max_pixels=max_pixels, on_warning=on_warning)
    if store is None:
        from .cache import open_store

        store = open_store(cache_dir, no_cache=no_cache, warn=ctx.warn)
    plan = prepare(recipe, presets=presets, sets=sets, registry=registry,
                   preset_search=preset_search, cwd=cwd, max_pixels=max_pixels)
    if out is not None:  # every place the run writes, checked before any work
        check_targets(plan, out, report=report_path)
    elif report_path is not None:
        check_file_target(report_path, "--report", "the report", input_files(plan))
    for note in plan.resolved.warnings:
        ctx.warn(note)

    wanted: set | None
    if keep == "all":
        wanted = None
    else:
        wanted = set()
        for ref in ([] if keep in (None, "outputs") else list(keep)):
            node, _, port = str(ref).partition(".")
            step = plan.step(node)
            if step is None:
                raise UserError(f"keep: {quote(ref, 80)} names no node that this run computes",
                                file=plan.recipe.file, field="keep")
            port = port or step.spec.outputs[0].name
            if step.spec.output(port) is None:
                raise UserError(f"keep: node '{node}' has no output '{port}'",
                                file=plan.recipe.file, node=node, field="keep")
            wanted.add((node, port))
    kept: dict = {}

    def done(step, result, values):
        for port in values:  # a cached value is read only when kept
            if wanted is None or (step.id, port) in wanted:
                kept[f"{step.id}.{port}"] = values[port]
        if on_done:
            on_done(step, result, values)

    from .runner import run_plan

    outcome = run_plan(plan, store, ctx, pathlib.Path(out) if out is not None else None,
                       on_start=on_start, on_done=done, report_path=report_path)
    outputs, values = {}, dict(kept)
    if outcome.execution is not None and outcome.error is None:
        for o in plan.outputs:
            value = outcome.execution.outputs[(o.source.node, o.source.port)]
            outputs[o.name] = value
            values.setdefault(o.ref, value)
    files = {name: o["path"] for name, o in outcome.report["outputs"].items()}
    res = Result(report=outcome.report, outputs=outputs, values=values, files=files,
                 error=outcome.error, plan=plan)
    if check and outcome.error is not None:
        raise outcome.error
    return res
