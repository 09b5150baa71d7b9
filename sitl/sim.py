"""The simulation loop: boat physics, sensors, flight controller, MAVLink and serial devices.

One fixed physics step ``dt_s`` (0.02 s) at a time, on a simulated clock ``t_s``::

    server.poll(t_s)                        MAVLink in -> flight controller
    fc.step(t_s)                            modes, mixer -> servo PWM
    boat = boat_step(boat, fc.thrust_pct())  physics over dt_s;  t_s += dt_s
    sensors due at t_s (fixed order):       GPS 10 Hz -> fc + NMEA pty
                                            IMU 50 Hz -> fc + WT901 pty
                                            LiDAR 10 Hz -> RPLidar pty
    server.update(t_s, telemetry)           streams out;  log row (10 Hz)

Pacing: ``speedup`` N keeps simulated time N times faster than the wall clock (sleeping
when ahead, never trying to catch up more than half a second); N = 0 runs as fast as
possible.  Determinism: one ``numpy.random.Generator`` is seeded once from ``seed`` and
split (``spawn``) into one stream per sensor, each drawn in a fixed order, so the same
seed gives the same run whatever devices are enabled and however fast it runs (MAVLink
input, of course, arrives when it arrives).

Home is set by the flight controller from the first GPS fix, ``gps_fix_delay_s`` after
boot (the controller reports INITIALISING until then).
"""
from __future__ import annotations

import csv
import importlib.resources
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from sitl.boat_model import BoatParams, BoatState, WaveParams, boat_step, wave_attitude
from sitl.fc import EARTH_RADIUS_M, FlightController, GpsFix
from sitl.fc_params import ParamStore
from sitl.mavlink_server import MavlinkServer, Telemetry
from sitl.sensors import (
    GpsNoiseParams,
    ImuNoiseParams,
    ImuReading,
    ImuState,
    LidarParams,
    gps_error_step,
    gps_stationary_state,
    imu_measure,
    lidar_scan,
)
from sitl.serial_devices import DEVICE_NAMES, SerialDevices
from sitl.world import Scenario, hull_clearance_m, load_scenario

__all__ = ["LOG_COLUMNS", "SimConfig", "SimError", "SimSummary", "Simulation", "boat_parm_path"]

logger = logging.getLogger(__name__)

LOG_COLUMNS: tuple[str, ...] = (
    "t_s",
    "north_m",
    "east_m",
    "heading_deg",
    "surge_m_s",
    "yaw_rate_deg_s",
    "thrust_port_pct",
    "thrust_stbd_pct",
    *(f"servo{n}_pwm" for n in range(1, 9)),
    "mode",
    "armed",
    "min_hull_clearance_m",
    "nearest_obstacle_m",
)
_MAX_LAG_S = 0.5
_POINT_SIZE_M = 1e-3


class SimError(ValueError):
    """A simulation setting is out of range."""


def boat_parm_path() -> Path:
    """The shipped ``params/ardupilot/pass-mk1.parm`` (the boat's flight-controller defaults)."""
    return Path(str(importlib.resources.files("params").joinpath("ardupilot", "pass-mk1.parm")))


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything a run needs.

    Parameters
    ----------
    scenario : str
        Scenario name (``sitl/scenarios``) or path to a scenario TOML file.
    endpoints : tuple of str
        MAVLink connection strings; empty runs without MAVLink.
    speedup : float
        Simulated seconds per wall second; 0 = as fast as possible.
    seed : int
        Seed of the sensor noise.
    duration_s : float or None
        Stop after this much simulated time; None runs until stopped.
    dt_s : float
        Physics step, s (0.005..0.05; must divide the sensor periods: 0.02 by default).
    gps_fix_delay_s : float
        Simulated time before the first GPS fix (and home), s.
    log_path : str or None
        CSV file of ground truth at ``log_rate_hz``.
    params_path : str or None
        ``.parm`` applied over the boat's shipped defaults.
    param_save_path : str or None
        Where PREFLIGHT_STORAGE / PARAM_SET save the parameters.
    signing_key : bytes or None
        MAVLink 2 signing key (32 bytes).
    serial : tuple of str
        Serial devices to emulate on ptys, any of ``"gps", "imu", "lidar"``.
    lidar_link, gps_link, imu_link : str or None
        Symlinks to create to the ptys.
    lidar_beams : int
        Beams per LiDAR revolution.
    """

    scenario: str = "towing-tank-1"
    endpoints: tuple[str, ...] = ()
    speedup: float = 1.0
    seed: int = 0
    duration_s: float | None = None
    dt_s: float = 0.02
    gps_fix_delay_s: float = 1.0
    log_path: str | None = None
    log_rate_hz: float = 10.0
    params_path: str | None = None
    param_save_path: str | None = None
    signing_key: bytes | None = None
    serial: tuple[str, ...] = DEVICE_NAMES
    lidar_link: str | None = None
    gps_link: str | None = None
    imu_link: str | None = None
    lidar_beams: int = 360
    boat: BoatParams = field(default_factory=BoatParams)
    waves: WaveParams = field(default_factory=WaveParams)
    gps_noise: GpsNoiseParams = field(default_factory=GpsNoiseParams)
    imu_noise: ImuNoiseParams = field(default_factory=ImuNoiseParams)
    epoch_unix_s: float = 1_596_240_000.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and self.speedup >= 0):
            raise SimError(f"speedup must be >= 0 (0 = as fast as possible), got {self.speedup}")
        if not (math.isfinite(self.dt_s) and 0.005 <= self.dt_s <= 0.05):
            raise SimError(f"dt_s must be in 0.005..0.05 s, got {self.dt_s}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise SimError(f"duration_s must be > 0, got {self.duration_s}")
        if not (math.isfinite(self.gps_fix_delay_s) and self.gps_fix_delay_s >= 0):
            raise SimError(f"gps_fix_delay_s must be >= 0, got {self.gps_fix_delay_s}")
        if not (math.isfinite(self.log_rate_hz) and self.log_rate_hz > 0):
            raise SimError(f"log_rate_hz must be > 0, got {self.log_rate_hz}")
        if not 1 <= self.lidar_beams <= 8000:
            raise SimError(f"lidar_beams must be in 1..8000, got {self.lidar_beams}")
        unknown = set(self.serial) - set(DEVICE_NAMES)
        if unknown:
            raise SimError(f"unknown serial devices {sorted(unknown)}; known: {DEVICE_NAMES}")


@dataclass(frozen=True, slots=True)
class SimSummary:
    """How a run went: simulated and wall time, steps, and their ratio."""

    sim_time_s: float
    wall_time_s: float
    steps: int

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


class _Every:
    """Fires every ``period_steps`` physics steps (integer counting: no float drift)."""

    def __init__(self, period_s: float, dt_s: float) -> None:
        self.period_steps = max(1, round(period_s / dt_s))

    def due(self, step: int) -> bool:
        return step % self.period_steps == 0


class Simulation:
    """One simulated boat with its flight controller, links and devices.

    Build it, then either call :meth:`run` (paced, until ``duration_s`` or
    :meth:`request_stop`) or :meth:`step` yourself; always :meth:`close` it (or use it
    as a context manager).
    """

    def __init__(
        self,
        config: SimConfig,
        *,
        wall_clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        self._wall = wall_clock
        self._sleep = sleep
        self._stop = threading.Event()
        self.scenario: Scenario = load_scenario(config.scenario)
        params = ParamStore()
        params.load_parm(boat_parm_path())
        if config.params_path is not None:
            params.load_parm(config.params_path)
        self.fc = FlightController(params)
        self.boat = BoatState(
            north_m=self.scenario.start_north_m,
            east_m=self.scenario.start_east_m,
            heading_rad=self.scenario.start_heading_rad,
        )
        root = np.random.default_rng(config.seed)
        self._rng_gps, self._rng_imu, self._rng_lidar = root.spawn(3)
        self._gps_state = gps_stationary_state(config.gps_noise, self._rng_gps)
        self._imu_state = ImuState()
        self._lidar = LidarParams(n_beams=config.lidar_beams)
        self._gps_every = _Every(config.gps_noise.period_s, config.dt_s)
        self._imu_every = _Every(0.02, config.dt_s)
        self._lidar_every = _Every(0.1, config.dt_s)
        self._log_every = _Every(1.0 / config.log_rate_hz, config.dt_s)
        self._step_count = 0
        self.t_s = 0.0
        self._last_fix: GpsFix | None = None
        self._last_imu: ImuReading | None = None
        self._telemetry: Telemetry | None = None
        self._in_contact = False
        self._vel_ne = (0.0, 0.0)
        self.server: MavlinkServer | None = None
        self.devices: SerialDevices | None = None
        self._log_file: IO[str] | None = None
        self._log: Any = None
        try:
            if config.endpoints:
                self.server = MavlinkServer(
                    self.fc,
                    config.endpoints,
                    signing_key=config.signing_key,
                    param_save_path=config.param_save_path,
                    epoch_unix_s=config.epoch_unix_s,
                )
            if config.serial:
                self.devices = SerialDevices(
                    lidar_link=config.lidar_link,
                    gps_link=config.gps_link,
                    imu_link=config.imu_link,
                    enable=config.serial,
                    utc_epoch_s=config.epoch_unix_s,
                    gps_rate_hz=None,
                    imu_rate_hz=None,
                )
            if config.log_path is not None:
                self._log_file = open(config.log_path, "w", newline="", encoding="utf-8")  # noqa: SIM115
                self._log = csv.writer(self._log_file)
                self._log.writerow(LOG_COLUMNS)
        except BaseException:
            self.close()
            raise
        self.fc.step(0.0)

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close sockets, ptys and the log (idempotent)."""
        if self.server is not None:
            self.server.close()
            self.server = None
        if self.devices is not None:
            self.devices.close()
            self.devices = None
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None

    def request_stop(self) -> None:
        """Make :meth:`run` return after the current step (thread- and signal-safe)."""
        self._stop.set()

    @property
    def serial_paths(self) -> dict[str, str]:
        return self.devices.paths if self.devices is not None else {}

    # ------------------------------------------------------------------ geometry
    def ned_to_geodetic(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Local NED about the scenario's home -> (lat, lon) degrees (flat earth)."""
        lat0 = self.scenario.home_lat_deg
        lat = lat0 + math.degrees(north_m / EARTH_RADIUS_M)
        lon = self.scenario.home_lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return lat, lon

    # ------------------------------------------------------------------ one step
    def step(self) -> None:
        """Advance the whole simulation by one physics step."""
        cfg = self.config
        t0 = self.t_s
        if self.server is not None:
            self.server.poll(t0)
        self.fc.step(t0)
        port_pct, stbd_pct = self.fc.thrust_pct()
        self.boat = boat_step(self.boat, port_pct, stbd_pct, cfg.boat, cfg.dt_s)
        self._step_count += 1
        self.t_s = self._step_count * cfg.dt_s
        self._sensors(self._step_count, self.t_s)
        if self.server is not None:
            self.server.update(self.t_s, self._telemetry)
        if self.devices is not None:
            self.devices.poll()
        if self._log is not None and self._log_every.due(self._step_count):
            self._write_log()

    def _sensors(self, step: int, t_s: float) -> None:
        cfg = self.config
        b = self.boat
        roll, pitch = wave_attitude(t_s, cfg.waves)
        if self._gps_every.due(step):
            self._gps_state, (err_n, err_e) = gps_error_step(self._gps_state, cfg.gps_noise, cfg.gps_noise.period_s, self._rng_gps)
            c, s = math.cos(b.heading_rad), math.sin(b.heading_rad)
            vn = b.surge_m_s * c - b.sway_m_s * s
            ve = b.surge_m_s * s + b.sway_m_s * c
            lat, lon = self.ned_to_geodetic(b.north_m + err_n, b.east_m + err_e)
            speed = math.hypot(vn, ve)
            course = math.atan2(ve, vn)
            have_fix = t_s >= cfg.gps_fix_delay_s
            fix = GpsFix(lat, lon, self.scenario.home_alt_m, speed, course, fix_type=3 if have_fix else 1, satellites=12 if have_fix else 3)
            self._last_fix = fix
            if have_fix:
                self.fc.update_gps(t_s, fix)
            if self.devices is not None:
                self.devices.publish_gps(t_s, lat, lon, self.scenario.home_alt_m, speed, math.degrees(course) % 360.0, fix=have_fix)
            self._vel_ne = (vn, ve)
        if self._imu_every.due(step):
            self._imu_state, reading = imu_measure(
                self._imu_state, cfg.imu_noise, 0.02, self._rng_imu, roll, pitch, b.heading_rad, b.yaw_rate_rad_s,
                b.surge_accel_m_s2, b.sway_accel_m_s2,
            )
            self._last_imu = reading
            self.fc.update_attitude(t_s, reading.heading_rad, reading.gyro_frd_rad_s[2])
            if self.devices is not None:
                self.devices.publish_imu(t_s, reading.roll_rad, reading.pitch_rad, reading.heading_rad, reading.gyro_frd_rad_s, reading.accel_frd_m_s2)
        if self._lidar_every.due(step) and self.devices is not None and "lidar" in self.config.serial:
            angles, ranges = lidar_scan(self.scenario.world, t_s, b.north_m, b.east_m, b.heading_rad, self._lidar, self._rng_lidar, roll, pitch)
            self.devices.publish_scan(t_s, angles, ranges)
        fix, imu = self._last_fix, self._last_imu
        if fix is not None and imu is not None:
            vn, ve = self._vel_ne
            self._telemetry = Telemetry(
                t_s=t_s,
                lat_deg=fix.lat_deg,
                lon_deg=fix.lon_deg,
                alt_m=fix.alt_m,
                gps_fix_type=fix.fix_type,
                satellites=fix.satellites,
                hdop=0.9,
                vel_north_m_s=vn,
                vel_east_m_s=ve,
                ground_speed_m_s=fix.ground_speed_m_s,
                course_rad=fix.course_rad,
                roll_rad=imu.roll_rad,
                pitch_rad=imu.pitch_rad,
                heading_rad=imu.heading_rad,
                gyro_frd_rad_s=imu.gyro_frd_rad_s,
                accel_frd_m_s2=imu.accel_frd_m_s2,
                compass_heading_rad=imu.compass_heading_rad,
            )

    def clearances_m(self) -> tuple[float, float]:
        """(hull clearance, distance from the boat's centre to the nearest obstacle), m."""
        b, world = self.boat, self.scenario.world
        hull = hull_clearance_m(world, self.t_s, b.north_m, b.east_m, b.heading_rad, self.config.boat.length_m, self.config.boat.width_m)
        point = hull_clearance_m(world, self.t_s, b.north_m, b.east_m, b.heading_rad, _POINT_SIZE_M, _POINT_SIZE_M)
        return hull, point

    def _write_log(self) -> None:
        b = self.boat
        hull, nearest = self.clearances_m()
        if hull <= 0 and not self._in_contact:
            logger.warning("t=%.2f s: hull touches an obstacle (clearance %.3f m)", self.t_s, hull)
        self._in_contact = hull <= 0
        port, stbd = self.fc.thrust_pct()
        pwm = self.fc.servo_pwm
        self._log.writerow(
            [
                f"{self.t_s:.3f}",
                f"{b.north_m:.4f}",
                f"{b.east_m:.4f}",
                f"{math.degrees(b.heading_rad) % 360.0:.3f}",
                f"{b.surge_m_s:.4f}",
                f"{math.degrees(b.yaw_rate_rad_s):.4f}",
                f"{port:.2f}",
                f"{stbd:.2f}",
                *pwm[:8],
                self.fc.mode.name,
                int(self.fc.armed),
                f"{hull:.4f}",
                f"{nearest:.4f}",
            ]
        )

    # ------------------------------------------------------------------ paced run
    def run(self) -> SimSummary:
        """Step until ``duration_s`` of simulated time or :meth:`request_stop`."""
        cfg = self.config
        end_step = None if cfg.duration_s is None else round(cfg.duration_s / cfg.dt_s)
        wall0 = self._wall()
        ref_wall, ref_t = wall0, self.t_s
        steps0 = self._step_count
        lag_warned = False
        while not self._stop.is_set():
            if end_step is not None and self._step_count >= end_step:
                break
            self.step()
            if cfg.speedup > 0:
                target = ref_wall + (self.t_s - ref_t) / cfg.speedup
                ahead = target - self._wall()
                if ahead > 0:
                    self._sleep(ahead)
                elif ahead < -_MAX_LAG_S:
                    if not lag_warned:
                        logger.warning("simulation cannot keep up with speedup %g; running as fast as it can", cfg.speedup)
                        lag_warned = True
                    ref_wall, ref_t = self._wall(), self.t_s
        return SimSummary(self.t_s, self._wall() - wall0, self._step_count - steps0)
