"""One step of the autopilot: estimate → zone → heading → PID → mixer (Fig. 10).

This is the pure core the runtime calls once per new LiDAR scan (or per new
attitude/position message when there is no LiDAR).  It owns no clock and does no I/O:
the caller passes the time of the newest sensor message and the ages of the others, and
gets back the thrust per side and everything worth logging.

Failsafes decided here, from data (a stale sensor is data):

- LiDAR silent for longer than ``lidar_timeout_s`` → n0 = 0 (no forward thrust; the
  heading is still held) until scans come back;
- no usable position (no GPS fix, or older than ``gps_timeout_s``) → both thrusters
  neutral (stop);
- mission complete → brake astern while the boat still goes ahead (when its speed is
  known; for at most ``BRAKE_MAX_S``), then both thrusters neutral; the last waypoint is approached at reduced n0;
- obstacles in range and no safety zone (``blocked``) → n0 = 0 and the heading is held;
- a dead end (standing still for ``STUCK_S``, aligned with a heading whose way is shut, so
  that the speed limit keeps n0 at 0) → back out astern (``back-out``) for ``BACK_OUT_S``
  with the heading held, if the scan shows nothing near astern; then plan again.

Beyond the paper, n0 shrinks with the heading error (``thrust.turn_slowdown_deg``): the
boat turns before it goes, instead of sweeping wide at cruise speed.  With the planner
``ours`` the plan also carries a speed limit (free distance ahead over a time to
collision, and a crawl when the hull is close to anything): n0 is capped at the thrust
that holds that speed (Table 5, scaled down to rest below its first row), and when the
boat is faster than the limit by more than ``OVERSPEED_M_S`` it brakes astern, in
proportion to the excess; if it must also turn by more than ``TURN_AFTER_STOP_DEG`` while
faster than ``TURN_SPEED_M_S`` and the way ahead is free for its stopping distance, it
holds its heading until it is slow, since a sharp turn at speed swings the hull wide.
``blocked`` brakes the same way while the boat still moves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from companion.control.mixer import ThrustCommand, base_thrust_pct, mix_thrust, thrust_for_speed_from_rest_pct
from companion.control.pid import PidOutput, PidState, heading_pid_step
from companion.io.params import CompanionParams
from companion.perception.obstacles import corridor_clearance_m
from companion.perception.tilt import drop_water_returns, tilt_may_hide
from companion.perception.tracking import (TrackSet, inject_predicted, inject_remembered, moving_tracks,
                                          remembered_tracks, scan_clusters, track_step)
from companion.planning.guidance import Mission, MissionProgress, fence_points_ccw, guidance_step, los_bearing_deg
from companion.planning.mode import select_heading
from companion.frames import wrap_180_deg
from companion.planning.safety_zone import CRUISE_SPEED_M_S, ScanPlan, plan_scan
from companion.types import FailsafeParams


class AutopilotInputError(ValueError):
    """A non-finite or inconsistent input to the autopilot step."""


@dataclass(frozen=True, slots=True)
class AutopilotInputs:
    """What the autopilot knows at one step.

    ``scan`` is the newest LiDAR scan as (angles counter-clockwise from the bow in
    degrees, ranges in metres), None without a LiDAR or before the first scan;
    ``lidar_age_s``/``gps_age_s`` are the ages of the newest scan and fix at ``t_s``
    (None: never received).
    """

    t_s: float
    north_m: float | None
    east_m: float | None
    heading_deg: float
    yaw_rate_deg_s: float | None = None
    scan: tuple[Any, Any] | None = None
    lidar_age_s: float | None = None
    gps_age_s: float | None = None
    speed_m_s: float | None = None  # speed through the water or over ground, for braking
    surge_m_s: float | None = None  # signed speed along the bow (ahead > 0), when known
    roll_deg: float | None = None  # attitude (starboard down, bow up positive), for the LiDAR's tilt
    pitch_deg: float | None = None


@dataclass(frozen=True, slots=True)
class AutopilotState:
    progress: MissionProgress = field(default_factory=MissionProgress)
    pid: PidState = field(default_factory=PidState)
    last_desired_deg: float | None = None  # for the planner's hysteresis
    leg_start_ned_m: tuple[float, float] | None = None  # where the current leg began (line of sight)
    done_t_s: float | None = None  # when the mission completed (braking is limited in time)
    tracks: TrackSet = TrackSet()  # moving-obstacle tracking (companion.perception.tracking)
    stuck_since_s: float | None = None  # since when the boat has stood still with no way ahead
    backing_until_s: float | None = None  # backing out of a dead end until this time


@dataclass(frozen=True, slots=True)
class AutopilotOutput:
    mode: str  # waypoint, avoid, blocked, back-out, done, no-gps, lidar-stale
    thrust: ThrustCommand
    desired_heading_deg: float | None
    heading_error_deg: float | None
    n0_pct: float
    n_pct: float
    pid: PidOutput | None
    nearest_obstacle_m: float | None
    zone_bearing_deg: float | None  # chosen zone's bearing, clockwise from the bow
    waypoint_index: int
    distance_to_waypoint_m: float | None
    arrived_at: int | None
    plan: ScanPlan | None = None
    moving_obstacles: int = 0  # tracked obstacles taken as moving at this step
    water_returns: int = 0  # returns taken out as the water surface (a tilted scan plane)


STOP = ThrustCommand(0.0, 0.0)
BRAKE_UNTIL_M_S = 0.15  # once the mission is done, brake astern until this slow
BRAKE_PCT_PER_M_S = 30.0
BRAKE_MAX_PCT = 40.0
BRAKE_MAX_S = 4.0  # after the mission ends, brake for at most this long (a speed without sign cannot tell astern)
APPROACH_RAMP_M = 4.0  # n0 ramps down over the last 4 m before the final arrival circle
APPROACH_MIN_FRACTION = 0.3
FENCE_REACH_M = 10.0  # keep-in edges farther than this cannot matter to the planner
TURN_AFTER_STOP_DEG = 45.0  # a heading error beyond this at more than TURN_SPEED_M_S ...
TURN_SPEED_M_S = 0.4  # ... with the way ahead free for the stopping distance: brake straight first
BRAKE_DECEL_M_S2 = 0.7  # what braking astern achieves, conservatively (about 0.9 m/s^2 at -40 %)
OVERSPEED_M_S = 0.2  # faster than the planner's speed limit by more than this: brake (speed estimates are noisy)
STUCK_S = 8.0  # standing still this long, aligned with a heading whose way is shut: a dead end ...
STUCK_SPEED_M_S = 0.25  # (the estimate of a boat at rest reads 0.1-0.15 m/s)
STUCK_ERROR_DEG = 20.0
BACK_OUT_S = 3.0  # ... back out astern this long (about half a metre) at BACK_OUT_PCT, then plan again
BACK_OUT_PCT = -25.0
BACK_OUT_FREE_M = 1.5  # only if nothing is nearer than this astern (the stern is 0.6 m behind the scan centre)
BACK_OUT_SECTOR_DEG = 30.0  # half-width of the sector astern that must be free


def ahead_speed_m_s(inputs: AutopilotInputs) -> float | None:
    """The speed ahead: the signed surge when known, else the speed (taken as ahead)."""
    return inputs.surge_m_s if inputs.surge_m_s is not None else inputs.speed_m_s


def _brake_pct(speed_m_s: float | None, limit_m_s: float) -> float | None:
    """Astern n0 (< 0) when the boat goes ahead faster than ``limit_m_s``, else None.

    ``speed_m_s`` must be the speed ahead (:func:`ahead_speed_m_s`): braking astern on a
    boat that already goes astern would only drive it away faster.
    """
    if speed_m_s is None or speed_m_s <= limit_m_s + OVERSPEED_M_S or speed_m_s <= BRAKE_UNTIL_M_S:
        return None
    return -min(BRAKE_MAX_PCT, BRAKE_PCT_PER_M_S * (speed_m_s - limit_m_s))


def autopilot_step(
    state: AutopilotState,
    inputs: AutopilotInputs,
    mission: Mission,
    params: CompanionParams,
    failsafe: FailsafeParams = FailsafeParams(),
) -> tuple[AutopilotState, AutopilotOutput]:
    """One control step (Fig. 10); see the module docstring for the failsafes."""
    if not (math.isfinite(inputs.t_s) and math.isfinite(inputs.heading_deg)):
        raise AutopilotInputError(f"t_s and heading_deg must be finite, got {inputs.t_s}, {inputs.heading_deg}")
    have_fix = (
        inputs.north_m is not None
        and inputs.east_m is not None
        and inputs.gps_age_s is not None
        and inputs.gps_age_s <= failsafe.gps_timeout_s
    )
    if not have_fix:
        out = AutopilotOutput("no-gps", STOP, None, None, 0.0, 0.0, None, None, None,
                              state.progress.index, None, None)
        return replace(state, pid=PidState()), out

    here = (float(inputs.north_m), float(inputs.east_m))  # type: ignore[arg-type]
    guide = guidance_step(state.progress, mission, here[0], here[1], params.guidance.arrival_radius_m)
    progress = guide.progress
    leg_start = state.leg_start_ned_m if state.leg_start_ned_m is not None else here
    if guide.arrived_at is not None:  # a new leg starts at the waypoint just reached
        reached = mission.waypoints[guide.arrived_at]
        leg_start = (reached.north_m, reached.east_m)
    goal_heading = guide.desired_heading_deg
    zp = params.safety_zone
    if goal_heading is not None and zp.planner == "ours" and zp.los_lookahead_m > 0.0:
        wp = mission.waypoints[progress.index]
        goal_heading = los_bearing_deg(leg_start[0], leg_start[1], here[0], here[1], wp.north_m, wp.east_m,
                                       zp.los_lookahead_m)
    lidar_stale = failsafe.use_lidar and (inputs.lidar_age_s is None or inputs.lidar_age_s > failsafe.lidar_timeout_s)
    plan = None
    tracks = state.tracks
    n_moving = n_water = 0
    if failsafe.use_lidar and not lidar_stale and inputs.scan is not None:
        goal = None
        if goal_heading is not None:
            goal = -float(wrap_180_deg(goal_heading - inputs.heading_deg))  # CCW from the bow
        prefer = None
        if state.last_desired_deg is not None:
            prefer = -float(wrap_180_deg(state.last_desired_deg - inputs.heading_deg))
        fence = None
        if mission.keep_in_ned_m and zp.planner == "ours":
            fence = fence_points_ccw(mission.keep_in_ned_m, here[0], here[1], inputs.heading_deg, FENCE_REACH_M)
        ranges = inputs.scan[1]
        tilted = None
        if params.lidar_tilt.enabled and inputs.roll_deg is not None and inputs.pitch_deg is not None:
            # a tilted scan plane: returns where a dipping beam meets the water are no obstacles
            tilted = (math.radians(inputs.roll_deg), math.radians(inputs.pitch_deg))
            ranges, n_water = drop_water_returns(inputs.scan[0], ranges, tilted[0], tilted[1], params.lidar_tilt)
            if abs(math.sin(tilted[0])) + abs(math.sin(tilted[1])) < math.sin(math.radians(params.lidar_tilt.min_dip_deg)):
                tilted = None  # level enough on every beam: nothing is hidden by the tilt
        tp = params.tracking
        if tp.enabled:  # moving obstacles: their predicted paths join the scan as returns
            clusters = scan_clusters(inputs.scan[0], ranges, here[0], here[1], inputs.heading_deg,
                                     params.obstacles.range_min_m, params.obstacles.range_max_m, tp)
            tracks = track_step(tracks, clusters, inputs.t_s, tp)
            moving = moving_tracks(tracks, tp)
            n_moving = len(moving)
            unseen = remembered_tracks(tracks, inputs.t_s, moving, tp) if tilted is not None else ()
            if unseen:  # out of view where the tilt may hide it: perhaps passed over or taken as water, not gone
                over = tilt_may_hide(np.array([tr.north_m for tr in unseen]), np.array([tr.east_m for tr in unseen]),
                                     np.array([tr.radius_m for tr in unseen]), here[0], here[1], inputs.heading_deg,
                                     tilted[0], tilted[1], params.lidar_tilt)
                unseen = tuple(tr for tr, o in zip(unseen, over) if o)
            ranges = inject_predicted(inputs.scan[0], ranges, moving, inputs.t_s, here[0], here[1],
                                      inputs.heading_deg, inputs.speed_m_s, params.obstacles.range_max_m, tp)
            ranges = inject_remembered(inputs.scan[0], ranges, unseen, inputs.t_s, here[0], here[1],
                                       inputs.heading_deg, params.obstacles.range_max_m, tp)
        plan = plan_scan(inputs.scan[0], ranges, params.obstacles, zp, goal, prefer,
                         guide.distance_to_waypoint_m, params.boat.length_m, params.boat.width_m, fence)
    zone_bearing = plan.desired_bearing_deg if plan is not None else None
    nearest = plan.nearest_obstacle_m if plan is not None else None
    decision = select_heading(plan, inputs.heading_deg, goal_heading)

    if decision.mode == "done" or decision.desired_heading_deg is None:
        thrust, n0 = STOP, 0.0
        done_t = state.done_t_s if state.done_t_s is not None else inputs.t_s
        ahead = ahead_speed_m_s(inputs)
        if ahead is not None and ahead > BRAKE_UNTIL_M_S and inputs.t_s - done_t <= BRAKE_MAX_S:
            n0 = -min(BRAKE_MAX_PCT, BRAKE_PCT_PER_M_S * ahead)  # brake: astern on both sides
            thrust = mix_thrust(n0, 0.0, params.thrust.limits)
        out = AutopilotOutput("done", thrust, None, None, n0, 0.0, None, nearest, zone_bearing,
                              progress.index, None, guide.arrived_at, plan, n_moving, n_water)
        return AutopilotState(progress, PidState(), None, leg_start, done_t, tracks), out

    pid_state, pid_out = heading_pid_step(
        state.pid, decision.desired_heading_deg, inputs.heading_deg, inputs.t_s, params.heading_pid, inputs.yaw_rate_deg_s
    )
    hold_heading = False
    if lidar_stale:
        mode, n0 = "lidar-stale", 0.0
    elif decision.mode == "blocked":
        mode, n0 = "blocked", _brake_pct(ahead_speed_m_s(inputs), 0.0) or 0.0
    else:
        distance = decision.nearest_obstacle_m
        if plan is not None and params.thrust.n0_distance == "ahead":
            distance = corridor_clearance_m(plan.recognition, 0.5 * params.boat.width_m + params.thrust.corridor_margin_m)
        mode, n0 = decision.mode, base_thrust_pct(distance, params.thrust.schedule)
        slow = params.thrust.turn_slowdown_deg
        turn_fraction = max(0.0, 1.0 - abs(pid_out.error_deg) / slow) if slow > 0.0 else 1.0
        n0 *= turn_fraction
        if progress.index == len(mission) - 1 and guide.distance_to_waypoint_m is not None:
            # Approach the last waypoint slowly enough to stop inside its circle.
            radius = mission.waypoints[-1].radius_m or params.guidance.arrival_radius_m
            n0 *= min(1.0, max(APPROACH_MIN_FRACTION, (guide.distance_to_waypoint_m - radius) / APPROACH_RAMP_M + APPROACH_MIN_FRACTION))
        if plan is not None and plan.level is not None:  # planner "ours": speed limit, turn first
            limit = CRUISE_SPEED_M_S * turn_fraction
            if plan.speed_limit_m_s is not None:
                limit = min(limit, plan.speed_limit_m_s)
            n0 = min(n0, thrust_for_speed_from_rest_pct(limit, params.speed_table))
            brake = _brake_pct(ahead_speed_m_s(inputs), limit)
            if brake is not None:
                n0 = brake
                speed = float(ahead_speed_m_s(inputs))  # type: ignore[arg-type]
                stopping_m = speed * speed / (2.0 * BRAKE_DECEL_M_S2)
                if (abs(pid_out.error_deg) > TURN_AFTER_STOP_DEG and speed > TURN_SPEED_M_S
                        and (plan.ahead_free_m is None or plan.ahead_free_m > stopping_m)):
                    hold_heading = True  # a sharp turn at speed swings wide: stop straight, then turn
    n = pid_out.output_pct
    if mode == "blocked" or hold_heading:
        n = 0.0
    # A dead end: the chosen heading's way is shut (the speed limit holds the boat at rest),
    # the boat is aligned with it and has not moved for STUCK_S.  Waiting will not open it:
    # back out astern for BACK_OUT_S, heading held, if the way astern is free; then plan again.
    stuck_since, backing_until = state.stuck_since_s, state.backing_until_s
    t = inputs.t_s
    if backing_until is not None and t < backing_until and _astern_free(inputs, params.obstacles.range_min_m):
        mode, n0 = "back-out", BACK_OUT_PCT
        stuck_since = None
    else:
        backing_until = None
        speed = inputs.speed_m_s
        if (mode in ("avoid", "blocked") and n0 <= 0.0 and speed is not None and speed < STUCK_SPEED_M_S
                and abs(pid_out.error_deg) < STUCK_ERROR_DEG):
            stuck_since = t if stuck_since is None else stuck_since
            if t - stuck_since >= STUCK_S and _astern_free(inputs, params.obstacles.range_min_m):
                backing_until, stuck_since = t + BACK_OUT_S, None
                mode, n0 = "back-out", BACK_OUT_PCT
        else:
            stuck_since = None
    thrust = mix_thrust(n0, n, params.thrust.limits)
    out = AutopilotOutput(mode, thrust, decision.desired_heading_deg, pid_out.error_deg, n0, n, pid_out, nearest,
                          zone_bearing, progress.index, guide.distance_to_waypoint_m, guide.arrived_at, plan, n_moving, n_water)
    return AutopilotState(progress, pid_state, decision.desired_heading_deg, leg_start, None, tracks, stuck_since,
                          backing_until), out


def _astern_free(inputs: AutopilotInputs, range_min_m: float) -> bool:
    """Nothing nearer than BACK_OUT_FREE_M within BACK_OUT_SECTOR_DEG of the stern in the scan."""
    if inputs.scan is None:
        return False
    angles = np.asarray(inputs.scan[0], dtype=float)
    ranges = np.asarray(inputs.scan[1], dtype=float)
    astern = np.abs((angles - 180.0 + 180.0) % 360.0 - 180.0) <= BACK_OUT_SECTOR_DEG
    with np.errstate(invalid="ignore"):
        near = astern & np.isfinite(ranges) & (ranges > range_min_m) & (ranges < BACK_OUT_FREE_M)
    return not bool(near.any())
