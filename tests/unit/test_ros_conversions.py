"""ROS messages to the companion's frames, with numbers worked out by hand.

REP 103: body x forward, y left, z up (FLU); world x east, y north, z up (ENU); angles
counter-clockwise seen from above.  The companion: heading clockwise from north, body
FRD, the LiDAR's angles counter-clockwise from the bow in degrees.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from rosbags.typesys import Stores, get_typestore

from companion.frames import (ccw_from_bow_to_cw_bearing_deg, enu_quaternion_to_ned_attitude_rad, enu_to_ned, flu_to_frd,
                              ros_scan_angles_ccw_deg)
from companion.io.ros_bag import imu_sample, laser_scan_beams, navsatfix_lat_lon_deg, odometry_sample

T = get_typestore(Stores.ROS2_HUMBLE).types
S45 = math.sin(math.radians(45.0))


def _q(x: float, y: float, z: float, w: float):
    return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _v(x: float, y: float, z: float):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _header():
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="laser")


def _scan(angle_min: float, inc: float, ranges: list[float], rmin: float = 0.1, rmax: float = 12.0):
    r = np.array(ranges, dtype=np.float32)
    return T["sensor_msgs/msg/LaserScan"](header=_header(), angle_min=angle_min, angle_max=angle_min + inc * (r.size - 1),
                                          angle_increment=inc, time_increment=0.0, scan_time=0.1, range_min=rmin,
                                          range_max=rmax, ranges=r, intensities=np.zeros(r.size, dtype=np.float32))


@pytest.mark.parametrize("q, heading_deg", [
    ((0.0, 0.0, S45, S45), 0.0),  # yaw_ENU = +90° (facing +y = north): heading 0
    ((0.0, 0.0, 0.0, 1.0), 90.0),  # yaw_ENU = 0 (facing east): heading 90
    ((0.0, 0.0, 1.0, 0.0), -90.0),  # yaw_ENU = 180° (west): heading 270 = -90
    ((0.0, 0.0, -S45, S45), -180.0),  # yaw_ENU = -90° (south): heading 180, in [-180, 180)
    ((0.0, 0.0, math.sin(math.radians(15)), math.cos(math.radians(15))), 60.0),  # yaw_ENU = 30°: 90 - 30
    ((0.0, 0.0, 2 * S45, 2 * S45), 0.0),  # not of unit length: the same rotation
])
def test_an_enu_yaw_is_a_heading_clockwise_from_north(q: tuple[float, ...], heading_deg: float) -> None:
    roll, pitch, heading = enu_quaternion_to_ned_attitude_rad(*q)
    assert_allclose([math.degrees(roll), math.degrees(pitch), math.degrees(heading)], [0.0, 0.0, heading_deg], atol=1e-9)


def test_roll_keeps_its_sign_and_pitch_changes_it() -> None:
    s5, c5 = math.sin(math.radians(5.0)), math.cos(math.radians(5.0))
    # +10° about x forward (FLU): the left side rises, starboard goes down: roll +10 in FRD as well
    roll, pitch, heading = enu_quaternion_to_ned_attitude_rad(s5, 0.0, 0.0, c5)
    assert_allclose([math.degrees(roll), math.degrees(pitch), math.degrees(heading)], [10.0, 0.0, 90.0], atol=1e-9)
    # +10° about y left (FLU) takes the bow down: pitch -10 (bow up positive in FRD)
    roll, pitch, heading = enu_quaternion_to_ned_attitude_rad(0.0, s5, 0.0, c5)
    assert_allclose([math.degrees(roll), math.degrees(pitch), math.degrees(heading)], [0.0, -10.0, 90.0], atol=1e-9)


def test_the_attitude_matches_the_rotation_matrices_of_the_two_conventions() -> None:
    """R_NED←FRD = P · R_ENU←FLU · Q, with P swapping east/north and flipping up, Q flipping y and z."""
    def quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])

    def euler_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
        cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
        return (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
                @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))

    p = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    q_flip = np.diag([1.0, -1.0, -1.0])
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        roll, pitch, heading = enu_quaternion_to_ned_attitude_rad(*q)
        assert_allclose(euler_matrix(roll, pitch, heading), p @ quat_matrix(*q) @ q_flip, atol=1e-12)


def test_a_zero_quaternion_is_refused() -> None:
    with pytest.raises(ValueError, match="non-zero"):
        enu_quaternion_to_ned_attitude_rad(0.0, 0.0, 0.0, 0.0)


def test_vectors_change_frames() -> None:
    assert flu_to_frd(1.0, 2.0, 9.8) == (1.0, -2.0, -9.8)
    assert enu_to_ned(3.0, 4.0, 1.0) == (4.0, 3.0, -1.0)


def test_laser_scan_angles_are_the_papers_in_degrees() -> None:
    assert_allclose(ros_scan_angles_ccw_deg(-math.pi / 2, math.pi / 2, 3), [-90.0, 0.0, 90.0], atol=1e-12)
    # REP 103: +90° is to the left, the port beam; as a bearing clockwise from the bow, -90
    assert ccw_from_bow_to_cw_bearing_deg(float(ros_scan_angles_ccw_deg(-math.pi / 2, math.pi / 2, 3)[2])) == -90.0


def test_laser_scan_ranges_outside_their_limits_are_no_returns() -> None:
    angles, ranges = laser_scan_beams(_scan(0.0, math.radians(90.0), [1.0, math.inf, 0.05, 20.0]))
    assert_allclose(angles, [0.0, 90.0, 180.0, 270.0], atol=1e-9)
    assert ranges[0] == 1.0 and np.isnan(ranges[1:]).all()


def test_a_scanner_turning_clockwise_is_put_in_ascending_order() -> None:
    angles, ranges = laser_scan_beams(_scan(math.radians(90.0), math.radians(-45.0), [1.0, 2.0, 3.0]))
    assert_allclose(angles, [0.0, 45.0, 90.0], atol=1e-9)
    assert_allclose(ranges, [3.0, 2.0, 1.0])


def test_a_scan_of_361_beams_over_the_circle_keeps_one_turn() -> None:
    inc = 2.0 * math.pi / 360.0
    angles, ranges = laser_scan_beams(_scan(-math.pi, inc, [float(k % 7 + 1) for k in range(361)]))
    assert angles.size == ranges.size == 360
    assert angles[0] == pytest.approx(-180.0) and angles[-1] == pytest.approx(179.0)


def test_imu_rates_and_accelerations_go_to_frd() -> None:
    msg = T["sensor_msgs/msg/Imu"](header=_header(), orientation=_q(0.0, 0.0, 0.0, 1.0), orientation_covariance=np.zeros(9),
                                   angular_velocity=_v(0.0, 0.0, 0.1), angular_velocity_covariance=np.zeros(9),
                                   linear_acceleration=_v(0.5, 0.2, 9.8), linear_acceleration_covariance=np.zeros(9))
    attitude, yaw_rate, accel = imu_sample(msg)
    assert attitude is not None and math.degrees(attitude[2]) == pytest.approx(90.0)
    assert yaw_rate == -0.1  # turning left (counter-clockwise) is a negative clockwise rate
    assert accel == (0.5, -0.2)  # 0.2 m/s² to the left is -0.2 to starboard


def test_an_imu_without_orientation_gives_none() -> None:
    cov = np.zeros(9)
    cov[0] = -1.0  # REP 145: no orientation estimate
    msg = T["sensor_msgs/msg/Imu"](header=_header(), orientation=_q(0.0, 0.0, 0.0, 1.0), orientation_covariance=cov,
                                   angular_velocity=_v(0.0, 0.0, 0.0), angular_velocity_covariance=np.zeros(9),
                                   linear_acceleration=_v(0.0, 0.0, 9.8), linear_acceleration_covariance=np.zeros(9))
    assert imu_sample(msg)[0] is None


@pytest.mark.parametrize("status, lat, lon, expected", [
    (0, 35.1, 129.1, (35.1, 129.1)),
    (2, 35.1, 129.1, (35.1, 129.1)),  # GBAS fix
    (-1, 35.1, 129.1, None),  # no fix
    (0, math.nan, 129.1, None),
])
def test_navsatfix(status: int, lat: float, lon: float, expected: tuple[float, float] | None) -> None:
    msg = T["sensor_msgs/msg/NavSatFix"](header=_header(), status=T["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
                                         latitude=lat, longitude=lon, altitude=0.0, position_covariance=np.zeros(9),
                                         position_covariance_type=0)
    assert navsatfix_lat_lon_deg(msg) == expected


def test_odometry_pose_is_enu_and_its_twist_the_body_speed() -> None:
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=3.0, y=4.0, z=0.0),
                                         orientation=_q(0.0, 0.0, S45, S45)), covariance=np.zeros(36))
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=_v(0.3, 0.4, 0.0), angular=_v(0.0, 0.0, -0.2)), covariance=np.zeros(36))
    msg = T["nav_msgs/msg/Odometry"](header=_header(), child_frame_id="base_link", pose=pose, twist=twist)
    (north, east), attitude, speed, yaw_rate = odometry_sample(msg)
    assert (north, east) == (4.0, 3.0)  # x east 3 m, y north 4 m
    assert attitude is not None and math.degrees(attitude[2]) == pytest.approx(0.0, abs=1e-9)  # facing north
    assert speed == pytest.approx(0.5)
    assert yaw_rate == pytest.approx(0.2)  # clockwise
