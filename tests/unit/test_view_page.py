"""The live view's page in a real headless Chromium, against the real server on loopback.

The page writes a status line with what it drew (``--dump-dom`` shows it), and the
screenshot must hold the boat's colour and the chosen zone's.  Skips only when no
``chromium`` binary is installed (``.ci/run`` installs it).
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from companion.autopilot import AutopilotInputs, AutopilotState, autopilot_step
from companion.control.engagement import Engagement
from companion.io.params import load_params
from companion.planning.guidance import Mission, Waypoint
from companion.view.server import ViewServer

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium")
PARAMS = load_params(None)


def _chromium(tmp: Path, url: str, *args: str) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp / 'chromium'}", "--window-size=900,700", "--virtual-time-budget=3000", *args, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")
def test_the_page_draws_the_boat_zones_scan_and_tracks(tmp_path: Path) -> None:
    angles = np.arange(360.0)
    ranges = np.full(360, np.inf)
    ranges[80:101] = 3.0  # a wall to port: one zone round the rest of the circle
    ranges[260:281] = 4.0  # and one to starboard: two zones
    mission = Mission((Waypoint(20.0, 0.0), Waypoint(20.0, 10.0)))
    state, out = autopilot_step(AutopilotState(), AutopilotInputs(5.0, 0.0, 0.0, 0.0, scan=(angles, ranges),
                                                                  lidar_age_s=0.0, gps_age_s=0.0), mission, PARAMS)
    assert len(out.plan.zones) == 2
    srv = ViewServer("127.0.0.2", 0, token="page-token")
    srv.start()
    try:
        srv.publish(t_s=5.0, out=out, north_m=0.0, east_m=0.0, heading_deg=0.0, scan=(angles, ranges), mission=mission,
                    tracks=state.tracks, engagement=Engagement(True, "armed in MANUAL"), latency_ms=1.0,
                    detection_range_m=PARAMS.safety_zone.detection_range_m, boat_length_m=1.2, boat_width_m=0.8)
        url = f"http://127.0.0.2:{srv.port}/?token=page-token&poll=200"  # an open stream would hold virtual time
        dom = _chromium(tmp_path, url, "--dump-dom")
        shot = tmp_path / "view.png"
        png = _chromium(tmp_path, url, f"--screenshot={shot}")
        denied = _chromium(tmp_path, f"http://127.0.0.2:{srv.port}/", "--dump-dom")
    finally:
        srv.stop()
    status = re.search(r'<div id="status">([^<]*)</div>', dom.stdout)
    assert status is not None, dom.stdout[-2000:] + dom.stderr[-2000:]
    counts = dict(kv.split("=") for kv in status.group(1).split())
    n_points = int(np.isfinite(ranges).sum())
    assert counts["zones"] == "2" and counts["chosen"] == str(out.plan.chosen_zone)
    assert counts["scan_points"] == str(n_points) and counts["obstacles"] == "2"
    assert counts["tracks"] == str(len(state.tracks.tracks)) and counts["mission"] == "2"
    assert counts["boat"] == "drawn"
    assert '<b id="mode">avoid</b>' in dom.stdout
    assert "a token is needed" in denied.stdout and "<canvas" not in denied.stdout  # 401: no page without the token
    assert png.returncode == 0 and shot.is_file(), png.stderr[-2000:]
    import matplotlib.image as mpimg

    img = (mpimg.imread(str(shot))[..., :3] * 255).round().astype(int)
    assert img.shape[:2] == (700, 900)

    def has(rgb: tuple[int, int, int]) -> int:
        return int((np.abs(img - np.array(rgb)).sum(axis=2) <= 12).sum())

    assert has((0x15, 0x65, 0xc0)) > 50  # the engaged boat's blue
    assert has((0xd3, 0x2f, 0x2f)) + has((0x2e, 0x7d, 0x32)) > 50  # heading rays / near obstacle red


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")
def test_the_page_draws_the_sitls_ground_truth(tmp_path: Path) -> None:
    from experiments.truth_view import truth_snapshot
    from sitl.geometry import Circle, Polygon, World

    world = World(walls=(((1.25, 0.0), (1.25, 40.0), (-1.25, 40.0), (-1.25, 0.0), (1.25, 0.0)),),
                  circles=(Circle((0.0, 6.0), 0.3), Circle((0.5, 10.0), 0.3, velocity_ned_m_s=(0.0, -0.4))),
                  polygons=(Polygon(((1.25, 7.75), (1.25, 8.25), (0.45, 8.25), (0.45, 7.75))),))
    srv = ViewServer("127.0.0.1", 0, build=truth_snapshot)
    srv.start()
    try:
        srv.publish(t_s=3.0, north_m=0.0, east_m=2.0, heading_deg=90.0, speed_m_s=0.9, port_pct=50.0, stbd_pct=45.0,
                    mode="MANUAL", armed=True, failsafe=False, world=world,
                    scan=(list(range(360)), [3.0] * 90 + [float("nan")] * 270), mission_ned_m=((1, 0.0, 38.0),),
                    current_seq=1, hull_clearance_m=0.9, boat_length_m=1.2, boat_width_m=0.64)
        dom = _chromium(tmp_path, f"http://127.0.0.1:{srv.port}/?poll=200", "--dump-dom")
    finally:
        srv.stop()
    status = re.search(r'<div id="status">([^<]*)</div>', dom.stdout)
    assert status is not None, dom.stdout[-2000:] + dom.stderr[-2000:]
    counts = dict(kv.split("=") for kv in status.group(1).split())
    assert counts["world"] == "4"  # the tank's wall, the box and two buoys
    assert counts["scan_points"] == "90" and counts["tracks"] == "1" and counts["mission"] == "1"
    assert counts["boat"] == "drawn" and counts["zones"] == "0"
    assert "SITL ground truth" in dom.stdout and '<b id="mode">MANUAL</b>' in dom.stdout
