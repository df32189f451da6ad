"""numba kernels that cost nothing until they are called, and the tools to compile them ahead.

``@njit(...)`` here takes numba's options but imports numba, and compiles (or loads from numba's
on-disk cache), only when the kernel is first called. So importing a node module, as the command
line does for every module, imports no numba, and a run loads only the kernels its plan calls.

Kernels may call other kernels and use :data:`prange`: on first call every lazy kernel (and the
``prange`` placeholder) found among the calling kernel's module globals is replaced there by the
real numba object, before numba resolves those globals.

A kernel is compiled once per argument-type signature. :func:`signature_text` and
:func:`parse_signature` write a signature as text and read it back, so that the warm-up
(``nodes/warm.py``) can compile a listed signature in another process, without calling the
kernel, and :func:`is_cached` tells whether numba's cache already holds it. A kernel loaded
from that cache skips numba's refresh of its compiler registries (which imports SciPy's linear
algebra and every typing and lowering table): loading needs none of them, and a compilation
refreshes them itself (:func:`_load_without_refresh`).
"""

from __future__ import annotations

import functools
import importlib
import os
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
    def name(self) -> str:
        """``module.qualname``: how the warm-up's list names the kernel."""
        return f"{self.py_func.__module__}.{self.py_func.__qualname__}"

    @property
    def compiled(self):
        """The numba dispatcher (numba is imported here, not before)."""
        if self._ready:
            return self._compiled
        with _LOCK:  # re-entrant: binding one kernel's globals may create the others
            if self._compiled is None:
                numba = import_numba()
                _load_without_refresh()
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


_PATCHED = False


def _load_without_refresh():
    """Let numba load a cached kernel without first refreshing its target context.

    numba refreshes before every cache load; the first refresh imports the lowering and typing
    registries of everything numba supports (SciPy's linear algebra among them), most of a
    second. Rebuilding a cached kernel needs none of it (the code is linked already, numba's
    C helpers are installed when the target is created), and a compilation, which does need
    the registries, refreshes them in numba's compiler itself. Left unpatched when numba's
    cache does not have the expected shape."""
    global _PATCHED
    if _PATCHED:
        return
    _PATCHED = True
    from numba.core import caching
    from numba.core.runtime import rtsys

    cache = getattr(caching, "Cache", None)
    if cache is None or not hasattr(cache, "_load_overload") or not hasattr(
            cache, "_guard_against_spurious_io_errors"):
        return

    def load_overload(self, sig, target_context):
        # what loaded code links against: numba's runtime (memory) and the hashing symbols
        # (numba's C helpers and parallel launcher register themselves on their own)
        rtsys.initialize(target_context)
        import numba.cpython.hashing  # noqa: F401 - registers symbols when imported

        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    cache.load_overload = load_overload


def import_numba():
    """numba, imported with its parallel threads set to wait for work passively between
    parallel steps (``OMP_WAIT_POLICY=PASSIVE``, unless the environment says otherwise; read
    when the first parallel kernel starts the threads). Spinning threads gain a little on an
    idle machine and lose several times beside anything else that runs (the studio's browser,
    a sweep's other workers): see docs/choices.md."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import numba

    return numba


def threads() -> int:
    """numba's thread count (numba is imported here): one band of rows each for the parallel
    kernels whose results do not depend on how a grid is cut."""
    numba = import_numba()
    return max(int(numba.get_num_threads()), 1)


def njit(*args, **options):
    """``numba.njit`` with the same options, deferred to the kernel's first call."""
    if len(args) == 1 and callable(args[0]) and not options:
        return LazyKernel(args[0], {})
    return lambda func: LazyKernel(func, options)


def readonly(a):
    """A read-only view of array ``a`` (``a`` itself keeps its flags): passed to a kernel that
    only reads it, inputs from anywhere (a node's frozen input, a fresh array) then share one
    compiled version instead of one each."""
    view = a.view()
    view.flags.writeable = False
    return view


# -- signatures, for compiling ahead --------------------------------------------------------

def kernel(name: str) -> LazyKernel | None:
    """The lazy kernel called ``module.qualname`` (its module is imported), or None."""
    module = name.rsplit(".", 1)[0]
    try:
        importlib.import_module(module)
    except ImportError:
        return None
    return next((k for k in KERNELS if k.name == name), None)


def signatures(k: LazyKernel) -> list:
    """The signatures the kernel is compiled or loaded for in this process (tuples of numba
    types; none before its first call)."""
    return list(k._compiled.signatures) if k._compiled is not None else []


def signature_text(sig) -> str:
    """A signature as text that :func:`parse_signature` reads back (numba's reprs)."""
    return ", ".join(repr(t) for t in sig)


@functools.lru_cache(maxsize=1)
def _names() -> dict:
    from numba.core import types

    names = {k: v for k, v in vars(types).items() if not k.startswith("_")}
    names.update(bool=types.boolean, none=types.none,
                 omitted=lambda default: types.Omitted(default))
    return names


def parse_signature(text: str) -> tuple:
    """The tuple of numba types written by :func:`signature_text` (ValueError if it is not
    one)."""
    from numba.core import types

    try:
        value = eval(f"({text},)", {"__builtins__": {}}, _names())  # noqa: S307 - own text
    except Exception as exc:  # noqa: BLE001 - any failure means: not a signature
        raise ValueError(f"not a signature: {text!r} ({exc})") from None
    if not all(isinstance(t, types.Type) for t in value):
        raise ValueError(f"not a signature: {text!r}")
    return value


def is_cached(k: LazyKernel, sig) -> bool:
    """Whether numba's on-disk cache holds the kernel for ``sig`` (from its index file, without
    loading it); False when that cannot be told."""
    dispatcher = k.compiled
    if tuple(sig) in dispatcher.overloads:
        return True
    try:
        cache = dispatcher._cache  # third-party internals: numba's cache index
        key = cache._index_key(tuple(sig), dispatcher.targetctx.codegen())  # third-party internals
        return key in cache._cache_file._load_index()  # third-party internals
    except Exception:  # noqa: BLE001 - another numba, a cache that cannot be read
        return False


def compile_signature(k: LazyKernel, sig) -> None:
    """Compile (or load) the kernel for ``sig`` without calling it; numba saves it to its
    cache."""
    k.compiled.compile(tuple(sig))
