"""Writing ROS bags for the tests, with ``rosbags``' own writers and type stores.

:func:`write_bag` turns a companion run's samples (the records of its replay log, see
:mod:`companion.io.replay_log`) into the messages a ROS boat would have recorded —
``sensor_msgs/NavSatFix``, ``sensor_msgs/Imu``, ``sensor_msgs/LaserScan`` and, if asked,
``nav_msgs/Odometry`` — and writes them as a ROS 1 ``.bag`` or a ROS 2 bag (sqlite3 or
MCAP).  The conversions from our frames to ROS's are written here by hand, from REP 103
and REP 105, independently of :mod:`companion.frames` (which goes the other way): NED
heading ψ → ENU yaw π/2 − ψ, NED pitch θ → ENU pitch −θ, FRD → FLU flips y and z.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

GRAVITY_M_S2 = 9.80665


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX rotation yaw·pitch·roll (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def ned_attitude_to_enu_quaternion(roll: float, pitch: float, heading: float) -> tuple[float, float, float, float]:
    """An attitude as ArduPilot gives it (NED/FRD, rad) as a ROS orientation (ENU/FLU)."""
    return quaternion_from_euler(roll, -pitch, math.pi / 2 - heading)


class _Messages:
    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.t = self.store.types
        self.seq = 0

    def header(self, stamp_ns: int, frame: str) -> Any:
        Time = self.t["builtin_interfaces/msg/Time"]
        stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        self.seq += 1
        if self.ros1:
            return self.t["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame)
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vector(self, x: float, y: float, z: float) -> Any:
        return self.t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quaternion(self, q: Sequence[float]) -> Any:
        return self.t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])

    def fix(self, stamp_ns: int, lat: float, lon: float) -> Any:
        status = self.t["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
        return self.t["sensor_msgs/msg/NavSatFix"](
            header=self.header(stamp_ns, "gps"), status=status, latitude=lat, longitude=lon, altitude=0.0,
            position_covariance=np.zeros(9), position_covariance_type=0)

    def imu(self, stamp_ns: int, roll: float, pitch: float, heading: float, yaw_rate_cw: float,
            accel_frd: tuple[float, float]) -> Any:
        return self.t["sensor_msgs/msg/Imu"](
            header=self.header(stamp_ns, "base_link"),
            orientation=self.quaternion(ned_attitude_to_enu_quaternion(roll, pitch, heading)),
            orientation_covariance=np.zeros(9),
            angular_velocity=self.vector(0.0, 0.0, -yaw_rate_cw), angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self.vector(accel_frd[0], -accel_frd[1], GRAVITY_M_S2),
            linear_acceleration_covariance=np.zeros(9))

    def scan(self, stamp_ns: int, angles_ccw_deg: np.ndarray, ranges_m: np.ndarray) -> Any:
        a = np.radians(np.asarray(angles_ccw_deg, dtype=float))
        r = np.where(np.isfinite(ranges_m), ranges_m, np.inf).astype(np.float32)
        inc = float(a[1] - a[0])
        return self.t["sensor_msgs/msg/LaserScan"](
            header=self.header(stamp_ns, "laser"), angle_min=float(a[0]), angle_max=float(a[-1]), angle_increment=inc,
            time_increment=0.0, scan_time=0.1, range_min=0.15, range_max=12.0, ranges=r,
            intensities=np.zeros(r.size, dtype=np.float32))

    def odom(self, stamp_ns: int, speed_m_s: float) -> Any:
        Pose = self.t["geometry_msgs/msg/Pose"]
        Twist = self.t["geometry_msgs/msg/Twist"]
        pose = self.t["geometry_msgs/msg/PoseWithCovariance"](
            pose=Pose(position=self.t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                      orientation=self.quaternion((0.0, 0.0, 0.0, 0.0))), covariance=np.zeros(36))
        twist = self.t["geometry_msgs/msg/TwistWithCovariance"](
            twist=Twist(linear=self.vector(speed_m_s, 0.0, 0.0), angular=self.vector(0.0, 0.0, 0.0)),
            covariance=np.zeros(36))
        return self.t["nav_msgs/msg/Odometry"](header=self.header(stamp_ns, "odom"), child_frame_id="base_link",
                                               pose=pose, twist=twist)

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros1:
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))


TOPICS = {"fix": ("/gps/fix", "sensor_msgs/msg/NavSatFix"), "imu": ("/imu/data", "sensor_msgs/msg/Imu"),
          "scan": ("/scan", "sensor_msgs/msg/LaserScan"), "odom": ("/odom", "nav_msgs/msg/Odometry")}


def write_bag(path: Path, records: list[list[Any]], kind: str, with_odom: bool = False,
              roles: Sequence[str] = ("fix", "imu", "scan")) -> Path:
    """Write a run's samples as a bag: ``kind`` is ``ros1``, ``sqlite3`` or ``mcap``.

    Times are the run's flight-controller seconds (from 1000 s, so that none is zero).
    An Imu goes out with each attitude, carrying the newest acceleration; with
    ``with_odom`` an Odometry with the GPS's speed goes out with each fix.
    """
    ros1 = kind == "ros1"
    m = _Messages(ros1)
    roles = tuple(roles) + (("odom",) if with_odom else ())
    if ros1:
        writer: Any = Writer1(path)
    else:
        writer = Writer2(path, version=8, storage_plugin=StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3)
    writer.open()
    try:
        conns = {role: writer.add_connection(TOPICS[role][0], TOPICS[role][1], typestore=m.store) for role in roles}
        accel = (0.0, 0.0)
        for rec in records:
            kind_, t = rec[0], rec[1] if len(rec) > 1 else None
            if not isinstance(t, float):
                continue
            ns = round((1000.0 + t) * 1e9)
            out: list[tuple[str, Any]] = []
            if kind_ == "accel":
                accel = (rec[2], rec[3])
            elif kind_ == "att" and "imu" in conns:
                _, _, heading, yaw_rate, roll, pitch = rec
                out.append(("imu", m.imu(ns, roll, pitch, heading, yaw_rate, accel)))
            elif kind_ == "gps":
                if "fix" in conns:
                    out.append(("fix", m.fix(ns, rec[2], rec[3])))
                if "odom" in conns and rec[4] is not None:
                    out.append(("odom", m.odom(ns, rec[4])))
            elif kind_ == "scan" and "scan" in conns:
                out.append(("scan", m.scan(ns, rec[2], rec[3])))
            for role, msg in out:
                writer.write(conns[role], ns, m.serialize(msg, TOPICS[role][1]))
    finally:
        writer.close()
    return path
