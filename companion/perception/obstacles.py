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
- whether a scan is a full circle is decided from its coverage, not from its last angle
  (:func:`covers_full_circle`): scanners' drivers drop beams with no return, so a 1°
  scan of the whole circle often ends at 358° or 355°; such a scan is a full circle
  whose last beams saw nothing, while a 270° scanner leaves an unseen wedge;
- a run that fails the spread test (a wall seen at a slant: the range drifts smoothly
  beyond ±η2) is, with ``split_spread_failures``, cut into pieces whose total range
  variation stays under η2, each tested again — the paper drops the whole run (Fig. 7,
  right), which lets slanted walls vanish; ``split_spread_failures = False`` is the
  paper's rule;
- a dropout (up to ``fill_gap_beams`` beams with no return between two returns that
  agree within η2) is filled by interpolation: a lost beam in a wall is not a gap to
  steer into (the paper's rule, ``fill_gap_beams = 0``, makes it a one-beam zone).

What depends on the beam angles alone (their checks, the spacing, trigonometric and
sector tables) is computed once per set of angles and cached (:func:`scan_geometry`):
a scanner sends the same angles every revolution.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.param_schema import ParamSet, param
from companion.perception import _kernels
from companion.types import frozen_constructor

_NO_MASK = np.empty(0, dtype=np.uint8)  # no masked sectors, for the compiled recognition
_NO_BINS = (np.empty(0, dtype=np.int64), np.empty(0), np.empty(0), 0.0)  # no thinning
#: The widest wedge between the last beam and the first (+360°) still taken as beams the
#: driver dropped (no return) rather than a sector the scanner cannot see: a scan that
#: covers 350° or more is a full circle.  Scanners with a blind sector see 270° or less
#: (Hokuyo UST, SICK TiM: 270°; URG-04LX: 240°).
FULL_CIRCLE_MAX_GAP_DEG = 10.0


class ScanError(ValueError):
    """A scan that cannot be a LiDAR revolution: bad shapes, unsorted or non-finite angles."""


@dataclass(frozen=True, slots=True)
class ObstacleParams(ParamSet):
    """Parameters of obstacle recognition (η1, η2 of section 3.4; the rest ours)."""

    eta1_deg: float = param(2.0, lo=0.0, hi=90.0, unit="deg", gcs="OBS_ETA1_DEG",
                            cite="ours (paper: η1 of section 3.4, eq. 8, a beam count; value not given)",
                            doc="an obstacle spans more than this angle")
    eta2_m: float = param(0.3, lo=0.001, hi=10.0, unit="m", gcs="OBS_ETA2_M",
                          cite="ours (paper: η2 of section 3.4, eq. 8; value not given)",
                          doc="the ranges of an obstacle lie within plus or minus this of the run's mean")
    range_min_m: float = param(0.15, lo=0.0, hi=10.0, unit="m", gcs="OBS_RMIN_M",
                               doc="closer returns are the boat itself (hull, mast) and are ignored")
    range_max_m: float = param(12.0, lo=0.1, hi=200.0, unit="m", gcs="OBS_RMAX_M",
                               doc="the scanner's usable range; farther returns are free space")
    mask_sectors_ccw_deg: tuple[tuple[float, float], ...] = param(
        (), kind="sectors", unit="deg", doc="sectors [start, end] (CCW from the bow) blocked by the boat, e.g. [[170, 190]]")
    split_spread_failures: bool = param(True, gcs="OBS_SPLIT", cite="ours (false: paper, Fig. 7 right)",
                                        doc="cut runs that fail the spread test (slanted walls) into pieces instead of dropping them")
    fill_gap_beams: int = param(2, lo=0, hi=50, gcs="OBS_FILL_GAP", cite="ours (0: paper, a dropout is free space)",
                                doc="fill dropouts of up to this many beams between agreeing returns")

    def _check(self) -> None:
        if not self.range_min_m < self.range_max_m:
            self._refuse("range_max_m", f"must exceed range_min_m, got range_min_m {self.range_min_m}, range_max_m {self.range_max_m}")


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


@dataclass(frozen=True, slots=True, eq=False)
class Recognition:
    """The result of :func:`recognise_obstacles`: the obstacles and the prepared scan.

    The prepared arrays are rotated (full scans whose first and last beams belong to one
    run) so that no run straddles their ends, and their angles are unwrapped (strictly
    ascending).  The obstacles are held as arrays (``first_pos``/``last_pos`` are
    prepared positions); :attr:`obstacles` builds the :class:`Obstacle` tuples, which the
    control loop does not need.  The runs of returns (``run_beam_index``, ``run_kept``,
    ``run_counts``) list every beam with a return in prepared order and, per run, whether
    it is an obstacle and how many beams it has.  The arrays are read-only or owned by
    the result (the prepared angles may be a view of a table shared by every scan with
    the same beam angles).
    """

    full_circle: bool
    spacing_deg: float
    first_angle_deg: float  # the input's first angle: its convention's origin
    angles_deg: np.ndarray  # prepared (rotated, unwrapped) angles
    ranges_m: np.ndarray  # prepared ranges, NaN where ignored / no return
    shift: int  # prepared position k is input beam (k + shift) % n
    eta1_beams: int
    first_pos: np.ndarray
    last_pos: np.ndarray
    range_m: np.ndarray
    min_range_m: np.ndarray
    n_beams_per_obstacle: np.ndarray
    geometry: ScanGeometry  # the beam-angle tables
    run_beam_index: np.ndarray  # prepared positions of the beams with a return, ascending
    run_kept: np.ndarray  # bool per run: an obstacle
    run_counts: np.ndarray  # beams per run

    @property
    def n_beams(self) -> int:
        return int(self.angles_deg.size)

    @property
    def unseen_sector_ccw_deg(self) -> tuple[float, float] | None:
        """The sector the scan does not see, from its last beam to its first + 360° (None:
        a full circle)."""
        if self.full_circle:
            return None
        return float(self.angles_deg[-1]), float(self.angles_deg[0]) + 360.0

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        n = self.angles_deg.size
        return tuple(map(
            Obstacle, self.angles_deg[self.first_pos].tolist(), self.angles_deg[self.last_pos].tolist(),
            self.range_m.tolist(), self.min_range_m.tolist(), self.n_beams_per_obstacle.tolist(),
            ((self.first_pos + self.shift) % n).tolist(), ((self.last_pos + self.shift) % n).tolist()))

    @property
    def obstacle_beam_index(self) -> np.ndarray:
        """Prepared positions of the beams of recognised obstacles, ascending.

        An obstacle's beams are consecutive prepared positions ``first_pos .. last_pos``.
        """
        return self.run_beam_index[self.run_kept.repeat(self.run_counts)]

    def prepared_cos_sin(self) -> tuple[np.ndarray, np.ndarray]:
        """cos and sin of the prepared angles, one per beam (read-only)."""
        c, s = self.geometry.cos_sin2()
        n = self.angles_deg.size
        return c[self.shift:self.shift + n], s[self.shift:self.shift + n]


_new_recognition = frozen_constructor(Recognition)  # every field given: Recognition(...) without its per-field setattr


class ScanGeometry:
    """What a scan's beam angles alone determine, computed once per set of angles.

    A scanner sends the same beam angles in every revolution, so the checks, the beam
    spacing and the trigonometric tables are cached (:func:`scan_geometry`).  Tables
    over ``angles2`` (the angles followed by the angles + 360°) serve every rotation of
    a full scan: prepared position ``k`` of a scan rotated by ``shift`` is entry
    ``k + shift``, bit for bit what the same function of the prepared angle gives.
    All arrays are read-only.
    """

    __slots__ = ("n", "first_angle_deg", "spacing_deg", "full_circle", "angles_deg", "angles2_deg", "_masks",
                 "_cos2", "_sin2", "_bins")

    def __init__(self, angles_deg: np.ndarray, spacing_deg: float, full_circle: bool) -> None:
        angles = np.array(angles_deg, dtype=float)
        angles.setflags(write=False)
        self.n = int(angles.size)
        self.first_angle_deg = float(angles[0])
        self.spacing_deg = spacing_deg
        self.full_circle = full_circle
        self.angles_deg = angles
        angles2 = np.concatenate((angles, angles + 360.0))
        angles2.setflags(write=False)
        self.angles2_deg = angles2
        self._masks: dict[tuple[tuple[float, float], ...], np.ndarray] = {}
        self._cos2: np.ndarray | None = None
        self._sin2: np.ndarray | None = None
        self._bins: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, float]] = {}

    def unmasked(self, sectors: tuple[tuple[float, float], ...]) -> np.ndarray:
        """Beams outside every masked sector (bool, one per input beam)."""
        mask = self._masks.get(sectors)
        if mask is None:
            mask = np.ones(self.n, dtype=bool)
            for lo_deg, hi_deg in sectors:
                mask &= (self.angles_deg - lo_deg) % 360.0 > (hi_deg - lo_deg) % 360.0
            mask.setflags(write=False)
            if len(self._masks) >= 8:
                self._masks.clear()
            self._masks[sectors] = mask
        return mask

    def cos_sin2(self) -> tuple[np.ndarray, np.ndarray]:
        """cos and sin of ``angles2`` (as ``np.cos(np.radians(a))``)."""
        if self._cos2 is None:
            th = np.radians(self.angles2_deg)
            c, s = np.cos(th), np.sin(th)
            c.setflags(write=False)
            s.setflags(write=False)
            self._cos2, self._sin2 = c, s
        return self._cos2, self._sin2  # type: ignore[return-value]

    def bins2(self, bin_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Sector index of each ``angles2`` entry for sectors of ``bin_deg`` centred on its
        multiples, with the cos and sin of each sector centre (as ``np.cos(c * (1 / (180/π)))``)."""
        entry = self._bins.get(bin_deg)
        if entry is None:
            idx = np.floor(self.angles2_deg * (1.0 / bin_deg) + 0.5).astype(np.int64)
            th = (idx * bin_deg) * (1.0 / (180.0 / math.pi))
            c, s = np.cos(th), np.sin(th)
            for a in (idx, c, s):
                a.setflags(write=False)
            if len(self._bins) >= 8:
                self._bins.clear()
            entry = self._bins[bin_deg] = (idx, c, s, bin_deg)
        return entry


_GEOMETRY_CACHE: dict[bytes, ScanGeometry] = {}
_GEOMETRY_CACHE_SIZE = 8


def scan_geometry(angles: np.ndarray) -> ScanGeometry:
    """The checked :class:`ScanGeometry` of 1-D beam angles (cached on their values).

    Raises
    ------
    ScanError
        If the angles are not finite, not strictly ascending or span 360° or more.
    """
    key = angles.tobytes()
    geometry = _GEOMETRY_CACHE.get(key)
    if geometry is None:
        spacing = _checked_spacing(angles)
        full_circle = covers_full_circle(float(angles[0]), float(angles[-1]), spacing)
        geometry = ScanGeometry(angles, spacing, full_circle)
        if len(_GEOMETRY_CACHE) >= _GEOMETRY_CACHE_SIZE:
            _GEOMETRY_CACHE.pop(next(iter(_GEOMETRY_CACHE)))
        _GEOMETRY_CACHE[key] = geometry
    return geometry


def covers_full_circle(first_angle_deg: float, last_angle_deg: float, spacing_deg: float) -> bool:
    """Whether ascending beams from ``first_angle_deg`` to ``last_angle_deg`` (CCW, spanning
    less than 360°) at ``spacing_deg`` are a full revolution.

    The wedge from the last beam round to the first is ``gap = first + 360 − last``.  The
    scan is a full circle when that gap is no wider than 1.5 beam spacings (no beam
    missing) or than :data:`FULL_CIRCLE_MAX_GAP_DEG` (the trailing beams were dropped
    for want of a return: a 1° scan ending at 355° is a full circle, and its last beams
    saw nothing).  A wider gap is a sector the scanner does not see.
    """
    gap_deg = float(first_angle_deg) + 360.0 - float(last_angle_deg)
    return gap_deg <= max(1.5 * spacing_deg, FULL_CIRCLE_MAX_GAP_DEG)


def _as_scan(angles_ccw_deg, ranges_m) -> tuple[np.ndarray, np.ndarray]:
    angles = np.asarray(angles_ccw_deg, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    if angles.ndim != 1 or ranges.shape != angles.shape:
        raise ScanError(f"angles and ranges must be 1-D and equally long, got {angles.shape} and {ranges.shape}")
    if angles.size < 3:
        raise ScanError(f"a scan needs at least 3 beams, got {angles.size}")
    return angles, ranges


def _checked_spacing(angles: np.ndarray) -> float:
    """The beam spacing of valid angles; raises :class:`ScanError` for invalid ones."""
    steps = angles[1:] - angles[:-1]
    ascending = bool((steps > 0.0).all())
    if not (ascending and math.isfinite(angles[-1] - angles[0])):
        if not np.isfinite(angles).all():
            raise ScanError("beam angles must be finite")
        bad = int(np.flatnonzero(steps <= 0.0)[0])
        raise ScanError(f"beam angles must be strictly ascending, beam {bad + 1} at {angles[bad + 1]} deg follows {angles[bad]} deg")
    if angles[-1] - angles[0] >= 360.0:
        raise ScanError(f"a scan spans less than 360 deg, got {angles[0]}..{angles[-1]} deg")
    return beam_spacing_deg(steps)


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
    angles, ranges = _as_scan(angles_ccw_deg, ranges_m)
    geo = scan_geometry(angles)
    n = geo.n
    spacing = geo.spacing_deg
    lo = params.range_min_m if params.range_min_m > 0.0 else 5e-324
    eta2 = params.eta2_m
    eta1_beams = max(1, int(round(params.eta1_deg / spacing))) if params.eta1_deg > 0.0 else 0
    unmasked = geo.unmasked(params.mask_sectors_ccw_deg).view(np.uint8) if params.mask_sectors_ccw_deg else _NO_MASK
    (r, shift, idx, kept, counts, first_pos, last_pos, mean_m, min_m, kept_counts) = _kernels.recognise_runs(
        ranges, lo, params.range_max_m, unmasked, eta2, eta1_beams, params.fill_gap_beams,
        params.split_spread_failures, geo.full_circle)
    if idx.size == 0:
        empty = np.empty(0, dtype=np.int64)
        return _new_recognition(geo.full_circle, spacing, geo.first_angle_deg, geo.angles2_deg[:n], r, 0,
                                eta1_beams, empty, empty, np.empty(0), np.empty(0), empty, geo, empty,
                                np.empty(0, dtype=bool), empty)
    return _new_recognition(geo.full_circle, spacing, geo.first_angle_deg, geo.angles2_deg[shift:shift + n], r,
                            shift, eta1_beams, first_pos, last_pos, mean_m, min_m, kept_counts, geo, idx, kept, counts)


def obstacle_beam_mask(rec: Recognition) -> np.ndarray:
    """Which prepared beams belong to a recognised obstacle (bool, one per beam)."""
    mask = np.zeros(rec.angles_deg.size, dtype=bool)
    mask[rec.obstacle_beam_index] = True
    return mask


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
    a, r, _ = obstacle_points_with_trig(rec, max_range_m, bin_deg)
    return a, r


def obstacle_points_with_trig(rec: Recognition, max_range_m: float, bin_deg: float = 0.5
                              ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """:func:`obstacle_points`, with ``(cos, sin, k)`` of each thinned point when the scan's
    tables give them (else None): ``np.cos(angle * (1 / (180/π)))``, the sine, and the
    sector index ``k`` (the angle is ``k·bin_deg``)."""
    thin = rec.spacing_deg < bin_deg
    table, c, s, _ = rec.geometry.bins2(bin_deg) if thin else _NO_BINS
    pos, r, a, near_r, cos_k, sin_k, k = _kernels.thinned_points(
        rec.run_beam_index, rec.run_kept.view(np.uint8), rec.run_counts, rec.ranges_m, max_range_m, table, rec.shift,
        c, s, bin_deg, thin)
    if not thin or pos.size < 2:
        return rec.angles_deg[pos], r, None
    return a, near_r, (cos_k, sin_k, k)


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
    cos2, sin2 = rec.geometry.cos_sin2()
    nearest = _kernels.corridor_nearest(rec.run_beam_index, rec.run_kept.view(np.uint8), rec.run_counts, rec.ranges_m,
                                        cos2, sin2, rec.shift, half_width_m)
    return None if nearest == math.inf else nearest
