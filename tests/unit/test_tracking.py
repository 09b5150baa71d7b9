"""Moving-obstacle tracking: clusters, per-track filters, the shared apparent motion, the sweep."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.frames import ned_to_scan, scan_to_ned
from companion.param_schema import ParamError
from companion.perception.tracking import (
    Clusters,
    Track,
    TrackingParams,
    TrackSet,
    inject_predicted,
    moving_tracks,
    scan_clusters,
    track_step,
)

ANGLES = np.arange(360.0)  # 1° beams, counter-clockwise from the bow


def circle_scan(center_n: float, center_e: float, radius: float, boat_n: float = 0.0, boat_e: float = 0.0,
                heading_deg: float = 0.0, angles: np.ndarray = ANGLES) -> np.ndarray:
    """Exact ranges of a scan that sees one circle (inf where a beam misses it)."""
    bearing = np.radians(heading_deg - angles)  # clockwise from north
    un, ue = np.cos(bearing), np.sin(bearing)
    dn, de = center_n - boat_n, center_e - boat_e
    along = un * dn + ue * de
    miss2 = dn * dn + de * de - along * along
    hit = (along > 0) & (miss2 <= radius * radius)
    r = np.full(angles.size, np.inf)
    r[hit] = along[hit] - np.sqrt(radius * radius - miss2[hit])
    return r


# ----------------------------------------------------------------- frames


def test_scan_to_ned_by_hand() -> None:
    # Facing east (90°): the bow beam (0°) points east, the port beam (90° CCW) north.
    n, e = scan_to_ned(np.array([0.0, 90.0, 270.0]), np.array([2.0, 3.0, 1.0]), 10.0, 20.0, 90.0)
    assert n == pytest.approx([10.0, 13.0, 9.0], abs=1e-12)
    assert e == pytest.approx([22.0, 20.0, 20.0], abs=1e-12)


def test_ned_to_scan_inverts_scan_to_ned() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 360, 50)
    r = rng.uniform(0.5, 12, 50)
    n, e = scan_to_ned(a, r, -3.0, 4.0, 217.0)
    a2, r2 = ned_to_scan(n, e, -3.0, 4.0, 217.0)
    assert r2 == pytest.approx(r, abs=1e-9)
    assert np.abs((a2 - a + 180) % 360 - 180).max() < 1e-9


# ----------------------------------------------------------------- clusters


def test_a_buoy_is_one_cluster_at_its_centre() -> None:
    # A 0.4 m buoy 5 m north-east of a boat heading 30°: seen 15° to port.
    cn, ce = 5 * math.cos(math.radians(45)), 5 * math.sin(math.radians(45))
    r = circle_scan(cn, ce, 0.4, heading_deg=30.0)
    c = scan_clusters(ANGLES, r, 0.0, 0.0, 30.0, 0.15, 12.0)
    assert len(c) == 1
    # One radius beyond the nearest return, along the silhouette's middle: within 5 cm.
    assert math.hypot(c.north_m[0] - cn, c.east_m[0] - ce) < 0.05
    assert c.radius_m[0] == pytest.approx(0.4, abs=0.05)


def test_a_buoy_dead_ahead_across_the_array_ends_is_one_cluster() -> None:
    r = circle_scan(4.0, 0.0, 0.5)  # beams 353..359 and 0..7 hit it
    assert np.isfinite(r[0]) and np.isfinite(r[359])
    c = scan_clusters(ANGLES, r, 0.0, 0.0, 0.0, 0.15, 12.0)
    assert len(c) == 1
    assert c.north_m[0] == pytest.approx(4.0, abs=0.1)
    assert c.east_m[0] == pytest.approx(0.0, abs=0.02)


def test_a_lost_beam_does_not_split_a_buoy() -> None:
    r = circle_scan(3.0, 0.0, 0.5, heading_deg=-20.0)  # to starboard of the bow... at bearing 20° to port
    hit = np.flatnonzero(np.isfinite(r))
    r[hit[len(hit) // 2]] = 0.0  # a dropout in the middle
    c = scan_clusters(ANGLES, r, 0.0, 0.0, -20.0, 0.15, 12.0)
    assert len(c) == 1
    assert not scan_clusters(ANGLES, r, 0.0, 0.0, -20.0, 0.15, 12.0, TrackingParams(bridge_beams=0)).north_m.size == 1


def test_walls_are_not_clusters() -> None:
    # A wall 2 m to port along the whole scan (a line north = ... east = -2 with heading 0).
    a = ANGLES
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(np.radians(a)) > 0.05, 2.0 / np.sin(np.radians(a)), np.inf)
    r[r > 12.0] = np.inf
    assert len(scan_clusters(a, r, 0.0, 0.0, 0.0, 0.15, 12.0)) == 0
    # Seen at a slant beyond 6 m the wall's ranges jump by more than 0.5 m from beam to beam:
    # short pieces, each nearer than the next, none of which stands in front.
    assert np.abs(np.diff(r[np.isfinite(r)])).max() > 0.5


def test_a_buoy_in_front_of_a_wall_is_a_cluster_and_the_wall_is_not() -> None:
    a = ANGLES
    with np.errstate(divide="ignore"):
        wall = np.where(np.cos(np.radians(a)) > 0.05, 8.0 / np.cos(np.radians(a)), np.inf)  # 8 m ahead
    wall[wall > 12.0] = np.inf
    buoy = circle_scan(5.0, 0.0, 0.4)
    c = scan_clusters(a, np.minimum(wall, buoy), 0.0, 0.0, 0.0, 0.15, 12.0)
    assert len(c) == 1 and c.north_m[0] == pytest.approx(5.0, abs=0.1)


def test_no_returns_no_clusters() -> None:
    assert len(scan_clusters(ANGLES, np.full(360, np.nan), 0.0, 0.0, 0.0, 0.15, 12.0)) == 0
    assert len(scan_clusters(ANGLES, np.zeros(360), 0.0, 0.0, 0.0, 0.15, 12.0)) == 0


# ----------------------------------------------------------------- tracks


def _observe(points: list[tuple[float, float]], radius: float = 0.4) -> Clusters:
    return Clusters(np.array([p[0] for p in points]), np.array([p[1] for p in points]), np.full(len(points), radius))


def test_a_crossing_buoy_gets_its_velocity_and_a_static_one_none() -> None:
    rng = np.random.default_rng(0)
    ts = TrackSet()
    for k in range(40):  # 4 s at 10 Hz, 5 cm of noise
        t = 0.1 * k
        moving = (10.0 + rng.normal(0, 0.05), -3.0 + 0.5 * t + rng.normal(0, 0.05))
        static = (6.0 + rng.normal(0, 0.05), 4.0 + rng.normal(0, 0.05))
        ts = track_step(ts, _observe([moving, static]), t)
    assert len(ts.tracks) == 2
    by_east = sorted(ts.tracks, key=lambda tr: tr.east_m)
    mv, st = by_east[0], by_east[1]
    assert mv.hits == 40 and st.hits == 40
    assert mv.vel_east_m_s == pytest.approx(0.5, abs=0.06)
    assert mv.vel_north_m_s == pytest.approx(0.0, abs=0.06)
    assert st.speed_m_s < 0.08
    assert [tr.track_id for tr in moving_tracks(ts)] == [mv.track_id]


def test_tracks_coast_then_drop_and_new_ones_start() -> None:
    p = TrackingParams(max_age_s=1.0)
    ts = track_step(TrackSet(), _observe([(5.0, 0.0)]), 0.0, p)
    assert [tr.track_id for tr in ts.tracks] == [1]
    ts = track_step(ts, _observe([]), 0.9, p)  # unseen for 0.9 s: coasting
    assert len(ts.tracks) == 1 and ts.tracks[0].t_s == 0.0
    ts = track_step(ts, _observe([]), 1.1, p)  # 1.1 s: dropped
    assert ts.tracks == ()
    ts = track_step(ts, _observe([(5.0, 0.0)]), 1.2, p)
    assert [tr.track_id for tr in ts.tracks] == [2]  # ids are not reused


def test_a_cluster_outside_the_gate_starts_a_new_track() -> None:
    ts = track_step(TrackSet(), _observe([(5.0, 0.0)]), 0.0)
    ts = track_step(ts, _observe([(5.0, 1.5)]), 0.1)  # 1.5 m away in 0.1 s: not the same object
    assert sorted(tr.track_id for tr in ts.tracks) == [1, 2]


def test_time_going_back_starts_over() -> None:
    ts = track_step(TrackSet(), _observe([(5.0, 0.0)]), 10.0)
    ts = track_step(ts, _observe([(5.0, 0.0)]), 9.0)
    assert ts.tracks == () and ts.next_id == 2


def _track(tid: int, vn: float, ve: float, hits: int = 20, n: float = 0.0, e: float = 0.0) -> Track:
    return Track(tid, 0.0, n, e, vn, ve, (0.01, 0.0, 0.01), (0.01, 0.0, 0.01), 0.4, hits)


def test_the_motion_all_tracks_share_is_the_boats_own_error() -> None:
    # Four static buoys all appear to drift north at 0.35 m/s (the position estimate wanders
    # south); the fifth also crosses east at 0.6 m/s.
    tracks = TrackSet(tuple(_track(i, 0.35, 0.0) for i in range(1, 5)) + (_track(5, 0.35, 0.6),), 6)
    mv = moving_tracks(tracks)
    assert [tr.track_id for tr in mv] == [5]
    assert (mv[0].vel_north_m_s, mv[0].vel_east_m_s) == pytest.approx((0.0, 0.6))
    # With fewer than three confirmed tracks nothing tells the wander from motion.
    two = TrackSet((_track(1, 0.35, 0.0), _track(2, 0.35, 0.0, hits=3), _track(3, 0.35, 0.6)), 4)
    assert [tr.track_id for tr in moving_tracks(two)] == [1, 3]


def test_unconfirmed_or_uncertain_tracks_are_not_moving() -> None:
    p = TrackingParams(min_hits=10, max_speed_sigma_m_s=0.2)
    young = _track(1, 0.0, 1.0, hits=9)
    unsure = Track(2, 0.0, 0.0, 0.0, 0.0, 1.0, (0.01, 0.0, 0.01), (0.01, 0.0, 0.05), 0.4, 20)  # σ 0.22 m/s east
    assert moving_tracks(TrackSet((young, unsure), 3), p) == ()


# ----------------------------------------------------------------- the sweep


def test_the_predicted_path_blocks_the_beams_it_crosses() -> None:
    # A buoy (ρ 0.4) at (10, -3) crossing east at 0.5 m/s; the boat at the origin heading
    # north at 1 m/s.  d = 10.44 m, so with a horizon of 10 s and a factor of 1.5 the sweep
    # lasts min(10 s, 1.5 · 10.44 / 1) = 10 s: from east -3 to east +2.  At t = 6 s it is
    # dead ahead, 10 m away: the bow beam gets 10 - 0.4 - 0.3 = 9.3 m.
    p = TrackingParams(horizon_s=10.0, horizon_factor=1.5)
    tr = Track(1, 0.0, 10.0, -3.0, 0.0, 0.5, (0.01, 0, 0.01), (0.01, 0, 0.01), 0.4, 20)
    r0 = np.full(360, np.inf)
    r0[180] = 2.0  # a real return astern stays as it is
    r = inject_predicted(ANGLES, r0, (tr,), 0.0, 0.0, 0.0, 0.0, 1.0, 12.0, p)
    assert r0[0] == np.inf  # the input is not changed
    assert r[0] == pytest.approx(9.3, abs=0.05)
    assert r[180] == 2.0
    # east +2 at 10 m is 11.3° to starboard, widened by asin(0.7 / 10.2) = 3.9°: blocked to
    # about 15° to starboard (345° CCW) and not at 20°; to port, east -3 is 16.7° (+3.8°).
    assert np.isfinite(r[346]) and np.isinf(r[340])
    assert np.isfinite(r[19]) and np.isinf(r[23])


def test_a_nearer_real_return_wins_and_no_tracks_change_nothing() -> None:
    tr = Track(1, 0.0, 10.0, 0.0, 0.0, 0.5, (0.01, 0, 0.01), (0.01, 0, 0.01), 0.4, 20)
    r0 = np.full(360, np.inf)
    r0[0] = 4.0
    r = inject_predicted(ANGLES, r0, (tr,), 0.0, 0.0, 0.0, 0.0, 1.0, 12.0)
    assert r[0] == 4.0
    assert inject_predicted(ANGLES, r0, (), 0.0, 0.0, 0.0, 0.0, 1.0, 12.0) is r0


def test_a_coasting_track_is_swept_from_where_it_is_now() -> None:
    # Last seen 2 s ago at (10, -1) going east at 0.5: now at (10, 0), so the sweep starts
    # dead ahead and nothing is added to port beyond its width.
    tr = Track(1, 0.0, 10.0, -1.0, 0.0, 0.5, (0.01, 0, 0.01), (0.01, 0, 0.01), 0.4, 20)
    r = inject_predicted(ANGLES, np.full(360, np.inf), (tr,), 2.0, 0.0, 0.0, 0.0, 1.0, 12.0,
                         TrackingParams(horizon_s=10.0, horizon_factor=1.5))
    assert np.isfinite(r[0]) and np.isfinite(r[3]) and np.isinf(r[6])


def test_the_path_is_swept_to_the_edge_of_range_and_stops_short_of_the_boat() -> None:
    # Defaults: 30 s at most, 10 times the time to get there: a crossing buoy's path runs
    # on beyond the LiDAR's reach (the boat cannot go round its far end and race it), and a
    # buoy coming head-on leaves the last 1.5 m in front of the bow open (the boat must get
    # out of its way, not be boxed in on its path).
    crossing = Track(1, 0.0, 6.0, -2.0, 0.0, 0.5, (0.01, 0, 0.01), (0.01, 0, 0.01), 0.4, 20)
    r = inject_predicted(ANGLES, np.full(360, np.inf), (crossing,), 0.0, 0.0, 0.0, 0.0, 1.0, 12.0)
    ahead, reach = ned_to_scan(np.array([6.0]), np.array([-2.0 + 0.5 * 20.0]), 0.0, 0.0, 0.0)
    assert reach[0] < 12.0 and np.isfinite(r[int(round(ahead[0])) % 360])  # 20 s on: still there
    head_on = Track(2, 0.0, 8.0, 0.0, -1.0, 0.0, (0.01, 0, 0.01), (0.01, 0, 0.01), 0.4, 20)
    r = inject_predicted(ANGLES, np.full(360, np.inf), (head_on,), 0.0, 0.0, 0.0, 0.0, 1.0, 12.0)
    assert r[0] == pytest.approx(1.5, abs=0.26)  # the nearest sample kept: 0.25 s of 1 m/s apart
    assert r[0] > 1.5
    assert np.isinf(r[90]) and np.isinf(r[270])  # nothing abeam: the way out is open


def test_bad_tracking_params_are_refused() -> None:
    with pytest.raises(ParamError, match="gate_m"):
        TrackingParams(gate_m=0.0)
    with pytest.raises(ParamError, match="min_hits"):
        TrackingParams(min_hits=0)
    with pytest.raises(ParamError, match="horizon_s"):
        TrackingParams(horizon_s=-1.0)
    with pytest.raises(ParamError, match="bridge_beams"):
        TrackingParams(bridge_beams=11)


def test_unseen_tracks_are_remembered_as_still_and_put_back() -> None:
    from companion.perception.tracking import inject_remembered, remembered_tracks

    seen_now = _track(1, 0.3, 0.0, hits=5, n=5.0, e=0.0)._replace(t_s=1.0)
    unseen = _track(2, 0.3, 0.0, hits=5, n=5.0, e=0.0)._replace(t_s=0.8)  # last seen 0.2 s ago
    young = _track(3, 0.0, 0.0, hits=2)._replace(t_s=0.8)
    moving = _track(4, 0.0, 0.5, hits=20, n=8.0, e=-1.0)._replace(t_s=0.5)
    tracks = TrackSet((seen_now, unseen, young, moving), 5)
    kept = remembered_tracks(tracks, 1.0, (moving,))
    assert [tr.track_id for tr in kept] == [2, 4]
    assert (kept[0].vel_north_m_s, kept[0].vel_east_m_s) == (0.0, 0.0)  # a still one stays where it was
    assert kept[1].vel_east_m_s == 0.5  # a moving one goes on
    assert remembered_tracks(tracks, 1.0, (), TrackingParams(remember_hits=0)) == ()
    # put back as it was seen: radius 0.4 m, no margin, no sweep: the bow beam at 5 - 0.4 m
    r = inject_remembered(ANGLES, np.full(360, np.inf), kept[:1], 1.0, 0.0, 0.0, 0.0, 12.0)
    assert r[0] == pytest.approx(4.6, abs=1e-9)
    half = math.degrees(math.asin(0.4 / 5.0))  # 4.6°
    assert np.isfinite(r[4]) and np.isinf(r[6]) and np.isfinite(r[356]) and np.isinf(r[354])
    assert half == pytest.approx(4.59, abs=0.01)
