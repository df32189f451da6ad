"""The in-process memo of recent results."""

from __future__ import annotations

import numpy as np

from nodes.recent import Recent, digest


def test_recent_is_bounded_by_count_and_bytes():
    r = Recent(2, max_bytes=100)
    r.put("a", 1, 40)
    r.put("b", 2, 40)
    assert r.get("a") == 1  # now the most recent
    r.put("c", 3, 40)  # over the byte budget and the count: the oldest ("b") goes
    assert r.get("b") is None and r.get("a") == 1 and r.get("c") == 3
    r.put("d", 4, 101)  # larger than the budget: not kept, nothing else lost
    assert r.get("d") is None and r.get("a") == 1
    r.put("e", 5, 90)
    assert r.get("e") == 5 and r.get("a") is None and r.get("c") is None
    assert r.take("e") == 5 and r.get("e") is None and r.take("e") is None


def test_digest_tells_content_dtype_and_shape_apart():
    a = np.arange(12, dtype=np.int32).reshape(3, 4)
    assert digest(a) == digest(a.copy()) == digest(np.ascontiguousarray(a.T).T)
    b = a.copy()
    b[2, 3] += 1
    assert digest(b) != digest(a)
    assert digest(a.reshape(4, 3)) != digest(a)
    assert digest(a.astype(np.uint32)) != digest(a)


def test_a_value_exactly_the_budget_is_kept_and_clear_forgets_all():
    r = Recent(3, max_bytes=100)
    r.put("a", 1, 100)  # exactly the budget: kept, alone
    assert r.get("a") == 1
    r.put("b", 2, 10)  # together past the budget: the oldest goes
    assert r.get("a") is None and r.get("b") == 2
    r.put("c", 3, 10)
    r.clear()
    assert r.get("b") is None and r.get("c") is None and r.take("c") is None
    r.put("d", 4, 10)  # usable again after a clear
    assert r.get("d") == 4


def test_a_default_memo_keeps_the_last_two_values_of_at_most_256_mib():
    r = Recent()
    assert (r.size, r.max_bytes) == (2, 256 << 20)
    r.put("a", 1, 256 << 20)
    assert r.get("a") == 1
    r.put("b", 2, (256 << 20) + 1)  # over the budget alone: not kept
    assert r.get("b") is None and r.get("a") == 1
    for k in "cde":
        r.put(k, k, 1)
    assert [r.get(k) for k in "acde"] == [None, None, "d", "e"]


def test_putting_a_key_again_makes_it_the_most_recent_or_drops_it():
    r = Recent(2, max_bytes=100)
    r.put("a", 1, 10)
    r.put("b", 2, 10)
    r.put("a", 3, 10)  # again: now the most recent, with its new value
    r.put("c", 4, 10)  # the oldest is b
    assert r.get("b") is None and r.get("a") == 3 and r.get("c") == 4
    r.put("a", 5, 101)  # too large to keep: the old value goes too
    assert r.get("a") is None and r.get("c") == 4
