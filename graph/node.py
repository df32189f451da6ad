"""Node declarations: typed ports, documented params with defaults and ranges, a version.

A declaration is a thin wrapper around a plain function. The function receives its inputs by
port name and its params by name as keyword arguments (a param whose name is a Python keyword,
such as ``lambda``, arrives as ``lambda_``), plus ``ctx`` (a :class:`graph.context.Context`); it
takes exactly these, with no defaults (the declaration holds them; :meth:`NodeSpec.call` calls
a node function as the engine does). It returns the value of its only output, or a dict (or
tuple in declared order) of all outputs::

    @declare("subtract", version="1",
             inputs=[In("a", "normals"), In("b", "normals")],
             outputs=[Out("normals", "normals")])
    def subtract_node(a, b, ctx):
        "Deviation a (-) b."
        return ominus(a, b)
"""

from __future__ import annotations

import inspect
import keyword
import math
from dataclasses import dataclass, field
from typing import Any, Callable

from .errors import ParamError, did_you_mean, quote
from .types import ANY, TYPES


@dataclass(frozen=True)
class Port:
    name: str
    type: str
    optional: bool = False
    doc: str = ""

    def __post_init__(self):
        if self.type not in TYPES and self.type != ANY:
            raise ValueError(f"port {self.name!r}: unknown type {self.type!r}")


def In(name: str, type: str, optional: bool = False, doc: str = "") -> Port:  # noqa: N802
    return Port(name, type, optional, doc)


def Out(name: str, type: str, doc: str = "") -> Port:  # noqa: N802
    return Port(name, type, False, doc)


_KINDS = ("float", "int", "bool", "str", "choice", "path", "list")


@dataclass(frozen=True)
class Param:
    """A node parameter. ``kind`` is one of float, int, bool, str, choice, path, list.

    ``ge``/``gt``/``le``/``lt`` bound numbers (and list items); ``choices`` lists the values of a
    choice; ``length`` fixes a list's length and ``item`` its items' kind (float or int);
    ``nullable`` admits ``null``; ``required`` means there is no default. ``frac`` lets a list
    param of ``length`` 2 (a point [x, y]) or 4 (a rectangle [x, y, w, h]) also be given as a
    fraction of the picture, the one-key mapping ``{frac: [...]}`` with items in 0..1 (see
    :func:`check_frac`); the plain list keeps its own unit (pixels), so the form, never the
    values, says which unit is meant. ``max_items`` bounds the length of a list of free
    length. ``probe(path, max_pixels)``, for a path param, checks
    what a file's header tells without decoding it (``relief validate`` calls it).
    """

    name: str
    kind: str
    default: Any = None
    doc: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple = ()
    length: int | tuple[int, ...] | None = None
    item: str = "float"
    nullable: bool = False
    required: bool = False
    frac: bool = False
    probe: Callable | None = field(default=None, compare=False, repr=False)
    max_items: int = 1024

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"param {self.name!r}: unknown kind {self.kind!r}")
        if self.frac and (self.kind != "list" or self.length not in (2, 4)):
            raise ValueError(f"param {self.name!r}: frac needs a list of length 2 or 4")
        if not self.required and self.default is not None:
            self.check(self.default)  # a declaration's own default must be valid

    @property
    def pyname(self) -> str:
        return self.name + "_" if keyword.iskeyword(self.name) else self.name

    def range_text(self) -> str:
        bits = []
        for op, bound in ((">=", self.ge), (">", self.gt), ("<=", self.le), ("<", self.lt)):
            if bound is not None:
                bits.append(f"{op} {bound:g}")
        if self.choices:
            bits.append("one of " + ", ".join(map(str, self.choices)))
        return ", ".join(bits)

    def _number(self, value, kind):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"expected a number ({kind}), got {quote(value)}")
        if kind == "int":
            if isinstance(value, float) and not value.is_integer():
                raise ParamError(f"expected a whole number, got {quote(value)}")
            value = int(value)
        else:
            try:
                value = float(value)
            except OverflowError:  # an integer too large for a float
                raise ParamError(f"an integer of {len(str(abs(value)))} digits is too large "
                                 "for a number") from None
            if not math.isfinite(value):
                raise ParamError(f"expected a finite number, got {quote(value)}")
        for op, bound, ok in (
            (">=", self.ge, lambda v, b: v >= b),
            (">", self.gt, lambda v, b: v > b),
            ("<=", self.le, lambda v, b: v <= b),
            ("<", self.lt, lambda v, b: v < b),
        ):
            if bound is not None and not ok(value, bound):
                shown = quote(value) if abs(value) < 10 ** 15 else (
                    f"{value:.6g}" if isinstance(value, float)
                    else f"an integer of {len(str(abs(value)))} digits")
                raise ParamError(f"{shown} is out of range: must be {op} {bound:g}")
        return value

    def check(self, value):
        """Return ``value`` in canonical form, or raise :class:`ParamError` saying why not."""
        if value is None:
            if self.nullable or (self.kind == "path" and not self.required):
                return None
            raise ParamError("a value is required" if self.required else "null is not allowed")
        kind = self.kind
        if kind in ("float", "int"):
            value = self._number(value, kind)
            if self.choices and value not in self.choices:
                raise ParamError(f"{quote(value)} is not one of {', '.join(map(str, self.choices))}")
            return value
        if kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"expected true or false, got {quote(value)}")
            return value
        if kind in ("str", "path"):
            if not isinstance(value, str) or (kind == "path" and not value):
                raise ParamError(f"expected a {'file path' if kind == 'path' else 'string'}, "
                                 f"got {quote(value)}")
            return value
        if kind == "choice":
            if value not in self.choices:
                raise ParamError(f"{quote(value)} is not one of {', '.join(map(str, self.choices))}"
                                 + did_you_mean(value, self.choices))
            return value
        # list
        if self.frac and isinstance(value, dict):
            return check_frac(value, self.length)
        if not isinstance(value, (list, tuple)):
            raise ParamError(f"expected a list{' or {frac: [...]}' if self.frac else ''}, "
                             f"got {quote(value)}")
        lengths = (self.length,) if isinstance(self.length, int) else self.length
        if lengths is None and len(value) > self.max_items:
            raise ParamError(f"expected a list of at most {self.max_items} items, "
                             f"got {len(value)}")
        if lengths is not None and len(value) not in lengths:
            raise ParamError(f"expected a list of {' or '.join(map(str, lengths))} items, "
                             f"got {len(value)}")
        return [self._number(v, self.item) for v in value]

    def describe(self) -> dict:
        d = {"default": self.default, "doc": self.doc, "kind": self.kind}
        if self.required:
            d["required"] = True
        if self.range_text():
            d["range"] = self.range_text()
        if self.choices:
            d["choices"] = list(self.choices)
        if self.frac:
            d["frac"] = True
        return d


def check_frac(value: dict, length) -> dict:
    """The canonical form of a fraction point or rectangle ``{frac: [x, y]}`` or
    ``{frac: [x, y, w, h]}``: every item a number in 0..1, a rectangle with w, h > 0 that stays
    inside the picture (x + w <= 1, y + h <= 1). Raises :class:`ParamError` saying why not."""
    if set(value) != {"frac"}:
        raise ParamError(f"a fraction of the picture is written {{frac: [...]}}, got the keys "
                         f"{sorted(map(str, value))[:4]}")
    items = value["frac"]
    if not isinstance(items, (list, tuple)) or len(items) != length:
        raise ParamError(f"frac: expected a list of {length} numbers in 0..1")
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
            raise ParamError(f"frac: {quote(v)} is not a number in 0..1")
        out.append(float(v))
    if length == 4:
        x, y, w, h = out
        if w <= 0 or h <= 0:
            raise ParamError(f"frac: [x, y, w, h] = {out} needs w > 0 and h > 0")
        if x + w > 1.0 + 1e-9 or y + h > 1.0 + 1e-9:
            raise ParamError(f"frac: [x, y, w, h] = {out} leaves the picture (x + w and y + h "
                             f"must be <= 1)")
    return {"frac": out}


def Float(name, default, doc="", **kw) -> Param:  # noqa: N802
    return Param(name, "float", default, doc, **kw)


def Int(name, default, doc="", **kw) -> Param:  # noqa: N802
    return Param(name, "int", default, doc, **kw)


def Bool(name, default, doc="") -> Param:  # noqa: N802
    return Param(name, "bool", default, doc)


def Str(name, default, doc="", **kw) -> Param:  # noqa: N802
    return Param(name, "str", default, doc, **kw)


def Choice(name, default, choices, doc="") -> Param:  # noqa: N802
    return Param(name, "choice", default, doc, choices=tuple(choices))


def Path(name, doc="", required=False, probe=None) -> Param:  # noqa: N802
    """A file path; relative paths resolve against the recipe's folder. The file's bytes enter
    the node's cache key. ``probe(path, max_pixels)`` checks the file's header while planning
    (raising :class:`graph.errors.UserError`), for ``relief validate``."""
    return Param(name, "path", None, doc, required=required, probe=probe)


def List(name, default, doc="", item="float", length=None, **kw) -> Param:  # noqa: N802
    """A list of numbers; with ``frac=True`` (``length`` 2 or 4) also ``{frac: [...]}``."""
    return Param(name, "list", default, doc, item=item, length=length, **kw)


@dataclass(frozen=True)
class NodeSpec:
    type: str
    func: Callable
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    params: tuple[Param, ...]
    version: str
    doc: str
    same_size: bool = True  # all map inputs must share one H x W
    check: Callable | None = None  # check(params, connected input names): raises ParamError
    module: str = ""

    def input(self, name: str) -> Port | None:
        return next((p for p in self.inputs if p.name == name), None)

    def output(self, name: str) -> Port | None:
        return next((p for p in self.outputs if p.name == name), None)

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)

    def qualify(self, field: str | None) -> str | None:
        """A bare param or port name as the recipe spells its place: ``params.NAME`` or
        ``in.NAME``; anything else unchanged."""
        if field and self.param(field):
            return f"params.{field}"
        if field and self.input(field):
            return f"in.{field}"
        return field

    def call(self, ctx=None, **given):
        """Call the function as the engine does: inputs not given are unconnected (None),
        params not given (by their Python names) take their defaults, and ``ctx`` is a quiet
        context unless given. For tests and notebooks."""
        from .context import null_context

        kwargs = {p.name: None for p in self.inputs}
        kwargs.update({p.pyname: p.default for p in self.params})
        unknown = set(given) - set(kwargs)
        if unknown:
            raise TypeError(f"node {self.type!r} has no input or param {sorted(unknown)}")
        kwargs.update(given)
        return self.func(**kwargs, ctx=ctx if ctx is not None else null_context())

    def describe(self) -> dict:
        return {
            "doc": self.doc,
            "version": self.version,
            "inputs": {p.name: {"type": p.type, "optional": p.optional, "doc": p.doc}
                       for p in self.inputs},
            "outputs": {p.name: p.type for p in self.outputs},
            "params": {p.name: p.describe() for p in self.params},
        }


_DECLARED: list[NodeSpec] = []


def declare(type: str, *, version: str, inputs=(), outputs=(), params=(), doc: str | None = None,
            same_size: bool = True, check: Callable | None = None):
    """Decorator declaring ``func`` as the implementation of node ``type``.

    ``check(params, inputs)``, if given, is called while planning with the resolved params and
    the set of connected input names; it raises :class:`graph.errors.ParamError` (with
    ``field``) for combinations that no single param's range can refuse, so that ``validate``
    finds them without computing.
    """
    def wrap(func):
        text = doc or (inspect.getdoc(func) or "").strip().split("\n\n")[0]
        spec = NodeSpec(
            type=type, func=func, inputs=tuple(inputs), outputs=tuple(outputs),
            params=tuple(params), version=str(version), doc=" ".join(text.split()),
            same_size=same_size, check=check, module=func.__module__,
        )
        if not spec.outputs:
            raise ValueError(f"node {type!r} declares no outputs")
        names = [p.name for p in spec.inputs] + [p.name for p in spec.params]
        if len(set(names)) != len(names):
            raise ValueError(f"node {type!r}: port and param names must be distinct")
        _check_signature(spec)
        _DECLARED.append(spec)
        func.spec = spec
        return func

    return wrap


def _check_signature(spec: NodeSpec):
    """A node function takes exactly its inputs, its params (by Python name) and ``ctx``, none
    with a default: the engine passes all of them, and the declaration holds the defaults."""
    sig = inspect.signature(spec.func).parameters
    wanted = {p.name for p in spec.inputs} | {p.pyname for p in spec.params} | {"ctx"}
    where = f"node {spec.type!r} ({spec.module}.{spec.func.__qualname__})"
    named = {n for n, p in sig.items() if p.kind is not inspect.Parameter.VAR_KEYWORD}
    rest = len(named) < len(sig)  # a **kwargs takes the names not spelled out
    missing = set() if rest else wanted - named
    if "ctx" not in named:
        missing.add("ctx")
    missing = sorted(missing)
    extra = sorted(named - wanted)
    if missing or extra:
        raise ValueError(f"{where}: the function must take its inputs, params and ctx"
                         + (f"; missing {', '.join(missing)}" if missing else "")
                         + (f"; not declared {', '.join(extra)}" if extra else ""))
    defaults = [n for n, p in sig.items() if p.default is not inspect.Parameter.empty]
    if defaults:
        raise ValueError(f"{where}: defaults belong in the declaration, not the signature "
                         f"({', '.join(defaults)})")


def declared() -> list[NodeSpec]:
    """Every declaration made so far, in the order they were made."""
    return list(_DECLARED)
