"""graph.runtime: glibc keeps freed blocks for reuse when a command starts."""

import ctypes
import subprocess
import sys
import textwrap

import pytest

from graph import runtime

GLIBC = sys.platform.startswith("linux") and hasattr(ctypes.CDLL(None), "gnu_get_libc_version")


def _run(code, env_extra=None):
    import os

    env = dict(os.environ)
    env.pop("RELIEF_KEEP_MEMORY", None)
    env.pop("NUMPY_MADVISE_HUGEPAGE", None)
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, env=env, check=True).stdout.split()


# mallinfo2 reports the heap: after a 24 MB block below the threshold is freed, the heap keeps it
# (fordblks: free bytes held by malloc) instead of returning it to the system.
PROBE = """
    import ctypes
    from graph.runtime import keep_freed_memory
    print(keep_freed_memory())
    import numpy as np
    from numpy._core.multiarray import _set_madvise_hugepage
    class Info(ctypes.Structure):
        _fields_ = [(n, ctypes.c_size_t) for n in
                    "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]
    libc = ctypes.CDLL(None)
    libc.mallinfo2.restype = Info
    print(_set_madvise_hugepage(False))  # the previous value: whether numpy asks for huge pages
    a = np.ones(3 << 20)  # 24 MiB
    held_mmap = libc.mallinfo2().hblkhd
    del a
    print(held_mmap >= (24 << 20), libc.mallinfo2().fordblks >= (24 << 20))
"""


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt only")
def test_freed_block_is_kept_for_reuse():
    applied, huge, in_mmap, kept = _run(PROBE)
    assert (applied, huge, in_mmap, kept) == ("True", "False", "False", "True")


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt only")
def test_default_returns_the_block():
    env = {"RELIEF_KEEP_MEMORY": "0", "NUMPY_MADVISE_HUGEPAGE": "1"}
    applied, huge, in_mmap, kept = _run(PROBE, env)
    # glibc's default: the first large block is its own mmap region, unmapped when freed
    assert (applied, huge, in_mmap, kept) == ("False", "True", "True", "False")


def test_numpy_loaded_first_is_switched_too():
    out = _run("""
        import numpy
        from numpy._core.multiarray import _set_madvise_hugepage
        _set_madvise_hugepage(True)
        from graph.runtime import keep_freed_memory
        keep_freed_memory()
        print(_set_madvise_hugepage(False))
    """)
    assert out == ["False"]


def test_idempotent_and_boolean():
    first = runtime.keep_freed_memory()
    assert runtime.keep_freed_memory() is first


@pytest.mark.parametrize("libc", ["missing", "not glibc"])
def test_without_glibc_nothing_is_set_and_it_says_false(monkeypatch, libc):
    monkeypatch.setattr(runtime, "_applied", None)
    monkeypatch.setenv("RELIEF_KEEP_MEMORY", "1")
    monkeypatch.setattr(runtime, "_no_huge_pages", lambda: None)

    calls = []

    def mallopt(param, value):
        calls.append((param, value))
        return 1

    class NotGlibc:  # a C library with a mallopt but without glibc's version call (musl's
        # mallopt takes the call and does nothing)
        def __getattr__(self, name):
            if name == "mallopt":
                return mallopt
            raise AttributeError(name)

    def cdll(name):
        if libc == "missing":
            raise OSError("no C library")
        return NotGlibc()

    monkeypatch.setattr(runtime.ctypes, "CDLL", cdll)
    assert runtime.keep_freed_memory() is False
    assert runtime.keep_freed_memory() is False  # decided once
    assert calls == []
