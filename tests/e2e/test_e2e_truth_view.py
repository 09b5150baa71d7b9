"""``boat-sitl --view``: the ground truth beside the companion's own view, over loopback HTTP.

One session of ``towing-tank-1`` at speedup 2 with both views on: the SITL's shows the
true boat, scan and walls; the companion's its estimate.  While the companion drives, the
two must agree on where the boat is.  Bad ``--view`` arguments are refused with one line
and exit status 2; without ``--view`` the SITL never imports aiohttp.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import urllib.request

import pytest

from e2e_harness import BIN, ROOT, Processes, free_port, start_mission

pytestmark = pytest.mark.slow


def _state(port: int) -> dict:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/state.json", timeout=5) as resp:
        return json.loads(resp.read())


def test_the_truth_and_the_estimate_agree(processes: Processes) -> None:
    truth_port, est_port = free_port(), free_port()
    sitl = processes.sitl("truth", "towing-tank-1", 2.0, extra=("--view", f"127.0.0.1:{truth_port}"))
    gcs = processes.gcs(sitl.gcs_port)
    sitl.wait_for_lidar()
    start_mission(gcs, sitl)
    processes.companion("companion", sitl.fc_url, "--lidar", str(sitl.lidar_link), "--max-runtime", "40",
                        "--view", f"127.0.0.1:{est_port}")
    deadline = time.monotonic() + 30.0
    pairs: list[tuple[dict, dict]] = []
    while time.monotonic() < deadline and len(pairs) < 5:
        try:
            est, truth = _state(est_port), _state(truth_port)
        except OSError:
            time.sleep(0.2)
            continue
        if est.get("engaged") and est.get("north_m") is not None and truth.get("speed_m_s", 0) > 0.2:
            pairs.append((est, truth))
        time.sleep(0.3)
    assert len(pairs) == 5, (pairs[-1:], sitl.log_path.read_text()[-2000:])
    walls = len(sitl.scenario.world.walls)
    for est, truth in pairs:
        assert truth["source"] == "sitl" and "source" not in est
        assert truth["engaged"] is True and truth["failsafe"] is None  # armed, as the companion drives
        assert len(truth["world"]["walls"]) == walls and len(truth["world"]["walls"][0]) >= 4  # the tank, closed
        assert len(truth["scan"]["ranges_m"]) >= 300
        # the estimate at its own instant: up to ~0.2 s apart at ~1 m/s, plus the filter's error
        dt = abs(est["t_s"] - truth["t_s"])
        gap = math.hypot(est["north_m"] - truth["north_m"], est["east_m"] - truth["east_m"])
        assert gap < 0.6 + 1.5 * dt, f"t {est['t_s']} / {truth['t_s']} s: estimate {gap:.2f} m from the truth"
        dh = (est["heading_deg"] - truth["heading_deg"] + 180.0) % 360.0 - 180.0
        assert abs(dh) < 10.0 + 30.0 * dt, (est["heading_deg"], truth["heading_deg"])
    worst = max(math.hypot(e["north_m"] - t["north_m"], e["east_m"] - t["east_m"]) for e, t in pairs)
    print(f"truth vs estimate: largest gap {worst:.2f} m")
    assert pairs[-1][1]["t_s"] > pairs[0][1]["t_s"] and len(pairs[-1][1]["trail"]) > len(pairs[0][1]["trail"])


@pytest.mark.parametrize(("args", "fragment"), [
    (["--view", "0.0.0.0:8080"], "a non-loopback address needs --view-token FILE"),
    (["--view", "8080"], "expected HOST:PORT"),
    (["--view", "127.0.0.1:8080", "--view-token", "/nonexistent/token"], "/nonexistent/token"),
    (["--view-token", "/nonexistent/token"], "--view-token needs --view"),
])
def test_bad_view_arguments_one_line_exit_2(args: list[str], fragment: str) -> None:
    out = subprocess.run([str(BIN / "boat-sitl"), "--mavlink", f"tcpin:127.0.0.1:{free_port()}", "--serial", "none",
                          "--duration", "1", *args], capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], out.stderr


def test_without_view_the_sitl_never_imports_aiohttp() -> None:
    code = ("import sys, experiments.cli, sitl.cli, sitl.sim; sitl.cli.build_parser(); "
            "print('aiohttp' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"
