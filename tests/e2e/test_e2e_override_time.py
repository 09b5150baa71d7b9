"""What the companion makes of the flight controller's RC_OVERRIDE_TIME, read when it connects.

0 disables overrides: in an ``rc-*`` mode the companion refuses to start and says why.
Above 1 s it warns (a dead link leaves the last thrust on that long: 2 h soaks at
ArduPilot's 3 s touched buoys after link losses) and drives.  The boat's own file sets
1 s, and then it says nothing.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from e2e_harness import COMPANION_COMPID, MANUAL, Processes

pytestmark = pytest.mark.slow

WARNING = "RC_OVERRIDE_TIME=3: lost link drives 3 s"


def _sitl(processes: Processes, name: str, override_time_s: float | None) -> Any:
    extra: tuple[str, ...] = ()
    if override_time_s is not None:
        parm = processes.workdir / f"{name}.parm"
        parm.write_text(f"RC_OVERRIDE_TIME {override_time_s:g}\n")
        extra = ("--params", str(parm))
    return processes.sitl(name, "open-water", 1.0, lidar=False, extra=extra)


def test_zero_refuses_to_start_in_rc_modes(processes: Processes) -> None:
    sitl = _sitl(processes, "override-0", 0.0)
    companion = processes.companion("override-0-companion", sitl.fc_url, "--lidar", "none", "--actuation", "rc-mixed")
    status = companion.wait(60.0)
    assert status != 0
    assert "RC_OVERRIDE_TIME is 0 on the flight controller" in companion.stderr
    assert "set it to 1" in companion.stderr


@pytest.mark.parametrize(("override_time_s", "warned"), [(3.0, True), (None, False)])  # None: the boat's file, 1 s
def test_a_long_override_time_is_warned_of_and_the_boats_own_is_not(
        processes: Processes, override_time_s: float | None, warned: bool) -> None:
    name = f"override-{override_time_s or 'file'}"
    sitl = _sitl(processes, name, override_time_s)
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    value = gcs.read_param("RC_OVERRIDE_TIME")
    assert value is not None and value.param_value == pytest.approx(override_time_s or 1.0)
    sc = sitl.scenario
    gcs.upload_mission((sc.home_lat_deg, sc.home_lon_deg), [sitl.geo(20.0, 0.0)])
    gcs.set_mode(MANUAL)
    gcs.arm()
    companion = processes.companion(f"{name}-companion", sitl.fc_url, "--lidar", "none", "--actuation", "rc-mixed")
    assert gcs.wait_text("Companion engaged", timeout_s=30.0) is not None, companion.stderr[-1500:]
    texts = gcs.statustexts(src=(1, COMPANION_COMPID))
    assert (WARNING in texts) is warned, texts
    assert ("advised" in companion.stderr) is warned
    assert len(WARNING) <= 50  # one STATUSTEXT
    companion.stop()


def test_a_saved_blueboat_file_at_ardupilots_3_s_is_warned_of(processes: Processes) -> None:
    # a parameter file saved from a real BlueBoat (tests/data/ardupilot-parm, RC_OVERRIDE_TIME 3)
    blueboat = Path(__file__).resolve().parents[1] / "data" / "ardupilot-parm" / "BlueBoat120.params"
    sitl = processes.sitl("override-blueboat", "open-water", 1.0, lidar=False, extra=("--params", str(blueboat)))
    gcs = processes.gcs(sitl.gcs_port)
    gcs.wait_ready()
    value = gcs.read_param("RC_OVERRIDE_TIME")
    assert value is not None and value.param_value == pytest.approx(3.0)
    companion = processes.companion("override-blueboat-companion", sitl.fc_url, "--lidar", "none",
                                    "--actuation", "rc-mixed")
    assert gcs.wait_text(WARNING, timeout_s=30.0) is not None, companion.stderr[-1500:]
    companion.stop()
