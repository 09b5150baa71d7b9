"""Moving obstacles end to end in the harness: tracking on the companion's own code path."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.io.params import load_params, params_from_mapping
from companion.param_schema import ParamError
from experiments.harness import run_scenario, with_planner
from experiments.moving import (CONFIGS, KINDS, SECTORS, SPEED_BANDS_M_S, config_params, encounter, encounter_target,
                                moving_obstacles, parse_configs, sector, speed_band)


def _tracking(enabled: bool):
    p = load_params()
    return replace(p, tracking=replace(p.tracking, enabled=enabled))


def test_a_crossing_buoy_is_passed_only_when_tracked() -> None:
    # crossing-buoy, seed 1: the 0.8 m buoy crosses the track west to east at 0.5 m/s.  Taken
    # as a still picture each scan, the boat steers round where the buoy is and meets it;
    # tracked, the boat passes behind it with more than a metre to spare.
    static = run_scenario("crossing-buoy", _tracking(False), seed=1, record=False)
    tracked = run_scenario("crossing-buoy", _tracking(True), seed=1, record=False)
    assert static.collisions >= 1 and static.min_clearance_m < 0.0
    assert tracked.reached and tracked.collisions == 0
    assert tracked.min_clearance_m > 1.0


def test_tracking_sees_the_crossing_buoy_move_and_nothing_in_the_tank() -> None:
    seen: dict[str, int] = {}

    def count(name: str):
        def observer(t, state, inputs, out) -> None:
            seen[name] = max(seen.get(name, 0), out.moving_obstacles)
        return observer

    run_scenario("crossing-buoy", load_params(), seed=0, record=False, observer=count("crossing"), max_time_s=14.0)
    run_scenario("towing-tank-1", load_params(), seed=0, record=False, observer=count("tank"))
    assert seen["crossing"] == 1
    assert seen["tank"] == 0  # walls and the boxes on them are structures, not tracked


def _position(tg, t_s: float) -> tuple[float, float]:
    vn, ve = tg.velocity_ned_m_s
    return tg.start_ned_m[0] + vn * t_s, tg.start_ned_m[1] + ve * t_s


@pytest.mark.parametrize("index", range(40))
def test_an_encounter_is_on_a_collision_course(index: int) -> None:
    tg = encounter_target(3, index)
    # it reaches its meeting point, 10-20 m up the track and within 0.5 m of it, when a boat
    # going straight at 1.4 m/s after 1.5 s to get under way would
    assert tg.t_meet_s == pytest.approx(1.5 + tg.meet_ned_m[0] / 1.4)
    assert _position(tg, tg.t_meet_s) == pytest.approx(tg.meet_ned_m, abs=1e-9)
    assert 10.0 <= tg.meet_ned_m[0] <= 20.0 and abs(tg.meet_ned_m[1]) <= 0.5
    # and closes along its bearing: the boat's velocity less its own is k u(bearing), k > 0
    vn, ve = tg.velocity_ned_m_s
    b = math.radians(tg.bearing_deg)
    rel_n, rel_e = 1.4 - vn, -ve
    assert rel_n * math.sin(b) - rel_e * math.cos(b) == pytest.approx(0.0, abs=1e-9)
    assert rel_n * math.cos(b) + rel_e * math.sin(b) > 0.0
    assert math.hypot(vn, ve) == pytest.approx(tg.speed_m_s)
    assert math.hypot(*tg.start_ned_m) - tg.radius_m >= 4.0  # not on the boat at the start


def test_encounters_are_deterministic_per_seed_and_index() -> None:
    assert encounter(3, 7) == encounter(3, 7)
    assert encounter_target(3, 7) == encounter_target(3, 7)
    assert encounter_target(3, 7) != encounter_target(3, 8)
    assert encounter_target(3, 7) != encounter_target(4, 7)


def test_targets_come_from_every_bearing_up_to_one_and_a_half_times_our_speed() -> None:
    targets = [encounter_target(0, i) for i in range(300)]
    speeds = np.array([t.speed_m_s for t in targets])
    assert speeds.min() >= 0.2 and speeds.max() <= 2.1
    assert speeds.min() < 0.3 and speeds.max() > 2.0
    # drawn uniformly: each of the four bands holds its width's share of the 300, ±40 %
    for lo, hi in SPEED_BANDS_M_S:
        count = int(np.sum((speeds >= lo) & (speeds < hi)))
        assert abs(count - 300 * (hi - lo) / 1.9) < 0.4 * 300 * (hi - lo) / 1.9, (lo, hi, count)
    # every 30° of bearing, and every sector, has targets
    hist, _ = np.histogram([t.bearing_deg for t in targets], bins=12, range=(-180.0, 180.0))
    assert hist.min() >= 1
    assert {t.sector for t in targets} == set(SECTORS)
    # a target from astern overtakes: it is faster than the boat; a slower one is seen
    # within asin(speed / 1.4) of the bow
    for t in targets:
        if t.speed_m_s < 1.4:
            assert abs(t.bearing_deg) <= math.degrees(math.asin(t.speed_m_s / 1.4)) + 1e-6
    astern = [t for t in targets if t.sector == "astern"]
    assert astern and all(t.speed_m_s > 1.4 for t in astern)
    # courses: some overtaken (going our way slower), some head-on, some crossing
    courses = np.array([(t.course_deg + 180.0) % 360.0 - 180.0 for t in targets])
    assert np.any((np.abs(courses) < 20.0) & (speeds < 1.4))
    assert np.any(np.abs(courses) > 160.0)
    assert np.any(np.abs(np.abs(courses) - 90.0) < 20.0)


def test_the_sectors_of_a_bearing() -> None:
    assert [sector(b) for b in (0.0, 22.5, -22.5, 360.0)] == ["ahead"] * 4
    assert [sector(b) for b in (23.0, 90.0, 112.5)] == ["starboard"] * 3
    assert [sector(b) for b in (-23.0, -90.0, -112.5, 270.0)] == ["port"] * 4
    assert [sector(b) for b in (113.0, 180.0, -113.0, -180.0)] == ["astern"] * 4


def test_a_share_of_the_targets_are_vessels_some_with_ais() -> None:
    targets = [encounter_target(0, i) for i in range(300)]
    counts = {k: sum(t.kind == k for t in targets) for k in KINDS}
    assert set(KINDS) == {"buoy", "vessel", "vessel_ais"}
    for kind, share in zip(KINDS, (0.4, 0.3, 0.3), strict=True):
        assert abs(counts[kind] / 300 - share) < 0.08, counts
    for i, t in enumerate(targets[:60]):
        sc = encounter(0, i)
        if t.kind == "buoy":
            (c,) = sc.world.circles
            assert sc.vessels == () and c.radius_m in (0.25, 0.4, 0.6) and c.radius_m == t.radius_m
            assert c.center_ned_m == pytest.approx(t.start_ned_m) and c.velocity_ned_m_s == pytest.approx(t.velocity_ned_m_s)
            continue
        (v,) = sc.vessels
        assert sc.world.circles == () and sc.world.polygons == ()
        assert 1.0 <= v.length_m <= 2.0 and v.beam_m == pytest.approx(0.4 * v.length_m)
        assert t.radius_m == pytest.approx(0.5 * math.hypot(v.length_m, v.beam_m))
        assert v.start_ned_m == pytest.approx(t.start_ned_m) and v.speed_m_s == t.speed_m_s
        assert v.course_deg == pytest.approx(t.course_deg)
        assert v.ais == (t.kind == "vessel_ais") and (v.mmsi > 0) == v.ais


def test_speed_bands() -> None:
    assert [speed_band(s) for s in (0.2, 0.49, 0.5, 1.0, 1.5, 2.1)] == [
        "0.2-0.5 m/s", "0.2-0.5 m/s", "0.5-1.0 m/s", "1.0-1.5 m/s", "1.5-2.1 m/s", "1.5-2.1 m/s"]
    with pytest.raises(ValueError, match="outside the bands"):
        speed_band(2.2)


def test_the_three_configs_differ_only_where_they_should() -> None:
    base = load_params()
    paper, static, ours = (config_params(base, c) for c in CONFIGS)
    assert paper == replace(with_planner(base, "paper"), tracking=replace(base.tracking, enabled=False))
    assert static.safety_zone.planner == ours.safety_zone.planner == "ours"
    assert not static.tracking.enabled and ours.tracking.enabled
    assert replace(static, tracking=ours.tracking) == ours
    assert not with_planner(base, "paper").tracking.enabled
    assert not load_params("params/paper.toml").tracking.enabled


def test_the_experiment_reports_each_config() -> None:
    out = moving_obstacles(n=3, seed=0, workers=1, progress=None)
    assert out["configs"] == list(CONFIGS)
    for c in CONFIGS:
        assert out[c]["runs"] == 3
        rates = out[c]["success_rate"] + out[c]["collision_rate"] + out[c]["timeout_rate"] + out[c]["left_course_rate"]
        assert rates == pytest.approx(1.0)
    assert list(out["by_speed"]) == ["0.2-0.5 m/s", "0.5-1.0 m/s", "1.0-1.5 m/s", "1.5-2.1 m/s"]
    assert list(out["by_kind"]) == list(KINDS)
    assert list(out["by_bearing"]) == ["ahead", "starboard", "port", "astern"]
    targets = [encounter_target(0, i) for i in range(3)]
    for table, label in (("by_speed", lambda t: speed_band(t.speed_m_s)), ("by_kind", lambda t: t.kind),
                         ("by_bearing", lambda t: t.sector)):
        assert sum(row["encounters"] for row in out[table].values()) == 3
        for name, row in out[table].items():
            assert row["encounters"] == sum(label(t) == name for t in targets)
            for c in CONFIGS:
                assert row[c] is None if row["encounters"] == 0 else 0.0 <= row[c] <= 1.0
    collided = {r["index"] for r in out["collisions"]}
    assert len(collided) <= 3
    with pytest.raises(ValueError, match="positive integer"):
        moving_obstacles(n=0, progress=None)


def test_some_configs_only() -> None:
    out = moving_obstacles(n=1, seed=0, workers=1, progress=None, configs=("ours", "paper"))
    assert out["configs"] == ["paper", "ours"] and "ours_static" not in out
    assert set(out["by_kind"]["buoy"]) <= {"encounters", "paper", "ours"}
    assert parse_configs("ours, paper") == ("paper", "ours")
    assert parse_configs(None) == CONFIGS
    with pytest.raises(ValueError, match="configs must be some of"):
        parse_configs("ours,fast")


def test_tracking_parameters_are_validated_with_the_file_line() -> None:
    text = "[tracking]\nenabled = true\nmin_speed_m_s = -1.0\n"
    with pytest.raises(ParamError) as err:
        params_from_mapping({"tracking": {"enabled": True, "min_speed_m_s": -1.0}}, "boat.toml", text)
    assert err.value.line == 3 and err.value.name == "tracking.min_speed_m_s" and "outside" in err.value.reason
    with pytest.raises(ParamError, match="unknown key tracking.speed"):
        params_from_mapping({"tracking": {"speed": 1.0}}, "boat.toml", "[tracking]\nspeed = 1.0\n")
