"""Other vessels (sitl/vessels.py): motion, hulls seen by the LiDAR, AIS reports and their
encoding, and the ``[[vessels]]`` tables of scenario files with bad input.

Expected numbers are worked out by hand in the comments next to them.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.geometry import World, WorldError, hull_corners_ned_m
from sitl.raycast import raycast
from sitl.scenario import ScenarioError, load_scenario
from sitl.sim import SimConfig, Simulation
from sitl.vessels import (
    AisReport,
    Vessel,
    ais_interval_s,
    ais_report,
    hull_polygon,
    route_state_at,
)

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "scenarios" / "vessels-e2e.toml"


# --------------------------------------------------------------------------------------
# Motion
# --------------------------------------------------------------------------------------

def test_straight_course_at_constant_speed() -> None:
    # 2 m/s on course 090 from (10, 0): after 3 s, 6 m east.
    v = Vessel("A", 2.0, 1.0, (10.0, 0.0), 2.0, course_deg=90.0)
    s = route_state_at(v, 3.0)
    assert (s.north_m, s.east_m, s.course_deg, s.speed_m_s) == pytest.approx((10.0, 6.0, 90.0, 2.0))
    assert (s.vel_north_m_s, s.vel_east_m_s) == pytest.approx((0.0, 2.0), abs=1e-12)
    # a course given as -90 is 270
    assert route_state_at(Vessel("B", 2.0, 1.0, (0.0, 0.0), 1.0, course_deg=-90.0), 2.0).east_m == pytest.approx(-2.0)


def test_waypoints_then_stop() -> None:
    # (0, 0) -> (3, 4) is 5 m (course atan2(4, 3) = 53.13 deg), then (3, 4) -> (3, 10) is 6 m due east.
    v = Vessel("A", 2.0, 1.0, (0.0, 0.0), 1.0, waypoints_ned_m=((3.0, 4.0), (3.0, 10.0)))
    s = route_state_at(v, 2.5)
    assert (s.north_m, s.east_m) == pytest.approx((1.5, 2.0))
    assert s.course_deg == pytest.approx(math.degrees(math.atan2(4.0, 3.0)))
    s = route_state_at(v, 8.0)  # 3 m along the second leg
    assert (s.north_m, s.east_m, s.course_deg) == pytest.approx((3.0, 7.0, 90.0))
    s = route_state_at(v, 20.0)  # 11 m of route: it stopped at the last waypoint, keeping the course
    assert (s.north_m, s.east_m, s.course_deg, s.speed_m_s) == pytest.approx((3.0, 10.0, 90.0, 0.0))


def test_waypoints_loop() -> None:
    # start -> (0, 10) -> (10, 10): 20 m; then the loop (10, 10) -> (0, 10) -> (10, 10), 20 m a lap.
    v = Vessel("A", 2.0, 1.0, (0.0, 0.0), 1.0, waypoints_ned_m=((0.0, 10.0), (10.0, 10.0)), at_end="loop")
    s = route_state_at(v, 15.0)  # 5 m along (0, 10) -> (10, 10), going north
    assert (s.north_m, s.east_m, s.course_deg) == pytest.approx((5.0, 10.0, 0.0))
    s = route_state_at(v, 25.0)  # 5 m into the loop: 5 m back from (10, 10), going south
    assert (s.north_m, s.east_m, s.course_deg, s.speed_m_s) == pytest.approx((5.0, 10.0, 180.0, 1.0))
    s = route_state_at(v, 45.0)  # one lap later, the same place
    assert (s.north_m, s.east_m) == pytest.approx((5.0, 10.0))


@pytest.mark.parametrize("kwargs, reason", [
    ({"length_m": -1.0}, "length_m must be > 0"),
    ({"speed_m_s": -0.5}, "speed_m_s must be >= 0"),
    ({"course_deg": None}, "needs course_deg"),
    ({"ais": True}, "needs its mmsi"),
    ({"mmsi": 1_000_000_000}, "mmsi must be an integer"),
    ({"at_end": "loop", "waypoints_ned_m": ((1.0, 1.0),)}, "needs at least 2 waypoints"),
    ({"callsign": "TOOLONGCALL"}, "at most 7"),
])
def test_vessel_values_are_checked(kwargs: dict, reason: str) -> None:
    args = {"name": "A", "length_m": 2.0, "beam_m": 1.0, "start_ned_m": (0.0, 0.0), "speed_m_s": 1.0,
            "course_deg": 0.0} | kwargs
    with pytest.raises(WorldError, match=reason):
        Vessel(**args)


def test_hull_polygon_is_where_the_vessel_is_and_the_lidar_sees_it() -> None:
    # A 2 m x 1 m hull on course 090 at 1 m/s from (10, 0): at t = 3 s its middle is at (10, 3),
    # its long side facing south.  A beam due north from (0, 3) meets that side at 10 - 0.5 = 9.5 m.
    v = Vessel("A", 2.0, 1.0, (10.0, 0.0), 1.0, course_deg=90.0)
    state = route_state_at(v, 3.0)
    poly = hull_polygon(v, state)
    assert_allclose(poly.vertices_at(3.0), hull_corners_ned_m(10.0, 3.0, math.pi / 2, 2.0, 1.0), atol=1e-12)
    world = World(polygons=(poly,))
    r, _ = raycast(world, 3.0, (0.0, 3.0), 0.0, np.array([0.0]), 20.0)
    assert r[0] == pytest.approx(9.5)
    # ... and a beam from (0, 5.5) passes beyond its bow (east 4): nothing.
    r, _ = raycast(world, 3.0, (0.0, 5.5), 0.0, np.array([0.0]), 20.0)
    assert math.isinf(r[0])


def test_simulation_world_holds_the_moving_hulls() -> None:
    # vessels-e2e: C (1.4 m x 0.6 m, no AIS) starts at (-6, -9) going east at 0.5 m/s.
    with Simulation(SimConfig(scenario=str(SCENARIO), serial=(), speedup=0.0)) as sim:
        for _ in range(100):  # 2 s
            sim.step()
        assert sim.t_s == pytest.approx(2.0)
        c = sim.vessel_states[2]
        assert (c.north_m, c.east_m) == pytest.approx((-6.0, -8.0))
        # a beam due south from (0, -8) meets C's north side at 6 - 0.3 = 5.7 m
        r, _ = raycast(sim.world_at(sim.t_s), sim.t_s, (0.0, -8.0), 0.0, np.array([math.pi]), 20.0)
        assert r[0] == pytest.approx(5.7)
        assert len(sim.world_at(sim.t_s).polygons) == 3


# --------------------------------------------------------------------------------------
# AIS
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("speed_m_s, turning, period_s", [
    (0.0, False, 180.0),  # not moving: 3 min
    (1.0, False, 10.0),  # 1.94 knots
    (1.0, True, 10.0 / 3.0),
    (8.0, False, 6.0),  # 15.6 knots
    (8.0, True, 2.0),
    (12.5, False, 2.0),  # 24.3 knots
])
def test_class_a_reporting_interval(speed_m_s: float, turning: bool, period_s: float) -> None:
    assert ais_interval_s(speed_m_s, turning) == pytest.approx(period_s)


def test_ais_report_fields_worked_by_hand() -> None:
    v = Vessel("BRAVO", 3.0, 1.2, (0.0, 0.0), 1.234, course_deg=123.456, ais=True, mmsi=440000002, callsign="DS2")
    s = route_state_at(v, 0.0)
    r = ais_report(v, s, 35.1350123456, 129.14500006)
    assert r.MMSI == 440000002
    assert r.lat == 351350123  # 35.1350123456e7 = 351350123.456
    assert r.lon == 1291450001  # 129.14500006e7 = 1291450000.6
    assert r.COG == r.heading == 12346  # 123.456 deg = 12345.6 cdeg
    assert r.velocity == 123  # 1.234 m/s = 123.4 cm/s
    # 3.0 m long: 1.5 m to bow and stern, rounded half up to 2; 1.2 m beam: 0.6 -> 1 each side
    assert (r.dimension_bow, r.dimension_stern, r.dimension_port, r.dimension_starboard) == (2, 2, 1, 1)
    # POSITION_ACCURACY 1 | VALID_COG 2 | VALID_VELOCITY 4 | VALID_DIMENSIONS 64 | VALID_CALLSIGN 2048 | VALID_NAME 4096
    assert r.flags == 1 + 2 + 4 + 64 + 2048 + 4096
    assert r.flags == (mavlink2.AIS_FLAGS_POSITION_ACCURACY | mavlink2.AIS_FLAGS_VALID_COG
                       | mavlink2.AIS_FLAGS_VALID_VELOCITY | mavlink2.AIS_FLAGS_VALID_DIMENSIONS
                       | mavlink2.AIS_FLAGS_VALID_CALLSIGN | mavlink2.AIS_FLAGS_VALID_NAME)
    assert (r.turn_rate, r.navigational_status, r.type, r.tslc) == (-128, mavlink2.AIS_NAV_STATUS_UNDER_WAY,
                                                                   mavlink2.AIS_TYPE_PLEASURE, 0)
    # without a callsign its flag is not set; course 359.996 deg rounds to 0, not 36000
    v2 = Vessel("X", 3.0, 1.2, (0.0, 0.0), 1.0, course_deg=359.996, ais=True, mmsi=1)
    r2 = ais_report(v2, route_state_at(v2, 0.0), 0.0, 0.0)
    assert r2.COG == 0 and not r2.flags & mavlink2.AIS_FLAGS_VALID_CALLSIGN


def test_ais_report_survives_pymavlink_encoding() -> None:
    v = Vessel("ALPHA", 1.6, 0.6, (0.0, 0.0), 0.6, course_deg=270.0, ais=True, mmsi=440000001, callsign="DSAA1")
    r: AisReport = ais_report(v, route_state_at(v, 0.0), -33.8568, 151.2153)
    out = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = out.ais_vessel_encode(r.MMSI, r.lat, r.lon, r.COG, r.heading, r.velocity, r.turn_rate,
                                r.navigational_status, r.type, r.dimension_bow, r.dimension_stern, r.dimension_port,
                                r.dimension_starboard, r.callsign.encode(), r.name.encode(), r.tslc, r.flags)
    data = msg.pack(out)
    back = mavlink2.MAVLink(None).parse_char(data)
    assert back.get_msgId() == 301 and back.get_type() == "AIS_VESSEL"
    assert (back.MMSI, back.lat, back.lon, back.COG, back.velocity) == (440000001, -338568000, 1512153000, 27000, 60)
    assert (back.callsign, back.name) == ("DSAA1", "ALPHA")


# --------------------------------------------------------------------------------------
# Scenario files
# --------------------------------------------------------------------------------------

GOOD = """name = "{stem}"
[home]
lat_deg = 35.0
lon_deg = 129.0
alt_m = 0.0
[start]
north_m = 0.0
east_m = 0.0
heading_deg = 0.0
[mission]
waypoints_ned_m = [[20.0, 0.0]]

[[vessels]]
name = "ALPHA"
length_m = 1.6
beam_m = 0.6
north_m = 8.0
east_m = 10.0
course_deg = 270.0
speed_m_s = 0.6
ais = true
mmsi = 440000001
"""


def write(tmp_path: Path, text: str, stem: str = "v") -> Path:
    path = tmp_path / f"{stem}.toml"
    path.write_text(text.format(stem=stem), encoding="utf-8")
    return path


def test_shipped_and_test_scenarios_with_vessels_load() -> None:
    sc = load_scenario("crossing-vessel")
    (v,) = sc.vessels
    assert (v.name, v.mmsi, v.ais, v.ais_period_s, v.course_deg) == ("LAUNCH ONE", 440123456, True, 2.0, 270.0)
    sc = load_scenario(str(SCENARIO))
    assert [v.name for v in sc.vessels] == ["ALPHA", "BRAVO", "CHARLIE"]
    assert [v.ais for v in sc.vessels] == [True, True, False]


def test_vessel_start_by_lat_lon(tmp_path: Path) -> None:
    # 0.0001 deg of latitude north of home = 6378100 * 0.0001 * pi / 180 = 11.132 m
    text = GOOD.replace("north_m = 8.0\neast_m = 10.0", "lat_deg = 35.0001\nlon_deg = 129.0")
    (v,) = load_scenario(str(write(tmp_path, text))).vessels
    assert v.start_ned_m == pytest.approx((11.132, 0.0), abs=1e-3)


@pytest.mark.parametrize("old, new, line, reason", [
    ("length_m = 1.6", "length_m = -1.6", 15, "[[vessels]] #1 length_m must be > 0, got -1.6"),
    ("beam_m = 0.6", "beam_m = \"wide\"", 16, "[[vessels]] #1 beam_m must be a number"),
    ("speed_m_s = 0.6", "speed_m_s = -1.0", 20, "[[vessels]] #1 speed_m_s must be in [0.0, 30.0]"),
    ("speed_m_s = 0.6", "speed = 0.6", 20, "unknown key '[[vessels]] #1 speed'"),
    ("mmsi = 440000001", "", 13, "[[vessels]] #1 mmsi is needed"),
    ("mmsi = 440000001", "mmsi = 4400000011", 22, "mmsi must be an integer of at most 9 digits"),
    ("ais = true", "ais = 1", 21, "[[vessels]] #1 ais must be true or false"),
    ("course_deg = 270.0", "", 13, "needs course_deg or waypoints_ned_m"),
    ("course_deg = 270.0", "course_deg = 270.0\nwaypoints_ned_m = [[1.0]]", 20, "must hold [north, east] number pairs"),
    ("course_deg = 270.0", "course_deg = 270.0\nat_end = \"bounce\"", 20, "at_end must be one of ['stop', 'loop']"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"zigzag\"", 20,
     "[[vessels]] #1 behaviour must be one of ['stand-on', 'give-way'], got 'zigzag'"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_turn_deg = -10.0", 21,
     "[[vessels]] #1 give_way_turn_deg must be > 0, got -10.0"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_turn_deg = 120.0", 21,
     "[[vessels]] #1 give_way_turn_deg must be in [0.0, 90.0], got 120.0"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_cpa_m = nan", 21,
     "[[vessels]] #1 give_way_cpa_m must be finite, got nan"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_horizon_s = \"long\"", 21,
     "[[vessels]] #1 give_way_horizon_s must be a number, got 'long'"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_turn_rate_deg_s = 0", 21,
     "[[vessels]] #1 give_way_turn_rate_deg_s must be > 0, got 0"),
    ("course_deg = 270.0", "course_deg = 270.0\ngive_way_cpa_m = 4.0", 20,
     "[[vessels]] #1 give_way_cpa_m is for behaviour = 'give-way', not 'stand-on'"),
    ("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_turn = 30.0", 21,
     "unknown key '[[vessels]] #1 give_way_turn'"),
    ("north_m = 8.0", "north_m = 8.0\nlat_deg = 35.0", 13, "one of the two"),
    ("north_m = 8.0\neast_m = 10.0", "north_m = 0.5\neast_m = 0.0", 17,
     "[[vessels]] #1 starts touching the boat (clearance"),
])
def test_bad_vessel_tables_name_the_file_line_and_key(tmp_path: Path, old: str, new: str, line: int,
                                                       reason: str) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    assert err.value.path == str(path)
    assert err.value.line == line
    assert reason in err.value.reason


def test_two_vessels_with_one_mmsi(tmp_path: Path) -> None:
    second = GOOD[GOOD.index("[[vessels]]"):].replace("ALPHA", "BRAVO").replace("east_m = 10.0", "east_m = -10.0")
    path = write(tmp_path, GOOD + "\n" + second)
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    assert err.value.reason == "[[vessels]] #2 mmsi 440000001 is used by another vessel"
    assert err.value.line == 23 + 10  # mmsi is the tenth line of the second table, which starts at line 24


def test_boat_sitl_refuses_a_bad_vessel_with_one_line(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("length_m = 1.6", "length_m = -1.6"))
    out = subprocess.run([sys.executable, "-m", "sitl.cli", "--scenario", str(path), "--duration", "1"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT, check=False)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert f"{path}:15" in lines[0] and "length_m must be > 0" in lines[0]
    assert "Traceback" not in out.stderr


def test_constant_velocity_world_only_for_vessels_on_one_course() -> None:
    from sitl.vessels import constant_velocity_world

    base = World(walls=(((0.0, -5.0), (0.0, 5.0)),))
    straight = Vessel("A", 2.0, 1.0, (10.0, 0.0), 1.0, course_deg=90.0)
    world = constant_velocity_world(base, (straight,))
    assert world is not None and world.walls == base.walls and len(world.polygons) == 1
    # at any time the one prism is where the vessel is
    for t in (0.0, 7.5, 40.0):
        s = route_state_at(straight, t)
        assert_allclose(world.polygons[0].vertices_at(t),
                        hull_corners_ned_m(s.north_m, s.east_m, math.pi / 2, 2.0, 1.0), atol=1e-9)
    routed = Vessel("B", 2.0, 1.0, (0.0, 0.0), 1.0, waypoints_ned_m=((5.0, 0.0), (5.0, 5.0)))
    assert constant_velocity_world(base, (straight, routed)) is None
    assert constant_velocity_world(base, ()) is base
