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
- mission complete → brake astern while the boat still moves (when its speed is known),
  then both thrusters neutral; the last waypoint is approached at reduced n0;
- obstacles in range and no safety zone (``blocked``) → n0 = 0 and the heading is held.

Beyond the paper, n0 shrinks with the heading error (``thrust.turn_slowdown_deg``): the
boat turns before it goes, instead of sweeping wide at cruise speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from companion.control.mixer import ThrustCommand, base_thrust_pct, mix_thrust
from companion.control.pid import PidOutput, PidState, heading_pid_step
from companion.io.params import CompanionParams
from companion.perception.obstacles import corridor_clearance_m
from companion.planning.guidance import Mission, MissionProgress, guidance_step
from companion.planning.mode import select_heading
from companion.frames import wrap_180_deg
from companion.planning.safety_zone import ScanPlan, plan_scan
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


@dataclass(frozen=True, slots=True)
class AutopilotState:
    progress: MissionProgress = field(default_factory=MissionProgress)
    pid: PidState = field(default_factory=PidState)
    last_desired_deg: float | None = None  # for the planner's hysteresis


@dataclass(frozen=True, slots=True)
class AutopilotOutput:
    mode: str  # waypoint, avoid, blocked, done, no-gps, lidar-stale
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


STOP = ThrustCommand(0.0, 0.0)
BRAKE_UNTIL_M_S = 0.15  # once the mission is done, brake astern until this slow
BRAKE_PCT_PER_M_S = 30.0
BRAKE_MAX_PCT = 40.0
APPROACH_RAMP_M = 4.0  # n0 ramps down over the last 4 m before the final arrival circle
APPROACH_MIN_FRACTION = 0.3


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

    guide = guidance_step(state.progress, mission, float(inputs.north_m), float(inputs.east_m),  # type: ignore[arg-type]
                          params.guidance.arrival_radius_m)
    progress = guide.progress
    lidar_stale = failsafe.use_lidar and (inputs.lidar_age_s is None or inputs.lidar_age_s > failsafe.lidar_timeout_s)
    plan = None
    if failsafe.use_lidar and not lidar_stale and inputs.scan is not None:
        goal = None
        if guide.desired_heading_deg is not None:
            goal = -float(wrap_180_deg(guide.desired_heading_deg - inputs.heading_deg))  # CCW from the bow
        prefer = None
        if state.last_desired_deg is not None:
            prefer = -float(wrap_180_deg(state.last_desired_deg - inputs.heading_deg))
        plan = plan_scan(inputs.scan[0], inputs.scan[1], params.obstacles, params.safety_zone, goal, prefer,
                         guide.distance_to_waypoint_m)
    zone_bearing = plan.desired_bearing_deg if plan is not None else None
    nearest = plan.nearest_obstacle_m if plan is not None else None
    decision = select_heading(plan, inputs.heading_deg, guide.desired_heading_deg)

    if decision.mode == "done" or decision.desired_heading_deg is None:
        thrust, n0 = STOP, 0.0
        if inputs.speed_m_s is not None and inputs.speed_m_s > BRAKE_UNTIL_M_S:
            n0 = -min(BRAKE_MAX_PCT, BRAKE_PCT_PER_M_S * inputs.speed_m_s)  # brake: astern on both sides
            thrust = mix_thrust(n0, 0.0, params.thrust.limits)
        out = AutopilotOutput("done", thrust, None, None, n0, 0.0, None, nearest, zone_bearing,
                              progress.index, None, guide.arrived_at, plan)
        return AutopilotState(progress, PidState()), out

    pid_state, pid_out = heading_pid_step(
        state.pid, decision.desired_heading_deg, inputs.heading_deg, inputs.t_s, params.heading_pid, inputs.yaw_rate_deg_s
    )
    if lidar_stale:
        mode, n0 = "lidar-stale", 0.0
    elif decision.mode == "blocked":
        mode, n0 = "blocked", 0.0
    else:
        distance = decision.nearest_obstacle_m
        if plan is not None and params.thrust.n0_distance == "ahead":
            distance = corridor_clearance_m(plan.recognition, 0.5 * params.boat.width_m + params.thrust.corridor_margin_m)
        mode, n0 = decision.mode, base_thrust_pct(distance, params.thrust.schedule)
        slow = params.thrust.turn_slowdown_deg
        if slow > 0.0:
            n0 *= max(0.0, 1.0 - abs(pid_out.error_deg) / slow)
        if progress.index == len(mission) - 1 and guide.distance_to_waypoint_m is not None:
            # Approach the last waypoint slowly enough to stop inside its circle.
            radius = mission.waypoints[-1].radius_m or params.guidance.arrival_radius_m
            n0 *= min(1.0, max(APPROACH_MIN_FRACTION, (guide.distance_to_waypoint_m - radius) / APPROACH_RAMP_M + APPROACH_MIN_FRACTION))
    n = pid_out.output_pct
    if mode == "blocked":
        n = 0.0
    thrust = mix_thrust(n0, n, params.thrust.limits)
    out = AutopilotOutput(mode, thrust, decision.desired_heading_deg, pid_out.error_deg, n0, n, pid_out, nearest,
                          zone_bearing, progress.index, guide.distance_to_waypoint_m, guide.arrived_at, plan)
    return AutopilotState(progress, pid_state, decision.desired_heading_deg), out
