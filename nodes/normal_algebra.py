"""The algebra of normal images shared by every operation on them: the foreground rule, unit
vectors, and the decomposition and composition operators (-) and (+) of equations (ominus) and
(oplus).

The operators rotate one normal by the rotation that takes a base normal b to z0 = (0, 0, 1)
(or z0 to b) about the axis b x z0. The quaternion sandwich Q v Q^-1 is evaluated as its
rotation matrix (Rodrigues' formula with the unnormalised axis k = b x z0 = (by, -bx, 0)):

    R_b = bz I + [k]_x + k k^T / (1 + bz),      a (-) b = R_b a,      d (+) b = R_b^T d

where ``1 + bz`` is computed as ``(bx^2 + by^2) / (1 - bz)`` for bz < 0 to avoid cancellation.
For b = -z0 exactly (the axis is undefined) the rotation by pi about x is used, which is its own
inverse, so (a (-) b) (+) b = a holds everywhere. A zero (background) operand gives zero.

The rotation is plain numpy in float32, by blocks of ``ROTATION_BLOCK`` pixels shared between
two threads (a block is computed whole by one thread), one implementation in every process:
results never depend on which modules a process has loaded or on how many threads ran. The
float32 results are within 8e-6 degree of float64 ones (the lion's detail and base at
1024 px), with the same background (rows too long for a float32 square length are scaled down
first).
"""

from __future__ import annotations

import numpy as np

from .halves import in_halves

FG_EPS = 1e-3  # vectors shorter than this (or not finite) are background


def unit64(v: np.ndarray):
    """(unit vectors in float64, foreground mask) of an H x W x 3 (or N x 3) array."""
    v = np.asarray(v, dtype=np.float64)
    length = np.sqrt(np.sum(v * v, axis=-1))
    fg = np.isfinite(length) & (length > FG_EPS)
    safe = np.where(fg, length, 1.0)
    u = np.where(fg[..., None], v / safe[..., None], 0.0)
    return u, fg


def finish(v: np.ndarray, fg: np.ndarray) -> np.ndarray:
    """Renormalise, zero the background, return float32."""
    length = np.sqrt(np.sum(v * v, axis=-1))
    ok = fg & (length > 1e-12) & np.isfinite(length)
    out = np.where(ok[..., None], v / np.where(ok, length, 1.0)[..., None], 0.0)
    return out.astype(np.float32)


def azimuth(u: np.ndarray, rho: np.ndarray):
    """(cos, sin) of the azimuth atan2(ny, nx) of unit vectors ``u`` with in-plane length
    ``rho``; where the azimuth is undefined (rho = 0: the vector is +z0 or -z0) the fixed
    direction +x, so that turning such a normal keeps it a unit vector."""
    ok = rho > 0
    safe = np.where(ok, rho, 1.0)
    return np.where(ok, u[..., 0] / safe, 1.0), np.where(ok, u[..., 1] / safe, 0.0)


#: Pixels per block of the rotation: its temporaries (about 20 of them) stay in the processor's
#: cache, and the per-block overhead of numpy stays small.
ROTATION_BLOCK = 32768

def _planes(cv2, rows: np.ndarray) -> np.ndarray:
    """The coordinate planes (3 x n, float32) of n rows of 3, split by OpenCV."""
    n = rows.shape[0]
    planes = np.empty((3, n, 1), np.float32)
    got = cv2.split(rows.reshape(n, 1, 3), [planes[0], planes[1], planes[2]])
    if not np.shares_memory(got[0], planes):  # OpenCV allocated instead of writing in place
        planes[:, :, 0] = rows.T
    return planes.reshape(3, n)


def _rotate_rows(v: np.ndarray, b: np.ndarray, inverse: bool, out: np.ndarray) -> None:
    """:func:`_rotate_block` with the floating-point warnings of background and overflowing
    rows silenced (those rows are handled)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        _rotate_block(v, b, inverse, out)


def _rotate_block(v: np.ndarray, b: np.ndarray, inverse: bool, out: np.ndarray) -> None:
    """out = R_b v (``inverse`` False: b to z0) or R_b^T v (z0 to b), row by row, for one block
    of float32 rows (n x 3), in float32: b is normalised, R_b v renormalised (a rotation keeps
    |v|, so its length also tells whether v is background), zero for a background operand
    (shorter than ``FG_EPS``, or not finite). Rows whose square length overflows float32 are
    done again scaled down by their largest component.

    OpenCV splits the rows into coordinate planes and merges the result back (plain copies,
    3 to 6 times faster than numpy's strided ones)."""
    import cv2

    n = v.shape[0]
    bx, by, bz = _planes(cv2, b)
    eps2 = np.float32(FG_EPS * FG_EPS)
    lb = bx * bx
    lb += by * by
    lb += bz * bz
    ok = lb > eps2  # NaN fails every comparison: background
    ok &= lb < np.inf
    if not ok.any() and not np.isinf(lb).any():
        out[...] = 0.0
        return
    vx, vy, vz = _planes(cv2, v)
    np.sqrt(lb, out=lb)
    bx /= lb
    by /= lb
    bz /= lb
    rho2 = bx * bx
    rho2 += by * by
    # f = 1 / (1 + bz), without cancellation when bz is near -1
    f = 1.0 + bz
    np.divide(np.float32(1.0), f, out=f)
    down = bz < 0.0
    if down.any():
        f[down] = (1.0 - bz[down]) / rho2[down]
    kv = by * vx  # k . v with k = b x z0 = (by, -bx, 0)
    kv -= bx * vy
    f *= kv
    # R v = bz v + sign (k x v) + f k (k . v), k x v = (-bx vz, -by vz, bx vx + by vy);
    # sign -1 (the inverse) adds where sign 1 subtracts
    minus, plus = (np.add, np.subtract) if inverse else (np.subtract, np.add)
    t = bx * vz
    ox = bz * vx
    minus(ox, t, out=ox)
    np.multiply(by, f, out=t)
    ox += t
    np.multiply(by, vz, out=t)
    oy = bz * vy
    minus(oy, t, out=oy)
    np.multiply(bx, f, out=t)
    oy -= t
    np.multiply(bx, vx, out=t)
    t += by * vy
    oz = bz * vz
    plus(oz, t, out=oz)
    anti = down & (rho2 < np.float32(1e-24))  # b = -z0: no axis; rotate by pi about x
    if anti.any():
        ox[anti] = vx[anti]
        oy[anti] = -vy[anti]
        oz[anti] = -vz[anti]
    lo = ox * ox
    lo += oy * oy
    lo += oz * oz
    ok &= lo > eps2
    ok &= lo < np.inf
    np.sqrt(lo, out=lo)
    inv = np.divide(np.float32(1.0), lo)
    inv = np.where(ok, inv, np.float32(0.0))
    ox *= inv
    oy *= inv
    oz *= inv
    merged = cv2.merge([ox.reshape(n, 1), oy.reshape(n, 1), oz.reshape(n, 1)],
                       out.reshape(n, 1, 3))
    if not np.shares_memory(merged, out):  # OpenCV allocated instead of writing in place
        out[...] = merged.reshape(n, 3)
    if not ok.all():
        bad = ~np.isfinite(lo)  # a NaN or infinite operand: 0 * NaN is still NaN
        if bad.any():
            out[bad] = 0.0
        # finite operands too long for a float32 square length: the same rows scaled down
        over = np.flatnonzero(np.isinf(lb) | np.isinf(lo))
        if over.size:
            vv, bb = v[over].astype(np.float64), b[over].astype(np.float64)
            finite = (np.isfinite(vv).all(axis=1) & np.isfinite(bb).all(axis=1)
                      & (np.sqrt((vv * vv).sum(axis=1)) > FG_EPS)
                      & (np.sqrt((bb * bb).sum(axis=1)) > FG_EPS))
            if finite.any():
                vv, bb = vv[finite], bb[finite]
                vv /= np.abs(vv).max(axis=1, keepdims=True)
                bb /= np.abs(bb).max(axis=1, keepdims=True)
                sub = np.empty(vv.shape, np.float32)
                _rotate_block(vv.astype(np.float32), bb.astype(np.float32), inverse, sub)
                out[over[finite]] = sub


def _rotate(v: np.ndarray, b: np.ndarray, inverse: bool) -> np.ndarray:
    v = np.asarray(v)
    b = np.asarray(b)
    shape = np.broadcast_shapes(v.shape, b.shape)
    if shape[-1] != 3:
        raise ValueError(f"normals must have 3 components, got shape {shape}")
    vf = np.ascontiguousarray(np.broadcast_to(v, shape).reshape(-1, 3), dtype=np.float32)
    bf = np.ascontiguousarray(np.broadcast_to(b, shape).reshape(-1, 3), dtype=np.float32)
    out = np.empty(vf.shape, np.float32)
    starts = range(0, out.shape[0], ROTATION_BLOCK)

    def run(i0, i1):  # blocks i0 <= i < i1, each computed whole by one thread
        for a in starts[i0:i1]:
            e = a + ROTATION_BLOCK
            _rotate_rows(vf[a:e], bf[a:e], inverse, out[a:e])

    in_halves(len(starts), run)
    return out.reshape(shape)


# --------------------------------------------------------------------------------- operators

def ominus(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Deviation of ``a`` from ``b``: a (-) b = Q(b, z0) A Q(b, z0)^-1, equation (ominus).

    Parameters
    ----------
    a, b : (..., 3) arrays
        Normals (renormalised first); zero vectors are background.

    Returns
    -------
    (..., 3) float32
        ``a`` rotated by the rotation that takes ``b`` to z0 = (0, 0, 1) about b x z0;
        zero where either operand is zero.
    """
    return _rotate(a, b, inverse=False)


def oplus(d: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Composition d (+) b = Q(z0, b) D Q(z0, b)^-1, equation (oplus): the detail ``d`` planted on
    the base ``b`` (the inverse of :func:`ominus`: (a (-) b) (+) b = a).

    Parameters
    ----------
    d, b : (..., 3) arrays
        Detail and base normals; zero vectors are background.

    Returns
    -------
    (..., 3) float32, zero where either operand is zero.
    """
    return _rotate(d, b, inverse=True)
