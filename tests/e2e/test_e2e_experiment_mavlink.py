"""``boat-sitl experiment towing-tank-1 --mavlink``: the towing tank over real MAVLink.

One real command line: the experiment starts ``boat-sitl --fast --lockstep`` and
``companion run`` as processes (loopback TCP and the LiDAR pty), figures the run from
the SITL's ground truth and prints it next to the in-process run of the same seed.
"""
from __future__ import annotations

import json
import subprocess

import pytest

from e2e_harness import BIN

pytestmark = pytest.mark.slow

KEYS = ("reached", "collisions", "min_clearance_m", "time_s", "max_heading_error_deg")


@pytest.fixture(scope="module")
def towing_tank_1() -> tuple[dict, str]:
    proc = subprocess.run([str(BIN / "boat-sitl"), "experiment", "towing-tank-1", "--mavlink", "--json", "--seed", "3"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout), proc.stderr


def test_both_paths_report_the_scenario_keys(towing_tank_1: tuple[dict, str]) -> None:
    result, _ = towing_tank_1
    assert result["path"] == "mavlink"
    for key in KEYS:
        assert key in result, key
        assert key in result["in_process"], key
    assert result["companion_status"] == 0


def test_the_tank_is_crossed_without_touching_anything_over_mavlink(towing_tank_1: tuple[dict, str]) -> None:
    result, _ = towing_tank_1
    assert result["reached"] is True
    assert result["collisions"] == 0
    assert result["min_clearance_m"] > 0.0
    assert result["in_process"]["reached"] is True and result["in_process"]["collisions"] == 0
    # the same boat and autopilot: the two paths take about as long to the goal
    assert abs(result["time_to_goal_s"] - result["in_process"]["time_to_goal_s"]) < 10.0


def test_it_ran_in_lockstep_faster_than_real_time_and_showed_progress(towing_tank_1: tuple[dict, str]) -> None:
    result, stderr = towing_tank_1
    assert result["fast_time_factor"] is not None and result["fast_time_factor"] > 1.0
    assert "s simulated" in stderr and "mode" in stderr  # the progress line
