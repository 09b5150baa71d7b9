"""One step of the autopilot: estimate → zone → heading → PID → mixer (Fig. 10).

This is the pure core the runtime calls once per new LiDAR scan (or per new
attitude/position message when there is no LiDAR).  It owns no clock and does no I/O:
the caller passes the time of the newest sensor message and the ages of the others, and
gets back the thrust per side and everything worth logging.

Failsafes decided here, from data (a stale sensor is data):

- LiDAR silent for longer than ``lidar_timeout_s`` → no forward thrust until scans come
  back: astern while the boat still goes ahead (as ``blocked`` brakes), then n0 = 0, and
  the heading held at the last one a scan chose (the goal's bearing ignores what the boat
  was turning away from; coasting toward it at cruise carried the boat 3 m, into a buoy it
  was avoiding);
- no usable position (no GPS fix, or older than ``gps_timeout_s``) → stop: astern on both
  sides while the boat still goes ahead (the filter's surge, dead-reckoned on the IMU),
  for at most ``autopilot.brake_max_s`` after the failsafe begins and at most the time to
  stop from the surge at its start at ``brake_decel_m_s2`` (a surge gone stale would
  otherwise back the boat away), then both thrusters neutral (coasting from cruise
  carried the boat onto a buoy 11 s after a loss);
- mission complete → brake astern while the boat still goes ahead (when its speed is
  known; for at most ``autopilot.brake_max_s``), then both thrusters neutral; the last waypoint is approached at reduced n0;
- obstacles in range and no safety zone (``blocked``) → n0 = 0 and the heading is held;
- a dead end (standing still for ``autopilot.stuck_s``, aligned with a heading whose way is shut, so
  that the speed limit keeps n0 at 0) → back out astern (``back-out``) for ``back_out_s``
  with the heading held, if the scan shows nothing near astern; then plan again;
- too near to turn in place (planner ``ours``: a return ahead inside the hull's swing
  radius plus ``autopilot.swing_margin_m``, and a turn over ``stuck_error_deg`` to make) →
  ``back-out`` straight astern, if nothing is near astern, until there is room to turn.

Beyond the paper, n0 shrinks with the heading error (``thrust.turn_slowdown_deg``): the
boat turns before it goes, instead of sweeping wide at cruise speed.  With the planner
``ours`` the plan also carries a speed limit (free distance ahead over a time to
collision, and a crawl when the hull is close to anything): n0 is capped at the thrust
that holds that speed (Table 5, scaled down to rest below its first row), and when the
boat is faster than the limit by more than ``autopilot.overspeed_m_s`` it brakes astern, in
proportion to the excess; if it must also turn by more than ``turn_after_stop_deg`` while
faster than ``turn_speed_m_s`` and the way ahead is free for its stopping distance, it
holds its heading until it is slow, since a sharp turn at speed swings the hull wide.
``blocked`` brakes the same way while the boat still moves.  Not so while the rules of the
road are evading a vessel first seen at close quarters (an encounter whose
``first_range_m`` is set): stopping in its way is no escape, so the boat turns at once and
the heading error does not slow it.

Every such number is a parameter of the ``[autopilot]`` section
(:class:`companion.params.AutopilotParams`), settable from the file and a ground station.

With the planner ``ours`` and other vessels about (the LiDAR's moving tracks, the AIS
tracks and ``AutopilotInputs.targets``), the rules of the road
(:mod:`companion.planning.colregs`) choose the course the planners steer toward and may
lower the speed; without any, nothing changes.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache
from math import hypot, isfinite, radians
from typing import Any

import numpy as np

from companion.control.mixer import ThrustCommand, base_thrust_pct, mix_thrust, thrust_for_speed_from_rest_pct
from companion.control.pid import PidOutput, PidState, heading_pid_step
from companion.perception.ais_tracks import without_fused
from companion.perception.obstacles import corridor_clearance_m
from companion.perception.tilt import attitude_is_level, drop_water_returns, tilt_may_hide
from companion.perception.tracking import (Track, TrackingParams, TrackSet, inject_predicted, inject_remembered, moving_tracks,
                                          remembered_tracks, scan_clusters, track_step)
from companion.planning.colregs import ColregsState, Encounter, Target, colregs_step, merge_targets, tracks_as_targets
from companion.planning.guidance import Mission, MissionProgress, fence_points_ccw, los_bearing_deg
from companion.planning.mission_run import MissionValues, mission_values
from companion.planning.mode import heading_choice
from companion.planning.safety_zone import plan_scan
from companion.planning.zones import ScanPlan
from companion.frames import wrap_180_deg
from companion.params import AutopilotParams, CompanionParams
from companion.types import FailsafeParams, frozen_constructor


class AutopilotInputError(ValueError):
    """A non-finite or inconsistent input to the autopilot step."""


@dataclass(frozen=True, slots=True)
class AutopilotInputs:
    """What the autopilot knows at one step.

    ``scan`` is the newest LiDAR scan as (angles counter-clockwise from the bow in
    degrees, ranges in metres), None without a LiDAR or before the first scan;
    ``lidar_age_s``/``gps_age_s`` are the ages of the newest scan and fix at ``t_s``
    (None: never received).  ``ais_tracks`` are vessels heard on AIS (where the LiDAR sees
    one too, at the LiDAR's position with AIS's velocity), in the LiDAR tracks' form
    (:func:`companion.perception.ais_tracks.ais_moving_tracks`): their predicted paths are
    swept as the moving tracks' are, in place of the LiDAR tracks they stand for
    (``ais_lidar_ids``, as the contact table fused them).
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
    ais_tracks: tuple[Track, ...] = ()
    position_reset_age_s: float | None = None  # since the filter last jumped to a GPS it had refused (None: never)
    gps_rejecting: bool = False  # the filter refuses the newest fix: its position and the GPS disagree
    # Vessels known otherwise (local NED at t_s), as the COLREGs planner's targets beside the
    # LiDAR's and the AIS tracks (companion.planning.colregs.Target).
    targets: tuple[Target, ...] = ()
    ais_lidar_ids: frozenset[int] = frozenset()  # the LiDAR tracks that ais_tracks stand for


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
    colregs: ColregsState = ColregsState()  # the encounters' modes (companion.planning.colregs)
    # the surge ahead when the fix was lost: braking without GPS lasts at most the time to
    # stop from it, so that a surge estimate gone stale (no accelerometer) cannot back the boat away
    no_gps_surge_m_s: float | None = None


@dataclass(frozen=True, slots=True)
class AutopilotOutput:
    mode: str  # waypoint, avoid, blocked, back-out, hold, done, no-gps, lidar-stale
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
    encounters: tuple[Encounter, ...] = ()  # COLREGs encounters at this step, one per target


STOP = ThrustCommand(0.0, 0.0)
PID_START = PidState()  # the heading PID's state before its first step


def ahead_speed_m_s(inputs: AutopilotInputs) -> float | None:
    """The speed ahead: the signed surge when known, else the speed (taken as ahead)."""
    return inputs.surge_m_s if inputs.surge_m_s is not None else inputs.speed_m_s


@lru_cache(maxsize=8)
def _near_sweep(tracking: TrackingParams, horizon_s: float) -> TrackingParams:
    """The tracking parameters with the sweep's horizon cut to ``horizon_s``."""
    return replace(tracking, horizon_s=min(tracking.horizon_s, horizon_s))


def _brake_pct(speed_m_s: float | None, limit_m_s: float, ap: AutopilotParams) -> float | None:
    """Astern n0 (< 0) when the boat goes ahead faster than ``limit_m_s``, else None.

    ``speed_m_s`` must be the speed ahead (:func:`ahead_speed_m_s`): braking astern on a
    boat that already goes astern would only drive it away faster.
    """
    if speed_m_s is None or speed_m_s <= limit_m_s + ap.overspeed_m_s or speed_m_s <= ap.brake_until_m_s:
        return None
    return -min(ap.brake_max_pct, ap.brake_pct_per_m_s * (speed_m_s - limit_m_s))


def autopilot_step(
    state: AutopilotState,
    inputs: AutopilotInputs,
    mission: Mission,
    params: CompanionParams,
    failsafe: FailsafeParams = FailsafeParams(),
) -> tuple[AutopilotState, AutopilotOutput]:
    """One control step (Fig. 10); see the module docstring for the failsafes."""
    t_s, heading_deg = inputs.t_s, inputs.heading_deg
    if not (isfinite(t_s) and isfinite(heading_deg)):
        raise AutopilotInputError(f"t_s and heading_deg must be finite, got {inputs.t_s}, {inputs.heading_deg}")
    north_m, east_m, gps_age_s = inputs.north_m, inputs.east_m, inputs.gps_age_s
    if north_m is None or east_m is None or gps_age_s is None or not gps_age_s <= failsafe.gps_timeout_s:
        thrust, n0, ap = STOP, 0.0, params.autopilot
        ahead = ahead_speed_m_s(inputs)
        onset = state.no_gps_surge_m_s if state.no_gps_surge_m_s is not None else ahead
        if gps_age_s is not None and onset is not None:
            braking_s = gps_age_s - failsafe.gps_timeout_s  # since the failsafe began
            brake = _brake_pct(ahead, 0.0, ap)
            if brake is not None and braking_s <= min(ap.brake_max_s, onset / ap.brake_decel_m_s2):
                thrust, n0 = mix_thrust(brake, 0.0, params.thrust.limits), brake  # astern on both sides
        out = _new_output("no-gps", thrust, None, None, n0, 0.0, None, None, None, state.progress.index, None, None,
                          None, 0, 0, ())
        return _new_state(state.progress, PID_START, state.last_desired_deg, state.leg_start_ned_m, state.done_t_s,
                          state.tracks, state.stuck_since_s, state.backing_until_s, state.colregs, onset), out

    north_m, east_m = float(north_m), float(east_m)
    # A position just reset to a GPS that the filter had refused for gps_reset_s may be the
    # GPS's jump, not the boat's place: no arrival counts on it until it has held a while,
    # nor while the filter refuses the fixes (after a jump taken, the GPS coming back).
    reset_age = inputs.position_reset_age_s
    may_arrive = (reset_age is None or reset_age >= params.autopilot.reset_no_arrival_s) and not inputs.gps_rejecting
    mv = mission_values(state.progress, mission, north_m, east_m, t_s, params.guidance.arrival_radius_m, may_arrive)
    progress, goal_heading, distance_to_wp_m, arrived_at = mv.progress, mv.bearing_deg, mv.distance_m, mv.arrived_at
    leg_start = state.leg_start_ned_m if state.leg_start_ned_m is not None else (north_m, east_m)
    if mv.left is not None:  # a new leg starts at the point just finished
        leg_start = (mv.left.north_m, mv.left.east_m)
    zp = params.safety_zone
    ours = zp.planner == "ours"
    wp = mv.target
    if goal_heading is not None and ours and zp.los_lookahead_m > 0.0 and not mv.holding and wp is not None:
        goal_heading = los_bearing_deg(leg_start[0], leg_start[1], north_m, east_m, wp.north_m, wp.east_m,
                                       zp.los_lookahead_m)
    colregs_state = state.colregs
    encounters: tuple[Encounter, ...] = ()
    colregs_on = params.colregs.enabled and ours and goal_heading is not None and not mv.holding
    if colregs_on and goal_heading is not None:
        # COLREGs: the rules choose the course (and speed) toward which the planners below steer
        vessels_known = frozenset(e.key for e in state.colregs.encounters)
        lidar = tracks_as_targets(without_fused(moving_tracks(state.tracks, params.tracking), inputs.ais_lidar_ids),
                                  params.colregs, known=vessels_known) \
            if params.tracking.enabled else ()
        known = (*inputs.targets, *tracks_as_targets(inputs.ais_tracks, params.colregs, "ais", 0.0))
        targets = merge_targets(known, lidar, params.colregs)
        cruise = mv.speed_m_s if mv.speed_m_s is not None else zp.cruise_speed_m_s
        colregs_state, decision = colregs_step(state.colregs, targets, north_m, east_m, heading_deg, inputs.speed_m_s,
                                               goal_heading, cruise, t_s, params.boat.length_m,
                                               zp.heading_step_deg, params.colregs)
        encounters = decision.encounters
        if decision.heading_deg is not None:
            goal_heading = decision.heading_deg
        if decision.speed_m_s is not None and decision.speed_m_s < cruise:
            mv = replace(mv, speed_m_s=decision.speed_m_s)
    lidar_stale = failsafe.use_lidar and (inputs.lidar_age_s is None or inputs.lidar_age_s > failsafe.lidar_timeout_s)
    plan = None
    tracks = state.tracks
    n_moving = n_water = 0
    scan = inputs.scan
    if failsafe.use_lidar and not lidar_stale and scan is not None:
        goal = None
        if goal_heading is not None:  # CCW from the bow
            goal = -float(wrap_180_deg(goal_heading - heading_deg))
        prefer = None
        if state.last_desired_deg is not None:
            prefer = -float(wrap_180_deg(state.last_desired_deg - heading_deg))
        fence = None
        if mission.keep_in_ned_m and ours:
            fence = fence_points_ccw(mission.keep_in_ned_m, north_m, east_m, heading_deg, params.autopilot.fence_reach_m)
        angles_deg, ranges = scan[0], scan[1]
        tilt, obstacles = params.lidar_tilt, params.obstacles
        tilted = False
        if tilt.enabled and inputs.roll_deg is not None and inputs.pitch_deg is not None:
            # a tilted scan plane: returns where a dipping beam meets the water are no obstacles
            roll_rad, pitch_rad = radians(inputs.roll_deg), radians(inputs.pitch_deg)
            ranges, n_water = drop_water_returns(angles_deg, ranges, roll_rad, pitch_rad, tilt)
            tilted = not attitude_is_level(roll_rad, pitch_rad, tilt)  # level: nothing is hidden by the tilt
        tp = params.tracking
        if tp.enabled:  # moving obstacles: their predicted paths join the scan as returns
            clusters = scan_clusters(angles_deg, ranges, north_m, east_m, heading_deg,
                                     obstacles.range_min_m, obstacles.range_max_m, tp)
            tracks = track_step(tracks, clusters, t_s, tp)
            moving = moving_tracks(tracks, tp)
            if inputs.ais_tracks:  # vessels heard on AIS, in place of the LiDAR tracks they stand for
                moving = (*without_fused(moving, inputs.ais_lidar_ids), *inputs.ais_tracks)
            n_moving = len(moving)
            unseen = remembered_tracks(tracks, t_s, moving, tp) if tilted else ()
            if unseen:  # out of view where the tilt may hide it: perhaps passed over or taken as water, not gone
                over = tilt_may_hide(np.array([tr.north_m for tr in unseen]), np.array([tr.east_m for tr in unseen]),
                                     np.array([tr.radius_m for tr in unseen]), north_m, east_m, heading_deg,
                                     roll_rad, pitch_rad, tilt)
                unseen = tuple(tr for tr, o in zip(unseen, over) if o)
            sweep: tuple[Track, ...] = moving
            vessels: tuple[Track, ...] = ()
            if colregs_on and inputs.ais_tracks:
                # vessels heard on AIS, which the rules of the road steer for from afar: only
                # their near path is swept (those seen by the LiDAR alone keep the whole sweep)
                vessels = tuple(tr for tr in moving if tr.track_id < 0)
                sweep = tuple(tr for tr in moving if tr.track_id >= 0)
            ranges = inject_predicted(angles_deg, ranges, sweep, t_s, north_m, east_m,
                                      heading_deg, inputs.speed_m_s, obstacles.range_max_m, tp)
            if vessels:
                ranges = inject_predicted(angles_deg, ranges, vessels, t_s, north_m, east_m, heading_deg,
                                          inputs.speed_m_s, obstacles.range_max_m,
                                          _near_sweep(tp, params.colregs.vessel_sweep_s))
            ranges = inject_remembered(angles_deg, ranges, unseen, t_s, north_m, east_m,
                                       heading_deg, obstacles.range_max_m, tp)
        plan = plan_scan(angles_deg, ranges, obstacles, zp, goal, prefer,
                         distance_to_wp_m, params.boat.length_m, params.boat.width_m, fence)
    if plan is not None:
        zone_bearing, nearest = plan.desired_bearing_deg, plan.nearest_obstacle_m
    else:
        zone_bearing = nearest = None
    mode: str  # the planner's, then the step's own (lidar-stale, back-out, ...)
    mode, desired_deg, _ = heading_choice(plan, heading_deg, goal_heading)  # the third is ``nearest``
    thrust_params, ap = params.thrust, params.autopilot
    if mv.holding and mode == "waypoint" and not lidar_stale:
        return _hold_step(state, inputs, mv, progress, leg_start, tracks, plan, nearest, zone_bearing, n_moving,
                          n_water, params)

    if mode == "done" or desired_deg is None:
        thrust, n0 = STOP, 0.0
        done_t = state.done_t_s if state.done_t_s is not None else t_s
        ahead = ahead_speed_m_s(inputs)
        if ahead is not None and ahead > ap.brake_until_m_s and t_s - done_t <= ap.brake_max_s:
            n0 = -min(ap.brake_max_pct, ap.brake_pct_per_m_s * ahead)  # brake: astern on both sides
            thrust = mix_thrust(n0, 0.0, thrust_params.limits)
        out = _new_output("done", thrust, None, None, n0, 0.0, None, nearest, zone_bearing,
                          progress.index, None, arrived_at, plan, n_moving, n_water, encounters)
        return _new_state(progress, PID_START, None, leg_start, done_t, tracks, None, None, colregs_state, None), out

    if lidar_stale and state.last_desired_deg is not None:
        desired_deg = state.last_desired_deg  # blind: the last heading a scan chose
    pid_state, pid_out = heading_pid_step(state.pid, desired_deg, heading_deg, t_s, params.heading_pid,
                                          inputs.yaw_rate_deg_s)
    error_deg = pid_out.error_deg
    hold_heading = False
    # a vessel first known at close quarters (seen late): stopping in its way is no escape
    evading = any(e.mode != "none" and isfinite(e.first_range_m) for e in encounters)
    if lidar_stale:
        mode, n0 = "lidar-stale", _brake_pct(ahead_speed_m_s(inputs), 0.0, ap) or 0.0
    elif mode == "blocked":
        n0 = _brake_pct(ahead_speed_m_s(inputs), 0.0, ap) or 0.0
    else:
        distance = nearest
        if plan is not None and thrust_params.n0_distance == "ahead":
            distance = corridor_clearance_m(plan.recognition, 0.5 * params.boat.width_m + thrust_params.corridor_margin_m)
        n0 = base_thrust_pct(distance, thrust_params.schedule)
        slow = thrust_params.turn_slowdown_deg
        turn_fraction = 1.0
        if slow > 0.0:
            turn_fraction = 1.0 - abs(error_deg) / slow
            turn_fraction = turn_fraction if turn_fraction > 0.0 else 0.0  # max(0.0, turn_fraction)
        if evading:  # at close quarters with a vessel: keep way on while turning, to get out of its path
            turn_fraction = 1.0
        n0 *= turn_fraction
        if mv.stop_at_target and distance_to_wp_m is not None and mv.radius_m is not None:
            # Approach the last waypoint (or a hold) slowly enough to stop inside its circle.
            radius = mv.radius_m
            least = ap.approach_min_fraction
            n0 *= min(1.0, max(least, (distance_to_wp_m - radius) / ap.approach_ramp_m + least))
        if mv.speed_m_s is not None:  # DO_CHANGE_SPEED: the thrust that holds that speed caps n0 (Table 5)
            n0_speed = thrust_for_speed_from_rest_pct(mv.speed_m_s, params.speed_table)
            if n0_speed < n0:
                n0 = n0_speed
            brake = _brake_pct(ahead_speed_m_s(inputs), mv.speed_m_s, ap)
            if brake is not None and mode == "waypoint":
                n0 = brake
        if plan is not None and plan.level is not None:  # planner "ours": speed limit, turn first
            limit = zp.cruise_speed_m_s * turn_fraction
            if plan.speed_limit_m_s is not None and plan.speed_limit_m_s < limit:  # min(limit, ...)
                limit = plan.speed_limit_m_s
            n0_limit = thrust_for_speed_from_rest_pct(limit, params.speed_table)
            if n0_limit < n0:  # min(n0, n0_limit)
                n0 = n0_limit
            ahead = ahead_speed_m_s(inputs)
            brake = _brake_pct(ahead, limit, ap)
            if brake is not None:
                n0 = brake
                speed = float(ahead)  # type: ignore[arg-type]
                stopping_m = speed * speed / (2.0 * ap.brake_decel_m_s2)
                if (abs(error_deg) > ap.turn_after_stop_deg and speed > ap.turn_speed_m_s and not evading
                        and (plan.ahead_free_m is None or plan.ahead_free_m > stopping_m)):
                    hold_heading = True  # a sharp turn at speed swings wide: stop straight, then turn
    n = pid_out.output_pct
    if mode == "blocked" or hold_heading:
        n = 0.0
    # A dead end: the chosen heading's way is shut (the speed limit holds the boat at rest),
    # the boat is aligned with it and has not moved for stuck_s.  Waiting will not open it:
    # back out astern for back_out_s, heading held, if the way astern is free; then plan again.
    stuck_since: float | None = state.stuck_since_s
    backing_until: float | None = state.backing_until_s
    range_min_m = params.obstacles.range_min_m
    swing_m = 0.5 * hypot(params.boat.length_m, params.boat.width_m) + ap.swing_margin_m
    if (plan is not None and plan.level is not None and abs(error_deg) > ap.stuck_error_deg
            and _near_ahead(inputs, range_min_m, swing_m) and _astern_free(inputs, range_min_m, ap)):
        # too near to turn in place: the bow would sweep into what is ahead; back off it first
        mode, n0, n = "back-out", ap.back_out_pct, 0.0
        stuck_since = None
    elif backing_until is not None and t_s < backing_until and _astern_free(inputs, range_min_m, ap):
        mode, n0 = "back-out", ap.back_out_pct
        stuck_since = None
    else:
        backing_until = None
        speed_now = inputs.speed_m_s
        if (mode in ("avoid", "blocked") and n0 <= 0.0 and speed_now is not None and speed_now < ap.stuck_speed_m_s
                and abs(error_deg) < ap.stuck_error_deg):
            stuck_since = t_s if stuck_since is None else stuck_since
            if t_s - stuck_since >= ap.stuck_s and _astern_free(inputs, range_min_m, ap):
                backing_until, stuck_since = t_s + ap.back_out_s, None
                mode, n0 = "back-out", ap.back_out_pct
        else:
            stuck_since = None
    thrust = mix_thrust(n0, n, thrust_params.limits)
    out = _new_output(mode, thrust, desired_deg, error_deg, n0, n, pid_out, nearest, zone_bearing, progress.index,
                      distance_to_wp_m, arrived_at, plan, n_moving, n_water, encounters)
    return _new_state(progress, pid_state, desired_deg, leg_start, None, tracks, stuck_since, backing_until,
                      colregs_state, None), out


_new_state = frozen_constructor(AutopilotState)
_new_output = frozen_constructor(AutopilotOutput)


def _hold_step(state: AutopilotState, inputs: AutopilotInputs, mv: MissionValues, progress: MissionProgress,
               leg_start: tuple[float, float], tracks: TrackSet, plan: ScanPlan | None, nearest: float | None,
               zone_bearing: float | None, n_moving: int, n_water: int,
               params: CompanionParams) -> tuple[AutopilotState, AutopilotOutput]:
    """Station keeping at a loiter point (mode ``hold``), as Rover's loiter does it.

    Inside ``autopilot.hold_inner_fraction`` of the radius the thrusters rest (braking
    astern while the boat still goes ahead); farther out the boat turns to the point and
    creeps back at a speed that grows with the distance past that inner circle
    (``hold_gain_1_s``), up to ``hold_speed_m_s``, braking when faster.
    """
    t_s, heading_deg = inputs.t_s, inputs.heading_deg
    distance, radius, desired = mv.distance_m, mv.radius_m, mv.bearing_deg
    assert distance is not None and radius is not None and desired is not None
    limits, ap = params.thrust.limits, params.autopilot
    ahead = ahead_speed_m_s(inputs)
    inner = ap.hold_inner_fraction * radius
    if distance <= inner:
        n0 = 0.0
        if ahead is not None and ahead > ap.brake_until_m_s:
            n0 = -min(ap.brake_max_pct, ap.brake_pct_per_m_s * ahead)
        out = _new_output("hold", mix_thrust(n0, 0.0, limits), None, None, n0, 0.0, None, nearest, zone_bearing,
                          progress.index, distance, mv.arrived_at, plan, n_moving, n_water, ())
        return _new_state(progress, PID_START, None, leg_start, None, tracks, None, None, state.colregs, None), out
    pid_state, pid_out = heading_pid_step(state.pid, desired, heading_deg, t_s, params.heading_pid, inputs.yaw_rate_deg_s)
    speed = min(ap.hold_speed_m_s, ap.hold_gain_1_s * (distance - inner))
    slow = params.thrust.turn_slowdown_deg
    fraction = max(0.0, 1.0 - abs(pid_out.error_deg) / slow) if slow > 0.0 else 1.0
    n0 = thrust_for_speed_from_rest_pct(speed, params.speed_table) * fraction
    brake = _brake_pct(ahead, speed, ap)
    if brake is not None:
        n0 = brake
    out = _new_output("hold", mix_thrust(n0, pid_out.output_pct, limits), desired, pid_out.error_deg, n0,
                      pid_out.output_pct, pid_out, nearest, zone_bearing, progress.index, distance, mv.arrived_at,
                      plan, n_moving, n_water, ())
    return _new_state(progress, pid_state, desired, leg_start, None, tracks, None, None, state.colregs, None), out


def _near_in_sector(inputs: AutopilotInputs, range_min_m: float, within_m: float,
                    sector: Callable[[np.ndarray], np.ndarray]) -> bool | None:
    """Whether the scan has a return nearer than ``within_m`` (and beyond ``range_min_m``,
    the boat's own hull) at the bearings that ``sector`` picks from the scan's bearings
    (deg counter-clockwise from the bow); None without a scan."""
    if inputs.scan is None:
        return None
    angles = np.asarray(inputs.scan[0], dtype=float)
    ranges = np.asarray(inputs.scan[1], dtype=float)
    with np.errstate(invalid="ignore"):
        near = sector(angles) & np.isfinite(ranges) & (ranges > range_min_m) & (ranges < within_m)
    return bool(near.any())


def _near_ahead(inputs: AutopilotInputs, range_min_m: float, within_m: float) -> bool:
    """A return in the forward half of the scan nearer than ``within_m``."""
    return bool(_near_in_sector(inputs, range_min_m, within_m, lambda a: np.abs(wrap_180_deg(a)) < 90.0))


def _astern_free(inputs: AutopilotInputs, range_min_m: float, ap: AutopilotParams = AutopilotParams()) -> bool:
    """Nothing nearer than ``ap.back_out_free_m`` within ``ap.back_out_sector_deg`` of the stern in the scan."""
    sector = ap.back_out_sector_deg
    return _near_in_sector(inputs, range_min_m, ap.back_out_free_m,
                           lambda a: np.abs(wrap_180_deg(a - 180.0)) <= sector) is False
