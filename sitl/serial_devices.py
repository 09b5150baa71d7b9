"""Emulated serial sensors of the boat: an NMEA 0183 GPS, a WitMotion WT901 IMU, an RPLidar.

Each device is a pseudo-terminal (``os.openpty``, raw mode) that speaks the real part's
wire protocol, so the companion's serial drivers -- or any third-party tool -- can open it
as if it were a USB adapter.  The cycle, driven by the SITL main loop::

    devices = SerialDevices(lidar_link="/tmp/boat-lidar", gps_link=..., imu_link=...)
    every physics step:  devices.publish_gps(t_s, ...)    # decimated to gps_rate_hz (10 Hz)
                         devices.publish_imu(t_s, ...)    # decimated to imu_rate_hz
                         devices.poll()                   # answer RPLidar requests
    every revolution:    devices.publish_scan(t_s, angles_ccw_deg, ranges_m)
    at the end:          devices.close()

Nothing here ever blocks the simulator: output goes to a bounded queue per device that is
drained with non-blocking writes; when a client does not read and the queue is full, new
frames are dropped whole and counted in :attr:`SerialDevices.dropped_bytes`.  Nothing is
encoded for a device that no client has open (the pty reports a hang-up) or whose client
has stopped reading, so idle devices cost the simulator next to nothing
(:attr:`SerialDevices.skipped_frames`).  :meth:`SerialDevices.set_lidar_outage` fails the
LiDAR for fault-injection tests.

The pure encoders (:func:`encode_gga`, :func:`encode_rmc`, :func:`encode_vtg`,
:func:`encode_wit_packets`, :func:`encode_rplidar_nodes`, :func:`encode_express_capsule`)
and the :class:`RplidarDevice` request/response state machine carry no I/O and can be
tested on their own.  The protocol facts (field layouts, scalings, the clockwise angle of
the RPLidar) are written down in ``docs/serial-devices.md``.

Frames and conventions
    The SITL's LiDAR model gives beams counter-clockwise from the bow (the paper's
    convention, section 2.2); a real RPLidar reports angles growing **clockwise** seen from
    above.  :func:`ccw_to_device_cw_deg` is the one place where the SITL converts.
    The IMU is given attitude, rates and specific force in NED/FRD; the WitMotion module
    reports them in its own right-handed X-forward, Y-left, Z-up frame, converted in
    :func:`encode_wit_packets`.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import logging
import math
import os
import select
import struct
import termios
import threading
import tty
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_UTC_EPOCH_S",
    "KNOTS_PER_M_S",
    "RplidarDevice",
    "RplidarIdentity",
    "SerialDeviceError",
    "SerialDevices",
    "WIT_G_M_S2",
    "ccw_to_device_cw_deg",
    "encode_express_capsule",
    "encode_gga",
    "encode_rmc",
    "encode_rplidar_nodes",
    "encode_vtg",
    "encode_wit_packet",
    "encode_wit_packets",
    "nmea_checksum",
]

_log = logging.getLogger(__name__)

DEVICE_NAMES = ("gps", "imu", "lidar")

DEFAULT_UTC_EPOCH_S = 1_596_240_000.0
"""UTC time (POSIX s) of simulated time 0: 2020-08-01T00:00:00Z, fixed so runs repeat."""

KNOTS_PER_M_S = 3600.0 / 1852.0
"""Knots in one m/s (1 international nautical mile = 1852 m)."""

KMH_PER_M_S = 3.6


class SerialDeviceError(ValueError):
    """A value given to an emulated serial device is out of range or not finite."""


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise SerialDeviceError(f"{name} must be finite, got {value!r}")
    return value


# --------------------------------------------------------------------------------------
# NMEA 0183 GPS
# --------------------------------------------------------------------------------------


def nmea_checksum(body: str) -> int:
    """XOR of every character between ``$`` and ``*`` of an NMEA 0183 sentence.

    Parameters
    ----------
    body : str
        The sentence without ``$``, ``*``, checksum and line end, e.g. ``"GPGGA,..."``.

    Returns
    -------
    int
        The checksum, 0..255 (written as two upper-case hex digits after ``*``).
    """
    checksum = 0
    for char in body.encode("ascii"):
        checksum ^= char
    return checksum


def _sentence(body: str) -> bytes:
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


def _utc_fields(utc_s: float) -> tuple[str, str]:
    """``hhmmss.ss`` and ``ddmmyy`` of a POSIX time, rounded once to 0.01 s."""
    utc_s = _check_finite("utc_s", utc_s)
    centis = round(utc_s * 100.0)
    days, centis_of_day = divmod(centis, 86_400 * 100)
    seconds, centis = divmod(centis_of_day, 100)
    hours, rem = divmod(seconds, 3600)
    minutes, secs = divmod(rem, 60)
    date = _dt.date(1970, 1, 1) + _dt.timedelta(days=days)
    return (
        f"{hours:02d}{minutes:02d}{secs:02d}.{centis:02d}",
        f"{date.day:02d}{date.month:02d}{date.year % 100:02d}",
    )


def _angle_dm(value_deg: float, deg_digits: int) -> str:
    """Degrees and minutes ``d..dmm.mmmmm`` (1e-5 minute, about 1.9 cm of latitude)."""
    units = round(abs(value_deg) * 60.0 * 100_000)  # 1e-5 minute, rounded once
    degrees, minute_units = divmod(units, 60 * 100_000)
    minutes, frac = divmod(minute_units, 100_000)
    return f"{degrees:0{deg_digits}d}{minutes:02d}.{frac:05d}"


def _lat_lon_fields(lat_deg: float, lon_deg: float) -> str:
    lat_deg = _check_finite("lat_deg", lat_deg)
    lon_deg = _check_finite("lon_deg", lon_deg)
    if not -90.0 <= lat_deg <= 90.0:
        raise SerialDeviceError(f"lat_deg must be in [-90, 90], got {lat_deg!r}")
    if not -180.0 <= lon_deg <= 180.0:
        raise SerialDeviceError(f"lon_deg must be in [-180, 180], got {lon_deg!r}")
    return (
        f"{_angle_dm(lat_deg, 2)},{'N' if lat_deg >= 0.0 else 'S'},"
        f"{_angle_dm(lon_deg, 3)},{'E' if lon_deg >= 0.0 else 'W'}"
    )


def _speed_course(speed_m_s: float, course_deg: float) -> tuple[float, float]:
    speed_m_s = _check_finite("speed_m_s", speed_m_s)
    course_deg = _check_finite("course_deg", course_deg)
    if speed_m_s < 0.0:
        raise SerialDeviceError(
            f"speed_m_s is a speed over ground (>= 0, with course_deg the direction of "
            f"motion), got {speed_m_s!r}"
        )
    course_deg = course_deg % 360.0
    if round(course_deg, 2) >= 360.0:
        course_deg = 0.0
    return speed_m_s, course_deg


def encode_gga(
    utc_s: float,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    fix_quality: int = 1,
    num_sats: int = 10,
    hdop: float = 0.9,
    *,
    geoid_sep_m: float = 0.0,
    talker: str = "GP",
) -> bytes:
    """One GGA sentence (time, position, fix quality, satellites, HDOP, altitude).

    Parameters
    ----------
    utc_s : float
        UTC time of the fix, POSIX seconds (written as ``hhmmss.ss``).
    lat_deg, lon_deg : float
        WGS-84 latitude (north positive) and longitude (east positive), degrees.
    alt_m : float
        Antenna altitude above mean sea level, m.
    fix_quality : int
        0 no fix, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 0..9.  With 0 the position,
        altitude and geoid fields are left empty, as receivers do.
    num_sats : int
        Satellites used, 0..99.
    hdop : float
        Horizontal dilution of precision (>= 0).
    geoid_sep_m : float
        Geoid separation (WGS-84 ellipsoid minus mean sea level), m.
    talker : str
        Two-letter talker id ("GP" GPS, "GN" multi-GNSS).

    Returns
    -------
    bytes
        ``$..GGA,...*hh\\r\\n`` in ASCII.
    """
    if not isinstance(fix_quality, (int, np.integer)) or not 0 <= fix_quality <= 9:
        raise SerialDeviceError(f"fix_quality must be an int in 0..9, got {fix_quality!r}")
    if not isinstance(num_sats, (int, np.integer)) or not 0 <= num_sats <= 99:
        raise SerialDeviceError(f"num_sats must be an int in 0..99, got {num_sats!r}")
    hdop = _check_finite("hdop", hdop)
    if hdop < 0.0:
        raise SerialDeviceError(f"hdop must be >= 0, got {hdop!r}")
    time_field, _ = _utc_fields(utc_s)
    if fix_quality == 0:
        body = f"{talker}GGA,{time_field},,,,,0,{num_sats:02d},{hdop:.2f},,,,,,"
    else:
        alt_m = _check_finite("alt_m", alt_m)
        geoid_sep_m = _check_finite("geoid_sep_m", geoid_sep_m)
        body = (
            f"{talker}GGA,{time_field},{_lat_lon_fields(lat_deg, lon_deg)},"
            f"{fix_quality},{num_sats:02d},{hdop:.2f},{alt_m:.2f},M,{geoid_sep_m:.2f},M,,"
        )
    return _sentence(body)


def encode_rmc(
    utc_s: float,
    lat_deg: float,
    lon_deg: float,
    speed_m_s: float,
    course_deg: float,
    fix: bool = True,
    *,
    talker: str = "GP",
) -> bytes:
    """One RMC sentence (NMEA 2.3 layout, with the mode indicator).

    Parameters
    ----------
    utc_s : float
        UTC time of the fix, POSIX seconds (``hhmmss.ss`` and the date ``ddmmyy``).
    lat_deg, lon_deg : float
        WGS-84 latitude and longitude, degrees.
    speed_m_s : float
        Speed over ground, m/s (>= 0), written in knots.
    course_deg : float
        Course over ground (direction of motion, not heading), degrees clockwise from
        true north; wrapped into [0, 360).
    fix : bool
        False writes status ``V`` (void), empty position/speed fields and mode ``N``.
    talker : str
        Two-letter talker id.

    Returns
    -------
    bytes
        ``$..RMC,...*hh\\r\\n`` in ASCII.
    """
    time_field, date_field = _utc_fields(utc_s)
    if not fix:
        return _sentence(f"{talker}RMC,{time_field},V,,,,,,,{date_field},,,N")
    speed_m_s, course_deg = _speed_course(speed_m_s, course_deg)
    body = (
        f"{talker}RMC,{time_field},A,{_lat_lon_fields(lat_deg, lon_deg)},"
        f"{speed_m_s * KNOTS_PER_M_S:.3f},{course_deg:.2f},{date_field},,,A"
    )
    return _sentence(body)


def encode_vtg(
    speed_m_s: float,
    course_deg: float,
    fix: bool = True,
    *,
    talker: str = "GP",
) -> bytes:
    """One VTG sentence: course over ground and speed over ground in knots and km/h.

    Parameters
    ----------
    speed_m_s : float
        Speed over ground, m/s (>= 0).
    course_deg : float
        Course over ground, degrees clockwise from true north (the magnetic course field
        is left empty).
    fix : bool
        False writes empty fields and mode ``N``.
    talker : str
        Two-letter talker id.

    Returns
    -------
    bytes
        ``$..VTG,...*hh\\r\\n`` in ASCII.
    """
    if not fix:
        return _sentence(f"{talker}VTG,,T,,M,,N,,K,N")
    speed_m_s, course_deg = _speed_course(speed_m_s, course_deg)
    body = (
        f"{talker}VTG,{course_deg:.2f},T,,M,{speed_m_s * KNOTS_PER_M_S:.3f},N,"
        f"{speed_m_s * KMH_PER_M_S:.3f},K,A"
    )
    return _sentence(body)


# --------------------------------------------------------------------------------------
# WitMotion WT901 / JY901
# --------------------------------------------------------------------------------------

WIT_HEADER = 0x55
WIT_ACCEL = 0x51
WIT_GYRO = 0x52
WIT_ANGLE = 0x53
WIT_MAG = 0x54
WIT_G_M_S2 = 9.8
"""The g of the WitMotion datasheet ("g is gravity acceleration, 9.8 m/s^2")."""
WIT_ACCEL_FULL_SCALE_G = 16.0
WIT_GYRO_FULL_SCALE_DEG_S = 2000.0
WIT_ANGLE_FULL_SCALE_DEG = 180.0
WIT_VERSION = 0x3C  # word 4 of the angle packet on current firmware: a version number


def _int16(value: float) -> int:
    """Round and saturate to int16, as the sensor saturates at full scale."""
    return int(min(32767, max(-32768, round(value))))


def encode_wit_packet(kind: int, words: Sequence[int]) -> bytes:
    """One 11-byte WitMotion packet: ``0x55 kind w0 w1 w2 w3 (int16 LE) sum``.

    Parameters
    ----------
    kind : int
        Packet type 0x50..0x5A (0x51 acceleration, 0x52 angular velocity, 0x53 angle,
        0x54 magnetic field).
    words : sequence of 4 int
        The four signed 16-bit data words, in -32768..32767.

    Returns
    -------
    bytes
        11 bytes; the last is the low byte of the sum of the first ten.
    """
    if not 0x50 <= kind <= 0x5A:
        raise SerialDeviceError(f"WitMotion packet type must be 0x50..0x5A, got {kind!r}")
    if len(words) != 4:
        raise SerialDeviceError(f"a WitMotion packet holds 4 words, got {len(words)}")
    body = bytearray((WIT_HEADER, kind))
    for word in words:
        if not -32768 <= int(word) <= 32767:
            raise SerialDeviceError(f"WitMotion word must fit int16, got {word!r}")
        body += int(word).to_bytes(2, "little", signed=True)
    body.append(sum(body) & 0xFF)
    return bytes(body)


def _wit_angle_word(angle_deg: float) -> int:
    wrapped = (angle_deg + 180.0) % 360.0 - 180.0  # [-180, 180)
    word = round(wrapped / WIT_ANGLE_FULL_SCALE_DEG * 32768.0)
    return -32768 if word >= 32768 else int(word)


def encode_wit_packets(
    roll_rad: float,
    pitch_rad: float,
    heading_rad: float,
    gyro_frd_rad_s: Sequence[float],
    accel_frd_m_s2: Sequence[float],
    *,
    temperature_c: float = 25.0,
    mag_frd_raw: Sequence[int] | None = None,
) -> bytes:
    """One output cycle of a WT901: acceleration, angular velocity, angle (and magnetic).

    The module's frame is right-handed X forward, Y left, Z up, with Z-Y-X Euler angles,
    so from NED/FRD: ``roll_wit = roll``, ``pitch_wit = -pitch``, ``yaw_wit = -heading``
    (yaw grows counter-clockwise seen from above), and vectors map ``(x, -y, -z)``.

    Parameters
    ----------
    roll_rad, pitch_rad : float
        Roll (starboard down positive) and pitch (bow up positive), rad.
    heading_rad : float
        Heading, clockwise from north, rad.
    gyro_frd_rad_s : sequence of 3 float
        Body rates about the FRD axes, rad/s (full scale +-2000 deg/s).
    accel_frd_m_s2 : sequence of 3 float
        Specific force along the FRD axes, m/s^2 (level at rest: (0, 0, -g));
        full scale +-16 g with g = 9.8 m/s^2.
    temperature_c : float
        Written in word 4 of the 0x51 and 0x52 packets as 0.01 degC.
    mag_frd_raw : sequence of 3 int, optional
        Magnetometer counts along FRD; when given, a 0x54 packet follows the angle.

    Returns
    -------
    bytes
        33 bytes (44 with the magnetometer).
    """
    values = [roll_rad, pitch_rad, heading_rad, *gyro_frd_rad_s, *accel_frd_m_s2, temperature_c]
    if len(values) != 10:
        raise SerialDeviceError("gyro_frd_rad_s and accel_frd_m_s2 need 3 components each")
    for value in values:
        _check_finite("IMU value", value)
    temp_word = _int16(temperature_c * 100.0)
    ax, ay, az = (float(a) / WIT_G_M_S2 for a in accel_frd_m_s2)
    accel_scale = 32768.0 / WIT_ACCEL_FULL_SCALE_G
    accel = (_int16(ax * accel_scale), _int16(-ay * accel_scale), _int16(-az * accel_scale))
    gx, gy, gz = (math.degrees(float(g)) for g in gyro_frd_rad_s)
    gyro_scale = 32768.0 / WIT_GYRO_FULL_SCALE_DEG_S
    gyro = (_int16(gx * gyro_scale), _int16(-gy * gyro_scale), _int16(-gz * gyro_scale))
    angle = (
        _wit_angle_word(math.degrees(roll_rad)),
        _wit_angle_word(-math.degrees(pitch_rad)),
        _wit_angle_word(-math.degrees(heading_rad)),
    )
    # the words are int16 by construction: pack directly (encode_wit_packet checks them)
    out = _wit_packet(WIT_ACCEL, *accel, temp_word) + _wit_packet(WIT_GYRO, *gyro, temp_word)
    out += _wit_packet(WIT_ANGLE, *angle, WIT_VERSION)
    if mag_frd_raw is not None:
        mx, my, mz = (int(m) for m in mag_frd_raw)
        out += encode_wit_packet(WIT_MAG, (_int16(mx), _int16(-my), _int16(-mz), temp_word))
    return out


_WIT_STRUCT = struct.Struct("<BBhhhh")


def _wit_packet(kind: int, w0: int, w1: int, w2: int, w3: int) -> bytes:
    """:func:`encode_wit_packet` without the checks, for words known to fit int16."""
    body = _WIT_STRUCT.pack(WIT_HEADER, kind, w0, w1, w2, w3)
    return body + bytes((sum(body) & 0xFF,))


# --------------------------------------------------------------------------------------
# RPLidar A1/A2
# --------------------------------------------------------------------------------------

RPLIDAR_SYNC = 0xA5
RPLIDAR_ANS_SYNC2 = 0x5A
RPLIDAR_CMD_STOP = 0x25
RPLIDAR_CMD_SCAN = 0x20
RPLIDAR_CMD_FORCE_SCAN = 0x21
RPLIDAR_CMD_RESET = 0x40
RPLIDAR_CMD_GET_INFO = 0x50
RPLIDAR_CMD_GET_HEALTH = 0x52
RPLIDAR_CMD_GET_SAMPLERATE = 0x59
RPLIDAR_CMD_EXPRESS_SCAN = 0x82
RPLIDAR_CMD_SET_MOTOR_PWM = 0xF0
RPLIDAR_CMDFLAG_HAS_PAYLOAD = 0x80
RPLIDAR_ANS_TYPE_DEVINFO = 0x04
RPLIDAR_ANS_TYPE_DEVHEALTH = 0x06
RPLIDAR_ANS_TYPE_SAMPLERATE = 0x15
RPLIDAR_ANS_TYPE_MEASUREMENT = 0x81
RPLIDAR_ANS_TYPE_CAPSULED = 0x82
RPLIDAR_MODE_SINGLE = 0
RPLIDAR_MODE_MULTI = 1
RPLIDAR_NODE_BYTES = 5
RPLIDAR_CAPSULE_BYTES = 84
RPLIDAR_CAPSULE_MEASUREMENTS = 32
_ANGLE_Q6_FULL = 360 * 64
_DIST_Q2_MAX = 0xFFFF
_CAPSULE_DIST_MM_MAX = 0x3FFF


def ccw_to_device_cw_deg(angles_ccw_deg: np.ndarray) -> np.ndarray:
    """Beam angles counter-clockwise from the bow -> the RPLidar's clockwise angles.

    The one place where the SITL converts the paper's LiDAR convention (section 2.2, beam
    index counter-clockwise) into the device's: ``angle_cw = (360 - angle_ccw) mod 360``.

    Parameters
    ----------
    angles_ccw_deg : np.ndarray, shape (n,)
        Degrees counter-clockwise from the bow, any range.

    Returns
    -------
    np.ndarray, shape (n,)
        Degrees clockwise from the bow seen from above, in [0, 360).
    """
    cw = np.mod(360.0 - np.asarray(angles_ccw_deg, dtype=float), 360.0)
    cw[cw >= 360.0] -= 360.0  # np.mod can round a tiny negative up to 360.0
    return cw


def _rplidar_descriptor(size: int, mode: int, ans_type: int) -> bytes:
    """Response descriptor ``A5 5A size(30 bit)|mode(2 bit) type``, 7 bytes."""
    return (
        bytes((RPLIDAR_SYNC, RPLIDAR_ANS_SYNC2))
        + ((size & 0x3FFF_FFFF) | (mode << 30)).to_bytes(4, "little")
        + bytes((ans_type,))
    )


def encode_rplidar_nodes(
    angles_cw_deg: np.ndarray,
    ranges_m: np.ndarray,
    qualities: np.ndarray,
    *,
    start_of_revolution: bool = True,
) -> bytes:
    """Standard-scan measurement nodes, 5 bytes each, in the order given.

    Node layout (little-endian)::

        byte 0     quality(6 bit) << 2 | !S << 1 | S     S = first node of a revolution
        bytes 1-2  angle_q6 << 1 | 1                     angle in 1/64 deg, check bit 1
        bytes 3-4  distance_q2                           distance in 1/4 mm, 0 = no return

    Parameters
    ----------
    angles_cw_deg : np.ndarray, shape (n,)
        Degrees clockwise from the device's forward mark, wrapped into [0, 360).
    ranges_m : np.ndarray, shape (n,)
        Range per node, m; ``nan``, non-finite, <= 0 or above 16.38375 m (the largest
        q2 value) encode as 0, "no return".
    qualities : np.ndarray, shape (n,)
        Quality per node, clipped to 0..63; forced to 0 where there is no return.
    start_of_revolution : bool
        Set S on the first node (the device does this on the first node of every
        revolution).

    Returns
    -------
    bytes
        ``5 * n`` bytes.
    """
    angles = np.asarray(angles_cw_deg, dtype=float)
    ranges = np.asarray(ranges_m, dtype=float)
    quality = np.asarray(qualities)
    if not (angles.shape == ranges.shape == quality.shape) or angles.ndim != 1:
        raise SerialDeviceError(
            f"angles, ranges and qualities must be 1-D of one length, got shapes "
            f"{angles.shape}, {ranges.shape}, {quality.shape}"
        )
    if not np.all(np.isfinite(angles)):
        raise SerialDeviceError(
            f"angles_cw_deg must be finite, got {angles[~np.isfinite(angles)][:3]}"
        )
    n = angles.size
    angle_q6 = np.mod(np.rint(np.mod(angles, 360.0) * 64.0).astype(np.int64), _ANGLE_Q6_FULL)
    with np.errstate(invalid="ignore"):
        dist_q2 = np.where(np.isfinite(ranges) & (ranges > 0.0), np.rint(ranges * 4000.0), 0.0)
    dist_q2 = np.where(dist_q2 > _DIST_Q2_MAX, 0.0, dist_q2).astype(np.int64)
    q = np.where(dist_q2 > 0, np.clip(quality.astype(np.int64), 0, 63), 0)
    start = np.zeros(n, dtype=np.int64)
    if n and start_of_revolution:
        start[0] = 1
    out = np.empty((n, RPLIDAR_NODE_BYTES), dtype=np.uint8)
    out[:, 0] = (q << 2) | ((1 - start) << 1) | start
    angle_word = (angle_q6 << 1) | 1
    out[:, 1] = angle_word & 0xFF
    out[:, 2] = angle_word >> 8
    out[:, 3] = dist_q2 & 0xFF
    out[:, 4] = dist_q2 >> 8
    return out.tobytes()


def encode_express_capsule(
    start_angle_cw_deg: float,
    distances_mm: Sequence[int],
    *,
    start_flag: bool = False,
) -> bytes:
    """One legacy express-scan capsule: 84 bytes holding 32 distances.

    Layout (little-endian)::

        byte 0      0xA << 4 | checksum & 0xF
        byte 1      0x5 << 4 | checksum >> 4
        bytes 2-3   start_angle_q6 | S << 15        S = first capsule after EXPRESS_SCAN
        16 cabins   u16 d1 << 2 | dtheta1[5:4], u16 d2 << 2 | dtheta2[5:4],
                    u8 dtheta1[3:0] | dtheta2[3:0] << 4

    with distances in mm (14 bit, 0 = no return) and the checksum the XOR of bytes
    2..83.  The angle compensations ``dtheta`` are written as 0: a client places the
    ``k``-th distance at ``start + k * (next_start - start) / 32``.

    Parameters
    ----------
    start_angle_cw_deg : float
        Angle of the capsule's first measurement, degrees clockwise, in [0, 360).
    distances_mm : sequence of 32 int
        Distances, mm, 0..16383.
    start_flag : bool
        The S bit.

    Returns
    -------
    bytes
        84 bytes.
    """
    if len(distances_mm) != RPLIDAR_CAPSULE_MEASUREMENTS:
        raise SerialDeviceError(f"a capsule holds 32 distances, got {len(distances_mm)}")
    angle_q6 = int(round(float(start_angle_cw_deg) % 360.0 * 64.0)) % _ANGLE_Q6_FULL
    body = bytearray((angle_q6 | (int(bool(start_flag)) << 15)).to_bytes(2, "little"))
    for i in range(0, RPLIDAR_CAPSULE_MEASUREMENTS, 2):
        d1, d2 = int(distances_mm[i]), int(distances_mm[i + 1])
        for d in (d1, d2):
            if not 0 <= d <= _CAPSULE_DIST_MM_MAX:
                raise SerialDeviceError(f"capsule distance must be 0..16383 mm, got {d!r}")
        body += (d1 << 2).to_bytes(2, "little") + (d2 << 2).to_bytes(2, "little") + b"\x00"
    checksum = 0
    for byte in body:
        checksum ^= byte
    return bytes((0xA0 | (checksum & 0x0F), 0x50 | (checksum >> 4))) + bytes(body)


@dataclass(frozen=True, slots=True)
class RplidarIdentity:
    """What GET_INFO, GET_HEALTH and GET_SAMPLERATE report.

    The defaults are an RPLidar A1M8 on firmware 1.20: express scan (firmware >= 1.17)
    without the configuration commands of firmware 1.24+, which are not emulated.
    """

    model: int = 0x18
    firmware_major: int = 1
    firmware_minor: int = 20
    hardware: int = 5
    serial_number: bytes = bytes.fromhex("5041535330303030304b41424f415431")
    health_status: int = 0  # 0 good, 1 warning, 2 error
    health_error_code: int = 0
    std_sample_us: int = 500
    express_sample_us: int = 250

    def __post_init__(self) -> None:
        if len(self.serial_number) != 16:
            raise SerialDeviceError(f"serial_number must be 16 bytes, got {self.serial_number!r}")


class RplidarDevice:
    """The RPLidar's request/response protocol as a state machine (no I/O).

    Requests are ``A5 cmd`` for commands below 0x80 and ``A5 cmd size payload checksum``
    (checksum = XOR of all the preceding bytes) for the others.  Answered: GET_INFO 0x50,
    GET_HEALTH 0x52, GET_SAMPLERATE 0x59, SCAN 0x20 (and FORCE_SCAN 0x21), EXPRESS_SCAN
    0x82 in legacy mode (working mode 0), STOP 0x25 and RESET 0x40 (no response; a reset
    prints the boot banner of the real device, which clients must discard).  SET_MOTOR_PWM
    0xF0 is accepted and ignored; other requests, bad checksums and stray bytes are
    skipped and counted.  Any request that has a response ends a running scan first.

    Parameters
    ----------
    identity : RplidarIdentity
        The answers to the information requests.
    max_range_m, min_range_m : float
        Ranges outside this band are reported as 0 (no return); an A1 sees 0.15..12 m.
    good_quality : int
        Quality written for a return, 0..63 (a real A1 reports about 47 indoors).
    """

    def __init__(
        self,
        identity: RplidarIdentity | None = None,
        *,
        max_range_m: float = 12.0,
        min_range_m: float = 0.15,
        good_quality: int = 47,
    ) -> None:
        self.identity = identity if identity is not None else RplidarIdentity()
        self.max_range_m = _check_finite("max_range_m", max_range_m)
        self.min_range_m = _check_finite("min_range_m", min_range_m)
        if not 0.0 <= self.min_range_m < self.max_range_m <= 16.0:
            raise SerialDeviceError(
                f"need 0 <= min_range_m < max_range_m <= 16, got {min_range_m!r}, {max_range_m!r}"
            )
        if not 0 <= good_quality <= 63:
            raise SerialDeviceError(f"good_quality must be 0..63, got {good_quality!r}")
        self.good_quality = int(good_quality)
        self._buf = bytearray()
        self._mode = "idle"
        self._express_first = False
        self._express_angles: list[float] = []
        self._express_dists: list[int] = []
        self.bytes_skipped = 0
        self.requests_ignored = 0

    @property
    def mode(self) -> str:
        """``"idle"``, ``"scan"`` (standard nodes) or ``"express"`` (capsules)."""
        return self._mode

    @property
    def scanning(self) -> bool:
        """True between SCAN / EXPRESS_SCAN and STOP / RESET."""
        return self._mode != "idle"

    def _stop(self) -> None:
        self._mode = "idle"
        self._express_angles.clear()
        self._express_dists.clear()

    def interrupt(self) -> None:
        """The link went dead: a partial request and the held express remainder are lost.

        The mode is kept, so a scan that was running resumes when the link is back.
        """
        self._buf.clear()
        self._express_angles.clear()
        self._express_dists.clear()

    def feed(self, request_bytes: bytes) -> bytes:
        """Take bytes from the host; return the device's answer bytes (may be empty).

        Partial requests are kept until the rest arrives.
        """
        self._buf += request_bytes
        out = bytearray()
        while self._buf:
            if self._buf[0] != RPLIDAR_SYNC:
                nxt = self._buf.find(RPLIDAR_SYNC)
                skipped = len(self._buf) if nxt < 0 else nxt
                self.bytes_skipped += skipped
                del self._buf[:skipped]
                continue
            if len(self._buf) < 2:
                break
            cmd = self._buf[1]
            payload = b""
            if cmd & RPLIDAR_CMDFLAG_HAS_PAYLOAD:
                if len(self._buf) < 3:
                    break
                size = self._buf[2]
                total = 3 + size + 1
                if len(self._buf) < total:
                    break
                checksum = 0
                for byte in self._buf[: total - 1]:
                    checksum ^= byte
                if checksum != self._buf[total - 1]:
                    self.requests_ignored += 1
                    self.bytes_skipped += 1
                    del self._buf[:1]  # resynchronise on the next 0xA5
                    continue
                payload = bytes(self._buf[3 : total - 1])
                del self._buf[:total]
            else:
                del self._buf[:2]
            out += self._handle(cmd, payload)
        return bytes(out)

    def _handle(self, cmd: int, payload: bytes) -> bytes:
        ident = self.identity
        if cmd == RPLIDAR_CMD_STOP:
            self._stop()
            return b""
        if cmd == RPLIDAR_CMD_RESET:
            self._stop()
            version = f"{ident.firmware_major}.{ident.firmware_minor:02d}"
            return (
                f"RP LIDAR System.\r\nFirmware Ver {version} - rc0, HW Ver {ident.hardware}\r\n"
                f"Model: {ident.model:02X}\r\n"
            ).encode("ascii")
        if cmd == RPLIDAR_CMD_SET_MOTOR_PWM:
            return b""
        if cmd == RPLIDAR_CMD_GET_INFO:
            self._stop()
            data = (
                bytes((ident.model, ident.firmware_minor, ident.firmware_major, ident.hardware))
                + ident.serial_number
            )
            return (
                _rplidar_descriptor(len(data), RPLIDAR_MODE_SINGLE, RPLIDAR_ANS_TYPE_DEVINFO) + data
            )
        if cmd == RPLIDAR_CMD_GET_HEALTH:
            self._stop()
            data = bytes((ident.health_status,)) + ident.health_error_code.to_bytes(2, "little")
            return (
                _rplidar_descriptor(len(data), RPLIDAR_MODE_SINGLE, RPLIDAR_ANS_TYPE_DEVHEALTH)
                + data
            )
        if cmd == RPLIDAR_CMD_GET_SAMPLERATE:
            self._stop()
            data = ident.std_sample_us.to_bytes(2, "little") + ident.express_sample_us.to_bytes(
                2, "little"
            )
            return (
                _rplidar_descriptor(len(data), RPLIDAR_MODE_SINGLE, RPLIDAR_ANS_TYPE_SAMPLERATE)
                + data
            )
        if cmd in (RPLIDAR_CMD_SCAN, RPLIDAR_CMD_FORCE_SCAN):
            self._stop()
            self._mode = "scan"
            return _rplidar_descriptor(
                RPLIDAR_NODE_BYTES, RPLIDAR_MODE_MULTI, RPLIDAR_ANS_TYPE_MEASUREMENT
            )
        if cmd == RPLIDAR_CMD_EXPRESS_SCAN and len(payload) == 5 and payload[0] == 0:
            self._stop()
            self._mode = "express"
            self._express_first = True
            return _rplidar_descriptor(
                RPLIDAR_CAPSULE_BYTES, RPLIDAR_MODE_MULTI, RPLIDAR_ANS_TYPE_CAPSULED
            )
        self.requests_ignored += 1
        _log.debug("RPLidar request 0x%02X with payload %r ignored", cmd, payload)
        return b""

    def scan_bytes(
        self,
        angles_cw_deg: np.ndarray,
        ranges_m: np.ndarray,
        qualities: np.ndarray | None = None,
    ) -> bytes:
        """The bytes one revolution puts on the wire in the current mode.

        Parameters
        ----------
        angles_cw_deg : np.ndarray, shape (n,)
            Beam angles, degrees clockwise from the device's forward mark.
        ranges_m : np.ndarray, shape (n,)
            Ranges, m, ``nan`` for no return; ranges outside ``min_range_m ..
            max_range_m`` are reported as no return.
        qualities : np.ndarray, shape (n,), optional
            Quality per beam (default ``good_quality`` for a return).

        Returns
        -------
        bytes
            Nodes sorted by clockwise angle, S on the first (standard scan); whole
            capsules (express scan, the remainder held for the next revolution); nothing
            when not scanning.
        """
        if self._mode == "idle":
            return b""
        angles = np.mod(np.asarray(angles_cw_deg, dtype=float), 360.0)
        ranges = np.asarray(ranges_m, dtype=float)
        if angles.shape != ranges.shape or angles.ndim != 1:
            raise SerialDeviceError(
                f"angles and ranges must be 1-D of one length, got {angles.shape}, {ranges.shape}"
            )
        with np.errstate(invalid="ignore"):
            seen = np.isfinite(ranges) & (ranges >= self.min_range_m) & (ranges <= self.max_range_m)
        ranges = np.where(seen, ranges, np.nan)
        if qualities is None:
            quality = np.full(angles.shape, self.good_quality, dtype=np.int64)
        else:
            quality = np.asarray(qualities, dtype=np.int64)
        order = np.argsort(angles, kind="stable")
        angles, ranges, quality = angles[order], ranges[order], quality[order]
        if self._mode == "scan":
            return encode_rplidar_nodes(angles, ranges, quality, start_of_revolution=True)
        dist_mm = np.where(np.isfinite(ranges), np.rint(np.nan_to_num(ranges) * 1000.0), 0.0)
        self._express_angles.extend(angles.tolist())
        self._express_dists.extend(np.clip(dist_mm, 0, _CAPSULE_DIST_MM_MAX).astype(int).tolist())
        out = bytearray()
        while len(self._express_dists) >= RPLIDAR_CAPSULE_MEASUREMENTS:
            out += encode_express_capsule(
                self._express_angles[0],
                self._express_dists[:RPLIDAR_CAPSULE_MEASUREMENTS],
                start_flag=self._express_first,
            )
            self._express_first = False
            del self._express_angles[:RPLIDAR_CAPSULE_MEASUREMENTS]
            del self._express_dists[:RPLIDAR_CAPSULE_MEASUREMENTS]
        return bytes(out)


# --------------------------------------------------------------------------------------
# Pseudo-terminals
# --------------------------------------------------------------------------------------


class _PtyPort:
    """One pty: the device writes the master, a client opens the slave (or its symlink).

    The SITL does not keep the slave open itself, so the master reports a hang-up
    (``POLLHUP``) whenever no client has the device open: then nothing is encoded or
    written, as nothing would come out of an unplugged adapter.  When the last client
    closes, what it left unread is discarded, so the next client starts on fresh data.
    A client that has the device open but does not read fills the kernel's buffer and
    then :attr:`pending`; beyond ``max_pending_bytes`` frames are dropped whole, and
    while the queue stays above half of that, new frames are skipped before they are
    encoded (:meth:`ready`).
    """

    _EVENTS = select.POLLIN | select.POLLOUT

    def __init__(self, name: str, link: str | None, max_pending_bytes: int) -> None:
        self.name = name
        self.master_fd, slave_fd = os.openpty()
        try:
            tty.setraw(slave_fd)  # the line discipline keeps raw mode after the close
            flags = fcntl.fcntl(self.master_fd, fcntl.F_GETFL)
            fcntl.fcntl(self.master_fd, fcntl.F_SETFL, flags | os.O_NONBLOCK)
            self.slave_name = os.ttyname(slave_fd)
            self.link = None
            if link is not None:
                _replace_symlink(link, self.slave_name)
                self.link = link
        except BaseException:
            os.close(self.master_fd)
            os.close(slave_fd)
            raise
        os.close(slave_fd)
        self._poller = select.poll()
        self._poller.register(self.master_fd, self._EVENTS)
        self.max_pending_bytes = max_pending_bytes
        self.pending = bytearray()
        self.bytes_written = 0
        self.dropped_bytes = 0
        self.dropped_frames = 0
        self.skipped_frames = 0
        self.client_open = False
        self.readable = False
        self._dropping = False
        self.closed = False

    @property
    def path(self) -> str:
        return self.link if self.link is not None else self.slave_name

    def refresh(self) -> bool:
        """Poll the master once: is a client there, has it written?  Returns client_open."""
        events = self._poller.poll(0)
        ev = events[0][1] if events else 0
        was_open = self.client_open
        self.client_open = not ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL)
        self.readable = self.client_open and bool(ev & select.POLLIN)
        if was_open and not self.client_open:
            self._discard_unread()
        return self.client_open

    def _discard_unread(self) -> None:
        """The client went away: drop the queue and what it left unread in the pty."""
        self.pending.clear()
        self._dropping = False
        try:
            fd = os.open(self.slave_name, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:  # the client may be reopening it right now
            _log.debug("%s: could not discard unread bytes: %s", self.name, exc)
            return
        try:
            termios.tcflush(fd, termios.TCIFLUSH)
        except termios.error as exc:
            _log.debug("%s: tcflush: %s", self.name, exc)
        finally:
            os.close(fd)

    def unread_bytes(self) -> int | None:
        """Bytes written that the client has not read yet: the pty's queue and :attr:`pending`.

        The kernel's queue is the slave's, so it is asked through a short-lived descriptor
        of the slave (only while a client has it open; None when there is none, or the
        slave cannot be opened).
        """
        if self.closed or not self.client_open:
            return None
        try:
            fd = os.open(self.slave_name, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return None
        try:
            queued = struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]
        except OSError:
            return None
        finally:
            os.close(fd)
        return queued + len(self.pending)

    def ready(self) -> bool:
        """Whether a new frame would be written: a client has the device open and keeps up.

        False skips the frame before it is encoded (counted in :attr:`skipped_frames`).
        """
        if self.closed:
            return False
        if not self.client_open and not self.refresh():
            self.skipped_frames += 1
            return False
        if self._dropping:
            self.flush()
            if len(self.pending) > self.max_pending_bytes // 2:
                self.skipped_frames += 1
                return False
            self._dropping = False
        return True

    def send(self, data: bytes) -> None:
        if not data or not self.client_open:
            return
        if len(self.pending) + len(data) > self.max_pending_bytes:
            self.flush()
        if len(self.pending) + len(data) > self.max_pending_bytes:
            if self.dropped_frames == 0:
                _log.warning("%s: client is not reading, dropping output", self.name)
            self.dropped_bytes += len(data)
            self.dropped_frames += 1
            self._dropping = True
            return
        self.pending += data
        self.flush()

    def flush(self) -> None:
        while self.pending:
            try:
                n = os.write(self.master_fd, self.pending)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    return
                raise
            if n <= 0:
                return
            self.bytes_written += n
            del self.pending[:n]

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                chunk = os.read(self.master_fd, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break
                raise
            if not chunk:
                break
            chunks.append(chunk)
        self.readable = False
        return b"".join(chunks)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.client_open = False
        if self.link is not None:
            try:
                if os.path.islink(self.link) and os.readlink(self.link) == self.slave_name:
                    os.unlink(self.link)
            except OSError as exc:
                _log.warning("%s: could not remove %s: %s", self.name, self.link, exc)
        os.close(self.master_fd)


def _replace_symlink(link: str, target: str) -> None:
    """Point ``link`` at ``target`` atomically, replacing an old symlink but no real file."""
    if os.path.lexists(link) and not os.path.islink(link):
        raise FileExistsError(
            errno.EEXIST, "refusing to replace a file that is not a symlink", link
        )
    tmp = f"{link}.{os.getpid()}.tmp"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, link)


class _RateGate:
    """Lets one call through per period of simulated time, on a fixed grid."""

    def __init__(self, rate_hz: float | None) -> None:
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise SerialDeviceError(f"rate must be positive and finite or None, got {rate_hz!r}")
        self.period_s = None if rate_hz is None else 1.0 / rate_hz
        self.next_due_s = -math.inf

    def due(self, t_s: float) -> bool:
        if self.period_s is None:
            return True
        eps = 1e-6 * self.period_s
        if t_s + eps < self.next_due_s:
            return False
        self.next_due_s = (math.floor((t_s + eps) / self.period_s) + 1.0) * self.period_s
        return True


class SerialDevices:
    """The boat's serial sensors on pseudo-terminals, fed by the SITL.

    Parameters
    ----------
    lidar_link, gps_link, imu_link : str, optional
        Where to create a symlink to each device's pty slave, so that a client can open a
        fixed path before the pty exists (a stale symlink is replaced; a real file there
        is an error).  A link for a device not in ``enable`` is an error.
    enable : tuple of str
        Which of ``"gps"``, ``"imu"``, ``"lidar"`` to emulate.
    utc_epoch_s : float
        UTC (POSIX s) written by the GPS at simulated time 0.
    gps_rate_hz, imu_rate_hz : float or None
        Output rates in simulated time; ``publish_*`` calls in between are skipped.
        None writes on every call.  A WT901 can be set from 0.2 to 200 Hz.
    max_pending_bytes : int
        Per-device output queue; beyond it new frames are dropped and counted.
    lidar : RplidarDevice, optional
        The LiDAR state machine (default: an A1M8, 0.15..12 m).
    """

    def __init__(
        self,
        lidar_link: str | None = None,
        gps_link: str | None = None,
        imu_link: str | None = None,
        enable: tuple[str, ...] = DEVICE_NAMES,
        *,
        utc_epoch_s: float = DEFAULT_UTC_EPOCH_S,
        gps_rate_hz: float | None = 10.0,
        imu_rate_hz: float | None = 50.0,
        max_pending_bytes: int = 64 * 1024,
        lidar: RplidarDevice | None = None,
    ) -> None:
        unknown = [name for name in enable if name not in DEVICE_NAMES]
        if unknown:
            raise SerialDeviceError(f"unknown serial device(s) {unknown!r}; known: {DEVICE_NAMES}")
        links = {"gps": gps_link, "imu": imu_link, "lidar": lidar_link}
        stray = [name for name, link in links.items() if link is not None and name not in enable]
        if stray:
            raise SerialDeviceError(f"a link was given for disabled device(s) {stray!r}")
        if max_pending_bytes < 1024:
            raise SerialDeviceError(f"max_pending_bytes must be >= 1024, got {max_pending_bytes!r}")
        self.utc_epoch_s = _check_finite("utc_epoch_s", utc_epoch_s)
        self.lidar = lidar if lidar is not None else RplidarDevice()
        self._gps_gate = _RateGate(gps_rate_hz)
        self._imu_gate = _RateGate(imu_rate_hz)
        self._lock = threading.Lock()
        self._lidar_outage = False
        self._ports: dict[str, _PtyPort] = {}
        try:
            for name in DEVICE_NAMES:
                if name in enable:
                    self._ports[name] = _PtyPort(name, links[name], max_pending_bytes)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> SerialDevices:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def paths(self) -> dict[str, str]:
        """Device name -> the path a client opens (the symlink if given, else the pty)."""
        return {name: port.path for name, port in self._ports.items()}

    @property
    def dropped_bytes(self) -> dict[str, int]:
        """Device name -> bytes dropped because the client was not reading."""
        return {name: port.dropped_bytes for name, port in self._ports.items()}

    @property
    def bytes_written(self) -> dict[str, int]:
        """Device name -> bytes written to the pty so far."""
        return {name: port.bytes_written for name, port in self._ports.items()}

    @property
    def skipped_frames(self) -> dict[str, int]:
        """Device name -> frames not even encoded: no client had the device open, or the
        client was not reading (its queue still full after a drop)."""
        return {name: port.skipped_frames for name, port in self._ports.items()}

    @property
    def connected(self) -> dict[str, bool]:
        """Device name -> whether a client has the device open (as of the last poll)."""
        return {name: port.client_open for name, port in self._ports.items()}

    @property
    def lidar_outage(self) -> bool:
        """True while the LiDAR is failed: it writes nothing and ignores every request."""
        return self._lidar_outage

    def set_lidar_outage(self, active: bool) -> None:
        """Fail the LiDAR (``True``) or bring it back (``False``).

        While failed the scanner is silent, as one whose data line is cut or whose
        firmware has hung: no measurement nodes, no answers, and requests sent meanwhile
        are lost.  When it comes back it carries on in the mode it was in (a scan that was
        running streams again; an express scan starts a fresh capsule sequence).
        """
        with self._lock:
            active = bool(active)
            if active and not self._lidar_outage:
                self.lidar.interrupt()
                _log.info("lidar: outage begins")
            elif self._lidar_outage and not active:
                _log.info("lidar: outage ends")
            self._lidar_outage = active

    def lidar_unread_bytes(self) -> int | None:
        """Bytes of LiDAR output its client has not read yet (None: no client, no LiDAR)."""
        port = self._ports.get("lidar")
        if port is None:
            return None
        with self._lock:
            if port.pending:
                port.flush()
            return port.unread_bytes()

    def lidar_wants_scan(self) -> bool:
        """Whether :meth:`publish_scan` would write a revolution now.

        The simulation asks before ray casting: False when the LiDAR is disabled, failed,
        not scanning, or nobody is reading it.
        """
        port = self._ports.get("lidar")
        with self._lock:
            if port is None or port.closed or self._lidar_outage or not self.lidar.scanning:
                return False
            return port.client_open or port.refresh()

    def publish_gps(
        self,
        t_s: float,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        speed_m_s: float,
        course_deg: float,
        fix: bool = True,
        num_sats: int = 10,
        hdop: float = 0.9,
    ) -> None:
        """Write one GPS epoch (RMC, VTG, GGA -- a u-blox receiver's order) when due.

        Parameters
        ----------
        t_s : float
            Simulated time, s; the sentences carry UTC ``utc_epoch_s + t_s``.
        lat_deg, lon_deg : float
            WGS-84 position, degrees.
        alt_m : float
            Altitude above mean sea level, m.
        speed_m_s : float
            Speed over ground, m/s (>= 0).
        course_deg : float
            Course over ground, degrees clockwise from true north.
        fix : bool
            False writes "no fix" sentences (GGA quality 0, RMC status V).
        num_sats : int
            Satellites used.
        hdop : float
            Horizontal dilution of precision.
        """
        t_s = _check_finite("t_s", t_s)
        port = self._ports.get("gps")
        if port is None or port.closed or not self._gps_gate.due(t_s):
            return
        with self._lock:
            if not port.ready():
                return
        utc_s = self.utc_epoch_s + t_s
        data = (
            encode_rmc(utc_s, lat_deg, lon_deg, speed_m_s, course_deg, fix)
            + encode_vtg(speed_m_s, course_deg, fix)
            + encode_gga(utc_s, lat_deg, lon_deg, alt_m, 1 if fix else 0, num_sats, hdop)
        )
        with self._lock:
            port.send(data)

    def publish_imu(
        self,
        t_s: float,
        roll_rad: float,
        pitch_rad: float,
        heading_rad: float,
        gyro_frd_rad_s: tuple[float, float, float],
        accel_frd_m_s2: tuple[float, float, float],
    ) -> None:
        """Write one WT901 output cycle (0x51, 0x52, 0x53) when due.

        Parameters
        ----------
        t_s : float
            Simulated time, s (the WT901's default output carries no time stamp).
        roll_rad, pitch_rad, heading_rad : float
            Attitude: roll starboard down, pitch bow up, heading clockwise from north, rad.
        gyro_frd_rad_s : tuple of 3 float
            Body rates, FRD, rad/s.
        accel_frd_m_s2 : tuple of 3 float
            Specific force, FRD, m/s^2 (level at rest: (0, 0, -g)).
        """
        port = self._ports.get("imu")
        if port is None or port.closed or not self._imu_gate.due(_check_finite("t_s", t_s)):
            return
        with self._lock:
            if not port.ready():
                return
        data = encode_wit_packets(roll_rad, pitch_rad, heading_rad, gyro_frd_rad_s, accel_frd_m_s2)
        with self._lock:
            port.send(data)

    def publish_scan(self, t_s: float, angles_ccw_deg: np.ndarray, ranges_m: np.ndarray) -> None:
        """Write one LiDAR revolution, if the client has started a scan.

        Nothing is written (or encoded) while the LiDAR is failed
        (:meth:`set_lidar_outage`), or when no client has it open or reads it.

        Parameters
        ----------
        t_s : float
            Simulated time of the revolution, s.
        angles_ccw_deg : np.ndarray, shape (n,)
            Beam angles, degrees counter-clockwise from the bow (the SITL's convention).
        ranges_m : np.ndarray, shape (n,)
            Ranges, m, ``nan`` for no return.
        """
        port = self._ports.get("lidar")
        if port is None or port.closed:
            return
        _check_finite("t_s", t_s)
        with self._lock:
            if self._lidar_outage:
                return
            if port.client_open or port.refresh():
                incoming = port.read()  # a STOP sent before this revolution must win
                if incoming:
                    port.send(self.lidar.feed(incoming))
            if self.lidar.scanning and port.ready():
                port.send(self.lidar.scan_bytes(ccw_to_device_cw_deg(angles_ccw_deg), ranges_m))

    def poll(self) -> None:
        """Answer pending RPLidar requests and flush queued output; never blocks.

        One ``poll(2)`` per device tells whether a client has it open and has written to
        it.  Input to the GPS and IMU (receiver or module configuration) is read and
        ignored; input to a failed LiDAR is lost.  After :meth:`close` this does nothing.
        """
        with self._lock:
            for name, port in self._ports.items():
                if port.closed or not port.refresh():
                    continue
                if port.readable:
                    incoming = port.read()
                    if name == "lidar" and incoming and not self._lidar_outage:
                        port.send(self.lidar.feed(incoming))
                if port.pending:
                    port.flush()

    def close(self) -> None:
        """Close the ptys and remove the symlinks this object made (idempotent).

        ``publish_*`` and ``poll`` do nothing afterwards.
        """
        with self._lock:
            for port in self._ports.values():
                port.close()
