"""What the live view shows at one step, as a plain JSON-ready dict.

:func:`build_snapshot` turns the loop's values (the autopilot's output and its scan plan,
the position, the mission, the tracks, the engagement, the latency) into one dict; the
view's server (:mod:`companion.view.server`) encodes it once per step for every browser.
It is pure: no clock, no I/O, no import of the server.

Frames and signs, as everywhere in the companion: positions in local NED about home
(``north_m``, ``east_m``); headings clockwise from north in degrees; the scan's and the
planner's angles counter-clockwise from the bow (``*_ccw_deg``), as the LiDAR index runs;
``desired_bearing_deg`` clockwise from the bow.  Missing values are ``None`` (JSON
``null``); a beam without a return has range ``None``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from companion.autopilot import AutopilotOutput
from companion.control.engagement import Engagement
from companion.perception.tracking import Track, TrackingParams, TrackSet, moving_tracks
from companion.planning.guidance import Mission

FAILSAFE_MODES = {
    "lidar-stale": "LiDAR silent: no forward thrust",
    "no-gps": "no GPS fix: stopped",
    "blocked": "boxed in: no safety zone, stopped",
    "back-out": "no room ahead: backing out",
}
LINK_LOST = "flight controller link lost"  # companion.control.engagement's reason
ROUND_M = 3  # decimals kept: millimetres and thousandths of a degree are plenty for a screen


def _num(value: float | None, nd: int = ROUND_M) -> float | None:
    """A finite float rounded to ``nd`` decimals, else None (JSON has no NaN or inf)."""
    if value is None:
        return None
    v = float(value)
    return round(v, nd) if math.isfinite(v) else None


def _rounded(values: Any, nd: int = ROUND_M, positive: bool = False) -> list[float | None]:
    """An array as a list of rounded floats, None where not finite (or not > 0 with ``positive``)."""
    a = np.round(np.asarray(values, dtype=float), nd)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(a) | (a <= 0.0) if positive else ~np.isfinite(a)
    out: list[float | None] = a.tolist()
    for k in np.flatnonzero(bad).tolist():
        out[k] = None
    return out


def mission_points(mission: Mission | None) -> list[dict[str, Any]]:
    """The mission's positional items in order: ``{index, seq, kind, north_m, east_m}``.

    ``index`` is the step index the autopilot's ``waypoint_index`` counts (the waypoint's
    index for a mission without steps); ``seq`` the item's number on the flight controller.
    A return to launch is drawn at home.
    """
    if mission is None:
        return []
    if not mission.steps:
        return [{"index": k, "seq": k + 1, "kind": "waypoint", "north_m": _num(w.north_m), "east_m": _num(w.east_m)}
                for k, w in enumerate(mission.waypoints)]
    points = []
    for k, s in enumerate(mission.steps):
        if s.point is not None:
            n, e = s.point.north_m, s.point.east_m
        elif s.kind == "rtl":
            n, e = mission.home_ned_m
        else:
            continue
        points.append({"index": k, "seq": s.seq, "kind": s.kind, "north_m": _num(n), "east_m": _num(e)})
    return points


def _track(tr: Track, moving_ids: set[int]) -> dict[str, Any]:
    return {"id": tr.track_id, "north_m": _num(tr.north_m), "east_m": _num(tr.east_m),
            "vel_north_m_s": _num(tr.vel_north_m_s), "vel_east_m_s": _num(tr.vel_east_m_s),
            "radius_m": _num(tr.radius_m), "hits": tr.hits, "moving": tr.track_id in moving_ids}


def build_snapshot(
    t_s: float,
    out: AutopilotOutput | None,
    north_m: float | None,
    east_m: float | None,
    heading_deg: float | None,
    scan: tuple[Sequence[float], Sequence[float]] | None = None,
    mission: Mission | None = None,
    tracks: TrackSet | None = None,
    tracking: TrackingParams | None = None,
    engagement: Engagement | None = None,
    latency_ms: float | None = None,
    trail: Sequence[tuple[float, float]] = (),
    speed_m_s: float | None = None,
    detection_range_m: float | None = None,
    boat_length_m: float | None = None,
    boat_width_m: float | None = None,
) -> dict[str, Any]:
    """The view's snapshot of one step.

    Parameters
    ----------
    t_s : float
        Flight-controller time of the step, s.
    out : AutopilotOutput or None
        The step's output (None before the first step); its ``plan`` gives the scan's
        obstacles, zones and the chosen zone.
    north_m, east_m : float or None
        Position in local NED, m (None without a fix).
    heading_deg : float or None
        Heading, clockwise from north, degrees.
    scan : (angles, ranges) or None
        The scan the step planned on: angles counter-clockwise from the bow in degrees,
        ranges in metres (NaN, inf or 0: no return).
    tracks : TrackSet or None
        The tracker's state; with ``tracking`` (its parameters) the tracks taken as
        moving are marked, with their velocity relative to the common drift
        (:func:`companion.perception.tracking.moving_tracks`).
    engagement : Engagement or None
        Whether the companion drives, and why.
    latency_ms : float or None
        From the triggering message's arrival to the command out, ms (None when no
        command went out).
    trail : sequence of (north_m, east_m)
        Past positions, oldest first, as they are to be sent (rounded).
    detection_range_m : float or None
        The planner's detection range (obstacles beyond it bound no zone), m.
    boat_length_m, boat_width_m : float or None
        The hull's size, for the drawing, m.

    Returns
    -------
    dict
        Keys ``t_s, north_m, east_m, heading_deg, desired_heading_deg, heading_error_deg,
        speed_m_s, port_pct, stbd_pct, n0_pct, n_pct, mode, engaged, engage_reason,
        failsafe, latency_ms, scan, obstacles, zones, chosen_zone, desired_bearing_deg,
        unseen, tracks, mission, current_index, trail, detection_range_m, boat`` (see the
        module docstring for frames and signs).
    """
    plan = out.plan if out is not None else None
    snap_scan: dict[str, Any] | None = None
    unseen = None
    if scan is not None:
        angles, ranges = scan
        snap_scan = {"angles_ccw_deg": _rounded(angles), "ranges_m": _rounded(ranges, positive=True)}
        if plan is not None and not plan.recognition.full_circle and len(angles):
            unseen = {"start_ccw_deg": _num(angles[-1]), "end_ccw_deg": _num(angles[0])}
    obstacles: list[dict[str, Any]] = []
    zones: list[dict[str, Any]] = []
    chosen = None
    if plan is not None:
        in_range = set(plan.in_range_index.tolist())
        obstacles = [{"start_ccw_deg": _num(o.start_ccw_deg), "end_ccw_deg": _num(o.end_ccw_deg),
                      "range_m": _num(o.range_m), "min_range_m": _num(o.min_range_m), "in_range": k in in_range}
                     for k, o in enumerate(plan.obstacles)]
        zones = [{"start_ccw_deg": _num(z.start_ccw_deg), "end_ccw_deg": _num(z.end_ccw_deg),
                  "start_range_m": _num(z.start_range_m), "end_range_m": _num(z.end_range_m)} for z in plan.zones]
        chosen = plan.chosen_zone
    moving: tuple[Track, ...] = ()
    if tracks is not None and tracking is not None and tracks.tracks:
        moving = moving_tracks(tracks, tracking)
    moving_ids = {tr.track_id for tr in moving}
    by_id = {tr.track_id: tr for tr in moving}  # moving tracks carry the drift-corrected velocity
    track_list = [_track(by_id.get(tr.track_id, tr), moving_ids) for tr in (tracks.tracks if tracks else ())]
    mode = out.mode if out is not None else None
    failsafe = FAILSAFE_MODES.get(mode) if mode else None
    if engagement is not None and engagement.reason == LINK_LOST:
        failsafe = LINK_LOST
    return {
        "t_s": _num(t_s),
        "north_m": _num(north_m),
        "east_m": _num(east_m),
        "heading_deg": _num(heading_deg % 360.0 if heading_deg is not None else None, 2),
        "desired_heading_deg": _num(out.desired_heading_deg % 360.0 if out and out.desired_heading_deg is not None
                                    else None, 2),
        "heading_error_deg": _num(out.heading_error_deg if out else None, 2),
        "speed_m_s": _num(speed_m_s),
        "port_pct": _num(out.thrust.port_pct if out else None, 1),
        "stbd_pct": _num(out.thrust.stbd_pct if out else None, 1),
        "n0_pct": _num(out.n0_pct if out else None, 1),
        "n_pct": _num(out.n_pct if out else None, 1),
        "mode": mode,
        "engaged": bool(engagement is not None and engagement.engaged),
        "engage_reason": engagement.reason if engagement is not None else None,
        "failsafe": failsafe,
        "latency_ms": _num(latency_ms),
        "scan": snap_scan,
        "obstacles": obstacles,
        "zones": zones,
        "chosen_zone": chosen,
        "desired_bearing_deg": _num(plan.desired_bearing_deg if plan is not None else None, 2),
        "nearest_obstacle_m": _num(out.nearest_obstacle_m if out else None),
        "unseen": unseen,
        "tracks": track_list,
        "mission": mission_points(mission),
        "current_index": out.waypoint_index if out is not None else None,
        "trail": list(trail),  # rounded by the caller (companion.view.server keeps it so)
        "detection_range_m": _num(detection_range_m),
        "boat": {"length_m": _num(boat_length_m), "width_m": _num(boat_width_m)},
    }
