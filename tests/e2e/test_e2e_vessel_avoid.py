"""End to end: the boat under way meets a vessel with AIS coming head-on, over MAVLink.

``tests/data/scenarios/vessel-head-on.toml``: goal 60 m north, a 1.6 m launch coming south
down the same line at 0.6 m/s.  The SITL paces at real time until the first command and
then ten times faster in lockstep with the companion; the ground station uploads the
mission, sets MANUAL and arms.  Ground truth says whether the hulls ever touched.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from e2e_harness import COMPANION_COMPID, Processes, Rig, armed_rows, fnum, read_csv, start_mission
from sitl.sim import vessel_log_path
from sitl.vessels import route_state_at

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "scenarios" / "vessel-head-on.toml"


def _meeting(processes: Processes, name: str, scenario: str) -> Rig:
    """The boat's mission through ``scenario`` (real time until the first command, then x10 in lockstep)."""
    sitl = processes.sitl(name, scenario, 10.0, extra=("--start-speedup", "1", "--lockstep"))
    gcs = processes.gcs(sitl.gcs_port)
    sitl.wait_for_lidar()
    start_mission(gcs, sitl)
    companion = processes.companion(f"companion-{name}", sitl.fc_url, "--lidar", str(sitl.lidar_link),
                                    "--exit-when-done", "--max-runtime", "60")
    status = companion.wait(90.0)
    sitl.stop()
    gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, {"status": status})


@pytest.fixture(scope="module")
def head_on(processes: Processes) -> Rig:
    return _meeting(processes, "head-on", str(SCENARIO))


def test_the_boat_gets_out_of_the_way_and_reaches_the_goal(head_on: Rig) -> None:
    assert head_on.notes["status"] == 0, head_on.companion.stderr[-2000:]
    rows = armed_rows(head_on.sitl.truth())
    assert rows
    # the simulation's own hull clearance (walls, buoys and the vessels' hulls) never reached 0
    assert min(fnum(r, "min_hull_clearance_m") for r in rows) > 0.0
    vessel = head_on.sitl.scenario.vessels[0]
    gaps, sides = [], []
    for r in rows:
        v = route_state_at(vessel, fnum(r, "t_s"))
        gaps.append(math.hypot(fnum(r, "north_m") - v.north_m, fnum(r, "east_m") - v.east_m))
        sides.append(fnum(r, "east_m") - v.east_m)
    k = gaps.index(min(gaps))
    print(f"head-on: closest centre-to-centre distance {gaps[k]:.2f} m, {sides[k]:.2f} m to the east of it")
    # heard on AIS 75 m off, head-on (Rule 14): the boat alters to starboard early and passes
    # port to port, about the pass distance off (8.5 m + the half hulls), to the east of it
    assert gaps[k] > 8.0 and sides[k] > 8.0 * math.cos(math.radians(45.0))
    assert gaps[-1] > gaps[k]  # they met on the way: passed, then apart
    texts = head_on.gcs.statustexts((1, COMPANION_COMPID))
    assert "Waypoint 1 of 1 reached" in texts
    assert any(t.startswith("TRK") and "AIS 440000003" in t for t in texts)
    assert any(t.startswith("COLREGs: head-on") for t in texts), texts


def test_the_sitl_logs_the_vessels_ground_truth(head_on: Rig) -> None:
    rows = read_csv(vessel_log_path(head_on.sitl.truth_path))
    assert rows and {r["name"] for r in rows} == {"LAUNCH TWO"}
    for r in rows[:: max(1, len(rows) // 20)]:  # stand-on: 75 m north at t = 0, south at 0.6 m/s
        assert fnum(r, "north_m") == pytest.approx(75.0 - 0.6 * fnum(r, "t_s"), abs=1e-3)
        assert (fnum(r, "east_m"), fnum(r, "course_deg"), fnum(r, "speed_m_s")) == (0.0, 180.0, 0.6)




@pytest.fixture(scope="module")
def give_way(processes: Processes) -> Rig:
    """``overtaking-give-way``: a launch overtaking from astern that keeps out of the way by
    the rules of the road (behaviour = "give-way"); the boat is the stand-on vessel."""
    return _meeting(processes, "give-way", "overtaking-give-way")


def test_a_vessel_that_keeps_out_of_the_way_passes_while_the_boat_stands_on(give_way: Rig) -> None:
    assert give_way.notes["status"] == 0, give_way.companion.stderr[-2000:]
    truth = give_way.sitl.truth()
    rows = armed_rows(truth)
    assert rows and min(fnum(r, "min_hull_clearance_m") for r in truth) > 0.0
    vessel = {fnum(r, "t_s"): r for r in read_csv(vessel_log_path(give_way.sitl.truth_path))}
    gaps, side = [], []
    for r in truth:
        v = vessel.get(fnum(r, "t_s"))
        if v is not None:
            gaps.append(math.hypot(fnum(r, "north_m") - fnum(v, "north_m"), fnum(r, "east_m") - fnum(v, "east_m")))
            side.append(fnum(v, "east_m") - fnum(r, "east_m"))
    assert gaps
    k = gaps.index(min(gaps))
    courses = [fnum(v, "course_deg") for v in vessel.values()]
    wander = max(abs(fnum(r, "east_m")) for r in rows)
    texts = give_way.gcs.statustexts((1, COMPANION_COMPID))
    print(f"give-way: closest {gaps[k]:.2f} m, the launch {side[k]:.2f} m to the east; its courses "
          f"{min(courses):.1f}-{max(courses):.1f} deg; the boat at most {wander:.2f} m off its track; "
          f"{[t for t in texts if t.startswith('COLREGs')]}")
    # Rule 13/16: the launch altered to starboard, substantially (its courses 0..40 deg, by
    # the wrap: never to port), and passed on the boat's starboard side, clear
    assert 30.0 <= max(c for c in courses if c < 180.0) <= 40.0 + 1e-6
    assert all(c <= 40.0 + 1e-6 for c in courses)
    assert side[k] > 0.0 and gaps[k] > 4.0
    # Rule 17: the boat stood on, its course held (within 1 m of the straight track north)
    assert wander < 1.0
    assert "Waypoint 1 of 1 reached" in texts
