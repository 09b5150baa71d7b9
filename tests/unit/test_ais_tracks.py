"""AIS tracks, their fusion with the LiDAR's and the collision warning
(companion/perception/ais_tracks.py), the AIS_VESSEL decoder and the ``[ais]`` parameters.

Expected numbers are worked out by hand in the comments next to them.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.autopilot import AutopilotInputs, AutopilotState, autopilot_step
from companion.io.mavlink_codec import decode_ais_vessel
from companion.io.params import load_params
from companion.param_schema import ParamError
from companion.params import CompanionParams
from companion.perception.ais_tracks import (
    AisParams,
    AisPlan,
    AisReport,
    AisTrackSet,
    ContactTable,
    ais_moving_tracks,
    contacts_step,
    cpa,
    fused_lidar_ids,
    most_dangerous,
    update_contacts,
    without_fused,
)
from companion.perception.tracking import Track, TrackingParams, TrackSet
from companion.planning.guidance import Mission, Waypoint

P = AisParams()


def report(mmsi: int, t_s: float, n: float, e: float, vn: float | None = 0.0, ve: float | None = 0.0,
           **kw: object) -> AisReport:
    return AisReport(mmsi, t_s, n, e, vn, ve, **kw)  # type: ignore[arg-type]


def lidar(track_id: int, t_s: float, n: float, e: float, vn: float = 0.0, ve: float = 0.0, hits: int = 20,
          radius_m: float = 0.5) -> Track:
    return Track(track_id, t_s, n, e, vn, ve, (0.04, 0.0, 0.01), (0.04, 0.0, 0.01), radius_m, hits, n, e)


# --------------------------------------------------------------------------------------
# AIS tracks
# --------------------------------------------------------------------------------------

def test_a_report_starts_a_track_that_dead_reckons() -> None:
    ais = AisTrackSet().update(report(1, 10.0, 50.0, 0.0, -1.0, 0.5, length_m=3.0, beam_m=1.2, name="BRAVO"))
    (tr,) = ais.tracks
    assert (tr.mmsi, tr.reports, tr.name) == (1, 1, "BRAVO")
    assert tr.position_at(14.0) == pytest.approx((46.0, 2.0))  # 4 s at (-1, 0.5) m/s
    assert tr.position_at(8.0) == pytest.approx((50.0, 0.0))  # never backwards
    assert tr.radius_m == pytest.approx(0.5 * math.hypot(3.0, 1.2))


def test_newer_reports_replace_older_ones_are_ignored() -> None:
    ais = AisTrackSet().update(report(1, 10.0, 50.0, 0.0, name="BRAVO"))
    ais = ais.update(report(1, 12.0, 48.0, 0.0))
    (tr,) = ais.tracks
    assert (tr.t_s, tr.north_m, tr.reports, tr.first_t_s, tr.name) == (12.0, 48.0, 2, 10.0, "BRAVO")
    assert ais.update(report(1, 11.0, 0.0, 0.0)) is ais  # an older report (a delayed relay)
    # no velocity in the report: taken as 0; no size: a small craft of 2 m
    (tr,) = AisTrackSet().update(report(2, 0.0, 1.0, 1.0, None, None)).tracks
    assert (tr.vel_north_m_s, tr.vel_east_m_s, tr.length_m) == (0.0, 0.0, 2.0)


def test_tracks_not_heard_from_expire() -> None:
    ais = AisTrackSet().update(report(1, 0.0, 0.0, 0.0)).update(report(2, 20.0, 0.0, 0.0))
    assert [t.mmsi for t in ais.expire(30.0, P).tracks] == [1, 2]  # 30 s: the timeout, still kept
    assert [t.mmsi for t in ais.expire(30.5, P).tracks] == [2]
    assert ais.expire(30.0, P) is ais


# --------------------------------------------------------------------------------------
# Contacts: numbering and fusion
# --------------------------------------------------------------------------------------

def test_ais_contact_then_lidar_sees_it_one_number() -> None:
    ais = AisTrackSet().update(report(440000001, 10.0, 8.0, 10.0, 0.0, -0.6, length_m=2.0, beam_m=1.0))
    table, new = update_contacts(ContactTable(), 10.0, (), ais, 10, P)
    assert [(c.contact_id, c.source, c.mmsi) for c in new] == [(1, "ais", 440000001)]
    # A LiDAR track of 9 hits is not a contact yet
    table, new = update_contacts(table, 12.0, (lidar(7, 12.0, 8.2, 8.9, hits=9),), ais, 10, P)
    assert new == () and [c.source for c in table.contacts] == ["ais"]
    # At 10 hits, 0.22 m from where AIS puts the vessel at 12 s (8.0, 8.8): fused, still number 1;
    # position from the LiDAR, velocity from AIS
    table, new = update_contacts(table, 12.0, (lidar(7, 12.0, 8.2, 8.9, 0.1, -0.3, hits=10),), ais, 10, P)
    assert new == ()
    (c,) = table.contacts
    assert (c.contact_id, c.source, c.lidar_id, c.mmsi) == (1, "fused", 7, 440000001)
    assert (c.north_m, c.east_m, c.vel_north_m_s, c.vel_east_m_s) == pytest.approx((8.2, 8.9, 0.0, -0.6))
    assert c.confirmed_t_s == 10.0
    # A second LiDAR track of the same hull (its outline from a new side) joins the contact
    table, new = update_contacts(table, 12.1, (lidar(7, 12.1, 8.2, 8.9), lidar(8, 12.1, 8.0, 8.0)), ais, 10, P)
    assert new == () and len(table.contacts) == 1
    # the first LiDAR track lost: the second is now paired, the number stays
    table, new = update_contacts(table, 12.2, (lidar(8, 12.2, 8.0, 8.0),), ais, 10, P)
    assert [(c.contact_id, c.lidar_id) for c in table.contacts] == [(1, 8)] and new == ()
    # the LiDAR loses it altogether: an AIS contact again, number 1
    table, new = update_contacts(table, 13.0, (), ais, 10, P)
    assert [(c.contact_id, c.source) for c in table.contacts] == [(1, "ais")] and new == ()


def test_lidar_contact_first_keeps_its_number_when_ais_joins() -> None:
    table, new = update_contacts(ContactTable(), 5.0, (lidar(3, 5.0, 4.0, 0.0),), AisTrackSet(), 10, P)
    assert [(c.contact_id, c.source) for c in new] == [(1, "lidar")]
    ais = AisTrackSet().update(report(9, 6.0, 5.0, 1.0))  # 1.41 m from the LiDAR track: within 3 m
    table, new = update_contacts(table, 6.0, (lidar(3, 6.0, 4.0, 0.0),), ais, 10, P)
    assert new == () and [(c.contact_id, c.source, c.mmsi) for c in table.contacts] == [(1, "fused", 9)]


def test_far_apart_tracks_are_two_contacts() -> None:
    ais = AisTrackSet().update(report(9, 6.0, 40.0, 0.0))
    table, new = update_contacts(ContactTable(), 6.0, (lidar(3, 6.0, 4.0, 0.0),), ais, 10, P)
    assert sorted((c.contact_id, c.source) for c in new) == [(1, "ais"), (2, "lidar")]
    # they come together later: one contact, the number of the one confirmed first (both at 6 s: the lower)
    ais = ais.update(report(9, 7.0, 4.5, 0.0))
    table, new = update_contacts(table, 7.0, (lidar(3, 7.0, 4.0, 0.0),), ais, 10, P)
    assert new == () and [(c.contact_id, c.source) for c in table.contacts] == [(1, "fused")]
    assert table.next_id == 3


def test_a_gone_lidar_track_frees_its_number_and_a_new_one_gets_the_next() -> None:
    table, _ = update_contacts(ContactTable(), 1.0, (lidar(1, 1.0, 5.0, 0.0),), AisTrackSet(), 10, P)
    table, _ = update_contacts(table, 3.0, (), AisTrackSet(), 10, P)
    assert table.contacts == ()
    table, new = update_contacts(table, 4.0, (lidar(2, 4.0, 5.0, 0.0),), AisTrackSet(), 10, P)
    assert [c.contact_id for c in new] == [2]


# --------------------------------------------------------------------------------------
# Closest point of approach
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("rel, vel, t_s, d_m", [
    ((10.0, 0.0), (-1.0, 0.0), 10.0, 0.0),  # head-on at 1 m/s from 10 m
    ((10.0, 3.0), (-1.0, 0.0), 10.0, 3.0),  # passes 3 m abeam
    ((10.0, 0.0), (1.0, 0.0), 0.0, 10.0),  # drawing apart: closest now
    ((3.0, 4.0), (0.0, 0.0), 0.0, 5.0),  # no relative motion
    ((0.0, 10.0), (1.0, -1.0), 5.0, math.sqrt(50.0)),  # r.v = -10, |v|^2 = 2: t = 5, at (5, 5)
])
def test_cpa_by_hand(rel: tuple[float, float], vel: tuple[float, float], t_s: float, d_m: float) -> None:
    assert cpa(*rel, *vel) == pytest.approx((t_s, d_m))


def test_most_dangerous_is_the_soonest_close_approach() -> None:
    ais = (AisTrackSet().update(report(1, 0.0, 45.0, 0.0, -1.0, 0.0))  # head-on: t = 45 s, d = 0
           .update(report(2, 0.0, 8.0, 10.0, 0.0, -0.6))  # crosses 8 m ahead: d = 8 m
           .update(report(3, 0.0, 20.0, 1.0, -1.0, 0.0)))  # t = 20 s, d = 1 m
    table, _ = update_contacts(ContactTable(), 0.0, (), ais, 10, P)
    threat = most_dangerous(table.contacts, 0.0, 0.0, 0.0, 0.0, P)
    assert threat is not None and threat.contact.mmsi == 3
    assert (threat.tcpa_s, threat.dcpa_m, threat.high) == pytest.approx((20.0, 1.0, True))
    # the boat going north at 1 m/s meets the head-on one in 22.5 s (closing at 2 m/s), the third in 10 s
    threat = most_dangerous(table.contacts, 0.0, 0.0, 1.0, 0.0, P)
    assert threat is not None and threat.contact.mmsi == 3 and threat.tcpa_s == pytest.approx(10.0)
    # nothing within the horizon of 60 s: no threat
    far = update_contacts(ContactTable(), 0.0, (), AisTrackSet().update(report(1, 0.0, 90.0, 0.0, -1.0, 0.0)),
                          10, P)[0]
    assert most_dangerous(far.contacts, 0.0, 0.0, 0.0, 0.0, P) is None


# --------------------------------------------------------------------------------------
# The planner's input
# --------------------------------------------------------------------------------------

def test_ais_only_contacts_become_tracks_for_the_planner() -> None:
    ais = AisTrackSet().update(report(1, 0.0, 20.0, 0.0, -1.0, 0.0, length_m=3.0, beam_m=1.2)) \
        .update(report(2, 0.0, 4.0, 0.0))
    table, _ = update_contacts(ContactTable(), 2.0, (lidar(5, 2.0, 4.2, 0.0),), ais, 10, P)
    # the first is heard only: its AIS track dead-reckoned to t = 2 s
    first, fused = ais_moving_tracks(table, ais, 2.0)
    assert (first.north_m, first.east_m, first.vel_north_m_s, first.t_s) == pytest.approx((18.0, 0.0, -1.0, 2.0))
    assert first.radius_m == pytest.approx(0.5 * math.hypot(3.0, 1.2))
    # the second is fused with LiDAR track 5: the LiDAR's position, AIS's velocity (0)
    assert (fused.north_m, fused.east_m, fused.vel_north_m_s) == pytest.approx((4.2, 0.0, 0.0))
    # ... and stands for that track: the planner drops track 5, keeps one 5 m off
    other = lidar(6, 2.0, 9.2, 0.0)
    assert fused_lidar_ids(table) == {5}
    assert without_fused((lidar(5, 2.0, 4.2, 0.0), other), fused_lidar_ids(table)) == (other,)
    assert without_fused((other,), frozenset()) == (other,)


def test_the_planner_drops_the_lidar_tracks_the_table_fused_and_no_others() -> None:
    # AIS vessel 2 at 4 m; LiDAR track 5 at 4.2 m (its pair), 7 at 6.5 m (2.5 m off, inside the
    # 3 m gate: the same hull seen as a second cluster), 6 at 9.2 m (another object)
    ais = AisTrackSet().update(report(2, 0.0, 4.0, 0.0))
    tracks = (lidar(5, 2.0, 4.2, 0.0), lidar(7, 2.0, 6.5, 0.0), lidar(6, 2.0, 9.2, 0.0))
    table, _ = update_contacts(ContactTable(), 2.0, tracks, ais, 10, P)
    assert fused_lidar_ids(table) == {5, 7}
    assert [tr.track_id for tr in without_fused(tracks, fused_lidar_ids(table))] == [6]
    # a LiDAR-only contact is no AIS vessel: nothing dropped without AIS
    table, _ = update_contacts(ContactTable(), 2.0, tracks, AisTrackSet(), 10, P)
    assert len(table.contacts) == 3 and fused_lidar_ids(table) == frozenset()
    # the step's share for the planner carries both, and none when the AIS tracks are not planned
    _, _, plan, _ = contacts_step(ContactTable(), ais, 2.0, TrackSet(tracks), TrackingParams(min_hits=10), P)
    assert plan.lidar_ids == {5, 7} and [tr.track_id for tr in plan.tracks] == [-1]
    _, _, plan, _ = contacts_step(ContactTable(), ais, 2.0, TrackSet(tracks), TrackingParams(min_hits=10),
                                  replace(P, plan=False))
    assert plan == AisPlan()


def test_autopilot_sweeps_an_ais_vessel_coming_head_on() -> None:
    # An empty 360-beam scan; a vessel heard on AIS 14 m ahead coming at 1 m/s: its predicted
    # path joins the scan, so the planner sees something ahead and counts one moving obstacle.
    params = CompanionParams()
    angles = np.arange(360.0)
    scan = (angles, np.full(360, np.nan))
    mission = Mission(waypoints=(Waypoint(40.0, 0.0),))
    base = AutopilotInputs(t_s=10.0, north_m=0.0, east_m=0.0, heading_deg=0.0, scan=scan, lidar_age_s=0.0,
                           gps_age_s=0.0, speed_m_s=1.0)
    _, out0 = autopilot_step(AutopilotState(), base, mission, params)
    assert out0.moving_obstacles == 0 and out0.nearest_obstacle_m is None
    ais = AisTrackSet().update(report(1, 10.0, 14.0, 0.0, -1.0, 0.0, length_m=2.0, beam_m=1.0))
    table, _ = update_contacts(ContactTable(), 10.0, (), ais, 10, P)
    inputs = AutopilotInputs(**{**{f: getattr(base, f) for f in base.__dataclass_fields__},
                                "ais_tracks": ais_moving_tracks(table, ais, 10.0)})
    _, out = autopilot_step(AutopilotState(), inputs, mission, params)
    assert out.moving_obstacles == 1
    assert out.nearest_obstacle_m is not None and out.nearest_obstacle_m < 12.0


# --------------------------------------------------------------------------------------
# AIS_VESSEL decoding and the parameters
# --------------------------------------------------------------------------------------

def _ais_msg(**kw: object):
    f = {"MMSI": 440000001, "lat": 351350719, "lon": 1291451033, "COG": 27000, "heading": 27000, "velocity": 60,
         "turn_rate": -128, "navigational_status": 0, "type": 37, "dimension_bow": 1, "dimension_stern": 1,
         "dimension_port": 1, "dimension_starboard": 1, "callsign": b"DSAA1", "name": b"ALPHA", "tslc": 3,
         "flags": 6215} | kw
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.parse_char(mav.ais_vessel_encode(**f).pack(mav))


def test_decode_ais_vessel() -> None:
    s = decode_ais_vessel(_ais_msg())
    assert s is not None
    assert (s.mmsi, s.lat_deg, s.lon_deg) == (440000001, pytest.approx(35.1350719), pytest.approx(129.1451033))
    assert (s.cog_deg, s.sog_m_s, s.heading_deg, s.length_m, s.beam_m) == (270.0, 0.6, 270.0, 2.0, 2.0)
    assert (s.name, s.callsign, s.age_s) == ("ALPHA", "DSAA1", 3.0)
    # flags say COG and velocity are not valid; heading 36000 unknown; no dimensions
    s = decode_ais_vessel(_ais_msg(flags=1, heading=36000))
    assert s is not None and (s.cog_deg, s.sog_m_s, s.heading_deg, s.length_m, s.name) == (None, None, None, None, "")
    assert decode_ais_vessel(_ais_msg(lat=0, lon=0)) is None
    assert decode_ais_vessel(_ais_msg(MMSI=0)) is None
    assert decode_ais_vessel(_ais_msg(lat=950000000)) is None


def test_ais_parameters_load_and_bad_ones_name_the_line(tmp_path: Path) -> None:
    assert load_params().ais == AisParams()
    path = tmp_path / "p.toml"
    path.write_text("[ais]\ntimeout_s = 10.0\nfuse_gate_m = 0.0\n", encoding="utf-8")
    with pytest.raises(ParamError) as err:
        load_params(path)
    assert (err.value.line, err.value.name) == (3, "ais.fuse_gate_m") and "outside [0.1, 50.0]" in err.value.reason
    path.write_text("[ais]\ntimeout_s = 10.0\n", encoding="utf-8")
    assert load_params(path).ais.timeout_s == 10.0
    with pytest.raises(ParamError, match="timeout_s"):
        AisParams(timeout_s=0.0)


def test_a_vessel_heard_on_ais_is_swept_only_its_near_path() -> None:
    # A 2 m vessel heard on AIS 8 m ahead and 10 m to starboard, going west at 1 m/s: it
    # crosses the bow line 10 s from now, 8 m ahead.  The rules of the road give way to it
    # from afar; the hull planner sweeps its path only [colregs] vessel_sweep_s ahead: at
    # 5 s it stops 5 m short of the bow line and the way ahead is free, at 10 s or more the
    # path crosses the bow and the way ahead is blocked about 6 m out (8 m less the hull
    # and the margins).
    params = CompanionParams()
    ais = AisTrackSet().update(report(1, 10.0, 8.0, 10.0, 0.0, -1.0, length_m=2.0, beam_m=1.0))
    table, _ = update_contacts(ContactTable(), 10.0, (), ais, 10, P)
    inputs = AutopilotInputs(t_s=10.0, north_m=0.0, east_m=0.0, heading_deg=0.0,
                             scan=(np.arange(360.0), np.full(360, np.nan)), lidar_age_s=0.0, gps_age_s=0.0,
                             speed_m_s=1.0, ais_tracks=ais_moving_tracks(table, ais, 10.0))
    mission = Mission(waypoints=(Waypoint(40.0, 0.0),))
    ahead = {}
    for sweep_s in (5.0, 10.0, 30.0):
        p = replace(params, colregs=replace(params.colregs, vessel_sweep_s=sweep_s))
        _, out = autopilot_step(AutopilotState(), inputs, mission, p)
        assert [e.mode for e in out.encounters] == ["give-way"] and out.moving_obstacles == 1
        ahead[sweep_s] = out.plan.ahead_free_m if out.plan is not None else math.nan
    assert ahead[5.0] is None
    assert ahead[10.0] == ahead[30.0] == pytest.approx(6.0, abs=0.3)
    assert params.colregs.vessel_sweep_s == 10.0
