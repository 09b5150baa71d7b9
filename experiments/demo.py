"""The main job: the SITL and the companion together, over real MAVLink and a real pty.

``python -m experiments.demo [--scenario towing-tank-1] [--speedup 10] [--out out]``

1. starts ``boat-sitl`` on the scenario (a MAVLink TCP port for the companion, one for
   this script acting as the ground station, and the RPLidar on a pseudo-terminal);
2. as the ground station: waits for the GPS fix, uploads the scenario's mission with the
   MAVLink mission protocol, sets MANUAL and arms;
3. starts ``companion run`` against it, which downloads the mission, engages, follows it
   with the LiDAR and stops when it is done;
4. stops the SITL and reads its ground truth: reached, collisions, minimum clearance
   between the hull and any wall or obstacle, time; prints them and draws the picture.

:func:`run_session` is that sequence as a function (the SITL at a pace, or as fast as it
goes in lockstep with the companion), for ``boat-sitl experiment NAME --mavlink`` and
``benchmarks/mavlink_loop.py``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from pymavlink import mavutil

from companion.frames import LocalNedFrame
from companion.io.telemetry import loop_logs
from sitl.scenario import load_scenario

mavlink = mavutil.mavlink


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _gcs_heartbeat(m) -> None:
    m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)


def connect_gcs(port: int, timeout_s: float = 20.0):
    """The ground station's TCP link to the SITL, once it listens (retried quietly).

    One ``connect()`` per attempt (``retries=0``): pymavlink's own retries print
    "Connection refused sleeping" and wait a second each.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190, retries=0)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    if m.wait_heartbeat(timeout=timeout_s) is None:
        raise RuntimeError("no heartbeat from the SITL")
    return m


def wait_ready(m, timeout_s: float = 60.0) -> None:
    """Until the vehicle leaves INITIALISING (GPS fix, home set)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _gcs_heartbeat(m)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcComponent() == 1 and hb.custom_mode != 16:
            return
    raise RuntimeError("the SITL stayed in INITIALISING")


def upload_mission(m, home: tuple[float, float], points: list[tuple[float, float]], timeout_s: float = 10.0) -> None:
    """MISSION_COUNT → MISSION_REQUEST_INT … → MISSION_ACK, item 0 = home, then waypoints."""
    upload_items(m, home, [(mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), lat, lon) for lat, lon in points], timeout_s)


MissionItemSpec = tuple[int, tuple[float, float, float, float], float, float]  # (MAV_CMD, params 1-4, lat, lon)


def upload_items(m, home: tuple[float, float], specs: list[MissionItemSpec], timeout_s: float = 10.0) -> None:
    """Upload item 0 = home and then ``specs`` (a DO_ command has lat = lon = 0)."""
    items = [(mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), *home), *specs]
    m.mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise RuntimeError(f"mission refused: {msg.type}")
            return
        if not 0 <= msg.seq < len(items):
            continue
        cmd, (p1, p2, p3, p4), lat, lon = items[msg.seq]
        frame = mavlink.MAV_FRAME_GLOBAL if msg.seq == 0 else mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        m.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, p1, p2, p3, p4,
                                    int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, mavlink.MAV_MISSION_TYPE_MISSION)
    raise RuntimeError("mission upload timed out")


def command(m, cmd: int, *params: float, timeout_s: float = 3.0) -> None:
    p = (list(params) + [0.0] * 7)[:7]
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == cmd:
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"command {cmd} refused: {ack.result}")
            return
    raise RuntimeError(f"command {cmd} not acknowledged")


def start_mission(m, scenario) -> int:
    """As the ground station: wait for the fix, upload the scenario's mission, MANUAL, arm.

    Returns the number of waypoints uploaded.
    """
    wait_ready(m)
    frame = LocalNedFrame(scenario.home_lat_deg, scenario.home_lon_deg)
    points = [(float(lat), float(lon)) for lat, lon in (frame.to_geodetic(n, e) for n, e in scenario.mission_ned_m)]
    upload_mission(m, (scenario.home_lat_deg, scenario.home_lon_deg), points)
    command(m, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
    command(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    return len(points)


def sitl_command(scenario_name: str, seed: int, fc_port: int, gcs_port: int, lidar_link: Path, truth_csv: Path,
                 duration_s: float, *pace: str) -> list[str]:
    """``boat-sitl`` with a TCP endpoint for the companion and one for the ground station,
    the RPLidar on a pty at ``lidar_link``, ground truth to ``truth_csv``; ``pace`` are the
    pacing options (``--speedup N``, or ``--fast`` and ``--lockstep``)."""
    return [str(Path(sys.executable).parent / "boat-sitl"), "--scenario", scenario_name, "--seed", str(seed),
            "--mavlink", f"tcpin:127.0.0.1:{fc_port}", "--mavlink", f"tcpin:127.0.0.1:{gcs_port}",
            *pace, "--duration", f"{duration_s:g}", "--lidar-link", str(lidar_link), "--log", str(truth_csv)]


def stop_processes(companion: subprocess.Popen | None, sitl: subprocess.Popen, timeout_s: float = 15.0) -> None:
    """Kill a companion that did not stop, then stop the SITL with SIGINT (kill if it hangs)."""
    if companion is not None and companion.poll() is None:
        companion.kill()
    sitl.send_signal(signal.SIGINT)
    try:
        sitl.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        sitl.kill()


def evaluate(truth_csv: Path, goal_ne: tuple[float, float], radius_m: float) -> dict:
    """Outcome from the SITL's ground truth while armed."""
    rows = list(csv.DictReader(open(truth_csv, newline="", encoding="utf-8")))
    armed = [r for r in rows if r.get("armed") in ("1", "True", "true")]
    if not armed:
        return {"reached": False, "collisions": 0, "min_clearance_m": None, "time_s": 0.0}
    clear = [float(r["min_hull_clearance_m"]) for r in armed]
    collisions = sum(1 for a, b in zip([1.0] + clear, clear) if a > 0.0 >= b)
    dist = [math.hypot(float(r["north_m"]) - goal_ne[0], float(r["east_m"]) - goal_ne[1]) for r in armed]
    moving = [r for r in armed if abs(float(r["thrust_port_pct"])) + abs(float(r["thrust_stbd_pct"])) > 0.5]
    t0 = float(moving[0]["t_s"]) if moving else float(armed[0]["t_s"])
    t_reach = next((float(r["t_s"]) for r, d in zip(armed, dist) if d < radius_m), None)
    return {
        "reached": t_reach is not None,
        "collisions": collisions,
        "min_clearance_m": round(min(clear), 3),
        "time_s": round((t_reach if t_reach is not None else float(armed[-1]["t_s"])) - t0, 2),
        "closest_to_goal_m": round(min(dist), 2),
    }


def max_heading_error_deg(companion_csv: Path) -> float | None:
    """The largest |heading error| in the companion's log while it drove (engaged rows), deg."""
    with open(companion_csv, newline="", encoding="utf-8") as fh:
        errors = [abs(float(r["heading_error_deg"])) for r in csv.DictReader(fh)
                  if r.get("engaged") == "1" and r.get("heading_error_deg")]
    return round(max(errors), 1) if errors else None


def status_kb(pid: int, key: str) -> int | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _cpu_s(pid: int) -> float | None:
    """User + system CPU time of a process so far, s (from ``/proc``)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _last_line(path: Path, max_bytes: int = 4096) -> str | None:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - max_bytes))
            lines = fh.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return None
    return lines[-1] if len(lines) >= 2 else None


@dataclass
class Session:
    """What :func:`run_session` leaves: the files, the companion's output, its memory."""

    workdir: Path
    truth_csv: Path
    companion_csv: Path | None
    companion_tlog: Path | None
    companion_stdout: str
    companion_status: int | None
    launched_wall_s: float  # time.time() when ``companion run`` was started
    wall_s: float  # from the companion's start to its exit
    rss_peak_kb: int = 0
    hwm_kb: int = 0
    sitl_stdout: str = ""
    notes: dict[str, Any] = field(default_factory=dict)  # companion_cpu_s, sitl_cpu_s while it ran


def run_session(scenario_name: str = "towing-tank-1", seed: int = 0, speedup: float = 0.0, lockstep: bool = True,
                timeout_s: float = 120.0, workdir: Path | None = None, progress: TextIO | None = None,
                on_sample: Callable[[subprocess.Popen], None] | None = None,
                companion_args: tuple[str, ...] = ()) -> Session:
    """The SITL and the companion as processes over loopback MAVLink and a LiDAR pty.

    Parameters
    ----------
    scenario_name : str
        SITL scenario with a mission.
    seed : int
        Seed of the SITL's noise.
    speedup : float
        SITL pace, simulated s per wall s; 0 = as fast as it goes.
    lockstep : bool
        ``boat-sitl --lockstep``: each scan waits for the companion's command.
    timeout_s : float
        Wall seconds the companion may run (``--max-runtime``).
    workdir : Path, optional
        Where the logs go (default: a new temporary directory, left for the caller).
    progress : text stream, optional
        Where a one-line progress display goes (simulated time, mode, waypoint).
    on_sample : callable, optional
        Called with the companion's process every 0.1 s while it runs.
    companion_args : tuple of str
        More arguments for ``companion run`` (e.g. ``("--view", "127.0.0.1:8080")``).
    """
    scenario = load_scenario(scenario_name)
    bindir = Path(sys.executable).parent
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="pass-session-"))
    work.mkdir(parents=True, exist_ok=True)
    fc_port, gcs_port = free_port(), free_port()
    lidar_link = work / "lidar"
    truth = work / "truth.csv"
    pace = ["--fast"] if speedup == 0 else ["--speedup", str(speedup)]
    sitl_cmd = sitl_command(scenario.name, seed, fc_port, gcs_port, lidar_link, truth, 100000.0,
                            *pace, *(["--lockstep"] if lockstep else []))
    sitl_log_path = work / "sitl.log"
    companion = None
    logdir = work / "companion-log"
    with open(sitl_log_path, "w", encoding="utf-8") as sitl_log:
        sitl = subprocess.Popen(sitl_cmd, stdout=sitl_log, stderr=subprocess.STDOUT)
        rss_peak = hwm = 0
        notes: dict[str, Any] = {}
        out_text = ""
        status = None
        launched = time.time()
        t0 = time.monotonic()
        try:
            gcs = connect_gcs(gcs_port)
            start_mission(gcs, scenario)
            gcs.close()  # reading it would cost the SITL time; FS_GCS_ENABLE is 0
            companion_cmd = [str(bindir / "companion"), "run", "--fc", f"tcp:127.0.0.1:{fc_port}",
                             "--lidar", str(lidar_link), "--log", str(logdir), "--exit-when-done",
                             "--max-runtime", str(timeout_s), *companion_args]
            launched = time.time()
            t0 = time.monotonic()
            with open(work / "companion.err", "w", encoding="utf-8") as err:
                companion = subprocess.Popen(companion_cmd, stdout=subprocess.PIPE, stderr=err, text=True)
            deadline = t0 + timeout_s + 30.0
            next_line = 0.0
            cpu_start = (_cpu_s(companion.pid) or 0.0, _cpu_s(sitl.pid) or 0.0)
            while companion.poll() is None and time.monotonic() < deadline:
                cpu = (_cpu_s(companion.pid), _cpu_s(sitl.pid))
                if cpu[0] is not None and cpu[1] is not None:
                    notes["companion_cpu_s"], notes["sitl_cpu_s"] = cpu[0] - cpu_start[0], cpu[1] - cpu_start[1]
                rss_peak = max(rss_peak, status_kb(companion.pid, "VmRSS") or 0)
                hwm = max(hwm, status_kb(companion.pid, "VmHWM") or 0)
                if on_sample is not None:
                    on_sample(companion)
                if progress is not None and time.monotonic() >= next_line:
                    next_line = time.monotonic() + 0.5
                    _progress_line(progress, scenario.name, logdir, time.monotonic() - t0)
                time.sleep(0.1)
            if companion.poll() is None:
                companion.send_signal(signal.SIGINT)
            out_text = companion.communicate(timeout=20)[0]
            status = companion.returncode
        finally:
            stop_processes(companion, sitl, 20.0)
    wall = time.monotonic() - t0
    if progress is not None:
        progress.write("\n")
        progress.flush()
    logs = loop_logs(logdir)
    tlogs = sorted(logdir.glob("companion-*.tlog"))
    return Session(work, truth, logs[-1] if logs else None, tlogs[-1] if tlogs else None, out_text, status,
                   launched, wall, rss_peak, hwm, sitl_log_path.read_text(encoding="utf-8", errors="replace"), notes)


def _progress_line(stream: TextIO, name: str, logdir: Path, wall_s: float) -> None:
    """``name: t = 12.3 s simulated, 1.0 s wall, mode avoid, waypoint 1`` from the newest log row."""
    logs = loop_logs(logdir)
    line = _last_line(logs[-1]) if logs else None
    text = f"{name}: {wall_s:5.1f} s wall, companion starting"
    if line:
        with open(logs[-1], encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        row = dict(zip(header, line.split(",")))
        try:
            t_s = float(row.get("t_s") or "nan")
        except ValueError:
            t_s = math.nan
        waypoint = row.get("waypoint", "")
        text = (f"{name}: t = {t_s:7.1f} s simulated, {wall_s:5.1f} s wall, mode {row.get('mode', '?')}, "
                f"waypoint {int(waypoint) + 1 if waypoint.isdigit() else '-'}")
    stream.write("\r" + text.ljust(78))
    stream.flush()


def tlog_figures(tlog: Path, launched_wall_s: float) -> dict[str, Any]:
    """Start-up and pace from the companion's ``.tlog``.

    ``startup_s``: from ``launched_wall_s`` (``time.time()``) to the first RC override
    carrying a PWM value; ``fast_time_factor``: simulated seconds per wall second while
    the companion drives, from the ``time_boot_ms`` of the ATTITUDE messages it received
    and their receive time stamps, between its first and its last command (None when it
    did not drive).
    """
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    first_cmd = last_cmd = None
    attitude: list[tuple[float, float]] = []  # (receive wall s, time_boot s)
    try:
        while True:
            msg = log.recv_match(type=["RC_CHANNELS_OVERRIDE", "ATTITUDE"])
            if msg is None:
                break
            stamp = getattr(msg, "_timestamp", None)
            if stamp is None:
                continue
            if msg.get_type() == "RC_CHANNELS_OVERRIDE":
                values = [getattr(msg, f"chan{i}_raw") for i in range(1, 9)]
                if any(800 <= v <= 2200 for v in values):
                    first_cmd = stamp if first_cmd is None else first_cmd
                    last_cmd = stamp
            elif msg.get_srcComponent() == 1:
                attitude.append((stamp, msg.time_boot_ms / 1000.0))
    finally:
        log.close()
    out: dict[str, Any] = {"startup_s": None if first_cmd is None else first_cmd - launched_wall_s,
                           "fast_time_factor": None}
    if first_cmd is not None and last_cmd is not None and last_cmd > first_cmd:
        inside = [(w, s) for w, s in attitude if first_cmd <= w <= last_cmd]
        if len(inside) >= 2 and inside[-1][0] > inside[0][0]:
            out["fast_time_factor"] = (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])
    return out


def session_outcome(session: Session, scenario_name: str) -> dict[str, Any]:
    """The scenario keys of a session from the SITL's ground truth and the companion's log.

    ``reached``, ``collisions``, ``min_clearance_m``, ``time_s`` as :func:`evaluate`
    (``time_s``: from the first thrust to the arrival circle of the last waypoint),
    ``max_heading_error_deg`` from the companion's log (:func:`max_heading_error_deg`).
    """
    scenario = load_scenario(scenario_name)
    if session.truth_csv.exists():
        out = evaluate(session.truth_csv, scenario.mission_ned_m[-1], scenario.arrival_radius_m)
    else:
        out = {"reached": False, "collisions": 0, "min_clearance_m": None, "time_s": 0.0}
    out["max_heading_error_deg"] = max_heading_error_deg(session.companion_csv) if session.companion_csv else None
    return out


def plot_demo(scenario, truth_csv: Path, out_png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = list(csv.DictReader(open(truth_csv, newline="", encoding="utf-8")))
    n = np.array([float(r["north_m"]) for r in rows])
    e = np.array([float(r["east_m"]) for r in rows])
    fig, ax = plt.subplots(figsize=(12, 3.6))
    for wall in scenario.world.walls:
        w = np.array(wall)
        ax.plot(w[:, 1], w[:, 0], "k-", linewidth=2)
    for poly in scenario.world.polygons:
        v = np.array(poly.vertices_ned_m + (poly.vertices_ned_m[0],))
        ax.fill(v[:, 1], v[:, 0], color="tab:red", alpha=0.6)
    for c in scenario.world.circles:
        ax.add_patch(plt.Circle((c.center_ned_m[1], c.center_ned_m[0]), c.radius_m, color="tab:orange"))
    ax.plot(e, n, "tab:blue", linewidth=1.5, label="boat (ground truth)")
    for k, (wn, we) in enumerate(scenario.mission_ned_m):
        ax.add_patch(plt.Circle((we, wn), scenario.arrival_radius_m, fill=False, linestyle="--", color="tab:green"))
        ax.plot(we, wn, "g*", markersize=10, label="waypoint" if k == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{scenario.name}: companion + SITL over MAVLink")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return out_png


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="towing-tank-1")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out")
    ap.add_argument("--timeout", type=float, default=120.0, help="wall seconds for the companion")
    ap.add_argument("--view", metavar="HOST:PORT", default=None,
                    help="serve the companion's live view there (companion run --view), e.g. 127.0.0.1:8080")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(args.scenario)
    bindir = Path(sys.executable).parent
    work = Path(tempfile.mkdtemp(prefix="pass-demo-"))
    fc_port, gcs_port = free_port(), free_port()
    lidar_link = work / "lidar"
    truth = out / f"demo-{scenario.name}-truth.csv"
    sitl_cmd = sitl_command(scenario.name, args.seed, fc_port, gcs_port, lidar_link, truth, 3600.0,
                            "--speedup", str(args.speedup))
    print(f"demo: starting the SITL on {scenario.name} at x{args.speedup:g} ({scenario.description})")
    sitl = subprocess.Popen(sitl_cmd, stdout=open(work / "sitl.log", "w"), stderr=subprocess.STDOUT)
    companion = None
    try:
        gcs = connect_gcs(gcs_port)
        n_points = start_mission(gcs, scenario)
        print(f"demo: ground station uploaded {n_points} waypoint(s); MANUAL, arming")
        logdir = out / "companion-log"
        companion_cmd = [str(bindir / "companion"), "run", "--fc", f"tcp:127.0.0.1:{fc_port}", "--lidar", str(lidar_link),
                         "--log", str(logdir), "--exit-when-done", "--max-runtime", str(args.timeout)]
        if args.view:
            companion_cmd += ["--view", args.view]
            print(f"demo: the live view at http://{args.view}/")
        companion = subprocess.Popen(companion_cmd, stdout=subprocess.PIPE, stderr=open(work / "companion.log", "w"), text=True)
        deadline = time.monotonic() + args.timeout + 30.0
        while companion.poll() is None and time.monotonic() < deadline:
            _gcs_heartbeat(gcs)
            msg = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER:
                print(f"  GCS <- companion: {msg.text}")
        if companion.poll() is None:
            companion.send_signal(signal.SIGINT)
        companion_out = companion.communicate(timeout=15)[0]
    finally:
        stop_processes(companion, sitl)
    result = evaluate(truth, scenario.mission_ned_m[-1], scenario.arrival_radius_m)
    logs = loop_logs(out / "companion-log")
    picture = plot_demo(scenario, truth, out / f"demo-{scenario.name}.png")
    panels = None
    if logs:
        from companion.viz import plot_run

        panels = plot_run(logs[-1], out / f"demo-{scenario.name}-panels.png", f"{scenario.name}: companion log")
    print(companion_out.strip())
    print(f"demo: {scenario.name}: reached={result['reached']} collisions={result['collisions']} "
          f"min_clearance={result['min_clearance_m']} m time={result['time_s']} s")
    print(f"demo: plot {picture}" + (f" and {panels}" if panels else ""))
    (out / f"demo-{scenario.name}.json").write_text(json.dumps(result, indent=1))
    return 0 if result["reached"] and result["collisions"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
