"""Safety zones and the avoidance heading (section 3.4, eq. 10-11, Fig. 9).

A **safety zone** is an angular interval free of recognised obstacles,
Safety zone_k = [θ_st, θ_ed, d_st, d_ed] (eq. 10), with d_st and d_ed the distances of the
obstacles that bound it at its start and end angle.  Only obstacles inside the detection
range bound zones.  The **widest** zone is chosen and the desired heading is a
distance-weighted angle inside it.  The paper prints (eq. 11)::

    ψd = (θ_st·d_ed + θ_ed·d_st) / (d_st + d_ed)          # eq. 11 as printed

but its text says the heading leans toward the farther obstacle, away from the nearer one;
the printed weights do the opposite (θ_st = 0°, θ_ed = 90°, d_st = 1 m, d_ed = 9 m gives 9°,
next to the obstacle 1 m away).  The default follows the text::

    ψd = (θ_st·d_st + θ_ed·d_ed) / (d_st + d_ed)          # eq. 11 by the text's intent

and ``heading_weighting = "printed"`` keeps the printed form.

A scan narrower than 360° leaves its unseen sector **unknown**: it bounds zones like an
obstacle, so no zone and no heading passes through it.  A zone edge at the unseen sector
has no obstacle distance (``None``); for eq. 11 it takes the distance of the zone's other
edge, which puts the heading midway between a known and an unknown side.

Beyond the paper (``planner = "ours"``), the heading is chosen among candidate headings
by a **swept-hull check**: the hull rectangle, turned to the candidate heading where it
stands and then moved straight ahead for a look-ahead distance, must keep a margin from
every recognised obstacle return (and a keep-in line, when the mission has one).  The
check is graded in levels (a wide margin over a long look-ahead down to a thin margin
over a short one); a candidate's cost is its angle to the goal bearing plus a penalty per
level short of the strongest, plus its turn from the bow, plus a switching cost against
the previous choice (hysteresis); a candidate the hull cannot turn to where it stands is
out.  Each return blocks a few intervals of headings, computed in closed form, which are
rasterised onto the candidate grid with one ``bincount``: no Python loop over beams or
candidates.  The planner also gives a speed limit: the free distance ahead of the bow
over a time to collision, and a crawl when the hull is close to anything in any
direction.  :class:`ZoneParams` gives the numbers.

Angles here are counter-clockwise from the bow (the LiDAR's convention, unwrapped:
``end_ccw_deg >= start_ccw_deg``); :func:`companion.frames.ccw_from_bow_to_cw_bearing_deg`
turns the chosen angle into a clockwise bearing.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from companion import _kernels
from companion.frames import ccw_from_bow_to_cw_bearing_deg
from companion.types import frozen_constructor
from companion.perception.obstacles import (Obstacle, ObstacleParams, Recognition, obstacle_points_with_trig,
                                           recognise_obstacles)

HeadingWeighting = Literal["text", "printed"]
_DEG = 180.0 / math.pi
CRUISE_SPEED_M_S = 1.5  # Table 5: 60 % thrust; the proximity limit rises to this at slow_clearance_m


class ZoneParamsError(ValueError):
    """Bad safety-zone parameters."""


@dataclass(frozen=True, slots=True)
class ZoneParams:
    """Safety-zone parameters.

    ``planner = "paper"`` is section 3.4 as written: the widest zone, heading by eq. 11.

    ``planner = "ours"`` keeps the zones (eq. 10) and chooses the heading by the
    swept-hull check of the module docstring.  Level ``i`` of ``margin_levels`` asks for
    a margin from ``min_margin_m`` up to ``margin_m`` between the hull outline and every
    obstacle return while the hull moves straight for ``min_lookahead_m`` up to
    ``lookahead_m`` (never past the goal).  A candidate heading (every
    ``heading_step_deg``, plus the goal bearing and the previous choice) also needs the
    hull to be able to turn to it where it stands, the shorter way and on by
    ``turn_overshoot`` of the turn (the heading loop overshoots), keeping
    ``min_margin_m``.  The cheapest candidate wins: the angle to the goal bearing (eq. 11
    of the widest zone without a goal), plus ``level_penalty_deg`` per level short of the
    strongest, plus ``turn_weight`` times the turn from the bow, plus a switching cost of
    half the angle to the previous choice, at most ``hysteresis_deg``.

    The speed limit is ``(free distance ahead of the bow - stop_gap_m) / ttc_s``, the
    free distance measured in a corridor of half width ``clearance_m``; it falls to
    ``min_speed_m_s`` as the hull's clearance in any direction falls from
    ``slow_clearance_m`` to ``stop_clearance_m``.  The goal bearing given to ``ours``
    follows the mission leg by line of sight, ``los_lookahead_m`` ahead
    (:func:`companion.planning.guidance.los_bearing_deg`; 0: straight at the waypoint).

    ``clearance_m`` (half the hull width plus 0.15 m) is that corridor's half width, and
    moves zone edges in for :func:`usable_interval`.
    """

    detection_range_m: float = 5.0
    heading_weighting: HeadingWeighting = "text"
    planner: str = "ours"
    clearance_m: float = 0.47  # half the hull width (0.32 m, Table 1) plus 0.15 m
    hysteresis_deg: float = 30.0
    margin_m: float = 0.40
    min_margin_m: float = 0.05
    lookahead_m: float = 6.0
    min_lookahead_m: float = 1.0
    margin_levels: int = 6
    heading_step_deg: float = 2.0
    level_penalty_deg: float = 30.0
    turn_weight: float = 0.25
    turn_overshoot: float = 0.3
    los_lookahead_m: float = 8.0
    ttc_s: float = 1.5
    stop_gap_m: float = 0.3
    slow_clearance_m: float = 0.6
    stop_clearance_m: float = 0.15
    min_speed_m_s: float = 0.3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.detection_range_m) and self.detection_range_m > 0.0):
            raise ZoneParamsError(f"detection_range_m must be > 0, got {self.detection_range_m}")
        if self.heading_weighting not in ("text", "printed"):
            raise ZoneParamsError(f"heading_weighting must be 'text' or 'printed', got {self.heading_weighting!r}")
        if self.planner not in ("paper", "ours"):
            raise ZoneParamsError(f"planner must be 'paper' or 'ours', got {self.planner!r}")
        if not (math.isfinite(self.clearance_m) and self.clearance_m >= 0.0):
            raise ZoneParamsError(f"clearance_m must be >= 0, got {self.clearance_m}")
        if not (math.isfinite(self.hysteresis_deg) and self.hysteresis_deg >= 0.0):
            raise ZoneParamsError(f"hysteresis_deg must be >= 0, got {self.hysteresis_deg}")
        if not (math.isfinite(self.min_margin_m) and 0.0 <= self.min_margin_m <= self.margin_m < math.inf):
            raise ZoneParamsError(f"need 0 <= min_margin_m <= margin_m, got {self.min_margin_m}, {self.margin_m}")
        if not (math.isfinite(self.lookahead_m) and 0.0 < self.min_lookahead_m <= self.lookahead_m):
            raise ZoneParamsError(f"need 0 < min_lookahead_m <= lookahead_m, got {self.min_lookahead_m}, {self.lookahead_m}")
        if not 1 <= self.margin_levels <= 16:
            raise ZoneParamsError(f"margin_levels must be within 1..16, got {self.margin_levels}")
        if not (math.isfinite(self.heading_step_deg) and 0.1 <= self.heading_step_deg <= 10.0
                and abs(360.0 / self.heading_step_deg - round(360.0 / self.heading_step_deg)) < 1e-9):
            raise ZoneParamsError(f"heading_step_deg must divide 360 and lie in 0.1..10, got {self.heading_step_deg}")
        for name in ("level_penalty_deg", "turn_weight", "turn_overshoot", "los_lookahead_m", "ttc_s", "stop_gap_m", "slow_clearance_m", "stop_clearance_m", "min_speed_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ZoneParamsError(f"{name} must be >= 0, got {value}")
        if self.ttc_s <= 0.0:
            raise ZoneParamsError(f"ttc_s must be > 0, got {self.ttc_s}")
        if self.stop_clearance_m >= self.slow_clearance_m:
            raise ZoneParamsError(
                f"stop_clearance_m ({self.stop_clearance_m}) must be below slow_clearance_m ({self.slow_clearance_m})")

    @property
    def levels(self) -> tuple[tuple[float, float], ...]:
        """The (margin_m, lookahead_m) of each check level, from the weakest to the strongest."""
        n = self.margin_levels
        if n == 1:
            return ((self.margin_m, self.lookahead_m),)
        return tuple((self.min_margin_m + (self.margin_m - self.min_margin_m) * i / (n - 1),
                      self.min_lookahead_m + (self.lookahead_m - self.min_lookahead_m) * i / (n - 1)) for i in range(n))


class SafetyZone(NamedTuple):
    """Safety zone_k = [θ_st, θ_ed, d_st, d_ed] (eq. 10); ``None`` distance: unseen edge.

    (Immutable; a named tuple because a scan makes many and they must be cheap.)
    """

    start_ccw_deg: float
    end_ccw_deg: float
    start_range_m: float | None
    end_range_m: float | None
    start_edge_m: float | None = None  # range of the bounding obstacle's beam at the zone's edge
    end_edge_m: float | None = None

    @property
    def width_deg(self) -> float:
        return self.end_ccw_deg - self.start_ccw_deg


@dataclass(frozen=True, slots=True)
class ScanPlan:
    """Everything the planner concluded from one scan."""

    recognition: Recognition
    in_range_index: np.ndarray  # which obstacles lie inside the detection range (they bound zones)
    zones: tuple[SafetyZone, ...]
    chosen_zone: int | None
    desired_ccw_deg: float | None  # unwrapped, inside the chosen zone
    desired_bearing_deg: float | None  # clockwise from the bow, in (-180, 180]
    nearest_obstacle_m: float | None  # closest return of an obstacle in range
    # planner "ours" only (None for the paper's):
    level: int | None = None  # check level the chosen heading passes (0 = weakest); -1: none
    level_margin_m: float | None = None  # its margin between hull and obstacles
    ahead_free_m: float | None = None  # free distance ahead of the bow (None: nothing ahead)
    hull_clearance_m: float | None = None  # hull outline to the nearest return, any direction
    speed_limit_m_s: float | None = None  # None: no limit

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return self.recognition.obstacles

    @property
    def in_range(self) -> tuple[Obstacle, ...]:
        obstacles = self.recognition.obstacles
        return tuple(obstacles[k] for k in self.in_range_index.tolist())

    @property
    def obstacle_in_range(self) -> bool:
        return self.in_range_index.size > 0


def zone_heading_ccw_deg(zone: SafetyZone, weighting: HeadingWeighting = "text") -> float:
    """Desired heading inside a zone by eq. 11 (unwrapped, counter-clockwise from the bow)."""
    d_st, d_ed = zone.start_range_m, zone.end_range_m
    if d_st is None and d_ed is None:
        return 0.5 * (zone.start_ccw_deg + zone.end_ccw_deg)
    if d_st is None:
        d_st = d_ed
    elif d_ed is None:
        d_ed = d_st
    total = float(d_st) + float(d_ed)  # type: ignore[arg-type]
    if total <= 0.0:
        return 0.5 * (zone.start_ccw_deg + zone.end_ccw_deg)
    if weighting == "printed":
        return (zone.start_ccw_deg * d_ed + zone.end_ccw_deg * d_st) / total  # type: ignore[operator]  # eq. 11 as printed
    return (zone.start_ccw_deg * d_st + zone.end_ccw_deg * d_ed) / total  # type: ignore[operator]  # eq. 11, text's intent


def safety_zones(recognition: Recognition, detection_range_m: float) -> tuple[tuple[SafetyZone, ...], np.ndarray]:
    """The free intervals between obstacles inside the detection range (eq. 10).

    A zone needs at least one beam between its bounding obstacles; in a partial scan the
    first and last beams bound the seen sector (the unseen sector is never free).

    Returns
    -------
    (zones, in_range_index)
        The zones in counter-clockwise order, and the indices of the obstacles inside
        the detection range.
    """
    zones, in_range, _ = _zones_and_nearest(recognition, detection_range_m)
    return zones, in_range


def _zones_and_nearest(rec: Recognition, detection_range_m: float
                       ) -> tuple[tuple[SafetyZone, ...], np.ndarray, float | None]:
    """:func:`safety_zones`, and the nearest return of an obstacle in range (None: none)."""
    if rec.full_circle and _kernels.COMPILED:  # the same zones, obstacle by obstacle
        in_range, fields, nearest = _kernels.full_circle_zones(rec.first_pos, rec.last_pos, rec.range_m,
                                                               rec.min_range_m, rec.angles_deg, rec.ranges_m,
                                                               detection_range_m)
        if fields is None:  # the whole circle is free: one zone centred on the bow
            return (SafetyZone(-180.0, 180.0, None, None),), in_range, None
        return tuple(map(SafetyZone, *fields)), in_range, nearest
    zones, in_range = _safety_zones(rec, detection_range_m)
    return zones, in_range, float(rec.min_range_m[in_range].min()) if in_range.size else None


def _safety_zones(rec: Recognition, detection_range_m: float) -> tuple[tuple[SafetyZone, ...], np.ndarray]:
    """:func:`safety_zones` in NumPy and Python (a partial scan always comes here)."""
    ang = rec.angles_deg
    n = rec.n_beams
    sel = (rec.range_m <= detection_range_m).nonzero()[0]
    in_range = sel
    m = sel.size
    if m == rec.range_m.size:
        first, last, dist_a = rec.first_pos, rec.last_pos, rec.range_m
    else:
        first, last, dist_a = rec.first_pos[sel], rec.last_pos[sel], rec.range_m[sel]
    if m == 0:
        if rec.full_circle:  # the whole circle is free: one zone centred on the bow
            return (SafetyZone(-180.0, 180.0, None, None),), in_range
        return (SafetyZone(float(ang[0]), float(ang[-1]), None, None),), in_range
    dist = dist_a.tolist()
    if rec.full_circle:
        nxt = np.empty_like(first)
        nxt[:-1] = first[1:]
        nxt[-1] = first[0]
        free = (nxt - last - 1) % n  # the last gap wraps round to the first obstacle
        end = ang[nxt]
        end[-1] += 360.0
        zone_j = (free > 0).nonzero()[0]  # zone j lies between obstacles j and j + 1
        if zone_j.size < m:
            last, nxt, end = last[zone_j], nxt[zone_j], end[zone_j]
        if m == 1:
            d_st = d_en = dist * zone_j.size
        else:
            d_st = dist_a[zone_j].tolist() if zone_j.size < m else dist
            d_en = dist_a[zone_j + 1 - m].tolist()  # obstacle (j + 1) % m
        rr = rec.ranges_m
        return tuple(map(SafetyZone, ang[last].tolist(), end.tolist(), d_st, d_en, rr[last].tolist(),
                         rr[nxt].tolist())), in_range
    zones: list[SafetyZone] = []
    f, l = first.tolist(), last.tolist()
    rr = rec.ranges_m
    if f[0] > 0:
        zones.append(SafetyZone(float(ang[0]), float(ang[f[0]]), None, dist[0], None, float(rr[f[0]])))
    for j in range(m - 1):
        if f[j + 1] - l[j] > 1:
            zones.append(SafetyZone(float(ang[l[j]]), float(ang[f[j + 1]]), dist[j], dist[j + 1],
                                    float(rr[l[j]]), float(rr[f[j + 1]])))
    if l[-1] < n - 1:
        zones.append(SafetyZone(float(ang[l[-1]]), float(ang[-1]), dist[-1], None, float(rr[l[-1]]), None))
    return tuple(zones), in_range


def usable_interval(zone: SafetyZone, clearance_m: float, detection_range_m: float) -> tuple[float, float]:
    """The part of a zone a hull of half width ``clearance_m`` could aim through: each edge
    moved in by asin(c / d) (for display and diagnosis; ``ours`` uses the swept-hull check).

    ``d`` is the range of the bounding obstacle at the edge (an unseen edge counts as an
    obstacle at the detection range).  The interval is empty when ``lo > hi``.
    """
    if zone.start_range_m is None and zone.end_range_m is None and zone.width_deg >= 360.0:
        return zone.start_ccw_deg, zone.end_ccw_deg

    def margin(edge: float | None, mean: float | None) -> float:
        d = edge if edge is not None and math.isfinite(edge) else (mean if mean is not None else detection_range_m)
        return math.degrees(math.asin(min(1.0, clearance_m / d))) if d > 0.0 else 90.0

    return (zone.start_ccw_deg + margin(zone.start_edge_m, zone.start_range_m),
            zone.end_ccw_deg - margin(zone.end_edge_m, zone.end_range_m))


def plan_scan(
    angles_ccw_deg,
    ranges_m,
    obstacle_params: ObstacleParams = ObstacleParams(),
    zone_params: ZoneParams = ZoneParams(),
    goal_ccw_deg: float | None = None,
    prefer_ccw_deg: float | None = None,
    goal_distance_m: float | None = None,
    hull_length_m: float = 1.2,
    hull_width_m: float = 0.64,
    fence_points: tuple[np.ndarray, np.ndarray] | None = None,
) -> ScanPlan:
    """Recognition, safety zones, the chosen zone and its heading, for one scan.

    Parameters
    ----------
    goal_ccw_deg : float, optional
        Bearing of the goal (the waypoint), counter-clockwise from the bow; used by
        ``planner = "ours"``.
    prefer_ccw_deg : float, optional
        The previous step's desired direction (for hysteresis), counter-clockwise from
        the bow.
    goal_distance_m : float, optional
        Distance to the goal (``ours``): obstacles beyond the goal (plus the clearance)
        do not bound zones, so a wall behind the last waypoint does not turn the boat
        away from it, and the swept hull is not moved past the goal.
    hull_length_m, hull_width_m : float
        The hull rectangle (``ours``), centred on the scanner; Table 1 by default.
    fence_points : (angles_ccw_deg, ranges_m), optional
        Points of a keep-in line no sensor sees
        (:func:`companion.planning.guidance.fence_points_ccw`); ``ours`` keeps the swept
        hull and the speed limit off them like off returns.  They bound no zone.
    """
    rec = recognise_obstacles(angles_ccw_deg, ranges_m, obstacle_params)
    detect = zone_params.detection_range_m
    if zone_params.planner == "ours" and goal_distance_m is not None:
        detect = min(detect, goal_distance_m + zone_params.clearance_m)
    zones, in_range, nearest = _zones_and_nearest(rec, detect)
    if not zones:
        return ScanPlan(rec, in_range, zones, None, None, None, nearest)
    if zone_params.planner == "paper":
        widths = [z.end_ccw_deg - z.start_ccw_deg for z in zones]
        chosen = max(range(len(zones)), key=widths.__getitem__)  # the widest zone; the first of equals
        desired_ccw = zone_heading_ccw_deg(zones[chosen], zone_params.heading_weighting)
        return ScanPlan(rec, in_range, zones, chosen, desired_ccw, ccw_from_bow_to_cw_bearing_deg(desired_ccw), nearest)

    return _plan_ours(rec, in_range, zones, nearest, zone_params, goal_ccw_deg, prefer_ccw_deg, goal_distance_m,
                      hull_length_m, hull_width_m, fence_points)


def swept_hull_blocked_deg(
    angles_ccw_deg: np.ndarray,
    ranges_m: np.ndarray,
    half_widths_m: np.ndarray,
    fronts_m: np.ndarray,
    backs_m: np.ndarray | float,
    spread_deg: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Headings along which a swept hull touches a point, as intervals (closed form).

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
    spread_deg : float
        Each point stands for any point at its range within ``±spread_deg`` of its angle
        (a thinned scan): every interval is widened by that much.

    Returns
    -------
    (lo_deg, hi_deg, valid) : arrays (L, J)
        Interval bounds in degrees counter-clockwise from the bow (unwrapped; lo <= hi
        where valid): the two ahead intervals of every point, then the two behind
        intervals of the points close enough to have them.
    """
    w = np.asarray(half_widths_m, dtype=float)[:, None]
    back = np.broadcast_to(np.asarray(backs_m, dtype=float), (w.shape[0],))[:, None]
    reach2_m2 = float((back * back + w * w).max())
    return _swept_intervals(np.asarray(angles_ccw_deg, dtype=float), np.asarray(ranges_m, dtype=float), w,
                            np.asarray(fronts_m, dtype=float)[:, None], back, reach2_m2, spread_deg)


def _edge_angles_deg(w: np.ndarray, front: np.ndarray, inv_r: np.ndarray, spread_deg: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """β = asin(min(1, w/r)) + spread and γ = max(0, acos(min(1, front/r)) − spread), degrees,
    rows × points (``w``, ``front``: columns (L, 1); ``inv_r``: 1/r per point), in one array:
    returns it (2L rows) and its two halves β, γ (views)."""
    rows = w.shape[0]
    ang = np.concatenate((w, front)) * inv_r
    np.minimum(ang, 1.0, out=ang)
    beta, gamma = ang[:rows], ang[rows:]
    np.arcsin(beta, out=beta)
    np.arccos(gamma, out=gamma)
    ang *= _DEG
    beta += spread_deg
    if spread_deg:
        gamma -= spread_deg
        np.maximum(gamma, 0.0, out=gamma)
    return ang, beta, gamma


def _swept_intervals(phi: np.ndarray, ranges_m: np.ndarray, w: np.ndarray, front: np.ndarray, back: np.ndarray,
                     reach2_m2: float, spread_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`swept_hull_blocked_deg` on prepared arguments (``w``, ``front``: columns
    (L, 1); ``back``: (L, 1) or (1, 1) when the same for all rows; ``reach2_m2``: the
    largest ``back² + w²``)."""
    r = np.maximum(ranges_m, 1e-9)
    inv_r = 1.0 / r
    rows, k = w.shape[0], r.size
    # β is 90° when r <= w, γ 0° when r <= front.
    _, beta, gamma = _edge_angles_deg(w, front, inv_r, spread_deg)
    near = (r * r <= reach2_m2).nonzero()[0]
    n_near = near.size
    j = 2 * k + 2 * n_near
    lo = np.empty((rows, j))
    hi = np.empty((rows, j))
    valid = np.empty((rows, j), dtype=bool)
    np.subtract(phi, beta, out=lo[:, :k])
    np.add(phi, gamma, out=lo[:, k:2 * k])
    np.subtract(phi, gamma, out=hi[:, :k])
    np.add(phi, beta, out=hi[:, k:2 * k])
    np.less_equal(gamma, beta, out=valid[:, :k])
    valid[:, k:2 * k] = valid[:, :k]
    if n_near:
        rn, bn = r[near], beta[:, near]
        lower = np.maximum(np.degrees(np.arccos(np.minimum(1.0, back / rn))) - spread_deg, 0.0)
        behind = phi[near] + 180.0
        c = 2 * k
        np.subtract(behind, bn, out=lo[:, c:c + n_near])
        np.add(behind, lower, out=lo[:, c + n_near:])
        np.subtract(behind, lower, out=hi[:, c:c + n_near])
        np.add(behind, bn, out=hi[:, c + n_near:])
        np.less_equal(lower, bn, out=valid[:, c:c + n_near])
        valid[:, c + n_near:] = valid[:, c:c + n_near]
    return lo, hi, valid


def rasterise_free(lo_deg: np.ndarray, hi_deg: np.ndarray, valid: np.ndarray, step_deg: float) -> np.ndarray:
    """Grid headings ``k·step`` (k = 0..M-1, CCW from the bow) that no interval touches.

    Conservative: a grid heading stands for the sector ``±step/2`` about it, and is not
    free when any valid interval of its row overlaps that sector.  One ``bincount`` of
    interval starts and ends for all rows, and a cumulative sum.

    Parameters
    ----------
    lo_deg, hi_deg, valid : arrays (L, J)
        Intervals per row.
    step_deg : float
        Grid step; 360 / step_deg = M must be an integer.

    Returns
    -------
    np.ndarray of bool, shape (L, M)
    """
    rows = lo_deg.shape[0]
    m = int(round(360.0 / step_deg))
    return _rasterise(lo_deg, hi_deg, valid, 1.0 / step_deg, m, _row_offsets(rows, m))


@functools.lru_cache(maxsize=32)
def _row_offsets(rows: int, m: int) -> np.ndarray:
    """Start of each row's bins in the flat count array, as a float column (read-only)."""
    offsets = (np.arange(rows) * (2 * m + 1)).astype(float)[:, None]
    offsets.setflags(write=False)
    return offsets


def _rasterise(lo_deg: np.ndarray, hi_deg: np.ndarray, valid: np.ndarray, inv_step: float, m: int,
               offsets: np.ndarray) -> np.ndarray:
    """:func:`rasterise_free` with the grid's constants given (``offsets``: :func:`_row_offsets`)."""
    rows = lo_deg.shape[0]
    size = rows * (2 * m + 1)
    # Interval starts (first half) and stops (second half), as bins of the flat count array.
    at = np.empty((2,) + lo_deg.shape)
    k0, stop = at[0], at[1]
    np.multiply(lo_deg, inv_step, out=k0)
    k0 -= 0.5
    np.ceil(k0, out=k0)  # the first grid sector the interval reaches
    np.multiply(hi_deg, inv_step, out=stop)
    stop += 0.5
    np.floor(stop, out=stop)  # the last one
    stop -= k0
    np.minimum(stop, m - 1, out=stop)
    stop += 1.0
    stop *= valid  # an invalid interval starts and stops at once
    # k0 mod m, exact on these whole numbers (float % is slow)
    wrap = k0 / m
    np.floor(wrap, out=wrap)
    wrap *= m
    k0 -= wrap
    k0 += offsets
    stop += k0
    stop += size
    both = np.bincount(at.astype(np.intp).ravel(), minlength=2 * size)
    marks = both[:size]
    marks -= both[size:]
    # Every interval starts and stops in its own row, within its first 2·m bins (k0 < m,
    # the span at most m): with the rows' halves A and B, count(k) + count(k + m) =
    # cumsum(A + B)(k) + ΣA, and each row of A + B sums to zero, so one running sum over
    # all rows serves.
    per_row = marks.reshape(rows, 2 * m + 1)
    first = per_row[:, :m]
    folded = first + per_row[:, m:2 * m]
    free = folded.ravel().cumsum().reshape(rows, m)
    free += first.sum(axis=1)[:, None]
    return free == 0


@functools.lru_cache(maxsize=32)
def _row_offsets3(rows: int, m: int) -> np.ndarray:
    """Start of each row's bins for :func:`_free_on_grid` (rows of 3·m + 1 bins), read-only."""
    offsets = (np.arange(rows) * (3 * m + 1)).astype(float)[:, None]
    offsets.setflags(write=False)
    return offsets


def _free_from_columns(sin_beta: np.ndarray, cos_gamma: np.ndarray, k_all: np.ndarray, n_pts: int, spread_deg: float,
                       inv_step: float, m: int) -> np.ndarray:
    """The free grid from :func:`companion._kernels.grid_columns`' columns: NumPy's
    ``arcsin`` and ``arccos`` in place, then the edge angles and the marking compiled."""
    np.arcsin(sin_beta, out=sin_beta)
    np.arccos(cos_gamma, out=cos_gamma)
    _kernels.edges_from_arcs(sin_beta, cos_gamma, n_pts, spread_deg)
    return _kernels.free_from_edges(k_all, sin_beta, cos_gamma, inv_step, m)


def _free_on_grid(k: np.ndarray, ranges_m: np.ndarray, w: np.ndarray, front: np.ndarray, back: np.ndarray,
                  reach2_m2: float, spread_deg: float, step_deg: float, m: int, offsets3: np.ndarray) -> np.ndarray:
    """:func:`swept_hull_blocked_deg` then :func:`rasterise_free`, for points on the grid.

    The points stand at grid headings ``k·step`` (a thinned scan) and the step is a power
    of two, so ``k·step`` and the scaling by ``1/step`` are exact.  An interval
    ``[φ - β, φ - γ]`` then covers the grid sectors ``k - B .. k - G`` and
    ``[φ + γ, φ + β]`` the sectors ``k + G .. k + B``, with ``B = floor(β/step + 1/2)``
    and ``G = ceil(γ/step - 1/2)``: the bounds of :func:`rasterise_free` for ``φ = k·step``,
    computed once per point and row instead of four times.  Sectors are counted over
    three turns (``k - B + m`` and ``k + G`` are both within ``[0, 2m)``) and folded.
    """
    inv = 1.0 / step_deg
    if _kernels.COMPILED:  # the same columns and intervals, point by point; arcsin and arccos from NumPy
        columns = _kernels.grid_columns(k.astype(np.int64, copy=False), ranges_m, w, front, back, reach2_m2, m)
        return _free_from_columns(*columns, spread_deg, inv, m)
    r = np.maximum(ranges_m, 1e-9)
    inv_r = 1.0 / r
    near = (r * r <= reach2_m2).nonzero()[0]
    rows, n_pts, n_near = w.shape[0], r.size, near.size
    j = n_pts + n_near  # columns: the points ahead, then the near points behind
    # One array for both angles: rows 0..L-1 hold β, rows L..2L-1 hold γ; the near
    # points' columns repeat theirs (the same β; γ is replaced below).
    if n_near:
        inv_r = np.concatenate((inv_r, inv_r[near]))
    ang, beta, gamma = _edge_angles_deg(w, front, inv_r, spread_deg)
    k_all = np.empty(j)
    np.remainder(k, m, out=k_all[:n_pts], casting="unsafe")
    if n_near:  # behind the hull: about φ + 180°, from acos(back/r) to β
        lower = np.degrees(np.arccos(np.minimum(1.0, back / r[near])))
        lower -= spread_deg
        np.maximum(lower, 0.0, out=lower)
        gamma[:, n_pts:] = lower
        k_all[n_pts:] = k_all[near]
        k_all[n_pts:] += m // 2
        k_all[n_pts:] %= m
    ok = gamma <= beta
    ang *= inv
    beta += 0.5
    np.floor(beta, out=beta)  # B
    gamma -= 0.5
    np.ceil(gamma, out=gamma)  # G
    # Interval starts (two per point and row) and, after them, their ends.
    marks_at = np.empty((2, rows, 2, j))
    lo = marks_at[0]
    np.subtract(k_all + (m + 0.0), beta, out=lo[:, 0])  # k - B, one turn up
    np.add(k_all, gamma, out=lo[:, 1])  # k + G
    lo += offsets3[:, :, None]
    span = beta
    span -= gamma
    np.minimum(span, m - 1, out=span)
    span += 1.0
    span *= ok
    size = rows * (3 * m + 1)
    np.add(lo, span[:, None, :], out=marks_at[1])
    marks_at[1] += size
    both = np.bincount(marks_at.astype(np.intp).ravel(), minlength=2 * size)
    marks = both[:size]
    marks -= both[size:]
    # Fold the three turns before the running sum: with the rows' thirds A, B, C,
    # count(k) + count(k + m) + count(k + 2m) = cumsum(A + B + C)(k) + 2·ΣA + ΣB.
    per_row = marks.reshape(rows, 3 * m + 1)
    first, second = per_row[:, :m], per_row[:, m:2 * m]
    folded = first + second
    folded += per_row[:, 2 * m:3 * m]
    count = folded.ravel().cumsum().reshape(rows, m)  # each row's marks sum to zero
    const = first.sum(axis=1)
    const *= 2
    const += second.sum(axis=1)
    count += const[:, None]
    return count == 0


def turn_reachable(free_in_place: np.ndarray, overshoot: float = 0.0) -> np.ndarray:
    """Grid headings the hull can turn to where it stands, the shorter way round.

    ``free_in_place[k]``: the hull turned in place to the grid heading ``k·step`` keeps
    its margin.  A heading ``j`` bins away is reachable when every grid heading from the
    bow (k = 0) toward it, the shorter way, for ``j + ceil(overshoot·j)`` bins (a heading
    controller overshoots), is free.  When the bow itself is not free (the hull is
    already too close), every heading counts as reachable: there is nothing to keep.
    """
    m = free_in_place.size
    if not free_in_place[0]:
        return np.ones(m, dtype=bool)
    half = m // 2
    ccw = np.logical_and.accumulate(free_in_place[1:])  # ccw[j - 1]: bins 1 .. j all free
    cw = np.logical_and.accumulate(free_in_place[:0:-1])  # cw[j - 1]: bins m-1 .. m-j all free
    reach = _turn_reach(m, float(overshoot))
    ok = np.empty(m, dtype=bool)
    ok[0] = True
    ok[1:half + 1] = ccw[reach]  # counter-clockwise turns of 1 .. half bins
    ok[:half:-1] = cw[reach[: m - half - 1]]  # clockwise turns of 1 .. m - half - 1 bins
    return ok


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
    offsets: np.ndarray  # for _rasterise
    grid: np.ndarray  # (m,): the grid headings, CCW from the bow
    turn_cost: np.ndarray  # (m,): turn_weight times the grid heading's angle from the bow
    reach_const_m: float  # the parts of the point reach that do not depend on the goal
    binary_step: bool  # the step is a power of two (grid headings k·step are exact)
    offsets3: np.ndarray  # for _free_on_grid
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
                         _row_offsets(pad.size, m), grid, turn_cost,
                         max(zp.slow_clearance_m + half_l + half_w, half_l + zp.stop_gap_m + zp.ttc_s * CRUISE_SPEED_M_S),
                         math.frexp(step)[0] == 0.5 and m % 2 == 0, _row_offsets3(pad.size, m),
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


def _angle_apart_one_deg(a: float, b: float) -> float:
    """:func:`_angle_apart_deg` of one angle (Python's float % is numpy's)."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _plan_ours(rec: Recognition, in_range: np.ndarray, zones: tuple[SafetyZone, ...], nearest: float | None,
               zp: ZoneParams, goal_ccw_deg: float | None, prefer_ccw_deg: float | None,
               goal_distance_m: float | None, hull_length_m: float, hull_width_m: float,
               fence_points: tuple[np.ndarray, np.ndarray] | None = None) -> ScanPlan:
    """The swept-hull heading choice and the speed limit (see :class:`ZoneParams`)."""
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
    geo = rec._geometry
    fused = None
    if (_kernels.COMPILED and rec.full_circle and tab.binary_step and geo is not None and rec._runs is not None
            and rec.spacing_deg < step and not (fence_points is not None and len(fence_points[0]))):
        # The common case in one call: the thinned points, the hull distances, the grid columns.
        idx, kept, counts = rec._runs
        table, cos_t, sin_t, _ = geo.bins2(step)
        fused = _kernels.points_grid(idx, kept.view(np.uint8), counts, rec.ranges_m, reach, table, rec.shift, cos_t,
                                     sin_t, step, tab.widths, fronts, tab.back, tab.reach2_m2, m, half_l, half_w,
                                     zp.clearance_m)
    if fused is not None:
        beta, gamma, k_all, n_pts, ahead_m, clear_now = fused
        free = _free_from_columns(beta, gamma, k_all, n_pts, spread, 1.0 / step, m)
        level_of = _kernels.grid_levels(free.view(np.uint8), n_levels, _turn_reach(m, float(zp.turn_overshoot)))
        ahead = None if ahead_m == math.inf else ahead_m
    else:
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
            if trig is not None and tab.binary_step and pa.size == n_real:
                free = _free_on_grid(trig[2], pr, tab.widths, fronts, tab.back, tab.reach2_m2, spread, step, m, tab.offsets3)
            else:
                lo, hi, valid = _swept_intervals(pa, pr, tab.widths, fronts, tab.back, tab.reach2_m2, spread)
                free = _rasterise(lo, hi, valid, 1.0 / step, m, tab.offsets)
            if _kernels.COMPILED:
                level_of = _kernels.grid_levels(free.view(np.uint8), n_levels, _turn_reach(m, float(zp.turn_overshoot)))
            else:
                level_of = np.add.reduce(free[:n_levels], axis=0)
                level_of -= 1
                level_of[~turn_reachable(free[n_levels], zp.turn_overshoot)] = -1
        else:
            level_of = np.full(m, n_levels - 1)
        if seen_lo is not None:
            level_of[(np.arange(m) * step - seen_lo) % 360.0 > seen_width] = -1
            pa, pr = pa[:n_real], pr[:n_real]  # the hull distances use real returns only
        ahead, clear_now = _hull_distances(pa, pr, half_l, half_w, zp.clearance_m, None if trig is None else trig[:2])
    limit = _speed_limit_m_s(ahead, clear_now, zp)
    # Each grid heading stands for its sector (a free grid heading means its whole sector
    # is free); the goal's and the previous choice's sectors stand for those exact headings.
    if _kernels.COMPILED:  # the same candidates and costs, heading by heading
        k, best = _kernels.cheapest_heading(tab.grid, step, target, level_of, tab.level_cost, tab.turn_cost,
                                            float(zp.turn_weight), 0.0 if prefer_ccw_deg is None else prefer_ccw_deg,
                                            prefer_ccw_deg is not None, zp.hysteresis_deg)
        if level_of[k] < 0:  # the cheapest is out, so every heading is
            return ScanPlan(rec, in_range, zones, None, None, None, nearest, -1, None, ahead, clear_now, limit)
    else:
        if level_of.max() < 0:
            return ScanPlan(rec, in_range, zones, None, None, None, nearest, -1, None, ahead, clear_now, limit)
        cand = tab.grid
        turn_cost = tab.turn_cost
        if target is not None or prefer_ccw_deg is not None:
            cand, turn_cost = cand.copy(), turn_cost.copy()
            for exact in (target, prefer_ccw_deg):
                if exact is not None:
                    cand[int(round(exact / step)) % m] = exact
            for exact in (target, prefer_ccw_deg):
                if exact is not None:
                    k = int(round(exact / step)) % m
                    turn_cost[k] = zp.turn_weight * _angle_apart_one_deg(float(cand[k]), 0.0)
        cost = _angle_apart_deg(cand, target)
        cost += tab.level_cost[level_of]  # the penalty per level short of the strongest; inf at level -1
        if zp.turn_weight:
            cost += turn_cost  # turning costs time and room
        if prefer_ccw_deg is not None:
            switch = _angle_apart_deg(cand, prefer_ccw_deg)
            switch *= 0.5
            np.minimum(switch, zp.hysteresis_deg, out=switch)
            cost += switch
        k = int(np.argmin(cost))
        best = float(cand[k])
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


def signed_bearing_ccw(angle_ccw_deg: float) -> float:
    """An angle counter-clockwise from the bow, wrapped to (-180, 180]."""
    wrapped = -((-angle_ccw_deg + 180.0) % 360.0 - 180.0)
    return 0.0 if wrapped == 0.0 else float(wrapped)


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
    if _kernels.COMPILED:  # the same distances, point by point
        ahead_m, clear_m = _kernels.hull_distances(pr, trig[0], trig[1], half_l, half_w, corridor_half_width_m)
        return (None if ahead_m == math.inf else ahead_m), clear_m
    xy = np.empty((2, pa.size))
    np.multiply(pr, trig[0], out=xy[0])
    np.multiply(pr, trig[1], out=xy[1])
    q = np.abs(xy)  # |x|, |y|
    corridor = q[1] <= corridor_half_width_m
    corridor &= xy[0] > 0.0
    q -= _hull_half_extents(half_l, half_w)  # qx = |x| - half_l, qy = |y| - half_w
    qx = q[0]
    corridor &= qx > 0.0
    ahead = float(np.where(corridor, qx, np.inf).min())
    inside = np.maximum(qx, q[1])  # the signed distance to the hull rectangle: hypot of the outside parts ...
    np.minimum(inside, 0.0, out=inside)  # ... plus the inside part
    np.maximum(q, 0.0, out=q)
    sdf = np.hypot(q[0], q[1])
    sdf += inside
    return (None if ahead == math.inf else ahead), float(sdf.min())


@functools.lru_cache(maxsize=16)
def _hull_half_extents(half_l: float, half_w: float) -> np.ndarray:
    """The column (half length, half width), read-only."""
    col = np.array([[half_l], [half_w]])
    col.setflags(write=False)
    return col


def _speed_limit_m_s(ahead_m: float | None, clear_now_m: float | None, zp: ZoneParams) -> float | None:
    """The speed limit of :class:`ZoneParams` (None: no limit)."""
    limit = math.inf
    if ahead_m is not None:
        limit = max(0.0, ahead_m - zp.stop_gap_m) / zp.ttc_s
    if clear_now_m is not None and clear_now_m < zp.slow_clearance_m:
        frac = (clear_now_m - zp.stop_clearance_m) / (zp.slow_clearance_m - zp.stop_clearance_m)
        limit = min(limit, zp.min_speed_m_s + max(0.0, frac) * (CRUISE_SPEED_M_S - zp.min_speed_m_s))
    return None if math.isinf(limit) else limit
