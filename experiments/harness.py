"""Closed loop in one process: the companion's own code against the SITL's models.

This is the one place that joins ``companion`` and ``sitl``.  Each run drives the
SITL's boat model (:func:`sitl.boat_model.boat_step`) with the companion's
:func:`companion.autopilot.autopilot_step`, fed by the SITL's sensor models (GPS error,
IMU, ray-cast LiDAR) through the companion's estimators (the paper's LPF and the EKF),
on fixed steps of simulated time — fast and deterministic for a seed.  The MAVLink path
(flight-controller emulation, RC overrides, ptys) is exercised separately; here the
thrust percent goes straight to the thrusters.

Rates: physics 100 Hz, IMU 50 Hz, GPS 10 Hz, LiDAR 10 Hz, one control step per scan.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from companion.autopilot import AutopilotInputs, AutopilotOutput, AutopilotState, autopilot_step
from companion.estimation.lpf import PositionLpf
from companion.io.params import CompanionParams, load_params
from companion.planning.guidance import Mission, Waypoint
from companion.types import FailsafeParams
from sitl.boat_model import BoatParams, BoatState, boat_step
from sitl.sensors import (
    GpsErrorState,
    GpsNoiseParams,
    ImuNoiseParams,
    ImuState,
    LidarParams,
    gps_error_step,
    imu_measure,
    lidar_scan,
)
from sitl.world import Scenario, hull_clearance_m, load_scenario

PHYSICS_DT_S = 0.01
IMU_EVERY = 2  # 50 Hz
GPS_EVERY = 10  # 10 Hz
LIDAR_EVERY = 10  # 10 Hz


@dataclass
class RunResult:
    """Outcome of one closed-loop run, with its time series for plots."""

    scenario: str
    reached: bool
    collisions: int
    min_clearance_m: float
    time_s: float
    max_heading_error_deg: float
    path_length_m: float
    t_s: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    north_m: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    east_m: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    heading_deg: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    desired_deg: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    error_deg: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    speed_m_s: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    port_pct: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    stbd_pct: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    est_north_m: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    est_east_m: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    modes: list[str] = field(repr=False, default_factory=list)
    clearance_m: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    n0_pct: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    nearest_m: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))

    def summary(self) -> dict:
        return {
            "reached": self.reached,
            "collisions": self.collisions,
            "min_clearance_m": round(self.min_clearance_m, 3),
            "time_s": round(self.time_s, 2),
            "max_heading_error_deg": round(self.max_heading_error_deg, 1),
            "path_length_m": round(self.path_length_m, 2),
        }


def _mission(scenario: Scenario, params: CompanionParams) -> Mission:
    radius = scenario.arrival_radius_m or params.guidance.arrival_radius_m
    return Mission(tuple(Waypoint(n, e, radius) for n, e in scenario.mission_ned_m), scenario.keep_in_ned_m)


def run_scenario(
    scenario: Scenario | str,
    params: CompanionParams | None = None,
    seed: int = 0,
    max_time_s: float = 180.0,
    gps: GpsNoiseParams | None = None,
    lidar: LidarParams | None = None,
    boat: BoatParams | None = None,
    record: bool = True,
    observer: Callable[[float, BoatState, AutopilotInputs, AutopilotOutput], None] | None = None,
) -> RunResult:
    """Run the companion's autopilot on a scenario until the mission ends or time runs out.

    ``observer``, when given, is called after every control step with the time, the true
    boat state, the autopilot's inputs and its output (with the plan), for diagnosis.
    """
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    params = params if params is not None else load_params()
    gps = gps if gps is not None else replace(GpsNoiseParams(), **sc.gps.overrides())  # the scenario's positioning
    lidar = lidar if lidar is not None else LidarParams(range_max_m=params.obstacles.range_max_m)
    boat = boat if boat is not None else BoatParams()
    rng = np.random.default_rng(seed)
    mission = _mission(sc, params)
    state = BoatState(north_m=sc.start_north_m, east_m=sc.start_east_m, heading_rad=math.radians(sc.start_heading_deg))
    gps_state = GpsErrorState()
    imu_state, imu_params = ImuState(), ImuNoiseParams()
    lpf = PositionLpf(params.gps_filter.alpha)
    try:
        from companion.estimation.kf import NavFilter

        kf = NavFilter()
    except ImportError:  # pragma: no cover
        kf = None
    ap = AutopilotState()
    failsafe = FailsafeParams()
    cmd_port = cmd_stbd = 0.0
    pos_raw = pos_lpf = None
    gps_t = None
    scan = None
    scan_t = None
    heading_meas = yaw_rate_meas = None
    min_clear = math.inf
    collisions = 0
    in_collision = False
    max_err = 0.0
    reached = False
    done_t = math.inf
    path = 0.0
    rec: dict[str, list] = {k: [] for k in ("t", "n", "e", "h", "d", "err", "u", "p", "s", "en", "ee", "c", "n0", "near")}
    window_clear = math.inf  # smallest clearance since the last recorded step
    modes: list[str] = []
    steps = int(round(max_time_s / PHYSICS_DT_S))
    t = 0.0
    for k in range(1, steps + 1):
        prev = state
        state = boat_step(state, cmd_port, cmd_stbd, boat, PHYSICS_DT_S)
        t = k * PHYSICS_DT_S
        path += math.hypot(state.north_m - prev.north_m, state.east_m - prev.east_m)
        clear = hull_clearance_m(sc.world, t, state.north_m, state.east_m, state.heading_rad)
        min_clear = min(min_clear, clear)
        window_clear = min(window_clear, clear)
        if clear <= 0.0 and not in_collision:
            collisions += 1
        in_collision = clear <= 0.0
        if k % IMU_EVERY == 0:
            imu_state, reading = imu_measure(imu_state, imu_params, IMU_EVERY * PHYSICS_DT_S, rng, 0.0, 0.0,
                                             state.heading_rad, state.yaw_rate_rad_s, state.surge_accel_m_s2,
                                             state.sway_accel_m_s2)
            heading_meas = reading.compass_heading_rad
            yaw_rate_meas = reading.gyro_frd_rad_s[2]
            if kf is not None and kf.initialised:
                kf.predict_to(t, reading.accel_frd_m_s2[:2])
                kf.update_heading(t, heading_meas)
                kf.update_yaw_rate(t, yaw_rate_meas)
        if k % GPS_EVERY == 0:
            gps_state, (en, ee) = gps_error_step(gps_state, gps, GPS_EVERY * PHYSICS_DT_S, rng)
            pos_raw = (state.north_m + en, state.east_m + ee)
            pos_lpf = lpf.update(*pos_raw)
            gps_t = t
            if kf is not None:
                kf.update_gps(t, pos_raw[0], pos_raw[1])
                if not kf.initialised and heading_meas is not None:
                    kf.update_heading(t, heading_meas)
        if k % LIDAR_EVERY == 0:
            scan = lidar_scan(sc.world, t, state.north_m, state.east_m, state.heading_rad, lidar, rng)
            scan_t = t
            if heading_meas is None or pos_raw is None:
                continue
            src = params.estimation.position_source
            if src == "kf" and kf is not None and kf.initialised:
                est = kf.estimate()
                pos = (est.north_m, est.east_m)
            elif src in ("kf", "lpf"):
                pos = pos_lpf
            else:
                pos = pos_raw
            speed = surge = None
            if kf is not None and kf.initialised:
                est = kf.estimate()
                speed = est.speed_m_s
                surge = est.vel_north_m_s * math.cos(heading_meas) + est.vel_east_m_s * math.sin(heading_meas)
            inputs = AutopilotInputs(t, pos[0], pos[1], math.degrees(heading_meas) % 360.0, math.degrees(yaw_rate_meas),
                                     scan, t - scan_t, t - gps_t, speed, surge)
            ap, out = autopilot_step(ap, inputs, mission, params, failsafe)
            cmd_port, cmd_stbd = out.thrust.port_pct, out.thrust.stbd_pct
            if observer is not None:
                observer(t, state, inputs, out)
            if out.heading_error_deg is not None:
                max_err = max(max_err, abs(out.heading_error_deg))
            if record:
                rec["t"].append(t)
                rec["n"].append(state.north_m)
                rec["e"].append(state.east_m)
                rec["h"].append(math.degrees(state.heading_rad) % 360.0)
                rec["d"].append(out.desired_heading_deg if out.desired_heading_deg is not None else math.nan)
                rec["err"].append(out.heading_error_deg if out.heading_error_deg is not None else math.nan)
                rec["u"].append(math.hypot(state.surge_m_s, state.sway_m_s))
                rec["p"].append(state.thrust_port_pct)
                rec["s"].append(state.thrust_stbd_pct)
                rec["en"].append(pos[0])
                rec["ee"].append(pos[1])
                rec["c"].append(window_clear)
                rec["n0"].append(out.n0_pct)
                rec["near"].append(out.nearest_obstacle_m if out.nearest_obstacle_m is not None else math.nan)
                window_clear = math.inf
                modes.append(out.mode)
            if out.mode == "done" and not reached:
                goal = sc.mission_ned_m[-1]
                reached = math.hypot(state.north_m - goal[0], state.east_m - goal[1]) < (sc.arrival_radius_m or 2.5) + 1.0
                done_t = t
            if reached and t - done_t > 5.0:  # keep simulating while it brakes and settles
                break
    arr = {k: np.asarray(v) for k, v in rec.items()}
    return RunResult(sc.name, reached, collisions, float(min_clear), t, max_err, path,
                     arr["t"], arr["n"], arr["e"], arr["h"], arr["d"], arr["err"], arr["u"], arr["p"], arr["s"],
                     arr["en"], arr["ee"], modes, arr["c"], arr["n0"], arr["near"])


def with_planner(params: CompanionParams, planner: str) -> CompanionParams:
    """The same parameters with the paper's navigation method or ours.

    ``"paper"`` is section 3.4 as written: the widest safety zone and eq. 11
    (``planner = "paper"``), the paper's recognition rules (a run failing the spread test
    is dropped, a dropout is a gap: ``split_spread_failures = False``,
    ``fill_gap_beams = 0``) and n0 set by the distance to the nearest obstacle, with no
    slow-down for the heading error (``n0_distance = "nearest"``,
    ``turn_slowdown_deg = 0``).  Everything else -- estimation, the heading PID, the
    n0 schedule's numbers -- is shared, so the two are compared on the same boat.
    ``"ours"`` only sets ``planner = "ours"``.
    """
    if planner == "paper":
        return replace(params, safety_zone=replace(params.safety_zone, planner="paper"),
                       obstacles=replace(params.obstacles, fill_gap_beams=0, split_spread_failures=False),
                       thrust=replace(params.thrust, n0_distance="nearest", turn_slowdown_deg=0.0))
    if planner != "ours":
        raise ValueError(f"planner must be 'paper' or 'ours', got {planner!r}")
    return replace(params, safety_zone=replace(params.safety_zone, planner="ours"))
