"""Cache keys: a sha256 over a canonical description of how a result was made."""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import json
import pathlib

from ..node import NodeSpec

KEY_SCHEME = 1  # bump whenever what goes into a key changes


def _canonical(value):
    if isinstance(value, float):
        return {"f": repr(value)}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    return value


def canonical_json(value) -> str:
    """JSON that is the same for equal values: sorted keys, floats by repr, no whitespace."""
    return json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"))


@functools.lru_cache(maxsize=4096)
def _digest_cached(path: str, size: int, mtime_ns: int, inode: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def file_digest(path) -> str:
    """sha256 of a file's bytes (memoised per process on path, size, mtime and inode only to
    avoid reading a file twice in one run; the digest itself is of the content)."""
    st = pathlib.Path(path).stat()
    return _digest_cached(str(path), st.st_size, st.st_mtime_ns, st.st_ino)


def _module_file(name: str) -> pathlib.Path | None:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return pathlib.Path(spec.origin)


def _local_imports(module: str, tree: ast.AST) -> set[str]:
    top = module.split(".")[0]
    package = module.rsplit(".", 1)[0] if "." in module else module
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == top:
                    found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != top:
                continue
            found.add(mod)
            for alias in node.names:  # "from . import x" may name a submodule
                found.add(f"{mod}.{alias.name}")
    return found


@functools.lru_cache(maxsize=None)
def code_fingerprint(module: str) -> str:
    """sha256 over the source of ``module`` and of every module of its own package that it
    imports, transitively: editing a node's code (or a helper it uses) changes its keys."""
    seen: dict[str, bytes] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_file(name)
        if path is None:
            continue
        src = path.read_bytes()
        seen[name] = src
        try:
            todo.extend(_local_imports(name, ast.parse(src)))
        except SyntaxError:
            pass
    h = hashlib.sha256()
    for name in sorted(seen):
        h.update(name.encode() + b"\0" + hashlib.sha256(seen[name]).digest())
    return h.hexdigest()


def node_key(spec: NodeSpec, params: dict, input_keys: dict[str, str]) -> str:
    """The key of one node result.

    ``params`` are the resolved params; a ``path`` param enters as the sha256 of the file's
    bytes, not as its name or modification time. ``input_keys`` maps each connected input port
    to ``"<upstream key>/<port>"``. Node ids never enter a key.
    """
    pvals = {}
    for decl in spec.params:
        value = params.get(decl.name)
        if decl.kind == "path" and value is not None:
            value = {"file_sha256": file_digest(value)}
        pvals[decl.name] = value
    doc = {
        "scheme": KEY_SCHEME,
        "type": spec.type,
        "version": spec.version,
        "code": code_fingerprint(spec.module),
        "params": pvals,
        "inputs": dict(sorted(input_keys.items())),
    }
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()
