"""How well the LiDAR tracker measures a vessel: speed and course soon after first detection.

``boat-sitl experiment track-error [--json] [--seeds N]``

A boat at rest at the origin scans at 10 Hz with the SITL's LiDAR model (360 beams, 2 cm range noise, 1 %
dropouts) while a vessel of 1.6 m × 0.6 m (:class:`sitl.vessels.Vessel`, its hull a
rectangle for the ray caster) goes by.  Cases: speed 0.5 / 1.0 / 1.5 m/s; first seen at
3 / 6 / 9 / 11.5 m (inside the 12 m range, so that it stays in view); at a bearing of
0 / 90 / 180 / 270° from the bow; on a course 45° or 90° off the line toward the boat
(closing obliquely, or crossing), to either side.  Each scan goes through the companion's
tracker (:func:`companion.perception.tracking.scan_clusters`, :func:`~companion.perception
.tracking.track_step`, the shipped ``[tracking]`` parameters); the vessel's track is the
one started nearest it.  At ``window_s`` (2 s) after that track's first scan, its speed
and course are compared with the truth.

The boat places the scan by its position: with ``--pose true`` (the default) the true one,
so the figures are the tracker's own; with ``--pose gps`` the SITL's calibrated GPS error
model (a wandering bias plus white noise, 10 Hz) through the paper's low-pass filter
(α = 0.8); with ``--pose kf`` those fixes and the SITL's IMU model (50 Hz) through the
companion's navigation filter (:class:`companion.estimation.kf.NavFilter`, its default
position source), settled for 20 s first.  The apparent motion of the boat's own
position then adds to the vessel's.

Figures: speed RMSE, m/s, and course error (RMS, 95th percentile, worst), deg, over all
cases, and per speed and per range; the goal is ≤ 0.15 m/s and ≤ 15°.
"""
from __future__ import annotations

import argparse
import itertools
import math
import time
from typing import Any

import numpy as np

from companion.estimation.lpf import PositionLpf
from companion.frames import wrap_180_deg
from companion.io.params import load_params
from companion.perception.tracking import TrackSet, scan_clusters, track_step
from sitl.geometry import World
from sitl.sensors import (GpsNoiseParams, ImuNoiseParams, ImuState, LidarParams, gps_error_step, gps_stationary_state,
                          imu_measure, lidar_scan)
from sitl.vessels import Vessel, hull_polygon, route_state_at

SPEEDS_M_S = (0.5, 1.0, 1.5)
RANGES_M = (3.0, 6.0, 9.0, 11.5)
BEARINGS_DEG = (0.0, 90.0, 180.0, 270.0)
ASPECTS_DEG = (45.0, 90.0)  # course off the line toward the boat
SIDES = (-1.0, 1.0)
LENGTH_M, BEAM_M = 1.6, 0.6
SCAN_PERIOD_S = 0.1
WINDOW_S = 2.0
GOAL_SPEED_RMSE_M_S = 0.15
GOAL_COURSE_DEG = 15.0


POSES = ("true", "gps", "kf")
IMU_DT_S = 0.02
SETTLE_S = 20.0


def one_case(speed_m_s: float, range_m: float, bearing_deg: float, aspect_deg: float, side: float,
             seed: int, window_s: float = WINDOW_S, pose: str = "true") -> dict[str, Any] | None:
    """One encounter: the track's speed and course errors ``window_s`` after its first scan
    (None: the vessel was never tracked for that long).  ``pose``: ``"true"`` or ``"gps"``
    (module docstring)."""
    if pose not in POSES:
        raise ValueError(f"pose must be one of {POSES}, got {pose!r}")
    params = load_params().tracking
    lidar = LidarParams()
    b = math.radians(bearing_deg)
    start = (range_m * math.cos(b), range_m * math.sin(b))
    toward_deg = (bearing_deg + 180.0) % 360.0  # from the vessel to the boat
    course_deg = (toward_deg + side * aspect_deg) % 360.0
    vessel = Vessel("TARGET", LENGTH_M, BEAM_M, start, speed_m_s, course_deg=course_deg)
    rng, rng_gps, rng_imu = np.random.default_rng(seed).spawn(3)
    pose_of = _BoatPose(pose, rng_gps, rng_imu)
    for k in range(int(round(SETTLE_S / SCAN_PERIOD_S))):  # the filters settled at rest
        pose_of.advance(k * SCAN_PERIOD_S - SETTLE_S)
    tracks = TrackSet()
    target: int | None = None
    born_t: float | None = None
    t = 0.0
    steps = int(round((window_s + 1.0) / SCAN_PERIOD_S))
    for k in range(steps + 1):
        t = k * SCAN_PERIOD_S
        state = route_state_at(vessel, t)
        world = World(polygons=(hull_polygon(vessel, state),))
        angles, ranges = lidar_scan(world, t, 0.0, 0.0, 0.0, lidar, rng)
        bn, be = pose_of.advance(t)
        clusters = scan_clusters(angles, ranges, bn, be, 0.0, lidar.range_min_m, lidar.range_max_m, params)
        tracks = track_step(tracks, clusters, t, params)
        if target is None and tracks.tracks:
            near = min(tracks.tracks, key=lambda tr: math.hypot(tr.north_m - state.north_m, tr.east_m - state.east_m))
            target, born_t = near.track_id, t
        if born_t is not None and t >= born_t + window_s - 1e-9:
            tr = next((x for x in tracks.tracks if x.track_id == target), None)
            if tr is None:
                return None
            est_speed = math.hypot(tr.vel_north_m_s, tr.vel_east_m_s)
            est_course = math.degrees(math.atan2(tr.vel_east_m_s, tr.vel_north_m_s))
            return {
                "speed_m_s": speed_m_s, "range_m": range_m, "bearing_deg": bearing_deg, "aspect_deg": aspect_deg,
                "side": side, "speed_error_m_s": est_speed - speed_m_s,
                "course_error_deg": float(wrap_180_deg(est_course - course_deg)),
                "position_error_m": math.hypot(tr.north_m - state.north_m, tr.east_m - state.east_m),
                "first_seen_s": born_t, "hits": tr.hits,
            }
    return None


class _BoatPose:
    """Where the boat at rest at the origin believes it is, scan by scan (``pose``)."""

    def __init__(self, pose: str, rng_gps: np.random.Generator, rng_imu: np.random.Generator) -> None:
        from companion.estimation.kf import NavFilter

        self.pose = pose
        self.rng_gps, self.rng_imu = rng_gps, rng_imu
        self.gps = GpsNoiseParams()
        self.gps_state = gps_stationary_state(self.gps, rng_gps)
        self.lpf = PositionLpf(load_params().gps_filter.alpha)
        self.imu_params, self.imu_state = ImuNoiseParams(), ImuState()
        self.kf = NavFilter()
        self.t_imu: float | None = None

    def advance(self, t_s: float) -> tuple[float, float]:
        """One GPS fix at ``t_s`` (and the IMU samples up to it); the position believed."""
        self.gps_state, (en, ee) = gps_error_step(self.gps_state, self.gps, SCAN_PERIOD_S, self.rng_gps)
        lpf = self.lpf.update(en, ee)
        if self.pose == "true":
            return 0.0, 0.0
        if self.pose == "gps":
            return lpf
        kf = self.kf
        t = self.t_imu if self.t_imu is not None else t_s - SCAN_PERIOD_S
        while t + IMU_DT_S <= t_s + 1e-9:
            t += IMU_DT_S
            self.imu_state, r = imu_measure(self.imu_state, self.imu_params, IMU_DT_S, self.rng_imu, 0.0, 0.0, 0.0,
                                            0.0, 0.0, 0.0)
            if kf.initialised:
                kf.predict_to(max(t, kf.t_s or t), r.accel_frd_m_s2[:2])
                kf.update_heading(t, r.compass_heading_rad)
                kf.update_yaw_rate(t, r.gyro_frd_rad_s[2])
        self.t_imu = t
        kf.update_gps(t_s, en, ee)
        if not kf.initialised:
            kf.update_heading(t_s, 0.0)
        if not kf.initialised:
            return lpf
        est = kf.estimate()
        return est.north_m, est.east_m


def _figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    if not rows:
        return {"n": 0}
    s = np.array([r["speed_error_m_s"] for r in rows])
    c = np.abs(np.array([r["course_error_deg"] for r in rows]))
    p = np.array([r["position_error_m"] for r in rows])
    return {
        "n": len(rows),
        "speed_rmse_m_s": round(float(np.sqrt(np.mean(s * s))), 3),
        "speed_bias_m_s": round(float(np.mean(s)), 3),
        "course_rms_deg": round(float(np.sqrt(np.mean(c * c))), 1),
        "course_p95_deg": round(float(np.percentile(c, 95)), 1),
        "course_max_deg": round(float(np.max(c)), 1),
        "position_rms_m": round(float(np.sqrt(np.mean(p * p))), 3),
    }


def _run(args: argparse.Namespace) -> dict[str, Any]:
    started = time.perf_counter()
    window = float(args.window)
    rows: list[dict[str, Any]] = []
    lost = 0
    cases = list(itertools.product(SPEEDS_M_S, RANGES_M, BEARINGS_DEG, ASPECTS_DEG, SIDES, range(args.seeds)))
    for i, (v, r, b, a, side, k) in enumerate(cases):
        row = one_case(v, r, b, a, side, args.seed * 1_000_003 + i, window, args.pose)
        if row is None:
            lost += 1
        else:
            rows.append(row)
    return {
        "window_s": window,
        "pose": args.pose,
        "goal": {"speed_rmse_m_s": GOAL_SPEED_RMSE_M_S, "course_deg": GOAL_COURSE_DEG},
        "all": _figures(rows),
        "by_speed": {f"{v:g} m/s": _figures([r for r in rows if r["speed_m_s"] == v]) for v in SPEEDS_M_S},
        "by_range": {f"{d:g} m": _figures([r for r in rows if r["range_m"] == d]) for d in RANGES_M},
        "by_aspect": {f"{a:g} deg": _figures([r for r in rows if r["aspect_deg"] == a]) for a in ASPECTS_DEG},
        "cases": len(cases),
        "lost": lost,
        "wall_time_s": round(time.perf_counter() - started, 1),
        "_rows": rows,
    }


def _print(result: dict[str, Any]) -> None:
    g = result["goal"]
    print(f"LiDAR track of a 1.6 m x 0.6 m vessel, {result['window_s']:g} s after first detection, "
          f"{result['pose']} pose ({result['cases']} encounters, {result['lost']} not tracked that long)")
    print(f"  {'':14s} {'n':>4s} {'speed RMSE':>11s} {'bias':>7s} {'course RMS':>11s} {'p95':>6s} {'max':>6s}"
          f" {'pos RMS':>8s}")

    def line(label: str, f: dict[str, Any]) -> None:
        if not f.get("n"):
            print(f"  {label:14s} {0:>4d}")
            return
        print(f"  {label:14s} {f['n']:>4d} {f['speed_rmse_m_s']:>9.3f} m/s {f['speed_bias_m_s']:>+7.3f}"
              f" {f['course_rms_deg']:>9.1f} deg {f['course_p95_deg']:>6.1f} {f['course_max_deg']:>6.1f}"
              f" {f['position_rms_m']:>6.3f} m")

    line("all", result["all"])
    for group in ("by_speed", "by_range", "by_aspect"):
        for label, f in result[group].items():
            line(label, f)
    a = result["all"]
    if a.get("n"):
        ok_s = a["speed_rmse_m_s"] <= g["speed_rmse_m_s"]
        ok_c = a["course_p95_deg"] <= g["course_deg"]
        print(f"  goal: speed RMSE <= {g['speed_rmse_m_s']} m/s: {'met' if ok_s else 'NOT met'}; "
              f"course error (95 %) <= {g['course_deg']} deg: {'met' if ok_c else 'NOT met'}")
    print(f"  wall time {result['wall_time_s']} s")


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, default=2, help="noise seeds per geometry (default 2)")
    parser.add_argument("--pose", choices=POSES, default="true",
                        help="the boat's position: true, the GPS error model through the LPF, or GPS and IMU through the "
                             "navigation filter (default true)")
    parser.add_argument("--window", type=float, default=WINDOW_S,
                        help=f"seconds after first detection at which the track is judged (default {WINDOW_S:g})")


def _registry() -> dict[str, Any]:
    from experiments.common import Experiment

    return {"track-error": Experiment(_run, _print, None, _arguments,
                                      "the LiDAR track of a passing vessel: speed and course error 2 s after first detection")}


EXPERIMENTS = _registry()
