"""The simulation loop: boat physics, sensors, flight controller, MAVLink and serial devices.

One fixed physics step ``dt_s`` (0.02 s) at a time, on a simulated clock ``t_s``::

    server.poll(t_s)                        MAVLink in -> flight controller
    fc.step(t_s)                            modes, mixer -> servo PWM
    boat = boat_step(boat, fc.thrust_pct())  physics over dt_s;  t_s += dt_s
    sensors due at t_s (fixed order):       GPS 10 Hz -> fc + NMEA pty
                                            IMU 50 Hz -> fc + WT901 pty
                                            LiDAR 10 Hz -> RPLidar pty
    vessels advance to t_s                  (their hulls join the world the LiDAR sees)
    server.update(t_s, telemetry)           streams out, AIS_VESSEL of vessels due;  log row (10 Hz)

Pacing: ``speedup`` N keeps simulated time N times faster than the wall clock (sleeping
when ahead, never trying to catch up more than half a second); N = 0 runs as fast as
possible.  ``start_speedup``, when set, is the pace until the first command to the
outputs arrives: a companion's start-up (process, imports, parameter reads, mission
download) then costs simulated time at that pace, not at ``speedup``, so that faults
scheduled in simulated time find it driving however loaded the host.

Lockstep (``lockstep``): a companion computer steps once per LiDAR revolution and answers
each with a command to the outputs (RC_CHANNELS_OVERRIDE, or DO_SET_SERVO).  In lockstep,
the revolution goes to the LiDAR pty after the MAVLink messages of its instant (so they
are older than it on arrival, as they are in real time), and then simulated time does
not advance until such a command arrives: however fast the simulation runs, the
companion's step sees the world of its scan.  Lockstep engages with the first command
received (until then the pace is at most ``LOCKSTEP_IDLE_SPEEDUP``, 10x, and each
revolution waits briefly for its reader, so that a starting companion keeps up with its
streams and scans); when none comes within ``lockstep_timeout_s`` of wall time (the
companion stopped, crashed or gave the thrusters back), the simulation says so once (log
and STATUSTEXT) and runs on, so the flight controller's own failsafes act; the next
command engages it again.  A LiDAR instant without a revolution (an outage, no reader)
is not a sync point, and until the revolutions return the pace is again at most
``lockstep_idle_speedup``.

Determinism: one ``numpy.random.Generator`` is seeded once from ``seed`` and
split (``spawn``) into one stream per sensor, each drawn in a fixed order, so the same
seed gives the same run whatever devices are enabled and however fast it runs (MAVLink
input, of course, arrives when it arrives).

Vessels (the scenario's ``[[vessels]]``, :mod:`sitl.vessels`) advance every step by their
behaviour; the LiDAR and the hull clearance see the world with their hulls in it.  Each
vessel with AIS is reported as AIS_VESSEL from the flight controller on every link, as
ArduPilot's AP_AIS forwards what its receiver hears: the first report after the GPS fix,
then every ``ais_period_s`` of simulated time (the vessel's own, else ``SimConfig
.ais_period_s``, else the class A interval for its speed, 10 s below 14 knots).

Home is set by the flight controller from the first GPS fix, ``gps_fix_delay_s`` after
boot (the controller reports INITIALISING until then).  The scenario's mission is in the
controller's mission store from boot (``preload_mission``), as if a ground station had
uploaded it.

Fault injection: ``gps_outages`` and ``lidar_outages`` are :class:`Outage` windows of
simulated time.  During a GPS outage the receiver has no fix (GPS_RAW_INT fix_type 1, NMEA
GGA quality 0, RMC status V; the controller keeps the last fixed position); during a LiDAR
outage the RPLidar is silent (no nodes, no answers).

Cost: a device that no client has open, or whose client does not read, is not encoded;
a revolution that nobody reads is not ray cast (its random variates are still drawn, so
the noise of every later revolution is the same whoever reads when).
"""
from __future__ import annotations

import csv
import importlib.resources
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from sitl.boat_model import BoatParams, BoatState, WaveParams, boat_step, wave_attitude
from sitl.clearance import hull_clearance_m, point_clearance_m
from sitl.fc import (
    CMD_NAV_WAYPOINT,
    DEG_E7,
    EARTH_RADIUS_M,
    MAV_SEVERITY_WARNING,
    FlightController,
    GpsFix,
    MissionItem,
    StatusText,
)
from sitl.fc_params import ParamStore, ParmLoad
from sitl.mavlink_server import MIN_INTERVAL_US, MavlinkServer, Telemetry
from sitl.scenario import Scenario, load_scenario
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
    lidar_skip_scan,
)
from sitl.geometry import World
from sitl.serial_devices import DEVICE_NAMES
from sitl.serial_devices.ptys import SerialDevices
from sitl.vessels import OwnShip, VesselState, ais_interval_s, ais_report, constant_velocity_world, hull_polygon

__all__ = [
    "LOCKSTEP_IDLE_SPEEDUP",
    "LOG_COLUMNS",
    "Outage",
    "OutageError",
    "SimConfig",
    "SimError",
    "SimSummary",
    "Simulation",
    "boat_parm_path",
    "vessel_log_path",
]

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
#: Columns of the vessels' ground truth (:func:`vessel_log_path`), one row per vessel and log instant.
VESSEL_LOG_COLUMNS: tuple[str, ...] = ("t_s", "name", "north_m", "east_m", "course_deg", "speed_m_s")
_MAX_LAG_S = 0.5
#: Lockstep, until a command engages it (or after a timeout): the fastest pace, simulated s
#: per wall s, so that a companion that is starting up keeps up with its streams.
LOCKSTEP_IDLE_SPEEDUP = 10.0
_READ_WAIT_S = 0.05  # lockstep, not engaged: the longest wait for the LiDAR's reader
_NO_FIX_SATELLITES = 3
_FIX_SATELLITES = 12
_FIX_HDOP = 0.9
_NO_FIX_HDOP = 99.99
_MISSION_FRAME = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT, as a ground station uploads a boat's items


class SimError(ValueError):
    """A simulation setting is out of range."""


class OutageError(SimError):
    """An outage window is malformed; ``value`` is what was given."""

    def __init__(self, value: object, reason: str) -> None:
        self.value = value
        super().__init__(f"bad outage {value!r}: {reason}")


@dataclass(frozen=True, slots=True)
class Outage:
    """A window of simulated time during which a sensor fails.

    Parameters
    ----------
    start_s : float
        Simulated time since boot when the outage begins, s (>= 0).
    duration_s : float
        How long it lasts, s (> 0).  The sensor is out for ``start_s <= t_s < end_s``.
    """

    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        for name in ("start_s", "duration_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise OutageError((self.start_s, self.duration_s), f"{name} must be a finite number, got {value!r}")
        if self.start_s < 0:
            raise OutageError((self.start_s, self.duration_s), f"start must be >= 0 s, got {self.start_s}")
        if self.duration_s <= 0:
            raise OutageError((self.start_s, self.duration_s), f"duration must be > 0 s, got {self.duration_s}")

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        """True while the sensor is out at simulated time ``t_s``."""
        return self.start_s <= t_s < self.end_s

    @classmethod
    def parse(cls, text: str) -> Outage:
        """``"START:DURATION"`` in simulated seconds, e.g. ``"20:5"`` (out from 20 s to 25 s)."""
        parts = str(text).strip().split(":")
        if len(parts) != 2:
            raise OutageError(text, "expected START:DURATION in simulated seconds, e.g. 20:5")
        try:
            start, duration = float(parts[0]), float(parts[1])
        except ValueError:
            raise OutageError(text, "START and DURATION must be numbers of seconds") from None
        if not (math.isfinite(start) and math.isfinite(duration)):
            raise OutageError(text, "START and DURATION must be finite")
        try:
            return cls(start, duration)
        except OutageError as exc:
            raise OutageError(text, str(exc).split(": ", 1)[1]) from None


def _any_active(outages: tuple[Outage, ...], t_s: float) -> bool:
    return any(o.active(t_s) for o in outages)


def vessel_log_path(log_path: str | Path) -> Path:
    """Where the vessels' ground truth goes beside the log ``log_path``: ``NAME.vessels.csv``."""
    p = Path(log_path)
    return p.with_name(p.stem + ".vessels.csv")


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
        CSV file of ground truth at ``log_rate_hz``; with vessels in the scenario, theirs
        goes beside it (:func:`vessel_log_path`).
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
    gps_noise : GpsNoiseParams or None
        GPS error model; None takes the scenario's ``[gps]`` values over the calibrated
        defaults.
    preload_mission : bool
        Load the scenario's mission into the mission store at boot (item 0 home, then
        NAV_WAYPOINT items with the arrival radius in param2); False leaves it empty.
    gps_outages, lidar_outages : tuple of Outage
        Windows of simulated time with no GPS fix / a silent LiDAR.
    lockstep : bool
        After each LiDAR revolution, hold simulated time until a command to the outputs
        arrives over MAVLink (module docstring); needs ``endpoints``.
    lockstep_timeout_s : float
        Wall seconds to wait for that command before running on (> 0).
    lockstep_idle_speedup : float
        In lockstep, the most the pace may be while no command has engaged it (no scan
        answered yet, or none since a timeout: a LiDAR that is silent, a link that is
        down), > 0; the companion then steps on its other messages at this pace.
    start_speedup : float or None
        The pace until the first command to the outputs arrives (module docstring);
        None: ``speedup`` from the start.
    min_interval_us : int
        ``SET_MESSAGE_INTERVAL`` shorter than this is refused with DENIED and the message
        keeps its rate; 25 000 (40 Hz) as ArduPilot, larger for a slow telemetry link.
    ais_period_s : float or None
        Seconds between AIS reports of a vessel whose scenario gives no ``ais_period_s``;
        None: the class A interval for its speed (:func:`sitl.vessels.ais_interval_s`).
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
    lidar_water_returns: float = 0.0  # probability that a beam meeting the water returns (a choppy surface)
    boat: BoatParams = field(default_factory=BoatParams)
    waves: WaveParams = field(default_factory=WaveParams)
    gps_noise: GpsNoiseParams | None = None
    imu_noise: ImuNoiseParams = field(default_factory=ImuNoiseParams)
    epoch_unix_s: float = 1_596_240_000.0
    preload_mission: bool = True
    gps_outages: tuple[Outage, ...] = ()
    lidar_outages: tuple[Outage, ...] = ()
    lockstep: bool = False
    lockstep_timeout_s: float = 0.5
    lockstep_idle_speedup: float = LOCKSTEP_IDLE_SPEEDUP
    start_speedup: float | None = None
    min_interval_us: int = MIN_INTERVAL_US  # SET_MESSAGE_INTERVAL shorter than this is DENIED (ArduPilot: 25 ms)
    ais_period_s: float | None = None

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
        for name in ("gps_outages", "lidar_outages"):
            outages = tuple(getattr(self, name))
            bad = [o for o in outages if not isinstance(o, Outage)]
            if bad:
                raise SimError(f"{name} must hold Outage values, got {bad[0]!r}")
            object.__setattr__(self, name, outages)
        if not (math.isfinite(self.lockstep_timeout_s) and self.lockstep_timeout_s > 0):
            raise SimError(f"lockstep_timeout_s must be > 0 s, got {self.lockstep_timeout_s}")
        if not (math.isfinite(self.lockstep_idle_speedup) and self.lockstep_idle_speedup > 0):
            raise SimError(f"lockstep_idle_speedup must be > 0, got {self.lockstep_idle_speedup}")
        if self.start_speedup is not None and not (math.isfinite(self.start_speedup) and self.start_speedup >= 0):
            raise SimError(f"start_speedup must be >= 0 (0 = as fast as possible), got {self.start_speedup}")
        if not 0 < self.min_interval_us <= 10_000_000:
            raise SimError(f"min_interval_us must be in 1..10000000, got {self.min_interval_us}")
        if self.lockstep and not self.endpoints:
            raise SimError("lockstep needs a MAVLink endpoint (the companion's commands end each step)")
        if self.ais_period_s is not None and not (math.isfinite(self.ais_period_s) and 0 < self.ais_period_s <= 360):
            raise SimError(f"ais_period_s must be in (0, 360] s, got {self.ais_period_s}")
        if self.lidar_outages and "lidar" not in self.serial:
            raise SimError(f"a LiDAR outage needs the lidar serial device, got serial = {list(self.serial)}")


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


@dataclass(slots=True)
class SimFaults:
    """Faults switched on while the simulation runs (a soak's injector sets them).

    Each ``*_until_s`` is a simulated time; the fault lasts while ``t_s`` is below it.
    """

    lidar_silent_until_s: float = -math.inf  #: the RPLidar writes nothing
    gps_lost_until_s: float = -math.inf  #: no fix (as ``--gps-outage``)
    gps_jump_until_s: float = -math.inf  #: every fix off by ``gps_jump_ned_m``
    gps_jump_ned_m: tuple[float, float] = (0.0, 0.0)
    link_blackout_until_s: float = -math.inf  #: every MAVLink link silent both ways (a radio out of range)
    fc_down_until_s: float | None = None  #: the flight controller is rebooting (:meth:`Simulation.reboot_fc`)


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
        params.load_parm(boat_parm_path(), strict=True)
        #: What loading ``config.params_path`` did (names set, names skipped), or None.
        self.param_load: ParmLoad | None = None
        if config.params_path is not None:
            self.param_load = params.load_parm(config.params_path)
        self.fc = FlightController(params)
        self.boat = BoatState(
            north_m=self.scenario.start_north_m,
            east_m=self.scenario.start_east_m,
            heading_rad=self.scenario.start_heading_rad,
        )
        #: The GPS error model in use: ``config.gps_noise``, else the scenario's ``[gps]``.
        self.gps_noise: GpsNoiseParams = (
            config.gps_noise
            if config.gps_noise is not None
            else replace(GpsNoiseParams(), **self.scenario.gps.overrides())
        )
        root = np.random.default_rng(config.seed)
        self._rng_gps, self._rng_imu, self._rng_lidar = root.spawn(3)
        self._gps_state = gps_stationary_state(self.gps_noise, self._rng_gps)
        self._imu_state = ImuState()
        self._lidar = LidarParams(n_beams=config.lidar_beams, water_return_prob=config.lidar_water_returns)
        self._gps_every = _Every(self.gps_noise.period_s, config.dt_s)
        self._imu_every = _Every(0.02, config.dt_s)
        self._lidar_every = _Every(0.1, config.dt_s)
        self._log_every = _Every(1.0 / config.log_rate_hz, config.dt_s)
        self._step_count = 0
        self.t_s = 0.0
        self._last_fix: GpsFix | None = None
        self._last_good_fix: GpsFix | None = None
        self._lidar_out = False
        self._last_imu: ImuReading | None = None
        self._telemetry: Telemetry | None = None
        self._in_contact = False
        self._vel_ne = (0.0, 0.0)
        #: The vessels' states now, in the scenario's order.
        self.vessel_states: tuple[VesselState, ...] = tuple(v.initial_state() for v in self.scenario.vessels)
        self._ais_due_s: list[float | None] = [None] * len(self.scenario.vessels)  # None: not reported yet
        self._world_t_s: float | None = None
        #: The world with the vessels' hulls once and for all when they all keep one course.
        self._fixed_world: World | None = constant_velocity_world(self.scenario.world, self.scenario.vessels)
        self._world: World = self.scenario.world
        self._scan_written = False  # this step wrote a LiDAR revolution
        self._scans_pace = False  # the last LiDAR instant had a revolution (lockstep paces on it)
        self._held_scan: tuple[float, np.ndarray, np.ndarray] | None = None
        #: Faults injected while running (:class:`SimFaults`; :meth:`reboot_fc`).
        self.faults = SimFaults()
        self._fc_boot_t_s = 0.0  # simulated time of the flight controller's last boot (its clock's zero)
        self.fc_reboots = 0
        #: The newest LiDAR revolution the devices served: (t_s, angles ccw deg, ranges m).
        self.last_scan: tuple[float, np.ndarray, np.ndarray] | None = None
        self._lockstep_engaged = False
        self._lockstep_seen = 0  # drive commands counted when lockstep last looked
        self._lockstep_warned = False
        #: Lockstep holds so far, and those that ended by the timeout.
        self.lockstep_holds = 0
        self.lockstep_timeouts = 0
        self.lockstep_wait_s = 0.0  # wall time spent holding
        self.server: MavlinkServer | None = None
        self.devices: SerialDevices | None = None
        self._log_file: IO[str] | None = None
        self._log: Any = None
        self._vessel_log_file: IO[str] | None = None
        self._vessel_log: Any = None
        try:
            if config.endpoints:
                self.server = MavlinkServer(
                    self.fc,
                    config.endpoints,
                    signing_key=config.signing_key,
                    param_save_path=config.param_save_path,
                    epoch_unix_s=config.epoch_unix_s,
                    min_interval_us=config.min_interval_us,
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
                if self.scenario.vessels:
                    self._vessel_log_file = open(vessel_log_path(config.log_path), "w", newline="",  # noqa: SIM115
                                                 encoding="utf-8")
                    self._vessel_log = csv.writer(self._vessel_log_file)
                    self._vessel_log.writerow(VESSEL_LOG_COLUMNS)
        except BaseException:
            self.close()
            raise
        if config.preload_mission:
            self.fc.mission_load(self.scenario_mission_items())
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
        if self._vessel_log_file is not None:
            self._vessel_log_file.close()
            self._vessel_log_file = None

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

    def scenario_mission_items(self) -> list[MissionItem]:
        """The scenario's waypoints as NAV_WAYPOINT items 1..N (item 0, home, is the FC's).

        Latitude/longitude from the scenario's local NED (:meth:`ned_to_geodetic`), altitude
        0 m relative, the arrival radius in param2 (the acceptance radius).
        """
        items = []
        for seq, (north_m, east_m) in enumerate(self.scenario.mission_ned_m, start=1):
            lat, lon = self.ned_to_geodetic(north_m, east_m)
            items.append(
                MissionItem(
                    seq=seq,
                    command=CMD_NAV_WAYPOINT,
                    frame=_MISSION_FRAME,
                    autocontinue=1,
                    param2=self.scenario.arrival_radius_m,
                    x=round(lat * DEG_E7),
                    y=round(lon * DEG_E7),
                    z=0.0,
                )
            )
        return items

    # ------------------------------------------------------------------ faults while running
    def reboot_fc(self, down_s: float = 3.0) -> None:
        """Reboot the flight controller now, as a power glitch or a watchdog reset does.

        For ``down_s`` of simulated time it is off: silent on every MAVLink link, no PWM on
        its outputs.  Then it boots as ArduPilot does: its clock (``time_boot_ms``) starts
        from zero, disarmed in INITIALISING until the GPS gives a fix and home is set
        again, no RC overrides, the stream rates back to their defaults, the EKF origin
        unset for its delay; its parameters and its mission (kept in storage) stay.
        """
        if not (math.isfinite(down_s) and down_s > 0.0):
            raise SimError(f"down_s must be > 0 s, got {down_s}")
        self.faults.fc_down_until_s = self.t_s + down_s
        logger.info("t=%.2f s: flight controller reboots (%g s down)", self.t_s, down_s)

    def _fc_boot(self) -> None:
        mission = self.fc.mission[1:]
        self.fc = FlightController(self.fc.params, self.fc.config)
        if mission:
            self.fc.mission_load(mission)
        self._fc_boot_t_s = self.t_s
        self.faults.fc_down_until_s = None
        self._last_fix = None  # the new FC waits for its GPS's next report
        self.fc_reboots += 1
        if self.server is not None:
            self.server.rebooted(self.fc)
        self.fc.step(0.0)

    # ------------------------------------------------------------------ one step
    def step(self) -> None:
        """Advance the whole simulation by one physics step."""
        cfg = self.config
        t0 = self.t_s
        faults = self.faults
        if faults.fc_down_until_s is not None and t0 >= faults.fc_down_until_s:
            self._fc_boot()
        fc_up = faults.fc_down_until_s is None
        if self.server is not None:
            self.server.blackout = fc_up is False or t0 < faults.link_blackout_until_s
            self.server.poll(t0 - self._fc_boot_t_s)
        if fc_up:
            self.fc.step(t0 - self._fc_boot_t_s)
            port_pct, stbd_pct = self.fc.thrust_pct()
        else:  # the flight controller is rebooting: no PWM, the ESCs idle
            port_pct = stbd_pct = 0.0
        self.boat = boat_step(self.boat, port_pct, stbd_pct, cfg.boat, cfg.dt_s)
        self._step_count += 1
        self.t_s = self._step_count * cfg.dt_s
        if self.vessel_states:
            self._advance_vessels(t0, cfg.dt_s)
        self._scan_written = False
        self._sensors(self._step_count, self.t_s)
        if self.server is not None and fc_up:
            if self.vessel_states:
                self._send_ais(self.t_s)
            self.server.update(self.t_s - self._fc_boot_t_s, self._telemetry)
        if self._held_scan is not None and self.devices is not None:
            self.devices.publish_scan(*self._held_scan)
        self._held_scan = None
        if self.devices is not None:
            self.devices.poll()
        if self._log is not None and self._log_every.due(self._step_count):
            self._write_log()
            if self._vessel_log is not None:
                self._write_vessel_log()
        if cfg.lockstep and self._scan_written:
            self._lockstep_hold()

    # ------------------------------------------------------------------ vessels
    def world_at(self, t_s: float) -> World:
        """The scenario's world with the vessels' hulls where they are at ``t_s`` (the
        time of the vessels' current states; the same object until they move on)."""
        if self._fixed_world is not None:  # no vessels, or all on one course: hulls at constant velocity
            return self._fixed_world
        if self._world_t_s != t_s:
            base = self.scenario.world
            hulls = tuple(hull_polygon(v, s) for v, s in zip(self.scenario.vessels, self.vessel_states, strict=True))
            self._world = World(walls=base.walls, circles=base.circles, polygons=base.polygons + hulls)
            self._world_t_s = t_s
        return self._world

    def _advance_vessels(self, t0_s: float, dt_s: float) -> None:
        b = self.boat
        c, s = math.cos(b.heading_rad), math.sin(b.heading_rad)
        vn, ve = b.surge_m_s * c - b.sway_m_s * s, b.surge_m_s * s + b.sway_m_s * c
        own = OwnShip(b.north_m, b.east_m, math.degrees(math.atan2(ve, vn)) % 360.0, math.hypot(vn, ve))
        self.vessel_states = tuple(
            v.behaviour.advance(v, st, t0_s, dt_s, own)
            for v, st in zip(self.scenario.vessels, self.vessel_states, strict=True)
        )

    def _send_ais(self, t_s: float) -> None:
        """AIS_VESSEL of each vessel with AIS whose report is due (module docstring)."""
        if self.server is None or self._last_good_fix is None:
            return  # the flight controller forwards AIS once it runs with a fix
        for i, (v, st) in enumerate(zip(self.scenario.vessels, self.vessel_states, strict=True)):
            if not v.ais:
                continue
            due = self._ais_due_s[i]
            if due is not None and t_s + 1e-9 < due:
                continue
            period = v.ais_period_s or self.config.ais_period_s or ais_interval_s(st.speed_m_s)
            self._ais_due_s[i] = t_s + period if due is None else max(due + period, t_s)
            lat, lon = self.ned_to_geodetic(st.north_m, st.east_m)
            self.server.send_ais(ais_report(v, st, lat, lon))

    def _lockstep_hold(self) -> None:
        """Hold simulated time at this scan until a command answers it (module docstring).

        Before lockstep engages (no command yet, or none since a timeout) the hold only
        waits, briefly, for the LiDAR's reader to take the revolution, so that no backlog
        of old scans builds up in the pty while the companion starts.  Engaged, it waits
        for a command that comes once the revolution has been read (a command that comes
        while it is still unread answers an older scan).
        """
        server = self.server
        if server is None:
            return
        if not self._lockstep_engaged and server.drive_commands != self._lockstep_seen:
            self._lockstep_engaged = True
            logger.info("t=%.2f s: lockstep engaged (a command arrived)", self.t_s)
        if not self._lockstep_engaged:
            self._wait_lidar_read(_READ_WAIT_S)
            return
        self._lockstep_seen = server.drive_commands
        self.lockstep_holds += 1
        start = self._wall()
        deadline = start + self.config.lockstep_timeout_s
        while not self._stop.is_set():
            server.poll(self.t_s - self._fc_boot_t_s)
            if server.drive_commands != self._lockstep_seen:
                self._lockstep_seen = server.drive_commands
                if not self._lidar_unread():
                    self.lockstep_wait_s += self._wall() - start
                    return
            left = deadline - self._wall()
            if left <= 0.0:
                break
            server.wait_input(min(left, 0.05))
        self.lockstep_wait_s += self._wall() - start
        if self._stop.is_set():
            return
        self.lockstep_timeouts += 1
        self._lockstep_engaged = False
        text = f"lockstep: no command in {self.config.lockstep_timeout_s:g} s wall; running on"
        if not self._lockstep_warned:
            self._lockstep_warned = True
            logger.warning("t=%.2f s: %s", self.t_s, text)
            server.send_statustext(StatusText(MAV_SEVERITY_WARNING, text[:50]))
            server.flush()
        else:
            logger.info("t=%.2f s: %s", self.t_s, text)

    def _lidar_unread(self) -> int:
        """Bytes of LiDAR output not read yet (0 when nobody has the device open)."""
        return (self.devices.lidar_unread_bytes() or 0) if self.devices is not None else 0

    def _wait_lidar_read(self, timeout_s: float) -> None:
        deadline = self._wall() + timeout_s
        while self._lidar_unread() and self._wall() < deadline and not self._stop.is_set():
            self._sleep(0.0005)

    def _sensors(self, step: int, t_s: float) -> None:
        cfg = self.config
        b = self.boat
        roll, pitch = wave_attitude(t_s, cfg.waves)
        if self._gps_every.due(step):
            self._gps_fix(t_s)
        if self._imu_every.due(step):
            self._imu_state, reading = imu_measure(
                self._imu_state, cfg.imu_noise, 0.02, self._rng_imu, roll, pitch, b.heading_rad, b.yaw_rate_rad_s,
                b.surge_accel_m_s2, b.sway_accel_m_s2,
            )
            self._last_imu = reading
            self.fc.update_attitude(t_s - self._fc_boot_t_s, reading.heading_rad, reading.gyro_frd_rad_s[2])
            if self.devices is not None:
                self.devices.publish_imu(t_s, reading.roll_rad, reading.pitch_rad, reading.heading_rad,
                                         reading.gyro_frd_rad_s, reading.accel_frd_m_s2)
        if self.devices is not None and "lidar" in cfg.serial:
            out = _any_active(cfg.lidar_outages, t_s) or t_s < self.faults.lidar_silent_until_s
            if out != self._lidar_out:
                self._lidar_out = out
                self.devices.set_lidar_outage(out)
            if self._lidar_every.due(step):
                self._scans_pace = self.devices.lidar_wants_scan()
                if self._scans_pace:
                    angles, ranges = lidar_scan(self.world_at(t_s), t_s, b.north_m, b.east_m, b.heading_rad, self._lidar,
                                                self._rng_lidar, roll, pitch)
                    self.last_scan = (t_s, angles, ranges)
                    if cfg.lockstep:
                        self._held_scan = (t_s, angles, ranges)  # written after this instant's MAVLink
                    else:
                        self.devices.publish_scan(t_s, angles, ranges)
                    self._scan_written = True
                else:
                    lidar_skip_scan(self._lidar, self._rng_lidar)
        fix, imu = self._last_fix, self._last_imu
        if self.server is not None and fix is not None and imu is not None:
            vn, ve = self._vel_ne
            self._telemetry = Telemetry(
                t_s=t_s,
                lat_deg=fix.lat_deg,
                lon_deg=fix.lon_deg,
                alt_m=fix.alt_m,
                gps_fix_type=fix.fix_type,
                satellites=fix.satellites,
                hdop=_FIX_HDOP if fix.fix_type >= 3 else _NO_FIX_HDOP,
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

    def _gps_fix(self, t_s: float) -> None:
        """One GPS epoch: the error model always steps (the same draws in an outage)."""
        cfg = self.config
        b = self.boat
        self._gps_state, (err_n, err_e) = gps_error_step(self._gps_state, self.gps_noise, self.gps_noise.period_s, self._rng_gps)
        c, s = math.cos(b.heading_rad), math.sin(b.heading_rad)
        vn = b.surge_m_s * c - b.sway_m_s * s
        ve = b.surge_m_s * s + b.sway_m_s * c
        if t_s < self.faults.gps_jump_until_s:  # a multipath jump: every fix off by the same offset
            err_n += self.faults.gps_jump_ned_m[0]
            err_e += self.faults.gps_jump_ned_m[1]
        lat, lon = self.ned_to_geodetic(b.north_m + err_n, b.east_m + err_e)
        alt = self.scenario.home_alt_m
        outage = _any_active(cfg.gps_outages, t_s) or t_s < self.faults.gps_lost_until_s
        have_fix = t_s >= cfg.gps_fix_delay_s and not outage
        if have_fix:
            fix = GpsFix(lat, lon, alt, math.hypot(vn, ve), math.atan2(ve, vn), fix_type=3, satellites=_FIX_SATELLITES)
            self._last_good_fix = fix
            self._vel_ne = (vn, ve)
        else:
            # No fix: a receiver reports no velocity; the controller keeps the last fixed
            # position (before the first fix there is none, so the raw position stands in).
            held = self._last_good_fix
            lat0, lon0 = (held.lat_deg, held.lon_deg) if held is not None else (lat, lon)
            fix = GpsFix(lat0, lon0, alt, 0.0, 0.0, fix_type=1, satellites=_NO_FIX_SATELLITES)
            self._vel_ne = (0.0, 0.0)
        self._last_fix = fix
        self.fc.update_gps(t_s - self._fc_boot_t_s, fix)
        if self.devices is not None:
            self.devices.publish_gps(
                t_s, lat, lon, alt, fix.ground_speed_m_s, math.degrees(fix.course_rad) % 360.0, fix=have_fix,
                num_sats=fix.satellites, hdop=_FIX_HDOP if have_fix else _NO_FIX_HDOP,
            )

    def clearances_m(self) -> tuple[float, float]:
        """(hull clearance, distance from the boat's centre to the nearest obstacle), m."""
        b, world = self.boat, self.world_at(self.t_s)
        hull = hull_clearance_m(world, self.t_s, b.north_m, b.east_m, b.heading_rad, self.config.boat.length_m, self.config.boat.width_m)
        return hull, point_clearance_m(world, self.t_s, b.north_m, b.east_m)

    def _write_vessel_log(self) -> None:
        for v, st in zip(self.scenario.vessels, self.vessel_states, strict=True):
            self._vessel_log.writerow((f"{self.t_s:.3f}", v.name, f"{st.north_m:.4f}", f"{st.east_m:.4f}",
                                       f"{st.course_deg:.3f}", f"{st.speed_m_s:.4f}"))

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
    def run(self, observe: Callable[[Simulation], None] | None = None) -> SimSummary:
        """Step until ``duration_s`` of simulated time or :meth:`request_stop`.

        ``observe``, when given, is called with the simulation every 0.1 s of simulated
        time (the LiDAR's rate); it must be quick, since the pace waits on it
        (:mod:`experiments.truth_view` hands its values to a thread).
        """
        cfg = self.config
        end_step = None if cfg.duration_s is None else round(cfg.duration_s / cfg.dt_s)
        wall0 = self._wall()
        ref_wall, ref_t = wall0, self.t_s
        steps0 = self._step_count
        lag_warned = False
        speedup = self._pace()
        while not self._stop.is_set():
            if end_step is not None and self._step_count >= end_step:
                break
            self.step()
            if observe is not None and self._lidar_every.due(self._step_count):
                observe(self)
            if self._pace() != speedup:  # lockstep engaged or let go: a new reference
                speedup = self._pace()
                ref_wall, ref_t = self._wall(), self.t_s
            if speedup > 0:
                target = ref_wall + (self.t_s - ref_t) / speedup
                ahead = target - self._wall()
                if ahead > 0:
                    self._sleep(ahead)
                elif ahead < -_MAX_LAG_S:
                    if not lag_warned:
                        logger.warning("simulation cannot keep up with speedup %g; running as fast as it can", speedup)
                        lag_warned = True
                    ref_wall, ref_t = self._wall(), self.t_s
        return SimSummary(self.t_s, self._wall() - wall0, self._step_count - steps0)

    def _pace(self) -> float:
        """The speedup to keep now: ``start_speedup`` until the first command (when set);
        then ``speedup``, but in lockstep, until a command engages it, at most
        ``lockstep_idle_speedup``, and so too while engaged but the LiDAR writes no
        revolutions (silent, failed, unread): nothing holds time for the companion then,
        and at full speed a pause of its process would be many times as long on the
        flight controller's clock as on the water."""
        cfg = self.config
        if cfg.start_speedup is not None and (self.server is None or self.server.drive_commands == 0):
            return cfg.start_speedup
        if not cfg.lockstep or (self._lockstep_engaged and self._scans_pace):
            return cfg.speedup
        idle = cfg.lockstep_idle_speedup
        return idle if cfg.speedup == 0 else min(cfg.speedup, idle)
