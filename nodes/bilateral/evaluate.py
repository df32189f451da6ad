"""The series evaluation of the bilateral filter, and every pixel's error bound.

The parity groups of the series (``series.parity_groups``) go in rounds: the monomials of a
round are blurred (nodes/blur.py; only where they can reach the foreground, ``bands``) into one
of ``BUFFERS_OF_ROUNDS`` reused buffers, multiplied by the group's block of M, each column by
its C monomial of the pixel's own normal, and summed into the result
(``kernels.contract_kernel``). Nothing else is kept, so the working set is a few images, lent
by nodes/scratch.py (a long-lived process touches the same pages on every call). The rounds
are tasks (``schedule.run_tasks``): a round is contracted by one thread once its blurs and the
round before are done, while the other thread blurs up to two rounds ahead; every blur and
every block of the contraction is computed whole by one thread. Pictures too large for the
buffers go in strips of rows with a halo of r rows. A blurred pixel has the same float in
whatever region holds its window, and the contraction of a pixel depends on no other, so the
strips, the bands and the threads change no float of the result.

The error bound: the series' error vector at p is at most ``err * sum_q G(p-q)`` over the
foreground q (err = max |P - f|; the blurred constant channel is that sum), so its angle error
is at most asin(err * sum G / |sum|). The pixels where it may exceed ``CHECK_DEG`` (weights
that nearly cancel, e.g. a back-facing outlier among its neighbours) are returned for the exact
sum (``exact``), so the result is within ``CHECK_DEG`` of the definition everywhere, plus
float32 rounding (about 1e-6 of the sums' size, well under 0.001 degree).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import math

import numpy as np

from ..blur import pass_cols, pass_rows, radius, taps
from ..scratch import BUFFERS
from .bands import band_layout, bands_pay, strip_pieces
from .kernels import contract_kernel
from .schedule import run_tasks, share, worker_count
from .series import factors, parity_groups, product

#: Pixels whose guaranteed error bound exceeds this angle (degrees) are recomputed exactly
#: (the node promises 0.1 degree, docs/nodes.md; float32 rounding stays far below the 0.02
#: left).
CHECK_DEG = 0.08


#: Buffers of blurred channels: the threads may blur up to this many rounds minus one ahead of
#: the round being contracted (``_blur_and_contract``).
BUFFERS_OF_ROUNDS = 3
#: Pixels per block of the contraction: the unit the threads share in the last round (a pixel's
#: sums do not depend on the blocks).
CONTRACT_BLOCK = 8192


def _contract(group, blurred, normals, acc, at, blocks) -> None:
    """acc[j, at + t] += sum_{b, c} M[b, j nc + c] blurred[b, t] C_c(p_t) over one parity group,
    for the pixels t of the ``blocks`` ([(a, b)]: a <= t < b), in :func:`contract_kernel`.

    ``blurred``: the group's channels (len(exps) x n), ``normals``: the (n,) x, y and z of the
    pixels' own normals, ``acc``: (3 x m) float32 (all three C-contiguous)."""
    if not blocks:
        return
    x, y, z = normals
    contract_kernel(group.mat, group.col_j, group.col_x, group.col_y, group.odd_xyz,
                    blurred, x, y, z, acc, at, np.asarray(blocks, np.int64).reshape(-1, 2))


def _blur_rounds(groups):
    """The groups in rounds of blurs: consecutive groups whose channels fit the buffer of the
    largest group share one round ([(group, first row in the buffer)] each), so that the two
    threads get whole rounds of 6 channels, not groups of 3 (2 for one thread, 1 for the
    other)."""
    size = max(len(grp.exps) for grp in groups)
    rounds, used = [], size
    for grp in groups:
        if used + len(grp.exps) > size:
            rounds.append([])
            used = 0
        rounds[-1].append((grp, used))
        used += len(grp.exps)
    return rounds


def series_filter(unit, fg, sigma_c, coeffs, err, progress=None):
    """The series of power coefficients ``coeffs`` and maximum error ``err``
    (``series.series_degree``'s) at spatial sigma ``sigma_c`` on the channel-first unit
    normals ``unit`` and their foreground ``fg`` (``vectors.foreground``); returns
    (accumulated vectors, 3 x H*W float32, zero where no foreground pixel needs them; sorted
    flat indices of the pixels whose error bound exceeds ``CHECK_DEG``). ``progress`` (with
    ``update(n)``) counts :func:`series_steps`.

    A round of parity groups at a time (``_blur_rounds``): their monomials of the normals are
    blurred (only where they can reach a foreground pixel: ``band_layout``) into one of
    ``BUFFERS_OF_ROUNDS`` reused buffers, which hold the pieces' pixels and their halo rows
    only, and contracted straight into the result (the blurs write into memory already
    touched, not fresh pages). One thread contracts a round while the others blur the next
    ones."""
    _, h, w = unit.shape
    groups, const_idx = parity_groups(tuple(float(c) for c in coeffs))
    rounds = _blur_rounds(groups)
    const_idx += rounds[-1][-1][1]  # the constant channel's row in the last round
    top = max(max(e) for grp in groups for e in grp.exps)
    g, r = taps(sigma_c)
    acc = np.zeros((3, h * w), np.float32)
    flagged = []
    tol = math.radians(CHECK_DEG)
    workers = worker_count()
    band_rows, pieces = band_layout(fg, r)
    if not bands_pay(band_rows, pieces, h, w, r):
        band_rows = None
    # strips of rows (with a halo of r rows) bound the memory for large pictures
    rows = _strip_rows(h, w, r, max(len(grp.exps) for grp in groups), top)
    scratch = _Scratch(h, w, r, rows, rounds, top, workers,
                       None if band_rows is None else pieces)
    # the pool: workers - 1 threads besides this one
    with contextlib.ExitStack() as done, \
            concurrent.futures.ThreadPoolExecutor(max(1, workers - 1)) as pool:
        done.callback(scratch.give)  # after the threads have stopped
        for s0 in range(0, h, rows):
            s1 = min(h, s0 + rows)
            if not fg[s0:s1].any():
                if progress is not None:
                    progress.update(len(groups))
                continue
            strip = _Strip(unit, fg, acc, s0, s1, r, top, band_rows, pieces, scratch, pool,
                           workers)
            try:
                _blur_and_contract(strip, rounds, scratch, g, pool, workers, progress)
                last = scratch.blurred[(len(rounds) - 1) % len(scratch.blurred)]
                # the blurred constant channel is still in the buffer: its group is the last
                flagged.extend(_beyond_bounds(strip, acc, fg, last[const_idx], err, tol, pool,
                                              workers))
            finally:
                strip.give()
    flagged = np.sort(np.concatenate(flagged)) if flagged else np.zeros(0, np.int64)
    return acc, flagged


class _Scratch:
    """The buffers one filter reuses for all its strips of ``rows`` output rows (``pieces``:
    ``band_layout``'s, or None for the blurs over the whole strip):

    - ``powers``: the powers 2..top of the strip's x and y coordinates, halo rows included;
    - ``products``: one per thread, a monomial that is a product of powers;
    - ``blurred``: ``BUFFERS_OF_ROUNDS`` buffers of blurred channels (one round is contracted
      while the next ones are blurred), of the strip's rows or (by bands) of its pieces' own
      pixels (every foreground pixel lies in one piece, so they fit the strip's rows);
    - ``across``: one per thread, the row pass of the strip's rows with the halo rows;
    - ``fg32``: the foreground mask of the strip's rows as floats (the constant monomial)."""

    def __init__(self, h, w, r, rows, rounds, top, workers, pieces):
        hh_max = min(h, rows + 2 * r)
        nb_max = max(len(grp.exps) for batch in rounds for grp, _ in batch)
        self.lent: list = []  # the buffers of BUFFERS these arrays are made of (give())

        def take(*shape):
            return BUFFERS.take(shape, np.float32, self.lent)

        self.powers = take(2, max(top - 1, 0), hh_max, w)
        self.products = take(workers, hh_max, w)
        if pieces is None:
            size = min(h, rows) * w
        else:
            # the pieces' own pixels: each foreground pixel lies in one piece
            size = max(min(sum((u - t) * (c1 - c0) for c0, c1, t, u in pieces),
                           min(h, rows) * w), 1)
        self.blurred = take(min(BUFFERS_OF_ROUNDS, len(rounds)), nb_max, size)
        self.across = take(workers, hh_max, w)
        self.fg32 = take(hh_max, w)

    def give(self) -> None:
        """Give every work array back to ``BUFFERS`` (none of them may be used after)."""
        BUFFERS.give(self.lent)


def _powers(v, out) -> None:
    """out[i, p - 2] = v[i]^p for i = 0, 1 and p = 2, 3, ..., each power the previous one times
    v[i] (``out``: 2 x (top - 1) x ...)."""
    for i in range(2):
        for p in range(2, out.shape[1] + 2):
            prev = v[i] if p == 2 else out[i, p - 3]
            np.multiply(prev, v[i], out=out[i, p - 2])


def _own_piece(v, own_v, h0, piece, k) -> None:
    """The own normals of one piece's pixels (``strip_pieces``' ``keep``: range [a, b) of
    ``own_v``, 3 x n, rows [t, u), columns [c0, c1)) from ``v``, the strip's rows from h0."""
    a, b, t, u, c0, c1 = piece
    own_v[:, a:b].reshape(3, u - t, c1 - c0)[:] = v[:, t - h0:u - h0, c0:c1]


class _Strip:
    """One strip of output rows [s0, s1) with its halo rows [h0, h1) (``hh`` of them):
    ``powers[i][k]``, v_i^k (k >= 1) of its normals, halo included; ``parts`` and ``keep``
    (``strip_pieces``; ``parts`` None for the blurs over the whole strip); ``n_out``, the
    pixels the contraction runs on; ``normals``, their own normals' x, y and z; ``acc``, the
    contraction's sums (a view of the result for a whole strip; ``sums``: the C-contiguous
    array and the offset the contraction writes them at); ``blocks``, the contraction's blocks
    (from the start of each piece)."""

    def __init__(self, unit, fg, acc, s0, s1, r, top, band_rows, pieces, scratch, pool,
                 workers):
        _, h, w = unit.shape
        self.lent: list = []  # the buffers of BUFFERS its own arrays are made of (give())
        self.s0, self.s1 = s0, s1
        self.h0, self.h1 = h0, h1 = max(0, s0 - r), min(h, s1 + r)
        self.hh = hh = h1 - h0
        self.band_rows = band_rows
        v = unit[:, h0:h1]
        pw = scratch.powers
        cuts = [k * hh // workers for k in range(workers + 1)]
        share(pool, [lambda k, a=a, b=b: _powers(v[:, a:b], pw[:, :, a:b])
                     for a, b in zip(cuts, cuts[1:])], workers)
        self.powers = [[None, v[i]] + [pw[i, p - 2, :hh] for p in range(2, top + 1)]
                       for i in range(2)] + [[None, v[2]]]
        np.copyto(scratch.fg32[:hh], fg[h0:h1])
        if band_rows is None:  # every pixel of the strip's rows
            self.parts, self.keep, self.n_out = None, None, (s1 - s0) * w
            self.normals = [v[i, s0 - h0:s1 - h0].reshape(-1) for i in range(3)]
            self.acc = acc[:, s0 * w:s1 * w]
            self.sums = (acc, s0 * w)  # the contraction's array and offset (C-contiguous)
            ranges = [(0, self.n_out)]
        else:
            scratch.across[:, :hh] = 0.0  # the horizontal passes are zero outside their bands
            self.parts, self.keep, self.n_out = strip_pieces(pieces, s0, s1, h0, h1, r)
            if self.n_out > scratch.blurred.shape[2]:
                raise RuntimeError("the bands' pieces overflow their buffer")
            # the own normals of the pieces' pixels
            own_v = BUFFERS.take((3, self.n_out), np.float32, self.lent)
            share(pool, [functools.partial(_own_piece, v, own_v, h0, piece)
                         for piece in self.keep], workers)
            self.normals = list(own_v)
            self.acc = BUFFERS.take((3, self.n_out), np.float32, self.lent)
            self.acc.fill(0.0)
            self.sums = (self.acc, 0)
            ranges = [k[:2] for k in self.keep]
        self.blocks = [(a, min(b, a + CONTRACT_BLOCK)) for a, b in ranges
                       for a in range(a, b, CONTRACT_BLOCK)]

    def give(self) -> None:
        """Give its own work arrays back to ``BUFFERS`` (none of them may be used after)."""
        BUFFERS.give(self.lent)


def _blur_monomial(exps, into, strip, scratch, g, k) -> None:
    """Blur the monomial of exponents ``exps`` of the strip's normals into ``into`` (a row of
    a buffer of blurred channels), with the scratch buffers of thread k: the pieces' own pixels,
    or the strip's rows (``strip.parts`` None). ``g``: the half kernel of ``nodes.blur.taps``.
    """
    terms = factors(strip.powers, exps)
    hh, w = strip.hh, scratch.fg32.shape[1]
    if not terms:
        src = scratch.fg32[:hh]  # the constant monomial, on the foreground only
    elif len(terms) == 1:
        src = terms[0]
    elif strip.parts is None:
        src = product(terms, scratch.products[k, :hh])
    else:
        src = scratch.products[k]  # the products are needed in the bands only
    mid = scratch.across[k]
    if strip.parts is None:  # the whole strip at once: the row pass with the halo rows
        pass_rows(src, 0, hh, 0, w, g, mid)
        t = strip.s0 - strip.h0
        n = strip.n_out // w
        pass_cols(mid, 0, hh, 0, w, t, t + n, g, into[:strip.n_out].reshape(n, w))
        return
    for b0, b1, c0, c1 in strip.band_rows:
        b0, b1 = max(b0, strip.h0) - strip.h0, min(b1, strip.h0 + hh) - strip.h0
        if b0 >= b1:
            continue
        if len(terms) > 1:
            product([t[b0:b1, c0:c1] for t in terms], src[b0:b1, c0:c1])
        pass_rows(src, b0, b1, c0, c1, g, mid)
    # the column pass of each piece at its own rows (from its rows with the halo)
    for (i0, i1), (a, b, t, u, c0, c1) in zip(strip.parts, strip.keep):
        pass_cols(mid, i0, i1, c0, c1, t - strip.h0, u - strip.h0, g,
                  into[a:b].reshape(u - t, c1 - c0))


def _blur_jobs(batch, into, strip, scratch, g):
    """One job per channel of a round: blur its monomial into its row of ``into``."""
    return [functools.partial(_blur_monomial, e, into[at + n], strip, scratch, g)
            for grp, at in batch for n, e in enumerate(grp.exps)]


def _contract_round(batch, into, strip, blocks, k) -> None:
    """Contract a round's groups (in their order) on the ``blocks`` into the strip's sums."""
    for grp, at in batch:
        _contract(grp, into[at:at + len(grp.exps)], strip.normals, *strip.sums, blocks)


def _blur_and_contract(strip, rounds, scratch, g, pool, workers, progress) -> None:
    """The strip's rounds as tasks (``run_tasks``): the blurs of a round go into one of the
    buffers of blurred channels once the contraction of the round that used it last is done;
    a round is contracted (in the order of the groups, by the same blocks whichever thread it
    is) once its blurs and the round before are, the last round's blocks shared by the
    threads. So no thread waits for the slowest blur of a round while there is work: with
    three buffers the threads blur two rounds ahead. Each blur is computed whole by one
    thread."""
    bufs = scratch.blurred
    tasks, contracted = [], []

    def counted(job, n):
        def run(k):
            job(k)
            if progress is not None:
                progress.update(n)
        return run

    def blurs(i):  # the blurs of round i as tasks; returns their indices
        after = [contracted[i - len(bufs)]] if i >= len(bufs) else []
        first = len(tasks)
        tasks.extend((job, after) for job in
                     _blur_jobs(rounds[i], bufs[i % len(bufs)], strip, scratch, g))
        return list(range(first, len(tasks)))

    blurred = blurs(0)
    for i, batch in enumerate(rounds):
        into = bufs[i % len(bufs)]
        after = blurred + contracted[-1:]
        if i + 1 < len(rounds):
            tasks.append((counted(functools.partial(_contract_round, batch, into, strip,
                                                    strip.blocks), len(batch)), after))
            contracted.append(len(tasks) - 1)
            blurred = blurs(i + 1)
        else:  # nothing left to blur: the last round's blocks are shared
            blocks = strip.blocks
            cuts = [len(blocks) * k // workers for k in range(workers + 1)]
            tasks.extend((functools.partial(_contract_round, batch, into, strip, blocks[a:b]),
                          after) for a, b in zip(cuts, cuts[1:]))
    run_tasks(pool, tasks, workers)
    if progress is not None:
        progress.update(len(rounds[-1]))


def _beyond_bound(sums, const, fg, err, tol):
    """Where the foreground pixels ``fg`` of the sums ``sums`` (3 x n) may be more than the
    angle ``tol`` (radians) off: the error vector is at most ``err`` times the blurred constant
    channel ``const`` (sum_q G(p-q) fg(q)), so the angle error at most asin(that / |sum|) (the
    1e-6 term covers float32 rounding)."""
    length = np.einsum("jn,jn->n", sums, sums)
    np.sqrt(length, out=length)
    bound = const * np.float32(err)
    bound += np.float32(1e-6) * length
    return fg & ~(bound < np.float32(tol) * length)


def _keep_piece(acc3, strip, const, fg, err, tol, found, x, piece, k) -> None:
    """One piece's sums into the result ``acc3`` (3 x H x W), and into ``found[x]`` the flat
    indices of its pixels beyond the bound (``_beyond_bound``), if any."""
    a, b, t, u, c0, c1 = piece
    part = strip.acc[:, a:b]
    bad = _beyond_bound(part, const[a:b], fg[t:u, c0:c1].ravel(), err, tol)
    if bad.any():
        i, j = np.divmod(np.flatnonzero(bad), c1 - c0)
        found[x] = (i + t) * acc3.shape[2] + j + c0
    acc3[:, t:u, c0:c1] = part.reshape(3, u - t, c1 - c0)


def _beyond_bounds(strip, acc, fg, const, err, tol, pool, workers):
    """The flat indices of the strip's foreground pixels beyond the bound (a list of arrays);
    by bands, the pieces' sums are written into the result ``acc`` (3 x H*W) as well."""
    h, w = fg.shape
    if strip.parts is None:
        bad = _beyond_bound(strip.acc, const[:strip.n_out], fg[strip.s0:strip.s1].ravel(),
                            err, tol)
        return [np.flatnonzero(bad) + strip.s0 * w] if bad.any() else []
    found = [None] * len(strip.keep)
    share(pool, [functools.partial(_keep_piece, acc.reshape(3, h, w), strip, const, fg, err,
                                   tol, found, x, piece)
                 for x, piece in enumerate(strip.keep)], workers)
    return [f for f in found if f is not None]


def _strip_rows(h, w, r, nb, top):
    """Output rows per strip: two buffers of blurred channels, the powers, the mask and two
    images per thread (for two threads, whatever the machine) of the strip's rows with the
    halo within about 256 MB (the third buffer of ``BUFFERS_OF_ROUNDS`` adds about a quarter)."""
    per_row = 4 * w * (2 * nb + 2 * max(top - 1, 0) + 5)
    return max(1, min(h, int(256e6 // per_row) - 2 * r))


def series_steps(h, w, sigma_c, coeffs) -> int:
    """The progress steps of :func:`series_filter` with the series ``coeffs`` at ``sigma_c`` on
    an h x w picture: one per parity group and strip of rows."""
    groups, _ = parity_groups(tuple(float(c) for c in coeffs))
    top = max(max(e) for grp in groups for e in grp.exps)
    rows = _strip_rows(h, w, radius(sigma_c), max(len(grp.exps) for grp in groups), top)
    return len(groups) * ((h + rows - 1) // rows)
