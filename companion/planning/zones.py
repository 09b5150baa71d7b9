"""Safety zones (section 3.4, eq. 10-11, Fig. 9): what both planners share.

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

The paper's heading choice is :mod:`companion.planning.paper_planner`; ours is
:mod:`companion.planning.hull_planner`; :func:`companion.planning.safety_zone.plan_scan`
runs recognition, the zones and one of the two on a scan.  A full-circle scan's zones are
built by a compiled loop (:mod:`companion.planning._kernels`), a partial scan's here.

Angles here are counter-clockwise from the bow (the LiDAR's convention, unwrapped:
``end_ccw_deg >= start_ccw_deg``); :func:`companion.frames.ccw_from_bow_to_cw_bearing_deg`
turns the chosen angle into a clockwise bearing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from companion.param_schema import ParamSet, param
from companion.perception.obstacles import Obstacle, Recognition
from companion.planning import _kernels

HeadingWeighting = Literal["text", "printed"]


@dataclass(frozen=True, slots=True)
class ZoneParams(ParamSet):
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

    detection_range_m: float = param(5.0, lo=0.1, hi=200.0, unit="m", gcs="ZONE_DETECT_M",
                                     cite="ours (paper: Fig. 10, the detection range; value not given; teams use 2-5 m)",
                                     doc="obstacles nearer than this switch from waypoint following to avoidance")
    heading_weighting: HeadingWeighting = param("text", choices=("text", "printed"), cite="paper: eq. 11",
                                                doc="text: lean away from the nearer obstacle, as the text says; printed: eq. 11 as printed")
    planner: str = param("ours", choices=("paper", "ours"), cite="paper: section 3.4 (planner paper)",
                         doc="paper: the widest zone, heading by eq. 11; ours: the hull must fit, the zone nearest the goal")
    clearance_m: float = param(0.47, lo=0.0, hi=10.0, unit="m", gcs="ZONE_CLEAR_M",
                               doc="half the hull width (0.32 m, Table 1) plus 0.15 m; a zone the hull cannot pass is no zone")
    hysteresis_deg: float = param(30.0, lo=0.0, hi=90.0, unit="deg", gcs="ZONE_HYST_DEG",
                                  doc="leaving the previous heading costs half the angle, at most this")
    margin_m: float = param(0.40, lo=0.0, hi=5.0, unit="m", gcs="ZONE_MARGIN_M",
                            doc="the widest margin kept between the hull outline and any obstacle ...")
    min_margin_m: float = param(0.05, lo=0.0, hi=5.0, unit="m", gcs="ZONE_MARGIN_MIN", doc="... down to this, when nothing wider fits")
    lookahead_m: float = param(6.0, lo=0.1, hi=50.0, unit="m", gcs="ZONE_LOOK_M",
                               doc="the hull is swept straight ahead this far at the widest margin ...")
    min_lookahead_m: float = param(1.0, lo=0.1, hi=50.0, unit="m", gcs="ZONE_LOOK_MIN", doc="... and this far at the narrowest")
    margin_levels: int = param(6, lo=1, hi=16, doc="margin/look-ahead levels between the two")
    heading_step_deg: float = param(2.0, lo=0.1, hi=10.0, unit="deg", doc="candidate headings every this many degrees (must divide 360)")
    level_penalty_deg: float = param(30.0, lo=0.0, hi=180.0, unit="deg", doc="cost of each level below the widest, in degrees of heading")
    turn_weight: float = param(0.25, lo=0.0, hi=10.0, doc="cost per degree of turn from the current heading")
    turn_overshoot: float = param(0.3, lo=0.0, hi=2.0, doc="the heading loop's overshoot allowed for when checking a turn in place")
    los_lookahead_m: float = param(8.0, lo=0.0, hi=100.0, unit="m",
                                   doc="the goal bearing follows the mission leg, this far ahead (line of sight; 0: straight at the waypoint)")
    ttc_s: float = param(1.5, lo=0.1, hi=30.0, unit="s", gcs="ZONE_TTC_S",
                         doc="speed limit: free distance ahead (less stop_gap_m) over this time")
    stop_gap_m: float = param(0.3, lo=0.0, hi=10.0, unit="m", gcs="ZONE_STOP_GAP_M", doc="stop this short of an obstacle ahead")
    slow_clearance_m: float = param(0.6, lo=0.0, hi=10.0, unit="m", gcs="ZONE_SLOW_CLR_M",
                                    doc="below this clearance in any direction the speed limit falls ...")
    stop_clearance_m: float = param(0.15, lo=0.0, hi=10.0, unit="m", gcs="ZONE_STOP_CLR_M", doc="... to min_speed_m_s at this clearance")
    min_speed_m_s: float = param(0.3, lo=0.0, hi=5.0, unit="m/s", doc="the slowest the speed limit goes while the path is clear")
    cruise_speed_m_s: float = param(1.5, lo=0.1, hi=5.0, unit="m/s", gcs="ZONE_CRUISE_SPD",
                                    cite="paper: Table 5 (60 % thrust, the n0 schedule's cruise)",
                                    doc="the speed limit rises to this at slow_clearance_m, and the heading error scales it down")

    def _check(self) -> None:
        if self.min_margin_m > self.margin_m:
            self._refuse("min_margin_m", f"must not exceed margin_m, got {self.min_margin_m} > {self.margin_m}")
        if self.min_lookahead_m > self.lookahead_m:
            self._refuse("min_lookahead_m", f"must not exceed lookahead_m, got {self.min_lookahead_m} > {self.lookahead_m}")
        steps = 360.0 / self.heading_step_deg
        if abs(steps - round(steps)) >= 1e-9:
            self._refuse("heading_step_deg", f"must divide 360, got {self.heading_step_deg}")
        if self.stop_clearance_m >= self.slow_clearance_m:
            self._refuse("stop_clearance_m", f"must be below slow_clearance_m, got {self.stop_clearance_m} >= {self.slow_clearance_m}")
        if self.min_speed_m_s > self.cruise_speed_m_s:
            self._refuse("min_speed_m_s", f"must not exceed cruise_speed_m_s, got {self.min_speed_m_s} > {self.cruise_speed_m_s}")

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
    zones, in_range, _ = zones_and_nearest(recognition, detection_range_m)
    return zones, in_range


def zones_and_nearest(rec: Recognition, detection_range_m: float
                       ) -> tuple[tuple[SafetyZone, ...], np.ndarray, float | None]:
    """:func:`safety_zones`, and the nearest return of an obstacle in range (None: none)."""
    if rec.full_circle:  # obstacle by obstacle, compiled
        in_range, fields, nearest = _kernels.full_circle_zones(rec.first_pos, rec.last_pos, rec.range_m,
                                                               rec.min_range_m, rec.angles_deg, rec.ranges_m,
                                                               detection_range_m)
        if fields is None:  # the whole circle is free: one zone centred on the bow
            return (SafetyZone(-180.0, 180.0, None, None),), in_range, None
        return tuple(map(SafetyZone, *fields)), in_range, nearest
    zones, in_range = _safety_zones(rec, detection_range_m)
    return zones, in_range, float(rec.min_range_m[in_range].min()) if in_range.size else None


def _safety_zones(rec: Recognition, detection_range_m: float) -> tuple[tuple[SafetyZone, ...], np.ndarray]:
    """:func:`safety_zones` of a partial scan, obstacle by obstacle."""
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
        return (SafetyZone(float(ang[0]), float(ang[-1]), None, None),), in_range
    dist = dist_a.tolist()
    zones: list[SafetyZone] = []
    f, lst = first.tolist(), last.tolist()
    rr = rec.ranges_m
    if f[0] > 0:
        zones.append(SafetyZone(float(ang[0]), float(ang[f[0]]), None, dist[0], None, float(rr[f[0]])))
    for j in range(m - 1):
        if f[j + 1] - lst[j] > 1:
            zones.append(SafetyZone(float(ang[lst[j]]), float(ang[f[j + 1]]), dist[j], dist[j + 1],
                                    float(rr[lst[j]]), float(rr[f[j + 1]])))
    if lst[-1] < n - 1:
        zones.append(SafetyZone(float(ang[lst[-1]]), float(ang[-1]), dist[-1], None, float(rr[lst[-1]]), None))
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


def signed_bearing_ccw(angle_ccw_deg: float) -> float:
    """An angle counter-clockwise from the bow, wrapped to (-180, 180]."""
    wrapped = -((-angle_ccw_deg + 180.0) % 360.0 - 180.0)
    return 0.0 if wrapped == 0.0 else float(wrapped)
