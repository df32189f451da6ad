"""One run, start to end: plan -> execution -> outputs -> report.

:func:`run_plan` executes a plan (made by :func:`graph.plan.prepare`) against a store and
writes the outputs, the report and any extras in one all-or-nothing step; the report is built
whatever happens. Data flows one way; each stage only reads what the previous one produced.
"""

from __future__ import annotations

import json
import pathlib
import time
from dataclasses import dataclass, field

from .cache.base import Store
from .context import Context
from .errors import SettingError, UserError
from .execute import Execution, NodeFailed, NodeResult, execute
from .outputs import write_outputs
from .plan import Plan
from .report import build_report, write_report


def _display_params(plan: Plan) -> dict:
    """Resolved params for metadata: paths relative to the recipe's folder where they are
    inside it, so that the bytes written do not depend on where the project is checked out."""
    folder = plan.recipe.folder
    out = {}
    for step in plan.steps:
        vals = {}
        for decl in step.spec.params:
            v = step.params[decl.name]
            if decl.kind == "path" and v is not None:
                p = pathlib.Path(v).resolve()
                try:
                    v = p.relative_to(folder).as_posix()
                except ValueError:
                    v = p.name
            vals[decl.name] = v
        out[step.id] = {"type": step.spec.type, "params": vals}
    return out


@dataclass
class RunOutcome:
    """What :func:`run_plan` gives: the report, the execution (None if it never started), the
    error of a failed run and the warnings."""

    report: dict
    execution: Execution | None = None
    error: BaseException | None = None
    warnings: list = field(default_factory=list)


def run_plan(plan: Plan, store: Store, ctx: Context, out_dir, *, on_start=None, on_done=None,
             report_path=None, extras=()) -> RunOutcome:
    """Execute and write outputs (no output file when ``out_dir`` is None); the report is
    built (and written) whatever happens.

    On success the report and ``extras`` (``(path, write(tmp, outputs))`` pairs, such as the
    contact sheet) are written in the same all-or-nothing step as the outputs; a failed run
    writes only its report."""
    ex = None
    report_written = False
    outputs = {}
    error = None
    failure: BaseException | None = None
    partial: dict = {}
    timing: dict = {}
    try:
        def done(step, result, values):
            partial[step.id] = result
            if on_done:
                on_done(step, result, values)

        t0 = time.perf_counter()
        ex = execute(plan, store, ctx, on_start=on_start, on_done=done)
        timing["execute"] = time.perf_counter() - t0
        params = _display_params(plan)
        meta = {"relief:recipe": plan.recipe.name, "relief:recipe_sha256": plan.recipe.sha256,
                "relief:params": json.dumps(params, sort_keys=True)}
        t0 = time.perf_counter()
        from .targets import refuse_overwriting_read_files

        refuse_overwriting_read_files(plan, out_dir, [report_path] + [p for p, _ in extras],
                                      ex.files_read)
        files = list(extras)
        if report_path:
            def write_success_report(tmp, outs):
                timing["outputs"] = time.perf_counter() - t0
                write_report(build_report(
                    recipe_path=plan.recipe.file, name=plan.recipe.name,
                    results=dict(ex.results), outputs=outs, error=None,
                    warnings=ctx.warnings, order=list(plan.recipe.nodes), timing=timing), tmp)
            files.append((report_path, write_success_report))
        outputs = write_outputs(plan.outputs if out_dir is not None else [], ex.outputs,
                                out_dir if out_dir is not None else ".", meta, ex.keys,
                                extras=files,
                                fingerprint=store.code_fingerprint)
        report_written = bool(report_path)
        timing["outputs"] = time.perf_counter() - t0
    except UserError as exc:
        failure = exc
        error = {"message": str(exc), "node": exc.node}
    except NodeFailed as exc:
        failure = exc
        error = {"message": str(exc), "node": exc.node}
    except Exception as exc:  # noqa: BLE001 - reported, then re-raised by the caller
        failure = exc
        error = {"message": f"{type(exc).__name__}: {exc}", "node": None}
    results = dict(ex.results) if ex else _partial_results(plan, partial, error)
    report = build_report(recipe_path=plan.recipe.file, name=plan.recipe.name, results=results,
                          outputs=outputs, error=error, warnings=ctx.warnings,
                          order=list(plan.recipe.nodes), timing=timing)
    if report_path and not report_written:
        try:
            write_report(report, report_path)
        except OSError as exc:
            raise SettingError(f"cannot write the report {report_path} ({exc.strerror or exc})",
                               field="--report") from None
    return RunOutcome(report=report, execution=ex, error=failure, warnings=list(ctx.warnings))


def _partial_results(plan: Plan, done: dict, error: dict | None) -> dict:
    results = {}
    failed = error.get("node") if error else None
    for step in plan.steps:
        if step.id in done:
            results[step.id] = done[step.id]
        elif step.id == failed:
            results[step.id] = NodeResult(step.id, step.spec.type, "skipped", failed=True)
        else:
            results[step.id] = NodeResult(step.id, step.spec.type, "skipped")
    for nid in plan.skipped:
        results[nid] = NodeResult(nid, plan.recipe.nodes[nid].type, "skipped")
    return {nid: results[nid] for nid in plan.recipe.nodes if nid in results}
