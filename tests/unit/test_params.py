"""Loading params/boat.toml: every paper value present, validation with file and line."""
import pickle
import re
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import pytest

from companion.cli import main as companion_main
from companion.control.pid import HeadingGains
from companion.io.params import dump_params, load_params, params_from_mapping
from companion.param_schema import ParamError, ParamSet
from companion.params import GCS_ENTRIES, SCHEMA, AutopilotParams, CompanionParams, gcs_parameters
from companion.planning.zones import ZoneParams
from params import DEFAULT_PARAMS_PATH

ROOT = Path(__file__).resolve().parents[2]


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
    kp_line = next(line for line in text.splitlines() if line.startswith("kp_pct_per_deg ="))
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
            line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"{key} ="))
            assert "#" in line or key in ("n0_distances_m", "n0_pct", "thrust_pct", "speed_m_s", "length_m", "width_m", "height_m", "draft_m"), key


def test_missing_keys_take_defaults(tmp_path):
    p = load_params(write(tmp_path, "[heading_pid]\nkp_pct_per_deg = 0.6\n"))
    assert p.heading_pid.kp_pct_per_deg == 0.6
    assert p.heading_pid.ki_pct_per_deg_s == 0.01
    assert p.obstacles == CompanionParams().obstacles


@pytest.mark.parametrize(
    "text, line, name, match",
    [
        ("[heading_pid]\nkp_pct_per_deg = 0.5\nkp = 1\n", 3, "heading_pid.kp", "unknown key heading_pid.kp"),
        ("[nonsense]\nx = 1\n", 1, "nonsense", r"unknown section \[nonsense\]"),
        ("# c\n[gps_filter]\nalpha = 1.5\n", 3, "gps_filter.alpha", r"^1.5 is outside \[0.0, 0.999\]$"),
        ("[gps_filter]\nalpha = \"high\"\n", 2, "gps_filter.alpha", "must be a number"),
        ("[obstacles]\nsplit_spread_failures = 1\n", 2, "obstacles.split_spread_failures", "true or false"),
        ("[safety_zone]\nheading_weighting = \"sideways\"\n", 2, "safety_zone.heading_weighting",
         "must be one of 'text', 'printed'"),
        ("[thrust]\nn0_distances_m = [1.0, 2.0]\nn0_pct = [0.0, 30.0, 60.0]\n", 3, "thrust.n0_pct", "equally long"),
        ("[thrust]\nn0_distances_m = [3.0, 2.0, 4.0]\n", 2, "thrust.n0_distances_m", "ascending"),
        ("[thrust]\nmin_pct = 50.0\nmax_pct = 40.0\n", 3, "thrust.max_pct", "must exceed min_pct"),
        ("[obstacles]\nmask_sectors_ccw_deg = [[170, 190, 3]]\n", 2, "obstacles.mask_sectors_ccw_deg", "pairs"),
        ("[heading_pid]\nkp_pct_per_deg = \n", 2, None, "not valid TOML"),
        ("[guidance]\narrival_radius_m = -1.0\n", 2, "guidance.arrival_radius_m", "outside"),
        ("[heading_pid]\nkd_pct_s_per_deg = nan\n", 2, "heading_pid.kd_pct_s_per_deg", "finite"),
        ("[actuation]\npwm_trim_us = 2000\n", 2, "actuation.pwm_trim_us", "min < trim < max"),
        ("[autopilot]\nstuck_s = 0.1\n", 2, "autopilot.stuck_s", r"0.1 is outside \[0.5, 600.0\]"),
        ("[autopilot]\nback_out_pct = 10.0\n", 2, "autopilot.back_out_pct", r"10.0 is outside \[-100.0, 0.0\]"),
        ("[failsafe]\nuse_lidar = false\n", 2, "failsafe.use_lidar", "unknown key"),  # set by --lidar, not the file
    ],
)
def test_bad_files_name_file_line_and_reason(tmp_path, text, line, name, match):
    path = write(tmp_path, text)
    with pytest.raises(ParamError) as info:
        load_params(path)
    err = info.value
    assert (err.file, err.line, err.name) == (str(path), line, name)
    assert re.search(match, err.reason), err.reason
    assert str(err) == f"{path}:{line}: {name + ': ' if name else ''}{err.reason}"


def test_cross_check_detection_beyond_sensor_range(tmp_path):
    path = write(tmp_path, "[safety_zone]\ndetection_range_m = 5.0\n[obstacles]\nrange_max_m = 4.0\n")
    with pytest.raises(ParamError, match="exceeds") as info:
        load_params(path)
    assert (info.value.name, info.value.line) == ("safety_zone.detection_range_m", 2)


def test_missing_file(tmp_path):
    with pytest.raises(ParamError, match="no such file") as info:
        load_params(tmp_path / "absent.toml")
    assert (info.value.file, info.value.line, info.value.name) == (str(tmp_path / "absent.toml"), None, None)


def test_nothing_half_applied(tmp_path):
    # The first section is fine, the second is not: the load fails as a whole.
    path = write(tmp_path, "[heading_pid]\nkp_pct_per_deg = 0.9\n[gps_filter]\nalpha = 2.0\n")
    before = load_params()
    with pytest.raises(ParamError):
        load_params(path)
    assert load_params() == before


def test_gcs_names_fit_mavlink():
    names = gcs_parameters(load_params())
    assert names["HDG_KP"] == load_params().heading_pid.kp_pct_per_deg
    assert names["LPF_ALPHA"] == 0.8 and names["WP_ARRIVE_M"] == 2.5
    assert all(len(n) <= 16 for n in names)


# --- the one schema: declared on the dataclasses, derived everywhere ----------------------

#: The ground-station names before the cruise speed and the [autopilot] section became
#: parameters, in their order: ground stations and saved parameter lists keep working.
GCS_NAMES_KEPT = [
    "HDG_KP", "HDG_KI", "HDG_KD", "HDG_OUT_MAX", "HDG_I_MAX", "HDG_D_ON_MEAS", "LPF_ALPHA", "WP_ARRIVE_M",
    "OBS_ETA1_DEG", "OBS_ETA2_M", "OBS_RMIN_M", "OBS_RMAX_M", "OBS_SPLIT", "OBS_FILL_GAP", "ZONE_DETECT_M",
    "ZONE_CLEAR_M", "ZONE_HYST_DEG", "ZONE_MARGIN_M", "ZONE_MARGIN_MIN", "ZONE_LOOK_M", "ZONE_LOOK_MIN", "ZONE_TTC_S",
    "ZONE_STOP_GAP_M", "ZONE_SLOW_CLR_M", "ZONE_STOP_CLR_M", "TILT_ENABLE", "TILT_LIDAR_H_M", "TILT_WATER_MARG",
    "TILT_SCAN_DLY_S", "TRK_ENABLE", "TRK_MAX_EXT_M", "TRK_GATE_M", "TRK_MIN_HITS", "TRK_MIN_SPD", "TRK_MIN_TRAVEL",
    "TRK_HORIZON_S", "TRK_MARGIN_M", "THR_MIN_PCT", "THR_MAX_PCT", "THR_CORR_MARG", "THR_TURN_SLOW", "ACT_PWM_MIN",
    "ACT_PWM_TRIM", "ACT_PWM_MAX", "ACT_PORT_REV", "ACT_STBD_REV", "ACT_RESEND_HZ", "ENG_RC_CHAN", "ENG_RC_THRESH",
    "FS_LIDAR_S", "FS_GPS_S", "FS_FC_HB_S",
]


def _leaf_fields(cls, prefix=()):
    for f in fields(cls):
        spec = f.metadata.get("param")
        nested = f.metadata.get("section") or f.metadata.get("subsection")
        assert spec is not None or nested is not None, f"{cls.__name__}.{f.name} carries no declaration"
        if nested is not None:
            assert issubclass(nested, ParamSet)
            yield from _leaf_fields(nested, prefix + (f.name,))
        else:
            yield prefix + (f.name,), spec


def test_the_schema_covers_every_field_of_every_section():
    leaves = list(_leaf_fields(CompanionParams))
    in_file = {path for path, spec in leaves if spec.in_file}
    derived = {(e.section,) + e.path for keys in SCHEMA.values() for e in keys.values()}
    assert derived == in_file
    assert len(derived) == sum(len(keys) for keys in SCHEMA.values()) == 148
    assert [path for path, spec in leaves if not spec.in_file] == [("failsafe", "use_lidar")]  # set by --lidar
    for keys in SCHEMA.values():
        for e in keys.values():
            assert e.spec.doc and e.spec.cite, e.name
            assert e.default() == e.value(CompanionParams())
    assert SCHEMA["thrust"]["n0_distances_m"].path == ("schedule", "distances_m")  # the file's name for a nested field
    assert SCHEMA["thrust"]["min_pct"].path == ("limits", "min_pct")
    assert SCHEMA["gps_filter"]["alpha"].spec.cite.startswith("paper: section 3.3")
    assert SCHEMA["heading_pid"]["kp_pct_per_deg"].spec.cite.startswith("paper: Table 2")


def test_the_ground_station_table_is_derived_and_keeps_its_names():
    names = [e.gcs for e in GCS_ENTRIES]
    assert [n for n in names if n in GCS_NAMES_KEPT] == GCS_NAMES_KEPT  # all kept, in their order
    added = [n for n in names if n not in GCS_NAMES_KEPT]
    assert added[0] == "ZONE_CRUISE_SPD" and all(n.startswith("AP_") for n in added[1:-14]) and len(names) == 90
    assert added[-14:-8] == ["AIS_ENABLE", "AIS_TIMEOUT_S", "AIS_FUSE_GATE_M", "AIS_PLAN", "AIS_CPA_M", "AIS_CPA_HOR_S"]
    assert added[-8:] == ["COLREG_ENABLE", "COLREG_HEADON", "COLREG_RANGE_M", "COLREG_PASS_M", "COLREG_ALTER",
                          "COLREG_SO_TCPA", "COLREG_LID_SPD", "COLREG_SWEEP_S"]
    assert len(set(names)) == len(names) and max(map(len, names)) <= 16
    scalar = {e.gcs for keys in SCHEMA.values() for e in keys.values() if e.gcs}
    assert scalar == set(names)
    assert all(e.spec.kind in ("float", "int", "bool") for e in GCS_ENTRIES)


def test_the_autopilot_section_keeps_the_former_constants():
    # companion/autopilot.py's module constants, before they became parameters
    assert AutopilotParams() == AutopilotParams(
        brake_until_m_s=0.15, brake_pct_per_m_s=30.0, brake_max_pct=40.0, brake_max_s=4.0, brake_decel_m_s2=0.7,
        overspeed_m_s=0.2, approach_ramp_m=4.0, approach_min_fraction=0.3, fence_reach_m=10.0,
        turn_after_stop_deg=45.0, turn_speed_m_s=0.4, stuck_s=8.0, stuck_speed_m_s=0.25, stuck_error_deg=20.0,
        back_out_s=3.0, back_out_pct=-25.0, back_out_free_m=1.5, back_out_sector_deg=30.0, hold_inner_fraction=0.5,
        hold_speed_m_s=0.4, hold_gain_1_s=0.5)
    assert load_params().autopilot == AutopilotParams()  # boat.toml lists them at their defaults
    assert load_params(PAPER_PATH).autopilot == AutopilotParams()


def test_dumped_params_load_back_equal(tmp_path):
    for source in (load_params(), load_params(PAPER_PATH), CompanionParams()):
        path = write(tmp_path, dump_params(source))
        assert load_params(path) == source


@pytest.mark.parametrize("entry", [e for keys in SCHEMA.values() for e in keys.values()], ids=lambda e: e.name)
def test_every_bad_parameter_is_one_param_error(entry):
    """Out of range (or of the wrong type) from the file, and from code, is ParamError with its name."""
    spec = entry.spec
    bad = {"float": (spec.hi + 1.0) if spec.hi is not None else -1e9, "int": (int(spec.hi) + 1) if spec.hi is not None else -1,
           "bool": 2, "str": "nonsense", "floats": [float("nan")], "sectors": [[1.0]]}[spec.kind]
    text = f"[{entry.section}]\n{entry.key} = 0\n"
    with pytest.raises(ParamError) as info:
        params_from_mapping({entry.section: {entry.key: bad}}, "p.toml", text)
    assert (info.value.file, info.value.line, info.value.name) == ("p.toml", 2, entry.name)
    owner_field = {f.name for f in fields(entry.owner)}
    assert entry.attr in owner_field
    with pytest.raises(ParamError) as info:
        entry.owner(**{entry.attr: bad})
    assert (info.value.file, info.value.line, info.value.name) == (None, None, f"{entry.owner.__name__}.{entry.attr}")


def test_a_dataclass_built_in_code_refuses_with_its_field():
    with pytest.raises(ParamError) as info:
        HeadingGains(kp_pct_per_deg=-1.0)
    err = info.value
    assert (err.file, err.line, err.name) == (None, None, "HeadingGains.kp_pct_per_deg")
    assert str(err) == "HeadingGains.kp_pct_per_deg: -1.0 is outside [0.0, 10.0]"
    assert isinstance(err, ValueError)
    again = pickle.loads(pickle.dumps(err))  # across the campaign's worker processes
    assert (type(again), str(again), again.name) == (ParamError, str(err), err.name)
    assert HeadingGains(kp_pct_per_deg=1).kp_pct_per_deg == 1.0 and type(HeadingGains(kp_pct_per_deg=1).kp_pct_per_deg) is float
    assert replace(ZoneParams(), margin_levels=4.0).margin_levels == 4  # an integral float is the int


@pytest.mark.parametrize("key, good, bad, reason", [
    ("margin_levels", 16, 17, r"17 is outside \[1, 16\]"),  # the planner's check was 1..16, the file's 1..20
    ("heading_step_deg", 10.0, 12.0, r"12.0 is outside \[0.1, 10.0\]"),  # was <= 10 in code, <= 30 in the file
    ("heading_step_deg", 0.5, 7.0, "must divide 360"),
    ("los_lookahead_m", 0.0, -1.0, r"-1.0 is outside \[0.0, 100.0\]"),  # 0 (straight at the waypoint) was refused by the file
])
def test_the_former_disagreements_are_settled(tmp_path, key, good, bad, reason):
    p = load_params(write(tmp_path, f"[safety_zone]\n{key} = {good}\n"))
    assert getattr(p.safety_zone, key) == good == getattr(ZoneParams(**{key: good}), key)
    with pytest.raises(ParamError, match=reason) as from_file:
        load_params(write(tmp_path, f"[safety_zone]\n{key} = {bad}\n"))
    with pytest.raises(ParamError, match=reason) as from_code:
        ZoneParams(**{key: bad})
    assert from_file.value.reason == from_code.value.reason
    assert from_file.value.line == 2


def test_check_params_cli_exits_2_with_one_line(tmp_path, capsys):
    bad = write(tmp_path, "[heading_pid]\nkp_pct_per_deg = 0.5\n[safety_zone]\nmargin_levels = 20\n")
    assert companion_main(["params", "--params", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err == f"companion params: error: {bad}:4: safety_zone.margin_levels: 20 is outside [1, 16]\n"
    assert companion_main(["params"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1].startswith("148 parameters, 90 settable from a ground station")
    assert any(line.startswith("autopilot.stuck_s") and "[AP_STUCK_S]" in line and "8.0 s" in line for line in out)


@pytest.mark.parametrize("command", ["params", "run"])
def test_a_bad_file_stops_the_command_as_a_process(tmp_path, command):
    bad = write(tmp_path, "[autopilot]\nbrake_max_pct = 140\n")
    extra = ["--fc", "tcp:127.0.0.1:9"] if command == "run" else []  # refused before any connection
    done = subprocess.run([sys.executable, "-m", "companion.cli", command, *extra, "--params", str(bad)],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        f"companion {command}: error: {bad}:2: autopilot.brake_max_pct: 140.0 is outside [0.0, 100.0]"]


def test_docs_list_every_parameter_as_the_command_prints_them(capsys):
    assert companion_main(["params", "--markdown"]) == 0
    table = capsys.readouterr().out.strip()
    doc = (ROOT / "docs" / "parameters.md").read_text(encoding="utf-8")
    assert table in doc, "docs/parameters.md is stale: paste `companion params --markdown`"
    assert table.count("\n") == 2 + 148 - 1
