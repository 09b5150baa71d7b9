"""The Imazu experiment: the case table, the targets' hulls, and two cases run end to end."""
import math

import pytest

from experiments.cli import experiment_main
from experiments.common import ExperimentError
from experiments.imazu import imazu, load_cases, vessels
from sitl.vessels import hull_polygon, route_state_at


def test_the_table_has_22_cases_on_collision_courses():
    cases = load_cases()
    assert list(cases) == list(range(1, 23))
    counts = [len(cases[c]) for c in cases]
    assert counts == [1] * 4 + [2] * 7 + [3] * 11
    # Every ship reaches the meeting point, 6 nm x 10 m/nm ahead of the boat, when the boat
    # does at 1 m/s: t = 60 s.
    for ships in cases.values():
        for s in ships:
            assert s.at(60.0) == pytest.approx((60.0, 0.0), abs=1e-9)
    slow = cases[3][0]  # overtaken: 0.7 m/s, 0.7 x 60 m short of the point
    assert (slow.north_m, slow.east_m, slow.vel_north_m_s) == pytest.approx((18.0, 0.0, 0.7))
    crossing = cases[2][0]  # from starboard, course 270, 60 m east of the point
    assert (crossing.north_m, crossing.east_m, crossing.course_deg) == pytest.approx((60.0, 60.0, 270.0))


def test_ships_are_vessels_on_their_courses_with_ais_in_the_ais_tier():
    s = load_cases()[2][0]  # course 270 at 1 m/s from (60, 60): the length runs east-west
    (v,) = vessels((s,), ais=True)
    state = route_state_at(v, 10.0)
    assert (state.north_m, state.east_m) == pytest.approx((60.0, 50.0))
    assert (v.speed_m_s, v.course_deg, v.ais, v.mmsi) == (pytest.approx(1.0), pytest.approx(270.0), True, 440000001)
    corners = hull_polygon(v, state).vertices_ned_m
    assert max(n for n, _ in corners) - min(n for n, _ in corners) == pytest.approx(s.beam_m)
    assert max(e for _, e in corners) - min(e for _, e in corners) == pytest.approx(s.length_m)
    (quiet,) = vessels((s,), ais=False)
    assert (quiet.ais, quiet.mmsi) == (False, 0)


def test_two_cases_end_to_end():
    result = imazu([2, 3], workers=1, progress=None)
    rows = {(r["case"], r["tier"], r["planner"]): r for r in result["cases"]}
    assert len(rows) == 8 and set(result["summary"]) == {"lidar", "ais"}
    for case in (2, 3):
        ours = rows[(case, "ais", "ours")]
        assert not ours["collided"] and ours["min_cpa_m"] >= 8.0 and ours["colregs_ok"]
        assert 0.9 <= ours["path_ratio"] <= 1.25
        assert not rows[(case, "lidar", "ours")]["collided"]
        # the paper's method knows no targets: one run, the same in both tiers
        assert {k: v for k, v in rows[(case, "lidar", "paper")].items() if k != "tier"} == \
               {k: v for k, v in rows[(case, "ais", "paper")].items() if k != "tier"}
    s = result["summary"]["ais"]["ours"]
    assert (s["runs"], s["collisions"], s["colregs_ok_rate"]) == (2, 0, 1.0)
    assert s["min_cpa_m"] == min(rows[(c, "ais", "ours")]["min_cpa_m"] for c in (2, 3))
    assert s["mean_path_ratio"] == pytest.approx(sum(rows[(c, "ais", "ours")]["path_ratio"] for c in (2, 3)) / 2,
                                                 abs=1e-3)
    assert not math.isnan(result["summary"]["lidar"]["paper"]["min_cpa_m"])


def test_unknown_case_is_a_clear_error(capsys):
    with pytest.raises(ExperimentError, match="case must be one of 1..22, got 23"):
        imazu([23], workers=1, progress=None)
    assert experiment_main(["imazu", "--case", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["boat-sitl experiment imazu: error: case must be one of 1..22, got 0"]
