"""End to end: vessels in the SITL, AIS_VESSEL from its flight controller, and the contacts
(ADSB_VEHICLE, COLLISION) a ground station sees from the companion.

``tests/data/scenarios/vessels-e2e.toml``: the boat stays where it is (nobody arms it);
ALPHA (AIS) crosses 8 m ahead at 0.6 m/s, BRAVO (AIS) comes head-on from 45 m at 1 m/s,
CHARLIE (no AIS) crosses 6 m astern at 0.5 m/s.  The SITL runs in real time with two
MAVLink endpoints (the companion's, the ground station's); the ground station is plain
pymavlink on the second one and asks for SYSTEM_TIME at 10 Hz to know the flight
controller's time as messages arrive.
"""
from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from e2e_harness import COMPANION_COMPID, Processes, Rig

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "scenarios" / "vessels-e2e.toml"
RUN_S = 16.0  # simulated (and wall) seconds of watching
CONFIRMED = re.compile(r"^(TRK\d{3}) confirmed t=([0-9.]+) s (AIS (\d+)|LiDAR)$")
FUSED = re.compile(r"^(TRK\d{3}) fused t=([0-9.]+) s AIS (\d+)$")


def vessel_of(rig: Rig) -> dict[str, int]:
    """Contact callsign -> index of the vessel in the scenario, from the companion's words:
    a contact confirmed from AIS, or a LiDAR contact fused with AIS later, names its MMSI;
    the one the LiDAR alone sees is CHARLIE (index 2)."""
    index = {"440000001": 0, "440000002": 1}
    out = {}
    for text in rig.gcs.statustexts((1, COMPANION_COMPID)):
        m = CONFIRMED.match(text)
        if m:
            out.setdefault(m.group(1), index[m.group(4)] if m.group(4) else 2)
        m = FUSED.match(text)
        if m:
            out[m.group(1)] = index[m.group(3)]
    return out


@pytest.fixture(scope="module")
def rig(processes: Processes) -> Rig:
    sitl = processes.sitl("vessels", str(SCENARIO), 1.0)
    sitl.wait_for_lidar()
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    gcs.set_rate(mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 10.0)
    companion = processes.companion("companion", sitl.fc_url, "--lidar", str(sitl.lidar_link))
    gcs.wait_fc_time(RUN_S, timeout_s=60.0)
    return Rig(processes.workdir, sitl, gcs, companion, {})


def _heard_with_fc_time(rig: Rig) -> list[tuple[float, object]]:
    """Every message the ground station heard, with the flight controller's newest time then."""
    out = []
    fc_s = 0.0
    for h in list(rig.gcs.heard):
        m = h.msg
        if m.get_srcComponent() == 1 and m.get_type() == "SYSTEM_TIME":
            fc_s = m.time_boot_ms / 1000.0
        out.append((fc_s, m))
    return out


def test_the_flight_controller_reports_the_ais_vessels(rig: Rig) -> None:
    ais = [m for m in rig.gcs.messages("AIS_VESSEL", src=(1, 1))]
    by_mmsi = {m.MMSI: m for m in ais}
    assert set(by_mmsi) == {440000001, 440000002}  # CHARLIE carries no AIS
    # every 2 s (ais_period_s) from the first fix at 1 s: some 7 reports each in 16 s
    assert 10 <= len(ais) <= 18
    a = by_mmsi[440000001]
    assert (a.COG, a.heading, a.velocity, a.callsign, a.name) == (27000, 27000, 60, "DSAA1", "ALPHA")
    assert (a.dimension_bow, a.dimension_stern, a.dimension_port, a.dimension_starboard) == (1, 1, 1, 1)
    b = by_mmsi[440000002]
    assert (b.COG, b.velocity, b.dimension_bow, b.dimension_stern) == (18000, 100, 2, 2)
    # ALPHA keeps 8 m north of home: lat = 35.135 + degrees(8 / 6378100) = 35.1350719
    assert a.lat == pytest.approx(351350719, abs=1)
    assert not b.flags & mavlink2.AIS_FLAGS_VALID_CALLSIGN and b.flags & mavlink2.AIS_FLAGS_VALID_NAME


def test_each_confirmed_track_reaches_the_gcs_as_adsb_within_a_second(rig: Rig) -> None:
    heard = _heard_with_fc_time(rig)
    confirmed: dict[str, tuple[float, str]] = {}
    for _, m in heard:
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == COMPANION_COMPID:
            match = CONFIRMED.match(m.text)
            if match:
                confirmed[match.group(1)] = (float(match.group(2)), match.group(3))
    # Three contacts: BRAVO from AIS; ALPHA from AIS or from the LiDAR, whichever came first,
    # and then fused into one contact (no fourth); CHARLIE by the LiDAR alone.
    assert len(confirmed) == 3, confirmed
    assert sorted(vessel_of(rig).values()) == [0, 1, 2]
    assert "AIS 440000002" in {what for _, what in confirmed.values()}
    for callsign, (t_confirmed, _) in confirmed.items():
        first = next(((fc_s, m) for fc_s, m in heard if m.get_type() == "ADSB_VEHICLE" and m.callsign == callsign),
                     None)
        assert first is not None, callsign
        fc_s, m = first
        assert fc_s - t_confirmed <= 1.0, (callsign, t_confirmed, fc_s)
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == COMPANION_COMPID
        assert m.ICAO_address == 0xF00000 + int(callsign[3:])
        assert m.emitter_type == 18
        assert m.flags == (mavlink2.ADSB_FLAGS_VALID_COORDS | mavlink2.ADSB_FLAGS_VALID_HEADING
                           | mavlink2.ADSB_FLAGS_VALID_VELOCITY | mavlink2.ADSB_FLAGS_VALID_CALLSIGN)
    # they keep coming at 1-2 Hz: each contact some 20-32 times in the last 10 s (of 16)
    since = max(t for t, _ in confirmed.values())
    for callsign in confirmed:
        n = sum(1 for fc_s, m in heard if m.get_type() == "ADSB_VEHICLE" and m.callsign == callsign
                and since + 1.0 <= fc_s <= since + 6.0)
        assert 5 <= n <= 11, (callsign, n)


def test_contacts_sit_where_the_vessels_are(rig: Rig) -> None:
    sc = rig.sitl.scenario
    heard = _heard_with_fc_time(rig)
    adsb = [(fc_s, m) for fc_s, m in heard if m.get_type() == "ADSB_VEHICLE" and fc_s >= 8.0]
    assert adsb
    names = vessel_of(rig)
    for fc_s, m in adsb:
        index = names[m.callsign]  # ALPHA, BRAVO, or CHARLIE (LiDAR only)
        v = sc.vessels[index]
        truth_n = v.start_ned_m[0] + v.speed_m_s * math.cos(math.radians(v.course_deg)) * fc_s
        truth_e = v.start_ned_m[1] + v.speed_m_s * math.sin(math.radians(v.course_deg)) * fc_s
        lat, lon = rig.sitl.geo(truth_n, truth_e)
        dn = (m.lat * 1e-7 - lat) * 111_000.0
        de = (m.lon * 1e-7 - lon) * 111_000.0 * math.cos(math.radians(lat))
        # the GPS error of the boat (about 1 m), the time the ground station's clock lags,
        # the LiDAR track's centre on a rectangle, BRAVO dead-reckoned from reports 2 s apart
        assert math.hypot(dn, de) < 3.0, (m.callsign, fc_s, dn, de)
        if index < 2 and fc_s >= 10.0:  # AIS velocity (once ALPHA's LiDAR contact is fused): exact
            assert m.hor_velocity == round(v.speed_m_s * 100)
            assert m.heading == round(v.course_deg * 100)


def test_collision_names_the_vessel_on_a_collision_course(rig: Rig) -> None:
    names = vessel_of(rig)
    bravo = next(cs for cs, index in names.items() if index == 1)
    collisions = rig.gcs.messages("COLLISION", src=(1, COMPANION_COMPID))
    assert collisions
    # Only BRAVO is on a collision course.  CHARLIE (LiDAR only, 6 m astern) may briefly
    # seem to be: its velocity comes from a few scans, and the boat's own, from its filter at
    # rest, wanders by 0.1-0.3 m/s; then it is the sooner one.  Each message names a contact.
    ids = [c.id for c in collisions]
    assert ids.count(0xF00000 + int(bravo[3:])) >= 0.5 * len(ids), (ids, names)
    assert ids[-1] == 0xF00000 + int(bravo[3:])
    assert set(ids) <= {0xF00000 + int(cs[3:]) for cs in names}
    for c in collisions:
        assert c.src == mavlink2.MAV_COLLISION_SRC_ADSB
        assert c.action == mavlink2.MAV_COLLISION_ACTION_REPORT
        assert c.horizontal_minimum_delta < 3.0
    # BRAVO 45 m out at 1 m/s at t = 0: the closest approach 45 - t m away, closing at 1 m/s
    # plus the boat's own speed as its filter estimates it (at rest it reads up to 0.1-0.2 m/s)
    heard = _heard_with_fc_time(rig)
    for fc_s, m in heard:
        if m.get_type() == "COLLISION":
            assert (45.0 - fc_s) / 1.3 - 1.0 <= m.time_to_minimum_delta <= (45.0 - fc_s) / 0.7 + 1.0
            assert m.threat_level == (mavlink2.MAV_COLLISION_THREAT_LEVEL_HIGH if m.time_to_minimum_delta <= 20.0
                                      else mavlink2.MAV_COLLISION_THREAT_LEVEL_LOW)


def test_the_contacts_are_logged(rig: Rig) -> None:
    logs = sorted(rig.companion.log_dir.glob("companion-*.contacts.csv"))
    assert len(logs) == 1
    with open(logs[0], newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and set(rows[0]) == {"t_s", "callsign", "source", "north_m", "east_m", "vel_north_m_s",
                                     "vel_east_m_s", "radius_m", "last_seen_t_s", "lidar_id", "mmsi"}
    sources = {(r["callsign"], r["source"]) for r in rows}
    # ALPHA is fused at some point (seen by the LiDAR and heard on AIS), BRAVO only heard
    assert any(src == "fused" for _, src in sources)
    bravo = {r["callsign"] for r in rows if r["mmsi"] == "440000002"}
    assert len(bravo) == 1 and {src for cs, src in sources if cs in bravo} == {"ais"}
    # the loop's own CSV is still the one the harness reads
    assert rig.companion.csv_path().name.endswith(".csv") and ".contacts" not in rig.companion.csv_path().name
