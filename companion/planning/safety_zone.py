"""One scan planned: recognition, the safety zones and the heading (section 3.4).

:func:`plan_scan` hands the scan to :func:`companion.perception.obstacles.recognise_obstacles`,
builds the safety zones from the recognition (:mod:`companion.planning.zones`, eq. 10) and
chooses the heading with the paper's method (:mod:`companion.planning.paper_planner`: the
widest zone, eq. 11) or ours (:mod:`companion.planning.hull_planner`: the swept-hull
check, with a speed limit), as ``ZoneParams.planner`` says.
"""
from __future__ import annotations

import numpy as np

from companion.perception.obstacles import ObstacleParams, recognise_obstacles
from companion.planning.hull_planner import plan_swept_hull
from companion.planning.paper_planner import plan_widest_zone
from companion.planning.zones import ScanPlan, ZoneParams, zones_and_nearest

__all__ = ["ScanPlan", "ZoneParams", "plan_scan"]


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
    zones, in_range, nearest = zones_and_nearest(rec, detect)
    if not zones:
        return ScanPlan(rec, in_range, zones, None, None, None, nearest)
    if zone_params.planner == "paper":
        return plan_widest_zone(rec, in_range, zones, nearest, zone_params)
    return plan_swept_hull(rec, in_range, zones, nearest, zone_params, goal_ccw_deg, prefer_ccw_deg, goal_distance_m,
                      hull_length_m, hull_width_m, fence_points)
