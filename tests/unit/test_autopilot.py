"""The pure autopilot step (Fig. 10 end to end), the 'ours' planner, and the MAVLink encodings."""
import math

import numpy as np
import pytest

from companion.autopilot import AutopilotInputs, AutopilotState, autopilot_step
from companion.io.mavlink_codec import obstacle_distance_sectors
from companion.io.params import load_params
from companion.perception.obstacles import ObstacleParams, corridor_clearance_m, recognise_obstacles
from companion.planning.guidance import Mission
from companion.planning.safety_zone import plan_scan
from companion.planning.zones import SafetyZone, ZoneParams, usable_interval
from companion.types import FailsafeParams
from experiments.harness import with_planner

PARAMS = load_params()
MISSION = Mission.from_points([(0.0, 30.0)])  # 30 m east


def circle(n=360):
    return np.arange(n) * 360.0 / n, np.full(n, np.nan)


def inputs(**kw):
    base = dict(t_s=10.0, north_m=0.0, east_m=0.0, heading_deg=90.0, yaw_rate_deg_s=0.0, scan=circle(), lidar_age_s=0.05, gps_age_s=0.05)
    base.update(kw)
    return AutopilotInputs(**base)


def test_open_water_cruise_toward_the_waypoint():
    _, out = autopilot_step(AutopilotState(), inputs(), MISSION, PARAMS)
    assert out.mode == "waypoint"
    assert out.desired_heading_deg == pytest.approx(90.0)
    assert out.n0_pct == 60.0  # nothing ahead: cruise, 1.5 m/s by Table 5
    assert (out.thrust.port_pct, out.thrust.stbd_pct) == (60.0, 60.0)


def test_heading_error_turns_clockwise_and_slows():
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=75.0), MISSION, PARAMS)
    assert out.heading_error_deg == pytest.approx(15.0)
    assert out.n_pct == pytest.approx(PARAMS.heading_pid.kp_pct_per_deg * 15.0)  # first step: P only
    # Turn slow-down to 0 at 30°: half of the 60 % cruise; with the planner "ours" the speed
    # limit is also half the 1.5 m/s cruise, 0.75 m/s, which Table 5 scaled to rest gives as
    # 30 % * 0.75 / 1.0 = 22.5 %.
    assert PARAMS.thrust.turn_slowdown_deg == 30.0
    assert out.n0_pct == pytest.approx(22.5)
    assert out.thrust.port_pct > out.thrust.stbd_pct
    paper = with_planner(PARAMS, "paper")  # the paper's n0: no slow-down for the heading error
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=75.0), MISSION, paper)
    assert out.n0_pct == 60.0


def test_sharp_turn_at_speed_brakes_straight_first():
    # Goal behind (heading 270 for a goal to the east): error 180° while doing 1.2 m/s.
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=270.0, speed_m_s=1.2), MISSION, PARAMS)
    assert out.n0_pct == pytest.approx(-min(40.0, 30.0 * 1.2))  # astern, in proportion to the excess speed
    assert out.n_pct == 0.0  # heading held until slow
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=270.0, speed_m_s=0.2), MISSION, PARAMS)
    assert out.n_pct != 0.0 and out.n0_pct == 0.0  # slow: turn in place


def test_line_of_sight_along_the_leg():
    state, out = autopilot_step(AutopilotState(), inputs(), MISSION, PARAMS)  # the leg starts here, (0, 0)
    assert state.leg_start_ned_m == (0.0, 0.0)
    # 1 m north of the leg, 10 m along it: aim 8 m farther along, at (0, 18).
    _, out = autopilot_step(state, inputs(t_s=11.0, north_m=1.0, east_m=10.0), MISSION, PARAMS)
    assert out.desired_heading_deg == pytest.approx(90.0 + math.degrees(math.atan2(1.0, 8.0)))
    _, out = autopilot_step(state, inputs(t_s=11.0, north_m=1.0, east_m=10.0), MISSION, with_planner(PARAMS, "paper"))
    assert out.desired_heading_deg == pytest.approx(90.0 + math.degrees(math.atan2(1.0, 20.0)))  # eq. 5


def test_obstacle_ahead_slows_then_stops():
    a, r = circle()
    r[355:] = 3.0
    r[:6] = 3.0  # a buoy 3 m dead ahead
    _, out = autopilot_step(AutopilotState(), inputs(scan=(a, r)), MISSION, PARAMS)
    assert out.mode == "avoid" and out.nearest_obstacle_m == pytest.approx(3.0)
    assert out.desired_heading_deg != pytest.approx(90.0)  # steers round it
    r[355:] = 0.8
    r[:6] = 0.8
    _, out = autopilot_step(AutopilotState(), inputs(scan=(a, r)), MISSION, PARAMS)
    assert out.n0_pct == 0.0  # inside the 1 m stop distance


def test_lidar_silence_cuts_forward_thrust():
    _, out = autopilot_step(AutopilotState(), inputs(lidar_age_s=0.8), MISSION, PARAMS)
    assert out.mode == "lidar-stale" and out.n0_pct == 0.0
    _, out = autopilot_step(AutopilotState(), inputs(lidar_age_s=None, scan=None), MISSION, PARAMS)
    assert out.mode == "lidar-stale"
    # going ahead, blind: brake astern as ``blocked`` does, -min(40, 30 % per m/s x 1.0 m/s)
    _, out = autopilot_step(AutopilotState(), inputs(lidar_age_s=0.8, speed_m_s=1.0), MISSION, PARAMS)
    assert out.mode == "lidar-stale" and out.n0_pct == pytest.approx(-30.0)
    _, out = autopilot_step(AutopilotState(), inputs(lidar_age_s=0.8, speed_m_s=1.0, surge_m_s=-0.3), MISSION, PARAMS)
    assert out.n0_pct == 0.0  # already going astern: no more of it
    # the heading a scan last chose is kept (here 120 deg, away from the goal's 90 deg)
    state = AutopilotState(last_desired_deg=120.0)
    state, out = autopilot_step(state, inputs(lidar_age_s=0.8), MISSION, PARAMS)
    assert out.desired_heading_deg == pytest.approx(120.0) and out.heading_error_deg == pytest.approx(30.0)
    _, out = autopilot_step(state, inputs(t_s=10.1, lidar_age_s=0.9), MISSION, PARAMS)
    assert out.desired_heading_deg == pytest.approx(120.0)  # and through the silence
    no_lidar = FailsafeParams(use_lidar=False)
    _, out = autopilot_step(AutopilotState(), inputs(lidar_age_s=None, scan=None), MISSION, PARAMS, no_lidar)
    assert out.mode == "waypoint" and out.n0_pct == 60.0


def test_no_gps_stops():
    _, out = autopilot_step(AutopilotState(), inputs(gps_age_s=3.0), MISSION, PARAMS)
    assert out.mode == "no-gps" and (out.thrust.port_pct, out.thrust.stbd_pct) == (0.0, 0.0)
    _, out = autopilot_step(AutopilotState(), inputs(north_m=None, gps_age_s=None), MISSION, PARAMS)
    assert out.mode == "no-gps"


def test_no_gps_brakes_astern_while_still_going_ahead_then_neutral():
    # fix 3 s old (the failsafe at 2 s), 1.2 m/s ahead: -min(40, 30 % per m/s x 1.2) = -36 % on both sides
    state, out = autopilot_step(AutopilotState(), inputs(gps_age_s=3.0, speed_m_s=1.2, surge_m_s=1.2), MISSION, PARAMS)
    assert out.mode == "no-gps" and out.n0_pct == pytest.approx(-36.0)
    assert out.thrust.port_pct == pytest.approx(-36.0) and out.thrust.stbd_pct == pytest.approx(-36.0)
    assert state.no_gps_surge_m_s == pytest.approx(1.2)  # the surge when the failsafe began, kept
    # 2.0 m/s: capped at brake_max_pct, 40 %
    _, out = autopilot_step(AutopilotState(), inputs(gps_age_s=3.0, surge_m_s=2.0), MISSION, PARAMS)
    assert out.n0_pct == pytest.approx(-40.0)
    # already astern, or slow (0.15 m/s): neutral
    for kw in (dict(surge_m_s=-0.3), dict(surge_m_s=0.15)):
        _, out = autopilot_step(AutopilotState(), inputs(gps_age_s=3.0, **kw), MISSION, PARAMS)
        assert out.mode == "no-gps" and (out.thrust.port_pct, out.thrust.stbd_pct) == (0.0, 0.0), kw
    # at most the time to stop from the surge at the start, 1.2 / brake_decel 0.7 = 1.71 s: a surge
    # that stays 1.2 m/s (an estimate gone stale) brakes 1.7 s into the failsafe, no longer at 1.8 s
    _, out = autopilot_step(state, inputs(t_s=10.7, gps_age_s=3.7, surge_m_s=1.2), MISSION, PARAMS)
    assert out.n0_pct == pytest.approx(-36.0)
    _, out = autopilot_step(state, inputs(t_s=10.8, gps_age_s=3.8, surge_m_s=1.2), MISSION, PARAMS)
    assert (out.thrust.port_pct, out.thrust.stbd_pct) == (0.0, 0.0)
    # and at most brake_max_s (4 s): from 3.5 m/s the time to stop would be 5 s
    fast = AutopilotState(no_gps_surge_m_s=3.5)
    _, out = autopilot_step(fast, inputs(gps_age_s=5.9, surge_m_s=0.9), MISSION, PARAMS)
    assert out.n0_pct == pytest.approx(-27.0)
    _, out = autopilot_step(fast, inputs(gps_age_s=6.1, surge_m_s=0.9), MISSION, PARAMS)
    assert out.n0_pct == 0.0
    # never had a fix: nothing to brake on
    _, out = autopilot_step(AutopilotState(), inputs(north_m=None, gps_age_s=None, surge_m_s=1.2), MISSION, PARAMS)
    assert (out.thrust.port_pct, out.thrust.stbd_pct) == (0.0, 0.0)
    # the fix back: the onset is forgotten
    state, _ = autopilot_step(state, inputs(t_s=11.0), MISSION, PARAMS)
    assert state.no_gps_surge_m_s is None


def test_arrival_completes_and_stops():
    state, out = autopilot_step(AutopilotState(), inputs(north_m=0.5, east_m=28.5), MISSION, PARAMS)
    assert out.arrived_at == 0 and out.mode == "done" and out.thrust.port_pct == 0.0
    _, out = autopilot_step(state, inputs(t_s=11.0, north_m=0.0, east_m=0.0), MISSION, PARAMS)
    assert out.mode == "done"


def test_pid_time_comes_from_the_inputs():
    state, _ = autopilot_step(AutopilotState(), inputs(heading_deg=80.0, t_s=5.0), MISSION, PARAMS)
    state, out = autopilot_step(state, inputs(heading_deg=80.0, t_s=5.5), MISSION, PARAMS)
    assert out.pid.i_pct == pytest.approx(0.01 * 10.0 * 0.5)


# --- the 'ours' planner ------------------------------------------------------------------------------

def test_usable_interval_moves_edges_in_by_the_hull():
    zone = SafetyZone(0.0, 90.0, 2.0, 1.0, 2.0, 1.0)
    lo, hi = usable_interval(zone, 0.5, 5.0)
    assert lo == pytest.approx(math.degrees(math.asin(0.25)))  # 14.48°
    assert hi == pytest.approx(90.0 - 30.0)  # asin(0.5) = 30°


def test_gap_too_narrow_for_the_hull_is_no_zone():
    a, r = circle()
    r[300:355] = 2.0
    r[5:60] = 2.0  # a 10° gap ahead at 2 m: 0.35 m wide, the hull needs 0.94 m
    paper = plan_scan(a, r, ObstacleParams(), ZoneParams(planner="paper"))
    ours = plan_scan(a, r, ObstacleParams(), ZoneParams(planner="ours"), goal_ccw_deg=0.0)
    ahead = [z for z in ours.zones if z.start_ccw_deg % 360 == 354.0]
    assert ahead, "the gap is a zone of the paper's method"
    assert ours.chosen_zone != ours.zones.index(ahead[0])
    assert paper.chosen_zone is not None


def test_ours_steers_at_the_goal_when_its_corridor_is_free():
    a, r = circle()
    r[20:41] = 3.0
    r[100:301] = 4.0  # zones 40..100 (60°) and 300..380 (80°, the widest)
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(planner="ours"), goal_ccw_deg=70.0)
    assert plan.zones[plan.chosen_zone].start_ccw_deg == 40.0  # not the widest: the goal's
    assert plan.desired_ccw_deg == pytest.approx(70.0)  # the goal itself, not a grid heading
    assert plan.level == ZoneParams().margin_levels - 1
    paper = plan_scan(a, r, ObstacleParams(), ZoneParams(planner="paper"), goal_ccw_deg=70.0)
    assert paper.zones[paper.chosen_zone].start_ccw_deg == 300.0  # the paper: the widest


def test_hysteresis_keeps_the_previous_side_of_a_buoy():
    a, r = circle()
    r[356:] = 3.0
    r[:5] = 3.0  # a buoy dead ahead (-4..4°), the goal behind it: left and right cost the same
    left = plan_scan(a, r, ObstacleParams(), ZoneParams(), goal_ccw_deg=0.0, prefer_ccw_deg=20.0)
    right = plan_scan(a, r, ObstacleParams(), ZoneParams(), goal_ccw_deg=0.0, prefer_ccw_deg=-20.0)
    assert left.desired_ccw_deg > 0.0 > right.desired_ccw_deg
    assert left.desired_ccw_deg == pytest.approx(-right.desired_ccw_deg)


def test_dropouts_inside_a_wall_are_filled():
    a, r = circle()
    r[60:120] = 2.0
    r[90] = np.nan  # one lost beam
    assert len(recognise_obstacles(a, r).obstacles) == 1
    paper = recognise_obstacles(a, r, ObstacleParams(fill_gap_beams=0))
    assert len(paper.obstacles) == 2
    zones = plan_scan(a, r, ObstacleParams(fill_gap_beams=0), ZoneParams(planner="paper")).zones
    assert any(z.width_deg == 2.0 for z in zones)  # the paper's method sees a 2° "zone" in the wall
    r[88:93] = np.nan  # five lost beams: a real gap, not filled
    assert len(recognise_obstacles(a, r).obstacles) == 2


def test_corridor_clearance_ignores_walls_alongside():
    a, r = circle()
    th = np.radians(a)
    side = (a > 20) & (a < 160)
    r[side] = 1.2 / np.sin(th[side])  # a wall 1.2 m to port, parallel to the course
    rec = recognise_obstacles(a, r)
    assert corridor_clearance_m(rec, 0.47) is None
    r[357:] = 2.5
    r[:4] = 2.5  # and a buoy 2.5 m ahead
    assert corridor_clearance_m(recognise_obstacles(a, r), 0.47) == pytest.approx(2.5 * math.cos(math.radians(3.0)), abs=0.01)


def test_obstacle_distance_sectors_clockwise_from_the_bow():
    a, r = circle()
    r[0] = 2.0  # dead ahead
    r[270] = 1.0  # 270° CCW = 90° clockwise: starboard
    r[90] = 3.0  # port
    r[357] = 1.5  # 3° to starboard: sector 1
    od = obstacle_distance_sectors(a, r, 0.2, 12.0)
    assert len(od.distances_cm) == 72 and od.increment_deg == 5.0 and od.angle_offset_deg == 0.0
    assert od.distances_cm[0] == 200 and od.distances_cm[1] == 150
    assert od.distances_cm[18] == 100 and od.distances_cm[54] == 300
    assert od.distances_cm[36] == 1201  # nothing there: max_distance + 1, never 0 or 65535


@pytest.mark.parametrize(("reset_age_s", "arrives"), [(None, True), (2.0, False), (9.9, False), (10.0, True)])
def test_no_arrival_on_a_position_just_reset_to_a_refused_gps(reset_age_s, arrives):
    # The boat's estimate is 1 m from the waypoint.  Had the filter just jumped there (a GPS
    # it refused for gps_reset_s, taken at last), the jump may be the receiver's: the boat
    # steers on it, but no waypoint counts as reached for autopilot.reset_no_arrival_s.
    mission = Mission.from_points([(0.0, 1.0), (20.0, 1.0)])
    state, out = autopilot_step(AutopilotState(), inputs(position_reset_age_s=reset_age_s), mission, PARAMS)
    assert (out.arrived_at == 0) is arrives
    assert state.progress.index == (1 if arrives else 0)
    if not arrives:
        assert out.desired_heading_deg == pytest.approx(90.0)  # still steering for it


def test_no_arrival_while_the_filter_refuses_the_gps():
    # After a jump the filter took, the GPS comes back to the truth: the filter refuses it
    # for gps_reset_s and its position is the jump's.  No waypoint counts meanwhile, however
    # long ago the reset was; the next accepted fix ends it.
    mission = Mission.from_points([(0.0, 1.0), (20.0, 1.0)])
    _, out = autopilot_step(AutopilotState(), inputs(position_reset_age_s=30.0, gps_rejecting=True), mission, PARAMS)
    assert out.arrived_at is None
    state, out = autopilot_step(AutopilotState(), inputs(position_reset_age_s=30.0), mission, PARAMS)
    assert out.arrived_at == 0 and state.progress.index == 1


def test_too_near_to_turn_in_place_it_backs_off_first():
    # Heading north, the goal east: a 90 deg turn.  A post 0.7 m dead ahead (two beams) is
    # inside the hull's swing radius, 0.5 x hypot(1.2, 0.64) = 0.68 m, plus the 0.1 m
    # margin: a pivot would sweep the bow into it, so the boat backs off astern, not turning.
    assert 0.5 * math.hypot(PARAMS.boat.length_m, PARAMS.boat.width_m) + PARAMS.autopilot.swing_margin_m \
        == pytest.approx(0.78, abs=0.005)
    a, r = circle()
    r[0:2] = 0.7
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=0.0, scan=(a, r)), MISSION, PARAMS)
    assert out.mode == "back-out" and out.n0_pct == PARAMS.autopilot.back_out_pct and out.n_pct == 0.0
    assert out.thrust.port_pct == out.thrust.stbd_pct < 0.0
    # 0.9 m ahead: room to turn
    r[0:2] = 0.9
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=0.0, scan=(a, r)), MISSION, PARAMS)
    assert out.mode != "back-out" and out.n_pct != 0.0
    # near ahead but something 1 m astern too: no backing into it
    r[0:2] = 0.7
    r[179:181] = 1.0
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=0.0, scan=(a, r)), MISSION, PARAMS)
    assert out.mode != "back-out"
    # nearly aligned (the goal 10 deg off): no turn to speak of, no backing off
    r[179:181] = np.nan
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=80.0, scan=(a, r)), MISSION, PARAMS)
    assert out.mode != "back-out"
    # the paper's planner has no such rule
    _, out = autopilot_step(AutopilotState(), inputs(heading_deg=0.0, scan=(a, r)), MISSION, with_planner(PARAMS, "paper"))
    assert out.mode != "back-out"
