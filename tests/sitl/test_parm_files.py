"""Parameter files from the world loaded into the SITL (``boat-sitl --params``).

The files in ``tests/data/ardupilot-parm`` (see its README) were saved from a real boat
(BlueBoat, ArduRover 4.5: 963 names) or ship with ArduPilot's own SITL.  Loading sets the
names the SITL models and skips the others with one warning; a malformed line stops the
load with ``file:line`` and applies nothing.
"""
from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.fc_params import ParamFileError, ParamStore

DATA = Path(__file__).resolve().parents[1] / "data" / "ardupilot-parm"
BLUEBOAT = DATA / "BlueBoat120.params"


def test_a_full_saved_boat_file_sets_what_is_modelled_and_warns_once(caplog: pytest.LogCaptureFixture) -> None:
    p = ParamStore()
    p.apply({"MAV_GCS_SYSID": 200, "RC_OVERRIDE_TIME": 1.0, "MAV_SYSID": 7})
    with caplog.at_level(logging.INFO, logger="sitl.fc_params"):
        result = p.load_parm(BLUEBOAT)
    assert (result.applied, len(result.skipped)) == (222, 741)
    assert result.applied + len(result.skipped) == 963  # every name of the file, each once
    assert {"BATT_MONITOR", "EK3_ENABLE", "COMPASS_DEC", "WP_PIVOT_ANGLE"} <= set(result.skipped)
    assert not {"SYSID_MYGCS", "RC_OVERRIDE_TIME", "SERVO1_FUNCTION", "ARMING_CHECK"} & set(result.skipped)
    # the old names (SYSID_MYGCS, SYSID_THISMAV, ARMING_CHECK) reach the current ones
    assert (p.get("MAV_GCS_SYSID"), p.get("SYSID_MYGCS"), p.get("MAV_SYSID")) == (255, 255, 1)
    assert p.get("RC_OVERRIDE_TIME") == 3.0
    assert (p.get("SERVO1_FUNCTION"), p.get("SERVO3_FUNCTION"), p.get("SERVO3_REVERSED")) == (74, 73, 1)
    assert (p.get("SERVO1_TRIM"), p.get("FS_ACTION"), p.get("FS_GCS_ENABLE"), p.get("FS_TIMEOUT")) == (1510, 4, 2, 5.0)
    assert p.get("MOT_THST_ASYM") == pytest.approx(1.6) and p.get("PILOT_STEER_TYPE") == 3
    assert p.get("ARMING_CHECK") == 4124
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert warnings[0].getMessage() == (
        f"{BLUEBOAT}: set 222 parameters; skipped 741 this SITL does not model: ACRO_TURN_RATE, AHRS_COMP_BETA, "
        "AHRS_EKF_TYPE, AHRS_GPS_GAIN, AHRS_GPS_MINSATS, AHRS_GPS_USE, AHRS_OPTIONS, AHRS_ORIENTATION, AHRS_RP_P, "
        "AHRS_TRIM_X and 731 more")


def test_ardupilot_rover_sitl_defaults() -> None:
    p = ParamStore()
    result = p.load_parm(DATA / "rover.parm")
    assert result.skipped[0] == "BATT_MONITOR"  # line 3, which used to stop the load
    assert (result.applied, len(result.skipped)) == (21, 20)
    assert (p.get("ATC_SPEED_P"), p.get("CRUISE_SPEED"), p.get("CRUISE_THROTTLE")) == (pytest.approx(0.1), 5.0, 30)
    assert (p.get("MODE3"), p.get("MODE4"), p.get("MODE5")) == (11, 10, 2)
    assert (p.get("RC1_MIN"), p.get("SERVO3_MAX"), p.get("WP_RADIUS")) == (1000, 2000, 3.0)


def test_mission_planner_format_with_crlf() -> None:
    p = ParamStore()
    assert b"\r\n" in (DATA / "Boogie-board-boat.param").read_bytes()
    result = p.load_parm(DATA / "Boogie-board-boat.param")
    assert result.skipped == ("ATC_SPEED_I", "ATC_TURN_MAX_G") and result.applied == 11
    assert (p.get("SERVO1_FUNCTION"), p.get("SERVO3_FUNCTION"), p.get("MOT_THR_MIN")) == (73, 74, 5)
    assert (p.get("CRUISE_SPEED"), p.get("ATC_STR_RAT_MAX"), p.get("WP_SPEED")) == (pytest.approx(1.9), 200.0, 1.5)


def test_a_malformed_line_stops_the_load_and_applies_nothing() -> None:
    p = ParamStore()
    p.set("FRAME_CLASS", 1)
    path = DATA / "motorboat-b9099f7.parm"
    with pytest.raises(ParamFileError) as info:
        p.load_parm(path)
    assert str(info.value) == f"{path}:2: expected 'NAME VALUE', got 'SIM_TIDE_0.5'"
    assert p.get("FRAME_CLASS") == 1  # line 1 (FRAME_CLASS 2) was not applied either
    fixed = p.load_parm(DATA / "motorboat.parm")
    assert p.get("FRAME_CLASS") == 2 and fixed.skipped == ("SIM_TIDE_SPEED", "SIM_WIND_SPD", "SIM_WIND_T", "SIM_WAVE_ENABLE")


def test_strict_refuses_unknown_names() -> None:
    with pytest.raises(ParamFileError, match=r"rover\.parm:3: unknown parameter BATT_MONITOR"):
        ParamStore().load_parm(DATA / "rover.parm", strict=True)


def test_a_name_repeated_is_listed_once_and_the_last_value_wins() -> None:
    p = ParamStore()
    result = p.load_parm_text("WP_RADIUS 3\nFOO_BAR 1\nWP_RADIUS 4\nFOO_BAR 2\n", "r.parm")
    assert result.skipped == ("FOO_BAR",) and result.applied == 2 and p.get("WP_RADIUS") == 4.0
    assert result.warning() == "r.parm: set 2 parameters; skipped 1 this SITL does not model: FOO_BAR"
    assert ParamStore().load_parm_text("WP_RADIUS 3\n", "r.parm").warning() is None


@pytest.mark.slow
def test_the_sitl_reads_back_a_saved_boat_file_over_mavlink(start_sitl) -> None:
    sitl = start_sitl(params_path=str(BLUEBOAT))
    assert sitl.sim.param_load is not None and len(sitl.sim.param_load.skipped) == 741
    gcs = sitl.gcs()
    gcs.heartbeat()
    assert gcs.wait("HEARTBEAT") is not None
    expected = {"MAV_GCS_SYSID": 255, "RC_OVERRIDE_TIME": 3.0, "SERVO1_FUNCTION": 74, "SERVO3_FUNCTION": 73,
                "SERVO3_REVERSED": 1, "FS_ACTION": 4, "FS_TIMEOUT": 5.0, "MOT_SLEWRATE": 200}
    for name, value in expected.items():
        msg = gcs.param(name)
        assert msg is not None, name
        assert msg.param_value == pytest.approx(value), name
    gcs.mav.param_request_read_send(1, 1, b"BATT_MONITOR", -1)  # skipped: the SITL does not have it
    assert gcs.wait("PARAM_VALUE", 1.0, lambda m: m.param_id == "BATT_MONITOR") is None


def _sitl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "experiments.cli", *args], capture_output=True, text=True, timeout=120)


def test_boat_sitl_command_line_warns_once_and_runs(tmp_path: Path) -> None:
    save = tmp_path / "saved.parm"
    res = _sitl("--params", str(BLUEBOAT), "--param-save", str(save), "--duration", "1", "--fast", "--serial", "none",
                "--mavlink", "udpout:127.0.0.1:9")
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if "WARNING" in line]
    assert len(warnings) == 1 and "set 222 parameters; skipped 741" in warnings[0], res.stderr
    assert "Traceback" not in res.stderr


def test_boat_sitl_command_line_refuses_a_malformed_line() -> None:
    path = DATA / "motorboat-b9099f7.parm"
    res = _sitl("--params", str(path), "--duration", "1", "--fast", "--serial", "none")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [f"boat-sitl: error: {path}:2: expected 'NAME VALUE', got 'SIM_TIDE_0.5'"]


def test_a_file_that_is_not_utf8_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "latin1.parm"
    path.write_bytes(b"WP_RADIUS 3\n# r\xe9glage\nFS_ACTION 1\n")
    with pytest.raises(ParamFileError, match=r"latin1\.parm:2: not UTF-8 text"):
        ParamStore().load_parm(path)


def test_a_byte_order_mark_is_not_part_of_the_first_name(tmp_path: Path) -> None:
    path = tmp_path / "notepad.parm"
    path.write_bytes(b"\xef\xbb\xbfWP_RADIUS,3.5\r\nFS_ACTION,1\r\n")
    p = ParamStore()
    assert p.load_parm(path).applied == 2 and p.get("WP_RADIUS") == 3.5
