"""Closed loop in one process: the companion's own code against the SITL's models.

This is the one place that joins ``companion`` and ``sitl``.  Each run drives the
SITL's boat model (:func:`sitl.boat_model.boat_steps`) with the companion's
:func:`companion.autopilot.autopilot_step`, fed by the SITL's sensor models (GPS error,
IMU, ray-cast LiDAR) through the companion's estimators (the paper's LPF and the EKF),
on fixed steps of simulated time — fast and deterministic for a seed.  The MAVLink path
(flight-controller emulation, RC overrides, ptys) is exercised separately; here the
thrust percent goes straight to the thrusters.

Rates: physics 100 Hz, IMU 50 Hz, GPS 10 Hz, LiDAR 10 Hz, one control step per scan.

The loop runs a block at a time: the physics steps up to the next scan in one
:func:`sitl.boat_model.boat_steps` call (the commands are held between control steps),
then the block's IMU samples, the GPS fix and the scan, with the block's random variates
drawn at once in the order the step-by-step loop drew them, so a seed gives the same run.
The hull clearance of every physics step is tracked by
:class:`sitl.clearance.HullClearanceTracker`, which evaluates only what can change the
smallest clearance, the collision count or (when recording) a record's window minimum.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from companion.autopilot import AutopilotInputs, AutopilotOutput, AutopilotState, autopilot_step
from companion.estimation.lpf import PositionLpf
from companion.io.params import load_params
from companion.params import CompanionParams
from companion.perception.ais_tracks import AisPlan, AisReport, AisTrackSet, ContactTable, contacts_step
from companion.planning.guidance import Mission, Waypoint
from companion.sensor_state import SensorState, autopilot_inputs
from companion.types import FailsafeParams
from sitl import _sensor_kernels
from sitl.boat_model import BoatParams, BoatState, WaveParams, boat_steps, wave_attitude
from sitl.clearance import HullClearanceTracker
from sitl.scenario import Scenario, load_scenario
from sitl.vessels import ais_interval_s, constant_velocity_world, route_state_at
from sitl.sensors import (
    GPS_NORMALS_PER_FIX,
    IMU_NORMALS_PER_SAMPLE,
    GpsErrorState,
    GpsNoiseParams,
    ImuNoiseParams,
    ImuState,
    LidarParams,
    gps_error_from_normals,
    imu_measure_series,
    lidar_scan_from_variates,
)

PHYSICS_DT_S = 0.01
IMU_EVERY = 2  # 50 Hz
GPS_EVERY = 10  # 10 Hz
LIDAR_EVERY = 10  # 10 Hz
if LIDAR_EVERY % IMU_EVERY or GPS_EVERY != LIDAR_EVERY:  # the block loop below relies on it
    raise RuntimeError("the harness needs IMU samples to divide a scan period and one GPS fix per scan")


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
    waves: WaveParams | None = None,
    mission: Mission | None = None,
) -> RunResult:
    """Run the companion's autopilot on a scenario until the mission ends or time runs out.

    ``waves``, when given, rolls and pitches the hull (:func:`sitl.boat_model.wave_attitude`,
    held over each 0.1 s block): the LiDAR's scan plane tilts with it and the AHRS reports
    it to the autopilot.

    ``mission``, when given, replaces the scenario's waypoints (e.g. with a DO_CHANGE_SPEED).

    ``observer``, when given, is called after every control step with the time, the true
    boat state, the autopilot's inputs and its output (with the plan), for diagnosis.
    """
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    world = constant_velocity_world(sc.world, sc.vessels)
    if world is None:
        raise ValueError(f"scenario {sc.name}: in-process runs take vessels that keep one course (no waypoints); "
                         "run it in the SITL")
    params = params if params is not None else load_params()
    gps = gps if gps is not None else replace(GpsNoiseParams(), **sc.gps.overrides())  # the scenario's positioning
    lidar = lidar if lidar is not None else LidarParams(range_max_m=params.obstacles.range_max_m)
    boat = boat if boat is not None else BoatParams()
    rng = np.random.default_rng(seed)
    mission = mission if mission is not None else _mission(sc, params)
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
    clearance = HullClearanceTracker(world, windows=record)
    # Vessels with AIS: their reports (the truth in the local frame, every ais_period_s),
    # the AIS tracks and contacts, and the AIS-only ones for the planner, as on the boat.
    ais_vessels = [v for v in sc.vessels if v.ais] if params.ais.enabled else []
    ais_due_s = [0.0] * len(ais_vessels)
    ais, contacts = AisTrackSet(), ContactTable()
    ais_planned = AisPlan()
    n_beams = lidar.n_beams
    imu_dt_s = IMU_EVERY * PHYSICS_DT_S
    gps_dt_s = GPS_EVERY * PHYSICS_DT_S
    cmd_port = cmd_stbd = 0.0
    pos_raw = pos_lpf = None
    gps_t = None
    scan = None
    scan_t = None
    heading_meas = yaw_rate_meas = None
    roll_meas = pitch_meas = 0.0
    max_err = 0.0
    reached = False
    done_t = math.inf
    path = 0.0
    rec: dict[str, list] = {k: [] for k in ("t", "n", "e", "h", "d", "err", "u", "p", "s", "en", "ee", "c", "n0", "near")}
    modes: list[str] = []
    steps = int(round(max_time_s / PHYSICS_DT_S))
    src = params.estimation.position_source
    imu_times = slice(IMU_EVERY - 1, None, IMU_EVERY)  # the block's steps that end with an IMU sample
    t = 0.0
    k0 = 0  # physics steps done
    while k0 < steps:
        # One block: the physics steps up to the next scan, with the commands held.
        n_block = min(LIDAR_EVERY, steps - k0)
        roll = pitch = 0.0
        if waves is not None:
            roll, pitch = wave_attitude((k0 + n_block) * PHYSICS_DT_S, waves)
        prev_n, prev_e = state.north_m, state.east_m
        state, track = boat_steps(state, cmd_port, cmd_stbd, boat, PHYSICS_DT_S, n_block, sample_every=IMU_EVERY)
        ts, path = _sensor_kernels.block_track(k0, n_block, PHYSICS_DT_S, prev_n, prev_e, track.north_m,
                                               track.east_m, path)
        clearance.update(ts, track.north_m, track.east_m, track.heading_rad)
        k0 += n_block
        t = k0 * PHYSICS_DT_S
        full = n_block == LIDAR_EVERY
        # The block's random draws in the order of the step-by-step loop: the IMU's normals,
        # then the GPS's, then the LiDAR's (noise, dropout, water) at the scan.
        n_imu = len(track.yaw_rate_rad_s)
        n_norm = IMU_NORMALS_PER_SAMPLE * n_imu + ((GPS_NORMALS_PER_FIX + n_beams) if full else 0)
        normals = rng.standard_normal(n_norm)
        imu_w = normals[: IMU_NORMALS_PER_SAMPLE * n_imu]  # the kernel reads the array itself
        imu_state, imu = imu_measure_series(imu_state, imu_params, imu_dt_s, imu_w, roll, pitch,
                                            track.heading_rad[imu_times], track.yaw_rate_rad_s,
                                            track.surge_accel_m_s2, track.sway_accel_m_s2)
        if n_imu:
            heading_meas = imu.compass_heading_rad[-1]
            yaw_rate_meas = imu.gyro_frd_rad_s[-1][2]
            if kf is not None and kf.initialised:  # the IMU samples do not change it
                kf.feed_imu(ts[imu_times], imu.accel_frd_m_s2, imu.compass_heading_rad,
                            [gyro[2] for gyro in imu.gyro_frd_rad_s])
        if not full:
            break
        o = IMU_NORMALS_PER_SAMPLE * n_imu
        gps_state, (en, ee) = gps_error_from_normals(gps_state, gps, gps_dt_s,
                                                     normals[o : o + GPS_NORMALS_PER_FIX].tolist())
        pos_raw = (state.north_m + en, state.east_m + ee)
        pos_lpf = lpf.update(*pos_raw)
        gps_t = t
        if kf is not None:
            kf.update_gps(t, pos_raw[0], pos_raw[1])
            if not kf.initialised and heading_meas is not None:
                kf.update_heading(t, heading_meas)
        uniforms = rng.random(2 * n_beams)
        scan = lidar_scan_from_variates(world, t, state.north_m, state.east_m, state.heading_rad, lidar,
                                        normals[o + GPS_NORMALS_PER_FIX :], uniforms[:n_beams], uniforms[n_beams:],
                                        roll, pitch)
        if n_imu:
            roll_meas, pitch_meas = imu.roll_rad[-1], imu.pitch_rad[-1]
        scan_t = t
        attitude = (math.degrees(roll_meas), math.degrees(pitch_meas))  # the scan is taken at the block's end
        sensors = SensorState(heading_meas, yaw_rate_meas, attitude, attitude, pos_raw, pos_lpf, gps_t, None, scan, scan_t)
        for i, v in enumerate(ais_vessels):
            if t + 1e-9 >= ais_due_s[i]:
                vs = route_state_at(v, t)
                ais = ais.update(AisReport(v.mmsi, t, vs.north_m, vs.east_m, vs.vel_north_m_s, vs.vel_east_m_s,
                                           v.length_m, v.beam_m, v.name, v.callsign))
                ais_due_s[i] = t + (v.ais_period_s or ais_interval_s(vs.speed_m_s))
        inputs = autopilot_inputs(t, sensors, kf.estimate() if kf is not None and kf.initialised else None, src,
                                  ais_planned)
        if inputs is None or pos_raw is None:
            continue
        ap, out = autopilot_step(ap, inputs, mission, params, failsafe)
        if ais_vessels:
            contacts, ais, ais_planned, _ = contacts_step(contacts, ais, t, ap.tracks, params.tracking, params.ais)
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
            rec["en"].append(inputs.north_m)
            rec["ee"].append(inputs.east_m)
            rec["c"].append(clearance.take_window_min())
            rec["n0"].append(out.n0_pct)
            rec["near"].append(out.nearest_obstacle_m if out.nearest_obstacle_m is not None else math.nan)
            modes.append(out.mode)
        if out.mode == "done" and not reached:
            goal = sc.mission_ned_m[-1]
            reached = math.hypot(state.north_m - goal[0], state.east_m - goal[1]) < (sc.arrival_radius_m or 2.5) + 1.0
            done_t = t
        if reached and t - done_t > 5.0:  # keep simulating while it brakes and settles
            break
    min_clear = clearance.min_clearance_m
    collisions = clearance.collisions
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
    ``turn_slowdown_deg = 0``), no moving-obstacle tracking (the paper's static world:
    ``tracking.enabled = False``) and no tilt compensation (``lidar_tilt.enabled = False``).  Everything else -- estimation, the heading PID, the
    n0 schedule's numbers -- is shared, so the two are compared on the same boat.
    ``"ours"`` only sets ``planner = "ours"``.
    """
    if planner == "paper":
        return replace(params, safety_zone=replace(params.safety_zone, planner="paper"),
                       obstacles=replace(params.obstacles, fill_gap_beams=0, split_spread_failures=False),
                       thrust=replace(params.thrust, n0_distance="nearest", turn_slowdown_deg=0.0),
                       tracking=replace(params.tracking, enabled=False),
                       lidar_tilt=replace(params.lidar_tilt, enabled=False))
    if planner != "ours":
        raise ValueError(f"planner must be 'paper' or 'ours', got {planner!r}")
    return replace(params, safety_zone=replace(params.safety_zone, planner="ours"))
