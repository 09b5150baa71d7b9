"""Message rates as ArduPilot grants them: the SITL denies intervals under 25 ms.

One session: the ground station uploads a 3-waypoint, 25 m mission on open water, sets
MANUAL and arms; ``companion run --lidar none --exit-when-done`` drives it.  The
companion asks 50 Hz for ATTITUDE, is refused, asks 40 Hz, and its loop (which steps on
each attitude without a LiDAR) must run at least 10 steps per second throughout and
reach every waypoint.  The signed speed along the bow reaches the autopilot.
"""
from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from e2e_harness import COMPANION_COMPID, MANUAL, Processes, Rig, armed_rows, fnum

pytestmark = pytest.mark.slow

# The gaps are measured in the flight controller's time: at x5 a 24 ms stall of a loaded
# 2-core host is already a 0.12 s gap; at x2 it takes 50 ms.
SPEEDUP = 2.0
MISSION_NED_M = [(10.0, 0.0), (10.0, 10.0), (5.0, 10.0)]  # 10 + 10 + 5 m from home
RADIUS_M = 2.5
GPS_ALLOWANCE_M = 2.0  # the SITL's GPS bias (see test_e2e_mission)
MIN_STEPS_PER_S = 10.0


@pytest.fixture(scope="module")
def rig(processes: Processes) -> Rig:
    sitl = processes.sitl("rates", "open-water", SPEEDUP, lidar=False)
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    sc = sitl.scenario
    gcs.upload_mission((sc.home_lat_deg, sc.home_lon_deg), [sitl.geo(n, e) for n, e in MISSION_NED_M])
    gcs.set_mode(MANUAL)
    gcs.arm()
    companion = processes.companion("companion", sitl.fc_url, "--lidar", "none", "--exit-when-done",
                                    "--max-runtime", "60")
    status = companion.wait(90.0)
    sitl.stop()
    gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, {"status": status})


def _tlog(rig: Rig) -> list[object]:
    path = sorted(rig.companion.log_dir.glob("companion-*.tlog"))[-1]
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while (m := log.recv_match()) is not None:
            out.append(m)
    finally:
        log.close()
    return out


def test_attitude_refused_at_50_hz_is_asked_again_and_granted_at_40(rig: Rig) -> None:
    assert rig.notes["status"] == 0, rig.companion.stderr[-2000:]
    asks, acks = [], []
    for m in _tlog(rig):
        if m.get_type() == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL \
                and int(m.param1) == mav.MAVLINK_MSG_ID_ATTITUDE and m.get_srcComponent() == COMPANION_COMPID:
            asks.append(int(m.param2))
        elif m.get_type() == "COMMAND_ACK" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL and m.get_srcComponent() == 1:
            acks.append(m.result)
    assert asks[:2] == [20_000, 25_000]
    assert mav.MAV_RESULT_DENIED in acks and mav.MAV_RESULT_ACCEPTED in acks
    assert "ATTITUDE 40.0 Hz" in rig.companion.stderr or "ATTITUDE 39." in rig.companion.stderr
    assert "Slow ATTITUDE" not in rig.companion.stderr


def test_the_loop_runs_at_least_10_steps_per_second_and_never_goes_stale(rig: Rig) -> None:
    rows = [r for r in rig.companion.rows() if r["engaged"] == "1"]
    t = [fnum(r, "t_s") for r in rows]
    assert t[-1] - t[0] > 10.0
    steps_per_s = (len(t) - 1) / (t[-1] - t[0])
    assert steps_per_s >= MIN_STEPS_PER_S
    worst_gap_s = max(b - a for a, b in zip(t, t[1:]))
    assert worst_gap_s < 1.0 / MIN_STEPS_PER_S
    texts = rig.gcs.statustexts(src=(1, COMPANION_COMPID))
    assert not [x for x in texts if "No fresh command" in x]
    rig.notes["steps_per_s"] = steps_per_s


def test_every_waypoint_is_reached_in_order(rig: Rig) -> None:
    rows = armed_rows(rig.sitl.truth())
    k, times = 0, []
    for r in rows:
        if k == len(MISSION_NED_M):
            break
        n, e = fnum(r, "north_m"), fnum(r, "east_m")
        if math.hypot(n - MISSION_NED_M[k][0], e - MISSION_NED_M[k][1]) < RADIUS_M + GPS_ALLOWANCE_M:
            times.append(fnum(r, "t_s"))
            k += 1
    assert len(times) == 3
    texts = rig.gcs.statustexts(src=(1, COMPANION_COMPID))
    assert [x for x in texts if "reached" in x.lower()][:3] == [f"Waypoint {i} of 3 reached" for i in (1, 2, 3)]


def test_the_signed_speed_along_the_bow_reaches_the_autopilot(rig: Rig) -> None:
    """The logged surge is the filter's velocity along the heading, signed, as the truth's."""
    truth = rig.sitl.truth()
    rows = [r for r in rig.companion.rows() if r["surge_m_s"] not in ("", None)]
    assert len(rows) > 100
    ti = 0
    errors = []
    for r in rows:
        t = fnum(r, "t_s")
        while ti + 1 < len(truth) and fnum(truth[ti + 1], "t_s") <= t:
            ti += 1
        errors.append(fnum(r, "surge_m_s") - fnum(truth[ti], "surge_m_s"))
    rms = math.sqrt(sum(e * e for e in errors) / len(errors))
    assert rms < 0.25
    # after the mission the boat brakes astern until it is slow ahead, never on into going astern
    done = [fnum(r, "t_s") for r in rig.companion.rows() if r["mode"] == "done"]
    assert done
    after = [fnum(r, "surge_m_s") for r in truth if fnum(r, "t_s") >= done[0]]
    assert min(after) > -0.2


# ---------------------------------------------------------------- a slow link
def test_a_stream_slower_than_the_loop_needs_is_named_to_the_ground_station(processes: Processes) -> None:
    """A flight controller that grants at most 2 Hz (a slow radio): the companion asks down
    the ladder to 2 Hz, measures what arrives and says which streams are too slow."""
    sitl = processes.sitl("slow", "open-water", SPEEDUP, lidar=False, extra=("--min-interval-us", "500000"))
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    companion = processes.companion("slow-companion", sitl.fc_url, "--lidar", "none")
    try:
        text = gcs.wait_text("Slow ATTITUDE", timeout_s=30.0)
    finally:
        companion.stop()
        sitl.stop()
    assert text is not None
    hz = float(text.text.split(": ")[1].split(" Hz")[0])
    assert 1.5 <= hz <= 2.5  # 2 Hz granted, counted over 3 s of the FC's clock
    assert text.text.endswith("need 10 Hz")
    texts = gcs.statustexts(src=(1, COMPANION_COMPID))
    assert any(t.startswith("Slow SCALED_IMU") for t in texts)
    assert not any(t.startswith("Slow GPS_RAW_INT") or t.startswith("Slow HEARTBEAT") for t in texts)  # 2 Hz is enough
    assert "granted 2 Hz" in companion.stderr
