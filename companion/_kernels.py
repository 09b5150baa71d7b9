"""Compiled inner loops of the planner and the recognition (Cython, pure-Python mode).

``pip install`` compiles this file into an extension module of the same name (see
``setup.py``), which Python then imports in its place.  Each function here does, beam by
beam, the same floating-point operations in the same order as the vectorised NumPy code
it stands in for, so the two give the same answers; the callers use it only when
:data:`COMPILED` is true, and otherwise run their NumPy code (a machine without a C
compiler loses speed, nothing else).  ``tests/unit/test_kernels.py`` holds both to the
same results on the recorded scans.

Angles are degrees counter-clockwise from the bow, as in the callers.
"""
from __future__ import annotations

import cython
import numpy as np

if cython.compiled:
    from cython.cimports.libc.math import ceil, floor
else:  # pragma: no cover - the interpreted module is never used for speed
    from math import ceil, floor

#: True in the compiled module, False when this file runs as plain Python.
COMPILED = cython.compiled


@cython.boundscheck(False)
@cython.wraparound(False)
@cython.cdivision(True)
def free_from_edges(k_all: cython.const[cython.double][:], beta: cython.const[cython.double][:, :],
                    gamma: cython.const[cython.double][:, :], inv_step: cython.double,
                    m: cython.Py_ssize_t) -> np.ndarray:
    """The second half of :func:`companion.planning.safety_zone._free_on_grid`, interval by interval.

    ``k_all``: each column's grid heading (whole numbers in [0, m)); ``beta``, ``gamma``:
    (rows, columns) edge angles, degrees.  A column blocks, in its row, the grid sectors
    ``k - B .. k - G`` and ``k + G .. k + B`` (mod m, at most m of them) with
    ``B = floor(β/step + 1/2)`` and ``G = ceil(γ/step - 1/2)``, when ``γ <= β``.
    Returns the (rows, m) bool array of grid headings no interval touches.
    """
    rows: cython.Py_ssize_t = beta.shape[0]
    cols: cython.Py_ssize_t = beta.shape[1]
    out = np.empty((rows, m), dtype=np.uint8)
    free: cython.uchar[:, :] = out
    marks_arr = np.empty(m + 1, dtype=np.int64)
    marks: cython.longlong[:] = marks_arr
    i: cython.Py_ssize_t
    c: cython.Py_ssize_t
    j: cython.Py_ssize_t
    b_bins: cython.double
    g_bins: cython.double
    span: cython.double
    kc: cython.double
    count: cython.longlong
    for i in range(rows):
        for j in range(m + 1):
            marks[j] = 0
        for c in range(cols):
            if not gamma[i, c] <= beta[i, c]:
                continue
            kc = k_all[c]
            b_bins = floor(beta[i, c] * inv_step + 0.5)
            g_bins = ceil(gamma[i, c] * inv_step - 0.5)
            span = b_bins - g_bins
            if span > m - 1:
                span = m - 1
            span += 1.0
            _mark(marks, cython.cast(cython.longlong, (kc + m) - b_bins), cython.cast(cython.longlong, span), m)
            _mark(marks, cython.cast(cython.longlong, kc + g_bins), cython.cast(cython.longlong, span), m)
        count = 0
        for j in range(m):
            count += marks[j]
            free[i, j] = count == 0
    return out.view(np.bool_)


@cython.cfunc
@cython.inline
@cython.boundscheck(False)
@cython.wraparound(False)
@cython.cdivision(True)
def _mark(marks: cython.longlong[:], start: cython.longlong, span: cython.longlong, m: cython.Py_ssize_t) -> cython.void:
    """Count the grid sectors ``start .. start + span - 1`` (mod m, span <= m) as covered."""
    s: cython.longlong = start % m
    if s < 0:
        s += m
    end: cython.longlong = s + span
    marks[s] += 1
    if end <= m:
        marks[end] -= 1
    else:
        marks[m] -= 1
        marks[0] += 1
        marks[end - m] -= 1


@cython.cfunc
@cython.boundscheck(False)
@cython.wraparound(False)
def _true_positions(mask: cython.uchar[:], n: cython.Py_ssize_t, out: cython.longlong[:]) -> cython.Py_ssize_t:
    """Write the positions ``i < n`` where ``mask[i]`` into ``out``; return how many."""
    count: cython.Py_ssize_t = 0
    i: cython.Py_ssize_t
    for i in range(n):
        if mask[i]:
            out[count] = i
            count += 1
    return count


@cython.cfunc
@cython.boundscheck(False)
@cython.wraparound(False)
def _pairwise_sum(a: cython.double[:], lo: cython.Py_ssize_t, n: cython.Py_ssize_t) -> cython.double:
    """NumPy's pairwise summation of ``a[lo:lo + n]`` (the order ``np.add.reduce`` adds in)."""
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    res: cython.double
    r: cython.double[8]
    n2: cython.Py_ssize_t
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    if n <= 128:
        for j in range(8):
            r[j] = a[lo + j]
        i = 8
        while i < n - (n % 8):
            for j in range(8):
                r[j] += a[lo + i + j]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(a, lo, n2) + _pairwise_sum(a, lo + n2, n - n2)


@cython.cfunc
@cython.boundscheck(False)
@cython.wraparound(False)
@cython.cdivision(True)
def _segment_stats(rv: cython.double[:], starts: cython.uchar[:], size: cython.Py_ssize_t, first: cython.longlong[:],
                   counts: cython.longlong[:], means: cython.double[:], maxdev: cython.double[:],
                   mins: cython.double[:]) -> cython.Py_ssize_t:
    """Per run of ``rv[:size]`` (runs begin where ``starts``): first position, beam count,
    mean (``np.add.reduceat`` over the count), largest deviation from it, smallest range.
    Returns the number of runs."""
    n_seg: cython.Py_ssize_t = _true_positions(starts, size, first)
    i: cython.Py_ssize_t
    s: cython.Py_ssize_t
    e: cython.Py_ssize_t
    mean: cython.double
    dev: cython.double
    worst: cython.double
    low: cython.double
    for s in range(n_seg):
        e = first[s + 1] if s + 1 < n_seg else size
        counts[s] = e - first[s]
        mean = (rv[first[s]] + _pairwise_sum(rv, first[s] + 1, counts[s] - 1)) / counts[s]
        means[s] = mean
        worst = 0.0
        low = rv[first[s]]
        for i in range(first[s], e):
            dev = rv[i] - mean
            if dev < 0.0:
                dev = -dev
            if dev > worst:
                worst = dev
            if rv[i] < low:
                low = rv[i]
        maxdev[s] = worst
        mins[s] = low
    return n_seg


@cython.boundscheck(False)
@cython.wraparound(False)
@cython.cdivision(True)
def scan_runs(r: cython.double[:], valid: cython.uchar[:], eta2: cython.double, fill_gap_beams: cython.Py_ssize_t,
              split_spread_failures: cython.bint, full_circle: cython.bint) -> tuple:
    """The runs of :func:`companion.perception.obstacles.recognise_obstacles`, beam by beam.

    ``r``: ranges with NaN where ``valid`` is false (both filled in place across short
    dropouts, as ``_fill_dropouts`` does).  Returns ``(r, shift, idx, first, counts,
    means, maxdev, mins)``: the ranges rotated to start at beam ``shift`` (so no run wraps
    through the ends), the beams with a return in that order, and per run its first
    position in ``idx``, beam count, mean range, largest deviation from the mean and
    smallest range; the arrays are empty when no beam has a return.
    """
    n: cython.Py_ssize_t = r.shape[0]
    idx_arr = np.empty(n, dtype=np.int64)
    idx: cython.longlong[:] = idx_arr
    size: cython.Py_ssize_t
    i: cython.Py_ssize_t
    a: cython.Py_ssize_t
    c: cython.Py_ssize_t
    p: cython.Py_ssize_t
    q: cython.Py_ssize_t
    gap: cython.Py_ssize_t
    rp: cython.double
    rq: cython.double
    d: cython.double
    size = _true_positions(valid, n, idx)
    if fill_gap_beams > 0 and 0 < size < n:
        filled: cython.Py_ssize_t = 0
        for a in range(size - 1):
            p = idx[a]
            q = idx[a + 1]
            gap = q - p - 1
            if 0 < gap <= fill_gap_beams:
                rp = r[p]
                rq = r[q]
                d = rq - rp
                if (d if d >= 0.0 else -d) <= eta2:
                    for c in range(p + 1, q):
                        r[c] = rp + d * cython.cast(cython.double, c - p) / cython.cast(cython.double, q - p)
                        valid[c] = 1
                    filled += 1
        if filled:
            size = _true_positions(valid, n, idx)
    r_arr = np.asarray(r)
    empty_i = np.empty(0, dtype=np.int64)
    if size == 0:
        return r_arr, 0, empty_i, empty_i, empty_i, np.empty(0), np.empty(0), np.empty(0)
    rv_arr = np.empty(size)
    rv: cython.double[:] = rv_arr
    starts_arr = np.empty(size, dtype=np.uint8)
    starts: cython.uchar[:] = starts_arr
    for i in range(size):
        rv[i] = r[idx[i]]
    starts[0] = 1
    for i in range(1, size):
        d = rv[i] - rv[i - 1]
        starts[i] = (d if d >= 0.0 else -d) > eta2 or idx[i] - idx[i - 1] != 1
    shift: cython.Py_ssize_t = 0
    j: cython.Py_ssize_t = 0
    d = r[0] - r[n - 1]
    if full_circle and (d if d >= 0.0 else -d) <= eta2:  # a run wraps through the ends (NaN: no)
        for i in range(size - 1, 0, -1):
            if starts[i]:
                j = i
                break
        if j:
            shift = idx[j]
            r_arr = np.concatenate((r_arr[shift:], r_arr[:shift]))
            idx_arr = np.concatenate((idx_arr[j:size] - shift, idx_arr[:j] + (n - shift)))
            idx = idx_arr
            rv_arr = np.concatenate((rv_arr[j:], rv_arr[:j]))
            rv = rv_arr
            starts_arr = np.concatenate((starts_arr[j:], starts_arr[:j]))
            starts = starts_arr
            starts[size - j] = 0  # the last and the first beam are one run
    first_arr = np.empty(size, dtype=np.int64)
    counts_arr = np.empty(size, dtype=np.int64)
    means_arr = np.empty(size)
    maxdev_arr = np.empty(size)
    mins_arr = np.empty(size)
    first: cython.longlong[:] = first_arr
    counts: cython.longlong[:] = counts_arr
    means: cython.double[:] = means_arr
    maxdev: cython.double[:] = maxdev_arr
    mins: cython.double[:] = mins_arr
    n_seg: cython.Py_ssize_t = _segment_stats(rv, starts, size, first, counts, means, maxdev, mins)
    failing: cython.bint = False
    for a in range(n_seg):
        if maxdev[a] > eta2:
            failing = True
    if split_spread_failures and failing:
        # Cut failing runs where the range has drifted by η2 since the piece began (the
        # running sum over all beams, less its value at the run's first beam).
        travel: cython.double = 0.0
        base: cython.double = 0.0
        piece: cython.double
        prev_piece: cython.double = 0.0
        seg: cython.Py_ssize_t = -1
        for i in range(size):
            if starts[i]:
                seg += 1
                # the step into a run's first beam counts as 0
            else:
                d = rv[i] - rv[i - 1]
                travel += d if d >= 0.0 else -d
            if starts[i]:
                base = travel
            piece = floor((travel - base) / eta2)
            if i > 0 and piece != prev_piece and maxdev[seg] > eta2:
                starts[i] = 1
            prev_piece = piece
        n_seg = _segment_stats(rv, starts, size, first, counts, means, maxdev, mins)
    return (r_arr, shift, idx_arr[:size], first_arr[:n_seg], counts_arr[:n_seg], means_arr[:n_seg],
            maxdev_arr[:n_seg], mins_arr[:n_seg])
