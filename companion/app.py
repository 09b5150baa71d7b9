"""The companion's one loop: read the adapters, step the cores, write the adapters.

::

    flight controller (MAVLink) ──► heartbeat, attitude, GPS, IMU, RC ──┐
    serial LiDAR / GPS / IMU (threads) ─────────────────────────────────┤
                                                                        ▼
        estimation (LPF + EKF) → planner (zones) → autopilot_step (PID, mixer)
                                                                        │
    flight controller ◄── RC overrides / DO_SET_SERVO, STATUSTEXT, ◄────┘
                          NAMED_VALUE_FLOAT, OBSTACLE_DISTANCE, heartbeat

The loop is paced by the data: one step per new LiDAR scan, or per new ATTITUDE when there
is no LiDAR (and also while the LiDAR is silent, so its failsafe acts).  All the cores'
times are the flight controller's clock (``time_boot_ms``), so the loop runs as fast as a
``--speedup`` SITL feeds it.  The timers of the loop (the flight controller's heartbeat
timeout, the command resend and its staleness, the companion's own heartbeat) run on the
flight controller's clock and on the host's monotonic clock both, whichever expires
first (:class:`companion.io.clocks.DualClockTimer`): the host clock alone would stretch
them in simulated time by the speedup, and the flight controller's clock alone stops
when its messages stop.  Otherwise the host clock only measures latency.

Each step's inputs are built from the newest samples (:class:`companion.sensor_state.SensorState`)
by :func:`companion.sensor_state.autopilot_inputs`, the same function the in-process
harness uses.  The commands, their resend and the release are
:class:`companion.io.actuator.Actuator`'s; the words to the ground station and the logs
:class:`companion.io.telemetry.Telemetry`'s.

Each step's command is the answer to its scan: a lockstep SITL (``boat-sitl --lockstep``)
holds simulated time after a scan until that command arrives.  A resend of the last
command therefore waits while steps keep their pace (until two step intervals have passed
on the flight controller's clock), so that it never stands in for the next step's answer.
"""
from __future__ import annotations

import gc
import logging
import math
import os
import threading
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from companion.autopilot import AutopilotOutput, AutopilotState, autopilot_step
from companion.control.actuation import ActuationCommand, ActuationParams, actuation_command, neutral_command
from companion.control.engagement import EngageInputs, Engagement, engagement_event, evaluate_engagement, mode_name
from companion.frames import LocalNedFrame
from companion.io.actuator import Actuator
from companion.io.clocks import DualClockTimer, FcClock
from companion.io.fc_session import NEEDED_HZ, FcSession, StartupError
from companion.io.mavlink_codec import (
    decode_ais_vessel,
    decode_attitude,
    decode_gps_raw_int,
    decode_mission_current,
    decode_scaled_imu,
)
from companion.io.mavlink_link import CommandError, FcLink
from companion.io.mission_io import GeoMission, MissionFileError, download_mission, mission_in_frame
from companion.io.param_server import ParamServer
from companion.io.sd_notify import Notifier
from companion.io.sensor_threads import LidarThread, NmeaGpsThread, Waker, WitImuThread
from companion.io.telemetry import Telemetry, contact_callsign, encounter_texts
from companion.params import CompanionParams
from companion.perception.ais_tracks import (AisPlan, AisReport, AisTrackSet, ContactTable, Threat, contacts_step,
                                            most_dangerous)
from companion.planning.guidance import Mission, MissionProgress
from companion.planning.zones import ScanPlan
from companion.sensor_intake import MAX_FIX_FROM_HOME_M, SensorIntake
from companion.sensor_state import SensorState, autopilot_inputs, position_ned_m
from companion.types import FailsafeParams

mavlink = mavutil.mavlink
logger = logging.getLogger(__name__)

MAX_MESSAGES_PER_PASS = 200  # then the loop looks at its sensors and the clock again
ENGAGE_PERIOD_S = 0.02  # engagement is evaluated at most this often (and on every autopilot heartbeat that changes it)
STOPPED_M_S = 0.2  # --exit-when-done: the boat counts as stopped below this speed
BRAKE_TIMEOUT_S = 10.0  # ... or this long after the mission completed
#: Test hook: the loop stops for good this many host seconds after it started (a hung
#: loop, for the systemd watchdog's test; docs/companion.md, "Starting at boot").
HANG_HOOK_ENV = "COMPANION_TEST_HANG_LOOP_AFTER_S"


def _waypoints(n: int) -> str:
    return f"{n} waypoint" + ("" if n == 1 else "s")


@dataclass
class RunOptions:
    fc_url: str
    params: CompanionParams
    params_path: Path | None = None
    lidar: str | None = None  # device path, or None for no LiDAR
    gps: str | None = None  # serial NMEA GPS instead of the flight controller's GPS
    imu: str | None = None  # serial AHRS instead of the flight controller's attitude
    mission: GeoMission | None = None  # from a file; None: download from the flight controller
    log_dir: Path | None = None
    signing_key: bytes | None = None
    exit_when_done: bool = False
    max_runtime_s: float | None = None  # wall seconds
    connect_timeout_s: float = 30.0
    view: tuple[str, int] | None = None  # --view HOST:PORT: serve the live view (companion.view)
    view_token: str | None = None
    gcs_sysid: int | str | None = None  # --gcs-sysid: who may set parameters (N, "fc", or None: anyone)


@dataclass
class LoopStats:
    steps: int = 0
    commands_sent: int = 0
    latencies_ms: array[float] = field(default_factory=lambda: array("d"))  # 8 bytes a step (a float object is 32)
    arrived: list[int] = field(default_factory=list)  # items reached, as seq - 1 (0: the first after home)
    mission_complete: bool = False
    statustexts: list[str] = field(default_factory=list)


class Companion:
    """The running companion.  ``run()`` blocks until stopped, done or out of time."""

    def __init__(self, options: RunOptions) -> None:
        self.opt = options
        self.params = options.params
        self.stats = LoopStats()
        self.stop_event = threading.Event()
        self.actuator = Actuator(lambda: self.actuation, on_other=self._on_message)
        self.telemetry = Telemetry(self.stats.statustexts)
        self.fc = FcSession(self._say, self._on_message)
        self.rc_channels: list[int] = []
        self.ap_state = AutopilotState()
        # the newest samples and the estimators, fed by the handlers below; each sample also
        # goes to the replay log (companion.io.replay_log) once the logs are open
        self.intake = SensorIntake(self.params.gps_filter.alpha, self.telemetry.log_input)
        self._reset_estimates(first=True)
        self.threads: list[Any] = []
        self.wake = Waker()
        self.lidar_thread: LidarThread | None = None
        self.gps_thread: NmeaGpsThread | None = None
        self.imu_thread: WitImuThread | None = None
        self.geo_mission: GeoMission | None = options.mission
        self.mission: Mission | None = None
        self.param_server: ParamServer | None = None
        self.engagement: Engagement | None = None
        self.engage_checked = DualClockTimer()
        self.done_t_s = 0.0  # flight-controller time the mission was completed
        self.done_speed_m_s: float | None = None
        self.mission_signature: tuple[int, int] | None = None  # (mission_id, total) of MISSION_CURRENT
        self.current_seq: int | None = None  # the item last set current on the FC
        self.last_seq = 0  # the mission's last item number, for "Waypoint k of N reached"
        self._remission = False
        self._running = False  # the loop has started (engagement is evaluated from then on)
        self._actuation: ActuationParams | None = None
        self._failsafe: FailsafeParams | None = None
        self._warned: set[str] = set()
        self.view: Any = None  # companion.view.server.ViewServer with --view
        self.notifier = Notifier()  # systemd's READY / WATCHDOG / STATUS (companion.io.sd_notify)

    @property
    def link(self) -> FcLink | None:
        """The flight controller's link (the session's, shared by the actuator and the telemetry)."""
        return self.fc.link

    @link.setter
    def link(self, link: FcLink | None) -> None:
        self.fc.link = self.actuator.link = self.telemetry.link = link

    @property
    def clock(self) -> FcClock:
        """The flight controller's clock."""
        return self.fc.clock

    @property
    def hb(self) -> Any:
        """The autopilot's newest heartbeat (None: none yet)."""
        return self.fc.hb

    @property
    def gcs_sysid(self) -> int:
        """The system id RC overrides go out as (the flight controller's MAV_GCS_SYSID)."""
        return self.actuator.gcs_sysid

    @property
    def tlog_path(self) -> Path | None:
        return self.telemetry.tlog_path

    @property
    def csv_path(self) -> Path | None:
        return self.telemetry.csv_path

    # -- state -----------------------------------------------------------------------
    def _reset_estimates(self, first: bool = False) -> None:
        """Forget everything estimated from the flight controller's data.

        At start and when the flight controller restarts (its clock went back): the
        filters, the newest samples, the PID's memory and the stamps of the sensors
        (they are on the old clock).  The progress through the mission is kept.
        """
        # The newest samples, from which each step's inputs are built (companion.sensor_state).
        if not first:
            self.intake.reset(self.params.gps_filter.alpha)
        self.att_new = False
        self.att_arrival = 0.0  # host monotonic time of the newest attitude (latency without a LiDAR)
        self.plan: ScanPlan | None = None
        self.scan_arrival: float | None = None
        self.scan_host_s: float | None = None  # host clock when the newest scan was taken, until it is logged
        self.ap_state = AutopilotState(progress=self.ap_state.progress)
        self.last_out: AutopilotOutput | None = None
        # Vessels heard on AIS, the numbered contacts a ground station sees, and the
        # AIS-only ones the planner sweeps (companion.perception.ais_tracks).
        self.ais = AisTrackSet()
        self.contacts = ContactTable()
        self.ais_planned = AisPlan()
        self.threat: Threat | None = None
        self.contact_mmsi: dict[int, int] = {}  # the MMSI each contact number was last fused with

    @property
    def sensors(self) -> SensorState:
        """The newest samples (companion.sensor_intake)."""
        return self.intake.sensors

    @property
    def frame(self) -> LocalNedFrame | None:
        return self.intake.frame

    @property
    def fix_lat_lon_deg(self) -> tuple[float, float] | None:
        return self.intake.fix_lat_lon_deg

    @property
    def accel_frd(self) -> tuple[float, float] | None:
        return self.intake.accel_frd

    @property
    def kf(self) -> Any:
        """The navigation filter (companion.estimation.kf.NavFilter)."""
        return self.intake.kf

    @property
    def heading_deg(self) -> float | None:
        """The newest heading, [0, 360) deg clockwise from north."""
        return self.sensors.heading_deg

    @property
    def yaw_rate_deg_s(self) -> float | None:
        rate = self.sensors.yaw_rate_rad_s
        return None if rate is None else math.degrees(rate)

    @property
    def speed_m_s(self) -> float | None:
        """The speed over ground the GPS reported last."""
        return self.sensors.gps_speed_m_s

    @property
    def pos_raw(self) -> tuple[float, float] | None:
        return self.sensors.pos_raw_ned_m

    @property
    def pos_lpf(self) -> tuple[float, float] | None:
        return self.sensors.pos_lpf_ned_m

    @property
    def actuation(self) -> ActuationParams:
        """The actuation parameters, with the PWM ranges read from the flight controller.

        Built once and kept until the parameters or the ranges change (the loop asks
        for it on every pass).
        """
        if self._actuation is None:
            act = self.params.actuation.params
            if self.fc.fc_ranges:
                def fc(ch: Any) -> Any:
                    values = self.fc.fc_ranges.get(ch.channel)
                    return ch if values is None else replace(ch, **values)

                if act.method == "rc-mixed":
                    act = replace(act, steering=fc(act.steering), throttle=fc(act.throttle))
                else:
                    act = replace(act, port=fc(act.port), stbd=fc(act.stbd))
            self._actuation = act
        return self._actuation

    @property
    def failsafe(self) -> FailsafeParams:
        if self._failsafe is None:
            self._failsafe = replace(self.params.failsafe, use_lidar=self.opt.lidar is not None)
        return self._failsafe

    def set_params(self, new: CompanionParams) -> None:
        """Apply parameters live (from the ground station)."""
        old = self.params
        self.params = new
        self._actuation = self._failsafe = None
        self.telemetry.log_params(new)
        if new.gps_filter.alpha != old.gps_filter.alpha:
            self.intake.set_alpha(new.gps_filter.alpha)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            logger.warning("%s", text)

    # -- start-up --------------------------------------------------------------------------
    def _say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """A log line and a STATUSTEXT (companion.io.telemetry)."""
        self.telemetry.say(text, severity)

    def _open_logs(self) -> None:
        if self.opt.log_dir is None:
            return
        try:
            self.telemetry.open_logs(self.opt.log_dir, scans=self.opt.lidar is not None, params=self.params)
        except OSError as exc:
            raise StartupError(f"cannot write logs to {self.opt.log_dir}: {exc.strerror or exc}") from None

    def connect(self) -> None:
        self._open_logs()
        if self.opt.view is not None:  # the live view, in its own thread (aiohttp is imported only here)
            from companion.view.server import ViewError, ViewServer
            try:
                self.view = ViewServer(self.opt.view[0], self.opt.view[1], self.opt.view_token)
                self.view.start()
            except ViewError as exc:
                self.view = None
                raise StartupError(str(exc)) from None
        hb = self.fc.open(self.opt.fc_url, self.tlog_path, self.opt.signing_key, self.opt.connect_timeout_s,
                          self.stop_event.is_set, time.monotonic(), time.monotonic)
        self.link = self.fc.link
        assert self.link is not None
        self._on_message(hb)
        self.link.heartbeat()
        logger.info("flight controller: system %d, %s", self.link.fc_sysid, mode_name(self.hb.custom_mode if self.hb else None))
        self._read_fc_params()
        self._request_streams()
        self.param_server = ParamServer(self.link, lambda: self.params, self.set_params, self.opt.params_path,
                                        set_from=self._param_setter_sysid)
        self._load_mission()
        self._start_threads()
        self._announce()

    def _param_setter_sysid(self) -> int | None:
        """The one system id whose PARAM_SET is taken (``--gcs-sysid``), or None for any."""
        who = self.opt.gcs_sysid
        if who == "fc":
            return self.fc.gcs_sysid  # the flight controller's MAV_GCS_SYSID, read at connect
        return who if isinstance(who, int) else None

    def _read_fc_params(self) -> None:
        self.fc.read_params(self.params.actuation.params)
        self.actuator.gcs_sysid = self.fc.gcs_sysid
        self._actuation = None

    def _read_pwm_ranges(self, read: Callable[[str], float | None] | None = None) -> None:
        """The PWM ranges from the flight controller (``read(name)``: from elsewhere, e.g. a log)."""
        self.fc.read_pwm_ranges(self.params.actuation.params, read)
        self._actuation = None

    def _request_streams(self) -> None:
        self.fc.request_streams()

    def _needed_hz(self) -> dict[str, float]:
        """The streams the loop reads from the flight controller, and how fast it needs them."""
        needed = dict(NEEDED_HZ)
        if self.opt.imu is not None:
            needed.pop("ATTITUDE")
            needed.pop("SCALED_IMU")
        if self.opt.gps is not None:
            needed.pop("GPS_RAW_INT")
        return needed

    def _check_rates(self) -> None:
        """Once the first window has passed: say which streams arrive slower than needed."""
        self.fc.check_rates(self._needed_hz())

    def _load_mission(self) -> None:
        assert self.link is not None
        if self.opt.mission is not None:
            self._set_mission(self.opt.mission)
            return
        try:
            geo = download_mission(self.link, on_other=self._on_message)
        except MissionFileError as exc:  # the flight controller holds no usable mission (yet)
            self._no_mission(str(exc))
            return
        except (IOError, ValueError) as exc:
            raise StartupError(f"no mission: {exc}; upload one from the ground station or pass --mission FILE") from None
        logger.info("downloaded a mission of %d waypoints", len(geo.waypoints))
        self._set_mission(geo)

    def _no_mission(self, reason: str) -> None:
        if self.actuator.last_cmd is not None:
            self.release("no mission")  # the mission it was driving is gone
        self.geo_mission = None
        self.mission = None
        logger.info("no usable mission on the flight controller: %s", reason)
        self._say("No mission on the FC: waiting for an upload", mavlink.MAV_SEVERITY_WARNING)

    def _redownload_mission(self, why: str) -> None:
        """Download the flight controller's mission again (it changed, or the FC restarted)."""
        assert self.link is not None
        self._say(why)
        try:
            geo = download_mission(self.link, on_other=self._on_message)
        except MissionFileError as exc:
            self._no_mission(str(exc))
            return
        except (IOError, ValueError) as exc:
            self._say(f"Mission download failed: {exc}"[:50], mavlink.MAV_SEVERITY_WARNING)
            return
        kept = self._set_mission(geo)
        self._say(f"New mission: {_waypoints(len(geo.waypoints))}" if not kept else
                  f"Same mission: {_waypoints(len(geo.waypoints))}, progress kept")

    def _set_mission(self, geo: GeoMission) -> bool:
        """Take a mission; True when it is the one already followed (its progress is kept).

        The same plan is the same items at the same places, wherever home is: a flight
        controller that rebooted mid-mission sets home afresh where the boat is, and the
        boat carries on with the item it was running (the local frame moves to the new
        home, and a home moved by DO_SET_HOME with it)."""
        previous, old_frame = self.geo_mission, self.frame
        self.geo_mission = geo
        home = geo.home if geo.home is not None else geo.waypoints[0]
        self.telemetry.log_mission(geo)
        frame = self.frame
        if frame is None or (geo.home is not None and (frame.origin_lat_deg, frame.origin_lon_deg) != (home.lat_deg, home.lon_deg)):
            frame = LocalNedFrame(home.lat_deg, home.lon_deg, self.params.guidance.projection)  # type: ignore[arg-type]
            self.intake.set_frame(frame)
        mission = mission_in_frame(geo, frame.to_ned)
        # MISSION_CURRENT of this plan will carry (its id, items after home): the reference
        # for noticing the next upload (None: take the next MISSION_CURRENT as it).
        self.mission_signature = (geo.mission_id, max(geo.item_count - 1, 0)) if geo.mission_id else None
        same = self.mission is not None and (self.mission == mission or (
            previous is not None and previous.waypoints == geo.waypoints and previous.items == geo.items
            and len(self.mission.steps) == len(mission.steps)))
        if same and old_frame is not None and old_frame is not self.frame:
            moved = self.ap_state.progress.home_ned_m
            if moved is not None and self.frame is not None:  # a DO_SET_HOME's home, in the new frame
                lat, lon = old_frame.to_geodetic(*moved)
                n, e = self.frame.to_ned(lat, lon)
                self.ap_state = replace(self.ap_state, progress=replace(self.ap_state.progress,
                                                                        home_ned_m=(float(n), float(e))))
        self.mission = mission
        if not same:
            self.ap_state = replace(self.ap_state, progress=type(self.ap_state.progress)())
            self.stats.mission_complete = False
            self.current_seq = None
            for text in geo.skipped:  # once per mission taken
                self._say(text, mavlink.MAV_SEVERITY_NOTICE)
        self.last_seq = max([s.seq for s in mission.steps] + [geo.item_count - 1])
        return same

    def _report_progress(self, before: MissionProgress, out: AutopilotOutput) -> None:
        """STATUSTEXTs for the items reached and holds ended; the current item to the FC.

        The flight controller is told the item the boat runs (MAV_CMD_DO_SET_MISSION_CURRENT)
        when its mission is the one run, so that the ground station highlights it; this
        changes MISSION_CURRENT's ``seq`` only, not its ``mission_id`` or ``total``, so it
        is not taken for an upload.
        """
        assert self.mission is not None
        steps = self.mission.steps
        after = self.ap_state.progress
        if out.arrived_at is not None:
            step = steps[out.arrived_at]
            self.stats.arrived.append(step.seq - 1)
            if step.kind == "rtl":
                self._say("Home reached")
            elif step.kind == "loiter_time":
                self._say(f"Holding at {step.seq} for {step.hold_s:.0f} s")
            elif step.kind == "loiter_unlim":
                self._say(f"Holding at {step.seq} until the mission changes")
            else:
                self._say(f"Waypoint {step.seq} of {self.last_seq} reached")
        if before.hold_since_s is not None and (after.index != before.index or after.complete):
            self._say(f"Hold at {steps[before.index].seq} done")
        seq = None if after.complete else steps[after.index].seq
        if seq is not None and seq != self.current_seq and self.opt.mission is None and self.link is not None:
            try:
                self.link.set_mission_current(seq)
            except OSError:
                return
            self.current_seq = seq

    def _start_threads(self) -> None:
        if self.opt.lidar is not None:
            self.lidar_thread = LidarThread(self.opt.lidar, waker=self.wake)
        if self.opt.gps:
            self.gps_thread = NmeaGpsThread(self.opt.gps, waker=self.wake)
        if self.opt.imu:
            self.imu_thread = WitImuThread(self.opt.imu, waker=self.wake)
        for t in (self.lidar_thread, self.gps_thread, self.imu_thread):
            if t is not None:
                t.start()
                self.threads.append(t)

    def _announce(self) -> None:
        n = len(self.mission.waypoints) if self.mission else 0
        self._say(f"Companion ready: {_waypoints(n)}, {self.actuation.method}")
        if self.opt.lidar is None:
            self._say("No LiDAR: waypoints only, NOTHING IS AVOIDED", mavlink.MAV_SEVERITY_WARNING)
        if self.actuation.method == "servo":
            self._say("servo mode: a crash leaves the last thrust on", mavlink.MAV_SEVERITY_WARNING)
            try:
                self.actuator.send_servo(neutral_command(self.actuation), wait_ack=True)
                self.actuator.servo_ready = True
            except CommandError as exc:
                raise StartupError(f"the flight controller refused DO_SET_SERVO ({exc}); servo actuation needs "
                                   f"SERVO{self.actuation.port.channel}_FUNCTION and SERVO{self.actuation.stbd.channel}_FUNCTION "
                                   "set to 0 (disabled), 1 (passthrough) or RCINn") from None

    # -- messages ---------------------------------------------------------------------------------
    def _on_message(self, msg: Any) -> None:
        """Take one message from the flight controller's link (never raises on its content)."""
        self.notifier.watchdog(time.monotonic())  # also while the loop's thread waits for an answer
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
            return
        self.fc.observe_rate(msg, kind)
        try:
            self._handle(msg, kind)
        except (ValueError, TypeError, AttributeError, OverflowError) as exc:
            # a message that decodes but carries nonsense (or a filter that refuses it)
            self._warn_once(f"bad:{kind}", f"ignored a {kind} the companion cannot use: {exc}")

    def _handle(self, msg: Any, kind: str) -> None:
        src_is_fc = self.fc.src_is_fc(msg)
        if src_is_fc and self.fc.take_time(msg):
            self._say("Flight controller restarted: estimates reset", mavlink.MAV_SEVERITY_WARNING)
            self._reset_estimates()
        if self.param_server is not None and self.param_server.handle(msg):
            return
        if not src_is_fc:
            return
        if kind == "HEARTBEAT":
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return  # a peripheral on the autopilot's component id, not the autopilot
            changed = self.fc.take_heartbeat(msg, time.monotonic())
            self.engage_checked.clear()  # re-evaluate engagement at the next pass
            if self._running and changed:
                # The pilot or the GCS changed mode or arming: act now, not after the rest of a
                # backlog of messages or a mission download that is reading them.
                self._update_engagement()
        elif kind == "ATTITUDE" and self.opt.imu is None:
            att = decode_attitude(msg)
            if att is None:
                return
            self.intake.on_attitude(att.t_s, att.heading_rad, att.yaw_rate_rad_s, att.roll_rad, att.pitch_rad)
            self.att_new = True
            self.att_arrival = time.monotonic()
        elif kind == "SCALED_IMU" and self.opt.imu is None:
            imu = decode_scaled_imu(msg)
            if imu is None:
                return
            self.intake.on_accel(imu.t_s, imu.accel_frd_m_s2[0], imu.accel_frd_m_s2[1])
        elif kind == "GPS_RAW_INT" and self.opt.gps is None:
            t = self.clock.t_s
            if t is not None:
                fix = decode_gps_raw_int(msg, t)
                if fix is not None and fix.has_fix:
                    self.intake.on_fix(t, fix.lat_deg, fix.lon_deg, fix.speed_m_s)
        elif kind == "AIS_VESSEL":
            self._on_ais(msg)
        elif kind == "RC_CHANNELS":
            self.rc_channels = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
        elif kind == "MISSION_CURRENT":
            self._check_mission_change(msg)
        elif kind == "STATUSTEXT":
            logger.info("flight controller: %s", msg.text)
        elif kind == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_DO_SET_SERVO and msg.result != mavlink.MAV_RESULT_ACCEPTED:
            self._warn_once("servo-refused", f"DO_SET_SERVO refused by the flight controller (result {msg.result})")

    def _on_ais(self, msg: Any) -> None:
        """A vessel's AIS report, relayed by the flight controller: into the AIS tracks."""
        t = self.clock.t_s
        if t is None or self.frame is None or not self.params.ais.enabled:
            return
        sample = decode_ais_vessel(msg)
        if sample is None:
            return
        n, e = self.frame.to_ned(sample.lat_deg, sample.lon_deg)
        n, e = float(n), float(e)
        if not (math.isfinite(n) and math.isfinite(e)) or math.hypot(n, e) > MAX_FIX_FROM_HOME_M:
            return
        vn = ve = None
        if sample.sog_m_s is not None:
            course = sample.cog_deg if sample.cog_deg is not None else sample.heading_deg
            if course is not None or sample.sog_m_s == 0.0:
                c = math.radians(course or 0.0)
                vn, ve = sample.sog_m_s * math.cos(c), sample.sog_m_s * math.sin(c)
        self.ais = self.ais.update(AisReport(sample.mmsi, t - sample.age_s, n, e, vn, ve, sample.length_m,
                                             sample.beam_m, sample.name, sample.callsign))
        self._update_contacts(t)

    def _update_contacts(self, t_s: float) -> None:
        """The contacts at ``t_s`` from the LiDAR's and the AIS tracks; a confirmation is said
        (STATUSTEXT with its flight-controller time) and sent to the ground station at once."""
        p = self.params.ais
        if not p.enabled:
            return
        self.contacts, self.ais, self.ais_planned, new = contacts_step(self.contacts, self.ais, t_s,
                                                                        self.ap_state.tracks, self.params.tracking, p)
        kf = self.estimate()
        pos = self.position()
        self.threat = None
        if pos is not None:  # the boat's velocity from its filter (at rest until it has one)
            vn, ve = (kf.vel_north_m_s, kf.vel_east_m_s) if kf is not None else (0.0, 0.0)
            self.threat = most_dangerous(self.contacts.contacts, pos[0], pos[1], vn, ve, p)
        self.telemetry.log_contacts(t_s, self.contacts.contacts)
        for c in new:
            what = f"AIS {c.mmsi}" if c.mmsi is not None else "LiDAR"
            self._say(f"{contact_callsign(c.contact_id)} confirmed t={t_s:.2f} s {what}"[:50])
        for c in self.contacts.contacts:  # a LiDAR contact now heard on AIS too: which vessel it is
            if c.mmsi is not None and self.contact_mmsi.get(c.contact_id) != c.mmsi and c not in new:
                self._say(f"{contact_callsign(c.contact_id)} fused t={t_s:.2f} s AIS {c.mmsi}"[:50])
            if c.mmsi is not None:
                self.contact_mmsi[c.contact_id] = c.mmsi
        if new and self.frame is not None:
            self.telemetry.send_contacts(new, self.frame.to_geodetic, t_s)

    def _check_mission_change(self, msg: Any) -> None:
        """A new upload shows in MISSION_CURRENT: its ``mission_id`` (MAVLink 2 extension) or its ``total``.

        The reference is the plan's id from the last download (MISSION_COUNT.opaque_id), or
        the first MISSION_CURRENT after it.  Ids are compared when both sides have one;
        otherwise only the number of items can tell (a same-length upload then goes unseen).
        Any change, including from "no mission" to one, means a new mission.
        """
        mc = decode_mission_current(msg)
        seen = (mc.mission_id, mc.total or 0)
        ref = self.mission_signature
        self.mission_signature = seen
        if ref is None:
            return
        changed = seen != ref if (mc.mission_id and ref[0]) else seen[1] != ref[1]
        if changed and self.opt.mission is None:
            self._remission = True

    def _drain_sensor_threads(self) -> bool:
        new_scan = False
        t = self.clock.t_s
        if self.lidar_thread is not None and t is not None:
            item = self.lidar_thread.newest()
            if item is not None:
                self.scan_arrival = item.arrival_s
                self.take_scan(t, item.angles_ccw_deg, item.ranges_m)
                self.scan_host_s = time.time()
                new_scan = True
        if self.gps_thread is not None and t is not None:
            for _, fix in self.gps_thread.drain():
                if fix.fix_valid and fix.lat_deg is not None and fix.lon_deg is not None:
                    self.intake.on_fix(t, fix.lat_deg, fix.lon_deg, fix.speed_m_s)
        if self.imu_thread is not None and t is not None:
            for arrival, sample in self.imu_thread.drain():
                if not math.isfinite(sample.heading_rad):
                    continue
                gyro = sample.gyro_frd_rad_s
                self.intake.on_ahrs(t, sample.heading_rad, sample.roll_rad, sample.pitch_rad,
                                    None if gyro is None else gyro[2])
                self.att_new = True
                self.att_arrival = arrival
        return new_scan

    def take_scan(self, t_s: float, angles_ccw_deg: Any, ranges_m: Any) -> None:
        """A new LiDAR scan, taken at flight-controller time ``t_s``."""
        # the attitude when its beams were measured, not when it was read (tilt.py)
        self.intake.take_scan(t_s, angles_ccw_deg, ranges_m, self.params.lidar_tilt.scan_delay_s)

    # -- the loop ------------------------------------------------------------------------------------
    def estimate(self) -> Any:
        """The navigation filter's estimate now (None while it has none)."""
        return self.intake.estimate()

    def position(self) -> tuple[float, float] | None:
        """The position the autopilot steers by (companion.sensor_state.position_ned_m)."""
        return position_ned_m(self.sensors, self.estimate(), self.params.estimation.position_source)

    def step(self, arrival_s: float) -> None:
        """One autopilot step at the flight controller's newest time.

        ``arrival_s`` is the host's monotonic time at which the newest sensor message
        that triggered the step came in; latency runs from there to the command out.
        """
        t = self.clock.t_s
        if t is None or self.sensors.heading_rad is None or self.mission is None:
            return
        host_s = time.time()  # for the log: the .tlog's clock, which places the step among the messages
        kf = self.estimate()
        inputs = autopilot_inputs(t, self.sensors, kf, self.params.estimation.position_source, self.ais_planned)
        if inputs is None:
            return
        before = self.ap_state.progress
        self.ap_state, out = autopilot_step(self.ap_state, inputs, self.mission, self.params, self.failsafe)
        engaged = self.engagement is not None and self.engagement.engaged
        latency = None
        pwm = None
        if engaged:
            cmd = actuation_command(out.thrust, self.actuation)
            self._send_command(cmd)
            pwm = cmd.pwm_us
            latency = (time.monotonic() - arrival_s) * 1000.0
            self.stats.latencies_ms.append(latency)
            self.actuator.step_made(t, time.monotonic())
        # Everything below is for people and logs: after the command is out.
        if out.plan is not None:
            self.plan = out.plan
        self._update_contacts(t)
        prev_mode = self.last_out.mode if self.last_out is not None else None
        prev_encounters = self.last_out.encounters if self.last_out is not None else ()
        self.last_out = out
        self.stats.steps += 1
        self._report_progress(before, out)
        if out.mode != prev_mode:
            self._say_mode(out.mode, prev_mode)
        if out.encounters or prev_encounters:
            for text in encounter_texts(prev_encounters, out.encounters):
                self._say(text)
        if out.mode == "done":
            if not self.stats.mission_complete:
                self.done_t_s = t
            self.stats.mission_complete = True
            self.done_speed_m_s = inputs.speed_m_s
        self.telemetry.log_step(inputs, out, engaged, latency, kf, host_s, self.plan, self.fix_lat_lon_deg,
                                self.pos_raw, self.pos_lpf, pwm)
        if self.view is not None:  # the newest values into the view's slot; it builds and sends them
            boat = self.params.boat
            self.view.publish(t_s=t, out=out, north_m=inputs.north_m, east_m=inputs.east_m,
                              heading_deg=inputs.heading_deg, scan=inputs.scan, mission=self.mission,
                              tracks=self.ap_state.tracks, tracking=self.params.tracking, engagement=self.engagement,
                              latency_ms=latency, speed_m_s=inputs.speed_m_s,
                              detection_range_m=self.params.safety_zone.detection_range_m,
                              boat_length_m=boat.length_m, boat_width_m=boat.width_m)

    def _stopped_after_mission(self) -> bool:
        """Mission complete and the boat braked to a stop (or gave up braking after a while)."""
        if not self.stats.mission_complete:
            return False
        engaged = self.engagement is not None and self.engagement.engaged
        t = self.clock.t_s or 0.0
        return (not engaged or self.done_speed_m_s is None or self.done_speed_m_s <= STOPPED_M_S
                or t - self.done_t_s >= BRAKE_TIMEOUT_S)

    def _say_mode(self, mode: str, prev_mode: str | None) -> None:
        warn = mavlink.MAV_SEVERITY_WARNING
        if mode == "lidar-stale":
            if self.sensors.scan_t_s is None:
                self._say("Waiting for the LiDAR: no forward thrust", warn)
            else:
                self._say("LiDAR silent: no forward thrust", warn)
        elif mode == "no-gps":
            self._say("No GPS fix: stopped", warn)
        elif mode == "blocked":
            self._say("Boxed in: no safety zone, stopped", warn)
        elif mode == "done":
            self._say("Mission complete: stopped")
        elif mode == "back-out":
            self._say("No room ahead: backing out", warn)
        elif prev_mode in ("no-gps", "lidar-stale", "blocked", "back-out"):
            self._say(f"Resumed: {mode}")

    def _send_command(self, cmd: ActuationCommand) -> None:
        self.actuator.send(cmd, time.monotonic(), self.clock.t_s)
        self.stats.commands_sent = self.actuator.commands_sent

    def release(self, reason: str = "", confirm: bool = False) -> bool:
        """Give the thrusters back (companion.io.actuator); False when the link refused or failed."""
        return self.actuator.release(reason, confirm)

    def _update_engagement(self) -> None:
        now, t = time.monotonic(), self.clock.t_s
        if not self.engage_checked.due(ENGAGE_PERIOD_S, now, t):
            return
        self.engage_checked.mark(now, t)
        # the heartbeat on this connection, fresh on both clocks (companion.io.fc_session)
        link_alive = self.fc.alive(self.params.failsafe.fc_heartbeat_timeout_s, now)
        rc = None
        ch = self.params.engage.rc_channel
        if ch and len(self.rc_channels) >= ch and self.rc_channels[ch - 1] not in (0, 65535):
            rc = self.rc_channels[ch - 1]
        new = evaluate_engagement(EngageInputs(link_alive, self.hb.armed if self.hb else None,
                                               self.hb.custom_mode if self.hb else None, rc), self.params.engage)
        event = engagement_event(self.engagement, new)
        was_engaged = self.engagement is not None and self.engagement.engaged
        self.engagement = new
        if was_engaged and not new.engaged:
            if link_alive:
                self.release(new.reason)  # first the thrusters, then the words
            else:
                self.actuator.last_cmd = None  # with the link lost, nothing is sent until heartbeats return
        if event:
            self._say(event, mavlink.MAV_SEVERITY_NOTICE if new.engaged else mavlink.MAV_SEVERITY_WARNING)
            self.notifier.status(event)
        if new.engaged and not was_engaged and self.mission is None:
            self._say("No mission: not driving", mavlink.MAV_SEVERITY_WARNING)

    def _periodic(self) -> None:
        assert self.link is not None
        self._check_rates()
        now, t = time.monotonic(), self.clock.t_s
        self.fc.beat(now)
        if self.engagement is not None and self.engagement.engaged:
            released = self.actuator.keep_up(now, t)
            self.stats.commands_sent = self.actuator.commands_sent
            if released:
                self._say("No fresh command: thrusters released", mavlink.MAV_SEVERITY_WARNING)
        p = self.params.obstacles
        self.telemetry.publish(self.last_out, self.sensors.scan, p.range_min_m, p.range_max_m, now, t)
        if self.frame is not None and t is not None and (self.contacts.contacts or self.threat) \
                and self.telemetry.contacts_due(now):
            self.telemetry.send_contacts(self.contacts.contacts, self.frame.to_geodetic, t, self.threat)

    def _log_scan(self) -> None:
        """The scan just taken, to the scan log (after the step: its command goes first)."""
        host_s, self.scan_host_s = self.scan_host_s, None
        scan, t = self.sensors.scan, self.sensors.scan_t_s
        if scan is not None and t is not None and host_s is not None:
            self.telemetry.log_scan(t, host_s, scan)

    def _after_reconnect(self, restarted: bool) -> None:
        """The link came back (a new connection starts at default rates), or the FC restarted."""
        assert self.link is not None
        self._request_streams()
        if restarted:
            self._read_fc_params()
            self.mission_signature = None
            self.current_seq = None  # a restarted FC forgot the current item: tell it again
            if self.opt.mission is None:
                self._redownload_mission("FC restarted: downloading the mission")

    def _wait_for_data(self, timeout_s: float) -> None:
        """Sleep until the link or a sensor thread has something, at most ``timeout_s``."""
        assert self.link is not None
        if self.link.has_buffered():
            return
        self.wake.wait_readable(self.link.fileno(), timeout_s)

    def run(self) -> LoopStats:
        """Connect, then run the loop until stopped; always releases on the way out."""
        started = time.monotonic()
        try:
            self.connect()
            link = self.link
            assert link is not None
            gc.collect()
            gc.freeze()  # start-up objects never need collecting: shorter pauses in the loop
            self._running = True
            hang_at = self._hang_hook(time.monotonic())
            self.notifier.ready(f"connected to {self.opt.fc_url}, {self.actuation.method}")
            while not self.stop_event.is_set():
                self._wait_for_data(0.002)
                arrival = time.monotonic()
                # the loop itself tells systemd it runs: a hung loop stops the WATCHDOG=1
                self.notifier.watchdog(arrival)
                if hang_at is not None and arrival >= hang_at:
                    logger.warning("%s: the loop hangs now (test hook)", HANG_HOOK_ENV)
                    while True:
                        time.sleep(3600.0)
                count = 0
                msg = link.recv(0.0)
                while msg is not None:
                    self._on_message(msg)
                    count += 1
                    if count >= MAX_MESSAGES_PER_PASS:
                        break  # then the loop looks at its sensors and the clock again
                    # Messages that arrived before a waiting scan are older than it: they are
                    # read first, so that the step sees the state at the scan's instant.
                    msg = link.recv(0.0)
                trigger = False
                if self._drain_sensor_threads():
                    trigger = True
                    arrival = self.scan_arrival or arrival
                elif self.att_new:
                    scan_t = self.sensors.scan_t_s
                    lidar_stale = self.opt.lidar is not None and (
                        scan_t is None or (self.clock.t_s or 0.0) - scan_t > self.params.failsafe.lidar_timeout_s)
                    trigger = self.opt.lidar is None or lidar_stale
                    arrival = self.att_arrival
                self.att_new = False
                self._update_engagement()
                if trigger:
                    self.step(arrival)
                if self.scan_host_s is not None:
                    self._log_scan()
                reconnected = self.fc.reconnected()
                if self.fc.restarted or reconnected:
                    restarted, self.fc.restarted = self.fc.restarted, False
                    self._after_reconnect(restarted)
                if self._remission:
                    self._remission = False
                    self._redownload_mission("Mission changed on the FC: downloading")
                self._periodic()
                if self.opt.exit_when_done and self._stopped_after_mission():
                    break
                if self.opt.max_runtime_s is not None and time.monotonic() - started > self.opt.max_runtime_s:
                    logger.info("run time limit reached")
                    break
        finally:
            self.shutdown()
        return self.stats

    @staticmethod
    def _hang_hook(now_s: float) -> float | None:
        """Host time at which the test hook hangs the loop (None: never)."""
        value = os.environ.get(HANG_HOOK_ENV)
        if not value:
            return None
        try:
            after_s = float(value)
        except ValueError:
            logger.warning("%s=%r is not a number of seconds: ignored", HANG_HOOK_ENV, value)
            return None
        return now_s + after_s if math.isfinite(after_s) and after_s >= 0.0 else None

    def shutdown(self) -> None:
        """Release first (servo: neutral, confirmed), then stop the threads and close the logs."""
        self.notifier.stopping("stopping: releasing the thrusters")
        try:
            servo = self.actuation.method == "servo"
            if self.link is not None and (self.engagement is not None and self.engagement.engaged
                                          or self.actuator.last_cmd is not None or (servo and self.actuator.servo_ready)):
                if self.release("shutting down", confirm=True):
                    self._say("Companion stopped: thrusters released")
                elif servo:
                    logger.error("servo outputs may keep their last thrust: neutral was not confirmed")
        finally:
            for t in self.threads:
                t.stop()
            for t in self.threads:
                t.join(timeout=2.0)
            self.telemetry.close()
            if self.link is not None:
                self.link.close()
                self.link = None
            if self.view is not None:
                self.view.stop()
                self.view = None
            self.wake.close()
            self.notifier.close()
