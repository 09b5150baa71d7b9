"""Waypoint guidance (section 3.3, eq. 5) and a mission as an ordered list of waypoints.

The desired heading towards a waypoint is the bearing from the boat to it in the local NED
frame (the paper converts both to UTM-K first and takes ψd = atan((y_wp - y_s)/(x_wp - x_s)),
with x north and y east).  ``atan2`` makes all four quadrants work::

    ψd = atan2(y_wp - y_s, x_wp - x_s)      # eq. 5, clockwise from north

A waypoint is reached inside a 2.5 m radius, about twice the boat's length (Fossen 2002).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from math import atan2, degrees, hypot

import numpy as np

from companion.param_schema import ParamSet, param
from companion.types import frozen_constructor


class MissionError(ValueError):
    """An empty mission, a bad waypoint or a bad radius."""


@dataclass(frozen=True, slots=True)
class GuidanceParams(ParamSet):
    """Arrival radius (section 3.3) and the grid used for local coordinates."""

    arrival_radius_m: float = param(2.5, lo=0.1, hi=100.0, unit="m", gcs="WP_ARRIVE_M",
                                    cite="paper: section 3.3 (about twice the boat length, after Fossen 2002)",
                                    doc="a waypoint is reached inside this radius (when the mission item gives none)")
    projection: str = param("auto", choices=("auto", "utmk", "utm"), cite="paper: section 3.3, UTM-K; ours: auto",
                            doc="auto: UTM-K (EPSG:5179) in Korea, the point's UTM zone elsewhere; utmk; utm")


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A waypoint in the local NED frame; ``radius_m`` overrides the default arrival radius."""

    north_m: float
    east_m: float
    radius_m: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.north_m) and math.isfinite(self.east_m)):
            raise MissionError(f"waypoint position must be finite, got ({self.north_m}, {self.east_m})")
        if self.radius_m is not None and not self.radius_m > 0.0:
            raise MissionError(f"waypoint radius must be > 0 m, got {self.radius_m}")


def bearing_to_deg(north_m: float, east_m: float, target_north_m: float, target_east_m: float) -> float:
    """Bearing from a position to a target, clockwise from north, in [0, 360) (eq. 5)."""
    return degrees(atan2(target_east_m - east_m, target_north_m - north_m)) % 360.0  # eq. 5


def los_bearing_deg(start_north_m: float, start_east_m: float, north_m: float, east_m: float,
                    target_north_m: float, target_east_m: float, lookahead_m: float) -> float:
    """Line-of-sight bearing along the leg from a start point to a target (beyond the paper).

    The boat is projected onto the leg; it steers at the point ``lookahead_m`` farther
    along the leg, or at the target itself once that point would lie beyond it (Fossen
    2011, section 10.3.2, the lookahead-based LOS).  Off the leg by a cross-track
    distance ``e``, this points back toward the leg at ``atan(e / lookahead)``, so the boat
    does not wander away from the straight line between its waypoints.  A zero-length leg
    or ``lookahead_m <= 0`` gives the plain bearing of eq. 5.

    Returns
    -------
    float
        Bearing clockwise from north in [0, 360).
    """
    dn, de = target_north_m - start_north_m, target_east_m - start_east_m
    leg = hypot(dn, de)
    if not (leg <= 0.0 or lookahead_m <= 0.0):
        un, ue = dn / leg, de / leg
        ahead = (north_m - start_north_m) * un + (east_m - start_east_m) * ue + lookahead_m  # along the leg
        if not ahead >= leg:
            target_north_m, target_east_m = start_north_m + ahead * un, start_east_m + ahead * ue
    return bearing_to_deg(north_m, east_m, target_north_m, target_east_m)


def fence_points_ccw(polygon_ned_m: tuple[tuple[float, float], ...], north_m: float, east_m: float,
                     heading_deg: float, reach_m: float, spacing_m: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Points along a keep-in polygon's edges, as a scanner at the boat would see them.

    Each edge is sampled every ``spacing_m`` (a loop over the edges, vectorised along
    each); the points within ``reach_m`` of the boat are returned as angles
    counter-clockwise from the bow (the LiDAR's convention) and ranges, so the planner can
    treat the fence like the returns of a wall.

    Returns
    -------
    (angles_ccw_deg, ranges_m) : arrays (P,)
    """
    if not polygon_ned_m:
        return np.empty(0), np.empty(0)
    try:
        edges = _fence_edges(polygon_ned_m, spacing_m)
    except TypeError:  # vertices given as lists: not hashable, so not cached
        edges = _fence_edges.__wrapped__(polygon_ned_m, spacing_m)
    if len(edges) == 1:
        pn, pe = edges[0][1], edges[0][2]
    else:
        # Edges whose segment lies beyond reach hold no point within it (a margin covers
        # the rounding of the sampled points); the others keep their order.
        near_edges = [(pn, pe) for seg, pn, pe in edges
                      if _segment_distance_m(seg, north_m, east_m) <= reach_m + 1e-6]
        if not near_edges:
            return np.empty(0), np.empty(0)
        if len(near_edges) == 1:
            pn, pe = near_edges[0]
        else:
            pn = np.concatenate([e[0] for e in near_edges])
            pe = np.concatenate([e[1] for e in near_edges])
    dn, de = pn - north_m, pe - east_m
    rng = np.hypot(dn, de)
    near = rng <= reach_m
    bearing = np.degrees(np.arctan2(de[near], dn[near]))  # clockwise from north
    return (-(bearing - heading_deg) + 180.0) % 360.0 - 180.0, rng[near]


def _segment_distance_m(seg: tuple[float, float, float, float], north_m: float, east_m: float) -> float:
    """Distance from a point to the segment (n1, e1)-(n2, e2)."""
    n1, e1, n2, e2 = seg
    dn, de = n2 - n1, e2 - e1
    length2 = dn * dn + de * de
    u = 0.0 if length2 == 0.0 else min(1.0, max(0.0, ((north_m - n1) * dn + (east_m - e1) * de) / length2))
    return math.hypot(north_m - (n1 + u * dn), east_m - (e1 + u * de))


@functools.lru_cache(maxsize=16)
def _fence_edges(polygon_ned_m: tuple[tuple[float, float], ...], spacing_m: float
                 ) -> tuple[tuple[tuple[float, float, float, float], np.ndarray, np.ndarray], ...]:
    """Each edge of the polygon: its end points and its samples every ``spacing_m``
    (north and east, read-only), computed once per polygon."""
    out = []
    n = len(polygon_ned_m)
    for i in range(n):
        (n1, e1), (n2, e2) = polygon_ned_m[i], polygon_ned_m[(i + 1) % n]
        length = math.hypot(n2 - n1, e2 - e1)
        k = max(2, int(math.ceil(length / spacing_m)) + 1)
        u = np.linspace(0.0, 1.0, k)
        pn, pe = n1 + u * (n2 - n1), e1 + u * (e2 - e1)
        pn.setflags(write=False)
        pe.setflags(write=False)
        out.append(((float(n1), float(e1), float(n2), float(e2)), pn, pe))
    return tuple(out)


def distance_m(north_m: float, east_m: float, target_north_m: float, target_east_m: float) -> float:
    """Horizontal distance between two local NED points."""
    return math.hypot(target_north_m - north_m, target_east_m - east_m)


def has_arrived(north_m: float, east_m: float, waypoint: Waypoint, default_radius_m: float = 2.5) -> bool:
    """Whether the boat is inside the waypoint's arrival circle (strictly inside the radius)."""
    radius_m = waypoint.radius_m if waypoint.radius_m is not None else default_radius_m
    if not radius_m > 0.0:
        raise MissionError(f"arrival radius must be > 0 m, got {radius_m}")
    return distance_m(north_m, east_m, waypoint.north_m, waypoint.east_m) < radius_m


STEP_KINDS = ("waypoint", "loiter_time", "loiter_unlim", "rtl", "speed", "jump", "set_home")
NAV_KINDS = ("waypoint", "loiter_time", "loiter_unlim", "rtl")


@dataclass(frozen=True, slots=True)
class MissionStep:
    """One mission item the boat runs, as ArduPilot's AUTO runs it (local NED).

    ``kind``: ``waypoint`` (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT), ``loiter_time``
    (NAV_LOITER_TIME: hold inside the point's radius for ``hold_s`` from arrival),
    ``loiter_unlim`` (NAV_LOITER_UNLIM: hold until the mission changes), ``rtl``
    (NAV_RETURN_TO_LAUNCH: go home, then the mission is complete), ``speed``
    (DO_CHANGE_SPEED: ``speed_m_s`` from the next leg, None: unchanged), ``jump``
    (DO_JUMP to step index ``jump_to``, ``repeat`` more times, -1: forever), ``set_home``
    (DO_SET_HOME: ``point``, or the boat's position when ``point`` is None).
    ``seq`` is the item's number in the mission (item 0 being home).
    """

    kind: str
    seq: int
    point: Waypoint | None = None
    hold_s: float = 0.0
    speed_m_s: float | None = None
    jump_to: int = 0
    repeat: int = 0

    def __post_init__(self) -> None:
        if self.kind not in STEP_KINDS:
            raise MissionError(f"unknown mission step {self.kind!r}")
        if self.kind in ("waypoint", "loiter_time", "loiter_unlim") and self.point is None:
            raise MissionError(f"a {self.kind} step needs a point (item {self.seq})")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise MissionError(f"hold time must be >= 0 s, got {self.hold_s} (item {self.seq})")
        if self.speed_m_s is not None and not (math.isfinite(self.speed_m_s) and self.speed_m_s > 0.0):
            raise MissionError(f"speed must be > 0 m/s, got {self.speed_m_s} (item {self.seq})")
        if self.repeat < -1:
            raise MissionError(f"jump repeat must be >= -1, got {self.repeat} (item {self.seq})")


@dataclass(frozen=True, slots=True)
class Mission:
    """An ordered list of waypoints, and optionally a keep-in polygon (a geofence).

    ``keep_in_ned_m``: vertices (north, east) of a polygon the boat must stay inside,
    local NED, m -- a course's side lines, which no sensor sees; empty when there is
    none.  The planner ``ours`` keeps the hull off its edges like off an obstacle.

    ``steps``: the items the boat runs (:class:`MissionStep`, run by
    :mod:`companion.planning.mission_run`); empty: the waypoints in order.
    ``waypoints`` then holds the points of the positional steps.  ``home_ned_m`` is
    where NAV_RETURN_TO_LAUNCH goes (until a DO_SET_HOME moves it).
    """

    waypoints: tuple[Waypoint, ...]
    keep_in_ned_m: tuple[tuple[float, float], ...] = ()
    steps: tuple[MissionStep, ...] = ()
    home_ned_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.waypoints) == 0:
            raise MissionError("a mission needs at least one waypoint")
        if not self.steps:
            object.__setattr__(self, "steps", tuple(MissionStep("waypoint", k + 1, w) for k, w in enumerate(self.waypoints)))
        for step in self.steps:
            if step.kind == "jump" and not 0 <= step.jump_to < len(self.steps):
                raise MissionError(f"item {step.seq}: jump to step {step.jump_to} outside a mission of {len(self.steps)}")
        if self.keep_in_ned_m and len(self.keep_in_ned_m) < 3:
            raise MissionError(f"a keep-in polygon needs at least 3 vertices, got {self.keep_in_ned_m!r}")
        for vertex in self.keep_in_ned_m:
            if len(vertex) != 2 or not all(math.isfinite(v) for v in vertex):
                raise MissionError(f"keep-in vertices must be finite (north, east) pairs, got {vertex!r}")

    @classmethod
    def from_points(cls, points_ned_m, radius_m: float | None = None) -> "Mission":
        return cls(tuple(Waypoint(float(n), float(e), radius_m) for n, e in points_ned_m))

    def __len__(self) -> int:
        return len(self.waypoints)


@dataclass(frozen=True, slots=True)
class MissionProgress:
    """Where the boat is in a mission: the index of the step (waypoint) being followed.

    What ArduPilot's AUTO keeps besides: the speed set by the last DO_CHANGE_SPEED
    (None: the boat's own), when the boat arrived inside a loiter's circle (the hold's
    clock), the jumps done so far (step index, times) and a home moved by DO_SET_HOME.
    """

    index: int = 0
    complete: bool = False
    speed_m_s: float | None = None
    hold_since_s: float | None = None
    jumps: tuple[tuple[int, int], ...] = ()
    home_ned_m: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class GuidanceOutput:
    progress: MissionProgress
    desired_heading_deg: float | None  # None once the mission is complete
    distance_to_waypoint_m: float | None
    arrived_at: int | None  # index of the waypoint reached in this step, if any


def guidance_step(
    progress: MissionProgress, mission: Mission, north_m: float, east_m: float, arrival_radius_m: float = 2.5
) -> GuidanceOutput:
    """Advance through the mission and give the heading to the current waypoint.

    At most one waypoint is passed per step, so each arrival is reported.
    """
    return _new_guidance_output(*guidance_values(progress, mission, north_m, east_m, arrival_radius_m))


def guidance_values(
    progress: MissionProgress, mission: Mission, north_m: float, east_m: float, arrival_radius_m: float = 2.5
) -> tuple[MissionProgress, float | None, float | None, int | None]:
    """:func:`guidance_step`'s output as a tuple, for the control step.

    Returns
    -------
    (progress, desired_heading_deg, distance_to_waypoint_m, arrived_at)
        The fields of :class:`GuidanceOutput`, in order.
    """
    from companion.planning.mission_run import (
        mission_values,  # the one implementation (it imports this module)
    )

    mv = mission_values(progress, mission, north_m, east_m, 0.0, arrival_radius_m)
    return mv.progress, mv.bearing_deg, mv.distance_m, mv.arrived_at


_new_guidance_output = frozen_constructor(GuidanceOutput)
