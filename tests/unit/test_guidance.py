"""Waypoint guidance (eq. 5), arrival (2.5 m) and missions."""
import math
import pytest

from companion.param_schema import ParamError
from companion.planning.guidance import (
    GuidanceParams,
    Mission,
    MissionError,
    MissionProgress,
    Waypoint,
    bearing_to_deg,
    guidance_step,
    has_arrived,
)


@pytest.mark.parametrize(
    "dn, de, expected",
    [
        (10.0, 0.0, 0.0),  # north
        (10.0, 10.0, 45.0),  # NE quadrant
        (0.0, 10.0, 90.0),  # east
        (-10.0, 10.0, 135.0),  # SE quadrant: atan alone would give -45
        (-10.0, 0.0, 180.0),  # south
        (-10.0, -10.0, 225.0),  # SW quadrant: atan alone would give 45
        (0.0, -10.0, 270.0),  # west
        (10.0, -10.0, 315.0),  # NW quadrant
        (3.0, 3.0 * 3**0.5, 60.0),  # tan 60° = √3
    ],
)
def test_eq5_all_quadrants_clockwise_from_north(dn, de, expected):
    assert bearing_to_deg(100.0, -50.0, 100.0 + dn, -50.0 + de) == pytest.approx(expected)


def test_arrival_inside_2_5_m():
    wp = Waypoint(10.0, 0.0)
    assert has_arrived(7.6, 0.0, wp)  # 2.4 m
    assert not has_arrived(7.5, 0.0, wp)  # exactly 2.5 m: on the circle, not inside
    assert not has_arrived(10.0, 2.6, wp)
    assert has_arrived(10.0, 2.6, Waypoint(10.0, 0.0, radius_m=3.0))


def test_mission_advances_in_order_and_completes():
    mission = Mission.from_points([(10.0, 0.0), (10.0, 10.0), (0.0, 10.0)])
    out = guidance_step(MissionProgress(), mission, 0.0, 0.0)
    assert out.progress.index == 0 and out.desired_heading_deg == pytest.approx(0.0) and out.arrived_at is None
    assert out.distance_to_waypoint_m == pytest.approx(10.0)
    out = guidance_step(out.progress, mission, 9.0, 0.5)  # inside 2.5 m of wp 0
    assert out.arrived_at == 0 and out.progress.index == 1
    assert out.desired_heading_deg == pytest.approx(bearing_to_deg(9.0, 0.5, 10.0, 10.0))
    out = guidance_step(out.progress, mission, 10.0, 9.0)
    assert out.arrived_at == 1 and out.progress.index == 2
    assert out.desired_heading_deg == pytest.approx(180.0 - math.degrees(math.atan(1.0 / 10.0)))  # 174.29°
    out = guidance_step(out.progress, mission, 0.5, 10.0)
    assert out.arrived_at == 2 and out.progress.complete and out.desired_heading_deg is None
    again = guidance_step(out.progress, mission, 50.0, 50.0)
    assert again.progress.complete and again.desired_heading_deg is None


def test_mission_passes_one_waypoint_per_step():
    mission = Mission.from_points([(0.0, 0.0), (0.5, 0.0), (20.0, 0.0)])
    out = guidance_step(MissionProgress(), mission, 0.0, 0.0)
    assert out.progress.index == 1 and out.arrived_at == 0
    out = guidance_step(out.progress, mission, 0.0, 0.0)
    assert out.progress.index == 2 and out.arrived_at == 1


def test_bad_missions():
    with pytest.raises(MissionError, match="at least one"):
        Mission(())
    with pytest.raises(MissionError, match="finite"):
        Waypoint(float("nan"), 0.0)
    with pytest.raises(MissionError, match="radius"):
        Waypoint(0.0, 0.0, radius_m=0.0)
    with pytest.raises(MissionError, match="outside"):
        guidance_step(MissionProgress(index=5), Mission.from_points([(1.0, 1.0)]), 0.0, 0.0)
    with pytest.raises(ParamError, match="arrival_radius_m"):
        GuidanceParams(arrival_radius_m=-1.0)
