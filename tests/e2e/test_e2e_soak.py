"""A short soak (``boat-sitl experiment soak``): four kinds of fault, one after the other,
on the buoy loop in fast time over real MAVLink and the LiDAR's pty.

The full figures (two simulated hours, every kind of fault) come from the experiment
itself (README, reliability table); this run keeps its machinery honest in CI.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from e2e_harness import BIN
from experiments.common import ExperimentError
from experiments.soak import FAULT_KINDS, neutral_deadline_s, parse_fc_params, run_soak, schedule

pytestmark = pytest.mark.slow
KINDS = ("lidar_silent", "link_drop", "fc_reboot", "corrupt")


def test_faults_are_spread_one_per_slot_every_kind_alike() -> None:
    faults = schedule(np.random.default_rng(3), 2 * 3600.0, 4.0)
    assert len(faults) == 70  # slots of 3600 / (4 x 9) = 100 s after the 120 s warm-up: (7200 - 120) // 100
    counts = {k: sum(f.kind == k for f in faults) for k in FAULT_KINDS}
    assert max(counts.values()) - min(counts.values()) <= 1
    times = [f.t_s for f in faults]
    assert times == sorted(times) and times[0] >= 120.0
    slot = 3600.0 / (4.0 * len(FAULT_KINDS))
    for k, f in enumerate(faults):  # each in its own slot, with room to end and resume
        assert 120.0 + k * slot <= f.t_s and f.t_s + f.duration_s <= 120.0 + (k + 1) * slot


def test_failsafe_deadlines_from_the_parameters() -> None:
    fc = {"MOT_SLEWRATE": 100.0, "RC_OVERRIDE_TIME": 3.0}
    companion = {"lidar_timeout_s": 0.5, "gps_timeout_s": 2.0}
    assert neutral_deadline_s("link_drop", fc, companion) == pytest.approx(3.0 + 0.1 + 1.0)
    assert neutral_deadline_s("lidar_silent", fc, companion) == pytest.approx(0.5 + 0.1 + 1.0)
    assert neutral_deadline_s("lidar_silent", {**fc, "MOT_SLEWRATE": 50.0}, companion) == pytest.approx(2.6)
    assert neutral_deadline_s("fc_reboot", fc, companion) == pytest.approx(0.1)
    assert neutral_deadline_s("gps_jump", fc, companion) is None


def test_flight_controller_parameters_for_the_soak_are_checked() -> None:
    assert parse_fc_params(["rc_override_time=1", "MOT_SLEWRATE = 50"]) == {"RC_OVERRIDE_TIME": 1.0, "MOT_SLEWRATE": 50.0}
    for bad in (["RC_OVERRIDE_TIME"], ["RC_OVERRIDE_TIME=nan"], ["=1"], ["RC_OVERRIDE_TIME=one"]):
        with pytest.raises(ExperimentError, match="NAME=VALUE"):
            parse_fc_params(bad)
    with pytest.raises(ExperimentError, match="NOPE_X"):  # before anything starts
        run_soak(0.01, fc_param_values={"NOPE_X": 1.0}, progress=False)


def test_a_short_soak_holds_every_invariant(tmp_path: Path) -> None:
    png = tmp_path / "soak.png"
    out = subprocess.run([str(BIN / "boat-sitl"), "experiment", "soak", "--hours", "0.09", "--per-hour", "18",
                          "--kinds", ",".join(KINDS), "--seed", "1", "--json", "--plot", str(png)],
                         capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"plot: {png}" in out.stderr and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = json.loads(out.stdout)
    print({k: r[k] for k in ("sim_hours", "wall_s", "faults", "neutral_delay_max_s", "resume_delay_max_s",
                             "latency_p99_ms", "laps")})
    assert r["faults"] == {k: 1 for k in KINDS}, r["schedule"]
    assert r["violations"] == [] and r["collisions"] == 0 and r["exceptions"] == [], r
    assert r["fc_reboots"] == 1 and r["rearms"] >= 1  # booted afresh, armed again by the ground station
    assert set(r["neutral_delay_max_s"]) == {"lidar_silent", "link_drop", "fc_reboot"}
    # the FC lets the last override go after its RC_OVERRIDE_TIME (the boat's file: 1 s), + a loop + the slew
    assert r["fc_params"]["RC_OVERRIDE_TIME"] == 1.0
    assert r["neutral_delay_max_s"]["link_drop"] <= 1.0 + 0.1 + 1.0 and r["neutral_delay_max_s"]["lidar_silent"] <= 1.6
    assert set(r["resume_delay_max_s"]) == set(KINDS)
    assert r["laps"] >= 1 and r["sim_hours"] == pytest.approx(0.09, abs=0.002)
    # the memory samples behind the growth, each simulated minute from the 2-minute warm-up on
    times = [t for t, _ in r["rss_mb"]]
    assert times[0] >= 120.0 and len(times) >= 3
    assert all(b - a == pytest.approx(60.0, abs=1.0) for a, b in zip(times, times[1:]))
    assert (r["rss_mb"][0][1], r["rss_mb"][-1][1]) == pytest.approx((r["rss_start_mb"], r["rss_end_mb"]), abs=0.05)


def test_the_memory_trend_is_the_least_squares_line_per_hour() -> None:
    from experiments.soak import rss_trend

    # 100, 101.5, 101, 103 MB at 0, 1, 2, 3 h: slope = sum((h - 1.5)(y - 101.375)) / sum((h - 1.5)^2)
    # = (2.0625 - 0.0625 - 0.1875 + 2.4375) / 5 = 0.85 MB/h, at 0 h 101.375 - 0.85 * 1.5 = 100.1 MB
    samples = np.array([[0.0, 100.0], [3600.0, 101.5], [7200.0, 101.0], [10800.0, 103.0]])
    assert rss_trend(samples) == pytest.approx((0.85, 100.1))
    assert rss_trend(samples[:2]) is None


def test_a_contact_names_the_fault_that_came_before_it() -> None:
    from experiments.soak import Fault, fault_before

    faults = (Fault(100.0, "lidar_silent", 5.0, 1), Fault(5336.0, "gps_lost", 14.4, 2), Fault(5400.0, "corrupt", 12.0, 3))
    assert fault_before(faults, 5347.4) == "gps_lost at 5336.0 s, 11.4 s before, for 14.4 s"
    assert fault_before(faults, 5400.0) == "corrupt at 5400.0 s, 0.0 s before, for 12.0 s"
    assert fault_before(faults, 5366.1) is None  # 30.1 s after the last one
    assert fault_before(faults, 50.0) is None  # before any


def test_the_waypoint_judge_on_hand_made_rows() -> None:
    # A square of four waypoints, radius 2.5 m; the truth sampled every second of host time.
    from types import SimpleNamespace

    from experiments.soak import ARRIVAL_SLACK_M, _waypoint_violations

    sc = SimpleNamespace(mission_ned_m=((0.0, 0.0), (30.0, 0.0), (30.0, 30.0), (0.0, 30.0)), arrival_radius_m=2.5)
    truth = [(1000.0 + k, float(k), 30.0 - 7.0 + 0.5 * k, 0.0) for k in range(20)]  # (host, t, north, east)

    def rows(*targets_at: tuple[int, float]) -> list[dict[str, str]]:
        return [{"waypoint": str(wp), "host_time_s": str(1000.0 + h)} for wp, h in targets_at]

    assert ARRIVAL_SLACK_M == 3.5
    # target 1 -> 2 when the true boat is 7 - 0.5 h m short of waypoint 2 (index 1)
    assert _waypoint_violations(rows((1, 0.0), (2, 2.0)), truth, sc) == []  # 6.0 m: within 2.5 + 3.5
    (late,) = _waypoint_violations(rows((1, 0.0), (1, 0.0), (2, 0.0)), truth, sc)
    assert late == {"t_s": 0.0, "kind": "waypoint 2 taken as reached 7.0 m from it"}
    (skip,) = _waypoint_violations(rows((1, 0.0), (3, 15.0)), truth, sc)
    assert skip["kind"] == "waypoint skipped: target 2 -> 4" and skip["t_s"] == 15.0
