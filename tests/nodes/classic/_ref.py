"""Plainly written references shared by the classic methods' tests: loops, and
scipy.sparse.linalg.spsolve for the solve."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla


def ref_blur(v, fg, sigma):
    """Gaussian over the foreground normalised by its weights, loops, truncated at 4 sigma."""
    rad = int(4 * sigma + 0.5)
    H, W = fg.shape
    out = np.zeros_like(np.asarray(v, float))
    for i in range(H):
        for j in range(W):
            if not fg[i, j]:
                continue
            acc, wsum = 0.0, 0.0
            for di in range(-rad, rad + 1):
                for dj in range(-rad, rad + 1):
                    ii, jj = i + di, j + dj
                    if 0 <= ii < H and 0 <= jj < W and fg[ii, jj]:
                        w = math.exp(-(di * di + dj * dj) / (2 * sigma * sigma))
                        acc = acc + w * v[ii, jj]
                        wsum += w
            out[i, j] = acc / wsum
    return out


def ref_screened(g, fg, h=None, lam=0.0, boundary="zero"):
    """argmin over z of sum over edges (z_q - z_p - e)^2 + lam^2 sum (z - h)^2 with spsolve.

    Edges join 4-neighbours; e is the mean of the two pixels' gradient samples (gx toward the
    next column, gy toward the row above); with ``zero`` an edge to the background or out of
    the picture has z = 0 at its far end and e the foreground pixel's sample. ``free`` with
    lam = 0 fixes every connected component's mean at 0 (one component here)."""
    H, W = fg.shape
    idx = -np.ones((H, W), int)
    idx[fg] = np.arange(fg.sum())
    n = int(fg.sum())
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    for i in range(H):
        for j in range(W):
            for di, dj, comp, sgn in ((0, 1, 0, 1.0), (-1, 0, 1, 1.0)):
                ii, jj = i + di, j + dj
                inside = 0 <= ii < H and 0 <= jj < W
                a, b = fg[i, j], inside and fg[ii, jj]
                if a and b:
                    rows += [r, r]
                    cols += [idx[ii, jj], idx[i, j]]
                    vals += [1.0, -1.0]
                    rhs.append(0.5 * (g[i, j, comp] + g[ii, jj, comp]))
                elif boundary == "zero" and (a or b):
                    if a:  # z_q = 0 beyond p
                        rows.append(r), cols.append(idx[i, j]), vals.append(-1.0)
                        rhs.append(g[i, j, comp])
                    else:  # from the background at (i, j) into (ii, jj)
                        rows.append(r), cols.append(idx[ii, jj]), vals.append(1.0)
                        rhs.append(g[ii, jj, comp])
                else:
                    continue
                r += 1
    if lam > 0:
        hv = np.zeros((H, W)) if h is None else h
        for i, j in zip(*np.nonzero(fg)):
            rows.append(r), cols.append(idx[i, j]), vals.append(lam)
            rhs.append(lam * hv[i, j])
            r += 1
    D = sp.csr_matrix((vals, (rows, cols)), shape=(r, n))
    A = (D.T @ D).tocsc()
    b = D.T @ np.asarray(rhs)
    if boundary == "free" and lam == 0:
        A = (A + sp.csr_matrix(np.ones((n, n)) / n)).tocsc()  # the mean pinned at 0
    z = np.zeros((H, W))
    z[fg] = sla.spsolve(A, b)
    return z


def assert_defaults_are_the_nodes(func, node, names):
    """The plain function's keyword defaults are its node's declared defaults (``names``: the
    function's argument -> the node's param), so that a call from Python without them does
    what a recipe without them does."""
    import inspect

    params = inspect.signature(func).parameters
    for arg, name in names.items():
        want = node.spec.param(name).default
        got = params[arg].default
        if isinstance(want, list):
            got, want = list(got), list(want)
        assert got == want, (func.__name__, arg, got, want)


def assert_bounds_are_the_records(node):
    """Every bound of the node's number params holds exactly where the node vocabulary
    (tests/nodes/vocabulary.json, as docs/nodes.md states it) puts it: a bound itself is
    accepted or refused as its operator says, and so is the nearest value beyond it."""
    import json
    import pathlib

    import pytest

    from graph.errors import ParamError

    record = json.loads((pathlib.Path(__file__).parents[1] / "vocabulary.json").read_text())
    for name, kind, _, text in record[node.spec.type]["params"]:
        if kind not in ("float", "int", "list") or not text:
            continue
        param = node.spec.param(name)
        item = param.item if kind == "list" else kind
        for bit in text.split(", "):
            op, bound = bit.split(" ")
            bound = float(bound)
            up = op in ("<=", "<")
            step = 1 if item == "int" else max(abs(bound), 1.0) * 1e-9
            beyond = bound + step if up else bound - step
            for value, ok in ((bound, "=" in op), (beyond, False)):
                value = int(value) if item == "int" else value
                given = [value] if kind == "list" else value
                if ok:
                    param.check(given)
                else:
                    with pytest.raises(ParamError):
                        param.check(given)
