"""Clock-free core of the emulated flight controller: ArduPilot Rover 4.x, boat, skid steering.

No sockets, no clock, no threads: every input carries the simulated time ``t_s`` and the
adapter (``sitl.mavlink_server``) turns MAVLink messages into these calls and the results
back into messages.  The cycle, once per simulation step::

    handle_*()/command()  ->  step(t_s)  ->  servo_pwm / thrust_pct()  ->  boat model

``step`` does what Rover's main loop does, in the same order:

1. RC input: per channel the MAVLink override (if fresh, see ``RC_OVERRIDE_TIME``) or the
   simulated receiver, which sits at ``RCn_TRIM`` like ArduPilot's SITL radio;
   ``control_in`` as ``RC_Channel::pwm_to_angle_dz_trim`` (integer maths, dead zone).
2. Failsafes: GCS failsafe (``FS_GCS_ENABLE``): no heartbeat from ``MAV_GCS_SYSID`` for
   ``FS_GCS_TIMEOUT`` starts the event; after a further ``FS_TIMEOUT`` the ``FS_ACTION``
   runs (Rover's ``failsafe_trigger``), RC overrides are cleared.  The action changes the
   mode (Hold, RTL) or disarms (5, Terminate); neither touches an output set by
   ``DO_SET_SERVO`` (function 0, 1 or RCINn), as on ArduPilot.  What stops such an output
   is the board's safety: with ``BRD_SAFETYOPTION`` bit 3 a disarm forces the safety on
   (``AP_Arming::disarm``), and outputs outside ``BRD_SAFETY_MASK`` then send no pulses
   (0) until the safety is switched off (``MAV_CMD_DO_SET_SAFETY_SWITCH_STATE``); arming
   is refused meanwhile ("PreArm: Hardware safety switch").
3. Mode: ``INITIALISING`` until home is set from the first 3-D GPS fix, then
   ``INITIAL_MODE``.  MANUAL, ACRO and STEERING read the sticks (ACRO and STEERING are
   treated like MANUAL); HOLD stops; AUTO, RTL and GUIDED drive to a point with a simple
   pursuit on the controller's own estimate (GPS position, compass heading), see
   :meth:`FlightController._navigate`.
4. Motors (``AP_MotorsUGV``): throttle slew limit ``MOT_SLEWRATE``, the skid-steering
   mixer with ``MOT_STR_THR_MIX`` priority and ``MOT_THST_ASYM``, disarmed -> trim.
5. Servo outputs (``SRV_Channel``): ``pwm_from_angle`` for functions 73/74 (and 70/26),
   RC passthrough for functions 1 and 51..66 (RCIN1..16), ``DO_SET_SERVO`` values (no
   timeout).  Function assignments take effect at the next whole second, as Rover
   refreshes its output map in its 1 Hz loop.

``thrust_pct()`` reads the PWM on the outputs wired to the port and starboard ESCs
(outputs 1 and 3 by default, :class:`FcConfig`) back into thrust percent through that
output's ``SERVOn_MIN/TRIM/MAX/REVERSED`` -- what the boat model receives.
"""
from __future__ import annotations

import enum
import logging
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace

from sitl.fc_params import NUM_RC_CHANNELS, NUM_SERVO_OUTPUTS, ParamStore
from sitl.geometry import wrap_pi

__all__ = [
    "ARM_FORCE_MAGIC",
    "CommandResult",
    "FcConfig",
    "FcError",
    "FlightController",
    "GpsFix",
    "Home",
    "MavResult",
    "MissionItem",
    "Mode",
    "StatusText",
    "servo_function_is_passthrough",
    "skid_steer_mix",
]

logger = logging.getLogger(__name__)

ARM_FORCE_MAGIC = 21196
UINT16_MAX = 65535
NUM_OVERRIDE_CHANNELS = 18
EARTH_RADIUS_M = 6378100.0  # ArduPilot's RADIUS_OF_EARTH, for Location::get_distance_NE
#: The EKF sets its origin this long after boot (once home is set): until then
#: GLOBAL_POSITION_INT reads lat = lon = 0, as seen on ArduPilot's Rover SITL (10-15 s).
EKF_ORIGIN_DELAY_S = 12.0
DEG_E7 = 1.0e7

# SERVOn_FUNCTION values (SRV_Channel::Function)
FUNC_DISABLED = 0
FUNC_RC_PASSTHRU = 1
FUNC_GROUND_STEERING = 26
FUNC_THROTTLE = 70
FUNC_THROTTLE_LEFT = 73
FUNC_THROTTLE_RIGHT = 74
FUNC_RCIN1 = 51
FUNC_RCIN16 = 66

# MAV_CMD numbers used here
CMD_NAV_WAYPOINT = 16
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_DO_SET_MODE = 176
CMD_DO_SET_SERVO = 183
CMD_MISSION_START = 300
CMD_DO_SET_MISSION_CURRENT = 224  # param1: the item to make current (the GCS highlights it)
CMD_COMPONENT_ARM_DISARM = 400
CMD_DO_SET_SAFETY_SWITCH_STATE = 5300  # param1: SAFETY_SWITCH_STATE (0 safe, 1 dangerous)

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
# MISSION_STATE (MISSION_CURRENT.mission_state)
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6

RC_OPTIONS_IGNORE_OVERRIDES = 1 << 1
ARMING_SKIP_GPS_BIT = 1 << 3
FAILSAFE_EVENT_GCS = 1 << 1
FS_OPTION_ACTIVE_IN_HOLD = 1 << 0
BRD_SAFETY_OPTION_SAFETY_ON_DISARM = 1 << 3
FS_ACTION_TERMINATE = 5
FS_ACTION_LOITER_OR_HOLD = 6


class FcError(ValueError):
    """An input to the flight controller is malformed (wrong length, not finite...)."""


class Mode(enum.IntEnum):
    """Rover custom mode numbers (Rover/mode.h)."""

    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    FOLLOW = 6
    SIMPLE = 7
    DOCK = 8
    CIRCLE = 9
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15
    INITIALISING = 16


SUPPORTED_MODES = frozenset({Mode.MANUAL, Mode.ACRO, Mode.STEERING, Mode.HOLD, Mode.AUTO, Mode.RTL, Mode.GUIDED})
_STICK_MODES = frozenset({Mode.MANUAL, Mode.ACRO, Mode.STEERING})
_POSITION_MODES = frozenset({Mode.AUTO, Mode.RTL, Mode.GUIDED})


class MavResult(enum.IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass(frozen=True, slots=True)
class StatusText:
    """A STATUSTEXT to send: MAV_SEVERITY and text (<= 50 characters)."""

    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class CommandResult:
    """Outcome of a command: MAV_RESULT."""

    result: MavResult


@dataclass(frozen=True, slots=True)
class Home:
    """Home position: WGS-84 latitude/longitude in degrees, altitude AMSL in metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True, slots=True)
class GpsFix:
    """What the GPS reports (with its errors): position, velocity over ground, fix type.

    ``fix_type`` follows GPS_FIX_TYPE (0/1 none, 2 2-D, 3 3-D...); ``course_rad`` is the
    course over ground, clockwise from north (not the heading).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    ground_speed_m_s: float
    course_rad: float
    fix_type: int = 3
    satellites: int = 12


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it (x, y in degE7, z in metres)."""

    seq: int
    command: int = CMD_NAV_WAYPOINT
    frame: int = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0

    @property
    def lat_deg(self) -> float:
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        return self.y / DEG_E7


@dataclass(frozen=True, slots=True)
class FcConfig:
    """Wiring and limits of the emulated board (not ArduPilot parameters).

    ``port_esc_output``/``stbd_esc_output`` are the 1-based servo outputs the port and
    starboard ESCs are plugged into.  ``max_mission_items`` bounds uploads.
    """

    port_esc_output: int = 1
    stbd_esc_output: int = 3
    max_mission_items: int = 700

    def __post_init__(self) -> None:
        for name in ("port_esc_output", "stbd_esc_output"):
            value = getattr(self, name)
            if not 1 <= value <= NUM_SERVO_OUTPUTS:
                raise FcError(f"{name} = {value} must be in 1..{NUM_SERVO_OUTPUTS}")
        if self.max_mission_items < 1:
            raise FcError(f"max_mission_items = {self.max_mission_items} must be >= 1")


def servo_function_is_passthrough(function: int) -> bool:
    """True for RCPassThru (1) and RCIN1..RCIN16 (51..66)."""
    return function == FUNC_RC_PASSTHRU or FUNC_RCIN1 <= function <= FUNC_RCIN16


def _constrain(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


def _trunc_div(num: int, den: int) -> int:
    """C integer division (truncates toward zero)."""
    q = abs(num) // abs(den)
    return q if (num >= 0) == (den > 0) else -q


def skid_steer_mix(steering_norm: float, throttle_norm: float, str_thr_mix: float = 0.5, thrust_asym: float = 1.0) -> tuple[float, float]:
    """Skid-steering mixer of ``AP_MotorsUGV::output_skid_steering``.

    Parameters
    ----------
    steering_norm : float
        Steering demand, -1..1, positive = clockwise (more left/port thrust).
    throttle_norm : float
        Throttle demand, -1..1.
    str_thr_mix : float
        ``MOT_STR_THR_MIX``: at saturation, >= 0.5 keeps steering, < 0.5 keeps throttle.
    thrust_asym : float
        ``MOT_THST_ASYM``: forward/reverse thrust ratio (>= 1).

    Returns
    -------
    tuple of float
        (left, right) motor outputs, -1..1.
    """
    steering = _constrain(steering_norm, -1.0, 1.0)
    throttle = throttle_norm
    asym = max(thrust_asym, 1.0)
    lower = -1.0 / asym
    best = (1.0 + lower) * 0.5
    steering_range = (max(throttle, 0.0) - lower) if throttle < best else (1.0 - best)
    steering = _constrain(steering, -steering_range, steering_range)
    throttle = _constrain(throttle, lower, 1.0)
    saturation = max(throttle + abs(steering), (throttle - abs(steering)) / lower)
    if saturation > 1.0:
        mix = _constrain(str_thr_mix, 0.0, 1.0)
        fair = 1.0 / saturation
        if mix >= 0.5:  # prioritise steering
            steering *= fair + (1.0 - fair) * (mix - 0.5) / 0.5
            throttle = 1.0 - abs(steering) if throttle >= best else abs(steering) + lower
        else:  # prioritise throttle
            throttle *= fair + (1.0 - fair) * (0.5 - mix) / 0.5
            sign = 1.0 if steering > 0 else -1.0
            steering = (1.0 - throttle) * sign if throttle >= best else (throttle - lower) * sign
    left = throttle + steering
    right = throttle - steering
    if left < 0:
        left *= asym
    if right < 0:
        right *= asym
    return left, right



@dataclass(slots=True)
class _ServoChannel:
    """Runtime state of one output (SRV_Channel): last PWM and DO_SET_SERVO bookkeeping."""

    pwm: int = 0
    pwm_set_by_command: bool = False  # have_pwm_mask after DO_SET_SERVO
    ignore_small_rcin_changes: bool = False
    previous_radio_in: int = 0


@dataclass(slots=True)
class _Failsafe:
    bits: int = 0
    triggered: int = 0
    start_t_s: float = 0.0


@dataclass(slots=True)
class _NavEstimate:
    """The controller's own estimate: from GPS and the AHRS/compass, never ground truth."""

    north_m: float = 0.0
    east_m: float = 0.0
    ground_speed_m_s: float = 0.0
    heading_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    have_position: bool = False


class FlightController:
    """The emulated Rover: modes, arming, RC overrides, mixer, servo outputs, mission.

    All methods take the simulated time ``t_s`` (seconds since boot) where time matters;
    nothing reads a clock.  Status texts accumulate until :meth:`drain_statustexts`.

    Parameters
    ----------
    params : ParamStore, optional
        The parameter store (ArduPilot defaults if omitted).  Shared, not copied: the
        MAVLink adapter writes into the same store.
    config : FcConfig, optional
        Board wiring.
    """

    def __init__(self, params: ParamStore | None = None, config: FcConfig | None = None) -> None:
        self.params = params if params is not None else ParamStore()
        self.config = config if config is not None else FcConfig()
        self._cache_version = -1
        self._pcache: dict[str, float] = {}
        self._rc_cache: dict[int, tuple[int, int, int, int, bool]] = {}
        self._servo_cache: dict[int, tuple[int, int, int, bool]] = {}
        self.mode: Mode = Mode.INITIALISING
        self.armed = False
        self.safety_on = False  # the board's safety switch state (the SITL board boots with it off)
        self.home: Home | None = None
        self.ekf_origin_set = False  # GLOBAL_POSITION_INT carries a position (EKF_ORIGIN_DELAY_S)
        self.gps: GpsFix | None = None
        self.gps_t_s: float | None = None
        self.nav = _NavEstimate()
        self._overrides = [0] * NUM_OVERRIDE_CHANNELS
        self._override_t_s = [0.0] * NUM_OVERRIDE_CHANNELS
        self._radio_in = [0] * NUM_RC_CHANNELS
        self._servos = [_ServoChannel() for _ in range(NUM_SERVO_OUTPUTS)]
        self._functions = self._read_functions()
        self._functions_second = 0
        self._statustexts: list[StatusText] = []
        self._failsafe = _Failsafe()
        self._gcs_last_seen_t_s: float | None = None
        self._last_step_t_s: float | None = None
        self._throttle_pct = 0.0  # AP_MotorsUGV::_throttle after slew
        self._throttle_prev_pct = 0.0
        self._steering_cd = 0.0
        self._mission: list[MissionItem] = [MissionItem(seq=0)]
        self.mission_current = 0
        self._mission_complete = False
        self._mission_started = False  # AUTO has run this mission (MISSION_STATE_PAUSED)
        self._mission_id: int | None = None  # cached; None = recompute
        self._guided_target_ne_m: tuple[float, float] | None = None
        self._update_radio_in(0.0)
        self._output_servos()

    # ------------------------------------------------------------------ helpers
    def _fresh_cache(self) -> dict[str, float]:
        """Parameter values read this version of the store (cleared on any change)."""
        if self.params.version != self._cache_version:
            self._cache_version = self.params.version
            self._pcache.clear()
            self._rc_cache.clear()
            self._servo_cache.clear()
        return self._pcache

    def _p(self, name: str) -> float:
        cache = self._fresh_cache()
        value = cache.get(name)
        if value is None:
            value = cache[name] = self.params.get(name)
        return value

    def _pi(self, name: str) -> int:
        return int(self._p(name))

    def _text(self, severity: int, text: str) -> None:
        logger.info("STATUSTEXT %s", text)
        self._statustexts.append(StatusText(severity, text[:50]))

    def drain_statustexts(self) -> list[StatusText]:
        """Status texts produced since the last call, oldest first."""
        out, self._statustexts = self._statustexts, []
        return out

    def _read_functions(self) -> list[int]:
        return [self._pi(f"SERVO{n}_FUNCTION") for n in range(1, NUM_SERVO_OUTPUTS + 1)]

    @property
    def sysid(self) -> int:
        return self._pi("MAV_SYSID")

    @property
    def gcs_sysid(self) -> int:
        return self._pi("MAV_GCS_SYSID")

    def _is_gcs(self, sysid: int) -> bool:
        lo = self.gcs_sysid
        hi = self._pi("MAV_GCS_SYSID_HI")
        return sysid == lo or (hi > lo and lo <= sysid <= hi)

    # ------------------------------------------------------------------ inputs
    def handle_heartbeat(self, t_s: float, sysid: int, compid: int) -> None:
        """A HEARTBEAT arrived; only the GCS sysid counts for the GCS failsafe."""
        del compid
        if self._is_gcs(sysid):
            self._gcs_last_seen_t_s = t_s

    def handle_rc_override(self, t_s: float, sysid: int, channels_pwm: Sequence[int]) -> bool:
        """RC_CHANNELS_OVERRIDE: 18 channel values as the message carries them.

        Ch 1-8: UINT16_MAX leaves the channel alone, 0 releases it.  Ch 9-18: 0 and
        UINT16_MAX leave it alone, UINT16_MAX-1 releases it.  Accepted only from the sysid
        in ``MAV_GCS_SYSID``; from any other sysid silently ignored (returns False).
        """
        if len(channels_pwm) != NUM_OVERRIDE_CHANNELS:
            raise FcError(f"RC override needs {NUM_OVERRIDE_CHANNELS} channel values, got {len(channels_pwm)}")
        if not self._is_gcs(sysid):
            return False
        for i, value in enumerate(channels_pwm):
            value = int(value)
            if i < 8:
                if value == UINT16_MAX:
                    continue
            else:
                if value in (0, UINT16_MAX):
                    continue
                if value == UINT16_MAX - 1:
                    value = 0
            self._overrides[i] = value
            self._override_t_s[i] = t_s
        self._gcs_last_seen_t_s = t_s
        return True

    def clear_overrides(self) -> None:
        self._overrides = [0] * NUM_OVERRIDE_CHANNELS

    def update_gps(self, t_s: float, fix: GpsFix) -> None:
        """A GPS report; the first 3-D fix sets home (and ends INITIALISING)."""
        self.gps = fix
        self.gps_t_s = t_s
        if fix.fix_type < 3:
            return
        if self.home is None:
            self.home = Home(fix.lat_deg, fix.lon_deg, fix.alt_m)
            self._mission[0] = replace(self._mission[0], x=round(fix.lat_deg * DEG_E7), y=round(fix.lon_deg * DEG_E7), z=fix.alt_m, frame=0)
            self._text(MAV_SEVERITY_INFO, "Home set")
            logger.info("home set at %.7f %.7f", fix.lat_deg, fix.lon_deg)
        north_m, east_m = self.local_ne_m(fix.lat_deg, fix.lon_deg)
        self.nav.north_m, self.nav.east_m = north_m, east_m
        self.nav.ground_speed_m_s = fix.ground_speed_m_s
        self.nav.have_position = True

    def update_attitude(self, t_s: float, heading_rad: float, yaw_rate_rad_s: float) -> None:
        """The AHRS heading (clockwise from north) and yaw rate (clockwise positive)."""
        del t_s
        if not (math.isfinite(heading_rad) and math.isfinite(yaw_rate_rad_s)):
            raise FcError(f"attitude not finite: heading {heading_rad}, yaw rate {yaw_rate_rad_s}")
        self.nav.heading_rad = heading_rad
        self.nav.yaw_rate_rad_s = yaw_rate_rad_s

    def local_ne_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """North/east of home in metres (ArduPilot's flat-earth ``get_distance_NE``)."""
        if self.home is None:
            return 0.0, 0.0
        scale = math.cos(math.radians((self.home.lat_deg + lat_deg) * 0.5))
        north_m = math.radians(lat_deg - self.home.lat_deg) * EARTH_RADIUS_M
        east_m = math.radians(lon_deg - self.home.lon_deg) * EARTH_RADIUS_M * scale
        return north_m, east_m

    # ------------------------------------------------------------------ modes and arming
    def set_mode(self, t_s: float, mode: int) -> bool:
        """Change mode as Rover's ``set_mode``; False (with a STATUSTEXT) if refused."""
        del t_s
        try:
            new = Mode(mode)
        except ValueError:
            self._text(MAV_SEVERITY_WARNING, f"Mode change to {mode} failed: unknown mode")
            return False
        if new == self.mode:
            return True
        if new not in SUPPORTED_MODES:
            self._text(MAV_SEVERITY_WARNING, f"Mode change to {new.name} failed: not supported")
            return False
        if new in _POSITION_MODES and (self.home is None or not self.nav.have_position):
            self._text(MAV_SEVERITY_WARNING, f"Mode change to {new.name} failed: requires position")
            return False
        if new == Mode.AUTO and len(self._mission) <= 1:
            self._text(MAV_SEVERITY_WARNING, "No Mission. Can't set AUTO.")
            return False
        self._enter_mode(new)
        return True

    def _enter_mode(self, new: Mode) -> None:
        logger.info("mode %s -> %s", self.mode.name, new.name)
        self.mode = new
        if new == Mode.AUTO:
            if self.mission_current < 1 or self.mission_current >= len(self._mission) or self._mission_complete:
                self.mission_current = 1
            self._mission_complete = False
            self._mission_started = True
        if new == Mode.GUIDED:
            self._guided_target_ne_m = None

    def arm(self, t_s: float, force: bool = False) -> bool:
        """Arm; refused in INITIALISING (no home/GPS) unless forced or the check is skipped."""
        del t_s
        if self.armed:
            return True
        skip = self._pi("ARMING_SKIPCHK")
        skip_gps = skip == -1 or bool(skip & ARMING_SKIP_GPS_BIT)
        if not force:
            if self.safety_on:
                self._text(MAV_SEVERITY_CRITICAL, "PreArm: Hardware safety switch")
                return False
            if self.mode == Mode.INITIALISING and not skip_gps:
                self._text(MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
                return False
            if (self.gps is None or self.gps.fix_type < 3) and not skip_gps:
                self._text(MAV_SEVERITY_CRITICAL, "PreArm: GPS 1: Bad fix")
                return False
        self.armed = True
        self._text(MAV_SEVERITY_INFO, "Throttle armed")
        return True

    def disarm(self, t_s: float, force: bool = False) -> bool:
        del t_s, force
        if not self.armed:
            return True
        self.armed = False
        self._throttle_pct = 0.0
        self._text(MAV_SEVERITY_INFO, "Throttle disarmed")
        if self._pi("BRD_SAFETYOPTION") & BRD_SAFETY_OPTION_SAFETY_ON_DISARM:
            self.safety_on = True  # AP_Arming::disarm -> hal.rcout->force_safety_on()
        return True

    def set_safety(self, on: bool) -> bool:
        """The safety switch (MAV_CMD_DO_SET_SAFETY_SWITCH_STATE: SAFE switches it on, DANGEROUS off)."""
        self.safety_on = on
        return True

    # ------------------------------------------------------------------ commands
    def command(self, t_s: float, command: int, params: Sequence[float], sysid: int, compid: int) -> CommandResult:
        """COMMAND_LONG handling for vehicle commands (7 params, as floats).

        Handles ARM_DISARM (400), DO_SET_MODE (176), DO_SET_SERVO (183), MISSION_START
        (300), NAV_RETURN_TO_LAUNCH (20) and DO_SET_MISSION_CURRENT (224); anything else
        is UNSUPPORTED.
        """
        del sysid, compid
        if len(params) != 7:
            raise FcError(f"COMMAND_LONG needs 7 params, got {len(params)}")
        p = [float(x) for x in params]
        if command == CMD_COMPONENT_ARM_DISARM:
            force = int(round(p[1])) == ARM_FORCE_MAGIC
            if int(round(p[0])) == 1:
                ok = self.arm(t_s, force)
            elif int(round(p[0])) == 0:
                ok = self.disarm(t_s, force)
            else:
                return CommandResult(MavResult.FAILED)
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        if command == CMD_DO_SET_MODE:
            if not int(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return CommandResult(MavResult.FAILED)
            ok = self.set_mode(t_s, int(p[1]))
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        if command == CMD_DO_SET_SAFETY_SWITCH_STATE:
            state = int(round(p[0]))
            if state not in (0, 1):
                return CommandResult(MavResult.DENIED)
            ok = self.set_safety(state == 0)  # SAFETY_SWITCH_STATE_SAFE = 0: no pulses
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        if command == CMD_DO_SET_SERVO:
            ok = self.do_set_servo(t_s, int(p[0]), int(p[1]))
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        if command == CMD_MISSION_START:
            ok = self.set_mode(t_s, Mode.AUTO)
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        if command == CMD_NAV_RETURN_TO_LAUNCH:
            ok = self.set_mode(t_s, Mode.RTL)
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        if command == CMD_DO_SET_MISSION_CURRENT:
            ok = self.mission_set_current(int(round(p[0])))
            return CommandResult(MavResult.ACCEPTED if ok else MavResult.FAILED)
        return CommandResult(MavResult.UNSUPPORTED)

    def do_set_servo(self, t_s: float, output: int, pwm: int) -> bool:
        """MAV_CMD_DO_SET_SERVO (AP_ServoRelayEvents::do_set_servo); no timeout."""
        del t_s
        if not 1 <= output <= NUM_SERVO_OUTPUTS:
            return False
        function = self._pi(f"SERVO{output}_FUNCTION")
        if function != FUNC_DISABLED and not servo_function_is_passthrough(function):
            self._text(MAV_SEVERITY_INFO, f"ServoRelayEvent: Channel {output} is already in use")
            return False
        ch = self._servos[output - 1]
        ch.pwm = int(_constrain(pwm, 0, UINT16_MAX))
        ch.pwm_set_by_command = True
        ch.ignore_small_rcin_changes = True
        return True

    # ------------------------------------------------------------------ mission store
    @property
    def mission(self) -> tuple[MissionItem, ...]:
        """Items, item 0 being home."""
        return tuple(self._mission)

    def mission_item(self, seq: int) -> MissionItem | None:
        """Item ``seq`` for download (item 0 carries the current home), None if absent."""
        if not 0 <= seq < len(self._mission):
            return None
        item = self._mission[seq]
        if seq == 0 and self.home is not None:
            item = replace(item, x=round(self.home.lat_deg * DEG_E7), y=round(self.home.lon_deg * DEG_E7), z=self.home.alt_m)
        return item

    def mission_truncate(self, count: int) -> None:
        """Start of an upload of ``count`` items: ArduPilot truncates (uploads are not atomic)."""
        keep = max(1, min(count, len(self._mission)))
        if keep < len(self._mission):
            del self._mission[keep:]
            self._mission_changed()
        if self.mission_current >= len(self._mission):
            self.mission_current = 0

    def mission_store_item(self, item: MissionItem) -> bool:
        """Replace or append item ``item.seq``; False if it would leave a gap or overflow."""
        if item.seq < len(self._mission):
            self._mission[item.seq] = item
        elif item.seq == len(self._mission) and item.seq < self.config.max_mission_items:
            self._mission.append(item)
        else:
            return False
        self._mission_changed()
        return True

    def mission_load(self, items: Sequence[MissionItem]) -> None:
        """Replace the whole plan by ``items`` (seq 1..N; item 0, home, is kept).

        What a complete upload of items 1..N does, in one call: the boat's firmware or
        a ground station that uploaded the plan before the companion connects.
        """
        if len(items) + 1 > self.config.max_mission_items:
            raise FcError(f"{len(items)} mission items exceed max_mission_items = {self.config.max_mission_items}")
        for k, item in enumerate(items, start=1):
            if item.seq != k:
                raise FcError(f"mission item {k} has seq {item.seq}; items must be numbered 1..N")
        self._mission = [self._mission[0], *items]
        self.mission_current = 0
        self._mission_complete = False
        self._mission_changed()

    def mission_clear(self) -> None:
        self._mission = [self._mission[0]]
        self.mission_current = 0
        self._mission_complete = False
        self._mission_changed()

    def _mission_changed(self) -> None:
        self._mission_id = None
        self._mission_started = False

    @property
    def mission_id(self) -> int:
        """Id of the plan on board: a CRC-32 of the item count and of items 1..N.

        MAVLink's ``MISSION_CURRENT.mission_id`` and ``MISSION_COUNT/MISSION_ACK.opaque_id``:
        it changes whenever the plan changes (an upload, a clear, an item replaced) and is
        the same for the same items, as PX4 computes it.  Home (item 0) and the current
        item are not part of the plan.  Never 0 (which would mean "ids not supported"),
        also for an empty plan, so that a clear is noticed.
        """
        if self._mission_id is None:
            crc = zlib.crc32(struct.pack("<H", len(self._mission) - 1))
            for item in self._mission[1:]:
                crc = zlib.crc32(
                    struct.pack(
                        "<HHBBffffiif",
                        item.seq, item.command, item.frame, item.autocontinue,
                        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
                    ),
                    crc,
                )
            self._mission_id = crc or 1
        return self._mission_id

    @property
    def mission_state(self) -> int:
        """MISSION_STATE: 1 no mission, 2 not started, 3 active, 4 paused, 5 complete."""
        if len(self._mission) <= 1:
            return MISSION_STATE_NO_MISSION
        if self._mission_complete:
            return MISSION_STATE_COMPLETE
        if self.mode == Mode.AUTO:
            return MISSION_STATE_ACTIVE
        return MISSION_STATE_PAUSED if self._mission_started else MISSION_STATE_NOT_STARTED

    @property
    def mission_mode(self) -> int:
        """MISSION_CURRENT.mission_mode: 1 in a mission mode (AUTO), 2 suspended."""
        return 1 if self.mode == Mode.AUTO else 2

    def mission_set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self._mission):
            return False
        self.mission_current = seq
        self._mission_complete = False
        return True

    def set_guided_target(self, t_s: float, north_m: float, east_m: float) -> bool:
        """GUIDED position target, metres north/east of home; only accepted in GUIDED."""
        del t_s
        if self.mode != Mode.GUIDED or not (math.isfinite(north_m) and math.isfinite(east_m)):
            return False
        self._guided_target_ne_m = (north_m, east_m)
        return True

    # ------------------------------------------------------------------ RC input
    def _override_timeout_s(self) -> float | None:
        """None: overrides never time out; 0: overrides disabled."""
        value = self._p("RC_OVERRIDE_TIME")
        return None if value < 0 else value

    def _update_radio_in(self, t_s: float) -> None:
        timeout_s = self._override_timeout_s()
        ignore = bool(self._pi("RC_OPTIONS") & RC_OPTIONS_IGNORE_OVERRIDES)
        for i in range(NUM_RC_CHANNELS):
            value = self._overrides[i]
            fresh = value != 0 and (timeout_s is None or (timeout_s > 0 and t_s - self._override_t_s[i] < timeout_s))
            if fresh and not ignore:
                self._radio_in[i] = value
            else:
                self._radio_in[i] = self._rc(i + 1)[1]  # simulated receiver at neutral (RCn_TRIM)

    def radio_in(self, channel: int) -> int:
        """PWM the controller reads on RC channel ``channel`` (1-based)."""
        return self._radio_in[channel - 1]

    @property
    def rc_in_pwm(self) -> tuple[int, ...]:
        return tuple(self._radio_in)

    def _rc(self, channel: int) -> tuple[int, int, int, int, bool]:
        """(RCn_MIN, RCn_TRIM, RCn_MAX, RCn_DZ, RCn_REVERSED), cached per parameter version."""
        self._fresh_cache()
        limits = self._rc_cache.get(channel)
        if limits is None:
            n = channel
            limits = self._rc_cache[channel] = (
                self._pi(f"RC{n}_MIN"),
                self._pi(f"RC{n}_TRIM"),
                self._pi(f"RC{n}_MAX"),
                self._pi(f"RC{n}_DZ"),
                bool(self._pi(f"RC{n}_REVERSED")),
            )
        return limits

    def _control_in_angle(self, channel: int, high_in: int) -> int:
        """RC_Channel::pwm_to_angle_dz_trim, integer arithmetic as in C."""
        rmin, trim, rmax, dz, rev = self._rc(channel)
        mul = -1 if rev else 1
        trim_high, trim_low = trim + dz, trim - dz
        r_in = int(_constrain(self._radio_in[channel - 1], rmin, rmax))
        if r_in > trim_high and rmax != trim_high:
            return mul * _trunc_div(high_in * (r_in - trim_high), rmax - trim_high)
        if r_in < trim_low and trim_low != rmin:
            return mul * _trunc_div(high_in * (r_in - trim_low), trim_low - rmin)
        return 0

    def _norm_input_dz(self, channel: int) -> float:
        rmin, trim, rmax, dz, rev = self._rc(channel)
        mul = -1.0 if rev else 1.0
        radio_in = self._radio_in[channel - 1]
        dz_min, dz_max = trim - dz, trim + dz
        if radio_in < dz_min and dz_min > rmin:
            ret = mul * (radio_in - dz_min) / (dz_min - rmin)
        elif radio_in > dz_max and rmax > dz_max:
            ret = mul * (radio_in - dz_max) / (rmax - dz_max)
        else:
            ret = 0.0
        return _constrain(ret, -1.0, 1.0)

    # ------------------------------------------------------------------ pilot input
    def _pilot_input(self) -> tuple[float, float]:
        """Mode::get_pilot_input -> (steering cd -4500..4500, throttle % -100..100)."""
        steer_type = self._pi("PILOT_STEER_TYPE")
        if steer_type == 1:  # TWO_PADDLES
            left = self._norm_input_dz(1)
            right = self._norm_input_dz(3)
            return (left - right) * 0.5 * 4500.0, 0.5 * (left + right) * 100.0
        throttle = float(self._control_in_angle(3, 100))
        steering = float(self._control_in_angle(1, 4500))
        if steer_type == 3:  # DIR_UNCHANGED_WHEN_REVERSING
            return steering, throttle
        return (-steering if throttle < 0 else steering), throttle

    def _slew_limited(self, throttle_pct: float, dt_s: float) -> float:
        slew = self._pi("MOT_SLEWRATE")
        if slew <= 0:
            return throttle_pct
        step = slew * dt_s
        return _constrain(throttle_pct, self._throttle_prev_pct - step, self._throttle_prev_pct + step)

    def _pilot_desired(self, dt_s: float) -> tuple[float, float]:
        """Mode::get_pilot_desired_steering_and_throttle."""
        steering, throttle = self._pilot_input()
        if self._have_skid_steering():
            sat = abs(_constrain(steering / 4500.0, -1, 1)) + abs(_constrain(throttle * 0.01, -1, 1))
            if sat > 1.0:
                steering /= sat
                throttle /= sat
        limited = self._slew_limited(throttle, dt_s)
        if (throttle < 0) != (limited < 0) and self._pi("PILOT_STEER_TYPE") in (0, 2):
            steering = -steering
        return steering, limited

    # ------------------------------------------------------------------ navigation
    def _navigate(self, target_ne_m: tuple[float, float], speed_m_s: float) -> tuple[float, float, float]:
        """Simple pursuit: heading to the target, turn rate from ATC_STR_ANG_P, throttle
        from CRUISE_THROTTLE scaled by speed.  Returns (steering cd, throttle %, distance m)."""
        dn = target_ne_m[0] - self.nav.north_m
        de = target_ne_m[1] - self.nav.east_m
        distance_m = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        err = wrap_pi(bearing - self.nav.heading_rad)
        rate_max = math.radians(max(self._p("ATC_STR_RAT_MAX"), 1.0))
        desired_rate = _constrain(self._p("ATC_STR_ANG_P") * err, -rate_max, rate_max)
        steer = self._p("ATC_STR_RAT_FF") * desired_rate + self._p("ATC_STR_RAT_P") * (desired_rate - self.nav.yaw_rate_rad_s)
        steering_cd = _constrain(steer, -1.0, 1.0) * 4500.0
        cruise_speed = max(self._p("CRUISE_SPEED"), 0.1)
        cruise_thr = self._p("CRUISE_THROTTLE")
        # slow down when pointing away and on the final approach
        speed = speed_m_s * max(0.0, math.cos(err)) * _constrain(distance_m / 3.0, 0.2, 1.0)
        throttle = cruise_thr * speed / cruise_speed + 100.0 * self._p("ATC_SPEED_P") * (speed - self.nav.ground_speed_m_s)
        return steering_cd, _constrain(throttle, -100.0, 100.0), distance_m

    def _mission_target(self) -> tuple[tuple[float, float], float] | None:
        """(target NE, acceptance radius) of the current NAV_WAYPOINT, skipping others."""
        while 1 <= self.mission_current < len(self._mission):
            item = self._mission[self.mission_current]
            if item.command == CMD_NAV_WAYPOINT:
                radius = item.param2 if item.param2 > 0 else self._p("WP_RADIUS")
                return self.local_ne_m(item.lat_deg, item.lon_deg), radius
            self.mission_current += 1  # unsupported items are skipped
        return None

    def _auto_speed(self, rtl: bool) -> float:
        if rtl and self._p("RTL_SPEED") > 0:
            return self._p("RTL_SPEED")
        wp_speed = self._p("WP_SPEED")
        return wp_speed if wp_speed > 0 else self._p("CRUISE_SPEED")

    def _mode_outputs(self, dt_s: float) -> tuple[float, float]:
        """(steering cd, throttle %) that the current mode asks of the motors."""
        if self.mode in _STICK_MODES:
            return self._pilot_desired(dt_s)
        if self.mode == Mode.AUTO and not self._mission_complete:
            target = self._mission_target()
            if target is not None:
                (ne, radius) = target
                steering, throttle, distance = self._navigate(ne, self._auto_speed(False))
                if distance <= radius:
                    self._text(MAV_SEVERITY_INFO, f"Reached waypoint #{self.mission_current} dist {distance:.0f}m")
                    if self.mission_current + 1 < len(self._mission):
                        self.mission_current += 1
                    else:
                        self._mission_complete = True
                        self._text(MAV_SEVERITY_INFO, "Mission Complete")
                return steering, throttle
            self._mission_complete = True
        if self.mode == Mode.RTL:
            steering, throttle, distance = self._navigate((0.0, 0.0), self._auto_speed(True))
            if distance > self._p("WP_RADIUS"):
                return steering, throttle
        if self.mode == Mode.GUIDED and self._guided_target_ne_m is not None:
            steering, throttle, distance = self._navigate(self._guided_target_ne_m, self._auto_speed(False))
            if distance > self._p("WP_RADIUS"):
                return steering, throttle
        return 0.0, 0.0  # HOLD, INITIALISING, arrived: stop, centre steering

    # ------------------------------------------------------------------ failsafe
    def _failsafe_trigger(self, t_s: float, event: int, name: str, on: bool) -> None:
        fs = self._failsafe
        old_bits = fs.bits
        fs.bits = fs.bits | event if on else fs.bits & ~event
        if old_bits == 0 and fs.bits != 0:
            fs.start_t_s = t_s
        if fs.triggered != 0 and fs.bits == 0:
            self._text(MAV_SEVERITY_INFO, f"{name} Failsafe Cleared")
        fs.triggered &= fs.bits
        in_hold_ok = self.mode != Mode.HOLD or bool(self._pi("FS_OPTIONS") & FS_OPTION_ACTIVE_IN_HOLD)
        if fs.triggered == 0 and fs.bits != 0 and t_s - fs.start_t_s > self._p("FS_TIMEOUT") and self.mode != Mode.RTL and in_hold_ok:
            fs.triggered = fs.bits
            self._text(MAV_SEVERITY_WARNING, f"{name} Failsafe")
            self.clear_overrides()
            if self.mode == Mode.AUTO and self._pi("FS_GCS_ENABLE") == 2:
                self._text(MAV_SEVERITY_WARNING, "Failsafe - Continuing Auto Mode")
                return
            action = self._pi("FS_ACTION")
            if action == FS_ACTION_TERMINATE:
                self.disarm(t_s)
                return
            if action in (1, 3) and self.set_mode(t_s, Mode.RTL):
                return
            if action in (1, 2, 3, 4, FS_ACTION_LOITER_OR_HOLD):  # no LOITER here: Hold
                self.set_mode(t_s, Mode.HOLD)

    def _gcs_failsafe_check(self, t_s: float) -> None:
        if self._pi("FS_GCS_ENABLE") == 0 or self._gcs_last_seen_t_s is None:
            return
        lost = t_s - self._gcs_last_seen_t_s >= max(self._p("FS_GCS_TIMEOUT"), 0.0)
        self._failsafe_trigger(t_s, FAILSAFE_EVENT_GCS, "GCS", lost)

    @property
    def failsafe_active(self) -> bool:
        return self._failsafe.triggered != 0

    # ------------------------------------------------------------------ motors and outputs
    def _have_skid_steering(self) -> bool:
        return FUNC_THROTTLE_LEFT in self._functions and FUNC_THROTTLE_RIGHT in self._functions

    def _scaled_throttle(self, throttle_pct: float) -> float:
        """AP_MotorsUGV::get_scaled_throttle: MOT_THR_MIN and MOT_THST_EXPO."""
        if throttle_pct == 0.0:
            return 0.0
        thr_min = self._pi("MOT_THR_MIN")
        if thr_min > 0:
            sign = -1.0 if throttle_pct < 0 else 1.0
            throttle_pct = sign * thr_min + throttle_pct * (100.0 - thr_min) * 0.01
        expo = self._p("MOT_THST_EXPO")
        if expo == 0.0 or not -1.0 <= expo <= 1.0:
            return throttle_pct
        sign = -1.0 if throttle_pct < 0 else 1.0
        t = abs(_constrain(throttle_pct, -100.0, 100.0)) * 0.01
        return 100.0 * sign * ((expo - 1.0) + math.sqrt(max((1.0 - expo) ** 2 + 4.0 * expo * t, 0.0))) / (2.0 * expo)

    def _skid_mix(self, steering_cd: float, throttle_pct: float) -> tuple[float, float]:
        return skid_steer_mix(
            _constrain(steering_cd, -4500.0, 4500.0) / 4500.0,
            throttle_pct * 0.01,
            self._p("MOT_STR_THR_MIX"),
            self._p("MOT_THST_ASYM"),
        )

    def _servo_limits(self, output: int) -> tuple[int, int, int, bool]:
        """(SERVOn_MIN, SERVOn_TRIM, SERVOn_MAX, SERVOn_REVERSED), cached per parameter version."""
        self._fresh_cache()
        limits = self._servo_cache.get(output)
        if limits is None:
            n = output
            limits = self._servo_cache[output] = (
                self._pi(f"SERVO{n}_MIN"),
                self._pi(f"SERVO{n}_TRIM"),
                self._pi(f"SERVO{n}_MAX"),
                bool(self._pi(f"SERVO{n}_REVERSED")),
            )
        return limits

    def _pwm_from_angle(self, output: int, scaled: float, high_out: float) -> int:
        """SRV_Channel::pwm_from_angle."""
        smin, trim, smax, rev = self._servo_limits(output)
        if rev:
            scaled = -scaled
        scaled = _constrain(scaled, -high_out, high_out)
        if scaled > 0:
            return trim + int(scaled * (smax - trim) / high_out)
        return trim - int(-scaled * (trim - smin) / high_out)

    def _output_servos(self) -> None:
        """Compute every output's PWM from the motors' state and the RC input."""
        armed = self.armed
        safe_disarm = self._pi("MOT_SAFE_DISARM") != 0
        skid = self._have_skid_steering()
        left = right = 0.0
        if skid and armed:
            left, right = self._skid_mix(self._steering_cd, self._throttle_pct)
        for i, function in enumerate(self._functions):
            output = i + 1
            ch = self._servos[i]
            if function in (FUNC_THROTTLE_LEFT, FUNC_THROTTLE_RIGHT, FUNC_THROTTLE, FUNC_GROUND_STEERING):
                ch.pwm_set_by_command = False  # the mixer writes these outputs every loop
                if function == FUNC_GROUND_STEERING:
                    steering = self._steering_cd if not (armed and self._throttle_pct < 0) else -self._steering_cd
                    ch.pwm = self._pwm_from_angle(output, _constrain(steering, -4500, 4500), 4500.0)
                elif not armed or (function != FUNC_THROTTLE and not skid):
                    ch.pwm = 0 if safe_disarm else self._servo_limits(output)[1]
                elif function == FUNC_THROTTLE:
                    ch.pwm = self._pwm_from_angle(output, self._scaled_throttle(self._throttle_pct), 100.0)
                else:
                    side = left if function == FUNC_THROTTLE_LEFT else right
                    ch.pwm = self._pwm_from_angle(output, self._scaled_throttle(100.0 * side) * 10.0, 1000.0)
            elif servo_function_is_passthrough(function):
                source = output if function == FUNC_RC_PASSTHRU else function - FUNC_RCIN1 + 1
                radio_in = self._radio_in[source - 1] if source <= NUM_RC_CHANNELS else 0
                if not ch.ignore_small_rcin_changes:
                    ch.pwm = radio_in
                    ch.previous_radio_in = radio_in
                elif abs(radio_in - ch.previous_radio_in) > self._rc(source)[3]:
                    ch.pwm = radio_in
                    ch.ignore_small_rcin_changes = False
                    ch.previous_radio_in = radio_in
            elif function == FUNC_DISABLED:
                if not ch.pwm_set_by_command:
                    ch.pwm = 0
            # other functions are not emulated: the output keeps its last value

    def step(self, t_s: float) -> None:
        """Run one controller loop at simulated time ``t_s`` (non-decreasing)."""
        if not math.isfinite(t_s):
            raise FcError(f"t_s = {t_s} is not finite")
        if self._last_step_t_s is not None and t_s < self._last_step_t_s:
            raise FcError(f"t_s = {t_s} went backwards from {self._last_step_t_s}")
        dt_s = 0.0 if self._last_step_t_s is None else t_s - self._last_step_t_s
        self._last_step_t_s = t_s
        second = int(t_s)
        if second != self._functions_second:  # Rover's 1 Hz output-map refresh
            self._functions_second = second
            self._functions = self._read_functions()
        self._update_radio_in(t_s)
        self._gcs_failsafe_check(t_s)
        if not self.ekf_origin_set and self.home is not None and t_s >= EKF_ORIGIN_DELAY_S:
            self.ekf_origin_set = True
            self._text(MAV_SEVERITY_INFO, "EKF3 IMU0 origin set")
        if self.mode == Mode.INITIALISING and self.home is not None:
            initial = self._pi("INITIAL_MODE")
            self._enter_mode(Mode(initial) if initial in {m.value for m in SUPPORTED_MODES} else Mode.MANUAL)
        steering_cd, throttle_pct = self._mode_outputs(dt_s)
        # AP_MotorsUGV::set_throttle (only when armed) and output(): slew limit
        thr_max = float(_constrain(self._pi("MOT_THR_MAX"), 5, 100))
        self._throttle_pct = _constrain(throttle_pct, -thr_max, thr_max) if self.armed else 0.0
        self._throttle_pct = self._slew_limited(self._throttle_pct, dt_s)
        self._throttle_prev_pct = self._throttle_pct
        self._steering_cd = steering_cd
        self._output_servos()

    # ------------------------------------------------------------------ outputs
    @property
    def servo_pwm(self) -> tuple[int, ...]:
        """PWM on the pins of outputs 1..16 after the mixer (0 = no pulses): with the safety
        on, outputs outside ``BRD_SAFETY_MASK`` send none."""
        if not self.safety_on:
            return tuple(ch.pwm for ch in self._servos)
        mask = self._pi("BRD_SAFETY_MASK")
        return tuple(ch.pwm if mask & (1 << i) else 0 for i, ch in enumerate(self._servos))

    @property
    def throttle_pct(self) -> float:
        """The motors' throttle demand after the slew limit, -100..100."""
        return self._throttle_pct

    @property
    def steering_cd(self) -> float:
        return self._steering_cd

    def pwm_to_thrust_pct(self, output: int, pwm: int) -> float:
        """Thrust percent an ESC on ``output`` makes of ``pwm`` (0 = no pulses -> 0)."""
        if pwm <= 0:
            return 0.0
        smin, trim, smax, rev = self._servo_limits(output)
        if pwm >= trim:
            pct = 100.0 * (pwm - trim) / (smax - trim) if smax > trim else 0.0
        else:
            pct = 100.0 * (pwm - trim) / (trim - smin) if trim > smin else 0.0
        if rev:
            pct = -pct
        return _constrain(pct, -100.0, 100.0)

    def thrust_pct(self) -> tuple[float, float]:
        """(port, starboard) thrust percent, -100..100, from the ESC outputs' PWM."""
        port, stbd = self.config.port_esc_output, self.config.stbd_esc_output
        pins = self.servo_pwm if self.safety_on else None
        return (
            self.pwm_to_thrust_pct(port, pins[port - 1] if pins else self._servos[port - 1].pwm),
            self.pwm_to_thrust_pct(stbd, pins[stbd - 1] if pins else self._servos[stbd - 1].pwm),
        )

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode: custom mode enabled, plus safety-armed when armed."""
        flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in _STICK_MODES:
            flags |= 64  # MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in _POSITION_MODES:
            flags |= 8  # MAV_MODE_FLAG_GUIDED_ENABLED, as Rover reports autopilot modes
        if self.armed:
            flags |= 128  # MAV_MODE_FLAG_SAFETY_ARMED
        return flags

