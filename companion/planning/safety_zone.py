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

Angles here are counter-clockwise from the bow (the LiDAR's convention, unwrapped:
``end_ccw_deg >= start_ccw_deg``); :func:`companion.frames.ccw_from_bow_to_cw_bearing_deg`
turns the chosen angle into a clockwise bearing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from companion.frames import ccw_from_bow_to_cw_bearing_deg
from companion.perception.obstacles import Obstacle, ObstacleParams, Recognition, recognise_obstacles

HeadingWeighting = Literal["text", "printed"]


class ZoneParamsError(ValueError):
    """Bad safety-zone parameters."""


@dataclass(frozen=True, slots=True)
class ZoneParams:
    """Safety-zone parameters.

    ``planner = "paper"`` is section 3.4 as written: the widest zone, heading by eq. 11.
    ``planner = "ours"`` keeps the zones and adds what a boat needs: a zone is usable
    only if the hull fits through it (each edge is moved inward by
    asin(clearance_m / d_edge), and nothing may be left), the usable zone nearest the
    goal bearing is chosen (the widest when there is no goal), the heading is the goal
    bearing clamped into the usable part of the zone (eq. 11 clamped without a goal), and
    the previous choice is kept unless another zone is better by ``hysteresis_deg``.
    """

    detection_range_m: float = 5.0
    heading_weighting: HeadingWeighting = "text"
    planner: str = "ours"
    clearance_m: float = 0.47  # half the hull width (0.32 m, Table 1) plus 0.15 m
    hysteresis_deg: float = 10.0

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


@dataclass(frozen=True)
class ScanPlan:
    """Everything the planner concluded from one scan."""

    recognition: Recognition
    in_range_index: np.ndarray  # which obstacles lie inside the detection range (they bound zones)
    zones: tuple[SafetyZone, ...]
    chosen_zone: int | None
    desired_ccw_deg: float | None  # unwrapped, inside the chosen zone
    desired_bearing_deg: float | None  # clockwise from the bow, in (-180, 180]
    nearest_obstacle_m: float | None  # closest return of an obstacle in range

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
    rec = recognition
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
        st = ang[last].tolist()
        en = end.tolist()
        edge_st = rec.ranges_m[last].tolist()
        edge_en = rec.ranges_m[nxt].tolist()
        return tuple(
            SafetyZone(st[j], en[j], dist[j], dist[(j + 1) % m], edge_st[j], edge_en[j])
            for j in (free > 0).nonzero()[0].tolist()
        ), in_range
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
    """The part of a zone the hull can steer through: each edge moved in by asin(c / d).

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


def _distance_to_interval(goal_ccw_deg: float, lo: float, hi: float) -> tuple[float, float]:
    """(angular distance from the goal to [lo, hi], the goal clamped into it), unwrapped."""
    g = lo + (goal_ccw_deg - lo) % 360.0
    if g <= hi:
        return 0.0, g
    above, below = g - hi, lo + 360.0 - g
    return (above, hi) if above <= below else (below, lo)


def plan_scan(
    angles_ccw_deg,
    ranges_m,
    obstacle_params: ObstacleParams = ObstacleParams(),
    zone_params: ZoneParams = ZoneParams(),
    goal_ccw_deg: float | None = None,
    prefer_ccw_deg: float | None = None,
    goal_distance_m: float | None = None,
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
        away from it.
    """
    rec = recognise_obstacles(angles_ccw_deg, ranges_m, obstacle_params)
    detect = zone_params.detection_range_m
    if zone_params.planner == "ours" and goal_distance_m is not None:
        detect = min(detect, goal_distance_m + zone_params.clearance_m)
    zones, in_range = safety_zones(rec, detect)
    nearest = float(rec.min_range_m[in_range].min()) if in_range.size else None
    if not zones:
        return ScanPlan(rec, in_range, zones, None, None, None, nearest)
    if zone_params.planner == "paper":
        widths = [z.end_ccw_deg - z.start_ccw_deg for z in zones]
        chosen = max(range(len(zones)), key=widths.__getitem__)  # the widest zone; the first of equals
        desired_ccw = zone_heading_ccw_deg(zones[chosen], zone_params.heading_weighting)
        return ScanPlan(rec, in_range, zones, chosen, desired_ccw, ccw_from_bow_to_cw_bearing_deg(desired_ccw), nearest)

    best: tuple[float, float, int, float] | None = None  # (cost, -width, index, heading)
    keep: tuple[float, int, float] | None = None
    for i, z in enumerate(zones):
        lo, hi = usable_interval(z, zone_params.clearance_m, detect)
        if lo > hi:
            continue  # the hull does not fit through
        if goal_ccw_deg is None:
            heading = min(max(zone_heading_ccw_deg(z, zone_params.heading_weighting), lo), hi)
            cost = -(hi - lo)
        else:
            cost, heading = _distance_to_interval(goal_ccw_deg, lo, hi)
        candidate = (cost, -(hi - lo), i, heading)
        if best is None or candidate[:2] < best[:2]:
            best = candidate
        if prefer_ccw_deg is not None and _distance_to_interval(prefer_ccw_deg, lo, hi)[0] == 0.0:
            keep = (cost, i, heading)
    if best is None:
        return ScanPlan(rec, in_range, zones, None, None, None, nearest)
    cost, _, chosen, heading = best
    if keep is not None and keep[1] != chosen and keep[0] <= cost + zone_params.hysteresis_deg:
        cost, chosen, heading = keep
    return ScanPlan(rec, in_range, zones, chosen, heading, ccw_from_bow_to_cw_bearing_deg(heading), nearest)
