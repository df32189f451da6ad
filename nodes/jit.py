"""numba kernels that cost nothing until they are called.

``@njit(...)`` here takes numba's options but imports numba, and compiles (or loads from numba's
on-disk cache), only when the kernel is first called. So importing a node module, as the command
line does for every module, imports no numba, and a run loads only the kernels its plan calls.

Kernels may call other kernels and use :data:`prange`: on first call every lazy kernel (and the
``prange`` placeholder) found among the calling kernel's module globals is replaced there by the
real numba object, before numba resolves those globals.
"""

from __future__ import annotations

import functools
import threading

_LOCK = threading.RLock()
KERNELS: list["LazyKernel"] = []  # every lazy kernel declared, in declaration order


class _PRange:
    """Stands for ``numba.prange`` until the module's kernels are compiled."""

    def __call__(self, *args):
        return range(*args)


prange = _PRange()


class LazyKernel:
    """A function to be compiled by ``numba.njit(**options)`` on first call."""

    def __init__(self, func, options: dict):
        self.py_func = func
        self.options = options
        self._compiled = None
        self._ready = False
        functools.update_wrapper(self, func)
        KERNELS.append(self)

    @property
    def compiled(self):
        """The numba dispatcher (numba is imported here, not before)."""
        if self._ready:
            return self._compiled
        with _LOCK:  # re-entrant: binding one kernel's globals may create the others
            if self._compiled is None:
                import numba

                self._compiled = numba.njit(**self.options)(self.py_func)
                _bind(self.py_func.__globals__, numba)
                self._ready = True
            return self._compiled

    def __call__(self, *args):
        return self.compiled(*args)


def _bind(namespace: dict, numba):
    """Replace lazy kernels and the prange placeholder in a module's globals by numba's own."""
    for name, value in list(namespace.items()):
        if isinstance(value, LazyKernel):
            namespace[name] = value.compiled
        elif value is prange:
            namespace[name] = numba.prange


def threads() -> int:
    """numba's thread count (numba is imported here): one band of rows each for the parallel
    kernels whose results do not depend on how a grid is cut."""
    import numba

    return max(int(numba.get_num_threads()), 1)


def njit(*args, **options):
    """``numba.njit`` with the same options, deferred to the kernel's first call."""
    if len(args) == 1 and callable(args[0]) and not options:
        return LazyKernel(args[0], {})
    return lambda func: LazyKernel(func, options)
