"""Many runs of one recipe: parameter grids (cartesian products) and batches over files.

- :func:`parse_grid` / :func:`parse_over` read ``ID.PARAM=V1,V2,...`` (values are YAML, split
  on top-level commas only) and ``ID.PARAM=GLOB``; each is one axis of cases.
- :func:`expand` makes the cases (the first axis outermost), each with its overrides and a
  folder name made of its params or its file.
- :func:`run_case` runs one case through :func:`graph.api.run` (planned by
  :func:`graph.plan.prepare`, as the command line validated it) and returns a plain record; it
  is what a worker executes, in this process, in a local process pool (:func:`run_local`) or
  on a Dask cluster (:func:`run_dask`).
- :func:`write_index` writes ``index.json`` and ``index.csv``.

Cases share upstream work through the cache folder: every case wraps the disk store in an
:class:`~graph.cache.inflight.InflightStore`, so an entry another case is computing is waited
for and read, not computed again.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
import pathlib
import re
import time
import traceback
from dataclasses import dataclass, field

from .errors import OverrideError, RecipeSyntaxError, UserError
from .files import GlobTooLarge, bounded_glob
from .recipe import ID_RE, load_yaml

MAX_CASES = 10_000
INDEX_FILES = ("index.json", "index.csv")  # what a sweep writes in --out besides the cases
MAX_WORKERS = 64  # worker processes one sweep starts at the most
#: memory one worker is given room for: a fresh one is about 45 MB, one running a case of a
#: shipped recipe at 512 px a few hundred
WORKER_BYTES = 512 << 20
MAX_RETRIES = 2  # a case whose worker died is run again at most this many times


@dataclass
class Axis:
    """One dimension of the cases: a grid param (``kind`` grid) or a file param (over)."""

    node: str
    param: str
    kind: str  # "grid" | "over"
    values: list
    labels: list  # short text of each value, for folder names and the contact sheet

    @property
    def name(self) -> str:
        return f"{self.node}.{self.param}"


@dataclass
class Case:
    index: int  # 1-based
    folder: str
    params: dict  # "id.param" -> value
    coords: tuple  # index along each axis
    labels: tuple  # label along each axis


def split_top(text: str) -> list[str]:
    """Split on commas outside brackets, braces and quotes: ``[0,0,64,64],[10,10,64,64]`` is
    two values."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def _lhs(text: str, flag: str) -> tuple[str, str, str]:
    if "=" not in text:
        raise OverrideError(f"{flag} {text[:80]!r}: expected ID.PARAM=...", field=flag)
    lhs, rhs = text.split("=", 1)
    parts = lhs.strip().split(".")
    if len(parts) != 2 or not ID_RE.match(parts[0]) or not parts[1]:
        raise OverrideError(f"{flag} {text[:80]!r}: expected ID.PARAM=...", field=flag)
    return parts[0], parts[1], rhs


def parse_grid(text: str) -> Axis:
    """``ID.PARAM=V1,V2,...``: each value read as YAML."""
    node, param, rhs = _lhs(text, "--grid")
    pieces = [p.strip() for p in split_top(rhs)]
    if not rhs.strip() or any(not p for p in pieces):
        raise OverrideError(f"--grid {text[:80]!r}: an empty value (values are separated by "
                            "commas outside brackets)", field="--grid")
    values = []
    for p in pieces:
        try:
            values.append(load_yaml(p, "--grid"))
        except RecipeSyntaxError as exc:
            raise OverrideError(f"--grid {node}.{param}: value {p[:40]!r} is not valid YAML "
                                f"({exc.message})", field="--grid") from None
    return Axis(node, param, "grid", values, pieces)


def parse_over(text: str, cwd: pathlib.Path | None = None) -> Axis:
    """``ID.PARAM=GLOB``: one value per matching file (sorted), as an absolute path."""
    node, param, pattern = _lhs(text, "--over")
    pattern = os.path.expanduser(pattern.strip())
    cwd = cwd or pathlib.Path.cwd()
    full = pattern if os.path.isabs(pattern) else str(cwd / pattern)
    try:
        files = bounded_glob(full)
    except GlobTooLarge as exc:
        raise OverrideError(f"--over {node}.{param}: the pattern {pattern[:80]!r} is too large "
                            f"({exc}); name a smaller folder or a narrower pattern",
                            field="--over") from None
    if not files:
        raise OverrideError(f"--over {node}.{param}: no file matches {pattern[:80]!r}",
                            field="--over")
    return Axis(node, param, "over", [str(pathlib.Path(f).resolve()) for f in files],
                [pathlib.Path(f).stem for f in files])


_UNSAFE = re.compile(r"[^A-Za-z0-9._,=+-]+")


def _clean(text: str) -> str:
    s = re.sub(r"[\[\]{}()\"'\s]+", "", text)
    s = _UNSAFE.sub("-", s).strip("-")
    s = re.sub(r"-{2,}", "-", s).lstrip(".")
    return s[:60] or "x"


def _over_labels(axis: Axis) -> list[str]:
    """File stems, made distinct with the parent folder's name and then a counter."""
    stems = [pathlib.Path(v).stem for v in axis.values]
    out = []
    for v, stem in zip(axis.values, stems):
        if stems.count(stem) > 1:
            stem = f"{pathlib.Path(v).parent.name}-{stem}"
        out.append(_clean(stem))
    return out


def expand(axes: list[Axis]) -> list[Case]:
    """The cartesian product of the axes, the first one outermost."""
    if not axes:
        raise OverrideError("give at least one --grid or --over", field="--grid")
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise OverrideError(f"{dup} is given twice", field="--grid")
    total = 1
    for a in axes:
        total *= len(a.values)
    if total > MAX_CASES:
        raise OverrideError(f"{total} cases is more than {MAX_CASES}", field="--grid")
    pnames = [a.param for a in axes]
    parts_of = []
    for a in axes:
        if a.kind == "over":
            parts_of.append(_over_labels(a))
        else:
            prefix = a.param if pnames.count(a.param) == 1 else a.name
            parts_of.append([_clean(f"{prefix}={lab}") for lab in a.labels])
    cases, used = [], set()
    for n, coords in enumerate(itertools.product(*[range(len(a.values)) for a in axes]), 1):
        folder = "_".join(parts_of[k][i] for k, i in enumerate(coords))
        base, k = folder, 2
        while folder.lower() in used or folder.lower() in INDEX_FILES:
            folder = f"{base}-{k}"
            k += 1
        used.add(folder.lower())
        cases.append(Case(index=n, folder=folder,
                          params={a.name: a.values[i] for a, i in zip(axes, coords)},
                          coords=tuple(coords),
                          labels=tuple(a.labels[i] for a, i in zip(axes, coords))))
    return cases


# -- one case ------------------------------------------------------------------------------

def job_for(case: Case, *, recipe, out, presets=(), sets=(), cache_dir=None,
            max_pixels=None, cwd=None) -> dict:
    """The plain description of a case that a worker runs (no live objects)."""
    return {"index": case.index, "folder": case.folder, "recipe": str(pathlib.Path(recipe)
                                                                     .resolve()),
            "out": str(pathlib.Path(out).resolve() / case.folder), "presets": list(presets),
            "sets": list(sets), "params": dict(case.params),
            "cache_dir": str(pathlib.Path(cache_dir).resolve()) if cache_dir else None,
            "max_pixels": max_pixels, "cwd": str(cwd or pathlib.Path.cwd())}


def case_overrides(sets, params: dict) -> list:
    """The overrides of one case: the sweep's ``--set`` strings, then the case's own params
    ``{"id.param": value}`` (above them). The command line validates a case with these and its
    worker runs it with them."""
    from .params import overrides

    return overrides(list(sets)) + overrides(params)


def run_case(job: dict) -> dict:
    """Run one case; never raises for the case's own failure (it is in the record)."""
    from . import api
    from .cache import DiskStore
    from .cache.inflight import InflightStore
    from .context import DEFAULT_MAX_PIXELS
    from .execute import NodeFailed

    t0 = time.perf_counter()
    record = {"status": "failed", "error": None, "error_kind": None, "outputs": {},
              "nodes": {}, "computed": 0, "cached": 0, "pid": os.getpid(),
              "warnings": []}
    store = None
    try:
        store = InflightStore(DiskStore(job["cache_dir"], warn=lambda m: None))
        res = api.run(job["recipe"], presets=job["presets"],
                      sets=case_overrides(job["sets"], job["params"]),
                      out=job["out"], store=store, check=False, quiet=True,
                      max_pixels=job.get("max_pixels") or DEFAULT_MAX_PIXELS, cwd=job["cwd"])
        rep = res.report
        record["nodes"] = {nid: {"type": n["type"], "status": n["status"], "key": n["key"],
                                 "seconds": n["seconds"]} for nid, n in rep["nodes"].items()}
        record["computed"] = res.count("computed")
        record["cached"] = res.count("cached")
        record["warnings"] = list(rep.get("warnings", []))
        record["outputs"] = {name: str(pathlib.Path(job["folder"]) / name)
                             for name in rep["outputs"]}
        if res.error is None:
            record["status"] = "ok"
        else:
            record["error"] = " ".join(str(res.error).split())
            record["error_kind"] = ("user" if isinstance(res.error, UserError) else "internal")
            if isinstance(res.error, NodeFailed):
                record["traceback"] = "".join(traceback.format_exception(res.error.original))
    except UserError as exc:
        record["error"] = " ".join(str(exc).split())
        record["error_kind"] = "user"
    except Exception as exc:  # noqa: BLE001 - a case's fault is recorded, the others go on
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["error_kind"] = "internal"
        record["traceback"] = traceback.format_exc()
    finally:
        if store is not None:
            store.release_all()
    record["seconds"] = round(time.perf_counter() - t0, 3)
    return record


# -- executors -----------------------------------------------------------------------------

def _lost(job: dict, why: str) -> dict:
    return {"status": "failed", "error": f"the worker running this case died ({why}) "
            f"{MAX_RETRIES + 1} times", "error_kind": "internal", "outputs": {}, "nodes": {},
            "computed": 0, "cached": 0, "seconds": 0.0, "warnings": []}


def parse_scheduler(text: str | None) -> str:
    """``local`` (the default), ``dask`` or a checked ``tcp://HOST:PORT``; anything else is a
    :class:`SettingError` naming ``--scheduler``."""
    from urllib.parse import urlsplit

    from .errors import SettingError, clip

    text = text or "local"
    if text in ("local", "dask"):
        return text
    why = "use local, dask or tcp://HOST:PORT"
    if text.startswith("tcp://"):
        try:
            parts = urlsplit(text)
            port = parts.port
            host = parts.hostname
        except ValueError as exc:
            why = f"{exc}; {why}"
        else:
            if host and port and not parts.path.strip("/") and not parts.query \
                    and not parts.fragment and "@" not in parts.netloc:
                return text
            why = f"a host and a port from 1 to 65535, and nothing else, are needed; {why}"
    raise SettingError(f"--scheduler {clip(repr(text), 80)}: {why}", field="--scheduler")


def available_memory() -> int | None:
    """Bytes of memory the system can still give (``MemAvailable``), or ``None`` if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def worker_count(requested: int | None, cases: int, *, warn=None, local: bool = True) -> int:
    """How many worker processes a sweep of ``cases`` starts for ``--jobs requested``
    (``None``: one per core): never more than the cases, :data:`MAX_WORKERS`, or (``local``:
    on this machine) what the available memory holds at :data:`WORKER_BYTES` each (at least
    one); ``warn(message)`` says so when fewer than asked are started. ``--jobs`` below 1 is
    refused."""
    from .errors import SettingError

    if requested is not None and requested < 1:
        raise SettingError(f"--jobs {requested}: give at least 1 (leave it out for one worker "
                           "per core)", field="--jobs")
    asked = requested or os.cpu_count() or 1
    limits = [(max(cases, 1), f"{cases} cases"), (MAX_WORKERS, "the most one sweep starts")]
    memory = available_memory() if local else None
    if memory is not None:
        limits.append((max(1, memory // WORKER_BYTES),
                       f"{memory / 2 ** 30:.1f} GiB of memory free, "
                       f"{WORKER_BYTES >> 20} MiB a worker"))
    n, why = min(limits)
    if n >= asked:
        return asked
    if warn is not None and requested is not None:
        warn(f"--jobs {requested}: {n} workers started ({why})")
    return n


def run_inline(jobs: list[dict], on_result):
    for job in jobs:
        on_result(job, run_case(job))


def _worker_main(conn):
    import signal

    from .runtime import keep_freed_memory

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt stops
    keep_freed_memory()
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        conn.send(run_case(job))


def run_local(jobs: list[dict], workers: int, on_result, *, on_retry=None):
    """A pool of ``workers`` processes (spawned). A case whose worker dies (killed, out of
    memory) is run again on a fresh worker, at most ``MAX_RETRIES`` times."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    todo = list(jobs)
    tries = {j["index"]: 0 for j in jobs}
    pool: dict = {}  # conn -> [process, job or None]

    def start():
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_worker_main, args=(child,), daemon=True,
                        name="relief-sweep-worker")
        p.start()
        child.close()
        pool[parent] = [p, None]

    try:
        for _ in range(max(1, min(workers, len(jobs)))):
            start()
        for conn, slot in pool.items():
            if todo:
                slot[1] = todo.pop(0)
                conn.send(slot[1])
        while any(slot[1] is not None for slot in pool.values()):
            sentinels = {slot[0].sentinel: conn for conn, slot in pool.items()}
            ready = wait(list(pool) + list(sentinels))
            for r in ready:
                conn = sentinels.get(r, r)
                if conn not in pool:
                    continue
                proc, job = pool[conn]
                record = None
                if r is conn:
                    try:
                        record = conn.recv()
                    except (EOFError, OSError):
                        record = None
                if record is not None:
                    pool[conn][1] = None
                    on_result(job, record)
                    if todo:
                        pool[conn][1] = todo.pop(0)
                        conn.send(pool[conn][1])
                    continue
                # the worker died
                proc.join(timeout=1)
                why = (f"signal {-proc.exitcode}" if proc.exitcode and proc.exitcode < 0
                       else f"exit code {proc.exitcode}")
                del pool[conn]
                conn.close()
                if job is not None:
                    tries[job["index"]] += 1
                    if tries[job["index"]] > MAX_RETRIES:
                        on_result(job, _lost(job, why))
                    else:
                        if on_retry:
                            on_retry(job, why)
                        todo.insert(0, job)
                if todo:
                    start()
                    conn2 = next(reversed(pool))
                    pool[conn2][1] = todo.pop(0)
                    conn2.send(pool[conn2][1])
    finally:
        for conn, (proc, _) in list(pool.items()):
            try:
                conn.send(None)
            except OSError:
                pass
        for conn, (proc, job) in list(pool.items()):
            if job is not None:  # interrupted in the middle of a case
                proc.kill()
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()


def dask_cluster(workers: int):
    """A LocalCluster of ``workers`` single-threaded processes bound to loopback only."""
    import logging

    import dask
    from distributed import LocalCluster

    # the workers run like those of the local pool: no statistical profiler sampling every
    # task's stack, and native libraries free to use their threads while one worker computes
    # the upstream work that the others wait for (Dask would pin them to one thread)
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ": {}}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            host="127.0.0.1", dashboard_address=None,
                            silence_logs=logging.ERROR)


def keep_memory_on_workers(client) -> dict:
    """The memory settings every command makes (graph/runtime.py), on each worker of a cluster
    the sweep made itself, as the local pool's workers take them; ``{worker: applied}``. The
    workers of a cluster given by address are left as their owner set them up."""
    from .runtime import keep_freed_memory

    return client.run(keep_freed_memory)


def run_dask(jobs: list[dict], on_result, *, address=None, workers: int = 2, on_retry=None):
    """Run the cases on a Dask cluster: ``address`` ``tcp://HOST:PORT`` of an existing one, or
    a LocalCluster of ``workers`` processes (loopback only) made for this sweep. The task of a
    worker that dies is rescheduled by Dask (up to its ``allowed-failures``, 3 by default)."""
    from distributed import Client, as_completed

    cluster = None
    if address is None:
        cluster = dask_cluster(workers)
        client = Client(cluster)
        keep_memory_on_workers(client)
    else:
        try:
            client = Client(address, timeout="20s")
        except (OSError, TimeoutError) as exc:
            from .errors import SettingError

            raise SettingError(f"cannot reach the Dask scheduler at {address[:80]} ({exc})",
                               field="--scheduler") from None
    try:
        futures = {}
        for job in jobs:
            fut = client.submit(run_case, job, key=f"relief-case-{job['index']}-"
                                f"{os.getpid()}-{time.time_ns()}", pure=False)
            futures[fut] = job
        try:
            for fut in as_completed(list(futures)):
                job = futures[fut]
                try:
                    record = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. the task's workers kept dying
                    record = _lost(job, f"{type(exc).__name__}: {exc}")
                on_result(job, record)
        except BaseException:
            client.cancel(list(futures), force=True)
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- the index -----------------------------------------------------------------------------

def entry(case: Case, record: dict) -> dict:
    return {"case": case.index, "folder": case.folder, "params": case.params,
            "status": record["status"], "seconds": record.get("seconds", 0.0),
            "outputs": record.get("outputs", {}), "error": record.get("error"),
            "error_kind": record.get("error_kind"), "computed": record.get("computed", 0),
            "cached": record.get("cached", 0),
            "nodes": {nid: n["status"] for nid, n in record.get("nodes", {}).items()}}


def _atomic_write(path: pathlib.Path, text: str):
    from .files import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(text)


def check_sweep_targets(out: pathlib.Path, cases: list, plans: dict, inputs, axes, *,
                        sheet=None) -> None:
    """Everything a sweep or batch writes, checked before any work (raises
    :class:`SettingError` or :class:`OutputError`): every case's folder and outputs
    (:func:`graph.targets.check_targets`), the index files (never an input of the run, never
    a special file), the contact sheet (none of those places, and no case's folder), and an
    index already in ``out`` from a sweep over other axes, which this one would overwrite."""
    from .errors import SettingError, clip
    from .targets import check_file_target, check_targets

    out = pathlib.Path(out)
    written: dict[str, str] = {}
    for case in cases:
        folder = out / case.folder
        check_targets(plans[case.index], folder, inputs=inputs)
        written[os.path.realpath(folder)] = f"the folder of case {case.index}"
        for o in plans[case.index].outputs:
            written[os.path.realpath(folder / o.name)] = f"output {clip(o.name, 60)} of case " \
                                                          f"{case.index}"
    for name in INDEX_FILES:
        check_file_target(out / name, "--out", f"the sweep's {name}", inputs)
        written[os.path.realpath(out / name)] = f"the sweep's {name}"
    if sheet:
        check_file_target(sheet, "--sheet", "the contact sheet", inputs)
        other = written.get(os.path.realpath(sheet))
        if other:
            raise SettingError(f"the contact sheet {clip(sheet, 80)} is also {other}",
                               field="--sheet")
    previous = _index_axes(out / "index.json")
    here = [{"name": a.name, "kind": a.kind, "values": a.values} for a in axes]
    if previous is not None and previous != json.loads(json.dumps(here, default=str)):
        raise SettingError(f"{clip(out, 80)} holds the index of another sweep (over "
                           f"{', '.join(clip(a.get('name', '?'), 40) for a in previous)[:120]}): "
                           "its results would be mixed with these; give another --out, or "
                           "remove that folder", field="--out")


def _index_axes(path: pathlib.Path):
    """The axes an earlier sweep's index records, or ``None`` (no index, or not ours)."""
    try:
        if not path.is_file() or path.stat().st_size > (64 << 20):
            return None
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    axes = doc.get("axes") if isinstance(doc, dict) else None
    return axes if isinstance(axes, list) and all(isinstance(a, dict) for a in axes) else None


def write_index(out: pathlib.Path, entries: list[dict], meta: dict):
    """``index.json`` (``{"cases": [...], ...meta}``) and ``index.csv``, atomically."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(meta, cases=sorted(entries, key=lambda e: e["case"]))
    _atomic_write(out / "index.json", json.dumps(doc, indent=2, default=str) + "\n")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["case", "folder", "params", "status", "seconds", "outputs", "error",
                "computed"])
    for e in doc["cases"]:
        w.writerow([e["case"], e["folder"],
                    "; ".join(f"{k}={json.dumps(v)}" for k, v in e["params"].items()),
                    e["status"], e["seconds"], "; ".join(e["outputs"].values()),
                    e["error"] or "", e["computed"]])
    _atomic_write(out / "index.csv", buf.getvalue())


@dataclass
class SweepSummary:
    entries: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        kinds = {e["error_kind"] for e in self.entries if e["status"] != "ok"}
        return 1 if "internal" in kinds else 2 if kinds else 0
