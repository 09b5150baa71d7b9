"""The companion against the SITL over MAVLink on loopback: latency, start-up, memory, pace.

One session (:func:`session`) is what ``experiments.demo`` does, without the pictures:

1. ``boat-sitl`` on a scenario, with a MAVLink TCP port for the companion, one for the
   ground station, and the RPLidar on a pseudo-terminal;
2. as the ground station: wait for the GPS fix, upload the mission, MANUAL, arm; then the
   ground-station link is closed so that reading it costs nothing (the GCS failsafe is off
   by default, ``FS_GCS_ENABLE = 0``);
3. ``companion run --exit-when-done --log DIR`` against it, its resident memory sampled
   from ``/proc`` while it runs.

Figures of a session, from the companion's own records:

- ``latency_ms`` p50 / p99: the ``latency_ms`` column of its CSV log (sensor message in
  to command out, host monotonic clock), the same numbers as its summary line;
- ``startup_s``: from launching ``companion run`` to the first RC override carrying a PWM
  value, by the send time stamp in its ``.tlog`` (both ``time.time()``);
- ``rss_mb``: the largest resident set size seen (``VmRSS``, sampled every 0.1 s) and the
  kernel's high-water mark ``VmHWM`` read at the last sample;
- ``fast_time_factor``: simulated seconds per wall second while the companion drives, from
  the ``time_boot_ms`` of the ATTITUDE messages it received and their receive time stamps
  in its ``.tlog``, between its first and its last command;
- the outcome from the SITL's ground truth (``experiments.demo.evaluate``), to show that
  the loop still did its job at that pace.
"""
from __future__ import annotations

import contextlib
import csv
import math
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.demo import (  # noqa: E402
    command,
    connect_gcs,
    evaluate,
    free_port,
    stop_processes,
    upload_mission,
    wait_ready,
)
from sitl.world import load_scenario  # noqa: E402

mavlink = mavutil.mavlink


def _status_kb(pid: int, field: str) -> int | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _tlog_figures(tlog: Path, launched_wall_s: float) -> dict[str, Any]:
    """Start-up and pace from the companion's tlog (see the module docstring)."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    first_cmd = last_cmd = None
    attitude: list[tuple[float, float]] = []  # (receive wall s, time_boot s)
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
    log.close()
    out: dict[str, Any] = {"startup_s": None if first_cmd is None else first_cmd - launched_wall_s, "fast_time_factor": None}
    if first_cmd is not None and last_cmd is not None and last_cmd > first_cmd:
        inside = [(w, s) for w, s in attitude if first_cmd <= w <= last_cmd]
        if len(inside) >= 2 and inside[-1][0] > inside[0][0]:
            out["fast_time_factor"] = (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])
    return out


def _latencies_ms(csv_path: Path) -> np.ndarray:
    with open(csv_path, newline="", encoding="utf-8") as fh:
        values = [float(r["latency_ms"]) for r in csv.DictReader(fh) if r.get("latency_ms")]
    return np.asarray(values, dtype=float)


def session(scenario_name: str = "towing-tank-1", speedup: float = 1.0, seed: int = 0, timeout_s: float = 180.0,
            keep: Path | None = None) -> dict[str, Any]:
    """One SITL + companion run over loopback MAVLink (module docstring).

    Parameters
    ----------
    scenario_name : str
        SITL scenario with a mission.
    speedup : float
        SITL pace, simulated s per wall s; 0 = as fast as it can.
    seed : int
        Seed of the SITL's noise.
    timeout_s : float
        Wall seconds the companion may run.
    keep : Path, optional
        Copy the logs here (default: deleted).

    Returns
    -------
    dict
        ``latency_ms`` {p50, p99, n}, ``startup_s``, ``rss_mb`` (peak VmRSS), ``hwm_mb``,
        ``fast_time_factor``, ``outcome`` (reached, collisions, ...), ``summary_line``.
    """
    scenario = load_scenario(scenario_name)
    bindir = Path(sys.executable).parent
    work = Path(tempfile.mkdtemp(prefix="pass-bench-"))
    fc_port, gcs_port = free_port(), free_port()
    lidar_link = work / "lidar"
    truth = work / "truth.csv"
    pace = ["--fast"] if speedup == 0 else ["--speedup", str(speedup)]
    sitl_cmd = [str(bindir / "boat-sitl"), "--scenario", scenario.name, "--seed", str(seed),
                "--mavlink", f"tcpin:127.0.0.1:{fc_port}", "--mavlink", f"tcpin:127.0.0.1:{gcs_port}",
                *pace, "--duration", "100000", "--lidar-link", str(lidar_link), "--log", str(truth)]
    sitl_log = open(work / "sitl.log", "w", encoding="utf-8")  # noqa: SIM115 - closed below
    sitl = subprocess.Popen(sitl_cmd, stdout=sitl_log, stderr=subprocess.STDOUT)
    companion = None
    rss_peak_kb = 0
    hwm_kb = 0
    out_text = ""
    try:
        with contextlib.redirect_stdout(sys.stderr):  # pymavlink prints its connection retries
            gcs = connect_gcs(gcs_port)
        wait_ready(gcs)
        from companion.frames import LocalNedFrame

        frame = LocalNedFrame(scenario.home_lat_deg, scenario.home_lon_deg)
        points = [tuple(float(x) for x in frame.to_geodetic(n, e)) for n, e in scenario.mission_ned_m]
        upload_mission(gcs, (scenario.home_lat_deg, scenario.home_lon_deg), points)
        command(gcs, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
        command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.close()
        logdir = work / "companion-log"
        companion_cmd = [str(bindir / "companion"), "run", "--fc", f"tcp:127.0.0.1:{fc_port}", "--lidar", str(lidar_link),
                         "--log", str(logdir), "--exit-when-done", "--max-runtime", str(timeout_s)]
        launched = time.time()
        companion = subprocess.Popen(companion_cmd, stdout=subprocess.PIPE, stderr=open(work / "companion.err", "w"),  # noqa: SIM115
                                     text=True)
        deadline = time.monotonic() + timeout_s + 30.0
        while companion.poll() is None and time.monotonic() < deadline:
            rss = _status_kb(companion.pid, "VmRSS")
            hwm = _status_kb(companion.pid, "VmHWM")
            rss_peak_kb = max(rss_peak_kb, rss or 0)
            hwm_kb = max(hwm_kb, hwm or 0)
            time.sleep(0.1)
        if companion.poll() is None:
            companion.send_signal(signal.SIGINT)
        out_text = companion.communicate(timeout=20)[0]
    finally:
        stop_processes(companion, sitl, 20.0)
        sitl_log.close()
    logs = sorted(p for p in (work / "companion-log").glob("companion-*.csv") if not p.name.endswith(".obstacles.csv"))
    tlogs = sorted((work / "companion-log").glob("companion-*.tlog"))
    lat = _latencies_ms(logs[-1]) if logs else np.empty(0)
    figures = _tlog_figures(tlogs[-1], launched) if tlogs else {"startup_s": None, "fast_time_factor": None}
    outcome = evaluate(truth, scenario.mission_ned_m[-1], scenario.arrival_radius_m) if truth.exists() else {}
    summary = next((line for line in out_text.splitlines() if line.startswith("loop latency")), "")
    result = {
        "scenario": scenario.name,
        "speedup": speedup,
        "latency_ms": {
            "p50": float(np.percentile(lat, 50)) if lat.size else math.nan,
            "p99": float(np.percentile(lat, 99)) if lat.size else math.nan,
            "n": int(lat.size),
        },
        "startup_s": figures["startup_s"],
        "rss_mb": rss_peak_kb / 1024.0 if rss_peak_kb else None,
        "hwm_mb": hwm_kb / 1024.0 if hwm_kb else None,
        "fast_time_factor": figures["fast_time_factor"],
        "outcome": outcome,
        "summary_line": summary,
    }
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        for p in work.rglob("*"):
            if p.is_file():
                shutil.copy2(p, keep / p.name)
    shutil.rmtree(work, ignore_errors=True)
    return result


if __name__ == "__main__":
    import json

    speed = float(sys.argv[1]) if len(sys.argv) > 1 else 1.0
    print(json.dumps(session(speedup=speed), default=str))
