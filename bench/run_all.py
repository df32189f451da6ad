"""Run every ``bench/bench_*.py`` in its own process and gather ``bench/RESULTS.md``."""

from __future__ import annotations

import datetime
import os
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from bench.common import RESULTS_DIR, machine  # noqa: E402


def main(argv: list[str]) -> int:
    only = set(argv)
    scripts = sorted(HERE.glob("bench_*.py"))
    failed = []
    for script in scripts:
        name = script.stem[len("bench_"):]
        if only and name not in only:
            continue
        print(f"== {script.name}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, str(script)], cwd=HERE.parent)
        print(f"== {script.name}: exit {rc}, {time.perf_counter() - t0:.1f} s", flush=True)
        if rc:
            failed.append(script.name)
    sections = sorted(RESULTS_DIR.glob("*.md")) if RESULTS_DIR.is_dir() else []
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = [f"# Benchmark results\n\nWritten by `make bench` on {stamp}.\n\nMachine: {machine()}.\n",
            "Every figure is a median of several runs; ratios are against a baseline timed in the "
            "same run on the same input.\n"]
    text += [s.read_text() for s in sections]
    out = HERE / "RESULTS.md"
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text("\n".join(text))
    os.replace(tmp, out)
    if failed:
        print("failed:", ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
