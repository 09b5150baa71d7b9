"""The KABOAT course in waves over real MAVLink: a tilted LiDAR and a choppy surface.

``boat-sitl --waves 8 --water-returns 0.3`` rolls and pitches the hull by 8° (period
2.5 s): the RPLidar's scan plane tilts with it and 30 % of the beams that meet the water
come back from it.  The flight controller's ATTITUDE carries the roll and pitch; the
companion takes out the returns that lie where its dipping beams meet the water
(``[lidar_tilt]``) and reports how many as NAMED_VALUE_FLOAT ``WATER``.
"""
from __future__ import annotations

import math

import pytest

from e2e_harness import COMPANION_COMPID, Processes, Rig, armed_rows, fnum, start_mission

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def waves(processes: Processes) -> Rig:
    sitl = processes.sitl("waves", "kaboat", 10.0, extra=("--waves", "8:2.5", "--water-returns", "0.3"))
    gcs = processes.gcs(sitl.gcs_port)
    sitl.wait_for_lidar()
    start_mission(gcs, sitl)
    companion = processes.companion("companion", sitl.fc_url, "--lidar", str(sitl.lidar_link), "--exit-when-done",
                                    "--max-runtime", "40")
    status = companion.wait(80.0)
    sitl.stop()
    gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, {"status": status})


def test_waves_reach_the_gcs_as_attitude(waves: Rig) -> None:
    att = waves.gcs.messages("ATTITUDE", src=(1, 1))
    assert att
    assert max(abs(m.roll) for m in att) > math.radians(6.0)
    assert max(abs(m.pitch) for m in att) > math.radians(6.0)


def test_the_companion_takes_out_water_returns_and_finishes_clean(waves: Rig) -> None:
    assert waves.notes["status"] == 0, waves.companion.stderr[-2000:]
    water = [m.value for m in waves.gcs.messages("NAMED_VALUE_FLOAT", src=(1, COMPANION_COMPID)) if m.name == "WATER"]
    assert water and max(water) >= 5.0  # an arc of water returns at a time, taken out
    assert "Waypoint 1 of 1 reached" in waves.gcs.statustexts((1, COMPANION_COMPID))
    # In 8° waves a beam that rises passes over a 0.5 m buoy beyond 1.4 m (the scan centre
    # is 0.3 m up), which no correction of the scan can restore: a touch is possible and is
    # measured in the lidar-tilt experiment, not asserted away here.  What the water did is:
    rows = armed_rows(waves.sitl.truth())
    assert rows and min(fnum(r, "min_hull_clearance_m") for r in rows) > -0.2
