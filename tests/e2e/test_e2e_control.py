"""Engagement and failsafes on a live link: LiDAR silence, HOLD, parameters, a new
mission, a flight-controller restart and Ctrl-C — one companion, one session.

The SITL flies ``open-water`` (nothing for the LiDAR to see, so the boat always
drives) with the RPLidar on its pty, in real time until the companion's first command
(``--start-speedup 1``), then up to ten times faster in lockstep with it
(``--lockstep``: each scan waits for the companion's answer).  So the companion's
start-up (process, imports, parameter reads, mission download) costs as many simulated
seconds as wall seconds, and a companion slowed down by a loaded host slows the
simulation with it instead of falling behind: the faults below find it driving, and
its reactions are timed on the simulated clock whatever the host's load.  The ground
station drives the session on the SITL's clock (simulated seconds, from
``time_boot_ms``):

====  ===================================================================
 <25  companion engaged (armed, MANUAL), driving north along a line of waypoints
  28  the SITL's GPS loses its fix for 4 s (``--gps-outage 28:4``)
  40  the SITL's LiDAR goes silent for 3 s (``--lidar-outage 40:3``)
  47  GCS: HOLD;  50: GCS: MANUAL again
  52  GCS: parameter sets and list to component 191; a new mission uploaded
  --  the SITL is killed and started again on the same ports (a restart);
      GCS: fix, mission, MANUAL, arm; the companion re-engages
  --  Ctrl-C to the companion
====  ===================================================================

Each phase records its failure instead of raising, so each test reports its own.
"""
from __future__ import annotations

import re
import signal
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from e2e_harness import (
    COMPANION_COMPID,
    HOLD,
    MANUAL,
    Processes,
    Rig,
    armed_rows,
    copy_params,
    fnum,
    sitl_supports,
    start_mission,
)

pytestmark = pytest.mark.slow

SPEEDUP = 10.0
START_SPEEDUP = 1.0  # until the companion's first command
GPS_OUTAGE_START_S, GPS_OUTAGE_S = 28.0, 4.0
OUTAGE_START_S, OUTAGE_S = 40.0, 3.0
HOLD_AT_S, MANUAL_AT_S = 47.0, 50.0
LIDAR_TIMEOUT_S = 0.5  # params/boat.toml [failsafe] lidar_timeout_s
GPS_TIMEOUT_S = 2.0  # params/boat.toml [failsafe] gps_timeout_s
SLEW_S = 0.8  # MOT_SLEWRATE 100 %/s takes the FC's throttle from ~60 % to 0 in 0.6 s
COMPANION = (1, COMPANION_COMPID)
TRIM_US = 1500
# A straight line north: wherever the boat is when a fault comes (it engages a few seconds
# earlier or later with the host's load), it drives straight ahead, not turning at a corner.
LINE_NE_M = [(40.0, 0.0), (80.0, 0.0), (120.0, 0.0), (160.0, 0.0)]
# as many waypoints as the line: only MISSION_CURRENT.mission_id can tell it changed
NEW_MISSION_NE_M = [(10.0, -10.0), (20.0, -10.0), (20.0, 0.0), (10.0, 0.0)]


class Session:
    def __init__(self) -> None:
        self.errors: dict[str, str] = {}
        self.marks: dict[str, Any] = {}

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        try:
            yield
        except Exception:  # recorded for the phase's own test  # noqa: BLE001
            self.errors[name] = traceback.format_exc()

    def check(self, *names: str) -> None:
        for name in names:
            if name in self.errors:
                pytest.fail(f"phase {name!r} failed:\n{self.errors[name]}")


def _geo(sitl: Any, points_ne: list[tuple[float, float]]) -> list[tuple[float, float]]:
    from companion.frames import LocalNedFrame

    sc = sitl.scenario
    frame = LocalNedFrame(sc.home_lat_deg, sc.home_lon_deg)
    return [tuple(float(x) for x in frame.to_geodetic(n, e)) for n, e in points_ne]  # type: ignore[misc]


def _fc_time_heard_at(gcs: Any, msg: Any) -> float:
    """The autopilot's time when ``msg`` arrived: the newest ``time_boot_ms`` heard before it.

    Not ``gcs.fc_time_s`` once the test has woken up: on a loaded host the test may read
    it a second of wall time later, ten seconds of simulated time at the speedup.
    """
    t_s = 0.0
    for h in list(gcs.heard):
        if h.msg is msg:
            return t_s
        if h.msg.get_srcComponent() == 1 and getattr(h.msg, "time_boot_ms", None) is not None:
            t_s = h.msg.time_boot_ms / 1000.0
    raise AssertionError("the message was not heard")


@pytest.fixture(scope="module")
def control(processes: Processes) -> Rig:
    s = Session()
    outage = sitl_supports("--lidar-outage")
    gps_outage = sitl_supports("--gps-outage")
    s.marks["outage"], s.marks["gps_outage"] = outage, gps_outage
    extra: tuple[str, ...] = ("--lidar-outage", f"{OUTAGE_START_S:g}:{OUTAGE_S:g}") if outage else ()
    if gps_outage:
        extra += ("--gps-outage", f"{GPS_OUTAGE_START_S:g}:{GPS_OUTAGE_S:g}")
    extra += ("--start-speedup", f"{START_SPEEDUP:g}", "--lockstep")
    sitl = processes.sitl("control", "open-water", SPEEDUP, extra=extra)
    gcs = processes.gcs(sitl.gcs_port)
    params = copy_params(processes.workdir)
    s.marks["params"] = params
    sitl.wait_for_lidar()
    gcs.wait_ready()
    gcs.upload_mission((sitl.scenario.home_lat_deg, sitl.scenario.home_lon_deg), _geo(sitl, LINE_NE_M))
    gcs.set_mode(MANUAL)
    gcs.arm()
    for msg_id in (mavlink2.MAVLINK_MSG_ID_RC_CHANNELS, mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW):
        gcs.set_rate(msg_id, 10.0)
    companion = processes.companion("companion", sitl.fc_url, "--lidar", str(sitl.lidar_link),
                                    "--params", str(params), "--max-runtime", "120")
    rig = Rig(processes.workdir, sitl, gcs, companion, s.marks)
    rig.notes["session"] = s
    with s.phase("engage"):
        engaged = gcs.wait_text("Companion engaged", timeout_s=30.0, since_wall_s=0.0)
        assert engaged is not None, "the companion never engaged"
        s.marks["engaged_fc_s"] = t_engaged = _fc_time_heard_at(gcs, engaged)
        assert t_engaged < GPS_OUTAGE_START_S - 3.0, f"engaged only at {t_engaged} s"

    with s.phase("hold"):
        gcs.wait_fc_time(HOLD_AT_S)
        s.marks["hold_wall"] = time.time()
        s.marks["hold_fc_s"] = _fc_time_heard_at(gcs, gcs.set_mode(HOLD))  # when the autopilot took it
        gcs.wait_fc_time(MANUAL_AT_S)
        s.marks["manual_wall"] = time.time()
        s.marks["manual_fc_s"] = _fc_time_heard_at(gcs, gcs.set_mode(MANUAL))
        assert gcs.wait_text("Companion engaged", since_wall_s=s.marks["manual_wall"]) is not None

    with s.phase("params"):
        s.marks["bad_set"] = gcs.set_param("LPF_ALPHA", 1.5, target=COMPANION)
        s.marks["good_set"] = gcs.set_param("LPF_ALPHA", 0.7, target=COMPANION)
        since = time.time()
        gcs.send(lambda m: m.param_request_list_send(1, COMPANION_COMPID))
        first = gcs.wait("PARAM_VALUE", lambda p: p.get_srcComponent() == COMPANION_COMPID, since_wall_s=since)
        assert first is not None, "no PARAM_VALUE for PARAM_REQUEST_LIST"
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            listed = [p for p in gcs.messages("PARAM_VALUE", since, COMPANION)]
            if len({p.param_index for p in listed}) >= first.param_count:
                break
            time.sleep(0.05)
        s.marks["listed"] = [p for p in gcs.messages("PARAM_VALUE", since, COMPANION)]

    with s.phase("new-mission"):
        s.marks["mission_wall"] = time.time()
        home = (sitl.scenario.home_lat_deg, sitl.scenario.home_lon_deg)
        gcs.upload_mission(home, _geo(sitl, NEW_MISSION_NE_M))
        assert gcs.wait_text("New mission: 4 waypoints", timeout_s=10.0, since_wall_s=s.marks["mission_wall"]) is not None

    sitl2 = None
    gcs2 = None
    with s.phase("restart"):
        time.sleep(0.5)  # some driving on the new mission
        s.marks["kill_wall"] = time.time()
        sitl.kill()
        gcs.close()
        time.sleep(1.0)  # the companion notices the dead link
        sitl2 = processes.sitl("control-restarted", "open-water", SPEEDUP, fc_port=sitl.fc_port, gcs_port=sitl.gcs_port)
        gcs2 = processes.gcs(sitl2.gcs_port)
        rig.notes["sitl2"], rig.notes["gcs2"] = sitl2, gcs2
        for msg_id in (mavlink2.MAVLINK_MSG_ID_RC_CHANNELS, mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW):
            gcs2.set_rate(msg_id, 10.0)
        # the companion comes back on its own: its heartbeat reaches the new ground station
        assert gcs2.wait("HEARTBEAT", lambda h: h.get_srcComponent() == COMPANION_COMPID, timeout_s=15.0,
                         since_wall_s=0.0) is not None, "the companion did not reconnect"
        time.sleep(0.5)  # it sees the autopilot disarmed: it must not drive
        s.marks["arm_wall"] = time.time()
        start_mission(gcs2, sitl2)
        s.marks["armed_wall"] = time.time()
        assert gcs2.wait_text("Companion engaged", timeout_s=15.0, since_wall_s=0.0) is not None
        s.marks["reengaged_fc_s"] = gcs2.fc_time_s
        # the LiDAR's reader reopens the new pty on the host's clock: drive once thrust is ahead
        gcs2.wait("NAMED_VALUE_FLOAT", lambda m: m.get_srcComponent() == COMPANION_COMPID and m.name == "N0"
                  and m.value > 0.0, timeout_s=15.0, since_wall_s=s.marks["armed_wall"])
        gcs2.wait_fc_time(gcs2.fc_time_s + 6.0)

    with s.phase("sigint"):
        s.marks["sigint_wall"] = time.time()
        s.marks["sigint_fc_s"] = gcs2.fc_time_s if gcs2 is not None else None
        s.marks["status"] = companion.stop(signal.SIGINT, 15.0)
        if gcs2 is not None:
            gcs2.wait_fc_time(gcs2.fc_time_s + 2.0)
    if sitl2 is not None:
        sitl2.stop()
    if gcs2 is not None:
        gcs2.close()
    sitl.stop()
    return rig


def _session(rig: Rig) -> Session:
    return rig.notes["session"]


def _rows_between(rows: list[dict[str, str]], t0: float, t1: float) -> list[dict[str, str]]:
    return [r for r in rows if t0 <= fnum(r, "t_s") <= t1]


def _first_run(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """The companion's CSV rows before the autopilot's clock went back (the restart)."""
    out: list[dict[str, str]] = []
    for r in rows:
        if out and fnum(r, "t_s") < fnum(out[-1], "t_s") - 1.0:
            break
        out.append(r)
    return out


def test_lidar_silence_stops_forward_thrust_until_it_returns(control: Rig) -> None:
    s = _session(control)
    if not s.marks["outage"]:
        pytest.skip("this boat-sitl has no --lidar-outage yet")
    s.check("engage")
    t0, t1 = OUTAGE_START_S, OUTAGE_START_S + OUTAGE_S
    rows = _first_run(control.companion.rows())
    # the companion: n0 <= 0 (astern while it goes ahead, then 0) from its first step past the LiDAR timeout (plus one attitude
    # step), until scans return.  Without scans nothing holds the simulation for the
    # companion: on a loaded host it may read a backlog of messages at once, and its next
    # step comes a little later in simulated time; it must still be that step.
    acted_s = t0 + LIDAR_TIMEOUT_S + 0.03
    stale = [r for r in rows if r["mode"] == "lidar-stale" and t0 - 0.1 <= fnum(r, "t_s") <= t1 + 1.0]
    assert stale, "the companion never saw the LiDAR go silent"
    first_past = next(r for r in rows if fnum(r, "t_s") > acted_s)
    assert fnum(stale[0], "t_s") <= fnum(first_past, "t_s"), "a step past the LiDAR timeout still drove"
    assert fnum(stale[0], "t_s") <= t0 + LIDAR_TIMEOUT_S + 0.5
    during = _rows_between(rows, acted_s, t1 - 0.05)  # scans are back at t1
    assert during and all(r["mode"] == "lidar-stale" and fnum(r, "n0_pct") <= 0.0 for r in during)
    after = _rows_between(rows, t1 + 1.0, t1 + 3.0)
    assert after and all(r["mode"] != "lidar-stale" for r in after)
    assert max(fnum(r, "n0_pct") for r in after) > 20.0
    # ground truth: the thrusters' forward component follows, after the autopilot's slew
    truth = armed_rows(control.sitl.truth())
    forward = [(fnum(r, "t_s"), 0.5 * (fnum(r, "thrust_port_pct") + fnum(r, "thrust_stbd_pct"))) for r in truth]
    before = [f for t, f in forward if t0 - 2.0 <= t < t0]
    assert before and min(before) > 10.0
    silent = [f for t, f in forward if t0 + LIDAR_TIMEOUT_S + SLEW_S <= t <= t1]
    assert silent and max(silent) < 2.0  # astern (braking) or neutral
    back = [f for t, f in forward if t1 + 0.5 <= t <= t1 + 3.0]
    assert back and max(back) > 10.0
    texts = control.gcs.statustexts(COMPANION)
    assert "LiDAR silent: no forward thrust" in texts
    assert any(t.startswith("Resumed") for t in texts[texts.index("LiDAR silent: no forward thrust"):])


def test_gps_loss_stops_the_boat_until_the_fix_returns(control: Rig) -> None:
    s = _session(control)
    if not s.marks["gps_outage"]:
        pytest.skip("this boat-sitl has no --gps-outage yet")
    s.check("engage")
    t0, t1 = GPS_OUTAGE_START_S, GPS_OUTAGE_START_S + GPS_OUTAGE_S
    rows = _first_run(control.companion.rows())
    stopped = [r for r in rows if r["mode"] == "no-gps" and t0 <= fnum(r, "t_s") <= t1 + 1.0]
    assert stopped, "the companion never noticed the lost fix"
    assert fnum(stopped[0], "t_s") <= t0 + GPS_TIMEOUT_S + 0.3  # the last fix came just before t0
    during = _rows_between(rows, t0 + GPS_TIMEOUT_S + 0.3, t1 - 0.05)
    # stopping: the same thrust on both sides, astern while it still goes ahead, else neutral
    assert during and all(r["mode"] == "no-gps" and fnum(r, "port_pct") == fnum(r, "stbd_pct") <= 0.0 for r in during)
    assert all(fnum(r, "port_pct") == 0.0 for r in during if fnum(r, "surge_m_s") <= 0.15)
    assert any(fnum(r, "port_pct") < -10.0 for r in during)  # it was cruising: it braked
    after = _rows_between(rows, t1 + 1.0, t1 + 3.0)
    assert after and all(r["mode"] != "no-gps" for r in after)
    truth = armed_rows(control.sitl.truth())
    idle = [r for r in truth if t0 + GPS_TIMEOUT_S + 0.3 + SLEW_S <= fnum(r, "t_s") <= t1]
    assert idle and all(fnum(r, "thrust_port_pct") < 2.0 and fnum(r, "thrust_stbd_pct") < 2.0 for r in idle)
    surge = [fnum(r, "surge_m_s") for r in idle]
    assert surge[-1] < 0.5 * surge[0]  # the boat slowed down (true surge)
    texts = control.gcs.statustexts(COMPANION)
    assert "No GPS fix: stopped" in texts
    assert any(t.startswith("Resumed") for t in texts[texts.index("No GPS fix: stopped"):])


def test_hold_releases_the_overrides_and_manual_reengages(control: Rig) -> None:
    s = _session(control)
    s.check("engage", "hold")
    gcs = control.gcs
    t_hold, t_manual = s.marks["hold_fc_s"], s.marks["manual_fc_s"]
    texts = gcs.statustexts(COMPANION, since_wall_s=s.marks["hold_wall"])
    assert "Companion released: in HOLD, engage in MANUAL" in texts
    rc = [(m.time_boot_ms / 1000.0, m.chan1_raw, m.chan3_raw) for m in gcs.messages("RC_CHANNELS", src=(1, 1))]
    driven = [c3 for t, _, c3 in rc if t_hold - 1.0 <= t < t_hold]
    assert driven and any(c3 != TRIM_US for c3 in driven), "the companion was not overriding before HOLD"
    # released at once (0 = release), not left to RC_OVERRIDE_TIME (1 s in the boat's file)
    released = [(c1, c3) for t, c1, c3 in rc if t_hold + 0.5 <= t < t_manual]
    assert released and set(released) == {(TRIM_US, TRIM_US)}
    servo = [(m.time_usec / 1e6, m.servo1_raw, m.servo3_raw) for m in gcs.messages("SERVO_OUTPUT_RAW", src=(1, 1))]
    held = [(s1, s3) for t, s1, s3 in servo if t_hold + 1.5 <= t < t_manual]
    assert held and set(held) == {(TRIM_US, TRIM_US)}
    # the companion sent no drive command between its release and its re-engagement
    sent = control.companion.sent()
    kinds = [(m.get_type(), getattr(m, "text", "")) for m in sent]
    i_rel = next(i for i, (k, t) in enumerate(kinds) if k == "STATUSTEXT" and t.startswith("Companion released: in HOLD"))
    i_eng = next(i for i, (k, t) in enumerate(kinds) if i > i_rel and k == "STATUSTEXT" and t.startswith("Companion engaged"))
    between = [m for m in sent[i_rel:i_eng] if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert all(m.chan1_raw in (0, 65535) and m.chan3_raw in (0, 65535) for m in between)
    releases = [m for m in sent[:i_rel] if m.get_type() == "RC_CHANNELS_OVERRIDE" and m.chan3_raw == 0]
    assert releases, "no explicit release (0) before the STATUSTEXT"
    # back in MANUAL: overrides again within a second (steering, throttle or both: with a
    # large heading error the boat turns before it goes, n0 = 0 and the throttle at trim)
    again = [(c1, c3) for t, c1, c3 in rc if t_manual <= t <= t_manual + 1.0]
    assert any(c1 != TRIM_US or c3 != TRIM_US for c1, c3 in again), again


def test_parameter_out_of_range_is_refused_and_a_valid_one_applied(control: Rig) -> None:
    s = _session(control)
    s.check("engage", "params")
    bad, good = s.marks["bad_set"], s.marks["good_set"]
    assert bad is not None and bad.get_srcComponent() == COMPANION_COMPID
    assert bad.param_value == pytest.approx(0.8)  # the old value, echoed
    refused = [t for t in control.gcs.statustexts(COMPANION) if t.startswith("LPF_ALPHA refused")]
    assert refused, "no STATUSTEXT for the refused set"
    assert good is not None and good.param_value == pytest.approx(0.7)
    assert re.search(r"^alpha = 0\.7\b", s.marks["params"].read_text(encoding="utf-8"), re.MULTILINE)


def test_parameter_list_serves_the_companions_parameters(control: Rig) -> None:
    s = _session(control)
    s.check("params")
    listed = s.marks["listed"]
    count = listed[0].param_count
    assert count >= 20
    assert {p.param_index for p in listed} == set(range(count))
    names = {p.param_id for p in listed}
    assert {"HDG_KP", "HDG_KI", "HDG_KD", "LPF_ALPHA", "OBS_ETA1_DEG", "OBS_ETA2_M", "FS_LIDAR_S"} <= names
    assert "MAV_GCS_SYSID" not in names  # the autopilot's parameters are not the companion's


def test_a_new_mission_upload_is_noticed_and_followed(control: Rig) -> None:
    s = _session(control)
    s.check("engage", "new-mission")
    texts = control.gcs.statustexts(COMPANION, since_wall_s=s.marks["mission_wall"])
    assert "Mission changed on the FC: downloading" in texts
    assert "New mission: 4 waypoints" in texts
    rows = _first_run(control.companion.rows())
    after = [r for r in rows if r["engaged"] == "1"][-5:]
    assert after and all(r["waypoint"] == "0" for r in after)  # heading for the new mission's first point


def test_flight_controller_restart_reconnects_and_reengages_only_when_armed(control: Rig) -> None:
    s = _session(control)
    s.check("engage", "restart")
    err = control.companion.stderr
    assert "the flight controller closed the link" in err
    assert "Companion released: flight controller link lost" in err
    assert "reconnected to the flight controller" in err
    assert "Flight controller restarted: estimates reset" in err
    gcs2 = control.notes["gcs2"]
    # not engaged before the ground station armed it again
    engaged = gcs2.wait_text("Companion engaged", timeout_s=0.1, since_wall_s=0.0)
    assert engaged is not None
    first_engaged_wall = next(h.wall_s for h in gcs2.heard if h.msg.get_type() == "STATUSTEXT"
                              and h.msg.text.startswith("Companion engaged"))
    assert first_engaged_wall >= s.marks["arm_wall"]
    rc = [(m.time_boot_ms / 1000.0, m.chan3_raw) for m in gcs2.messages("RC_CHANNELS", src=(1, 1))]
    before_arm = [c3 for h, (t, c3) in zip(
        [h for h in gcs2.heard if h.msg.get_type() == "RC_CHANNELS" and h.msg.get_srcComponent() == 1], rc)
        if h.wall_s < s.marks["arm_wall"]]
    assert before_arm and set(before_arm) == {TRIM_US}
    # ... and drives the restarted boat: it moved off its start
    truth = armed_rows(control.notes["sitl2"].truth())
    moved = max(abs(fnum(r, "north_m")) + abs(fnum(r, "east_m")) for r in truth)
    assert moved > 3.0


def test_restart_resets_the_estimators(control: Rig) -> None:
    s = _session(control)
    s.check("restart")
    rows = control.companion.rows()
    first = _first_run(rows)
    second = rows[len(first):]
    assert second, "no loop rows after the restart"
    truth = {round(fnum(r, "t_s"), 1): r for r in control.notes["sitl2"].truth()}
    checked = 0
    for r in second[:20]:
        t = truth.get(round(fnum(r, "t_s"), 1))
        if t is None or r["north_kf_m"] == "":
            continue
        # the estimate is about the new boat from the start, not pulled towards the old one
        assert abs(fnum(r, "north_kf_m") - fnum(r, "north_raw_m")) < 1.5
        assert abs(fnum(r, "east_kf_m") - fnum(r, "east_raw_m")) < 1.5
        assert abs(fnum(r, "north_lpf_m") - fnum(r, "north_raw_m")) < 1.5
        checked += 1
    assert checked >= 5


def test_ctrl_c_releases_the_overrides_first_and_exits_cleanly(control: Rig) -> None:
    s = _session(control)
    s.check("restart", "sigint")
    assert s.marks["status"] == 0, control.companion.stderr[-2000:]
    gcs2 = control.notes["gcs2"]
    assert "Companion stopped: thrusters released" in gcs2.statustexts(COMPANION, since_wall_s=s.marks["sigint_wall"])
    sent = control.companion.sent()
    last_override = [m for m in sent if m.get_type() == "RC_CHANNELS_OVERRIDE"][-1]
    assert (last_override.chan1_raw, last_override.chan3_raw) == (0, 0)
    i_stop = max(i for i, m in enumerate(sent) if m.get_type() == "STATUSTEXT" and m.text.startswith("Companion stopped"))
    assert all(m.get_type() != "RC_CHANNELS_OVERRIDE" for m in sent[i_stop:])
    rc = [(m.time_boot_ms / 1000.0, m.chan3_raw) for h in gcs2.heard
          if h.wall_s > s.marks["sigint_wall"] and (m := h.msg).get_type() == "RC_CHANNELS" and m.get_srcComponent() == 1]
    t_stop = s.marks["sigint_fc_s"]
    late = [c3 for t, c3 in rc if t > t_stop + 0.5]
    assert late and set(late) == {TRIM_US}  # released, before RC_OVERRIDE_TIME (1 s) would have
