"""Where the bilateral filter's blurs run: only where they can reach a foreground pixel.

The filter crops the picture to the foreground's bounding box, but a silhouette can leave much
of it empty. So the blurs may go by bands (:func:`band_layout`): the row pass of each band of
``BAND_ROWS`` rows only on the columns within the window radius r of that band's foreground
(zero elsewhere), the column pass of each band of ``BAND_COLS`` columns only at its runs of
foreground rows (reading r rows of halo each side), and the contraction on those runs. A
blurred pixel has the same float in whatever region holds its window (nodes/blur.py), so the
bands change no float of the result. The column passes of the pieces run on short rows, which
cost more a pixel than whole rows, so the bands are taken only where they cover at most
``BANDS_PAY`` of the work of the whole picture (:func:`bands_pay`).
"""

from __future__ import annotations

import numpy as np

#: The blurs skip what cannot reach a foreground pixel: the horizontal pass runs per band of
#: BAND_ROWS rows on the columns within the window radius of that band's foreground, the
#: vertical pass per band of BAND_COLS columns on the runs of rows that hold foreground (with
#: their halo), and the contraction on those runs only.
BAND_ROWS = 64
BAND_COLS = 128


def band_layout(fg: np.ndarray, r: int):
    """Where the blurs of the foreground ``fg`` (H x W bool) with the window radius ``r`` are
    computed, ``(rows, pieces)``:

    - ``rows``: (b0, b1, c0, c1) per band of ``BAND_ROWS`` rows holding foreground: the
      horizontal pass of those rows is nonzero only within r columns of the band's foreground,
      so it is computed on columns [c0, c1) and is zero elsewhere;
    - ``pieces``: (c0, c1, t, u) per band of ``BAND_COLS`` columns and run of its rows
      [t, u) holding foreground (runs more than 2 r background rows apart are split): every
      foreground pixel lies in one piece, and the vertical pass of a piece needs the
      horizontal pass of its rows and r rows each side only."""
    h, w = fg.shape
    rows = []
    for b0 in range(0, h, BAND_ROWS):
        b1 = min(h, b0 + BAND_ROWS)
        cols = np.flatnonzero(fg[b0:b1].any(axis=0))
        if cols.size:
            c0, c1 = max(0, int(cols[0]) - r), min(w, int(cols[-1]) + r + 1)
            rows.append((b0, b1, c0, c1))
    pieces = []
    for c0 in range(0, w, BAND_COLS):
        c1 = min(w, c0 + BAND_COLS)
        held = np.flatnonzero(fg[:, c0:c1].any(axis=1))
        if not held.size:
            continue
        gaps = np.flatnonzero(np.diff(held) > 2 * r + 1)
        starts = [int(held[0])] + [int(held[g + 1]) for g in gaps]
        ends = [int(held[g]) + 1 for g in gaps] + [int(held[-1]) + 1]
        pieces.extend((c0, c1, t, u) for t, u in zip(starts, ends))
    return rows, pieces


#: The bands are used where the blurs they skip outweigh their cost (the column passes of the
#: pieces run on rows of ``BAND_COLS`` floats, slower a pixel than on whole rows of the picture,
#: and the bands' row passes are zeroed around): where they cover at most this share of the two
#: passes over the whole picture.
BANDS_PAY = 0.8


def bands_pay(band_rows, pieces, h, w, r) -> bool:
    """Whether the blurs by bands (``band_layout``) cost less than over the whole picture."""
    across = sum((b1 - b0) * (c1 - c0) for b0, b1, c0, c1 in band_rows)
    down = sum((min(h, u + r) - max(0, t - r)) * (c1 - c0) for c0, c1, t, u in pieces)
    return across + down <= BANDS_PAY * 2 * h * w


def strip_pieces(pieces, s0, s1, h0, h1, r):
    """The pieces (``band_layout``) within a strip's output rows [s0, s1), whose rows with the
    halo are [h0, h1): (``parts``: per piece, the rows its column pass reads, relative to h0;
    ``keep``: per piece, the range of a buffer of blurred channels that holds its own pixels,
    their rows and columns; the buffer's length). ``parts`` and ``keep`` are in the same order."""
    parts, keep, off = [], [], 0
    for c0, c1, t, u in pieces:
        t, u = max(t, s0), min(u, s1)
        if t >= u:
            continue
        parts.append((max(h0, t - r) - h0, min(h1, u + r) - h0))
        keep.append((off, off + (u - t) * (c1 - c0), t, u, c0, c1))
        off += (u - t) * (c1 - c0)
    return parts, keep, off
