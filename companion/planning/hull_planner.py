"""Our heading choice: the swept-hull check (beyond section 3.4).

The heading is chosen among candidate headings by a **swept-hull check**: the hull
rectangle, turned to the candidate heading where it stands and then moved straight ahead for a look-ahead distance, must keep a margin from
every recognised obstacle return (and a keep-in line, when the mission has one).  The
check is graded in levels (a wide margin over a long look-ahead down to a thin margin
over a short one); a candidate's cost is its angle to the goal bearing plus a penalty per
level short of the strongest, plus its turn from the bow, plus a switching cost against
the previous choice (hysteresis); a candidate the hull cannot turn to where it stands is
out.  Each return blocks a few intervals of headings, computed in closed form, which are
marked on the candidate grid (:func:`free_headings`).  The planner also gives a speed limit: the free distance ahead of the bow
over a time to collision, and a crawl when the hull is close to anything in any
direction.  :class:`companion.planning.zones.ZoneParams` gives the numbers.

The loops over points and grid headings are compiled (:mod:`companion.planning._kernels`):
the free grid, the levels and turns, the cheapest heading and the hull's distances.  The
points come from perception's
:func:`companion.perception.obstacles.obstacle_points_with_trig`, plus a keep-in line's
points and a partial scan's unseen arc.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from companion.frames import ccw_from_bow_to_cw_bearing_deg
from companion.perception.obstacles import Recognition, obstacle_points_with_trig
from companion.planning import _kernels
from companion.planning.zones import (SafetyZone, ScanPlan, ZoneParams, signed_bearing_ccw,
                                      zone_heading_ccw_deg)
from companion.types import frozen_constructor

_DEG = 180.0 / math.pi


def free_headings(angles_ccw_deg: np.ndarray, ranges_m: np.ndarray, half_widths_m: np.ndarray, fronts_m: np.ndarray,
                  backs_m: np.ndarray | float, step_deg: float, spread_deg: float = 0.0) -> np.ndarray:
    """Grid headings ``k·step`` (k = 0..M-1, CCW from the bow) along which no swept hull
    touches a point, per row (bool, shape (L, M); M = 360 / step).

    The hull, widened to the half width ``w``, stands at the origin turned to a heading
    θ and moves straight along θ: it covers ``-back <= x' <= front`` and ``|y'| <= w``
    in the frame of θ.  A point at range ``r`` and angle ``φ`` lies at ``δ = φ - θ`` in
    that frame, and is covered when

    - ahead (``|δ| <= 90°``): ``r·sin|δ| <= w`` and ``r·cos δ <= front``, i.e.
      ``γ <= |δ| <= β`` with ``β = asin(min(1, w/r))`` and ``γ = acos(min(1, front/r))``:
      the intervals ``[φ - β, φ - γ]`` and ``[φ + γ, φ + β]`` of θ;
    - behind: with ``δ' = 180° - |δ|``, ``r·cos δ' <= back`` and ``r·sin δ' <= w``,
      i.e. ``acos(min(1, back/r)) <= δ' <= β``, which needs ``r² <= back² + w²``: two
      more intervals about ``φ + 180°``.

    Conservative: a grid heading stands for the sector ``±step/2`` about it, and is not
    free when any interval of its row overlaps that sector.  Compiled, point by point
    (:mod:`companion.planning._kernels`).

    Parameters
    ----------
    angles_ccw_deg, ranges_m : array (K,)
        The points, counter-clockwise from the bow, and their ranges, m.
    half_widths_m, fronts_m : array (L,)
        Per row: half width of the swept hull and its front end (look-ahead plus half
        the hull length, plus the margin), m.
    backs_m : array (L,) or float
        Per row: the stern behind the hull's centre (half the hull length, plus the
        margin), m.
    step_deg : float
        Grid step; 360 / step_deg must be an integer.
    spread_deg : float
        Each point stands for any point at its range within ``±spread_deg`` of its angle
        (a thinned scan): every interval is widened by that much.
    """
    w = np.asarray(half_widths_m, dtype=float).reshape(-1, 1)
    back = np.broadcast_to(np.asarray(backs_m, dtype=float), (w.shape[0],)).reshape(-1, 1)
    reach2_m2 = float((back * back + w * w).max())
    m = int(round(360.0 / step_deg))
    return _free_grid(np.ascontiguousarray(angles_ccw_deg, dtype=float), np.ascontiguousarray(ranges_m, dtype=float),
                      w, np.asarray(fronts_m, dtype=float).reshape(-1, 1), back, reach2_m2, spread_deg,
                      1.0 / step_deg, m)


def _free_grid(phi: np.ndarray, r: np.ndarray, w: np.ndarray, front: np.ndarray, back: np.ndarray, reach2_m2: float,
               spread_deg: float, inv_step: float, m: int) -> np.ndarray:
    """:func:`free_headings` on prepared arguments: the columns and the marking compiled,
    ``arcsin`` and ``arccos`` from NumPy (vectorised) in between."""
    sin_beta, cos_gamma, phi_all, n_pts = _kernels.grid_columns(phi, r, w, front, back, reach2_m2)
    np.arcsin(sin_beta, out=sin_beta)
    np.arccos(cos_gamma, out=cos_gamma)
    return _kernels.free_from_arcs(phi_all, sin_beta, cos_gamma, n_pts, spread_deg, inv_step, m)


def grid_levels(free: np.ndarray, n_levels: int, overshoot: float = 0.0) -> np.ndarray:
    """Per grid heading: how many of the first ``n_levels`` rows of ``free`` are free, less
    one, or -1 where the hull cannot turn to it where it stands (row ``n_levels``).

    A heading ``j`` bins from the bow is reachable when every grid heading from the bow
    toward it, the shorter way, for ``j + ceil(overshoot·j)`` bins (a heading controller
    overshoots), is free in the last row.  When the bow itself is not free there (the
    hull is already too close), every heading counts as reachable: there is nothing to
    keep.
    """
    free = np.ascontiguousarray(free, dtype=bool)
    return _kernels.grid_levels(free.view(np.uint8), n_levels, _turn_reach(free.shape[1], float(overshoot)))


@functools.lru_cache(maxsize=32)
def _turn_reach(m: int, overshoot: float) -> np.ndarray:
    """Index into the accumulated free runs for turns of 1 .. m // 2 bins (read-only)."""
    j = np.arange(1, m // 2 + 1)
    reach = np.minimum(j + np.ceil(overshoot * j).astype(np.int64), m - 1) - 1
    reach.setflags(write=False)
    return reach


class _OursTables(NamedTuple):
    """What one parameter set of the planner ``ours`` fixes (see :func:`_ours_tables`)."""

    margins: np.ndarray  # (levels,), weakest first
    looks: np.ndarray  # (levels,)
    pad: np.ndarray  # (levels + 1,): the margins, then the in-place row's
    widths: np.ndarray  # (levels + 1, 1): half width of each row's swept hull
    fronts: np.ndarray  # (levels + 1, 1): front end of each row's swept hull, without a goal
    back: np.ndarray  # (1, 1): the stern behind the centre, every row
    reach2_m2: float  # the largest back² + w²
    m: int  # grid headings
    grid: np.ndarray  # (m,): the grid headings, CCW from the bow
    turn_cost: np.ndarray  # (m,): turn_weight times the grid heading's angle from the bow
    reach_const_m: float  # the parts of the point reach that do not depend on the goal
    level_cost: np.ndarray  # (levels + 1,): level_penalty_deg per level short of the strongest, by level; inf last (level -1)


_OURS_CACHE: dict[tuple[int, float, float], tuple[ZoneParams, _OursTables]] = {}


def _ours_tables(zp: ZoneParams, half_l: float, half_w: float) -> _OursTables:
    """The planner's per-parameter tables, computed once per (params, hull).

    Keyed on the identity of the frozen params (which the entry holds, so the identity
    cannot be reused while cached); the values are those the per-scan code would compute.
    """
    key = (id(zp), half_l, half_w)
    entry = _OURS_CACHE.get(key)
    if entry is not None and entry[0] is zp:
        return entry[1]
    margins, looks = _level_arrays(zp)
    pad = np.append(margins, zp.min_margin_m)
    widths = (half_w + pad)[:, None]
    fronts = (np.append(looks, 0.0) + half_l + pad)[:, None]
    back = np.full((1, 1), half_l + zp.min_margin_m)  # the same for every row
    step = zp.heading_step_deg
    m = int(round(360.0 / step))
    grid = np.arange(m) * step
    turn_cost = zp.turn_weight * _angle_apart_deg(grid, 0.0)
    for a in (pad, widths, fronts, grid, turn_cost):
        a.setflags(write=False)
    tables = _OursTables(margins, looks, pad, widths, fronts, back, float((back * back + widths * widths).max()), m,
                         grid, turn_cost,
                         max(zp.slow_clearance_m + half_l + half_w, half_l + zp.stop_gap_m + zp.ttc_s * zp.cruise_speed_m_s),
                         np.append(zp.level_penalty_deg * np.arange(zp.margin_levels - 1, -1, -1), np.inf))
    if len(_OURS_CACHE) >= 16:
        _OURS_CACHE.pop(next(iter(_OURS_CACHE)))
    _OURS_CACHE[key] = (zp, tables)
    return tables


@functools.lru_cache(maxsize=16)
def _level_arrays_cached(zp: ZoneParams) -> tuple[np.ndarray, np.ndarray]:
    lv = np.array(zp.levels)
    margins, looks = lv[:, 0].copy(), lv[:, 1].copy()
    margins.setflags(write=False)
    looks.setflags(write=False)
    return margins, looks


def _level_arrays(zp: ZoneParams) -> tuple[np.ndarray, np.ndarray]:
    """(margins_m, lookaheads_m) of the levels, weakest first (read-only, cached per params)."""
    return _level_arrays_cached(zp)


def _angle_apart_deg(a: np.ndarray | float, b: float) -> np.ndarray:
    t = np.subtract(a, b)
    t += 180.0
    np.remainder(t, 360.0, out=t)
    t -= 180.0
    return np.abs(t, out=t)


def plan_swept_hull(rec: Recognition, in_range: np.ndarray, zones: tuple[SafetyZone, ...], nearest: float | None,
               zp: ZoneParams, goal_ccw_deg: float | None, prefer_ccw_deg: float | None,
               goal_distance_m: float | None, hull_length_m: float, hull_width_m: float,
               fence_points: tuple[np.ndarray, np.ndarray] | None = None) -> ScanPlan:
    """Our plan of one scan: the swept-hull heading choice and the speed limit (see
    :class:`companion.planning.zones.ZoneParams`); ``zones`` is not empty."""
    half_l, half_w = 0.5 * hull_length_m, 0.5 * hull_width_m
    n_levels = zp.margin_levels
    tab = _ours_tables(zp, half_l, half_w)
    margins, looks, fronts = tab.margins, tab.looks, tab.fronts
    if goal_distance_m is not None and not goal_distance_m >= float(looks[-1]):
        looks = np.minimum(looks, max(goal_distance_m, 0.0))
        fronts = (np.append(looks, 0.0) + half_l + tab.pad)[:, None]
    # Farther returns can neither touch a swept hull nor matter to the speed limit.
    reach = max(float(looks[-1]) + half_l + half_w + zp.margin_m, tab.reach_const_m)
    step = zp.heading_step_deg
    # Where to go without obstacles: the goal, or eq. 11 in the widest zone.
    target = goal_ccw_deg
    if target is None:
        widest = max(range(len(zones)), key=lambda j: zones[j].width_deg)
        target = zone_heading_ccw_deg(zones[widest], zp.heading_weighting)
    m = tab.m
    spread = 0.5 * step if rec.spacing_deg < step else 0.0
    pa, pr, trig = obstacle_points_with_trig(rec, reach, step)
    if fence_points is not None and len(fence_points[0]):
        fa, fr = np.asarray(fence_points[0], dtype=float), np.asarray(fence_points[1], dtype=float)
        keep = fr <= reach
        pa, pr = np.concatenate((pa, fa[keep])), np.concatenate((pr, fr[keep]))
        trig = None
    seen_lo = seen_width = None
    n_real = pa.size
    if not rec.full_circle:
        # The unseen sector is unknown: no heading into it, and its arc counts as an
        # obstacle at the detection range (as an unseen zone edge does in eq. 11).
        seen_lo = float(rec.angles_deg[0])
        seen_width = float(rec.angles_deg[-1]) - seen_lo
        arc = np.arange(seen_lo + seen_width, seen_lo + 360.0 + 0.5 * step, step)
        pa = np.concatenate((pa, arc))
        pr = np.concatenate((pr, np.full(arc.size, zp.detection_range_m)))

    if pa.size:
        # Rows: the levels, then the hull turned where it stands (no look-ahead).
        # The level's margin abeam and ahead of the swept hull; astern, where the boat
        # already is, the thinnest margin.
        free = _free_grid(pa, pr, tab.widths, fronts, tab.back, tab.reach2_m2, spread, 1.0 / step, m)
        level_of = _kernels.grid_levels(free.view(np.uint8), n_levels, _turn_reach(m, float(zp.turn_overshoot)))
    else:
        level_of = np.full(m, n_levels - 1)
    if seen_lo is not None and seen_width is not None:
        level_of[(np.arange(m) * step - seen_lo) % 360.0 > seen_width] = -1
        pa, pr = pa[:n_real], pr[:n_real]  # the hull distances use real returns only
    ahead, clear_now = _hull_distances(pa, pr, half_l, half_w, zp.clearance_m, None if trig is None else trig[:2])
    limit = _speed_limit_m_s(ahead, clear_now, zp)
    # Each grid heading stands for its sector (a free grid heading means its whole sector
    # is free); the goal's and the previous choice's sectors stand for those exact headings.
    k, best = _kernels.cheapest_heading(tab.grid, step, target, level_of, tab.level_cost, tab.turn_cost,
                                        float(zp.turn_weight), 0.0 if prefer_ccw_deg is None else prefer_ccw_deg,
                                        prefer_ccw_deg is not None, zp.hysteresis_deg)
    if level_of[k] < 0:  # the cheapest is out, so every heading is
        return ScanPlan(rec, in_range, zones, None, None, None, nearest, -1, None, ahead, clear_now, limit)
    heading = signed_bearing_ccw(best)
    chosen = None
    for j, z in enumerate(zones):  # a loop over zones, not beams
        if (heading - z.start_ccw_deg) % 360.0 <= z.width_deg:
            chosen = j
            break
    top = int(level_of[k])
    return _new_scan_plan(rec, in_range, zones, chosen, heading, ccw_from_bow_to_cw_bearing_deg(heading), nearest,
                          top, float(margins[top]), ahead, clear_now, limit)


_new_scan_plan = frozen_constructor(ScanPlan)  # every field given: ScanPlan(...) without its per-field setattr


def _hull_distances(pa: np.ndarray, pr: np.ndarray, half_l: float, half_w: float, corridor_half_width_m: float,
                    trig: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float | None, float | None]:
    """(free distance ahead of the bow in the corridor, hull clearance in any direction).

    ``trig``: the cos and sin of the points' angles, when known (as computed here).
    """
    if pa.size == 0:
        return None, None
    if trig is None:
        th = pa * (1.0 / _DEG)
        trig = np.cos(th), np.sin(th)
    ahead_m, clear_m = _kernels.hull_distances(pr, trig[0], trig[1], half_l, half_w, corridor_half_width_m)
    return (None if ahead_m == math.inf else ahead_m), clear_m


def _speed_limit_m_s(ahead_m: float | None, clear_now_m: float | None, zp: ZoneParams) -> float | None:
    """The speed limit of :class:`ZoneParams` (None: no limit)."""
    limit = math.inf
    if ahead_m is not None:
        limit = max(0.0, ahead_m - zp.stop_gap_m) / zp.ttc_s
    if clear_now_m is not None and clear_now_m < zp.slow_clearance_m:
        frac = (clear_now_m - zp.stop_clearance_m) / (zp.slow_clearance_m - zp.stop_clearance_m)
        limit = min(limit, zp.min_speed_m_s + max(0.0, frac) * (zp.cruise_speed_m_s - zp.min_speed_m_s))
    return None if math.isinf(limit) else limit
