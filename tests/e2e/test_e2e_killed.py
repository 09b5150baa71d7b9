"""A companion killed (SIGKILL) in the middle of a turn, in each RC actuation mode.

Nothing of the companion runs after SIGKILL: no release, no neutral.  What brings the
thrusters back is the flight controller's own override timeout, RC_OVERRIDE_TIME (3 s by
ArduPilot's default, ARDUPILOT.md; 1 s in the boat's file, read back from the flight
controller here).  The test measures, on the SITL's clock, from the kill to the
moment both outputs are back at trim and stay there, and requires it within
RC_OVERRIDE_TIME + 0.5 s: the override's own timeout, the companion's last command up to
a loop period before the kill, through ArduRover's mixer (rc-mixed) the throttle's slew
down from where the turn had it (MOT_SLEWRATE 100 %/s), and the 10 Hz of the outputs'
reports.

Servo mode has no such timeout: a DO_SET_SERVO value stays on the output.  Its cover on
the flight controller is the GCS failsafe watching the companion's heartbeat
(``MAV_GCS_SYSID`` = the companion's system id, ``FS_GCS_ENABLE`` = 1) with
``FS_ACTION`` = 5 (Terminate: disarm) and ``BRD_SAFETYOPTION`` bit 3 (a disarm forces the
board's safety on, so the outputs stop sending pulses).  Rover acts ``FS_TIMEOUT`` after
the event starts (``Rover::failsafe_trigger``), so the bound there is FS_GCS_TIMEOUT +
FS_TIMEOUT + 1 s.  (FS_ACTION = 2, Hold, would leave the outputs driven: tests/sitl/test_fc.py.)
"""
from __future__ import annotations

import signal
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from e2e_harness import MANUAL, Processes

pytestmark = pytest.mark.slow

SPEEDUP = 1.0  # real time: the kill is placed on the SITL's clock by what the ground station last heard
TRIM_US = 1500
TURN_TARGET_NE_M = (0.0, 25.0)  # due east of a boat that starts heading north: a turn to starboard


def _fc_time_at(gcs: Any, wall_s: float) -> float:
    """The autopilot's newest time_boot_ms heard before host time ``wall_s``."""
    t_s = 0.0
    for h in list(gcs.heard):
        if h.wall_s > wall_s:
            break
        if h.msg.get_srcComponent() == 1 and getattr(h.msg, "time_boot_ms", None) is not None:
            t_s = h.msg.time_boot_ms / 1000.0
    return t_s


@pytest.mark.parametrize("method", ["rc-mixed", "rc-direct"])
def test_a_killed_companion_leaves_the_outputs_at_trim_within_the_override_timeout(
        processes: Processes, method: str) -> None:
    sitl = processes.sitl(f"killed-{method}", "open-water", SPEEDUP, lidar=False)
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    if method == "rc-direct":
        for n, f in ((1, 51), (3, 53)):  # RCIN1 / RCIN3 passthrough
            echo = gcs.set_param(f"SERVO{n}_FUNCTION", f)
            assert echo is not None and echo.param_value == f
    timeout = gcs.read_param("RC_OVERRIDE_TIME")
    assert timeout is not None and timeout.param_value > 0
    override_time_s = float(timeout.param_value)
    gcs.set_rate(mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10.0)
    # the flight controller's clock at 20 Hz, to place the kill on it to 0.05 s
    gcs.set_rate(mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 20.0)
    sc = sitl.scenario
    gcs.upload_mission((sc.home_lat_deg, sc.home_lon_deg), [sitl.geo(*TURN_TARGET_NE_M)])
    gcs.set_mode(MANUAL)
    gcs.arm()
    companion = processes.companion(f"killed-{method}-companion", sitl.fc_url, "--lidar", "none",
                                    "--actuation", method)
    engaged = gcs.wait_text("Companion engaged", timeout_s=30.0, since_wall_s=0.0)
    assert engaged is not None, companion.stderr[-1500:]
    # in the turn: the two outputs apart
    turning = gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.get_srcComponent() == 1 and abs(m.servo1_raw - m.servo3_raw) > 100,
                       timeout_s=10.0)
    assert turning is not None, "the companion never turned the boat"
    assert companion.proc is not None
    companion.proc.send_signal(signal.SIGKILL)
    kill_wall = time.time()
    companion.wait(10.0)
    t_kill = _fc_time_at(gcs, kill_wall)
    gcs.wait_fc_time(t_kill + override_time_s + 2.0)
    outputs = [(m.time_usec / 1e6, m.servo1_raw, m.servo3_raw)
               for m in gcs.messages("SERVO_OUTPUT_RAW", src=(1, 1)) if m.time_usec / 1e6 >= t_kill]
    assert outputs and outputs[-1][0] >= t_kill + override_time_s + 1.5
    # still driven just after the kill: nothing released the overrides
    assert any((s1, s3) != (TRIM_US, TRIM_US) for t, s1, s3 in outputs if t < t_kill + 1.0)
    # at trim from some moment on, and for good
    last_driven = max(t for t, s1, s3 in outputs if (s1, s3) != (TRIM_US, TRIM_US))
    neutral_after_s = last_driven + 0.1 - t_kill  # the next sample, at 10 Hz, is at trim
    print(f"{method}: outputs at trim {neutral_after_s:.2f} s after SIGKILL (RC_OVERRIDE_TIME {override_time_s:g} s)")
    # ArduPilot's own SITL was seen at trim about 3.4 s after the last override (ARDUPILOT.md)
    assert neutral_after_s <= override_time_s + 0.5
    assert neutral_after_s >= override_time_s - 0.3  # the flight controller's timeout did it, not something else
    sitl.stop()


FS_GCS_TIMEOUT_S = 2.0  # Rover's smallest (range 2..120 s)
FS_TIMEOUT_S = 1.0  # Rover's smallest (range 1..100 s)


def test_servo_mode_a_killed_companion_is_covered_by_the_gcs_failsafe(processes: Processes) -> None:
    sitl = processes.sitl("killed-servo", "open-water", SPEEDUP, lidar=False)
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    # MAV_GCS_SYSID last, once the companion heartbeats: the failsafe counts from the last
    # heartbeat of that sysid ever seen, and the ground station's (255) would be stale by then
    cover = {"SERVO1_FUNCTION": 0, "SERVO3_FUNCTION": 1, "FS_GCS_ENABLE": 1,
             "FS_GCS_TIMEOUT": FS_GCS_TIMEOUT_S, "FS_TIMEOUT": FS_TIMEOUT_S, "FS_ACTION": 5, "BRD_SAFETYOPTION": 3 | 8}
    for name, value in cover.items():
        echo = gcs.set_param(name, value)
        assert echo is not None and echo.param_value == value, name
    gcs.set_rate(mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10.0)
    # the flight controller's clock at 20 Hz, to place the kill on it to 0.05 s
    gcs.set_rate(mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 20.0)
    sc = sitl.scenario
    gcs.upload_mission((sc.home_lat_deg, sc.home_lon_deg), [sitl.geo(*TURN_TARGET_NE_M)])
    gcs.set_mode(MANUAL)
    gcs.arm()
    time.sleep(1.2)  # Rover takes new output functions at its next 1 Hz refresh
    companion = processes.companion("killed-servo-companion", sitl.fc_url, "--lidar", "none", "--actuation", "servo")
    engaged = gcs.wait_text("Companion engaged", timeout_s=30.0, since_wall_s=0.0)
    assert engaged is not None, companion.stderr[-1500:]
    echo = gcs.set_param("MAV_GCS_SYSID", 1)  # the companion's system id (the vehicle's)
    assert echo is not None and echo.param_value == 1
    turning = gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.get_srcComponent() == 1 and abs(m.servo1_raw - m.servo3_raw) > 100,
                       timeout_s=10.0)
    assert turning is not None, "the companion never turned the boat"
    gcs.wait_fc_time(gcs.fc_time_s + FS_GCS_TIMEOUT_S + FS_TIMEOUT_S + 0.5)  # its heartbeat keeps the failsafe away
    assert "GCS Failsafe" not in gcs.statustexts(src=(1, 1))
    assert companion.proc is not None
    companion.proc.send_signal(signal.SIGKILL)
    kill_wall = time.time()
    companion.wait(10.0)
    t_kill = _fc_time_at(gcs, kill_wall)
    bound_s = FS_GCS_TIMEOUT_S + FS_TIMEOUT_S + 1.0
    gcs.wait_fc_time(t_kill + bound_s + 1.5)
    outputs = [(m.time_usec / 1e6, m.servo1_raw, m.servo3_raw)
               for m in gcs.messages("SERVO_OUTPUT_RAW", src=(1, 1)) if m.time_usec / 1e6 >= t_kill]
    assert outputs and outputs[-1][0] >= t_kill + bound_s + 1.0
    stopped = {(0, 0), (TRIM_US, TRIM_US)}  # no pulses (safety on), or trim
    assert any((s1, s3) not in stopped for t, s1, s3 in outputs if t < t_kill + 1.0)  # nothing else released them
    last_driven = max(t for t, s1, s3 in outputs if (s1, s3) not in stopped)
    stopped_after_s = last_driven + 0.1 - t_kill
    print(f"servo: outputs stopped {stopped_after_s:.2f} s after SIGKILL "
          f"(FS_GCS_TIMEOUT {FS_GCS_TIMEOUT_S:g} s + FS_TIMEOUT {FS_TIMEOUT_S:g} s)")
    assert stopped_after_s <= bound_s
    # the last heartbeat came up to 1 s before the kill (1 Hz): the failsafe did it, not something else
    assert stopped_after_s >= FS_GCS_TIMEOUT_S + FS_TIMEOUT_S - 1.2
    texts = gcs.statustexts(src=(1, 1), since_wall_s=kill_wall)
    assert "GCS Failsafe" in texts and "Throttle disarmed" in texts
    hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout_s=5.0)
    assert hb is not None and not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    # the boat model got no thrust from then on (the SITL's ground truth)
    sitl.stop()
    after = [r for r in sitl.truth() if float(r["t_s"]) >= t_kill + bound_s]
    assert after and all(float(r["thrust_port_pct"]) == 0.0 and float(r["thrust_stbd_pct"]) == 0.0 for r in after)
