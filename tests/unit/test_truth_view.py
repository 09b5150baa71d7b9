"""The SITL's ground-truth view (``boat-sitl --view``): the snapshot, worked by hand."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.view.snapshot import build_snapshot
from experiments.truth_view import moving_objects, truth_snapshot, world_shapes
from sitl.geometry import Circle, Polygon, World
from sitl.sim import SimConfig, Simulation

WORLD = World(
    walls=(((0.0, -2.0), (40.0, -2.0)),),
    circles=(Circle((5.0, 0.0), 0.3), Circle((10.0, 1.0), 0.25, velocity_ned_m_s=(0.0, -0.5))),
    polygons=(Polygon(((20.0, 0.0), (20.0, 2.0), (22.0, 2.0), (22.0, 0.0)), velocity_ned_m_s=(1.0, 0.0)),),
)


def _snap(**kw):
    base = dict(t_s=2.0, north_m=1.0, east_m=0.5, heading_deg=370.0, speed_m_s=0.8, port_pct=40.0, stbd_pct=30.0,
                mode="AUTO", armed=True, failsafe=False, world=WORLD)
    base.update(kw)
    return truth_snapshot(**base)


def test_the_obstacles_are_drawn_where_they_are_now() -> None:
    shapes = world_shapes(WORLD, 2.0)
    assert shapes["walls"] == [[[0.0, -2.0], [40.0, -2.0]]]
    # the second buoy drifts west at 0.5 m/s: 1 m in 2 s
    assert shapes["circles"] == [{"north_m": 5.0, "east_m": 0.0, "radius_m": 0.3},
                                 {"north_m": 10.0, "east_m": 0.0, "radius_m": 0.25}]
    # the box moves north at 1 m/s: 2 m in 2 s
    assert shapes["polygons"] == [[[22.0, 0.0], [22.0, 2.0], [24.0, 2.0], [24.0, 0.0]]]


def test_only_what_moves_is_a_track_with_its_true_velocity() -> None:
    tracks = moving_objects(WORLD, 2.0)
    assert [t["id"] for t in tracks] == [1, 2]
    buoy, box = tracks
    assert (buoy["north_m"], buoy["east_m"], buoy["vel_north_m_s"], buoy["vel_east_m_s"]) == (10.0, 0.0, 0.0, -0.5)
    assert (box["north_m"], box["east_m"], box["vel_north_m_s"]) == (23.0, 1.0, 1.0)
    assert box["radius_m"] == pytest.approx(math.sqrt(2.0), abs=1e-3)  # centre to a corner of the 2 m square
    assert all(t["moving"] for t in tracks)


def test_the_snapshot_has_the_companion_views_keys_and_the_truth() -> None:
    snap = _snap(scan=([0.0, 1.0, 2.0], [3.0, float("nan"), float("inf")]),
                 mission_ned_m=((1, 20.0, 0.0), (3, 20.0, 10.0)), current_seq=3, hull_clearance_m=1.23456)
    companion_keys = set(build_snapshot(0.0, None, None, None, None).keys())
    assert companion_keys <= set(snap)
    assert snap["source"] == "sitl" and snap["heading_deg"] == 10.0  # 370 wrapped
    assert snap["scan"] == {"angles_ccw_deg": [0.0, 1.0, 2.0], "ranges_m": [3.0, None, None]}  # no return: null
    assert snap["mission"] == [{"index": 0, "seq": 1, "kind": "waypoint", "north_m": 20.0, "east_m": 0.0},
                               {"index": 1, "seq": 3, "kind": "waypoint", "north_m": 20.0, "east_m": 10.0}]
    assert snap["current_index"] == 1  # item 3 runs: the second point
    assert snap["nearest_obstacle_m"] == 1.235 and snap["engaged"] is True and snap["failsafe"] is None
    assert snap["zones"] == [] and snap["desired_heading_deg"] is None  # the companion's to know


def test_a_failsafe_and_a_disarmed_boat_show() -> None:
    snap = _snap(mode="HOLD", armed=False, failsafe=True)
    assert snap["engaged"] is False and snap["engage_reason"] == "disarmed"
    assert snap["failsafe"] == "flight controller failsafe (HOLD)"


def test_everything_is_drawn_about_the_flight_controllers_home() -> None:
    snap = _snap(mission_ned_m=((1, 20.0, 0.0),), trail=((0.0, 0.0), (1.0, 0.5)), origin_ned_m=(-2.0, 1.0))
    assert (snap["north_m"], snap["east_m"]) == (3.0, -0.5)
    assert snap["trail"] == [(2.0, -1.0), (3.0, -0.5)]
    assert snap["mission"][0]["north_m"] == 22.0 and snap["mission"][0]["east_m"] == -1.0
    assert snap["world"]["circles"][0] == {"north_m": 7.0, "east_m": -1.0, "radius_m": 0.3}
    assert snap["world"]["walls"][0][0] == [2.0, -3.0]
    assert snap["tracks"][0]["north_m"] == 12.0 and snap["tracks"][1]["east_m"] == 0.0


def test_scenario_vessels_are_drawn_and_tracked_where_they_are() -> None:
    # vessels-e2e: C (1.4 m x 0.6 m) starts at (-6, -9) going east at 0.5 m/s; after 2 s at (-6, -8)
    scenario = Path(__file__).resolve().parents[1] / "data" / "scenarios" / "vessels-e2e.toml"
    with Simulation(SimConfig(scenario=str(scenario), serial=(), speedup=0.0)) as sim:
        for _ in range(100):
            sim.step()
        world = sim.world_at(sim.t_s)
        tracks = moving_objects(world, sim.t_s)
    assert len(tracks) == 3  # the three vessels, all under way
    c = tracks[2]
    assert (c["north_m"], c["east_m"]) == pytest.approx((-6.0, -8.0))
    assert (c["vel_north_m_s"], c["vel_east_m_s"]) == pytest.approx((0.0, 0.5))
    hull = world_shapes(world, sim.t_s)["polygons"][2]
    assert sorted(hull) == sorted([[-6.3, -8.7], [-6.3, -7.3], [-5.7, -7.3], [-5.7, -8.7]])
