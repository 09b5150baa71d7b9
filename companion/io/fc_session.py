"""The companion's session with its flight controller.

The link (:class:`companion.io.mavlink_link.FcLink`, which reconnects by itself), the
heartbeats both ways, the flight controller's clock and its restarts, the streams asked
for and the rates that arrive, and the parameters read at start-up: the ground station's
system id (RC overrides are accepted only from it), RC_OVERRIDE_TIME, the outputs'
functions and the PWM ranges.

A heartbeat counts only on the connection it came on: after a reconnect the old one says
nothing about the (perhaps rebooted, disarmed) autopilot.  Its age, and the period of the
companion's own heartbeat, are on both clocks (:mod:`companion.io.clocks`).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from companion.control.actuation import ActuationParams
from companion.io.clocks import DualClockTimer, FcClock
from companion.io.mavlink_codec import Heartbeat, decode_heartbeat
from companion.io.mavlink_link import FcLink, LinkError
from companion.io.streams import RateMeter, StreamGrant, message_name, request_rates, slow_streams

mavlink = mavutil.mavlink
logger = logging.getLogger(__name__)

# What the companion asks of the flight controller on its own link (rates are per link:
# the ground station's telemetry is not touched).  0 Hz switches off a default stream the
# loop does not read, so that it parses only what it uses (GLOBAL_POSITION_INT is the
# autopilot's EKF output; the companion fuses GPS_RAW_INT itself).  A refused rate is
# asked again slower (companion.io.streams): ArduPilot grants at most 40 Hz.
STREAMS_HZ = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mavlink.MAVLINK_MSG_ID_SCALED_IMU: 50.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: 10.0,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 10.0,  # mode and arming: a switch to HOLD is seen within 0.1 s
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.0,
    mavlink.MAVLINK_MSG_ID_RAW_IMU: 0.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.0,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.0,
}
# What the loop needs of the streams it reads, by message: slower is said in a STATUSTEXT
# and the log once the rates have been measured over RATE_WINDOW_S of the FC's time.
# Without a LiDAR the loop steps on each ATTITUDE, so that stream paces it.
NEEDED_HZ = {"ATTITUDE": 10.0, "SCALED_IMU": 10.0, "GPS_RAW_INT": 2.0, "HEARTBEAT": 1.0}
RATE_WINDOW_S = 3.0
HEARTBEAT_PERIOD_S = 1.0  # the companion's own heartbeat


class StartupError(RuntimeError):
    """The companion cannot start (a clear message for the user, exit status 2)."""


ADVISED_OVERRIDE_TIME_S = 1.0
"""Above this RC_OVERRIDE_TIME the companion warns: a dead link leaves the last thrust on
that long (2 h soaks at 3 s touched buoys after link losses; at 1 s none did)."""


class FcSession:
    """The link to one flight controller and what is known of it.

    Parameters
    ----------
    say : callable
        ``say(text, severity)``: a STATUSTEXT and a log line.
    on_message : callable
        Takes the messages that arrive while the session waits for an answer.

    Attributes
    ----------
    link : FcLink or None
    clock : FcClock
        The flight controller's clock.
    hb : Heartbeat or None
        The autopilot's newest heartbeat; ``hb_seen`` when it came (both clocks) and
        ``hb_connection`` on which connection of the link (``FcLink.reconnects``).
    gcs_sysid : int
        The flight controller's MAV_GCS_SYSID (255 until read).
    fc_ranges : dict
        Channel -> PwmChannel fields read from the flight controller.
    restarted : bool
        The flight controller restarted (its clock went back) since the loop last looked.
    """

    def __init__(self, say: Callable[[str, int], None], on_message: Callable[[Any], None]) -> None:
        self.link: FcLink | None = None
        self.clock = FcClock()
        self.hb: Heartbeat | None = None
        self.hb_seen = DualClockTimer()
        self.hb_connection = 0
        self.heartbeat_sent = DualClockTimer()
        self.gcs_sysid = 255
        self.fc_ranges: dict[int, dict[str, int]] = {}
        self.stream_grants: dict[int, StreamGrant] = {}
        self.rates = RateMeter(RATE_WINDOW_S)
        self.measured_hz: dict[str, float] = {}  # the rates that arrived in the first RATE_WINDOW_S
        self.restarted = False
        self._reconnects_seen = 0
        self._say = say
        self._on_message = on_message

    # -- the link ----------------------------------------------------------------------
    def open(self, url: str, tlog_path: Path | None, signing_key: bytes | None, connect_timeout_s: float,
             abort: Callable[[], bool], started_s: float, now: Callable[[], float]) -> Any:
        """Open the link and wait for the autopilot's heartbeat (returned, for the caller to take).

        Raises
        ------
        StartupError
            No link, or no heartbeat within ``connect_timeout_s`` of ``started_s`` (host clock ``now``).
        """
        try:
            self.link = FcLink(url, tlog_path, signing_key, connect_timeout_s=connect_timeout_s)
        except (LinkError, ValueError) as exc:
            raise StartupError(str(exc)) from None
        logger.info("waiting for a flight controller heartbeat on %s", url)
        try:
            hb = self.link.wait_heartbeat(max(0.1, connect_timeout_s - (now() - started_s)), abort=abort)
        except LinkError as exc:
            raise StartupError(str(exc)) from None
        self._reconnects_seen = self.link.reconnects
        return hb

    def src_is_fc(self, msg: Any) -> bool:
        """Whether ``msg`` comes from the autopilot itself."""
        link = self.link
        return link is not None and msg.get_srcSystem() == (link.fc_sysid or 1) and msg.get_srcComponent() == 1

    def take_time(self, msg: Any) -> bool:
        """The clock from an autopilot message's ``time_boot_ms``; True when it went back (a restart)."""
        t_boot = getattr(msg, "time_boot_ms", None)
        if t_boot is not None and self.clock.observe(int(t_boot)):
            self.restarted = True
            return True
        return False

    def take_heartbeat(self, msg: Any, wall_s: float) -> bool:
        """The autopilot's heartbeat at host time ``wall_s``; True when its mode or arming changed."""
        old = self.hb
        self.hb = hb = decode_heartbeat(msg)
        self.hb_seen.mark(wall_s, self.clock.t_s)
        link = self.link
        self.hb_connection = link.reconnects if link is not None else 0
        return old is None or (old.armed, old.custom_mode) != (hb.armed, hb.custom_mode)

    def alive(self, timeout_s: float, wall_s: float) -> bool:
        """The link is up and the autopilot's heartbeat, on this connection, is fresh on both clocks."""
        link = self.link
        return (link is not None and link.connected and self.hb_connection == link.reconnects
                and not self.hb_seen.expired(timeout_s, wall_s, self.clock.t_s))

    def beat(self, wall_s: float) -> None:
        """The companion's own heartbeat, when due."""
        assert self.link is not None
        t = self.clock.t_s
        if self.heartbeat_sent.due(HEARTBEAT_PERIOD_S, wall_s, t):
            self.heartbeat_sent.mark(wall_s, t)
            self.link.heartbeat()

    def reconnected(self) -> bool:
        """Whether the link reconnected since the last call (or ``open``)."""
        link = self.link
        if link is None or link.reconnects == self._reconnects_seen:
            return False
        self._reconnects_seen = link.reconnects
        return True

    # -- parameters ------------------------------------------------------------------
    def read_params(self, act: ActuationParams) -> None:
        """Read what the commands depend on: MAV_GCS_SYSID, RC_OVERRIDE_TIME, SERVOn_FUNCTION, the PWM ranges.

        Raises
        ------
        StartupError
            RC_OVERRIDE_TIME = 0 with RC override actuation (the autopilot ignores overrides).
        """
        link = self.link
        assert link is not None
        gcs = link.read_param("MAV_GCS_SYSID", on_other=self._on_message)
        if gcs is None:
            gcs = link.read_param("SYSID_MYGCS", on_other=self._on_message)
        if gcs is None:
            logger.warning("neither MAV_GCS_SYSID nor SYSID_MYGCS could be read: sending overrides as system 255")
            gcs = 255.0
        self.gcs_sysid = int(gcs)
        method = act.method
        if method in ("rc-mixed", "rc-direct"):
            timeout = link.read_param("RC_OVERRIDE_TIME", on_other=self._on_message)
            if timeout is not None and timeout == 0:
                raise StartupError("RC_OVERRIDE_TIME is 0 on the flight controller: it ignores RC overrides; "
                                   "set it to 1 (or choose actuation.method = \"servo\")")
            if timeout is not None and timeout < 0:
                self._say("RC_OVERRIDE_TIME=-1: overrides never time out", mavlink.MAV_SEVERITY_WARNING)
            elif timeout is not None and timeout > ADVISED_OVERRIDE_TIME_S:
                logger.warning("RC_OVERRIDE_TIME is %g s: if the link to the companion dies, the flight controller "
                               "keeps its last thrust that long (at 3 s a boat at cruise runs on blind about 3.5 m); "
                               "%g s is advised (docs/companion.md)", timeout, ADVISED_OVERRIDE_TIME_S)
                self._say(f"RC_OVERRIDE_TIME={timeout:g}: lost link drives {timeout:g} s", mavlink.MAV_SEVERITY_WARNING)
        self.read_pwm_ranges(act)
        if method == "rc-direct":
            for ch in (act.port.channel, act.stbd.channel):
                func = link.read_param(f"SERVO{ch}_FUNCTION", on_other=self._on_message)
                if func is not None and int(func) != 50 + ch:
                    self._say(f"SERVO{ch}_FUNCTION={int(func)}, rc-direct needs {50 + ch} (RCIN{ch})",
                              mavlink.MAV_SEVERITY_WARNING)
        logger.info("RC overrides go out as system %d (the flight controller's MAV_GCS_SYSID)", self.gcs_sysid)

    def read_pwm_ranges(self, act: ActuationParams, read: Callable[[str], float | None] | None = None) -> None:
        """Use the flight controller's own RCn_/SERVOn_ MIN, TRIM, MAX (and RCn_DZ for the mixer).

        Overrides are read back through the RC input calibration (RCn_*); DO_SET_SERVO
        values go straight to the outputs (SERVOn_*).  What cannot be read keeps the
        values of the params file (``act``).  ``read(name)`` gives a parameter's value
        (None: not known); by default it is read from the flight controller.
        """
        if read is None:
            link = self.link
            assert link is not None

            def read(name: str) -> float | None:
                return link.read_param(name, timeout_s=0.5, on_other=self._on_message)
        method = act.method
        channels = (act.steering.channel, act.throttle.channel) if method == "rc-mixed" else (act.port.channel, act.stbd.channel)
        prefix = "SERVO" if method == "servo" else "RC"
        ranges: dict[int, dict[str, int]] = {}
        for ch in channels:
            values: dict[str, Any] = {}
            for suffix, field_name in (("MIN", "min_us"), ("TRIM", "trim_us"), ("MAX", "max_us")):
                v = read(f"{prefix}{ch}_{suffix}")
                if v is not None:
                    values[field_name] = int(round(v))
            if method == "rc-mixed":
                dz = read(f"RC{ch}_DZ")
                if dz is not None:
                    values["dead_zone_us"] = int(round(dz))
            if values:
                try:
                    base = next(c for c in (act.steering, act.throttle, act.port, act.stbd) if c.channel == ch)
                    replace(base, **values)  # validates
                except ValueError as exc:
                    self._say(f"{prefix}{ch} range unusable: using params", mavlink.MAV_SEVERITY_WARNING)
                    logger.warning("%s%d range from the flight controller: %s", prefix, ch, exc)
                    continue
                ranges[ch] = values
        self.fc_ranges = ranges
        if ranges:
            logger.info("PWM ranges from the flight controller (%s): %s", prefix, ranges)

    # -- streams -------------------------------------------------------------------------
    def request_streams(self) -> None:
        """Ask for the rates the loop wants (slower where refused), then measure what arrives."""
        assert self.link is not None
        self.stream_grants = request_rates(self.link, STREAMS_HZ, on_other=self._on_message)
        lowered = [f"{message_name(g.msg_id)} {g.granted_hz:g} Hz" for g in self.stream_grants.values()
                   if g.granted_hz is not None and 0.0 < g.granted_hz < g.wanted_hz]
        if lowered:
            logger.info("rates refused and asked again slower: %s", ", ".join(lowered))
        self.rates.restart()

    def observe_rate(self, msg: Any, kind: str) -> None:
        """Count an autopilot message for the rates of the first window."""
        if not self.rates.reported and msg.get_srcComponent() == 1:
            self.rates.observe(kind, self.clock.t_s)

    def check_rates(self, needed: dict[str, float]) -> None:
        """Once the first window has passed: say which streams arrive slower than ``needed``."""
        meter = self.rates
        if meter.reported or not meter.complete(self.clock.t_s):
            return
        meter.reported = True
        self.measured_hz = meter.rates_hz()
        logger.info("message rates from the flight controller: %s", ", ".join(
            f"{k} {self.measured_hz.get(k, 0.0):.1f} Hz" for k in needed))
        for kind, hz in slow_streams(self.measured_hz, needed).items():
            self._say(f"Slow {kind}: {hz:.1f} Hz, need {needed[kind]:g} Hz", mavlink.MAV_SEVERITY_WARNING)
