"""Work buffers lent between calls (nodes/scratch.py)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from nodes.scratch import WorkBuffers


def test_a_buffer_given_back_is_lent_again_for_a_size_it_holds():
    pool = WorkBuffers()
    lent = []
    a = pool.take((3, 1000), np.float32, lent)
    assert a.shape == (3, 1000) and a.dtype == np.float32 and len(lent) == 1
    a[:] = 1.0
    pool.give(lent)
    assert lent == [] and pool.held() == 12000
    again = []
    b = pool.take((2, 500), np.float64, again)  # 8000 bytes: fits in the 12000
    assert np.shares_memory(a, b) and b.shape == (2, 500) and b.dtype == np.float64
    assert pool.made == 12000
    c = pool.take(10, np.float32, again)  # nothing free: a new one
    assert not np.shares_memory(b, c) and pool.made == 12040


def test_the_smallest_buffer_that_fits_is_lent():
    pool = WorkBuffers()
    lent = []
    big = pool.take(1000, np.uint8, lent)
    small = pool.take(100, np.uint8, lent)
    pool.give(lent)
    got = pool.take(50, np.uint8, lent)
    assert np.shares_memory(got, small) and not np.shares_memory(got, big)


def test_a_lent_buffer_is_not_lent_twice():
    pool = WorkBuffers()
    first, second = [], []
    a = pool.take(100, np.uint8, first)
    pool.give(first)
    b = pool.take(100, np.uint8, second)
    c = pool.take(100, np.uint8, second)
    assert np.shares_memory(a, b) and not np.shares_memory(b, c)


def test_what_it_holds_stays_within_its_limit():
    pool = WorkBuffers(limit=1000)
    lent = []
    for n in (600, 300, 200):
        pool.take(n, np.uint8, lent)
    pool.give(lent)
    # the largest goes first: 300 + 200 are kept
    assert pool.held() == 500
    pool.clear()
    assert pool.held() == 0


def test_threads_get_disjoint_buffers():
    pool = WorkBuffers()
    seen, lock, errors = [], threading.Lock(), []

    def work(k):
        for _ in range(200):
            lent = []
            a = pool.take(64, np.int64, lent)
            a[:] = k
            with lock:
                seen.append(a.ctypes.data)
            if not (a == k).all():
                errors.append(k)
            pool.give(lent)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    # at most one buffer per thread was ever made
    assert pool.made <= 4 * 64 * 8


@pytest.mark.parametrize("disc", [False, True])
def test_a_filter_again_touches_no_new_buffer_and_gives_the_same_bytes(disc, monkeypatch):
    """The second filter of a picture the same size is made entirely in lent buffers (by
    bands on two discs far apart, on the whole picture else)."""
    from nodes.bilateral import bilateral_filter, evaluate
    from nodes.scratch import BUFFERS

    rng = np.random.default_rng(3)
    n = np.dstack([rng.normal(0, 0.3, (300, 200)), rng.normal(0, 0.3, (300, 200)),
                   np.ones((300, 200))]).astype(np.float32)
    yy, xx = np.mgrid[:300, :200]
    two_discs = (((yy - 60) ** 2 + (xx - 50) ** 2 < 45 ** 2)
                 | ((yy - 240) ** 2 + (xx - 150) ** 2 < 45 ** 2))
    n[~two_discs if disc else (yy < 20)] = 0.0
    pays = []
    real = evaluate.bands_pay
    monkeypatch.setattr(evaluate, "bands_pay", lambda *a: pays.append(real(*a)) or pays[-1])
    first = bilateral_filter(n, 6.0, 0.9)
    made = BUFFERS.made
    second = bilateral_filter(n, 6.0, 0.9)
    assert pays == [disc, disc]
    assert BUFFERS.made == made and BUFFERS.held() > 0
    assert first.tobytes() == second.tobytes()


def test_by_default_at_most_512_mib_are_held():
    """The default bound: a buffer of 512 MiB is kept for the next call, one a byte larger is
    let go (np.empty maps such buffers without touching their pages: nothing is written)."""
    pool = WorkBuffers()
    lent = []
    pool.take(512 << 20, np.uint8, lent)
    pool.give(lent)
    assert pool.held() == 512 << 20
    pool.clear()
    pool.take((512 << 20) + 1, np.uint8, lent)
    pool.give(lent)
    assert pool.held() == 0
    # the bound is on what is held in all: two halves and a byte too many drop the larger
    pool.take(256 << 20, np.uint8, lent)
    pool.take((256 << 20) + 1, np.uint8, lent)
    pool.give(lent)
    assert pool.held() == 256 << 20
