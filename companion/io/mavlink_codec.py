"""Decoding MAVLink's scaled integers once, and encoding OBSTACLE_DISTANCE.

Everything here is pure: it takes pymavlink message objects (or numbers) and returns
SI values.  ``UINT16_MAX`` and other "unknown" markers become ``None``.  A message whose
numbers cannot be real (NaN or infinite angles, a latitude beyond ±90°) decodes to
``None`` as a whole: a frame can pass its CRC and still carry garbage, and one NaN fed
to a filter would poison every estimate after it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.frames import ccw_to_cw_bearings_deg

UINT16_MAX = 65535
INT16_MAX = 32767
GRAVITY_M_S2 = 9.80665
MAV_MODE_FLAG_SAFETY_ARMED = 128


@dataclass(frozen=True, slots=True)
class Heartbeat:
    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    custom_mode: int
    armed: bool


@dataclass(frozen=True, slots=True)
class GpsSample:
    t_s: float  # from the flight controller's clock
    lat_deg: float
    lon_deg: float
    alt_m: float
    fix_type: int
    has_fix: bool
    hdop: float | None
    speed_m_s: float | None
    course_deg: float | None  # course over ground, not heading
    satellites: int | None


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    t_s: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float  # yaw, clockwise from north, [-pi, pi)
    yaw_rate_rad_s: float


@dataclass(frozen=True, slots=True)
class ImuSample:
    t_s: float
    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]


def decode_heartbeat(msg) -> Heartbeat:
    return Heartbeat(msg.get_srcSystem(), msg.get_srcComponent(), int(msg.type), int(msg.autopilot),
                     int(msg.custom_mode), bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def decode_gps_raw_int(msg, t_s: float) -> GpsSample | None:
    """GPS_RAW_INT: degE7, mm, cm/s, cdeg; eph in cm (UINT16_MAX unknown).

    None: an impossible position, or exactly 0°, 0° (what an autopilot sends before it has
    a position: ArduPilot's GLOBAL_POSITION_INT until its EKF origin is set).
    """
    lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (msg.lat == 0 and msg.lon == 0):
        return None
    vel = None if msg.vel == UINT16_MAX else msg.vel / 100.0
    cog = None if msg.cog == UINT16_MAX else msg.cog / 100.0
    hdop = None if msg.eph == UINT16_MAX else msg.eph / 100.0
    sats = None if msg.satellites_visible == 255 else int(msg.satellites_visible)
    return GpsSample(t_s, lat, lon, msg.alt / 1000.0, int(msg.fix_type), msg.fix_type >= 3,
                     hdop, vel, cog, sats)


def decode_attitude(msg) -> AttitudeSample | None:
    """ATTITUDE: radians, yaw clockwise from north (NED), time_boot_ms.  None: non-finite angles."""
    if not _finite(msg.roll, msg.pitch, msg.yaw, msg.yawspeed):
        return None
    heading = (msg.yaw + math.pi) % (2.0 * math.pi) - math.pi
    return AttitudeSample(msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, heading, msg.yawspeed)


def decode_scaled_imu(msg) -> ImuSample:
    """SCALED_IMU: acceleration in mG, rates in mrad/s (FRD body frame); int16 fields, always finite."""
    g = GRAVITY_M_S2 / 1000.0
    return ImuSample(msg.time_boot_ms / 1000.0, (msg.xacc * g, msg.yacc * g, msg.zacc * g),
                     (msg.xgyro / 1000.0, msg.ygyro / 1000.0, msg.zgyro / 1000.0))


@dataclass(frozen=True, slots=True)
class MissionCurrent:
    seq: int
    total: int | None  # items after home; None: not reported (0 on the wire) or no mission (UINT16_MAX)
    mission_id: int  # 0: not reported


def _payload(msg) -> bytes:
    """The payload bytes of a MAVLink 2 frame, with the zeros MAVLink 2 trims put back."""
    buf = bytes(msg.get_msgbuf() or b"")
    if len(buf) < 10 or buf[0] != 0xFD:
        return b""
    return buf[10:10 + buf[1]]


def decode_mission_current(msg) -> MissionCurrent:
    """MISSION_CURRENT (42), with ``mission_id`` read from the frame when the dialect lacks it.

    ``mission_id`` (a MAVLink 2 extension: a CRC of the mission plan, changing on every
    upload) sits after ``seq``, ``total``, ``mission_state`` and ``mission_mode`` in the
    payload; pymavlink releases built from older message definitions drop the bytes they do
    not know, so it is taken from the raw frame at offset 6.
    """
    mission_id = getattr(msg, "mission_id", None)
    if mission_id is None:
        payload = _payload(msg).ljust(10, b"\x00")
        mission_id = int.from_bytes(payload[6:10], "little")
    total = getattr(msg, "total", 0)
    return MissionCurrent(int(msg.seq), None if total in (0, UINT16_MAX, None) else int(total), int(mission_id))


@dataclass(frozen=True, slots=True)
class ObstacleDistance:
    """The fields of OBSTACLE_DISTANCE (330) for a 72-sector proximity radar."""

    distances_cm: list[int]
    increment_deg: float
    angle_offset_deg: float
    min_distance_cm: int
    max_distance_cm: int


def obstacle_distance_sectors(angles_ccw_deg, ranges_m, range_min_m: float, range_max_m: float, n_sectors: int = 72) -> ObstacleDistance:
    """Fold a scan into OBSTACLE_DISTANCE sectors (MAV_FRAME_BODY_FRD, clockwise).

    Sector k covers bearings [k·5° - 2.5°, k·5° + 2.5°) clockwise from the bow, centred
    on k·5°; its value is the nearest return inside it in cm, or ``max_distance + 1``
    when it saw nothing (ArduPilot drops 0 and 65535, which would mean "unknown").

    ArduPilot (AP_Proximity_MAV) reads element j as the distance *at* the bearing
    ``angle_offset + j × increment`` clockwise from the bow, so sectors centred on
    0°, 5°, 10°… are sent with ``angle_offset = 0``.  (An offset of -2.5° would shift
    every obstacle 2.5° to port: a buoy at 22° to starboard would show at 17.5°.)
    """
    inc = 360.0 / n_sectors
    angles = np.asarray(angles_ccw_deg, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    bearing_cw = ccw_to_cw_bearings_deg(angles)
    sector = np.floor(((bearing_cw + 0.5 * inc) % 360.0) / inc).astype(int) % n_sectors
    ok = np.isfinite(ranges) & (ranges >= range_min_m) & (ranges <= range_max_m)
    min_cm, max_cm = int(round(range_min_m * 100)), int(round(range_max_m * 100))
    nearest = np.full(n_sectors, np.inf)
    np.minimum.at(nearest, sector[ok], ranges[ok])
    out = np.where(np.isfinite(nearest), np.clip(np.round(nearest * 100.0), min_cm, max_cm), max_cm + 1).astype(int)
    return ObstacleDistance(out.tolist(), inc, 0.0, min_cm, max_cm)


def param_id_text(raw: Any) -> str:
    """A PARAM_* ``param_id`` (bytes or str, NUL-padded to 16) as a plain name."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")


# AIS_FLAGS (MAVLink common.xml) that the decoder reads.
AIS_FLAGS_VALID_COG = 2
AIS_FLAGS_VALID_VELOCITY = 4
AIS_FLAGS_HIGH_VELOCITY = 8
AIS_FLAGS_VALID_DIMENSIONS = 64
AIS_FLAGS_VALID_CALLSIGN = 2048
AIS_FLAGS_VALID_NAME = 4096


@dataclass(frozen=True, slots=True)
class AisVesselSample:
    """AIS_VESSEL (id 301) in SI units.  ``cog_deg``/``sog_m_s`` None where the flags say
    they are not valid; ``length_m``/``beam_m`` None without valid dimensions; ``age_s``
    the message's time since last contact."""

    mmsi: int
    lat_deg: float
    lon_deg: float
    cog_deg: float | None
    sog_m_s: float | None
    heading_deg: float | None
    length_m: float | None
    beam_m: float | None
    name: str
    callsign: str
    age_s: float


def _text(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].rstrip("@ ").strip()


def decode_ais_vessel(msg) -> AisVesselSample | None:
    """AIS_VESSEL: lat/lon degE7, COG and heading cdeg (36000 or more: unknown), velocity
    cm/s, dimensions m from the reference point.  None: an impossible position, exactly
    0°, 0°, or no MMSI.  A high velocity (over 102.2 knots, a code rather than a speed)
    counts as unknown."""
    lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (msg.lat == 0 and msg.lon == 0) or msg.MMSI == 0:
        return None
    flags = int(msg.flags)
    cog = msg.COG / 100.0 if flags & AIS_FLAGS_VALID_COG and msg.COG < 36000 else None
    sog = (msg.velocity / 100.0 if flags & AIS_FLAGS_VALID_VELOCITY and not flags & AIS_FLAGS_HIGH_VELOCITY
           else None)
    heading = msg.heading / 100.0 if msg.heading < 36000 else None
    length = beam = None
    if flags & AIS_FLAGS_VALID_DIMENSIONS and msg.dimension_bow + msg.dimension_stern > 0:
        length = float(msg.dimension_bow + msg.dimension_stern)
        beam = float(msg.dimension_port + msg.dimension_starboard)
    return AisVesselSample(int(msg.MMSI), lat, lon, cog, sog, heading, length, beam or None,
                           _text(msg.name) if flags & AIS_FLAGS_VALID_NAME else "",
                           _text(msg.callsign) if flags & AIS_FLAGS_VALID_CALLSIGN else "", float(msg.tslc))
