"""Text params that quote other params: ``${node.param}`` inside a ``str`` param is replaced by
that node's resolved value (after defaults, presets, the recipe and ``--set``), so that a label
always shows the values the run used.

Expansion is one pass and bounded: a param's expanded text may hold at most
:data:`TEXT_CHARS` characters, and a recipe's expansions together at most
:data:`TOTAL_CHARS`, counted before any text is joined, so a recipe that quotes a long value
thousands of times is refused in bounded memory instead of growing without end.
"""

from __future__ import annotations

import re

from .errors import ParamError

REF = re.compile(r"\$\{([a-z][a-z0-9_]*)\.([A-Za-z_][A-Za-z0-9_]*)\}")
TEXT_CHARS = 65_536  # longest text param after its references are replaced
TOTAL_CHARS = 1 << 20  # all expanded text params of one recipe together


def _text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return "none" if value is None else str(value)


def _expand(value: str, snapshot: dict, quoted: dict, used: int, *, file, nid, pname) -> str:
    """``value`` with its references replaced, refused (:class:`ParamError`) as soon as its
    pieces pass :data:`TEXT_CHARS`, or ``used`` (the recipe's expanded text so far) plus them
    pass :data:`TOTAL_CHARS`."""
    pieces, size, end = [], 0, 0

    def check(size):
        if size > TEXT_CHARS:
            why = f"the text expands past {TEXT_CHARS} characters"
        elif used + size > TOTAL_CHARS:
            why = f"the recipe's expanded texts pass {TOTAL_CHARS} characters together"
        else:
            return
        raise ParamError(why, file=file, node=nid, field=f"params.{pname}")

    for m in REF.finditer(value):
        node, param = m.groups()
        if node not in snapshot or param not in snapshot[node]:
            raise ParamError(f"{m.group(0)[:60]} names no param of a node of the recipe",
                             file=file, node=nid, field=f"params.{pname}")
        if (node, param) not in quoted:
            quoted[node, param] = _text(snapshot[node][param])
        text = quoted[node, param]
        size += (m.start() - end) + len(text)
        check(size)
        pieces += [value[end:m.start()], text]
        end = m.end()
    check(size + len(value) - end)
    pieces.append(value[end:])
    return "".join(pieces)


def expand_references(values: dict, kinds: dict, *, file=None) -> None:
    """Replace, in place, every ``${node.param}`` in the ``str`` params of ``values`` (node id
    -> param -> value; ``kinds``: node id -> param -> kind) by the quoted value as it was
    before any replacement (one pass: quoted text is not expanded again). Raises
    :class:`ParamError` for an unknown reference or an expansion past the bounds."""
    snapshot = {nid: dict(params) for nid, params in values.items()}
    quoted: dict = {}
    total = 0
    for nid, params in values.items():
        for pname, value in params.items():
            if kinds[nid].get(pname) != "str" or not isinstance(value, str) or "${" not in value:
                continue
            params[pname] = _expand(value, snapshot, quoted, total, file=file, nid=nid,
                                    pname=pname)
            total += len(params[pname])
