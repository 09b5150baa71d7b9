"""The SITL driven over loopback MAVLink with plain pymavlink, as a ground station would.

Times in assertions are simulated time (from the vehicle's time stamps) wherever the
behaviour is defined in simulated time; the simulation runs at 10-20x.
"""
from __future__ import annotations

import hashlib
import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.cli import main as cli_main
from sitl.fc import EKF_ORIGIN_DELAY_S
from sitl.fc_params import ParamStore
from sitl.mavlink_server import EndpointError, SigningKeyError, load_signing_key, validate_endpoint
from sitl.sim import SimConfig, Simulation

def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


Start = Callable[..., Any]  # the start_sitl fixture (tests/sitl/conftest.py) -> RunningSitl
Gcs = Any  # conftest.Gcs: a pymavlink client
MANUAL, HOLD, INITIALISING = 0, 4, 16


def wait_mode(gcs: Gcs, mode: int, timeout_s: float = 5.0) -> Any:
    return gcs.wait("HEARTBEAT", timeout_s, lambda m: m.get_srcComponent() == 1 and m.custom_mode == mode)


def arm(gcs: Gcs) -> None:
    assert wait_mode(gcs, MANUAL) is not None
    ack = gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def servo_outputs(gcs: Gcs, cond: Callable[[Any], bool], timeout_s: float = 5.0, keep: Callable[[], None] | None = None) -> Any:
    """Wait for SERVO_OUTPUT_RAW matching ``cond``, calling ``keep`` (e.g. re-sending overrides) meanwhile."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if keep is not None:
            keep()
        msg = gcs.wait("SERVO_OUTPUT_RAW", 0.2, cond)
        if msg is not None:
            return msg
    return None


# ---------------------------------------------------------------- identity and streams
@pytest.mark.slow
def test_heartbeat_identity_and_initialising_then_manual(start_sitl: Start) -> None:
    sitl = start_sitl(run=False, gps_fix_delay_s=8.0, speedup=10.0)
    gcs = sitl.gcs()
    sitl.start()
    hb = gcs.wait("HEARTBEAT")
    assert hb is not None
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.custom_mode == INITIALISING
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 from the first message
    ack = gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mav.MAV_RESULT_FAILED  # not armable while initialising
    assert wait_mode(gcs, MANUAL, 5.0) is not None
    home = gcs.wait("HOME_POSITION", 3.0)
    assert home is not None and abs(home.latitude * 1e-7 - 35.0) < 5.0
    # time stamps follow simulated time: boot time has passed the 8 s of the GPS delay
    st = gcs.wait("SYSTEM_TIME")
    assert st is not None and st.time_boot_ms >= 8000
    names = set()
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        m = gcs.conn.recv_match(blocking=True, timeout=0.1)
        if m is not None:
            names.add(m.get_type())
    assert {
        "HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE", "SCALED_IMU", "RAW_IMU",
        "VFR_HUD", "RC_CHANNELS", "SERVO_OUTPUT_RAW", "SYSTEM_TIME", "HOME_POSITION", "MISSION_CURRENT",
    } <= names


@pytest.mark.slow
def test_set_message_interval_changes_a_rate(start_sitl: Start) -> None:
    sitl = start_sitl(speedup=10.0)
    gcs = sitl.gcs()
    assert gcs.wait("HEARTBEAT") is not None
    ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 50_000)  # 20 Hz
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    gcs.drain()
    stamps = []
    deadline = time.monotonic() + 5.0
    while len(stamps) < 41 and time.monotonic() < deadline:
        m = gcs.wait("ATTITUDE", 1.0)
        if m is not None:
            stamps.append(m.time_boot_ms)
    assert len(stamps) == 41
    mean_ms = (stamps[-1] - stamps[0]) / 40
    assert mean_ms == pytest.approx(50.0, abs=3.0)
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, -1)
    gcs.drain()
    assert gcs.wait("ATTITUDE", 0.5) is None  # 5 s simulated without one
    gcs.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTRA2, 10, 1)  # VFR_HUD at 10 Hz
    gcs.wait("VFR_HUD")
    first, last = gcs.wait("VFR_HUD"), None
    for _ in range(10):
        last = gcs.wait("VFR_HUD")
    assert first is not None and last is not None
    assert sitl.sim.server.stream_interval_s(0, mav.MAVLINK_MSG_ID_VFR_HUD) == pytest.approx(0.1)
    ack = gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED  # the ACK first, then the message
    version = gcs.wait("AUTOPILOT_VERSION", 2.0)
    assert version is not None and version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2


# ---------------------------------------------------------------- parameters
def _attitude_interval_ms(gcs: Gcs, n: int) -> float:
    """Mean interval of the next ``n`` ATTITUDE messages, in their own time_boot_ms."""
    gcs.drain()
    stamps: list[int] = []
    deadline = time.monotonic() + 5.0
    while len(stamps) < n + 1 and time.monotonic() < deadline:
        m = gcs.wait("ATTITUDE", 1.0)
        if m is not None:
            stamps.append(m.time_boot_ms)
    assert len(stamps) == n + 1
    return (stamps[-1] - stamps[0]) / n


@pytest.mark.slow
def test_intervals_faster_than_40_hz_are_denied_and_keep_the_old_rate(start_sitl: Start) -> None:
    """As ArduPilot: under 25 000 us is DENIED and the message stays at 1 Hz; 25 000 us is taken."""
    sitl = start_sitl(speedup=10.0)
    gcs = sitl.gcs()
    assert gcs.wait("HEARTBEAT") is not None
    for interval_us in (20_000, 24_999, 1):
        ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, interval_us)
        assert ack is not None and ack.result == mav.MAV_RESULT_DENIED
    assert _attitude_interval_ms(gcs, 3) == pytest.approx(1000.0, abs=30.0)
    ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 25_000)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert _attitude_interval_ms(gcs, 40) == pytest.approx(25.0, abs=2.0)
    ack = gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 10_000)
    assert ack.result == mav.MAV_RESULT_DENIED
    assert _attitude_interval_ms(gcs, 40) == pytest.approx(25.0, abs=2.0)  # the accepted rate stays


@pytest.mark.slow
def test_global_position_is_zero_until_the_ekf_origin_is_set(start_sitl: Start) -> None:
    """GLOBAL_POSITION_INT reads lat = lon = 0 for the first EKF_ORIGIN_DELAY_S, GPS_RAW_INT has the fix."""
    sitl = start_sitl(run=False, speedup=5.0)
    gcs = sitl.gcs()
    sitl.start()
    early = gcs.wait("GLOBAL_POSITION_INT", cond=lambda m: m.time_boot_ms < 8000)
    assert early is not None and (early.lat, early.lon) == (0, 0)
    raw = gcs.wait("GPS_RAW_INT", cond=lambda m: m.fix_type >= 3 and m.time_usec < 8_000_000)
    assert raw is not None and abs(raw.lat * 1e-7 - 35.0) < 5.0
    text = gcs.wait("STATUSTEXT", 5.0, cond=lambda m: "origin set" in m.text)
    assert text is not None and text.text == "EKF3 IMU0 origin set"
    late = gcs.wait("GLOBAL_POSITION_INT", 2.0)
    assert late is not None and late.time_boot_ms >= EKF_ORIGIN_DELAY_S * 1000
    assert abs(late.lat * 1e-7 - raw.lat * 1e-7) < 1e-3 and abs(late.lon * 1e-7 - raw.lon * 1e-7) < 1e-3


@pytest.mark.slow
def test_parameters_read_set_alias_and_save(start_sitl: Start, tmp_path: Path) -> None:
    saved = tmp_path / "saved.parm"
    sitl = start_sitl(param_save_path=str(saved))
    gcs = sitl.gcs()
    v = gcs.param("SERVO1_FUNCTION")
    assert v is not None and v.param_value == 73 and v.param_type == mav.MAV_PARAM_TYPE_INT16
    count = v.param_count
    # by index
    gcs.mav.param_request_read_send(1, 1, b"", v.param_index)
    by_index = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_index == v.param_index)
    assert by_index.param_id == "SERVO1_FUNCTION"
    # set, echo, alias both ways
    echo = gcs.set_param("SYSID_MYGCS", 250)
    assert echo is not None and echo.param_value == 250
    assert gcs.param("MAV_GCS_SYSID").param_value == 250
    assert gcs.set_param("MAV_GCS_SYSID", 255).param_value == 255
    assert gcs.param("SYSID_MYGCS").param_value == 255
    echo = gcs.set_param("WP_RADIUS", 3.25)
    assert echo.param_value == pytest.approx(3.25)
    # unknown: no reply, as ArduPilot
    gcs.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    assert gcs.wait("PARAM_VALUE", 0.5, lambda m: m.param_id == "NO_SUCH_PARAM") is None
    # the whole list
    gcs.mav.param_request_list_send(1, 1)
    seen: set[str] = set()
    deadline = time.monotonic() + 10.0
    while len(seen) < count and time.monotonic() < deadline:
        m = gcs.wait("PARAM_VALUE", 1.0)
        if m is not None:
            seen.add(m.param_id)
    assert len(seen) == count
    # PREFLIGHT_STORAGE writes a .parm that loads back
    ack = gcs.command(mav.MAV_CMD_PREFLIGHT_STORAGE, 1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    store = ParamStore()
    store.load_parm(saved)
    assert store.get("WP_RADIUS") == pytest.approx(3.25)
    assert store.get("SERVO1_FUNCTION") == 73


# ---------------------------------------------------------------- missions
@pytest.mark.slow
def test_mission_upload_and_download_round_trip(start_sitl: Start) -> None:
    sitl = start_sitl()
    gcs = sitl.gcs()
    assert wait_mode(gcs, MANUAL) is not None
    lat0, lon0 = 35.2, 129.1
    items = [(0, lat0, lon0, 0.0)] + [(i, lat0 + 1e-4 * i, lon0 + 2e-4 * i, 0.0) for i in (1, 2, 3)]
    gcs.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
    ack = None
    deadline = time.monotonic() + 10.0
    while ack is None and time.monotonic() < deadline:
        m = gcs.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 2.0)
        assert m is not None, "no request from the vehicle"
        if m.get_type() == "MISSION_ACK":
            ack = m
            break
        seq, lat, lon, alt = items[m.seq]
        gcs.mav.mission_item_int_send(
            1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 2.5, 0, 0, round(lat * 1e7), round(lon * 1e7), alt, mav.MAV_MISSION_TYPE_MISSION,
        )
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED
    # download
    gcs.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    count = gcs.wait("MISSION_COUNT")
    assert count is not None and count.count == 4
    got = []
    for seq in range(count.count):
        gcs.mav.mission_request_int_send(1, 1, seq, mav.MAV_MISSION_TYPE_MISSION)
        item = gcs.wait("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s)
        assert item is not None
        got.append(item)
    gcs.mav.mission_ack_send(1, 1, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
    for item, (seq, lat, lon, _) in zip(got[1:], items[1:]):
        assert (item.seq, item.command, item.x, item.y, item.param2) == (seq, 16, round(lat * 1e7), round(lon * 1e7), 2.5)
    home = sitl.sim.fc.home
    assert home is not None and got[0].x == round(home.lat_deg * 1e7)  # item 0 is home
    current = gcs.wait("MISSION_CURRENT", cond=lambda m: m.total == 3)
    assert current is not None
    gcs.mav.mission_clear_all_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_COUNT").count == 1


@pytest.mark.slow
def test_auto_follows_an_uploaded_mission(start_sitl: Start) -> None:
    sitl = start_sitl(speedup=20.0)
    gcs = sitl.gcs()
    assert wait_mode(gcs, MANUAL) is not None
    home = gcs.wait("HOME_POSITION")
    lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
    wp_lat = lat0 + math.degrees(12.0 / 6378100.0)  # 12 m north of home
    items = [(lat0, lon0), (wp_lat, lon0)]
    gcs.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
    for _ in items:
        req = gcs.wait("MISSION_REQUEST_INT")
        assert req is not None
        lat, lon = items[req.seq]
        gcs.mav.mission_item_int_send(1, 1, req.seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0, 1, 0, 2.0, 0, 0,
                                      round(lat * 1e7), round(lon * 1e7), 0.0, 0)
    assert gcs.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    arm(gcs)
    ack = gcs.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    done = gcs.wait("STATUSTEXT", 10.0, lambda m: m.text == "Mission Complete")
    assert done is not None
    lat, _, _ = _position(gcs)
    assert abs(math.radians(lat - wp_lat) * 6378100.0) < 4.0  # GPS error included


# ---------------------------------------------------------------- driving with overrides
def _position(gcs: Gcs) -> tuple[float, float, float]:
    gcs.drain()
    m = gcs.wait("GLOBAL_POSITION_INT", cond=lambda m: (m.lat, m.lon) != (0, 0))  # once the EKF has its origin
    assert m is not None
    return m.lat * 1e-7, m.lon * 1e-7, m.hdg * 0.01


@pytest.mark.slow
def test_manual_overrides_move_and_turn_the_boat_then_time_out(start_sitl: Start) -> None:
    sitl = start_sitl(speedup=10.0)
    gcs = sitl.gcs()
    # ArduPilot's default override timeout, 3 s (the boat's file sets 1 s: tests/sitl/test_fc.py):
    # at 10x a test that resends every 50 ms of wall time keeps well inside it on a loaded host
    echo = gcs.set_param("RC_OVERRIDE_TIME", 3.0)
    assert echo is not None and echo.param_value == 3.0
    arm(gcs)
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000)
    lat0, lon0, hdg0 = _position(gcs)
    out = servo_outputs(gcs, lambda m: (m.servo1_raw, m.servo3_raw) == (1785, 1785), keep=lambda: gcs.override(ch3=1800))
    assert out is not None
    t_end = time.monotonic() + 1.0  # 10 s simulated ahead at ~1.5 m/s
    while time.monotonic() < t_end:
        gcs.override(ch3=1800)
        time.sleep(0.05)
    lat1, lon1, _ = _position(gcs)
    north = math.radians(lat1 - lat0) * 6378100.0
    east = math.radians(lon1 - lon0) * 6378100.0 * math.cos(math.radians(lat0))
    moved_along = north * math.cos(math.radians(hdg0)) + east * math.sin(math.radians(hdg0))
    assert moved_along > 8.0
    # steering ch1 high with throttle neutral: clockwise pivot, heading grows
    out = servo_outputs(gcs, lambda m: (m.servo1_raw, m.servo3_raw) == (1787, 1213), keep=lambda: gcs.override(ch1=1800, ch3=1500))
    assert out is not None
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 50_000)
    assert gcs.wait("ATTITUDE", cond=lambda m: m.yawspeed > 0.2) is not None
    yaws = []
    while len(yaws) < 20:  # 1 s simulated of attitude at 20 Hz
        gcs.override(ch1=1800, ch3=1500)
        m = gcs.wait("ATTITUDE", 1.0)
        assert m is not None
        yaws.append(m.yaw)
    steps = [math.remainder(b - a, 2 * math.pi) for a, b in zip(yaws, yaws[1:])]
    assert all(step > 0 for step in steps)  # heading grows: clockwise
    assert sum(steps) > 0.3
    # last override, then silence: back to trim about RC_OVERRIDE_TIME later (simulated)
    gcs.override(ch1=1500, ch3=1800)
    last = servo_outputs(gcs, lambda m: m.servo1_raw > 1700)
    assert last is not None
    back = servo_outputs(gcs, lambda m: (m.servo1_raw, m.servo3_raw) == (1500, 1500), timeout_s=3.0)
    assert back is not None
    elapsed_s = ((back.time_usec - last.time_usec) & 0xFFFFFFFF) * 1e-6
    assert 2.6 <= elapsed_s <= 4.0  # 3 s timeout + slew down at 100 %/s (ArduPilot: ~3.4 s)


@pytest.mark.slow
def test_overrides_from_wrong_sysid_are_ignored_and_release_stops(start_sitl: Start) -> None:
    sitl = start_sitl(udp_links=1, speedup=10.0)
    gcs = sitl.gcs()
    companion = sitl.gcs(f"udpin:127.0.0.1:{sitl.udp_ports[0]}", sysid=1, compid=191)
    assert companion.wait("HEARTBEAT") is not None  # a udpin client answers whom it has heard
    arm(gcs)
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000)
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        companion.override(ch3=1800)  # sysid 1 is not MAV_GCS_SYSID (255)
        time.sleep(0.05)
    out = gcs.wait("SERVO_OUTPUT_RAW")
    assert (out.servo1_raw, out.servo3_raw) == (1500, 1500)
    # the same overrides from the GCS sysid drive; 0 releases at once (then the slew)
    assert servo_outputs(gcs, lambda m: m.servo1_raw == 1785, keep=lambda: gcs.override(ch3=1800)) is not None
    gcs.override(ch3=0)
    start = gcs.wait("SERVO_OUTPUT_RAW")
    back = servo_outputs(gcs, lambda m: (m.servo1_raw, m.servo3_raw) == (1500, 1500), timeout_s=2.0)
    assert back is not None and (back.time_usec - start.time_usec) * 1e-6 < 1.0


@pytest.mark.slow
def test_hold_stops_the_thrusters(start_sitl: Start) -> None:
    sitl = start_sitl(speedup=10.0)
    gcs = sitl.gcs()
    arm(gcs)
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000)
    assert servo_outputs(gcs, lambda m: m.servo1_raw == 1785, keep=lambda: gcs.override(ch3=1800)) is not None
    ack = gcs.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, HOLD)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert wait_mode(gcs, HOLD) is not None
    out = servo_outputs(gcs, lambda m: (m.servo1_raw, m.servo3_raw) == (1500, 1500), keep=lambda: gcs.override(ch3=1800))
    assert out is not None
    # SET_MODE message back to MANUAL
    gcs.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MANUAL)
    assert gcs.wait("COMMAND_ACK", cond=lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE).result == 0
    assert wait_mode(gcs, MANUAL) is not None


@pytest.mark.slow
def test_do_set_servo_only_on_disabled_or_passthrough_outputs(start_sitl: Start) -> None:
    sitl = start_sitl(speedup=10.0)
    gcs = sitl.gcs()
    arm(gcs)
    gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000)
    gcs.drain()
    ack = gcs.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1700)
    assert ack.result == mav.MAV_RESULT_FAILED
    text = gcs.wait("STATUSTEXT", cond=lambda m: "ServoRelayEvent" in m.text)
    assert text is not None and text.text == "ServoRelayEvent: Channel 1 is already in use"
    assert gcs.set_param("SERVO1_FUNCTION", 0).param_value == 0
    gcs.wait("SYSTEM_TIME")
    time.sleep(0.2)  # > 1 s simulated: the output map is refreshed
    ack = gcs.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1700)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    out = servo_outputs(gcs, lambda m: m.servo1_raw == 1700)
    assert out is not None and out.servo3_raw == 1500  # only the port thruster
    turning = gcs.wait("ATTITUDE", cond=lambda m: m.yawspeed > 0.1)  # port thrust alone: clockwise
    assert turning is not None
    time.sleep(0.6)  # 6 s simulated: no timeout on a servo value
    assert gcs.wait("SERVO_OUTPUT_RAW").servo1_raw == 1700


# ---------------------------------------------------------------- signing and routing
@pytest.mark.slow
def test_signing_refuses_unsigned_commands_while_telemetry_flows(start_sitl: Start, tmp_path: Path) -> None:
    key_file = tmp_path / "key.txt"
    key_file.write_text("boat passphrase\n")
    key = load_signing_key(key_file)
    assert key == hashlib.sha256(b"boat passphrase").digest()
    sitl = start_sitl(udp_links=1, signing_key=key, speedup=10.0)
    unsigned = sitl.gcs()
    signed = sitl.gcs(f"udpin:127.0.0.1:{sitl.udp_ports[0]}", signing_key=key)
    hb = unsigned.wait("HEARTBEAT", cond=lambda m: m.custom_mode == MANUAL)
    assert hb is not None  # telemetry flows to an unsigned GCS
    assert signed.wait("HEARTBEAT") is not None
    assert unsigned.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.5) is None
    unsigned.mav.param_set_send(1, 1, b"WP_RADIUS", 7.0, mav.MAV_PARAM_TYPE_REAL32)
    signed.heartbeat()
    v = signed.param("WP_RADIUS")
    assert v is not None and v.param_value != 7.0
    assert sitl.sim.server is not None and sitl.sim.server.rejected_count >= 2
    ack = signed.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    assert unsigned.wait("HEARTBEAT", cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) is not None


@pytest.mark.slow
def test_routing_between_endpoints(start_sitl: Start) -> None:
    sitl = start_sitl(udp_links=1, speedup=10.0)
    gcs = sitl.gcs()
    companion = sitl.gcs(f"udpin:127.0.0.1:{sitl.udp_ports[0]}", sysid=1, compid=191)
    assert companion.wait("HEARTBEAT") is not None
    # untargeted from the companion reaches the GCS on the other link
    companion.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    companion.mav.named_value_float_send(0, b"clear_m", 4.5)
    hb = gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 191)
    assert hb is not None and hb.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
    nv = gcs.wait("NAMED_VALUE_FLOAT")
    assert nv is not None and nv.name == "clear_m" and nv.get_srcSystem() == 1
    # untargeted from the GCS reaches the companion
    gcs.heartbeat()
    gcs.mav.statustext_send(mav.MAV_SEVERITY_INFO, b"hello boat")
    st = companion.wait("STATUSTEXT", cond=lambda m: m.text == "hello boat")
    assert st is not None and (st.get_srcSystem(), st.get_srcComponent()) == (255, 190)
    # targeted at the companion: forwarded there, not answered by the autopilot
    gcs.mav.command_long_send(1, 191, mav.MAV_CMD_DO_SET_SERVO, 0, 5, 1600, 0, 0, 0, 0, 0)
    fwd = companion.wait("COMMAND_LONG")
    assert fwd is not None and fwd.target_component == 191
    assert gcs.wait("COMMAND_ACK", 0.5) is None


# ---------------------------------------------------------------- pacing, determinism, CLI
@pytest.mark.slow
def test_speedup_20_runs_60_s_in_under_5_s() -> None:
    config = SimConfig(scenario="towing-tank-1", speedup=20.0, duration_s=60.0, endpoints=("udpout:127.0.0.1:9",), serial=())
    with Simulation(config) as sim:
        summary = sim.run()
    assert summary.sim_time_s == pytest.approx(60.0)
    assert 2.9 < summary.wall_time_s < 5.0


def test_same_seed_gives_the_same_run(tmp_path: Path) -> None:
    logs = []
    for run in range(2):
        path = tmp_path / f"run{run}.csv"
        config = SimConfig(scenario="towing-tank-1", speedup=0.0, duration_s=8.0, serial=(), log_path=str(path), seed=7)
        with Simulation(config) as sim:
            sim.fc.params.set("ARMING_SKIPCHK", -1)
            sim.fc.arm(0.0)
            sim.fc.params.set("RC_OVERRIDE_TIME", -1)
            sim.fc.handle_rc_override(0.0, 255, [1600, 65535, 1800] + [65535] * 5 + [0] * 10)
            sim.run()
            gps = sim.fc.gps
        logs.append((path.read_text(), gps))
    assert logs[0] == logs[1]
    assert "MANUAL" in logs[0][0]
    other = SimConfig(scenario="towing-tank-1", speedup=0.0, duration_s=2.0, serial=(), seed=8)
    with Simulation(other) as sim:
        sim.run()
        assert sim.fc.gps != logs[0][1]


def test_cli_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad_parm = tmp_path / "bad.parm"
    bad_parm.write_text("WP_RADIUS 2\nBOGUS one\n")
    for argv in (
        ["--mavlink", "127.0.0.1:5760"],
        ["--scenario", "no-such-scenario", "--serial", "none"],
        ["--params", str(bad_parm), "--serial", "none"],
        ["--signing-key", str(tmp_path / "missing.key"), "--serial", "none"],
        ["--speedup", "-1"],
    ):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("boat-sitl: error:")


def test_cli_bad_parm_names_file_and_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad_parm = tmp_path / "bad.parm"
    bad_parm.write_text("WP_RADIUS 2\nBOGUS one\n")
    assert cli_main(["--params", str(bad_parm), "--serial", "none"]) == 2
    assert f"{bad_parm}:2: bad value 'one' for BOGUS" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_runs_for_a_duration_and_prints_what_it_serves(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    log = tmp_path / "truth.csv"
    status = cli_main(["--fast", "--duration", "3", "--mavlink", "udpout:127.0.0.1:9", "--log", str(log), "--serial", "gps,imu,lidar"])
    out = capsys.readouterr().out
    assert status == 0
    assert "MAVLink udpout:127.0.0.1:9" in out
    assert "gps on /dev/" in out and "lidar on /dev/" in out
    rows = log.read_text().splitlines()
    assert rows[0].startswith("t_s,north_m,east_m,heading_deg")
    assert len(rows) == 1 + 30


@pytest.mark.slow
def test_cli_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    link = tmp_path / "lidar"
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "--mavlink", f"tcpin:127.0.0.1:{port}", "--lidar-link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    try:
        assert proc.stdout is not None
        lines = [proc.stdout.readline() for _ in range(4)]  # scenario, MAVLink, gps, imu...
        assert any("MAVLink tcpin" in line for line in lines)
        deadline = time.monotonic() + 5.0
        while not link.is_symlink() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert link.is_symlink()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)
    assert proc.returncode == 0, err
    assert "stopped at t =" in out
    assert not link.exists() and not link.is_symlink()  # ptys closed, link removed


def test_endpoint_and_key_validation(tmp_path: Path) -> None:
    for good in ("tcpin:127.0.0.1:5760", "udpout:127.0.0.1:14550", "udpin:0.0.0.0:14550", "tcp:localhost:5760"):
        assert validate_endpoint(good) == good
    for bad in ("127.0.0.1:5760", "udp:1.2.3.4", "serial:/dev/ttyS0", "tcpin:127.0.0.1:99999"):
        with pytest.raises(EndpointError):
            validate_endpoint(bad)
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    assert load_signing_key(raw) == bytes(range(32))
    hexkey = tmp_path / "hex.key"
    hexkey.write_text("ab" * 32)
    assert load_signing_key(hexkey) == bytes([0xAB]) * 32
    empty = tmp_path / "empty.key"
    empty.write_text("  \n")
    with pytest.raises(SigningKeyError, match="empty"):
        load_signing_key(empty)
