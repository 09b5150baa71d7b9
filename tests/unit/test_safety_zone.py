"""Obstacle recognition (Fig. 7), safety zones (eq. 10), eq. 11 and the mode switch (Fig. 10)."""
import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.param_schema import ParamError
from companion.perception.obstacles import ObstacleParams, ScanError, recognise_obstacles, sort_beams
from companion.planning.mode import select_heading
from companion.planning.reference_loop import plan_scan_loop
from companion.planning.hull_planner import free_headings, grid_levels
from companion.planning.safety_zone import plan_scan
from companion.planning.zones import SafetyZone, ZoneParams, zone_heading_ccw_deg
from tests.numpy_reference import rasterise_free, swept_hull_blocked_deg


def turn_reachable(free_in_place: np.ndarray, overshoot: float = 0.0) -> np.ndarray:
    """Grid headings the hull can turn to where it stands: level 0 of :func:`grid_levels`
    with one level row that is free everywhere."""
    rows = np.vstack((np.ones(free_in_place.size, dtype=bool), free_in_place))
    return grid_levels(rows, 1, overshoot) == 0

RECORDED_LIDAR = Path(__file__).resolve().parents[1] / "data" / "lidar"  # real scans, see its README
PAPER_RULES = ObstacleParams(split_spread_failures=False, fill_gap_beams=0)
PAPER_ZONES = ZoneParams(planner="paper")


def circle(n=360):
    return np.arange(n) * 360.0 / n, np.full(n, np.nan)


# --- recognition (Fig. 7) -------------------------------------------------------------

def test_fig7_left_a_tight_run_is_one_obstacle():
    a, r = circle()
    r[40:50] = [3.0, 3.1, 2.9, 3.0, 3.05, 2.95, 3.0, 3.1, 2.9, 3.0]
    (ob,) = recognise_obstacles(a, r).obstacles
    assert (ob.start_ccw_deg, ob.end_ccw_deg, ob.n_beams) == (40.0, 49.0, 10)
    assert ob.range_m == pytest.approx(3.0)  # d̄
    assert ob.min_range_m == pytest.approx(2.9)


def test_fig7_right_a_run_failing_the_spread_test_is_not_an_obstacle():
    a, r = circle()
    r[100:141] = 3.0 + 0.05 * np.arange(41)  # drifts smoothly from 3 m to 5 m: spread ±1 m > η2
    assert recognise_obstacles(a, r, PAPER_RULES).obstacles == ()
    # Our default cuts it into pieces of < η2 total variation, each a valid obstacle.
    obs = recognise_obstacles(a, r).obstacles
    assert len(obs) == 7
    assert obs[0].start_ccw_deg == 100.0 and obs[-1].end_ccw_deg == 140.0
    for ob in obs:
        seg = r[ob.start_index : ob.end_index + 1]
        assert np.max(np.abs(seg - seg.mean())) <= 0.3


def test_range_jump_ends_a_run():
    a, r = circle()
    r[10:20] = 2.0
    r[20:30] = 4.0  # adjacent, but 2 m further: another object
    obs = recognise_obstacles(a, r).obstacles
    assert [(o.start_ccw_deg, o.end_ccw_deg) for o in obs] == [(10.0, 19.0), (20.0, 29.0)]
    assert [round(o.range_m, 6) for o in obs] == [2.0, 4.0]


@pytest.mark.parametrize("n, eta1_beams", [(360, 2), (1440, 8), (8000, 44)])
def test_eta1_is_an_angle(n, eta1_beams):
    # η1 = 2° means "more than 2 beams" at 1°, "more than 8" at 0.25°, "more than 44" at 0.045°.
    a, r = circle(n)
    rec = recognise_obstacles(a, r)
    assert rec.eta1_beams == eta1_beams
    r[100 : 100 + eta1_beams] = 3.0
    assert recognise_obstacles(a, r).obstacles == ()
    r[100 + eta1_beams] = 3.0
    assert len(recognise_obstacles(a, r).obstacles) == 1


@pytest.mark.parametrize("n", [360, 1440, 8000])
def test_a_buoy_is_seen_the_same_at_any_beam_count(n):
    a, _ = circle(n)
    # A 0.5 m buoy 3 m ahead on the port bow at 30°: half-angle asin(0.25 / 3) = 4.78°.
    half = math.degrees(math.asin(0.25 / 3.0))
    r = np.where(np.abs(a - 30.0) <= half, 3.0 - 0.25 * np.cos(np.radians(a - 30.0) * 3.0 / 0.25), np.nan)
    (ob,) = recognise_obstacles(a, r).obstacles
    assert ob.start_ccw_deg == pytest.approx(30.0 - half, abs=360.0 / n)
    assert ob.end_ccw_deg == pytest.approx(30.0 + half, abs=360.0 / n)


@pytest.mark.parametrize("value", [0.0, np.inf, -np.inf, np.nan, 12.5, 100.0])
def test_no_return_is_free_space_never_an_error(value):
    a, r = circle()
    r[:] = value
    plan = plan_scan(a, r)
    assert plan.obstacles == () and not plan.obstacle_in_range
    assert plan.desired_bearing_deg == 0.0  # the whole circle is free: straight on
    assert len(plan.zones) == 1 and plan.zones[0].width_deg == 360.0


def test_obstacle_straddling_the_array_ends_is_one_obstacle():
    a, r = circle()
    r[355:] = 2.0
    r[:6] = 2.0
    (ob,) = recognise_obstacles(a, r).obstacles
    assert ob.n_beams == 11
    assert (ob.start_ccw_deg, ob.end_ccw_deg) == (355.0, 365.0)
    assert (ob.start_index, ob.end_index) == (355, 5)


def test_straddling_in_a_minus_180_convention():
    a = np.arange(-180.0, 180.0, 1.0)
    r = np.full(a.size, np.nan)
    r[(a >= 175.0) | (a <= -176.0)] = 2.0  # 175..179 and -180..-176: behind the boat
    (ob,) = recognise_obstacles(a, r).obstacles
    assert ob.n_beams == 10 and ob.start_ccw_deg == 175.0 and ob.end_ccw_deg == 184.0


def test_hull_returns_and_masked_sector_are_ignored():
    a, r = circle()
    r[170:191] = 0.10  # the boat's own stern, closer than range_min_m = 0.15
    assert recognise_obstacles(a, r).obstacles == ()
    r[170:191] = 1.0  # a mast behind the scanner, masked
    params = ObstacleParams(mask_sectors_ccw_deg=((165.0, 195.0),))
    assert recognise_obstacles(a, r, params).obstacles == ()
    assert len(recognise_obstacles(a, r).obstacles) == 1
    wrap_mask = ObstacleParams(mask_sectors_ccw_deg=((350.0, 10.0),))
    r2 = np.full(360, np.nan)
    r2[355:] = 1.0
    r2[:6] = 1.0
    assert recognise_obstacles(a, r2, wrap_mask).obstacles == ()


@pytest.mark.parametrize(
    "angles, ranges, match",
    [
        ([0.0, 2.0, 1.0], [1.0, 1.0, 1.0], "ascending"),
        ([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], "ascending"),
        ([0.0, 1.0], [1.0, 1.0], "at least 3"),
        ([0.0, 1.0, 2.0], [1.0, 1.0], "equally long"),
        ([0.0, 180.0, 360.0], [1.0, 1.0, 1.0], "less than 360"),
        ([0.0, np.nan, 2.0], [1.0, 1.0, 1.0], "finite"),
    ],
)
def test_bad_scans_raise(angles, ranges, match):
    with pytest.raises(ScanError, match=match):
        plan_scan(angles, ranges)


def test_bad_params_raise():
    with pytest.raises(ParamError, match=r"ObstacleParams.eta2_m: 0.0 is outside \[0.001, 10.0\]"):
        ObstacleParams(eta2_m=0.0)
    with pytest.raises(ParamError, match="range_max_m: must exceed range_min_m"):
        ObstacleParams(range_min_m=5.0, range_max_m=1.0)
    with pytest.raises(ParamError, match="heading_weighting"):
        ZoneParams(heading_weighting="sideways")  # type: ignore[arg-type]


def test_sort_beams_orders_and_merges_nearest():
    a, r, moved, merged = sort_beams([0.0, 2.0, 1.0, 2.0, 3.0], [1.0, 5.0, 2.0, 4.0, np.nan])
    assert_allclose(a, [0.0, 1.0, 2.0, 3.0])
    assert_allclose(r[:3], [1.0, 2.0, 4.0])
    assert np.isnan(r[3])
    assert (moved, merged) == (2, 1)  # beams 1 and 2 swapped places; one duplicate at 2°


# --- safety zones (eq. 10) and eq. 11 ------------------------------------------------------

def test_eq11_text_intent_and_as_printed_by_hand():
    zone = SafetyZone(0.0, 90.0, 1.0, 9.0)  # SPEC.md's example
    assert zone_heading_ccw_deg(zone, "text") == pytest.approx(81.0)  # leans to the far obstacle
    assert zone_heading_ccw_deg(zone, "printed") == pytest.approx(9.0)  # beside the near one
    assert zone_heading_ccw_deg(SafetyZone(10.0, 50.0, 2.0, 2.0), "text") == pytest.approx(30.0)
    assert zone_heading_ccw_deg(SafetyZone(10.0, 50.0, None, 3.0)) == pytest.approx(30.0)  # unseen edge: midway


def _zone_0_to_90_scan():
    a, r = circle()
    r[340:] = 1.0
    r[0] = 1.0  # obstacle A ends at 0°, 1 m away
    r[90:331] = 9.0  # obstacle B starts at 90°, 9 m away
    return a, r


@pytest.mark.parametrize("weighting, bearing", [("text", -81.0), ("printed", -9.0)])
def test_eq11_variants_from_a_scan(weighting, bearing):
    a, r = _zone_0_to_90_scan()
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(detection_range_m=10.0, heading_weighting=weighting, planner="paper"))
    chosen = plan.zones[plan.chosen_zone]
    assert (chosen.start_ccw_deg % 360.0, chosen.end_ccw_deg % 360.0) == (0.0, 90.0)
    assert (chosen.start_range_m, chosen.end_range_m) == (1.0, 9.0)
    # 81° (or 9°) counter-clockwise from the bow = to port = negative clockwise bearing
    assert plan.desired_bearing_deg == pytest.approx(bearing)
    assert plan.nearest_obstacle_m == 1.0


def test_widest_zone_is_chosen_and_zones_wrap_through_zero():
    a, r = circle()
    r[20:41] = 3.0  # obstacle 20..40
    r[100:301] = 4.0  # obstacle 100..300
    plan = plan_scan(a, r)
    widths = sorted(round(z.width_deg, 6) for z in plan.zones)
    assert widths == [60.0, 80.0]  # 40..100, and 300..380 (through 0°)
    chosen = plan.zones[plan.chosen_zone]
    assert chosen.width_deg == pytest.approx(80.0)
    assert (chosen.start_ccw_deg % 360.0, chosen.end_ccw_deg % 360.0) == (300.0, 20.0)
    # text weighting: (300·4 + 380·3)/7 = 334.29° CCW = 25.71° to starboard
    assert plan.desired_bearing_deg == pytest.approx(360.0 - (300.0 * 4 + 380.0 * 3) / 7.0)


def test_obstacles_beyond_detection_range_do_not_bound_zones():
    a, r = circle()
    r[350:] = 8.0
    r[:11] = 8.0
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(detection_range_m=5.0))
    assert len(plan.obstacles) == 1 and plan.in_range == ()
    assert select_heading(plan, 30.0, 75.0).mode == "waypoint"
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(detection_range_m=10.0))
    assert len(plan.zones) == 1 and plan.desired_bearing_deg == pytest.approx(180.0)


def test_boxed_in_gives_no_zone_and_blocks():
    a, r = circle()
    r[:120] = 2.0
    r[120:240] = 3.0
    r[240:] = 2.5
    plan = plan_scan(a, r)
    assert len(plan.obstacles) == 3 and plan.zones == () and plan.chosen_zone is None
    decision = select_heading(plan, 45.0, 90.0)
    assert decision.mode == "blocked" and decision.desired_heading_deg == 45.0


# --- partial field of view ---------------------------------------------------------------------------

def test_unseen_sector_is_unknown_not_free():
    a = np.arange(-120.0, 120.5, 0.5)
    r = np.full(a.size, np.nan)
    plan = plan_scan(a, r)
    assert not plan.recognition.full_circle
    (zone,) = plan.zones
    assert (zone.start_ccw_deg, zone.end_ccw_deg) == (-120.0, 120.0)  # not the 360° circle
    assert plan.desired_bearing_deg == pytest.approx(0.0)


def test_zones_stop_at_the_unseen_sector():
    a = np.arange(-120.0, 120.5, 0.5)
    r = np.full(a.size, np.nan)
    r[(a >= -90.0) & (a <= 100.0)] = 2.0  # a wall in front, open only at the edges of the view
    plan = plan_scan(a, r, zone_params=PAPER_ZONES)
    assert [(z.start_ccw_deg, z.end_ccw_deg) for z in plan.zones] == [(-120.0, -90.0), (100.0, 120.0)]
    # The widest (-120..-90) is bounded by the unseen sector at -120: heading midway, -105° CCW.
    assert plan.desired_bearing_deg == pytest.approx(105.0)
    ours = plan_scan(a, r)  # ours: inside the seen sector, clear of the wall and of the unseen arc
    assert ours.zones == plan.zones and ours.chosen_zone == 0
    assert -120.0 < ours.desired_ccw_deg < -90.0
    for angle in (-130.0, 150.0, 180.0):  # a goal in the unseen sector is not steered at
        assert -120.0 <= plan_scan(a, r, goal_ccw_deg=angle).desired_ccw_deg <= 120.0
    r[:] = 2.0  # all blocked: the unseen rear must not become an escape route
    for zp in (PAPER_ZONES, ZoneParams()):
        plan = plan_scan(a, r, zone_params=zp)
        assert plan.zones == () and plan.desired_bearing_deg is None


# --- Fig. 10 ------------------------------------------------------------------------------------------------

def test_mode_switch():
    a, r = circle()
    assert select_heading(plan_scan(a, r), 10.0, 123.0).mode == "waypoint"
    assert select_heading(plan_scan(a, r), 10.0, 123.0).desired_heading_deg == 123.0
    assert select_heading(None, 10.0, 200.0).desired_heading_deg == 200.0  # no LiDAR
    r[350:] = 2.0
    r[:11] = 2.0  # dead ahead at 2 m
    plan = plan_scan(a, r)
    d = select_heading(plan, 350.0, 0.0)
    assert d.mode == "avoid" and d.nearest_obstacle_m == 2.0
    assert d.desired_heading_deg == pytest.approx((350.0 + plan.desired_bearing_deg) % 360.0)
    assert select_heading(plan_scan(*circle()), 0.0, None).mode == "done"


# --- against the beam-by-beam reference, and on real scans -----------------------------------------

def _random_scan(rng):
    n = int(rng.integers(3, 500))
    if rng.random() < 0.5:
        a = np.arange(n) * 360.0 / n + rng.uniform(-180.0, 180.0)
    else:
        fov = rng.uniform(10.0, 350.0)
        a = np.linspace(-fov / 2, fov / 2, n)
    r = rng.uniform(0.1, 8.0, n)
    for _ in range(int(rng.integers(1, 6))):
        start, length = int(rng.integers(0, n)), int(rng.integers(1, max(2, n // 4)))
        idx = (start + np.arange(length)) % n
        r[idx] = rng.uniform(0.5, 7.0) + np.cumsum(rng.normal(0.0, 0.05, length))
    r[rng.random(n) < rng.uniform(0.0, 0.5)] = rng.choice([0.0, np.inf, np.nan, 20.0])
    op = ObstacleParams(
        eta1_deg=float(rng.uniform(0.0, 10.0)),
        eta2_m=float(rng.uniform(0.05, 0.5)),
        split_spread_failures=bool(rng.random() < 0.5),
        mask_sectors_ccw_deg=((170.0, 190.0),) if rng.random() < 0.3 else (),
        fill_gap_beams=int(rng.integers(0, 4)),
    )
    zp = ZoneParams(detection_range_m=float(rng.uniform(1.0, 10.0)), heading_weighting=str(rng.choice(["text", "printed"])),
                    planner="paper")
    return a, r, op, zp


def test_vectorised_planner_matches_the_beam_by_beam_reference():
    rng = np.random.default_rng(20201)
    for _ in range(400):
        a, r, op, zp = _random_scan(rng)
        plan = plan_scan(a, r, op, zp)
        obstacles, zones, chosen, bearing, nearest = plan_scan_loop(a, r, op, zp)
        got = [(o.start_ccw_deg, o.end_ccw_deg, o.range_m, o.min_range_m) for o in plan.obstacles]
        assert len(got) == len(obstacles)
        for g, e in zip(got, obstacles):
            assert_allclose(g, e, rtol=1e-12, atol=1e-9)
        assert len(plan.zones) == len(zones)
        for g, e in zip(plan.zones, zones):
            assert_allclose(
                [g.start_ccw_deg, g.end_ccw_deg, np.nan if g.start_range_m is None else g.start_range_m,
                 np.nan if g.end_range_m is None else g.end_range_m],
                [e.start_ccw_deg, e.end_ccw_deg, np.nan if e.start_range_m is None else e.start_range_m,
                 np.nan if e.end_range_m is None else e.end_range_m],
                rtol=1e-12, atol=1e-9)
        assert plan.chosen_zone == chosen
        assert plan.nearest_obstacle_m == nearest
        if bearing is None:
            assert plan.desired_bearing_deg is None
        else:
            assert plan.desired_bearing_deg == pytest.approx(bearing, abs=1e-9)


def _recorded_scans():
    for path in sorted(RECORDED_LIDAR.glob("*.csv.gz")):
        rows = np.genfromtxt(gzip.open(path, "rt"), delimiter=",", skip_header=1, filling_values=np.nan)
        for sid in np.unique(rows[:, 0]):
            sel = rows[rows[:, 0] == sid]
            yield path.name, int(sid), sel[:, 1], sel[:, 2]


def test_every_recorded_scan_goes_through_and_no_zone_crosses_the_unseen_sector():
    count = 0
    for name, sid, angles, ranges in _recorded_scans():
        a, r, _, _ = sort_beams(angles, ranges)
        plan = plan_scan(a, r)
        count += 1
        if plan.recognition.full_circle:
            continue
        lo, hi = a[0], a[-1]
        for z in plan.zones:
            assert lo <= z.start_ccw_deg <= z.end_ccw_deg <= hi, (name, sid, z)
        if plan.desired_ccw_deg is not None:
            assert lo <= plan.desired_ccw_deg <= hi, (name, sid)
    assert count == 39  # 12 + 12 + 12 + 1 + 2 recorded scans (tests/data/lidar)


# --- ours: the swept-hull check ---------------------------------------------------------------------

def test_swept_hull_blocks_a_lobe_around_a_near_point():
    # A point 2 m away at 30° CCW; hull half width 0.5 m, front end 3 m ahead: the point is
    # inside the look-ahead, so it blocks every heading within asin(0.5 / 2) = 14.48° of 30°.
    lo, hi, valid = swept_hull_blocked_deg(np.array([30.0]), np.array([2.0]), np.array([0.5]), np.array([3.0]), 0.6)
    assert lo.shape == (1, 2) and valid.all()  # too far for the stern: no intervals behind
    half = math.degrees(math.asin(0.25))
    assert_allclose(sorted(zip(lo[0], hi[0])), [(30.0 - half, 30.0), (30.0, 30.0 + half)])


def test_swept_hull_beyond_the_look_ahead_only_clips_the_corners():
    # 4 m dead ahead, front end at 3 m: the hull reaches it only at a slant, with its
    # front corners: acos(3/4) = 41.41° <= |δ| <= asin(w/4); none when w = 1 m (14.48°).
    lo, hi, valid = swept_hull_blocked_deg(np.array([0.0]), np.array([4.0]), np.array([3.0, 1.0]), np.array([3.0, 3.0]), 0.6)
    g, b = math.degrees(math.acos(0.75)), math.degrees(math.asin(0.75))
    assert valid[0].all() and not valid[1].any()
    assert_allclose(sorted(zip(lo[0], hi[0])), [(-b, -g), (g, b)])


def test_swept_hull_behind_the_beam_is_the_stern():
    # 0.5 m dead ahead (inside the hull's half length 0.6): the stern, turned to face away,
    # covers it too: blocked within asin(0.32/0.5) = 39.79° of 0° and of 180°.
    lo, hi, valid = swept_hull_blocked_deg(np.array([0.0]), np.array([0.5]), np.array([0.32]), np.array([0.6]), 0.6)
    b = math.degrees(math.asin(0.64))
    assert lo.shape == (1, 4) and valid.all()
    assert_allclose(sorted(zip(lo[0], hi[0])), [(-b, 0.0), (0.0, b), (180.0 - b, 180.0), (180.0, 180.0 + b)])


def test_rasterise_is_conservative_and_wraps():
    # 2° grid: a heading k·2° stands for [2k - 1, 2k + 1]; [15.5, 44.5] touches 16°..44°.
    free = rasterise_free(np.array([[15.5, -10.5]]), np.array([[44.5, 10.5]]), np.array([[True, True]]), 2.0)
    blocked = np.flatnonzero(~free[0])
    assert blocked.tolist() == list(range(0, 6)) + list(range(8, 23)) + list(range(175, 180))
    none = rasterise_free(np.array([[15.5]]), np.array([[44.5]]), np.array([[False]]), 2.0)
    assert none.all()


def test_turn_reachable_the_shorter_way_and_with_overshoot():
    free = np.ones(12, dtype=bool)  # a 30° grid
    free[4] = False  # 120° CCW is blocked: nothing CCW beyond it; the clockwise way is open
    assert turn_reachable(free).astype(int).tolist() == [1, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1]
    # 50 % overshoot: a 90° turn swings on to 135°, past the blocked 120°.
    assert turn_reachable(free, 0.5).astype(int).tolist() == [1, 1, 1, 0, 0, 0, 0, 0, 1, 1, 1, 1]
    free[0] = False  # already too close at the bow: nothing to keep
    assert turn_reachable(free).all()


def _swept_clearance_m(points_xy, heading_ccw_deg, lookahead_m, half_l=0.6, half_w=0.32):
    """Brute force: distance from each point to the hull rectangle turned to a heading and
    swept straight along it; and whether the point lies astern of that swept hull."""
    th = math.radians(heading_ccw_deg)
    x = points_xy[:, 0] * math.cos(th) + points_xy[:, 1] * math.sin(th)
    y = -points_xy[:, 0] * math.sin(th) + points_xy[:, 1] * math.cos(th)
    cx, hx = 0.5 * lookahead_m, half_l + 0.5 * lookahead_m
    qx, qy = np.abs(x - cx) - hx, np.abs(y) - half_w
    sdf = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
    return sdf, x < -half_l


@pytest.mark.parametrize("n_beams", [360, 1440])
def test_the_chosen_heading_keeps_its_margin(n_beams):
    rng = np.random.default_rng(7)
    zp = ZoneParams()
    checked = 0
    for _ in range(60):
        a = np.arange(n_beams) * 360.0 / n_beams
        r = np.full(n_beams, np.nan)
        for _ in range(int(rng.integers(2, 9))):  # buoys of 0.15..0.5 m radius, 1..6 m away
            bearing, dist, rad = rng.uniform(-180, 180), rng.uniform(1.0, 6.0), rng.uniform(0.15, 0.5)
            rel = (a - bearing + 180.0) % 360.0 - 180.0
            hit = np.abs(rel) <= np.degrees(np.arcsin(min(1.0, rad / dist)))
            r[hit] = np.fmin(r[hit], dist - rad * np.cos(np.radians(rel[hit]) * dist / rad))
        goal = float(rng.uniform(-180, 180))
        plan = plan_scan(a, r, ObstacleParams(), zp, goal_ccw_deg=goal, goal_distance_m=20.0)
        if plan.desired_ccw_deg is None or plan.level < 0:
            continue
        rec = plan.recognition
        on = np.zeros(rec.n_beams, dtype=bool)
        for first, last in zip(rec.first_pos.tolist(), rec.last_pos.tolist()):  # a loop over obstacles
            on[first : last + 1] = True
        th = np.radians(rec.angles_deg[on])
        pts = np.column_stack((rec.ranges_m[on] * np.cos(th), rec.ranges_m[on] * np.sin(th)))
        margin, look = zp.levels[plan.level]
        if len(pts):  # the level's margin abeam and ahead; astern the thinnest margin
            clearance, astern = _swept_clearance_m(pts, plan.desired_ccw_deg, look)
            need = np.where(astern, zp.min_margin_m, margin)
            assert (clearance >= need - 1e-9).all(), (plan.desired_ccw_deg, plan.level, clearance.min())
        checked += 1
    assert checked >= 50


def test_ours_goes_straight_for_a_free_goal_and_slows_near_things():
    a, r = circle()
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(), goal_ccw_deg=37.0)
    assert plan.desired_ccw_deg == 37.0 and plan.speed_limit_m_s is None and plan.hull_clearance_m is None
    th = np.radians(a)
    with np.errstate(divide="ignore"):
        r[:] = 1.12 / np.abs(np.sin(th))  # walls 1.12 m to port and starboard, parallel to the course
    r[r > 12.0] = np.nan
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(), goal_ccw_deg=0.0)
    assert plan.desired_ccw_deg == pytest.approx(0.0)
    assert plan.ahead_free_m is None  # nothing in the corridor ahead
    # 0.8 m; thinning to the 2° grid may move a return by 1°, 1-2 cm nearer the hull's corners.
    assert plan.hull_clearance_m == pytest.approx(1.12 - 0.32, abs=0.015)
    assert plan.hull_clearance_m <= 1.12 - 0.32
    assert plan.speed_limit_m_s is None  # 0.8 m from the walls: beyond slow_clearance_m = 0.6
    r[:] = np.nan
    r[(a <= 10) | (a >= 350)] = 2.4  # an arc 2.4 m ahead, ±10°: all of it in the corridor (±0.47 m)
    plan = plan_scan(a, r, ObstacleParams(), ZoneParams(), goal_ccw_deg=90.0)
    ahead = 2.4 * math.cos(math.radians(10.0)) - 0.6  # its ends are nearest the bow: 1.76 m
    assert plan.ahead_free_m == pytest.approx(ahead)
    assert plan.speed_limit_m_s == pytest.approx((ahead - 0.3) / 1.5)  # (free - stop gap) / ttc


def test_ours_bad_params_raise():
    with pytest.raises(ParamError, match="margin"):
        ZoneParams(margin_m=0.1, min_margin_m=0.2)
    with pytest.raises(ParamError, match="heading_step_deg: must divide 360"):
        ZoneParams(heading_step_deg=7.0)
    with pytest.raises(ParamError, match="stop_clearance_m"):
        ZoneParams(stop_clearance_m=0.7)
    assert ZoneParams().levels[0] == (0.05, 1.0) and ZoneParams().levels[-1] == pytest.approx((0.40, 6.0))


# --- the per-scan caches and the grid fast path give the general path's results -------

def test_free_headings_by_hand():
    # A point at 30°, 2 m: a hull of half width 0.5 m reaching 3 m ahead touches it within
    # β = asin(0.5/2) = 14.48° of 30° (γ = 0: it reaches that far).  On a 2° grid the sectors
    # 2k ± 1° overlapping [15.52°, 44.48°] are blocked: 16° .. 44°.  Astern it is out of
    # reach (2² > 0.6² + 0.5²).
    free = free_headings(np.array([30.0]), np.array([2.0]), np.array([0.5]), np.array([3.0]), 0.6, 2.0)
    assert free.shape == (1, 180)
    assert (np.flatnonzero(~free[0]) * 2).tolist() == list(range(16, 46, 2))
    # Widened by a spread of 1°: 15.52 - 1 .. 44.48 + 1 reaches the sectors 14° .. 46°.
    wide = free_headings(np.array([30.0]), np.array([2.0]), np.array([0.5]), np.array([3.0]), 0.6, 2.0, 1.0)
    assert (np.flatnonzero(~wide[0]) * 2).tolist() == list(range(14, 48, 2))
    # No return blocks nothing.
    assert free_headings(np.array([30.0]), np.array([np.nan]), np.array([0.5]), np.array([3.0]), 0.6, 2.0).all()


def test_free_headings_equal_the_rasterised_intervals() -> None:
    from companion.planning.hull_planner import _ours_tables

    zp = ZoneParams()
    tab = _ours_tables(zp, 0.6, 0.32)
    rng = np.random.default_rng(5)
    for i in range(300):
        n = int(rng.integers(1, 120))
        step = float(rng.choice([2.0, 3.0, 5.0]))
        a = rng.integers(-180, 360, n) * step if i % 2 else rng.uniform(-180.0, 540.0, n)  # on the grid or not
        r = rng.uniform(0.2, 8.0, n)
        r[rng.random(n) < 0.1] = rng.choice([0.3, 0.37, 0.65, 1.0])  # inside the hull's half width and ends
        spread = float(rng.choice([0.0, 0.5 * step]))
        lo, hi, valid = swept_hull_blocked_deg(a, r, tab.widths[:, 0], tab.fronts[:, 0], tab.back[0, 0], spread)
        want = rasterise_free(lo, hi, valid, step)
        got = free_headings(a, r, tab.widths[:, 0], tab.fronts[:, 0], tab.back[0, 0], step, spread)
        assert np.array_equal(got, want), i


def test_scan_geometry_is_cached_on_the_angles_values() -> None:
    from companion.perception.obstacles import scan_geometry

    a, r = circle()
    r[40:50] = 3.0
    first = recognise_obstacles(a, r)
    again = recognise_obstacles(a.copy(), r)  # equal angles, another array: the same tables
    assert again.geometry is first.geometry and scan_geometry(a.copy()) is first.geometry
    a2 = a.copy()
    a2[0] = -0.5  # other angles: other tables
    moved = recognise_obstacles(a2, r)
    assert moved.geometry is not first.geometry and moved.angles_deg[0] == -0.5
    assert not first.angles_deg.flags.writeable
    with pytest.raises(ScanError, match="ascending"):
        recognise_obstacles(a[::-1].copy(), r)


@pytest.mark.parametrize("n", [360, 1440])
def test_obstacle_beams_points_and_corridor_from_the_tables(n: int) -> None:
    from companion.perception.obstacles import (
        corridor_clearance_m,
        obstacle_beam_mask,
        obstacle_points,
    )

    rng = np.random.default_rng(n)
    a = np.arange(n) * 360.0 / n
    r = np.where(rng.random(n) < 0.6, 2.0 + np.sin(np.radians(a)) + rng.normal(0.0, 0.02, n), np.nan)
    r[:5] = r[-5:] = 1.5  # one obstacle through the ends: a rotated scan
    rec = recognise_obstacles(a, r)
    assert rec.shift > 0
    mask = np.zeros(n, dtype=bool)
    for first, last in zip(rec.first_pos.tolist(), rec.last_pos.tolist()):
        mask[first:last + 1] = True
    assert np.array_equal(obstacle_beam_mask(rec), mask)
    pos = np.flatnonzero(mask)
    ang, rng_m = rec.angles_deg[pos], rec.ranges_m[pos]
    for bin_deg in (0.5, 2.0):
        pa, pr = obstacle_points(rec, 2.5, bin_deg)
        near = rng_m <= 2.5
        if rec.spacing_deg >= bin_deg:  # no thinning: the beams themselves
            assert_allclose(pa, ang[near])
            assert_allclose(pr, rng_m[near])
            continue
        sector = np.floor(ang[near] / bin_deg + 0.5)  # sectors centred on multiples of bin_deg
        want = {k: rng_m[near][sector == k].min() for k in np.unique(sector)}
        assert_allclose(pa, np.array(sorted(want)) * bin_deg)
        assert_allclose(pr, [want[k] for k in sorted(want)])
    x, y = rng_m * np.cos(np.radians(ang)), rng_m * np.sin(np.radians(ang))
    inside = (x > 0.0) & (np.abs(y) <= 0.47)
    assert_allclose(corridor_clearance_m(rec, 0.47), x[inside].min(), rtol=1e-12)
