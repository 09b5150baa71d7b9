"""The towing tank of the paper (case 1) with the LiDAR: avoid, slow down, report.

One session: ``towing-tank-1`` (40 m × 2.5 m, four boxes on alternating walls 8 m apart),
the RPLidar on the SITL's pty, ``companion run --exit-when-done``; the ground station
uploads the mission, sets MANUAL and arms.  Ground truth says whether the hull ever
touched a box; the companion's CSV says how fast it went where; the ground station says
what a proximity display would show.
"""
from __future__ import annotations

import dataclasses
import math
import re
import statistics
import subprocess

import pytest

from e2e_harness import BIN, COMPANION_COMPID, Processes, Rig, armed_rows, fnum, start_mission
from sitl.clearance import hull_clearance_m
from sitl.scenario import load_scenario

pytestmark = pytest.mark.slow

SPEEDUP = 10.0
BOXES_EAST_M = (8.0, 16.0, 24.0, 32.0)
GPS_ALLOWANCE_M = 2.0  # see test_e2e_mission: arrival is judged on GPS, truth is exact


@pytest.fixture(scope="module")
def tank(processes: Processes) -> Rig:
    # in lockstep: at x10 without it the companion fell behind the SITL on a host loaded
    # to 7-9, and a wall box was once taken as moving
    sitl = processes.sitl("tank", "towing-tank-1", SPEEDUP, extra=("--start-speedup", "1", "--lockstep"))
    gcs = processes.gcs(sitl.gcs_port)
    sitl.wait_for_lidar()
    start_mission(gcs, sitl)
    companion = processes.companion("companion", sitl.fc_url, "--lidar", str(sitl.lidar_link), "--exit-when-done",
                                    "--max-runtime", "30")
    status = companion.wait(60.0)
    sitl.stop()
    gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, {"status": status})


def test_tank_reaches_the_goal(tank: Rig) -> None:
    assert tank.notes["status"] == 0, tank.companion.stderr[-2000:]
    sc = tank.sitl.scenario
    goal = sc.mission_ned_m[-1]
    rows = armed_rows(tank.sitl.truth())
    closest = min(math.hypot(fnum(r, "north_m") - goal[0], fnum(r, "east_m") - goal[1]) for r in rows)
    assert closest < sc.arrival_radius_m + GPS_ALLOWANCE_M
    assert "Waypoint 1 of 1 reached" in tank.gcs.statustexts((1, COMPANION_COMPID))


def test_tank_hull_never_overlaps_a_box(tank: Rig) -> None:
    """Clearance between the hull outline and the boxes alone (the walls are the tank's sides)."""
    rows = armed_rows(tank.sitl.truth())
    boxes_only = dataclasses.replace(load_scenario("towing-tank-1").world, walls=())
    clearances = [hull_clearance_m(boxes_only, fnum(r, "t_s"), fnum(r, "north_m"), fnum(r, "east_m"),
                                   math.radians(fnum(r, "heading_deg"))) for r in rows]
    print(f"towing tank: min clearance to a box {min(clearances):.3f} m, to anything "
          f"{min(fnum(r, 'min_hull_clearance_m') for r in rows):.3f} m")
    assert min(clearances) > 0.0
    # and the boat did pass every box
    assert max(fnum(r, "east_m") for r in rows) > BOXES_EAST_M[-1] + 1.0


def _truth_at(truth: list[dict[str, str]]) -> dict[float, dict[str, str]]:
    """Ground-truth rows (10 Hz) by simulated time; the companion logs the autopilot's
    ``time_boot_ms``, which is the same simulated clock."""
    return {round(fnum(r, "t_s"), 1): r for r in truth}


def test_tank_slows_near_the_boxes(tank: Rig) -> None:
    """n0 beside a box (within 1.5 m along the tank) is lower than in the open stretches
    between them (more than 3 m from any box), and so is the speed the boat gets down to
    passing each box; positions and speeds from ground truth."""
    truth_rows = armed_rows(tank.sitl.truth())
    truth = _truth_at(truth_rows)
    n0_near: list[float] = []
    n0_open: list[float] = []
    for r in tank.companion.rows():
        if r["engaged"] != "1" or r["mode"] not in ("avoid", "waypoint"):
            continue
        t = truth.get(round(fnum(r, "t_s"), 1))
        if t is None:
            continue
        east = fnum(t, "east_m")
        if not BOXES_EAST_M[0] - 4.0 < east < BOXES_EAST_M[-1]:
            continue  # the start (accelerating) and the approach to the goal (slowing anyway)
        gap = min(abs(east - b) for b in BOXES_EAST_M)
        if gap < 1.5:
            n0_near.append(fnum(r, "n0_pct"))
        elif gap > 3.0:
            n0_open.append(fnum(r, "n0_pct"))
    assert len(n0_near) > 10 and len(n0_open) > 10
    # the boat carries its way: its speed falls while it passes a box, not at its front edge.
    # For the boxes after the first (the boat is still getting under way at the first):
    # the fastest it goes in the open stretch before a box, against the slowest beside it.
    def surge(lo_m: float, hi_m: float) -> list[float]:
        return [fnum(r, "surge_m_s") for r in truth_rows if lo_m < fnum(r, "east_m") < hi_m]

    drops = [max(surge(a + 3.0, b - 3.0)) - min(surge(b - 2.0, b + 2.0)) for a, b in zip(BOXES_EAST_M, BOXES_EAST_M[1:])]
    print(f"towing tank: n0 near boxes {statistics.mean(n0_near):.1f} %, open {statistics.mean(n0_open):.1f} %; "
          f"speed lost from the open stretch to beside each box {[round(v, 2) for v in drops]} m/s")
    assert statistics.mean(n0_near) < statistics.mean(n0_open) - 5.0
    assert statistics.mean(drops) > 0.05


def test_obstacle_distance_reaches_the_gcs(tank: Rig) -> None:
    ods = tank.gcs.messages("OBSTACLE_DISTANCE", src=(1, COMPANION_COMPID))
    assert len(ods) > 20
    for m in ods:
        assert len(m.distances) == 72
        assert m.frame == 12  # MAV_FRAME_BODY_FRD
        assert m.increment == 5 or math.isclose(m.increment_f, 5.0)
        assert all(m.min_distance <= d <= m.max_distance + 1 for d in m.distances)
    # heading east down a 2.5 m tank: the walls are abeam, 1.25 m +- the boat's offset
    beam = [(m.distances[18], m.distances[54]) for m in ods[len(ods) // 4: 3 * len(ods) // 4]]
    assert statistics.median(d for d, _ in beam) < 200 and statistics.median(d for _, d in beam) < 200
    assert any(d == m.max_distance + 1 for m in ods for d in m.distances)  # "nothing there" sectors


def test_zone_bearing_reaches_the_gcs(tank: Rig) -> None:
    names = {m.name for m in tank.gcs.messages("NAMED_VALUE_FLOAT", src=(1, COMPANION_COMPID))}
    assert {"DES_HDG", "HDG_ERR", "N0", "ZONE_BRG", "MOVING"} <= names
    # the tank's walls and wall boxes are structures: nothing in it is taken as moving
    moving = [m.value for m in tank.gcs.messages("NAMED_VALUE_FLOAT", src=(1, COMPANION_COMPID)) if m.name == "MOVING"]
    assert moving and max(moving) == 0.0


def test_tank_latency_and_memory(tank: Rig) -> None:
    """The companion's own figures, printed at exit (newest sensor message in -> command out)."""
    m = re.search(r"median ([\d.]+) ms, p99 ([\d.]+) ms; resident memory (\d+) MB", tank.companion.stdout)
    assert m, tank.companion.stdout
    p50, p99, rss = float(m.group(1)), float(m.group(2)), int(m.group(3))
    print(f"towing tank: latency median {p50} ms, p99 {p99} ms, RSS {rss} MB")
    assert p50 < 5.0
    # The goal (<= 150 MB) is a benchmark figure (benchmarks/run_all.py); measured 133-152 MB,
    # of which scipy.stats (imported by filterpy) is 43 MB.  Here: no leak over the run.
    assert rss < 200


def test_companion_plot_draws_the_run(tank: Rig) -> None:
    log = tank.companion.csv_path()
    out = tank.workdir / "tank-panels.png"
    done = subprocess.run([str(BIN / "companion"), "plot", str(log), "-o", str(out)], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"plot: {out}"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
