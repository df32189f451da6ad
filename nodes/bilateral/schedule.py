"""The bilateral filter's threads: whole jobs, each run by whichever thread is free.

The filter runs on :func:`worker_count` threads (two where there are two cores): the calling
thread and those of a pool. :func:`run_tasks` runs a list of tasks, each waiting for some
earlier ones: a free thread takes the first task that is ready, so the blurs of the next
rounds go on while a round is contracted (``evaluate``), and no thread waits at the end of a
round for another's last blur. :func:`share` does the same for jobs that wait for none,
:func:`by_rows` runs elementwise work on two halves of the rows at once (nodes/halves.py).

Every job is computed whole by one thread, and the index of that thread selects only its
scratch buffers: what a job computes does not depend on the thread, so one thread or two give
the same bytes.
"""

from __future__ import annotations

import os
import threading

from ..halves import in_halves


def worker_count() -> int:
    """Threads for the filter: two where there are two cores (each blur and each block of the
    contraction is computed whole by one thread, so the result is the same with one)."""
    return 2 if (os.cpu_count() or 1) >= 2 else 1


def share(pool, jobs, workers):
    """Run the callables ``jobs`` in their order, each whole by whichever of the ``workers``
    threads is free (this one included); a job gets the index of its thread (for its scratch
    buffers). What a job computes does not depend on the thread that runs it. (``run_tasks``
    with no task waiting for another.)"""
    run_tasks(pool, [(job, ()) for job in jobs], workers)


def run_tasks(pool, tasks, workers) -> None:
    """Run ``tasks``, [(job, indices of the earlier tasks it waits for)], each ``job(k)`` whole
    by one of the ``workers`` threads (this one included; k is the thread's index, for its
    scratch buffers): a free thread takes the first task of the list that is ready. The first
    error stops further tasks from starting and is raised here once the running ones are
    done. What a task computes does not depend on the thread that runs it."""
    cond = threading.Condition()
    started, done, failed = [False] * len(tasks), [False] * len(tasks), []
    first = [0]  # every task before it has started

    def work(k):
        while True:
            with cond:
                while True:
                    while first[0] < len(tasks) and started[first[0]]:
                        first[0] += 1
                    if failed or first[0] == len(tasks):
                        return
                    i = next((i for i in range(first[0], len(tasks)) if not started[i]
                              and all(done[a] for a in tasks[i][1])), None)
                    if i is not None:
                        break
                    cond.wait()
                started[i] = True
            try:
                tasks[i][0](k)
            except BaseException as exc:  # noqa: BLE001 - raised in the calling thread
                with cond:
                    failed.append(exc)
                    cond.notify_all()
                return
            with cond:
                done[i] = True
                cond.notify_all()

    futures = [pool.submit(work, k) for k in range(1, workers)]
    try:
        work(0)
    finally:
        for f in futures:
            f.result()  # work() raises nothing
    if failed:
        raise failed[0]


def by_rows(h: int, job) -> None:
    """job(r0, r1) on the rows [r0, r1) of a picture of h rows, in two halves at once where
    there are two cores (elementwise work: the rows' floats do not depend on it)."""
    in_halves(h, job, least=64)
