"""Obstacle recognition in one 2D LiDAR scan (section 3.4, eq. 8-9, Fig. 7).

A scan is N beams at angles α_i counter-clockwise from the bow (eq. 8; any range of
values, ascending).  An **obstacle** is a run of consecutive beams st..ed with more than
η1 beams, all of whose ranges lie within ±η2 of the run's mean range d̄; it is stored as
Ob_j = [α_st, α_ed, d̄] (eq. 9).  How the paper cuts the scan into runs is not said; here a
run ends at a beam with no return or where the range jumps by more than η2 between
neighbours (the edge of an object).

Beyond the paper, and all without a Python loop over beams:

- beams that return nothing (0, ±inf, NaN, beyond ``range_max_m``) are free space;
- beams that hit the boat itself (closer than ``range_min_m``, or inside a masked
  sector) are ignored like beams with no return;
- η1 is an angle (``eta1_deg``), turned into a beam count with the scan's own spacing,
  so it means the same at 360 and at 8000 beams;
- in a full 360° scan an obstacle straddling the start/end of the beam array is one
  obstacle: the scan is rotated to start at a run boundary before runs are labelled;
- a run that fails the spread test (a wall seen at a slant: the range drifts smoothly
  beyond ±η2) is, with ``split_spread_failures``, cut into pieces whose total range
  variation stays under η2, each tested again — the paper drops the whole run (Fig. 7,
  right), which lets slanted walls vanish; ``split_spread_failures = False`` is the
  paper's rule;
- a dropout (up to ``fill_gap_beams`` beams with no return between two returns that
  agree within η2) is filled by interpolation: a lost beam in a wall is not a gap to
  steer into (the paper's rule, ``fill_gap_beams = 0``, makes it a one-beam zone).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class ScanError(ValueError):
    """A scan that cannot be a LiDAR revolution: bad shapes, unsorted or non-finite angles."""


@dataclass(frozen=True, slots=True)
class ObstacleParams:
    """Parameters of obstacle recognition (η1, η2 of section 3.4; the rest ours)."""

    eta1_deg: float = 2.0
    eta2_m: float = 0.3
    range_min_m: float = 0.15
    range_max_m: float = 12.0
    mask_sectors_ccw_deg: tuple[tuple[float, float], ...] = ()
    split_spread_failures: bool = True
    fill_gap_beams: int = 2

    def __post_init__(self) -> None:
        if not 0 <= self.fill_gap_beams <= 50:
            raise ScanError(f"fill_gap_beams must be within 0..50, got {self.fill_gap_beams}")
        if not (math.isfinite(self.eta1_deg) and self.eta1_deg >= 0.0):
            raise ScanError(f"eta1_deg must be >= 0, got {self.eta1_deg}")
        if not (math.isfinite(self.eta2_m) and self.eta2_m > 0.0):
            raise ScanError(f"eta2_m must be > 0, got {self.eta2_m}")
        if not (0.0 <= self.range_min_m < self.range_max_m):
            raise ScanError(f"need 0 <= range_min_m < range_max_m, got {self.range_min_m}, {self.range_max_m}")
        for sector in self.mask_sectors_ccw_deg:
            if len(sector) != 2 or not all(math.isfinite(a) for a in sector):
                raise ScanError(f"a masked sector is a pair of finite angles, got {sector}")


class Obstacle(NamedTuple):
    """Ob_j = [α_st, α_ed, d] (eq. 9), plus what the controller needs.

    Angles are counter-clockwise from the bow, ``end_ccw_deg >= start_ccw_deg`` (in a
    full scan the pair may run past 360° or the scan's first angle: it is unwrapped).
    ``start_index``/``end_index`` are beam indices in the input array.  (Immutable; a
    named tuple because a scan makes dozens of them and they must be cheap to build.)
    """

    start_ccw_deg: float
    end_ccw_deg: float
    range_m: float
    min_range_m: float
    n_beams: int
    start_index: int
    end_index: int


class Recognition:
    """The result of :func:`recognise_obstacles` and the prepared scan it worked on.

    The prepared arrays are rotated (full scans whose first and last beams belong to one
    run) so that no run straddles their ends, and their angles are unwrapped (strictly
    ascending).  The obstacles are held as arrays (``first_pos``/``last_pos`` are
    prepared positions, for the zone builder); :attr:`obstacles` builds the
    :class:`Obstacle` tuples on first use, since the control loop does not need them.
    Treat instances as immutable.
    """

    __slots__ = ("full_circle", "spacing_deg", "first_angle_deg", "angles_deg", "ranges_m", "shift", "eta1_beams",
                 "first_pos", "last_pos", "range_m", "min_range_m", "n_beams_per_obstacle", "_obstacles")

    def __init__(self, full_circle: bool, spacing_deg: float, first_angle_deg: float, angles_deg: np.ndarray,
                 ranges_m: np.ndarray, shift: int, eta1_beams: int, first_pos: np.ndarray, last_pos: np.ndarray,
                 range_m: np.ndarray, min_range_m: np.ndarray, n_beams_per_obstacle: np.ndarray) -> None:
        self.full_circle = full_circle
        self.spacing_deg = spacing_deg
        self.first_angle_deg = first_angle_deg  # the input's first angle: its convention's origin
        self.angles_deg = angles_deg  # prepared (rotated, unwrapped) angles
        self.ranges_m = ranges_m  # prepared ranges, NaN where ignored / no return
        self.shift = shift  # prepared position k is input beam (k + shift) % n
        self.eta1_beams = eta1_beams
        self.first_pos = first_pos
        self.last_pos = last_pos
        self.range_m = range_m
        self.min_range_m = min_range_m
        self.n_beams_per_obstacle = n_beams_per_obstacle
        self._obstacles: tuple[Obstacle, ...] | None = None

    @property
    def n_beams(self) -> int:
        return int(self.angles_deg.size)

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        if self._obstacles is None:
            n = self.angles_deg.size
            self._obstacles = tuple(map(
                Obstacle, self.angles_deg[self.first_pos].tolist(), self.angles_deg[self.last_pos].tolist(),
                self.range_m.tolist(), self.min_range_m.tolist(), self.n_beams_per_obstacle.tolist(),
                ((self.first_pos + self.shift) % n).tolist(), ((self.last_pos + self.shift) % n).tolist()))
        return self._obstacles


def _validated(angles_ccw_deg, ranges_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    angles = np.asarray(angles_ccw_deg, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    if angles.ndim != 1 or ranges.shape != angles.shape:
        raise ScanError(f"angles and ranges must be 1-D and equally long, got {angles.shape} and {ranges.shape}")
    if angles.size < 3:
        raise ScanError(f"a scan needs at least 3 beams, got {angles.size}")
    steps = angles[1:] - angles[:-1]
    ascending = bool((steps > 0.0).all())
    if not (ascending and math.isfinite(angles[-1] - angles[0])):
        if not np.isfinite(angles).all():
            raise ScanError("beam angles must be finite")
        bad = int(np.flatnonzero(steps <= 0.0)[0])
        raise ScanError(f"beam angles must be strictly ascending, beam {bad + 1} at {angles[bad + 1]} deg follows {angles[bad]} deg")
    if angles[-1] - angles[0] >= 360.0:
        raise ScanError(f"a scan spans less than 360 deg, got {angles[0]}..{angles[-1]} deg")
    return angles, ranges, steps


def sort_beams(angles_ccw_deg, ranges_m) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Put a scan's beams in ascending angle order, merging beams at the same angle.

    Real scanners deliver a few beams out of order (angle jitter, a revolution read from
    the middle); the planner needs strictly ascending angles.  Beams at equal angles keep
    the nearest return (the cautious choice; NaN counts as no return).

    Returns
    -------
    (angles, ranges, n_moved, n_merged)
        The sorted scan, how many beams were out of order and how many were merged.
    """
    angles = np.asarray(angles_ccw_deg, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    if angles.ndim != 1 or ranges.shape != angles.shape:
        raise ScanError(f"angles and ranges must be 1-D and equally long, got {angles.shape} and {ranges.shape}")
    order = np.argsort(angles, kind="stable")
    n_moved = int(np.count_nonzero(order != np.arange(angles.size)))
    a, r = angles[order], ranges[order]
    same = np.concatenate(([False], np.diff(a) == 0.0))
    n_merged = int(np.count_nonzero(same))
    if n_merged:
        group = np.cumsum(~same) - 1
        merged = np.full(group[-1] + 1, np.inf)
        np.minimum.at(merged, group, np.where(np.isnan(r), np.inf, r))
        a = a[~same]
        r = np.where(np.isinf(merged), np.nan, merged)
    return a, r, n_moved, n_merged


def beam_spacing_deg(steps: np.ndarray) -> float:
    """The scan's beam spacing: the lower median of the angle steps (robust to gaps)."""
    k = (steps.size - 1) // 2
    return float(np.partition(steps, k)[k])


def valid_returns(angles: np.ndarray, ranges: np.ndarray, params: ObstacleParams) -> np.ndarray:
    """Beams with a usable return: finite, inside [range_min, range_max], not masked."""
    lo = params.range_min_m if params.range_min_m > 0.0 else 5e-324
    valid = ranges >= lo  # NaN compares False
    valid &= ranges <= params.range_max_m  # so does +inf
    for lo_deg, hi_deg in params.mask_sectors_ccw_deg:
        valid &= (angles - lo_deg) % 360.0 > (hi_deg - lo_deg) % 360.0
    return valid


def recognise_obstacles(angles_ccw_deg, ranges_m, params: ObstacleParams = ObstacleParams()) -> Recognition:
    """Recognise obstacles in one scan (Fig. 7).

    Parameters
    ----------
    angles_ccw_deg : array (N,)
        Beam angles, counter-clockwise from the bow, strictly ascending, spanning < 360°.
    ranges_m : array (N,)
        Ranges; 0, ±inf, NaN or beyond ``range_max_m`` mean no return (free).
    params : ObstacleParams
    """
    angles, ranges, steps = _validated(angles_ccw_deg, ranges_m)
    n = angles.size
    first_angle = float(angles[0])
    spacing = beam_spacing_deg(steps)
    full_circle = float(angles[-1]) - first_angle + 1.5 * spacing >= 360.0
    valid = valid_returns(angles, ranges, params)
    r = np.where(valid, ranges, np.nan)
    eta2 = params.eta2_m
    if params.fill_gap_beams > 0:
        _fill_dropouts(r, valid, params.fill_gap_beams, eta2)
    # link[i]: beams i and i+1 belong to one run (both return, no jump beyond η2).
    link = np.abs(r[1:] - r[:-1]) <= eta2  # NaN compares False
    shift = 0
    if full_circle and abs(float(r[0]) - float(r[-1])) <= eta2:  # a run wraps through the ends
        breaks = (~link).nonzero()[0]
        if breaks.size:
            shift = int(breaks[-1]) + 1  # start just after a boundary: no run wraps
            angles = np.concatenate((angles[shift:], angles[:shift] + 360.0))
            r = np.concatenate((r[shift:], r[:shift]))
            valid = np.concatenate((valid[shift:], valid[:shift]))
            link = np.concatenate((link[shift:], [True], link[: shift - 1]))
    eta1_beams = max(1, int(round(params.eta1_deg / spacing))) if params.eta1_deg > 0.0 else 0

    idx = valid.nonzero()[0]
    if idx.size == 0:
        empty = np.empty(0, dtype=int)
        return Recognition(full_circle, spacing, first_angle, angles, r, shift, eta1_beams, empty, empty,
                           np.empty(0), np.empty(0), empty)
    rv = r[idx]
    starts = np.empty(idx.size, dtype=bool)
    starts[0] = True
    starts[1:] = ~link[idx[1:] - 1]
    first, counts, means, maxdev = _segment_stats(rv, starts)

    failing_runs = maxdev > eta2
    if params.split_spread_failures and failing_runs.any():
        # Cut failing runs where the range has drifted by η2 since the piece began:
        # total variation below η2 keeps every range within ±η2 of the piece's mean.
        step = np.empty(idx.size)
        step[0] = 0.0
        np.abs(rv[1:] - rv[:-1], out=step[1:])
        step[starts] = 0.0
        travel = np.cumsum(step)
        travel -= np.repeat(travel[first], counts)
        piece = np.floor(travel / eta2)
        new_piece = np.empty(idx.size, dtype=bool)
        new_piece[0] = False
        np.not_equal(piece[1:], piece[:-1], out=new_piece[1:])
        starts |= new_piece & np.repeat(failing_runs, counts)
        first, counts, means, maxdev = _segment_stats(rv, starts)

    keep = ((counts > eta1_beams) & (maxdev <= eta2)).nonzero()[0]
    fk = first[keep]
    kept_counts = counts[keep]
    return Recognition(full_circle, spacing, first_angle, angles, r, shift, eta1_beams, idx[fk],
                       idx[fk + kept_counts - 1], means[keep], np.minimum.reduceat(rv, first)[keep], kept_counts)


def _fill_dropouts(r: np.ndarray, valid: np.ndarray, max_beams: int, eta2: float) -> None:
    """Fill, in place, runs of at most ``max_beams`` missing beams between agreeing returns."""
    if valid.all() or not valid.any():
        return
    n = r.size
    pos = np.arange(n)
    prev = np.maximum.accumulate(np.where(valid, pos, -1))
    nxt = np.minimum.accumulate(np.where(valid, pos, n)[::-1])[::-1]
    cand = (~valid & (prev >= 0) & (nxt < n) & (nxt - prev - 1 <= max_beams)).nonzero()[0]
    if cand.size == 0:
        return
    p, q = prev[cand], nxt[cand]
    rp, rq = r[p], r[q]
    ok = np.abs(rq - rp) <= eta2
    cand, p, q, rp, rq = cand[ok], p[ok], q[ok], rp[ok], rq[ok]
    r[cand] = rp + (rq - rp) * (cand - p) / (q - p)
    valid[cand] = True


def _segment_stats(rv: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-segment first position, beam count, mean range and max deviation from the mean."""
    first = starts.nonzero()[0]
    bounds = np.empty(first.size + 1, dtype=first.dtype)
    bounds[:-1] = first
    bounds[-1] = rv.size
    counts = bounds[1:] - first
    means = np.add.reduceat(rv, first) / counts
    dev = rv - means.repeat(counts)
    np.abs(dev, out=dev)
    maxdev = np.maximum.reduceat(dev, first)
    return first, counts, means, maxdev


def obstacle_beam_mask(rec: Recognition) -> np.ndarray:
    """Which prepared beams belong to a recognised obstacle (bool, one per beam)."""
    n = rec.angles_deg.size
    if rec.first_pos.size == 0:
        return np.zeros(n, dtype=bool)
    marks = np.bincount(rec.first_pos, minlength=n + 1) - np.bincount(rec.last_pos + 1, minlength=n + 1)
    return np.cumsum(marks[:-1]) > 0


def obstacle_points(rec: Recognition, max_range_m: float, bin_deg: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The returns of recognised obstacles within ``max_range_m``, thinned for dense scans.

    Beyond the paper: the planner's hull checks work on these points.  A scan finer than
    ``bin_deg`` keeps the nearest return in each sector ``[k - 1/2, k + 1/2)·bin_deg``,
    placed at the sector's centre ``k·bin_deg``, so the cost does not grow with the beam
    count; a user that needs to be conservative widens each point by ``bin_deg / 2``.

    Returns
    -------
    (angles_ccw_deg, ranges_m)
        Unwrapped angles counter-clockwise from the bow (ascending) and ranges, m.
    """
    keep = obstacle_beam_mask(rec)
    keep &= rec.ranges_m <= max_range_m  # NaN compares False
    a = rec.angles_deg[keep]
    r = rec.ranges_m[keep]
    if rec.spacing_deg >= bin_deg or a.size < 2:
        return a, r
    idx = np.floor(a * (1.0 / bin_deg) + 0.5).astype(np.int64)  # sectors centred on multiples of bin_deg
    new_bin = np.empty(idx.size, dtype=bool)
    new_bin[0] = True
    np.not_equal(idx[1:], idx[:-1], out=new_bin[1:])
    starts = new_bin.nonzero()[0]
    return idx[starts] * bin_deg, np.minimum.reduceat(r, starts)


def corridor_clearance_m(rec: Recognition, half_width_m: float) -> float | None:
    """Distance ahead to the nearest obstacle point inside the boat's straight-ahead corridor.

    A point at range r and angle θ from the bow lies at x = r·cos θ ahead and
    y = r·sin θ abeam; it is in the corridor when x > 0 and |y| <= ``half_width_m``.
    Only beams of recognised obstacles count.  Walls parallel to the course are not in
    the corridor, so they do not slow the boat the way the plain nearest distance does.

    Returns
    -------
    float or None
        The smallest x, or None when the corridor is clear.
    """
    if rec.first_pos.size == 0:
        return None
    on_obstacle = obstacle_beam_mask(rec)
    th = np.radians(rec.angles_deg[on_obstacle])
    r = rec.ranges_m[on_obstacle]
    x = r * np.cos(th)
    inside = (x > 0.0) & (np.abs(r * np.sin(th)) <= half_width_m)
    if not inside.any():
        return None
    return float(x[inside].min())
