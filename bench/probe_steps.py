"""``relief`` run in this process with each step's seconds and peak resident memory recorded.

``python bench/probe_steps.py OUT.json run RECIPE ...`` runs the command line as ``relief``
would, while a thread samples the process's resident set every few milliseconds; around each
step (:func:`graph.execute.run_step`) it records the resident set before it, its peak during
it and the seconds it took, and writes them with the whole run's wall clock and peak (VmHWM)
to ``OUT.json``. Used by bench/bench_panel.py; it changes nothing the command does.
"""

from __future__ import annotations

import json
import pathlib
import sys
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import graph.execute as execute  # noqa: E402


def resident() -> int:
    """This process's resident set in bytes."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096


def high_water() -> int:
    """This process's peak resident set (VmHWM) in bytes."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return 0


def main(argv: list[str]) -> int:
    out, args = pathlib.Path(argv[0]), argv[1:]
    current = [[0]]  # the running step's peak: a new list each step, so that a sample taken
    steps = []       # during one step never lands in the next one's

    def sample():
        while True:
            slot = current[0]
            slot[0] = max(slot[0], resident())
            time.sleep(0.003)

    threading.Thread(target=sample, daemon=True).start()
    plain = execute.run_step

    def run_step(step, inputs, ctx):
        before = resident()
        slot = current[0] = [before]
        t0 = time.perf_counter()
        result = plain(step, inputs, ctx)
        took = time.perf_counter() - t0
        time.sleep(0.01)  # one more sample
        steps.append({"id": step.id, "type": step.spec.type, "seconds": took,
                      "rss_before": before, "rss_peak": max(slot[0], resident())})
        return result

    execute.run_step = run_step
    import cli

    t0 = time.perf_counter()
    try:
        code = cli.main(args)
    except SystemExit as exc:
        code = exc.code
    wall = time.perf_counter() - t0
    out.write_text(json.dumps({"exit": code, "wall": wall, "peak": high_water(),
                               "steps": steps}))
    return int(code or 0)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
