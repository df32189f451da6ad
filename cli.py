"""The ``relief`` command line (also ``python cli.py ...`` from the repository root).

Exit codes: 0 done; 2 the user's mistake (one ``error:`` line naming file, node and field; no
traceback unless ``--debug``); 1 an internal fault.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import traceback

ROOT = pathlib.Path(__file__).resolve().parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


class _Usage(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one ``error:`` line and exit code 2."""

    def error(self, message):
        raise _Usage(message)


def _say(msg: str):
    print(msg, file=sys.stderr, flush=True)


def _registry():
    from graph.registry import default_registry

    return default_registry()


def _store(args, warn):
    """The command's store: ``--no-cache`` or ``--cache-dir`` (graph.cache.open_store)."""
    from graph.cache import open_store

    return open_store(args.cache_dir, no_cache=getattr(args, "no_cache", False), warn=warn)


def _prepare(args, check_files=True, max_pixels=None):
    """The plan of the command's recipe, presets and ``--set`` (graph/plan.py: ``prepare``;
    relative paths are read from the working folder)."""
    from graph.plan import prepare

    return prepare(args.recipe, _registry(), presets=getattr(args, "preset", None) or [],
                   sets=getattr(args, "set", None) or [], check_files=check_files,
                   max_pixels=max_pixels)


def _out_dir(args, plan) -> pathlib.Path:
    return pathlib.Path(args.out) if args.out else pathlib.Path("out") / plan.recipe.name


# -- commands ------------------------------------------------------------------------------

def cmd_run(args) -> int:
    from graph.context import Context
    from graph.runner import run_plan

    from graph.targets import check_file_target, check_targets

    quiet = args.quiet
    ctx = Context(quiet=quiet, max_pixels=args.max_pixels,
                  on_warning=lambda msg: _say(f"warning: {msg}"))
    if args.report:  # before anything, so that even a failure report cannot replace the recipe
        check_file_target(args.report, "--report", "the report", [pathlib.Path(args.recipe)])
    try:
        store = _store(args, ctx.warn)
        plan = _prepare(args)
        out_dir = _out_dir(args, plan)
        check_targets(plan, out_dir, report=args.report, sheet=args.sheet)
    except Exception as exc:
        if args.report and getattr(exc, "field", None) != "--report":
            _failed_report(args, locals().get("plan"))
        raise
    for note in plan.resolved.warnings:
        ctx.warn(note)

    sheet_items = []
    on_done = None
    if args.sheet:
        def on_done(step, result, values):
            for port in step.spec.outputs:
                sheet_items.append((f"{step.id}.{port.name}", port.type,
                                    _small(values[port.name])))

    tty = not quiet and sys.stderr.isatty()

    def on_start(step):
        if tty:
            print(f"\r\x1b[K  {step.id} ({step.spec.type}) ...", end="", file=sys.stderr,
                  flush=True)

    extras = []
    if args.sheet:
        extras.append((args.sheet, lambda tmp, _outputs: _write_sheet(tmp, sheet_items,
                                                                      plan.recipe.name)))
    outcome = run_plan(plan, store, ctx, out_dir, on_start=on_start, on_done=on_done,
                       report_path=args.report, extras=extras)
    if tty:
        print("\r\x1b[K", end="", file=sys.stderr, flush=True)
    if outcome.error is not None:
        raise outcome.error
    if not quiet:
        _summary(outcome.report, args.verbose, sheet=args.sheet)
    return 0


def _failed_report(args, plan=None):
    """A report for a run that failed before planning completed (never over an input)."""
    from graph.errors import UserError
    from graph.report import build_report, write_report
    from graph.targets import check_file_target, input_files

    exc = sys.exc_info()[1]
    inputs = input_files(plan) if plan is not None else [pathlib.Path(args.recipe)]
    try:
        check_file_target(args.report, "--report", "the report", inputs)
    except UserError:
        return

    msg = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
    node = exc.node if isinstance(exc, UserError) else None
    try:
        write_report(build_report(recipe_path=args.recipe, name=pathlib.Path(args.recipe).stem,
                                  error={"message": msg, "node": node}), args.report)
    except OSError:
        pass


def _small(value, longest: int = 512):
    """A map subsampled to at most ``longest`` pixels a side, so that a contact sheet of a big
    run does not keep every full-size layer in memory."""
    shape = getattr(value, "shape", None)
    if shape is None or len(shape) < 2:
        return value
    step = max(1, -(-max(shape[:2]) // longest))
    return value[::step, ::step] if step > 1 else value


def _write_sheet(path, items, title):
    from nodes.imageio import write_png
    from nodes.sheet import contact_sheet

    write_png(str(path), contact_sheet(items), {"relief:recipe": title})


def _summary(report, verbose, sheet=None):
    rows = report["nodes"]
    width = max((len(n) for n in rows), default=4)
    total = 0.0
    for nid, r in rows.items():
        total += r["seconds"]
        key = f"  {r['key'][:12]}" if verbose and r.get("key") else ""
        _say(f"  {nid:<{width}}  {r['type']:<18} {r['status']:<9} {r['seconds']:8.3f} s{key}")
    counts = {}
    for r in rows.values():
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    _say("  " + ", ".join(f"{n} {s}" for s, n in counts.items()) + f"; {total:.2f} s in nodes")
    for name, o in report["outputs"].items():
        _say(f"  {'kept ' if o.get('kept') else 'wrote'} {o['path']}"
             + ("  (unchanged)" if o.get("kept") else ""))
    if sheet:
        _say(f"  wrote {sheet}  (contact sheet)")


def cmd_validate(args) -> int:
    """Every check ``run`` makes before computing, with the same flags: the recipe, params,
    presets and --set, input files (their pixel counts against --max-pixels, from their
    headers), and the --out, --report, --sheet and --cache-dir targets."""
    _store(args, lambda m: None)
    plan = _prepare(args, max_pixels=args.max_pixels)
    from graph.targets import check_targets

    check_targets(plan, _out_dir(args, plan), report=args.report, sheet=args.sheet)
    for note in plan.resolved.warnings:
        _say(f"warning: {note}")
    if not args.quiet:
        print(f"ok: {args.recipe}: {len(plan.recipe.nodes)} nodes, {len(plan.steps)} to run, "
              f"{len(plan.outputs)} outputs")
    return 0


def cmd_nodes(args) -> int:
    reg = _registry()
    desc = reg.describe()
    if args.type:
        reg.get(args.type)  # unknown type -> error with a suggestion
        desc = {args.type: desc[args.type]}
    if args.json:
        print(json.dumps(desc, indent=2, default=str))
        return 0
    if args.markdown:
        print(nodes_markdown(desc), end="")
        return 0
    for name, d in desc.items():
        ins = ", ".join(f"{p}{'?' if v['optional'] else ''}: {v['type']}"
                        for p, v in d["inputs"].items())
        outs = ", ".join(f"{p}: {t}" for p, t in d["outputs"].items())
        print(f"{name} ({ins or 'no inputs'}) -> {outs}   [version {d['version']}]")
        print(f"    {d['doc']}")
        for pname, p in d["params"].items():
            extra = f"; {p['range']}" if p.get("range") else ""
            default = "(required)" if p.get("required") else json.dumps(p["default"])
            print(f"    {pname} = {default}  ({p['kind']}{extra})  {p['doc']}")
        if args.type is None:
            print()
    return 0


def nodes_markdown(desc: dict) -> str:
    """The vocabulary as a Markdown table (the README's copy is generated by this)."""
    lines = ["| type | inputs -> outputs | params (default) | what it does |", "|---|---|---|---|"]
    for name, d in desc.items():
        ins = ", ".join(f"{p}{'?' if v['optional'] else ''}" for p, v in d["inputs"].items())
        outs = ", ".join(d["outputs"])
        params = ", ".join(
            f"{p} ({'required' if v.get('required') else json.dumps(v['default'])})"
            for p, v in d["params"].items())
        doc = d["doc"].replace("|", "/")
        lines.append(f"| {name} | {ins or '-'} -> {outs} | {params or '-'} | {doc} |")
    return "\n".join(lines) + "\n"


def cmd_presets(args) -> int:
    from graph.params import PRESET_DIR, available_presets, load_preset

    reg = _registry()
    found = available_presets([PRESET_DIR])
    if not found:
        print("no presets found")
    for name, path in found.items():
        pr = load_preset(str(path), [], pathlib.Path.cwd(), reg)
        sets = "; ".join(f"{t}: " + ", ".join(f"{k}={v}" for k, v in ps.items())
                         for t, ps in pr.params.items())
        print(f"{name}: {pr.description}")
        print(f"    {sets}")
    return 0


def cmd_graph(args) -> int:
    from graph.plan import to_dot, to_mermaid

    plan = _prepare(args, check_files=False)
    print(to_mermaid(plan) if args.format == "mermaid" else to_dot(plan), end="")
    return 0


def cmd_cache(args) -> int:
    from graph.cache import evict

    store = _store(args, lambda m: _say(f"warning: {m}"))
    if args.action == "info":
        i = evict.info(store)
        print(f"{i['path']}: {i['entries']} entries, {i['bytes']} bytes "
              f"({i['bytes'] / 2**20:.1f} MiB)")
    elif args.action == "clear":
        n = evict.clear(store)
        print(f"removed {n} entries from {store.root}")
    else:
        if args.max_bytes is None or args.max_bytes < 0:
            raise _Usage("cache prune needs --max-bytes N with N >= 0")
        removed, kept = evict.prune(store, args.max_bytes)
        print(f"removed {removed} entries; {kept} bytes kept in {store.root}")
    return 0


def cmd_studio(args) -> int:
    """A long-lived local server and a page to tune the recipe live (studio/)."""
    from graph.cache import MemoryStore
    from graph.errors import SettingError
    from graph.live import Session

    host = args.host or "127.0.0.1"
    if args.host and args.host not in ("127.0.0.1", "localhost", "::1"):
        _say(f"warning: --host {args.host}: the studio listens there instead of 127.0.0.1; "
             "if other machines reach that address, anyone with the URL and its token can "
             "change the recipe and write files in its folder")
    if not 0 <= args.port <= 65535:
        raise SettingError(f"{args.port} is not a port number (0..65535)", field="--port")
    if args.memory_mb < 0:
        raise SettingError(f"{args.memory_mb} is not a size (>= 0)", field="--memory-mb")
    store = MemoryStore(_store(args, lambda m: _say(f"warning: {m}")),
                        max_bytes=args.memory_mb << 20, write_behind=True)
    session = Session(args.recipe, _registry(), store, presets=args.preset or [],
                      sets=args.set or [], max_pixels=args.max_pixels)
    for note in session.plan.resolved.warnings:
        _say(f"warning: {note}")
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("out") / session.recipe.name
    if out_dir.exists() and not out_dir.is_dir():
        raise SettingError(f"{out_dir} is a file", field="--out")
    from studio.server import Studio, bind_socket, serve

    try:
        sock = bind_socket(host, args.port)
    except OSError as exc:
        raise SettingError(f"cannot listen on {host}:{args.port} ({exc.strerror or exc})",
                           field="--port") from None
    port = sock.getsockname()[1]
    hosts = {"127.0.0.1", "localhost", host} if host in ("127.0.0.1", "localhost") else {host}
    studio = Studio(session, out_dir=out_dir, hosts=hosts, port=port,
                    any_ip=host in ("0.0.0.0", "::"))
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/?token={studio.token}"
    print(f"relief studio: {session.recipe.file}", flush=True)
    print(f"  open {url}", flush=True)
    print("  (Ctrl+C stops it)", flush=True)
    if not args.no_browser:
        import webbrowser

        try:
            webbrowser.open(url)
        except Exception:  # noqa: BLE001 - no browser here: the URL is printed above
            pass
    try:
        serve(studio, sock, stop_after=args.stop_after)
    finally:
        session.close()
        store.close()  # results still waiting are written to the disk cache
    return 0


def cmd_views(args) -> int:
    """A contact sheet of the model seen with each of the six up axes, to find its up axis."""
    from graph.errors import SettingError
    from graph.files import atomic_path
    from graph.targets import check_file_target
    from nodes.imageio import write_png
    from nodes.mesh_io import load_mesh
    from nodes.render_mesh import axis_views
    from nodes.sheet import contact_sheet

    if not 16 <= args.size <= 2048:
        raise SettingError(f"--size {args.size} is outside 16..2048", field="--size")
    check_file_target(args.sheet, "SHEET.png", "the sheet", [pathlib.Path(args.model)])
    try:
        vertices, faces = load_mesh(args.model)
        items = axis_views(vertices, faces, size=args.size, path=args.model)
    except Exception as exc:
        from graph.errors import UserError

        if isinstance(exc, UserError):
            exc.located(file=args.model)
        raise
    with atomic_path(args.sheet) as tmp:
        write_png(str(tmp), contact_sheet(items, columns=3, thumb=args.size),
                  {"relief:model": os.path.basename(args.model)})
    auto = next(label for label, *_, note in items if note).split(": ")[1]
    print(f"wrote {args.sheet}: the six up axes of {os.path.basename(args.model)}; "
          f"up: auto picks {auto}")
    return 0


def cmd_samples(args) -> int:
    from graph.errors import SettingError, clip
    from graph.targets import check_file_target, writable_folder
    from nodes.samples import SAMPLES, write_samples

    folder = pathlib.Path(args.dir)
    if folder.exists() and not folder.is_dir():
        raise SettingError(f"{clip(folder)} is a file, not a folder", field="DIR")
    writable_folder(folder, "DIR", "the sample scenes")
    for name in SAMPLES:  # a special file where a scene goes is never replaced
        check_file_target(folder / f"{name}.obj", "DIR", "a sample scene")
    for path in write_samples(folder):
        print(path)
    return 0


def cmd_sweep(args) -> int:
    from graph.sweep import parse_grid

    axes = [parse_grid(g) for g in args.grid or []]
    if not axes:
        raise _Usage("sweep needs at least one --grid ID.PARAM=V1,V2,...")
    return _many(args, axes, "sweep")


def cmd_batch(args) -> int:
    from graph.sweep import parse_grid, parse_over

    if not args.over:
        raise _Usage("batch needs at least one --over ID.PARAM=GLOB")
    axes = [parse_over(o) for o in args.over] + [parse_grid(g) for g in args.grid or []]
    return _many(args, axes, "batch")


def _validate_cases(args, cases, grid_names, cwd):
    """Every case's recipe, presets and params checked before any work, as its worker will
    plan it (``cwd``: the folder relative paths are read from): the first mistake is the
    user's error, naming the case."""
    from graph.errors import UserError
    from graph.plan import prepare
    from graph.sweep import case_overrides

    plans = {}
    for case in cases:
        try:
            plans[case.index] = prepare(
                args.recipe, _registry(), presets=args.preset or [],
                sets=case_overrides(args.set or [], case.params), cwd=cwd,
                max_pixels=args.max_pixels)
        except UserError as exc:
            field = exc.field or ""
            name = field[len("--set "):] if field.startswith("--set ") else None
            if name in grid_names:
                exc.field = f"{grid_names[name]} {name}"
            exc.message = f"{exc.message} (case {case.index}: {case.folder})"
            raise
    return plans


def _show_ref(plan, show):
    """The (node, port, type) that ``--show`` names: an output name, ``ID`` or ``ID.PORT``."""
    from graph.errors import SettingError

    if show is None:
        if not plan.outputs:
            raise SettingError("the recipe has no outputs: say which map with --show ID",
                               field="--show")
        o = next((o for o in plan.outputs if o.type == "image"), plan.outputs[0])
        return o.source.node, o.source.port, o.type
    for o in plan.outputs:
        if o.name == show:
            return o.source.node, o.source.port, o.type
    node, _, port = show.partition(".")
    step = plan.step(node)
    if step is None:
        raise SettingError(f"--show {show[:60]!r} names neither an output nor a node this recipe "
                           "runs", field="--show")
    port = port or step.spec.outputs[0].name
    decl = step.spec.output(port)
    if decl is None:
        raise SettingError(f"--show {show[:60]!r}: node '{node}' has no output '{port}'",
                           field="--show")
    return node, port, decl.type


def _many(args, axes, what) -> int:
    """``relief sweep`` and ``relief batch``: validate every case, run them, write the index
    (and the contact sheet)."""
    import shutil
    import tempfile

    from graph import sweep
    from graph.cache import open_store
    from graph.targets import input_files

    cases = sweep.expand(axes)
    grid_names = {a.name: ("--grid" if a.kind == "grid" else "--over") for a in axes}
    cwd = pathlib.Path.cwd()
    plans = _validate_cases(args, cases, grid_names, cwd)
    first = plans[cases[0].index]
    out = pathlib.Path(args.out) if args.out else \
        pathlib.Path("out") / f"{first.recipe.name}-{what}"
    inputs = sorted({p for plan in plans.values() for p in input_files(plan)})
    # every place the cases, the index and the sheet write, checked before any work
    sweep.check_sweep_targets(out, cases, plans, inputs, axes, sheet=args.sheet)
    show = _show_ref(first, args.show) if args.sheet else None
    cache_root = open_store(args.cache_dir).root  # the folder the cases share, checked
    scheduler = sweep.parse_scheduler(args.scheduler)
    jobs_n = sweep.worker_count(args.jobs, len(cases), warn=lambda m: _say(f"warning: {m}"),
                                local=not scheduler.startswith("tcp://"))
    if getattr(args, "dry_run", False):
        for case in cases:
            print(out / case.folder)
        _say(f"{len(cases)} cases checked; nothing computed (--dry-run)")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    temp_cache = None
    if args.no_cache:  # nothing kept, but the cases still share their upstream work
        temp_cache = pathlib.Path(tempfile.mkdtemp(prefix=".relief-sweep-cache-", dir=out))
        cache_root = temp_cache
    jobs = [sweep.job_for(c, recipe=args.recipe, out=out, presets=args.preset or [],
                          sets=args.set or [], cache_dir=cache_root,
                          max_pixels=args.max_pixels, cwd=cwd) for c in cases]
    by_index = {c.index: c for c in cases}
    summary = sweep.SweepSummary()
    records: dict = {}
    meta = {"recipe": args.recipe, "name": first.recipe.name, "command": what,
            "axes": [{"name": a.name, "kind": a.kind, "values": a.values} for a in axes],
            "scheduler": scheduler, "jobs": jobs_n, "complete": False}
    quiet = args.quiet
    bar = None
    if not quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(cases), desc=what, unit="case", file=sys.stderr,
                   dynamic_ncols=True)

    def say(msg):
        if bar is not None:
            bar.write(msg, file=sys.stderr)
        else:
            _say(msg)

    def on_result(job, record):
        case = by_index[job["index"]]
        records[case.index] = record
        summary.entries.append(sweep.entry(case, record))
        sweep.write_index(out, summary.entries, meta)
        if bar is not None:
            bar.update(1)
        if record["status"] != "ok":
            say(f"failed: case {case.index} ({case.folder}): {record['error']}")
        elif not quiet:
            say(f"  ok  {case.folder}  {record['seconds']:.2f} s, {record['computed']} computed,"
                f" {record['cached']} cached")

    def on_retry(job, why):
        say(f"warning: case {job['index']} ({job['folder']}): its worker died ({why}); "
            "running it again")

    try:
        try:
            if scheduler == "local" and jobs_n == 1:
                sweep.run_inline(jobs, on_result)
            elif scheduler == "local":
                sweep.run_local(jobs, jobs_n, on_result, on_retry=on_retry)
            else:
                sweep.run_dask(jobs, on_result, workers=jobs_n,
                               address=None if scheduler == "dask" else scheduler)
        except KeyboardInterrupt:
            sweep.write_index(out, summary.entries, dict(meta, interrupted=True))
            raise
        finally:
            if bar is not None:
                bar.close()
        meta["complete"] = True
        sweep.write_index(out, summary.entries, meta)
        if args.sheet:
            _sweep_sheet(args.sheet, show, cases, axes, records, cache_root,
                         f"{first.recipe.name}: {show[0]}.{show[1]}")
    finally:
        if temp_cache is not None:
            shutil.rmtree(temp_cache, ignore_errors=True)
    if not quiet:
        ok = sum(1 for e in summary.entries if e["status"] == "ok")
        _say(f"  {len(cases)} cases: {ok} ok, {len(cases) - ok} failed; "
             f"index {out / 'index.json'}")
    if args.debug:
        for r in records.values():
            if r.get("traceback"):
                _say(r["traceback"])
    return summary.exit_code


def _sweep_sheet(path, show, cases, axes, records, cache_root, title):
    """The chosen map of every case as a table: with two axes, rows for the first and columns
    for the second; otherwise a grid of cells labelled with their case."""
    import math

    from graph.cache import DiskStore
    from graph.files import atomic_path
    from nodes.imageio import write_png
    from nodes.sheet import contact_table

    node, port, ptype = show
    store = DiskStore(cache_root)

    def cell(case, label):
        rec = records.get(case.index)
        key = ((rec or {}).get("nodes", {}).get(node) or {}).get("key")
        if rec is None or rec["status"] != "ok" or key is None:
            return (label, None, None)
        values = store.get(key, {port: ptype})
        if values is None:
            return (label, None, None)
        return (label, ptype, _small(values[port]))

    if len(axes) == 2:
        rows = [[None] * len(axes[1].values) for _ in axes[0].values]
        for c in cases:
            rows[c.coords[0]][c.coords[1]] = cell(c, c.folder)
        row_labels = [f"{axes[0].param}={lab}" if axes[0].kind == "grid" else lab
                      for lab in axes[0].labels]
        col_labels = [f"{axes[1].param}={lab}" if axes[1].kind == "grid" else lab
                      for lab in axes[1].labels]
        img = contact_table(rows, row_labels, col_labels, title=title)
    else:
        ncol = len(cases) if len(cases) <= 6 else math.ceil(math.sqrt(len(cases)))
        rows = []
        for k, c in enumerate(cases):
            if k % ncol == 0:
                rows.append([])
            rows[-1].append(cell(c, c.folder))
        img = contact_table(rows, title=title)
    with atomic_path(path) as tmp:
        write_png(str(tmp), img, {"relief:recipe": title})


# -- parsing -------------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    from graph.context import DEFAULT_MAX_PIXELS

    p = _Parser(prog="relief", description="Bas-reliefs from normal images, 3D models, depth "
                "maps and photographs, as YAML node graphs.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    # --debug is also accepted after the command (without overriding one given before it)
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    def command(name, **kw):
        return sub.add_parser(name, parents=[common], **kw)

    def cache_dir(sp):
        sp.add_argument("--cache-dir", help="cache folder (default $RELIEF_CACHE_DIR, else "
                        "$XDG_CACHE_HOME/relief, else ~/.cache/relief)")

    def run_flags(sp):
        """The flags of ``run``; ``validate`` takes them all, so that the exact command can
        be checked before it runs."""
        sp.add_argument("recipe")
        sp.add_argument("--set", action="append", metavar="ID.PARAM=VALUE",
                        help="override one param (VALUE is YAML); repeatable")
        sp.add_argument("--preset", action="append", metavar="NAME",
                        help="apply a preset; repeatable")
        sp.add_argument("--out", help="output folder (default out/<recipe name>)")
        cache_dir(sp)
        sp.add_argument("--no-cache", action="store_true",
                        help="compute everything, store nothing")
        sp.add_argument("--report", metavar="FILE", help="write the JSON run report here")
        sp.add_argument("--sheet", metavar="FILE.png", help="write a contact sheet of every map")
        sp.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS,
                        help=f"largest input image decoded (default {DEFAULT_MAX_PIXELS})")
        sp.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
        sp.add_argument("-v", "--verbose", action="store_true", help="show cache keys")

    r = command("run", help="run a recipe")
    run_flags(r)
    r.set_defaults(func=cmd_run)

    v = command("validate", help="check a recipe (and the run's flags) without computing")
    run_flags(v)
    v.set_defaults(func=cmd_validate)

    n = command("nodes", help="list the node vocabulary")
    n.add_argument("type", nargs="?")
    n.add_argument("--json", action="store_true")
    n.add_argument("--markdown", action="store_true", help="a Markdown table (as in README)")
    n.set_defaults(func=cmd_nodes)

    pr = command("presets", help="list the style presets")
    pr.set_defaults(func=cmd_presets)

    g = command("graph", help="print a recipe's graph")
    g.add_argument("recipe")
    g.add_argument("--format", choices=["mermaid", "dot"], default="mermaid")
    g.set_defaults(func=cmd_graph)

    c = command("cache", help="inspect or trim the cache")
    c.add_argument("action", choices=["info", "clear", "prune"])
    c.add_argument("--max-bytes", type=int)
    cache_dir(c)
    c.set_defaults(func=cmd_cache)

    st = command("studio", help="tune a recipe live in the browser")
    st.add_argument("recipe")
    st.add_argument("--set", action="append", metavar="ID.PARAM=VALUE",
                    help="override one param (VALUE is YAML); repeatable")
    st.add_argument("--preset", action="append", metavar="NAME", help="apply a preset; repeatable")
    st.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 = any free)")
    st.add_argument("--host", help="address to listen on (default 127.0.0.1; others warn)")
    cache_dir(st)
    st.add_argument("--out", help="output folder of export (default out/<recipe name>)")
    st.add_argument("--no-browser", action="store_true", help="only print the URL")
    st.add_argument("--memory-mb", type=int, default=1024,
                    help="results kept in memory, MiB (default 1024)")
    st.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS,
                    help=f"largest input image decoded (default {DEFAULT_MAX_PIXELS})")
    st.add_argument("--stop-after", type=float, default=None, help=argparse.SUPPRESS)
    st.set_defaults(func=cmd_studio)

    w = command("views", help="a contact sheet of a model seen with each of the six up axes")
    w.add_argument("model", help="OBJ, STL, PLY, OFF or GLB file")
    w.add_argument("sheet", metavar="SHEET.png")
    w.add_argument("--size", type=int, default=256, help="pixels per view (default 256)")
    w.set_defaults(func=cmd_views)

    def many(sp, what):
        sp.add_argument("recipe")
        sp.add_argument("--grid", action="append", metavar="ID.PARAM=V1,V2,...",
                        help="one axis of the cartesian product (values are YAML, split on "
                        "top-level commas); repeatable")
        sp.add_argument("--set", action="append", metavar="ID.PARAM=VALUE",
                        help="override one param in every case (VALUE is YAML); repeatable")
        sp.add_argument("--preset", action="append", metavar="NAME",
                        help="apply a preset to every case; repeatable")
        sp.add_argument("--out", help=f"output folder, one folder per case inside it (default "
                        f"out/<recipe name>-{what})")
        cache_dir(sp)
        sp.add_argument("--no-cache", action="store_true", help="keep nothing after the run "
                        "(the cases still share upstream work in a temporary cache)")
        sp.add_argument("--jobs", type=int, metavar="N",
                        help="worker processes, at least 1 (default: the number of cores); "
                        "never more than the cases, 64, or what free memory holds")
        sp.add_argument("--scheduler", metavar="local|dask|tcp://HOST:PORT",
                        help="local process pool (default), a Dask LocalCluster of --jobs "
                        "workers on loopback, or an existing Dask scheduler")
        sp.add_argument("--sheet", metavar="FILE.png", help="a contact sheet of one map across "
                        "the cases")
        sp.add_argument("--show", metavar="OUTPUT|ID[.PORT]", help="the map on the sheet (an "
                        "output name or a node reference; default: the first image output)")
        sp.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS,
                        help=f"largest input image decoded (default {DEFAULT_MAX_PIXELS})")
        sp.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
        sp.add_argument("--dry-run", action="store_true", help="check every case and every "
                        "place it writes, list the cases, and compute nothing")

    sw = command("sweep", help="run a recipe over a grid of params")
    many(sw, "sweep")
    sw.set_defaults(func=cmd_sweep)

    b = command("batch", help="run a recipe once per matching file")
    many(b, "batch")
    b.add_argument("--over", action="append", metavar="ID.PARAM=GLOB",
                   help="one case per file matching GLOB; repeatable (combines with --grid)")
    b.set_defaults(func=cmd_batch)

    s = command("samples", help="write the embedded sample scenes as mesh files")
    s.add_argument("dir")
    s.set_defaults(func=cmd_samples)
    return p


class _QuietNativeStderr:
    """While a command runs, what native libraries (OpenCV, OpenEXR, numba) print on file
    descriptor 2 is dropped: the command's own messages go to a duplicate of it. Only when
    ``sys.stderr`` is the process's real standard error, and not with ``--debug``."""

    def __init__(self, active: bool):
        self.saved = None
        self.stream = None
        if not active:
            return
        try:
            if sys.stderr is None or sys.stderr.fileno() != 2:
                return
        except (AttributeError, OSError, ValueError):
            return
        import io

        try:
            sys.stderr.flush()
            self.saved = os.dup(2)
            self.stream = io.TextIOWrapper(io.FileIO(os.dup(self.saved), "w"),
                                           encoding=sys.stderr.encoding,
                                           errors="backslashreplace", line_buffering=True)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 2)
            os.close(null)
            self.previous, sys.stderr = sys.stderr, self.stream
        except OSError:
            self.saved = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.saved is None:
            return
        try:
            self.stream.flush()
        except (OSError, ValueError):
            pass
        sys.stderr = self.previous
        os.dup2(self.saved, 2)
        os.close(self.saved)
        try:
            self.stream.close()
        except OSError:
            pass


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from graph.runtime import keep_freed_memory

    keep_freed_memory()  # freed arrays are reused without new page faults (graph/runtime.py)
    debug = "--debug" in argv  # before parsing: a usage mistake can be debugged too
    if debug:
        return _main(argv, debug)
    # numpy floating-point warnings and Python warnings never reach the terminal (a node that
    # meets a non-finite value says so through its result or an error), nor OpenCV's log
    import warnings

    import numpy as np

    os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")
    with warnings.catch_warnings(), np.errstate(all="ignore"), _QuietNativeStderr(True):
        warnings.simplefilter("ignore")
        return _main(argv, debug)


def _main(argv, debug) -> int:
    try:
        args = _parser().parse_args(argv)
        debug = args.debug
        return args.func(args)
    except _Usage as exc:
        _say(f"error: {exc}")
        return 2
    except KeyboardInterrupt:
        _say("error: interrupted")
        return 130
    except BrokenPipeError:  # e.g. `relief nodes | head`: the reader has gone, nothing to say
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 0
    except Exception as exc:  # noqa: BLE001 - the one place where faults become exit codes
        from graph.errors import UserError
        from graph.execute import NodeFailed

        if debug:
            traceback.print_exception(exc.original if isinstance(exc, NodeFailed) else exc)
        if isinstance(exc, UserError):
            _say(f"error: {exc}")
            return 2
        _say(f"internal error: {exc}" + ("" if debug else " (run with --debug for details)"))
        return 1


if __name__ == "__main__":
    sys.exit(main())
