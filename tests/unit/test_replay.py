"""``companion replay`` without a SITL: hand-made runs, bags written with ``rosbags``, bad input.

A hand-made run: a boat at rest 10 m south of its only waypoint, heading north, a wall
3 m ahead from 30° to port to 30° to starboard.  Its records are written as the runtime
writes them (:class:`companion.io.replay_log.ReplayLogWriter`, the scan log) and as ROS
bags (:mod:`ros_bags`).
"""
from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.autopilot import AutopilotState, autopilot_step
from companion.cli import main
from companion.frames import LocalNedFrame
from companion.io.mission_io import GeoMission, GeoWaypoint, mission_in_frame
from companion.io.params import load_params, params_from_mapping, params_to_mapping
from companion.io.replay_log import ReplayLogError, ReplayLogWriter, load_run, mission_to_dict, read_replay_log
from companion.io.ros_bag import read_bag
from companion.io.scan_log import ScanLogWriter
from companion.replay import replay_records
from companion.sensor_intake import SensorIntake
from tests.ros_bags import write_bag


HOME = (35.1, 129.1)
FRAME = LocalNedFrame(*HOME)
START_NED_M = (-10.0, 0.0)
GOAL = GeoWaypoint(*(float(v) for v in FRAME.to_geodetic(0.0, 0.0)))
ANGLES = np.arange(0.0, 360.0, 1.0)
RANGES = np.where((ANGLES <= 30.0) | (ANGLES >= 330.0), 3.0 / np.cos(np.radians(ANGLES)), np.nan)  # a wall 3 m ahead


def _records(n_scans: int = 20) -> list[list[Any]]:
    """Samples of the boat at rest: attitude and acceleration at 50 Hz, a fix and a scan at 10 Hz."""
    lat, lon = (float(v) for v in FRAME.to_geodetic(*START_NED_M))
    out: list[list[Any]] = []
    for k in range(n_scans * 5):
        t = 1.0 + 0.02 * k
        out.append(["att", t, 0.0, 0.0, 0.0, 0.0])
        out.append(["accel", t, 0.0, 0.0])
        if k % 5 == 4:
            out.append(["gps", t, lat, lon, 0.0])
            out.append(["scan", t, ANGLES, RANGES])
            out.append(["step", t])
    return out


def _write_run(tmp_path: Path, n_scans: int = 20) -> Path:
    """The hand-made run as the runtime logs it, its decisions computed by the cores directly."""
    params = load_params(None)
    geo = GeoMission((GOAL,), GeoWaypoint(*HOME))
    stem = tmp_path / "companion-20260101-000000"
    log = ReplayLogWriter(stem.with_name(stem.name + ".replay.jsonl.gz"))
    scans = ScanLogWriter(stem.with_name(stem.name + ".scans.csv.gz"))
    log.write("start", {"use_lidar": True})
    log.write("params", params_to_mapping(params))
    log.write("mission", mission_to_dict(geo))
    intake = SensorIntake(params.gps_filter.alpha)
    intake.set_frame(FRAME)
    mission = mission_in_frame(geo, FRAME.to_ned)
    state = AutopilotState()
    for rec in _records(n_scans):
        kind, t = rec[0], rec[1]
        if kind == "att":
            intake.on_attitude(*rec[1:])
        elif kind == "accel":
            intake.on_accel(*rec[1:])
        elif kind == "gps":
            intake.on_fix(*rec[1:])
        elif kind == "scan":
            intake.take_scan(t, rec[2], rec[3], params.lidar_tilt.scan_delay_s)
            scans.write(t, 0.0, rec[2], rec[3])
            log.write("scan", t)
            continue
        else:
            inputs = intake.inputs(t, params.estimation.position_source)
            assert inputs is not None
            state, out = autopilot_step(state, inputs, mission, params)
            log.write("step", t, 1, out.mode, out.thrust.port_pct, out.thrust.stbd_pct, out.desired_heading_deg,
                      out.n0_pct, out.waypoint_index, out.arrived_at, {"1": 1500, "3": 1500})
            continue
        log.write(*rec)
    log.close()
    scans.close()
    return stem.with_name(stem.name + ".replay.jsonl.gz")


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    status = main(["replay", *args])
    out, err = capsys.readouterr()
    return status, out, err


def test_the_parameters_go_to_the_log_and_back() -> None:
    for path in (None, Path(__file__).resolve().parents[2] / "params" / "paper.toml"):
        params = load_params(path)
        assert params_from_mapping(json.loads(json.dumps(params_to_mapping(params)))) == params


def test_a_hand_made_run_replays_to_its_own_decisions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = _write_run(tmp_path)
    status, out, err = _run(capsys, str(csv_path), "--json")
    assert status == 0, err
    d = json.loads(out)
    assert d["steps"] == 20 and d["same_command_rate"] == 1.0 and d["max_heading_diff_deg"] == 0.0
    assert d["duration_s"] == pytest.approx(1.9)
    assert [c["mode"] for c in d["mode_changes"]] == ["avoid"]  # the wall is inside the detection range


def test_a_wall_ahead_turns_the_boat_in_the_replay(tmp_path: Path) -> None:
    records, _ = load_run(_write_run(tmp_path))
    result = replay_records(records)
    last = result.kept
    assert last is not None and last.out.nearest_obstacle_m == pytest.approx(3.0)
    # heading north with the wall across 60° ahead: the desired heading leaves it by more than 30°
    assert abs(((last.out.desired_heading_deg or 0.0) + 180.0) % 360.0 - 180.0) > 30.0


def test_a_killed_run_replays_up_to_where_its_log_ends(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = replay_path = _write_run(tmp_path)
    data = replay_path.read_bytes()
    replay_path.write_bytes(data[: len(data) * 2 // 3])  # a run killed mid-write: no gzip trailer
    records, truncated = read_replay_log(replay_path)
    assert truncated and records
    status, out, err = _run(capsys, str(csv_path), "--json")
    assert status == 0, err
    d = json.loads(out)
    assert d["truncated"] is True and 0 < d["steps"] < 20 and d["same_command_rate"] == 1.0


def test_a_file_that_is_not_a_replay_log_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "x.replay.jsonl.gz"
    bad.write_bytes(gzip.compress(b'["something", 2]\n'))
    with pytest.raises(ReplayLogError, match="line 1|:1:"):
        read_replay_log(bad)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_a_bag_of_the_run_gives_the_same_samples(tmp_path: Path, kind: str) -> None:
    bag = write_bag(tmp_path / ("run.bag" if kind == "ros1" else "run"), _records(), kind)
    rec = read_bag(bag)
    assert rec.topics == {"scan": "/scan", "fix": "/gps/fix", "imu": "/imu/data"}
    assert rec.counts == {"scan": 20, "fix": 20, "imu": 100}
    att = [r for r in rec.records if r[0] == "att"]
    assert att[0][1] == 0.0  # bag time from its first message
    assert all(abs(r[2]) < 1e-9 and abs(r[5]) < 1e-9 for r in att)  # heading north, level
    scans = [r for r in rec.records if r[0] == "scan"]
    np.testing.assert_allclose(scans[0][2], ANGLES, atol=1e-4)  # float32 on the wire
    np.testing.assert_allclose(scans[0][3], RANGES, rtol=1e-6)


def test_a_bag_replays_open_loop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "run.bag", _records(), "ros1")
    status, out, err = _run(capsys, str(bag), "--json")
    assert status == 0, err
    d = json.loads(out)
    assert d["source"] == "bag" and d["steps"] == 20
    assert d["same_command_rate"] is None and d["max_heading_diff_deg"] is None and d["recorded_arrivals"] is None
    assert [c["mode"] for c in d["mode_changes"]] == ["avoid"]
    status, out, err = _run(capsys, str(bag))
    assert status == 0 and "open loop" in out


# -- bad input: one line on stderr, status 2 --------------------------------------------------------
def _one_error_line(status: int, err: str, *fragments: str) -> None:
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("companion replay: error: "), err
    for f in fragments:
        assert f in lines[0], lines[0]


def test_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, _, err = _run(capsys, str(tmp_path / "nope.csv"))
    _one_error_line(status, err, "nope.csv", "no such file")


def test_a_csv_without_its_replay_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = tmp_path / "companion-1.csv"
    csv_path.write_text("t_s\n1.0\n", encoding="utf-8")
    status, _, err = _run(capsys, str(csv_path))
    _one_error_line(status, err, "companion-1.replay.jsonl.gz")


def test_a_bag_without_laser_scan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "noscan.bag", _records(), "ros1", roles=("fix", "imu"))
    status, _, err = _run(capsys, str(bag))
    _one_error_line(status, err, "noscan.bag", "no sensor_msgs/LaserScan topic", "/gps/fix")


def test_an_unknown_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "run", _records(), "mcap")
    status, _, err = _run(capsys, str(bag), "--topic-scan", "/lidar")
    _one_error_line(status, err, "no topic '/lidar'", "/scan")
    status, _, err = _run(capsys, str(bag), "--topic-imu", "/scan")
    _one_error_line(status, err, "'/scan' is sensor_msgs/msg/LaserScan, not sensor_msgs/msg/Imu")


def test_a_file_that_is_no_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "junk.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    status, _, err = _run(capsys, str(bag))
    _one_error_line(status, err, "junk.bag", "not a readable ROS bag")


def test_topics_are_for_bags_and_at_needs_a_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = _write_run(tmp_path)
    status, _, err = _run(capsys, str(csv_path), "--topic-scan", "/scan")
    _one_error_line(status, err, "ROS bag")
    status, _, err = _run(capsys, str(csv_path), "--at", "3")
    _one_error_line(status, err, "--plot")


@pytest.mark.parametrize("speed", ["0", "-1", "nan", "fast"])
def test_a_bad_speed(speed: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["replay", "x.csv", "--speed", speed])
    assert exc.value.code == 2
    assert "--speed" in capsys.readouterr().err


def test_the_decisions_of_each_step(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path = _write_run(tmp_path)
    out_csv = tmp_path / "decisions.csv"
    status, _, err = _run(capsys, str(csv_path), "--decisions", str(out_csv))
    assert status == 0, err
    lines = out_csv.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("t_s,mode,north_m,east_m,heading_deg,desired_heading_deg")
    assert len(lines) == 21
    first = lines[1].split(",")
    assert first[1] == "avoid" and float(first[2]) == pytest.approx(START_NED_M[0], abs=0.01)
    assert first[-1] == "1"  # the same command as recorded
    assert math.isfinite(float(first[5]))
