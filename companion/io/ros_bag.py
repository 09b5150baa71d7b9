"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 and MCAP) as replay records.

Read through ``rosbags`` (:class:`rosbags.highlevel.AnyReader`), whose embedded message
definitions (or, for a ROS 2 bag without them, its newest type store) decode the
messages.  Topics are chosen by type, or named (``--topic-scan`` …):

========================  =========================================================
``sensor_msgs/LaserScan`` a scan, and one autopilot step after it (required)
``sensor_msgs/NavSatFix`` a fix (``status.status`` ≥ 0 and finite latitude/longitude)
``sensor_msgs/Imu``       attitude (orientation, REP 103/105 ENU) and yaw rate,
                          horizontal acceleration (body FLU → FRD)
``nav_msgs/Odometry``     speed (twist); the position (pose, ENU → NED) when there is
                          no NavSatFix topic; the attitude when there is no Imu topic
========================  =========================================================

The conversions are :mod:`companion.frames`' (``ros_scan_angles_ccw_deg``,
``enu_quaternion_to_ned_attitude_rad``, ``flu_to_frd``, ``enu_to_ned``).  A beam
outside ``[range_min, range_max]`` or not finite is "no return" (NaN).  Times are the
bag's receive times, in seconds from the first message read (header stamps are not
used: simulated bags often leave them at zero, and the order of arrival is what a loop
sees).  The scanner is taken as mounted level with its +x on the bow.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.frames import enu_quaternion_to_ned_attitude_rad, enu_to_ned, flu_to_frd, ros_scan_angles_ccw_deg

LASER_SCAN = "sensor_msgs/msg/LaserScan"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
ROLES = {"scan": LASER_SCAN, "fix": NAV_SAT_FIX, "imu": IMU, "odom": ODOMETRY}


class BagError(ValueError):
    """A bag that cannot be replayed (the message names the bag and the problem)."""


@dataclass
class BagRecording:
    """A bag's samples as replay records, and what was read from where."""

    records: list[list[Any]]
    topics: dict[str, str]  # role -> topic
    counts: dict[str, int] = field(default_factory=dict)  # role -> samples taken
    first_fix_deg: tuple[float, float] | None = None
    first_position_ned_m: tuple[float, float] | None = None  # odometry (no NavSatFix)
    first_heading_rad: float | None = None


def is_bag(path: str | Path) -> bool:
    """A ROS 1 ``.bag``, a ROS 2 ``.db3``/``.mcap`` file or a ROS 2 bag directory."""
    p = Path(path)
    return p.suffix in (".bag", ".db3", ".mcap") or (p.is_dir() and (p / "metadata.yaml").exists())


def _normalise(msgtype: str) -> str:
    """``sensor_msgs/LaserScan`` and ``sensor_msgs/msg/LaserScan`` alike."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else msgtype


def laser_scan_beams(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """A LaserScan's (angles counter-clockwise from the bow in degrees, ascending; ranges in m).

    Beams are put in ascending order (a scanner mounted upside down has a negative
    increment); a scan spanning 360° or more keeps the first turn.  Ranges outside
    ``[range_min, range_max]`` or not finite become NaN (no return).
    """
    ranges = np.asarray(msg.ranges, dtype=float).copy()
    angles = ros_scan_angles_ccw_deg(float(msg.angle_min), float(msg.angle_increment), ranges.size)
    lo, hi = float(msg.range_min), float(msg.range_max)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(ranges) | (ranges < lo) | (ranges > hi)
    ranges[bad] = np.nan
    if ranges.size > 1 and angles[1] < angles[0]:
        angles, ranges = angles[::-1].copy(), ranges[::-1].copy()
    keep = angles < angles[0] + 360.0 - 1e-9 if angles.size else np.zeros(0, dtype=bool)
    return angles[keep], ranges[keep]


def navsatfix_lat_lon_deg(msg: Any) -> tuple[float, float] | None:
    """A NavSatFix's (latitude, longitude) in degrees, None without a fix."""
    if int(msg.status.status) < 0:  # STATUS_NO_FIX = -1
        return None
    lat, lon = float(msg.latitude), float(msg.longitude)
    if not (math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    return lat, lon


def imu_sample(msg: Any) -> tuple[tuple[float, float, float] | None, float, tuple[float, float]]:
    """An Imu's ((roll, pitch, heading) rad or None, yaw rate clockwise rad/s, (fwd, stbd) m/s²).

    The orientation is None when the message says it has none
    (``orientation_covariance[0] == -1``, REP 145) or it is all zeros.
    """
    q = msg.orientation
    cov = np.asarray(msg.orientation_covariance, dtype=float)
    attitude = None
    if not (cov.size and cov[0] == -1.0) and any((q.x, q.y, q.z, q.w)):
        attitude = enu_quaternion_to_ned_attitude_rad(float(q.x), float(q.y), float(q.z), float(q.w))
    w = msg.angular_velocity
    yaw_rate = flu_to_frd(float(w.x), float(w.y), float(w.z))[2]
    a = msg.linear_acceleration
    fwd, stbd, _ = flu_to_frd(float(a.x), float(a.y), float(a.z))
    return attitude, yaw_rate, (fwd, stbd)


def odometry_sample(msg: Any) -> tuple[tuple[float, float], tuple[float, float, float] | None, float, float]:
    """An Odometry's ((north, east) m, (roll, pitch, heading) rad or None, speed m/s, yaw rate clockwise rad/s).

    The pose is ENU in the odometry frame (REP 105); the twist is in the child (body)
    frame, FLU.  The attitude is None when the orientation is all zeros (not filled in).
    """
    p = msg.pose.pose.position
    north, east, _ = enu_to_ned(float(p.x), float(p.y), float(p.z))
    q = msg.pose.pose.orientation
    attitude = None
    if any((q.x, q.y, q.z, q.w)):
        attitude = enu_quaternion_to_ned_attitude_rad(float(q.x), float(q.y), float(q.z), float(q.w))
    v = msg.twist.twist.linear
    speed = math.hypot(float(v.x), float(v.y))
    yaw_rate = flu_to_frd(0.0, 0.0, float(msg.twist.twist.angular.z))[2]
    return (north, east), attitude, speed, yaw_rate


def _pick(path: str, role: str, wanted: str | None, topics: dict[str, tuple[str, int]]) -> str | None:
    """The topic of ``role``: the one named (which must exist and have the type), else the busiest of its type."""
    msgtype = ROLES[role]
    if wanted is not None:
        if wanted not in topics:
            raise BagError(f"{path}: no topic {wanted!r} (topics: {', '.join(sorted(topics)) or 'none'})")
        if topics[wanted][0] != msgtype:
            raise BagError(f"{path}: topic {wanted!r} is {topics[wanted][0]}, not {msgtype}")
        return wanted
    of_type = [(count, name) for name, (t, count) in topics.items() if t == msgtype]
    if not of_type:
        return None
    return min(of_type, key=lambda c: (-c[0], c[1]))[1]  # the most messages, then the first name


def read_bag(path: str | Path, topic_scan: str | None = None, topic_fix: str | None = None,
             topic_imu: str | None = None, topic_odom: str | None = None) -> BagRecording:
    """The samples of a bag as replay records, a step after each scan.

    Raises
    ------
    BagError
        No such bag, a bag ``rosbags`` cannot read, a named topic that is not there or
        not of its type, no LaserScan topic, no heading (Imu or Odometry) or no position
        (NavSatFix or Odometry).
    """
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    name = str(path)
    if not p.exists():
        raise BagError(f"{name}: no such file")
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise BagError(f"{name}: not a readable ROS bag: {exc}") from None
    try:
        topics: dict[str, tuple[str, int]] = {}
        for conn in reader.connections:
            kind, n = topics.get(conn.topic, (_normalise(conn.msgtype), 0))
            topics[conn.topic] = (kind, n + conn.msgcount)
        chosen = {role: _pick(name, role, wanted, topics) for role, wanted in
                  (("scan", topic_scan), ("fix", topic_fix), ("imu", topic_imu), ("odom", topic_odom))}
        if chosen["scan"] is None:
            raise BagError(f"{name}: no sensor_msgs/LaserScan topic (topics: {', '.join(sorted(topics)) or 'none'})")
        if chosen["imu"] is None and chosen["odom"] is None:
            raise BagError(f"{name}: no heading: neither a sensor_msgs/Imu nor a nav_msgs/Odometry topic")
        if chosen["fix"] is None and chosen["odom"] is None:
            raise BagError(f"{name}: no position: neither a sensor_msgs/NavSatFix nor a nav_msgs/Odometry topic")
        role_of = {topic: role for role, topic in chosen.items() if topic is not None}
        rec = BagRecording([], {role: topic for role, topic in chosen.items() if topic is not None},
                           {role: 0 for role in role_of.values()})
        conns = [c for c in reader.connections if c.topic in role_of]
        start_ns: int | None = None
        heading_from_odom = chosen["imu"] is None
        position_from_odom = chosen["fix"] is None
        speed: float | None = None
        records = rec.records
        try:
            for conn, stamp_ns, raw in reader.messages(connections=conns):
                start_ns = stamp_ns if start_ns is None else start_ns
                t = (stamp_ns - start_ns) * 1e-9
                role = role_of[conn.topic]
                msg = reader.deserialize(raw, conn.msgtype)
                if role == "scan":
                    angles, ranges = laser_scan_beams(msg)
                    if angles.size < 2:
                        continue
                    records.append(["scan", t, angles, ranges])
                    records.append(["step", t])
                elif role == "fix":
                    ll = navsatfix_lat_lon_deg(msg)
                    if ll is None:
                        continue
                    rec.first_fix_deg = rec.first_fix_deg or ll
                    records.append(["gps", t, ll[0], ll[1], speed])
                elif role == "imu":
                    attitude, yaw_rate, accel = imu_sample(msg)
                    if attitude is not None:
                        roll, pitch, heading = attitude
                        if rec.first_heading_rad is None:
                            rec.first_heading_rad = heading
                        records.append(["att", t, heading, yaw_rate, roll, pitch])
                    records.append(["accel", t, accel[0], accel[1]])
                else:
                    pos, attitude, speed, yaw_rate = odometry_sample(msg)
                    if heading_from_odom and attitude is not None:
                        roll, pitch, heading = attitude
                        if rec.first_heading_rad is None:
                            rec.first_heading_rad = heading
                        records.append(["att", t, heading, yaw_rate, roll, pitch])
                    if position_from_odom:
                        rec.first_position_ned_m = rec.first_position_ned_m or pos
                        records.append(["ned", t, pos[0], pos[1], speed])
                rec.counts[role] += 1
        except (AnyReaderError, ValueError, KeyError, AttributeError, IndexError) as exc:
            raise BagError(f"{name}: cannot decode a message: {exc}") from None
        return rec
    finally:
        reader.close()


def topic_summary(rec: BagRecording) -> str:
    """``scan /scan (120), fix /fix (60), …`` — what was read."""
    return ", ".join(f"{role} {topic} ({rec.counts.get(role, 0)})" for role, topic in rec.topics.items())


__all__: Sequence[str] = ("BagError", "BagRecording", "imu_sample", "is_bag", "laser_scan_beams",
                          "navsatfix_lat_lon_deg", "odometry_sample", "read_bag", "topic_summary")
