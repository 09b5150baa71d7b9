"""The open-water square without a LiDAR, with the autopilot's MAV_GCS_SYSID set to 200.

One session, several assertions: the SITL runs ``open-water`` (a 20 m square of four
waypoints); the ground station sets ``MAV_GCS_SYSID = 200`` on it, uploads the mission,
sets MANUAL and arms; ``companion run --lidar none --exit-when-done`` then drives it.
"""
from __future__ import annotations

import hashlib
import math

import pytest

from e2e_harness import COMPANION_COMPID, Processes, Rig, armed_rows, fnum, start_mission

pytestmark = pytest.mark.slow

SPEEDUP = 15.0
GCS_SYSID = 200.0
# The companion judges arrival by GPS; the SITL's GPS error has a wandering bias of
# 0.7 m per axis (sitl.sensors.GpsNoiseParams), so ground truth may sit about 1-2 m
# farther from a waypoint than the companion believed when it declared it reached.
GPS_ALLOWANCE_M = 2.0


@pytest.fixture(scope="module")
def square(processes: Processes) -> Rig:
    sitl = processes.sitl("square", "open-water", SPEEDUP, lidar=False)
    gcs = processes.gcs(sitl.gcs_port)
    echo = gcs.set_param("MAV_GCS_SYSID", GCS_SYSID)
    assert echo is not None and echo.param_value == GCS_SYSID
    start_mission(gcs, sitl)
    companion = processes.companion("companion", sitl.fc_url, "--lidar", "none", "--exit-when-done",
                                    "--max-runtime", "60")
    status = companion.wait(90.0)
    sitl.stop()
    gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, {"status": status})


def _first_arrivals(rows, waypoints, radius_m):
    """Time of the first arrival in each waypoint's circle, in mission order."""
    times, k = [], 0
    for r in rows:
        if k == len(waypoints):
            break
        n, e = fnum(r, "north_m"), fnum(r, "east_m")
        if math.hypot(n - waypoints[k][0], e - waypoints[k][1]) < radius_m:
            times.append(fnum(r, "t_s"))
            k += 1
    return times


def test_square_reaches_every_waypoint_in_order(square: Rig) -> None:
    assert square.notes["status"] == 0, square.companion.stderr[-2000:]
    sc = square.sitl.scenario
    rows = armed_rows(square.sitl.truth())
    times = _first_arrivals(rows, sc.mission_ned_m, sc.arrival_radius_m + GPS_ALLOWANCE_M)
    assert len(times) == len(sc.mission_ned_m) == 4
    assert times == sorted(times)
    texts = square.gcs.statustexts((1, COMPANION_COMPID))
    reached = [t for t in texts if t.startswith("Waypoint ")]
    assert reached == [f"Waypoint {k} of 4 reached" for k in range(1, 5)]
    assert "Mission complete: stopped" in texts
    assert "mission complete" in square.companion.stdout
    # --exit-when-done brakes before it lets go: the boat has (nearly) stopped at the end
    assert abs(fnum(rows[-1], "surge_m_s")) < 0.4


def test_square_no_lidar_warns_at_start_up(square: Rig) -> None:
    warnings = [m for m in square.gcs.messages("STATUSTEXT", src=(1, COMPANION_COMPID)) if "NOTHING IS AVOIDED" in m.text]
    assert len(warnings) == 1
    assert warnings[0].severity == 4  # MAV_SEVERITY_WARNING
    assert "NOTHING IS AVOIDED" in square.companion.stderr


def test_overrides_go_out_as_the_autopilots_gcs_sysid(square: Rig) -> None:
    sent = square.companion.sent()
    overrides = [m for m in sent if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    driving = [m for m in overrides if m.chan3_raw not in (0, 65535)]
    assert len(driving) > 100
    assert {m.get_srcSystem() for m in overrides} == {200}
    others = {m.get_srcSystem() for m in sent if m.get_type() != "RC_CHANNELS_OVERRIDE"}
    assert others == {1}  # heartbeat, texts, parameters: the vehicle's own sysid
    # ... and the autopilot took them: the boat went round the square (above), thrust came from ch3
    rows = armed_rows(square.sitl.truth())
    assert max(0.5 * (fnum(r, "thrust_port_pct") + fnum(r, "thrust_stbd_pct")) for r in rows) > 30.0


def test_companion_heartbeat_reaches_the_gcs_as_component_191(square: Rig) -> None:
    hbs = square.gcs.messages("HEARTBEAT", src=(1, COMPANION_COMPID))
    assert len(hbs) >= 3
    assert {(m.type, m.autopilot) for m in hbs} == {(18, 8)}  # MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID
    from_gcs_sysid = [m for m in square.gcs.messages("HEARTBEAT") if m.get_srcSystem() == GCS_SYSID]
    assert from_gcs_sysid == []  # never masks the autopilot's GCS failsafe


def test_named_value_floats_reach_the_gcs(square: Rig) -> None:
    nvf = square.gcs.messages("NAMED_VALUE_FLOAT", src=(1, COMPANION_COMPID))
    names = {m.name for m in nvf}
    assert {"DES_HDG", "HDG_ERR", "N0"} <= names
    des = [m.value for m in nvf if m.name == "DES_HDG"]
    assert all(-180.0 <= v <= 360.0 for v in des)
    # the square is flown north, east, south, west: each leg's heading shows up
    for target in (0.0, 90.0, 180.0, 270.0):
        assert any(abs((v - target + 180.0) % 360.0 - 180.0) < 10.0 for v in des), target


# --------------------------------------------------------------------------------------
# MAVLink 2 signing: the SITL refuses unsigned commands and overrides
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def signed(processes: Processes) -> Rig:
    key_file = processes.workdir / "signing.key"
    key_file.write_text("a passphrase for the boat\n", encoding="utf-8")
    key = hashlib.sha256(b"a passphrase for the boat").digest()  # as MAVProxy derives it
    sitl = processes.sitl("signed", "open-water", SPEEDUP, lidar=False, extra=("--signing-key", str(key_file)))
    gcs = processes.gcs(sitl.gcs_port, signing_key=key)
    start_mission(gcs, sitl)
    companion = processes.companion("signed-companion", sitl.fc_url, "--lidar", "none", "--signing-key", str(key_file))
    engaged = gcs.wait_text("Companion engaged", timeout_s=30.0, since_wall_s=0.0)
    notes = {"engaged": engaged is not None, "t_engaged": gcs.fc_time_s}
    gcs.wait_fc_time(gcs.fc_time_s + 6.0)
    notes["t_stop"] = gcs.fc_time_s
    notes["status"] = companion.stop()
    sitl.stop()
    gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, notes)


def test_signed_link_drives_the_boat(signed: Rig) -> None:
    """Everything the companion sends is signed, from the first message on, so the autopilot takes it."""
    assert signed.notes["engaged"], signed.companion.stderr[-1500:]
    assert signed.notes["status"] == 0
    rows = [r for r in signed.sitl.truth() if signed.notes["t_engaged"] <= fnum(r, "t_s") <= signed.notes["t_stop"]]
    moved = math.hypot(fnum(rows[-1], "north_m") - fnum(rows[0], "north_m"), fnum(rows[-1], "east_m") - fnum(rows[0], "east_m"))
    assert moved > 3.0
    heard = signed.gcs.messages("HEARTBEAT", src=(1, COMPANION_COMPID))
    assert heard and all(m.get_signed() for m in heard)
