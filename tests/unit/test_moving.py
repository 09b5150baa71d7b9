"""Moving obstacles end to end in the harness: tracking on the companion's own code path."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from companion.io.params import load_params, params_from_mapping
from companion.param_schema import ParamError
from experiments.harness import run_scenario, with_planner
from experiments.moving import CONFIGS, config_params, encounter, moving_obstacles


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


def test_an_encounter_is_on_a_collision_course() -> None:
    sc = encounter(3, 7)
    assert sc == encounter(3, 7)  # deterministic
    assert sc != encounter(3, 8)
    (c,) = sc.world.circles
    speed = math.hypot(*c.velocity_ned_m_s)
    assert 0.2 <= speed <= 1.0
    assert c.radius_m in (0.25, 0.4, 0.6)
    # where it will be when a boat going straight at 1.4 m/s (after 1.5 s) reaches it
    t_meet = None
    for k in range(4000):
        t = 0.01 * k
        n = c.center_ned_m[0] + c.velocity_ned_m_s[0] * t
        e = c.center_ned_m[1] + c.velocity_ned_m_s[1] * t
        boat_n = max(0.0, 1.4 * (t - 1.5))
        if abs(e) <= 0.5 + 1e-9 and abs(n - boat_n) < 0.05 and 10.0 <= n <= 20.0:
            t_meet = t
            break
    assert t_meet is not None
    assert math.hypot(*c.center_ned_m) - c.radius_m >= 4.0  # not on the boat at the start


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
    out = moving_obstacles(n=2, seed=0, workers=1, progress=None)
    for c in CONFIGS:
        assert out[c]["runs"] == 2
        rates = out[c]["success_rate"] + out[c]["collision_rate"] + out[c]["timeout_rate"] + out[c]["left_course_rate"]
        assert rates == pytest.approx(1.0)
    assert set(out["by_speed"]) == {"0.2-0.5 m/s", "0.5-0.8 m/s", "0.8-1.0 m/s"}
    with pytest.raises(ValueError, match="positive integer"):
        moving_obstacles(n=0, progress=None)


def test_tracking_parameters_are_validated_with_the_file_line() -> None:
    text = "[tracking]\nenabled = true\nmin_speed_m_s = -1.0\n"
    with pytest.raises(ParamError) as err:
        params_from_mapping({"tracking": {"enabled": True, "min_speed_m_s": -1.0}}, "boat.toml", text)
    assert err.value.line == 3 and err.value.name == "tracking.min_speed_m_s" and "outside" in err.value.reason
    with pytest.raises(ParamError, match="unknown key tracking.speed"):
        params_from_mapping({"tracking": {"speed": 1.0}}, "boat.toml", "[tracking]\nspeed = 1.0\n")
