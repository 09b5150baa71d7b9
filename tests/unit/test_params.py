"""Loading params/boat.toml: every paper value present, validation with file and line."""
from pathlib import Path

import pytest

from companion.io.params import SCHEMA, CompanionParams, ParamsError, gcs_parameters, load_params
from params import DEFAULT_PARAMS_PATH


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text, encoding="utf-8")
    return p


PAPER_PATH = DEFAULT_PARAMS_PATH.with_name("paper.toml")


def test_paper_file_is_the_paper_exactly():
    p = load_params(PAPER_PATH)
    assert (p.heading_pid.kp_pct_per_deg, p.heading_pid.ki_pct_per_deg_s, p.heading_pid.kd_pct_s_per_deg) == (0.45, 0.01, 0.2)
    assert p.heading_pid.derivative_on_measurement is False  # eq. 2: derivative of the error
    assert p.safety_zone.planner == "paper" and p.obstacles.fill_gap_beams == 0
    assert p.obstacles.split_spread_failures is False and p.estimation.position_source == "lpf"
    assert p.guidance.projection == "utmk" and p.thrust.n0_distance == "nearest"
    assert p.gps_filter.alpha == 0.8 and p.guidance.arrival_radius_m == 2.5
    assert p.speed_table.speed_m_s == (1.0, 1.2, 1.5, 1.8)


def test_default_gains_are_ours_and_cite_table2():
    p = load_params()
    assert p.heading_pid.derivative_on_measurement is True
    assert p.heading_pid.kp_pct_per_deg > 0.45  # tuned (docs/experiments.md)
    text = DEFAULT_PARAMS_PATH.read_text(encoding="utf-8")
    kp_line = next(l for l in text.splitlines() if l.startswith("kp_pct_per_deg ="))
    assert "Table 2" in kp_line and "0.45" in kp_line


def test_shipped_file_has_every_paper_value():
    p = load_params()
    assert p.heading_pid.ki_pct_per_deg_s == 0.01
    assert p.gps_filter.alpha == 0.8 and p.gps_filter.rate_hz == 10.0
    assert p.guidance.arrival_radius_m == 2.5
    assert p.speed_table.thrust_pct == (30.0, 40.0, 60.0, 80.0)
    assert p.speed_table.speed_m_s == (1.0, 1.2, 1.5, 1.8)
    assert (p.boat.length_m, p.boat.width_m) == (1.2, 0.64)
    assert p.safety_zone.heading_weighting == "text"
    assert p.thrust.schedule.n0_pct[0] == 0.0  # stop when too close


def test_shipped_file_sets_every_key_and_cites_it():
    text = DEFAULT_PARAMS_PATH.read_text(encoding="utf-8")
    for section, keys in SCHEMA.items():
        assert f"[{section}]" in text
        for key in keys:
            line = next(l for l in text.splitlines() if l.strip().startswith(f"{key} ="))
            assert "#" in line or key in ("n0_distances_m", "n0_pct", "thrust_pct", "speed_m_s", "length_m", "width_m", "height_m", "draft_m"), key


def test_missing_keys_take_defaults(tmp_path):
    p = load_params(write(tmp_path, "[heading_pid]\nkp_pct_per_deg = 0.6\n"))
    assert p.heading_pid.kp_pct_per_deg == 0.6
    assert p.heading_pid.ki_pct_per_deg_s == 0.01
    assert p.obstacles == CompanionParams().obstacles


@pytest.mark.parametrize(
    "text, line, match",
    [
        ("[heading_pid]\nkp_pct_per_deg = 0.5\nkp = 1\n", 3, "unknown key heading_pid.kp"),
        ("[nonsense]\nx = 1\n", 1, r"unknown section \[nonsense\]"),
        ("# c\n[gps_filter]\nalpha = 1.5\n", 3, r"alpha = 1.5 is outside \[0.0, 0.999\]"),
        ("[gps_filter]\nalpha = \"high\"\n", 2, "must be a number"),
        ("[obstacles]\nsplit_spread_failures = 1\n", 2, "true or false"),
        ("[safety_zone]\nheading_weighting = \"sideways\"\n", 2, "must be one of 'text', 'printed'"),
        ("[thrust]\nn0_distances_m = [1.0, 2.0]\nn0_pct = [0.0, 30.0, 60.0]\n", 1, "equally long"),
        ("[thrust]\nn0_distances_m = [3.0, 2.0, 4.0]\n", 1, "ascending"),
        ("[obstacles]\nmask_sectors_ccw_deg = [[170, 190, 3]]\n", 2, "pairs"),
        ("[heading_pid]\nkp_pct_per_deg = \n", 2, "not valid TOML"),
        ("[guidance]\narrival_radius_m = -1.0\n", 2, "outside"),
        ("[heading_pid]\nkd_pct_s_per_deg = nan\n", 2, "finite"),
    ],
)
def test_bad_files_name_file_line_and_reason(tmp_path, text, line, match):
    path = write(tmp_path, text)
    with pytest.raises(ParamsError, match=match) as info:
        load_params(path)
    assert info.value.path == str(path)
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}:{line}: ")


def test_cross_check_detection_beyond_sensor_range(tmp_path):
    with pytest.raises(ParamsError, match="exceeds"):
        load_params(write(tmp_path, "[obstacles]\nrange_max_m = 4.0\n"))


def test_missing_file(tmp_path):
    with pytest.raises(ParamsError, match="no such file"):
        load_params(tmp_path / "absent.toml")


def test_nothing_half_applied(tmp_path):
    # The first section is fine, the second is not: the load fails as a whole.
    path = write(tmp_path, "[heading_pid]\nkp_pct_per_deg = 0.9\n[gps_filter]\nalpha = 2.0\n")
    before = load_params()
    with pytest.raises(ParamsError):
        load_params(path)
    assert load_params() == before


def test_gcs_names_fit_mavlink():
    names = gcs_parameters(load_params())
    assert names["HDG_KP"] == load_params().heading_pid.kp_pct_per_deg
    assert names["LPF_ALPHA"] == 0.8 and names["WP_ARRIVE_M"] == 2.5
    assert all(len(n) <= 16 for n in names)
