"""The give-way vessel (sitl/vessels.py ``GiveWay``): the rules of the road toward the boat.

The boat goes on a straight line at constant speed and the vessel is advanced as the
simulation advances it, every 0.01 s.  Expected numbers are worked out by hand in the
comments next to them.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from sitl.geometry import World, WorldError
from sitl.scenario import load_scenario
from sitl.sim import SimConfig, Simulation
from sitl.vessels import (
    GiveWay,
    GiveWayState,
    OwnShip,
    StandOn,
    Vessel,
    VesselState,
    constant_velocity_world,
    route_state_at,
)
from tests.sitl.test_vessels import GOOD, write

DT_S = 0.01


def _run(vessels: tuple[Vessel, ...], boat_ned_m: tuple[float, float], boat_course_deg: float,
         boat_speed_m_s: float, duration_s: float, *, own: bool = True
         ) -> tuple[list[list[VesselState]], list[tuple[float, float]]]:
    """Each vessel's states at 0, DT_S, 2 DT_S, ... and the boat's places then (a straight line)."""
    rad = math.radians(boat_course_deg)
    vn, ve = boat_speed_m_s * math.cos(rad), boat_speed_m_s * math.sin(rad)
    states = [[v.initial_state()] for v in vessels]
    boat = [boat_ned_m]
    for i in range(round(duration_s / DT_S)):
        t = i * DT_S
        n, e = boat_ned_m[0] + vn * t, boat_ned_m[1] + ve * t
        ship = OwnShip(n, e, boat_course_deg, boat_speed_m_s) if own else None
        for v, path in zip(vessels, states, strict=True):
            path.append(v.behaviour.advance(v, path[-1], t, DT_S, ship))
        boat.append((boat_ned_m[0] + vn * (t + DT_S), boat_ned_m[1] + ve * (t + DT_S)))
    return states, boat


def _gw(state: VesselState) -> GiveWayState:
    assert isinstance(state, GiveWayState)
    return state


def _kin(state: VesselState) -> tuple[float, float, float, float, float]:
    """A state's time, place, course and speed, whatever its type."""
    return (state.t_s, state.north_m, state.east_m, state.course_deg, state.speed_m_s)


def _at(path: list[VesselState], t_s: float) -> VesselState:
    return path[round(t_s / DT_S)]


def _closest(path: list[VesselState], boat: list[tuple[float, float]]) -> tuple[float, int]:
    """(least range to the boat m, its step)."""
    ranges = [math.hypot(s.north_m - b[0], s.east_m - b[1]) for s, b in zip(path, boat, strict=True)]
    k = min(range(len(ranges)), key=ranges.__getitem__)
    return ranges[k], k


# Head-on: the vessel at (30, 0) going south at 1 m/s, the boat at (0, 0) going north at
# 1 m/s.  The range closes at 2 m/s; as a stand-on vessel it would run into the boat at
# (15, 0) at t = 15 s.
HEAD_ON = Vessel("A", 1.6, 0.6, (30.0, 0.0), 1.0, course_deg=180.0, behaviour=GiveWay())


def test_head_on_it_alters_to_starboard_and_passes_port_to_port() -> None:
    (path,), boat = _run((HEAD_ON,), (0.0, 0.0), 0.0, 1.0, 20.0)
    # t = 0: range 30 m, not under act_range_m = 30 m: the first step is on the route.
    assert _kin(_at(path, DT_S)) == _kin(route_state_at(HEAD_ON, DT_S))
    # From t = 0.01 s: range 29.98 m, CPA 0 m, TCPA 15 s, both bearings 0 deg: head-on.
    # A starboard turn is clockwise, so the course grows: 180 + 10 deg/s x (2 - 0.01) s = 199.9 deg
    s2 = _gw(_at(path, 2.0))
    assert s2.avoiding and not s2.on_route
    assert s2.course_deg == pytest.approx(199.9, abs=1e-9)
    # ... and 40 deg take 4 s: from t = 4.01 s (one step more for the sum's rounding) it holds
    # 220 deg (south-west), exactly, at its speed.
    assert _at(path, 3.5).course_deg == pytest.approx(214.9, abs=1e-9)
    assert _at(path, 4.05).course_deg == 220.0 and _at(path, 10.0).course_deg == 220.0
    assert all(s.speed_m_s == 1.0 for s in path)
    # Altered at once at t = 0, it would have had a CPA of |(30, 0) + 15 s x (-1.766, -0.643)|
    # = |(3.51, -9.65)| = 10.27 m; the 4 s turn makes it somewhat less, and more than cpa_m.
    cpa, k = _closest(path, boat)
    assert 6.0 <= cpa < 10.27
    assert path[k].east_m < -6.0  # west of the boat going north: on its port side, Rule 14
    (stand_on,), _ = _run((Vessel("A", 1.6, 0.6, (30.0, 0.0), 1.0, course_deg=180.0),), (0.0, 0.0), 0.0, 1.0, 20.0)
    assert _closest(stand_on, boat)[0] < 1e-9 < cpa  # the stand-on vessel meets the boat


def test_crossing_with_the_boat_on_its_starboard_bow_it_passes_astern() -> None:
    # The vessel at (0, -20) going east, the boat at (-20, 0) going north, both at 1 m/s:
    # a collision at (0, 0) at t = 20 s.  The vessel sees the boat at 135 - 90 = 45 deg
    # (starboard); the boat sees it at 315 deg (port): the vessel gives way (Rule 15).
    v = Vessel("A", 1.6, 0.6, (0.0, -20.0), 1.0, course_deg=90.0, behaviour=GiveWay())
    (path,), boat = _run((v,), (-20.0, 0.0), 0.0, 1.0, 40.0)
    # range 28.3 m < 30 m at once: 90 + 40 = 130 deg from t = 4 s
    assert _at(path, 1.0).course_deg == pytest.approx(100.0, abs=1e-9)
    assert _at(path, 5.0).course_deg == 130.0 and _gw(_at(path, 5.0)).avoiding
    cpa, _ = _closest(path, boat)
    assert cpa >= 6.0
    # it crosses the boat's track (east = 0) behind the boat, not ahead of it (Rule 15)
    k = next(i for i, s in enumerate(path) if s.east_m >= 0.0)
    assert path[k].north_m < boat[k][0] - 6.0


def test_overtaking_the_boat_it_keeps_out_of_the_way_overtaken_it_stands_on() -> None:
    # The vessel 20 m astern of the boat, both going north, it at 2 m/s, the boat at 1 m/s:
    # CPA 0 in 20 s, range 20 m; the vessel dead astern of the boat (180 deg off its bow, in
    # 112.5-247.5 deg): it overtakes (Rule 13) and alters, 40 deg to starboard in 4 s.
    fast = Vessel("A", 1.6, 0.6, (-20.0, 0.0), 2.0, course_deg=0.0, behaviour=GiveWay())
    (path,), boat = _run((fast,), (0.0, 0.0), 0.0, 1.0, 30.0)
    assert _at(path, 5.0).course_deg == 40.0 and _gw(_at(path, 5.0)).avoiding
    assert _closest(path, boat)[0] >= 6.0
    # 20 m ahead at 0.5 m/s, the boat overtaking it: the vessel is overtaken and stands on
    slow = Vessel("B", 1.6, 0.6, (20.0, 0.0), 0.5, course_deg=0.0, behaviour=GiveWay())
    (path,), _ = _run((slow,), (0.0, 0.0), 0.0, 1.0, 30.0)
    for s in path[1:]:
        assert _gw(s).on_route and _kin(s) == pytest.approx(_kin(route_state_at(slow, s.t_s)), abs=1e-9)


def test_with_the_boat_on_its_port_side_it_stands_on() -> None:
    # The mirror image: the vessel at (0, 20) going west; it sees the boat at 225 - 270 = -45
    # deg (port), a collision course within range: stand-on (Rule 17), course and speed kept.
    v = Vessel("A", 1.6, 0.6, (0.0, 20.0), 1.0, course_deg=270.0, behaviour=GiveWay())
    (path,), _ = _run((v,), (-20.0, 0.0), 0.0, 1.0, 40.0)
    for s in path[1:]:
        assert _gw(s).on_route and not _gw(s).avoiding
        assert _kin(s) == pytest.approx(_kin(route_state_at(v, s.t_s)), abs=1e-9)


def test_once_clear_it_returns_to_its_course() -> None:
    (path,), boat = _run((HEAD_ON,), (0.0, 0.0), 0.0, 1.0, 40.0)
    # the CPA passes at about t = 15 s: it turns back, 40 deg in 4 s, onto 180 deg again
    release = next(i for i, s in enumerate(path) if i > 100 and not _gw(s).avoiding)
    assert 14.0 < release * DT_S < 16.0
    assert math.hypot(path[release].north_m - boat[release][0], path[release].east_m - boat[release][1]) > 6.0
    later = _at(path, release * DT_S + 4.5)
    assert later.course_deg == 180.0 and later.speed_m_s == 1.0
    # ... due south from there on: the east offset is kept (the course, not the old track)
    assert _at(path, 40.0).east_m == pytest.approx(later.east_m, abs=1e-12)
    assert _at(path, 40.0).north_m == pytest.approx(later.north_m - (40.0 - later.t_s), abs=1e-9)


def test_once_clear_it_makes_for_its_next_waypoint_and_stops_at_the_last() -> None:
    # The same head-on on a route: (30, 0) -> (-30, 0) -> (-30, 20), then stop.
    v = Vessel("A", 1.6, 0.6, (30.0, 0.0), 1.0, waypoints_ned_m=((-30.0, 0.0), (-30.0, 20.0)),
               behaviour=GiveWay())
    (path,), _ = _run((v,), (0.0, 0.0), 0.0, 1.0, 120.0)
    assert _at(path, 10.0).course_deg == 220.0  # it gave way as without waypoints
    s = _at(path, 40.0)  # clear, making for (-30, 0)
    assert _gw(s).next_waypoint == 0 and not _gw(s).avoiding
    assert s.course_deg == pytest.approx(math.degrees(math.atan2(-s.east_m, -30.0 - s.north_m)) % 360.0, abs=1e-9)
    end = path[-1]
    assert _gw(end).next_waypoint == 2 and end.speed_m_s == 0.0
    # stopped at the last waypoint, within the step's run of 0.01 m
    assert math.hypot(end.north_m + 30.0, end.east_m - 20.0) <= 0.01


def test_without_the_boat_it_keeps_its_route() -> None:
    (path,), _ = _run((HEAD_ON,), (0.0, 0.0), 0.0, 1.0, 20.0, own=False)
    for s in path[1:]:
        assert _kin(s) == pytest.approx(_kin(route_state_at(HEAD_ON, s.t_s)), abs=1e-9)
        assert _gw(s).on_route and not _gw(s).avoiding


def test_same_inputs_same_path_and_no_shared_memory() -> None:
    (first,), _ = _run((HEAD_ON,), (0.0, 0.0), 0.0, 1.0, 30.0)
    (again,), _ = _run((HEAD_ON,), (0.0, 0.0), 0.0, 1.0, 30.0)
    assert first == again  # exactly: the memory travels in the states, not in the behaviour
    # Two vessels with one GiveWay value: A meets the boat head-on and alters; B, at (20, 20)
    # going west at 1 m/s, has the boat on its port side (225 - 270 = -45 deg) on a
    # collision course (both at (20, 0) at t = 20 s) and stands on.  Each goes as alone.
    rules = GiveWay()
    a = Vessel("A", 1.6, 0.6, (30.0, 0.0), 1.0, course_deg=180.0, behaviour=rules)
    b = Vessel("B", 1.6, 0.6, (20.0, 20.0), 1.0, course_deg=270.0, behaviour=rules)
    (pa, pb), _ = _run((a, b), (0.0, 0.0), 0.0, 1.0, 30.0)
    assert pa == first
    assert all(_gw(s).on_route for s in pb[1:])
    for s in pb[1:]:
        assert _kin(s) == pytest.approx(_kin(route_state_at(b, s.t_s)), abs=1e-9)


@pytest.mark.parametrize("kwargs, reason", [
    ({"turn_deg": -10.0}, "turn_deg must be > 0"),
    ({"turn_deg": 95.0}, r"turn_deg must be in \(0, 90\]"),
    ({"cpa_m": math.nan}, "cpa_m must be finite"),
    ({"act_range_m": 0.0}, "act_range_m must be > 0"),
    ({"horizon_s": "60"}, "horizon_s must be a number"),
    ({"turn_rate_deg_s": 400.0}, r"turn_rate_deg_s must be in \(0, 360\]"),
])
def test_give_way_values_are_checked(kwargs: dict, reason: str) -> None:
    with pytest.raises(WorldError, match=reason):
        GiveWay(**kwargs)


# --------------------------------------------------------------------------------------
# Scenario files and the simulation
# --------------------------------------------------------------------------------------

def test_give_way_keys_in_a_scenario(tmp_path: Path) -> None:
    text = GOOD.replace("course_deg = 270.0", "course_deg = 270.0\nbehaviour = \"give-way\"\ngive_way_turn_deg = 30"
                                              "\ngive_way_turn_rate_deg_s = 5.0")
    (v,) = load_scenario(str(write(tmp_path, text))).vessels
    assert v.behaviour == GiveWay(turn_deg=30.0, turn_rate_deg_s=5.0)  # the others at their defaults
    (v,) = load_scenario(str(write(tmp_path, GOOD, stem="w"))).vessels
    assert v.behaviour == StandOn()


def test_shipped_head_on_vessel_scenario() -> None:
    sc = load_scenario("head-on-vessel")
    (v,) = sc.vessels
    assert v.behaviour == GiveWay(turn_deg=40.0, cpa_m=6.0, act_range_m=30.0, horizon_s=60.0, turn_rate_deg_s=10.0)
    assert (v.start_ned_m, v.course_deg, v.speed_m_s, v.ais) == ((40.0, 0.0), 180.0, 0.8, True)
    # on one course, but it reacts to the boat: its hull cannot be a prism put in the world once
    assert constant_velocity_world(sc.world, sc.vessels) is None
    assert constant_velocity_world(World(), (Vessel("S", 1.6, 0.6, (40.0, 0.0), 0.8, course_deg=180.0),)) is not None


def test_simulation_advances_a_give_way_vessel() -> None:
    # head-on-vessel without a companion: the boat lies still at (0, 0).  A still boat counts
    # as facing the vessel (encounter_role), so this is head-on: the vessel, 40 m off at
    # 0.8 m/s, is within 30 m at t = 12.5 s (CPA 0, TCPA 37.5 s) and turns to starboard.
    with Simulation(SimConfig(scenario="head-on-vessel", serial=(), speedup=0.0)) as sim:
        v = sim.scenario.vessels[0]
        while sim.t_s < 10.0 - 1e-9:
            sim.step()
        s = sim.vessel_states[0]
        assert (s.north_m, s.east_m, s.course_deg) == pytest.approx((32.0, 0.0, 180.0), abs=1e-6)
        while sim.t_s < 18.0 - 1e-9:
            sim.step()
        s = sim.vessel_states[0]
        assert isinstance(s, GiveWayState) and s.avoiding
        assert s.course_deg == pytest.approx(220.0) and s.east_m < 0.0
        assert s != route_state_at(v, sim.t_s)
        assert len(sim.world_at(sim.t_s).polygons) == 1
