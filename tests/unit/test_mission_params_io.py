"""Mission files (QGC WPL 110 and .plan) and ground-station parameter sets."""
import json

import pytest

from companion.io.mission_io import MissionFileError, load_mission_file
from companion.io.param_server import ENTRIES, apply_set
from companion.io.params import load_params, save_to_file
from companion.param_schema import ParamError
from companion.params import param_value
from params import DEFAULT_PARAMS_PATH

WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t35.1336000\t129.1030000\t0.000000\t1
1\t0\t3\t16\t0\t3.0\t0\t0\t35.1337000\t129.1031000\t0.000000\t1
2\t0\t3\t178\t0\t1.5\t0\t0\t0\t0\t0\t1
3\t0\t3\t16\t0\t0\t0\t0\t35.1338000\t129.1032000\t0.000000\t1
"""


def test_qgc_wpl_file(tmp_path):
    p = tmp_path / "m.waypoints"
    p.write_text(WPL)
    m = load_mission_file(p)
    assert (m.home.lat_deg, m.home.lon_deg) == (35.1336, 129.1030)  # item 0 is home
    assert [(w.lat_deg, w.lon_deg, w.radius_m) for w in m.waypoints] == [(35.1337, 129.1031, 3.0), (35.1338, 129.1032, None)]


def test_qgc_plan_file(tmp_path):
    plan = {"fileType": "Plan", "mission": {"plannedHomePosition": [35.0, 129.0, 0], "items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 2.0, 0, None, 35.001, 129.001, 5]},
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 35.002, 129.002, 5]},
    ]}}
    p = tmp_path / "m.plan"
    p.write_text(json.dumps(plan))
    m = load_mission_file(p)
    assert m.home.lat_deg == 35.0 and len(m.waypoints) == 2 and m.waypoints[0].radius_m == 2.0


@pytest.mark.parametrize(
    "content, match",
    [
        ("hello\n", "QGC WPL 110"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t35\t129\t0\t1\n", "no NAV_WAYPOINT"),
        ("{\"mission\": {\"items\": [{\"type\": \"ComplexItem\", \"complexItemType\": \"survey\"}]}}", "survey"),
        ("{\"mission\": ", "not valid JSON"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t35\t129\t0\t1\n1\t0\t3\t16\t0\t0\t0\t0\t0\t0\t0\t1\n", "0°, 0°"),
    ],
)
def test_bad_mission_files(tmp_path, content, match):
    p = tmp_path / "bad.waypoints"
    p.write_text(content)
    with pytest.raises(MissionFileError, match=match):
        load_mission_file(p)


def test_missing_mission_file(tmp_path):
    with pytest.raises(MissionFileError, match="no such file"):
        load_mission_file(tmp_path / "none.plan")


def test_gcs_set_is_validated_like_the_file():
    p = load_params()
    new = apply_set(p, "HDG_KP", 0.6)
    assert new.heading_pid.kp_pct_per_deg == pytest.approx(0.6) and p.heading_pid.kp_pct_per_deg != 0.6
    assert apply_set(p, "OBS_SPLIT", 0.0).obstacles.split_spread_failures is False
    with pytest.raises(ParamError, match=r"^LPF_ALPHA: 1.5 is outside \[0.0, 0.999\]$") as info:
        apply_set(p, "LPF_ALPHA", 1.5)
    assert (info.value.name, info.value.file, info.value.line) == ("LPF_ALPHA", None, None)
    with pytest.raises(ParamError, match="exceeds"):
        apply_set(p, "ZONE_DETECT_M", 50.0)  # beyond the LiDAR's 12 m
    with pytest.raises(ParamError, match="unknown"):
        apply_set(p, "NOPE", 1.0)
    with pytest.raises(ParamError, match="integer"):
        apply_set(p, "OBS_FILL_GAP", 1.5)
    with pytest.raises(ParamError, match=r"^AP_STUCK_S: 0.1 is outside \[0.5, 600.0\]$"):
        apply_set(p, "AP_STUCK_S", 0.1)
    assert apply_set(p, "AP_STUCK_S", 12.0).autopilot.stuck_s == 12.0


def test_gcs_names_unique_and_short():
    names = [e.gcs for e in ENTRIES]
    assert len(names) == len(set(names)) and all(len(n) <= 16 for n in names)
    p = load_params()
    assert param_value(p, "thrust", "turn_slowdown_deg") == p.thrust.turn_slowdown_deg
    assert param_value(p, "heading_pid", "kp_pct_per_deg") == p.heading_pid.kp_pct_per_deg


def test_save_rewrites_one_line_and_keeps_comments(tmp_path):
    path = tmp_path / "boat.toml"
    path.write_text(DEFAULT_PARAMS_PATH.read_text())
    save_to_file(path, "heading_pid", "kp_pct_per_deg", 0.7)
    save_to_file(path, "obstacles", "split_spread_failures", False)
    text = path.read_text()
    assert next(line for line in text.splitlines() if line.startswith("kp_pct_per_deg =")).startswith("kp_pct_per_deg = 0.7 ")
    assert "# paper: Table 2" in next(line for line in text.splitlines() if line.startswith("kp_pct_per_deg ="))
    assert "split_spread_failures = false" in text
    p = load_params(path)
    assert p.heading_pid.kp_pct_per_deg == 0.7 and p.obstacles.split_spread_failures is False
    assert p.heading_pid.ki_pct_per_deg_s == 0.01


def test_wpl_loads_in_the_running_companion(tmp_path):
    # The runtime imports the MAVLink link first; pymavlink's mavwp must still read WPL 110.
    import companion.app  # noqa: F401

    p = tmp_path / "m.waypoints"
    p.write_text(WPL)
    assert len(load_mission_file(p).waypoints) == 2


def test_planner_settings_are_in_the_file():
    p = load_params()
    assert p.safety_zone.margin_m == 0.4 and p.safety_zone.ttc_s == 1.5 and p.safety_zone.margin_levels == 6
