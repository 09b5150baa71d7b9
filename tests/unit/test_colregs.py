"""The rules of the road: CPA/TCPA, the encounters, their hysteresis, the planner's choices,
the autopilot without targets, the parameters, the STATUSTEXTs and the Imazu table."""
import math
from dataclasses import replace

import numpy as np
import pytest

from companion.autopilot import AutopilotInputs, AutopilotState, autopilot_step
from companion.io.params import load_params
from companion.param_schema import ParamError
from companion.io.telemetry import encounter_texts
from companion.planning.colregs import (ColregsParams, ColregsState, Encounter, Target, classify,
                                        colregs_step, cpa_tcpa, merge_targets, relative_bearing_deg, safe_distance_m)
from companion.planning.guidance import Mission

P = ColregsParams()
OWN_L = 1.2


def ship(n, e, course_deg, speed=1.0, i=1, source="ais"):
    c = math.radians(course_deg)
    return Target(n, e, speed * math.cos(c), speed * math.sin(c), 1.5, 0.6, source, i)


# -- CPA / TCPA, worked by hand ------------------------------------------------------------

@pytest.mark.parametrize("p, v, expected", [
    ((100.0, 0.0), (-2.0, 0.0), (0.0, 50.0)),  # head-on, closing at 2 m/s from 100 m
    ((100.0, 10.0), (-2.0, 0.0), (10.0, 50.0)),  # the same, 10 m to starboard
    ((20.0, 24.0), (-1.0, -1.0), (2.0 * math.sqrt(2.0), 22.0)),  # tcpa = 44/2; at it (-2, 2)
    ((10.0, 0.0), (1.0, 0.0), (10.0, 0.0)),  # opening: the range now, no TCPA
    ((3.0, 4.0), (0.0, 0.0), (5.0, 0.0)),  # no relative motion
])
def test_cpa_tcpa_closed_form(p, v, expected):
    assert cpa_tcpa(*p, *v) == pytest.approx(expected)


def test_relative_bearing_runs_clockwise_from_the_bow():
    assert relative_bearing_deg(0.0, 0.0, 90.0, 10.0, 0.0) == pytest.approx(270.0)  # north of a boat heading east
    assert relative_bearing_deg(0.0, 0.0, 0.0, 10.0, 10.0) == pytest.approx(45.0)
    assert relative_bearing_deg(0.0, 0.0, 350.0, 10.0, 0.0) == pytest.approx(10.0)  # across north


# -- encounters (MOOS-IvP's thresholds) ---------------------------------------------------

@pytest.mark.parametrize("target, mode", [
    (ship(30.0, 0.0, 180.0), "head-on"),  # reciprocal courses, dead ahead
    (ship(30.0, 5.0, 180.0), "head-on"),  # both relative bearings 9.5 deg <= 12
    (ship(30.0, 8.0, 180.0), "cpa"),  # 14.9 deg: no longer head-on, and we are on its starboard bow
    (ship(20.0, 20.0, 270.0), "give-way"),  # crossing from starboard at 90 deg (Rule 15)
    (ship(20.0, -20.0, 90.0), "stand-on"),  # crossing from port (Rules 15/17)
    (ship(10.0, 0.0, 0.0, speed=0.5), "overtaking"),  # we come up from its astern (Rule 13)
    (ship(-10.0, 0.0, 0.0, speed=1.5), "overtaken"),  # it comes up from ours
    (ship(30.0, 15.0, 180.0), "none"),  # CPA 15 m: clear
    (ship(-10.0, 0.0, 180.0), "none"),  # opening
    (ship(200.0, 0.0, 180.0), "none"),  # head-on beyond twice the active range
])
def test_classify_hand_worked_geometries(target, mode):
    assert classify(0.0, 0.0, 0.0, 1.0, 0.0, target, OWN_L, P)[0] == mode


def test_classify_gives_cpa_and_tcpa():
    mode, cpa, tcpa = classify(0.0, 0.0, 0.0, 1.0, 0.0, ship(30.0, 5.0, 180.0), OWN_L, P)
    assert (mode, cpa, tcpa) == ("head-on", pytest.approx(5.0), pytest.approx(15.0))
    assert safe_distance_m(OWN_L, ship(0, 0, 0), P) == pytest.approx(0.6 + 0.75 + 8.5)


def step(state, targets, n=0.0, e=0.0, heading=0.0, goal=0.0, t=0.0, params=P):
    return colregs_step(state, tuple(targets), n, e, heading, 1.0, goal, 1.0, t, OWN_L, 2.0, params)


def test_mode_holds_until_the_range_opens_beyond_release():
    state, d = step(ColregsState(), [ship(20.0, 20.0, 270.0)])
    assert d.encounters[0].mode == "give-way" and d.encounters[0].ref_course_deg == 0.0
    # We have turned to 090: on this heading the CPA is 10 m, clear (entry would say "none";
    # p = (10, 14), v = (0, -2): tcpa 7 s), but the target still closes: the mode holds,
    # with its reference course.
    tg = ship(10.0, 14.0, 270.0)
    assert classify(0.0, 0.0, 90.0, 0.0, 1.0, tg, OWN_L, P)[:2] == ("none", pytest.approx(10.0))
    state, d = step(state, [tg], heading=90.0, t=8.0)
    assert d.encounters[0].mode == "give-way" and d.encounters[0].ref_course_deg == 0.0
    # Opening (p·v = 6 > 0) but 10.4 m off, within the release range: still held.
    state, d = step(state, [ship(10.0, -3.0, 270.0)], heading=90.0, t=16.0)
    assert d.encounters[0].mode == "give-way"
    # Opening 15.6 m off, beyond release_range_m (12 m): clear.
    state, d = step(state, [ship(10.0, -12.0, 270.0)], heading=90.0, t=24.0)
    assert d.encounters[0].mode == "none"


def test_a_lost_target_drops_its_encounter():
    state, _ = step(ColregsState(), [ship(20.0, 20.0, 270.0)])
    state, d = step(state, [])
    assert d == type(d)(None, None, ()) and state.encounters == ()


# -- the planner's choices ----------------------------------------------------------------

def test_give_way_turns_starboard_by_at_least_the_minimum():
    _, d = step(ColregsState(), [ship(20.0, 20.0, 270.0)])
    alteration = (d.heading_deg + 180.0) % 360.0 - 180.0
    assert alteration >= P.min_alteration_deg + P.hold_tolerance_deg  # aimed beyond the minimum
    assert alteration < 180.0
    # and the CPA on the new course clears the pass distance, astern of the target
    h = math.radians(d.heading_deg)
    cpa, _ = cpa_tcpa(20.0, 20.0, -1.0 - d.speed_m_s * math.cos(h), -d.speed_m_s * math.sin(h))
    assert cpa >= safe_distance_m(OWN_L, ship(0, 0, 0), P)


def test_head_on_turns_starboard():
    _, d = step(ColregsState(), [ship(40.0, 0.0, 180.0)])
    assert d.encounters[0].mode == "head-on"
    assert 35.0 <= (d.heading_deg + 180.0) % 360.0 - 180.0 < 180.0


def test_stand_on_holds_course_and_speed_until_the_act_threshold():
    # Crossing from port at 90 deg, 39.6 m off, TCPA 28 s (> 25 s): hold.
    state, d = step(ColregsState(), [ship(28.0, -28.0, 90.0)], goal=0.0)
    assert d.encounters[0].mode == "stand-on" and not d.encounters[0].acted
    assert d.heading_deg in (None, 0.0) and d.speed_m_s in (None, 1.0)
    # 6 s later the give-way vessel has not acted: TCPA 22 s <= 25 s and CPA 0: act, never to port.
    state, d = step(state, [ship(28.0, -22.0, 90.0)], n=6.0, t=6.0)
    assert d.encounters[0].acted
    h, s = d.heading_deg, d.speed_m_s
    assert (h not in (None, 0.0)) or s < 1.0
    assert (h - 0.0 + 180.0) % 360.0 - 180.0 >= -P.hold_tolerance_deg


def test_overtaking_passes_clear():
    _, d = step(ColregsState(), [ship(30.0, 0.0, 0.0, speed=0.5)])
    assert d.encounters[0].mode == "overtaking"
    # The boat keeps 000 at 1 m/s while it turns (at 30 deg/s), then goes on the new course.
    turn_s = abs((d.heading_deg + 180.0) % 360.0 - 180.0) / P.turn_rate_deg_s
    p = (30.0 - 0.5 * turn_s, 0.0)
    h = math.radians(d.heading_deg)
    cpa, _ = cpa_tcpa(*p, 0.5 - d.speed_m_s * math.cos(h), -d.speed_m_s * math.sin(h))
    assert cpa >= safe_distance_m(OWN_L, ship(0, 0, 0), P)


def test_close_quarters_asks_for_half_the_range_first_known():
    # A head-on target first known 8 m off (a LiDAR's short range): 9.85 m is out of reach
    # in time; half of 8 m is asked, so the boat turns less than it would to run away.
    _, d = step(ColregsState(), [ship(8.0, 0.0, 180.0)])
    assert d.encounters[0].first_range_m == pytest.approx(8.0)
    alteration = (d.heading_deg + 180.0) % 360.0 - 180.0
    assert 35.0 <= alteration <= 120.0


def test_no_targets_or_no_encounter_changes_nothing():
    assert step(ColregsState(), [])[1].heading_deg is None
    _, d = step(ColregsState(), [ship(30.0, 15.0, 180.0)])  # CPA 15 m
    assert (d.heading_deg, d.speed_m_s) == (None, None) and d.encounters[0].mode == "none"
    _, d = step(ColregsState(), [ship(20.0, 20.0, 270.0)], params=replace(P, enabled=False))
    assert d.heading_deg is None


def test_tracks_as_targets_keeps_lidar_tracks_from_the_vessel_speed():
    from companion.planning.colregs import tracks_as_targets
    from companion.perception.tracking import Track
    cov = (0.01, 0.0, 0.01)
    slow = Track(3, 1.0, 10.0, 0.0, 0.5, 0.0, cov, cov, 0.4, 20)  # 0.5 m/s: a buoy's apparent drift, perhaps
    fast = Track(4, 1.0, 10.0, 5.0, 0.0, -0.8, cov, cov, 0.6, 20)
    assert [(t.key, t.length_m) for t in tracks_as_targets((slow, fast), P)] == [("lidar:4", pytest.approx(1.2))]
    assert [t.key for t in tracks_as_targets((slow, fast), P, "ais", 0.0)] == ["ais:3", "ais:4"]


def test_a_lidar_vessel_already_known_stays_one_down_to_the_keep_speed():
    from companion.planning.colregs import tracks_as_targets
    from companion.perception.tracking import Track
    cov = (0.01, 0.0, 0.01)
    # 0.3 north, 0.4 east: 0.5 m/s, under lidar_min_speed_m_s (0.6) and over lidar_keep_speed_m_s (0.35)
    dipped = Track(3, 1.0, 10.0, 0.0, 0.3, 0.4, cov, cov, 0.4, 50)
    slow = Track(5, 1.0, 10.0, 0.0, 0.3, 0.0, cov, cov, 0.4, 50)  # 0.3 m/s < 0.35
    p = replace(P, lidar_keep_speed_m_s=0.35)
    assert tracks_as_targets((dipped, slow), p) == ()  # not known: no vessels
    known = frozenset({"lidar:3", "lidar:5"})
    assert [t.key for t in tracks_as_targets((dipped, slow), p, known=known)] == ["lidar:3"]
    # the keep speed is at most the vessel speed, and other sources keep their own floor
    assert tracks_as_targets((dipped,), replace(p, lidar_keep_speed_m_s=0.9), known=known) == ()
    assert tracks_as_targets((dipped,), p, "ais", 0.6, known=frozenset({"ais:3"})) == ()


def test_a_lidar_target_is_passed_clear_of_its_velocity_error():
    # A vessel 20 m dead ahead on our course at our speed: no relative motion, CPA 20 m, and
    # nothing to do.  Its speed known only to 0.25 m/s, it may be going 0.75 m/s: closing at
    # 0.25 m/s, CPA 0 in 80 s (within the 90 s horizon).  Held off 0.25 m/s across its course
    # or 1.25 m/s along it, the range opens.  So the boat leaves the course by the least angle
    # whose CPA with the 0.75 m/s ship clears 9.5 m (0.6 + 0.4 + 8.5 for a 0.8 m track):
    # on heading h, v = (0.75 - cos h, -sin h), CPA = 20 sin h / |v|: 6 deg gives 7.9 m,
    # 8 deg 10.0 m (the 0.27 s turn moves the start by 0.07 m); a speed cut to 0.6 would cost 24 deg.
    tg = Target(20.0, 0.0, 1.0, 0.0, 0.8, 0.8, "lidar", 1)
    p = replace(P, lidar_velocity_error_m_s=0.25)
    assert step(ColregsState(), [tg], params=replace(p, lidar_velocity_error_m_s=0.0))[1].heading_deg is None
    assert step(ColregsState(), [tg._replace(source="ais")], params=p)[1].heading_deg is None  # AIS: as reported
    _, d = step(ColregsState(), [tg], params=p)
    assert d.speed_m_s == 1.0 and abs((d.heading_deg + 180.0) % 360.0 - 180.0) == pytest.approx(8.0)
    h = math.radians(d.heading_deg)
    assert cpa_tcpa(20.0, 0.0, 0.75 - math.cos(h), -math.sin(h))[0] == pytest.approx(10.0, abs=0.1)


def test_merge_drops_lidar_tracks_of_ais_vessels():
    ais = (ship(20.0, 20.0, 270.0, i=7),)
    lidar = (ship(21.0, 21.0, 270.0, i=3, source="lidar"), ship(-20.0, 0.0, 0.0, i=4, source="lidar"))
    merged = merge_targets(ais, lidar, P)
    assert [t.key for t in merged] == ["ais:7", "lidar:4"]


# -- the autopilot: targets in, encounters out; none, no change -----------------------------

PARAMS = load_params()
MISSION = Mission.from_points([(60.0, 0.0)])  # 60 m north


def inputs(**kw):
    base = dict(t_s=10.0, north_m=0.0, east_m=0.0, heading_deg=0.0, yaw_rate_deg_s=0.0,
                scan=(np.arange(360) * 1.0, np.full(360, np.nan)), lidar_age_s=0.05, gps_age_s=0.05, speed_m_s=1.0)
    base.update(kw)
    return AutopilotInputs(**base)


def test_autopilot_without_targets_is_unchanged():
    off = replace(PARAMS, colregs=replace(PARAMS.colregs, enabled=False))
    scan = (np.arange(360) * 1.0, np.where(np.abs((np.arange(360) + 180) % 360 - 180 - 20) < 4, 3.0, np.nan))
    for kw in ({}, {"heading_deg": 30.0}, {"scan": scan}):
        _, with_rules = autopilot_step(AutopilotState(), inputs(**kw), MISSION, PARAMS)
        _, without = autopilot_step(AutopilotState(), inputs(**kw), MISSION, off)
        assert with_rules.desired_heading_deg == without.desired_heading_deg
        assert with_rules.thrust == without.thrust and with_rules.encounters == ()


def test_autopilot_gives_way_to_an_ais_target():
    tg = ship(20.0, 20.0, 270.0)
    state, out = autopilot_step(AutopilotState(), inputs(targets=(tg,)), MISSION, PARAMS)
    assert [e.mode for e in out.encounters] == ["give-way"]
    assert 35.0 <= out.desired_heading_deg < 180.0
    assert state.colregs.encounters[0].key == "ais:1"


# -- parameters and telemetry ------------------------------------------------------------

def test_params_file_has_the_section_and_rejects_bad_values(tmp_path):
    assert PARAMS.colregs == ColregsParams()
    bad = tmp_path / "p.toml"
    bad.write_text("[colregs]\ncrossing_limit_deg = 200.0\n")
    with pytest.raises(ParamError, match=r"p\.toml:2: colregs\.crossing_limit_deg: 200\.0 is outside \[0\.0, 179\.0\]"):
        load_params(bad)
    bad.write_text("[colregs]\nspeed_fractions = [0.5, 1.0]\n")
    with pytest.raises(ParamError, match="speed_fractions: must start with 1.0"):
        load_params(bad)
    with pytest.raises(ParamError):
        ColregsParams(headon_rel_bearing_deg=0.0)


def test_encounter_texts_on_mode_changes():
    a = Encounter("ais:3", "give-way", 0.0, 0.0)
    b = Encounter("lidar:2", "stand-on", 0.0, 0.0)
    assert encounter_texts((), (a,)) == ["COLREGs: give-way to ais:3"]
    assert encounter_texts((a,), (a,)) == []
    assert encounter_texts((a,), (replace(a, mode="none"), b)) == ["COLREGs: clear of ais:3",
                                                                  "COLREGs: stand-on for lidar:2"]
    assert encounter_texts((b,), ()) == ["COLREGs: clear of lidar:2"]


def test_a_vessel_first_seen_at_close_quarters_is_turned_from_at_speed():
    # Head-on 8 m ahead at 1 m/s, closing at 1 m/s + our cruise: TCPA 3.2 s at 1.5 m/s, under
    # close_quarters_tcpa_s.
    # The rules send the boat hard to starboard; stopping straight first (what a sharp turn
    # at speed does near a still obstacle) would leave it in the vessel's path, so it turns
    # at once, port thruster ahead of starboard, and keeps way on (n0 not astern).
    tg = ship(8.0, 0.0, 180.0, source="lidar")
    fast = inputs(targets=(tg,), surge_m_s=1.0)
    _, out = autopilot_step(AutopilotState(), fast, MISSION, PARAMS)
    (enc,) = out.encounters
    tcpa_s = 8.0 / (1.0 + PARAMS.safety_zone.cruise_speed_m_s)
    assert (enc.mode, enc.tcpa_s, enc.first_range_m) == ("head-on", pytest.approx(tcpa_s), pytest.approx(8.0))
    assert out.heading_error_deg > PARAMS.autopilot.turn_after_stop_deg
    assert out.thrust.port_pct - out.thrust.stbd_pct > 10.0 and out.n0_pct >= 0.0
    # the same sharp turn for a goal abeam, with no vessel: stop straight, then turn
    abeam = Mission.from_points([(0.0, 30.0)])
    _, still = autopilot_step(AutopilotState(), inputs(surge_m_s=1.0), abeam, PARAMS)
    assert still.encounters == () and still.heading_error_deg > PARAMS.autopilot.turn_after_stop_deg
    assert still.thrust.port_pct == pytest.approx(still.thrust.stbd_pct) and still.n0_pct < 0.0
