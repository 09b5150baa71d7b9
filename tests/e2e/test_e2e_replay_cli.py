"""``companion replay`` on a real run: its own logs, and ROS bags written from its data.

``companion run --log`` drives ``towing-tank-1`` against ``boat-sitl --lockstep`` on a
three-waypoint mission uploaded by the ground station (the companion downloads it).
Then, as a user would:

- ``companion replay CSV --json`` reports every step's command as the recorded one
  (same mode, thrust within 0.01 % a side, desired heading within 0.01°);
- ``--params`` with another heading gain answers "what would this tuning have done":
  the commands differ, and the first differing steps are listed;
- ``--plot`` draws the moment of the closest obstacle (or ``--at T``), ``--speed``
  paces the replay, ``--view`` serves the live view from it;
- the run's samples written as ROS 1 and ROS 2 (sqlite3, MCAP) bags with ``rosbags``
  (:mod:`ros_bags`) replay open-loop to the same waypoints, in the same order, at
  about the same times, with nearly the same heading commands.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from companion.frames import LocalNedFrame
from companion.io.replay_log import load_run, log_paths, mission_from_dict
from e2e_harness import BIN, MANUAL, Processes, Rig, copy_params, free_port, read_csv
from tests.ros_bags import write_bag

pytestmark = pytest.mark.slow

SCENARIO = "towing-tank-1"
WAYPOINTS_NED_M = [(0.0, 12.0), (0.0, 24.0)]  # on the tank's centre line, before the scenario's goal
ARRIVAL_RADIUS_M = 2.5  # params/boat.toml, guidance.arrival_radius_m


def _replay(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "companion"), "replay", *args], capture_output=True, text=True,
                          timeout=timeout_s, check=False)


def _replay_json(*args: str) -> dict[str, Any]:
    done = _replay(*args, "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def live(processes: Processes) -> Rig:
    sitl = processes.sitl("replay-cli", SCENARIO, 0.0, extra=("--lockstep",))
    gcs = processes.gcs(sitl.gcs_port)
    sitl.wait_for_lidar()
    gcs.wait_ready()
    home, goal = sitl.mission_geo()
    points = [sitl.geo(n, e) for n, e in WAYPOINTS_NED_M] + goal
    gcs.upload_mission(home, points)
    gcs.set_mode(MANUAL)
    gcs.arm()
    params = copy_params(processes.workdir)
    companion = processes.companion("companion", sitl.fc_url, "--lidar", str(sitl.lidar_link), "--params", str(params),
                                    "--exit-when-done", "--max-runtime", "150")
    status = companion.wait(180.0)
    gcs.close()
    sitl.stop()
    mission = processes.workdir / "mission.waypoints"
    lines = ["QGC WPL 110", f"0\t0\t0\t16\t0\t0\t0\t0\t{home[0]:.9f}\t{home[1]:.9f}\t0\t1"]
    lines += [f"{k}\t0\t3\t16\t0\t0\t0\t0\t{lat:.9f}\t{lon:.9f}\t0\t1" for k, (lat, lon) in enumerate(points, start=1)]
    mission.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return Rig(processes.workdir, sitl, gcs, companion, {"status": status, "mission": mission, "params": params})


def _csv(rig: Rig) -> Path:
    assert rig.notes["status"] == 0, rig.companion.stderr[-3000:]
    return rig.companion.csv_path()


def test_the_logs_are_compressed_and_hold_the_mission_the_companion_downloaded(live: Rig) -> None:
    replay_path, scans_path = log_paths(_csv(live))
    for path in (replay_path, scans_path):
        assert path.read_bytes()[:2] == b"\x1f\x8b", path  # gzip
    records, truncated = load_run(replay_path)
    assert not truncated
    kinds = {r[0] for r in records}
    assert kinds >= {"start", "params", "mission", "att", "accel", "gps", "scan", "step"}
    geo = mission_from_dict(next(r[1] for r in records if r[0] == "mission"))
    assert len(geo.waypoints) == 3 and geo.source == "flight controller"
    engaged = [r for r in records if r[0] == "step" and r[2] == 1]
    assert engaged and all(r[10] is not None for r in engaged)  # the PWM sent at each engaged step


def test_replaying_the_run_gives_the_recorded_commands(live: Rig) -> None:
    csv_path = _csv(live)
    rows = read_csv(csv_path)
    started = time.monotonic()
    d = _replay_json(str(csv_path))
    wall = time.monotonic() - started
    assert d["source"] == "log" and d["steps"] == len(rows) > 300
    assert d["same_command_rate"] >= 0.99
    assert d["max_heading_diff_deg"] <= 0.01
    assert d["duration_s"] == pytest.approx(float(rows[-1]["t_s"]) - float(rows[0]["t_s"]), abs=1e-3)
    assert [a["waypoint"] for a in d["arrivals"]] == [a["waypoint"] for a in d["recorded_arrivals"]] == [1, 2, 3]
    modes = [c["mode"] for c in d["mode_changes"]]
    assert "avoid" in modes and modes[-1] == "done"
    # as the loop CSV says, mode by mode
    recorded = [r["mode"] for k, r in enumerate(rows) if k == 0 or r["mode"] != rows[k - 1]["mode"]]
    assert modes == recorded
    print(f"replay: {d['steps']} steps, same_command_rate {d['same_command_rate']}, "
          f"{d['replay_steps_per_s']} steps/s ({wall:.2f} s wall with start-up)")


def test_another_tuning_shows_where_its_decisions_differ(live: Rig, tmp_path: Path) -> None:
    csv_path = _csv(live)
    tuned = tmp_path / "tuned.toml"
    text = live.notes["params"].read_text(encoding="utf-8")
    tuned.write_text(text + "\n", encoding="utf-8")
    done = _replay(str(csv_path), "--params", str(tuned), "--json")
    assert done.returncode == 0, done.stderr
    same = json.loads(done.stdout)
    assert same["same_command_rate"] >= 0.99  # the same tuning from another file: the same decisions
    tuned.write_text(text.replace("kp_pct_per_deg", "kp_pct_per_deg = 0.6  # was", 1), encoding="utf-8")
    d = _replay_json(str(csv_path), "--params", str(tuned))
    assert d["same_command_rate"] < 0.9
    assert d["differing_steps"] > 0 and len(d["first_differences"]) == 5
    times = [x["t_s"] for x in d["first_differences"]]
    assert times == sorted(times)
    human = _replay(str(csv_path), "--params", str(tuned))
    assert human.returncode == 0 and "first differing steps" in human.stdout


def test_the_plot_draws_the_closest_obstacle_or_the_asked_moment(live: Rig, tmp_path: Path) -> None:
    csv_path = _csv(live)
    rows = [r for r in read_csv(csv_path) if r["nearest_obstacle_m"]]
    closest = min(float(r["nearest_obstacle_m"]) for r in rows)
    out = tmp_path / "step.png"
    d = _replay_json(str(csv_path), "--plot", str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert d["plot"]["nearest_obstacle_m"] == pytest.approx(closest, abs=1e-3)
    assert f"{d['plot']['t_s']:.3f}" in {r["t_s"] for r in rows if abs(float(r["nearest_obstacle_m"]) - closest) < 1e-3}
    at = float(rows[len(rows) // 2]["t_s"])
    d = _replay_json(str(csv_path), "--plot", str(out), "--at", f"{at}")
    assert d["plot"]["t_s"] == pytest.approx(at, abs=0.06)  # a scan every 0.1 s


def test_speed_paces_the_replay_in_recorded_time(live: Rig) -> None:
    csv_path = _csv(live)
    d = _replay_json(str(csv_path), "--speed", "25")
    paced = d["steps"] / (d["duration_s"] / 25.0)
    assert d["replay_steps_per_s"] <= 1.05 * paced
    assert d["replay_steps_per_s"] >= 0.7 * paced


def test_view_serves_the_replays_snapshots(live: Rig) -> None:
    csv_path = _csv(live)
    rows = read_csv(csv_path)
    port = free_port()
    proc = subprocess.Popen([str(BIN / "companion"), "replay", str(csv_path), "--view", f"127.0.0.1:{port}",
                             "--speed", "10"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: list[float] = []
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and len(seen) < 2 and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/state.json", timeout=2) as resp:
                    state = json.loads(resp.read())
                if state.get("t_s") is not None and (not seen or state["t_s"] > seen[-1]):
                    seen.append(state["t_s"])
            except OSError:
                pass
            time.sleep(0.3)
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
    assert len(seen) == 2, "the view showed no advancing replay"
    assert float(rows[0]["t_s"]) <= seen[0] < seen[1] <= float(rows[-1]["t_s"])


# -- ROS bags from the run's samples ---------------------------------------------------------------
def _passed_waypoints(rows: list[dict[str, str]], waypoints_ned_m: list[tuple[float, float]]) -> list[int]:
    """The waypoints (1-based) the recorded boat came within the arrival radius of, in order, each once."""
    passed: list[int] = []
    for r in rows:
        if not r["north_m"]:
            continue
        n, e = float(r["north_m"]), float(r["east_m"])
        k = len(passed)
        if k < len(waypoints_ned_m) and math.hypot(n - waypoints_ned_m[k][0], e - waypoints_ned_m[k][1]) <= ARRIVAL_RADIUS_M:
            passed.append(k + 1)
    return passed


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_a_bag_of_the_run_reaches_the_same_waypoints(live: Rig, tmp_path: Path, kind: str) -> None:
    csv_path = _csv(live)
    rows = read_csv(csv_path)
    records, _ = load_run(csv_path)
    bag = write_bag(tmp_path / ("run.bag" if kind == "ros1" else "run"), records, kind, with_odom=kind == "ros1")
    decisions = tmp_path / "decisions.csv"
    d = _replay_json(str(bag), "--mission", str(live.notes["mission"]), "--decisions", str(decisions))
    assert d["source"] == "bag" and d["same_command_rate"] is None and d["max_heading_diff_deg"] is None
    # the waypoints the recorded boat passed, from its trajectory (the log's frame is about the FC's home)
    geo = mission_from_dict(next(r[1] for r in records if r[0] == "mission"))
    assert geo.home is not None
    frame = LocalNedFrame(geo.home.lat_deg, geo.home.lon_deg)
    waypoints = [tuple(float(v) for v in frame.to_ned(w.lat_deg, w.lon_deg)) for w in geo.waypoints]
    passed = _passed_waypoints(rows, waypoints)  # type: ignore[arg-type]
    assert passed == [1, 2, 3]
    assert [a["waypoint"] for a in d["arrivals"]] == passed
    # at about the same times (bag time runs from its first message)
    first_t = min(r[1] for r in records if r[0] in ("att", "gps", "scan"))
    recorded = [float(r["t_s"]) - first_t for r in rows if r["mode"] == "done"][:1]
    arrivals_log = _replay_json(str(csv_path))["recorded_arrivals"]
    for bag_arrival, log_arrival in zip(d["arrivals"], arrivals_log):
        assert bag_arrival["t_s"] == pytest.approx(log_arrival["t_s"] - first_t, abs=1.0)
    assert d["arrivals"][-1]["t_s"] == pytest.approx(recorded[0], abs=1.0)
    # the heading commands follow the recorded ones: the same mode and nearly the same heading
    with decisions.open(encoding="utf-8") as fh:
        replayed = list(csv.DictReader(fh))
    by_t = {round(float(r["t_s"]) - first_t, 2): r for r in rows}
    pairs = [(by_t[round(float(r["t_s"]), 2)], r) for r in replayed if round(float(r["t_s"]), 2) in by_t]
    assert len(pairs) >= 0.95 * len(rows)
    same_mode = sum(a["mode"] == b["mode"] for a, b in pairs)
    close = sum(1 for a, b in pairs if a["desired_heading_deg"] and b["desired_heading_deg"]
                and abs((float(a["desired_heading_deg"]) - float(b["desired_heading_deg"]) + 180.0) % 360.0 - 180.0) <= 5.0)
    with_heading = sum(1 for a, b in pairs if a["desired_heading_deg"] and b["desired_heading_deg"])
    assert same_mode >= 0.97 * len(pairs)
    assert close >= 0.95 * with_heading > 0
    print(f"{kind}: {len(pairs)} steps paired, {same_mode} same mode, {close}/{with_heading} headings within 5 deg")
