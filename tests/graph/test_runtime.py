"""graph.runtime: glibc keeps freed blocks for reuse when a command starts."""

import ctypes
import os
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


class _Glibc:
    """A C library that takes mallopt's settings, or refuses them (returns 0) once it has
    taken ``refuse`` of them."""

    def __init__(self, refuse=None):
        self.calls, self.refuse = [], refuse
        self.mallopt = _Function(self._mallopt)  # a C function: argtypes and restype are set

    def gnu_get_libc_version(self):
        return b"2.36"

    def _mallopt(self, param, value):
        self.calls.append((param, value))
        return 0 if self.refuse is not None and len(self.calls) > self.refuse else 1


class _Function:
    def __init__(self, call):
        self.call = call

    def __call__(self, *args):
        return self.call(*args)


def _fresh(monkeypatch, glibc, platform="linux"):
    monkeypatch.setattr(runtime, "_applied", None)
    monkeypatch.setenv("RELIEF_KEEP_MEMORY", "1")
    monkeypatch.setattr(runtime, "_no_huge_pages", lambda: None)
    monkeypatch.setattr(runtime.sys, "platform", platform)
    monkeypatch.setattr(runtime.ctypes, "CDLL", lambda name: glibc)
    return glibc


def test_glibc_is_asked_for_a_32_mib_mmap_threshold_and_a_2_gib_trim_threshold(monkeypatch):
    glibc = _fresh(monkeypatch, _Glibc())
    assert runtime.keep_freed_memory() is True
    # malloc.h: M_MMAP_THRESHOLD is -3, M_TRIM_THRESHOLD is -1
    assert glibc.calls == [(-3, 32 * 1024 * 1024), (-1, 2**31 - 1)]
    assert glibc.mallopt.argtypes == [ctypes.c_int, ctypes.c_int]
    assert glibc.mallopt.restype is ctypes.c_int
    assert runtime.keep_freed_memory() is True and len(glibc.calls) == 2  # once


@pytest.mark.parametrize("refuse", [0, 1])
def test_a_setting_glibc_refuses_makes_it_say_false(monkeypatch, refuse):
    glibc = _fresh(monkeypatch, _Glibc(refuse=refuse))
    assert runtime.keep_freed_memory() is False
    assert runtime.keep_freed_memory() is False


def test_off_the_linux_kernel_glibc_is_not_asked(monkeypatch):
    glibc = _fresh(monkeypatch, _Glibc(), platform="darwin")
    assert runtime.keep_freed_memory() is False and glibc.calls == []


def test_relief_keep_memory_0_leaves_everything_as_it_was(monkeypatch):
    glibc = _fresh(monkeypatch, _Glibc())
    advised = []
    monkeypatch.setattr(runtime, "_no_huge_pages", lambda: advised.append(1))
    monkeypatch.setenv("RELIEF_KEEP_MEMORY", "0")
    assert runtime.keep_freed_memory() is False
    assert runtime.keep_freed_memory() is False  # decided once, the same way
    assert glibc.calls == [] and advised == []


def test_numpy_already_loaded_is_told_to_stop_asking_for_huge_pages():
    from numpy._core.multiarray import _set_madvise_hugepage

    before = _set_madvise_hugepage(True)
    try:
        runtime._no_huge_pages()
        assert _set_madvise_hugepage(before) is False
    finally:
        _set_madvise_hugepage(before)


def test_numpy_not_yet_loaded_reads_the_switch_from_the_environment(monkeypatch):
    monkeypatch.delitem(sys.modules, "numpy")
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    runtime._no_huge_pages()
    assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "0"
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")  # the user's own choice is kept
    runtime._no_huge_pages()
    assert os.environ["NUMPY_MADVISE_HUGEPAGE"] == "1"
