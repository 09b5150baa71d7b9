"""The companion on a starved CPU: one core, shared with a CPU hog (a Pi that also records video).

    python benchmarks/starved_cpu.py [--hogs 2] [--duration 90] [--json]

Two runs of the same session, one after the other: the SITL (``harbour-loop`` at real-time
pace, ×1) pinned to CPU 1; ``companion run`` pinned to CPU 0, first alone on it (the
baseline), then with ``--hogs`` busy-looping processes pinned to CPU 0 beside it, at the
same priority.  The SITL silences the LiDAR twice and the GPS once
(``--lidar-outage``, ``--gps-outage``) while the companion drives the loop.

Figures of each run, from the companion's CSV log:

- ``latency_ms`` p50 / p99: sensor message in to command out (its ``latency_ms`` column);
- per failsafe, ``late_s``: how much later than its timeout the companion acted, in wall
  time: the host time of its first step in ``lidar-stale`` (``no-gps``) minus the host time
  the flight controller's clock read ``outage start + lidar_timeout_s`` (``gps_timeout_s``).
  The FC clock is mapped to the host's from the steps before (the least-delayed message
  arrival: ``min(host_time_s - t_s)``).  The goal: never more than one loop period (0.1 s).

The goals: p99 ≤ 20 ms and every failsafe late by at most one loop period, on the starved run.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.io.params import load_params  # noqa: E402
from companion.io.telemetry import loop_logs  # noqa: E402
from experiments.demo import connect_gcs, free_port, sitl_command, start_mission  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402

SCENARIO = "harbour-loop"
LOOP_PERIOD_S = 0.1
P99_GOAL_MS = 20.0
#: (kind, start s, duration s) of the outages, simulated (= wall at x1) seconds since the SITL's boot.
OUTAGES = (("lidar", 35.0, 3.0), ("gps", 55.0, 5.0), ("lidar", 75.0, 3.0))


def _pinned(cpu: int):
    def pin() -> None:
        os.sched_setaffinity(0, {cpu})
    return pin


def run(hogs: int, duration_s: float, work: Path) -> dict[str, Any]:
    """One session with ``hogs`` CPU hogs beside the companion on CPU 0."""
    scenario = load_scenario(SCENARIO)
    fc_port, gcs_port = free_port(), free_port()
    lidar_link, truth = work / "lidar", work / "truth.csv"
    logdir = work / "log"
    outage_args = []
    for kind, start, dur in OUTAGES:
        outage_args += [f"--{kind}-outage", f"{start:g}:{dur:g}"]
    cmd = sitl_command(scenario.name, 0, fc_port, gcs_port, lidar_link, truth, duration_s + 60.0, "--speedup", "1",
                       *outage_args)
    bindir = Path(sys.executable).parent
    procs: list[subprocess.Popen[Any]] = []
    try:
        with open(work / "sitl.log", "w", encoding="utf-8") as log:
            sitl = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, preexec_fn=_pinned(1))
        procs.append(sitl)
        gcs = connect_gcs(gcs_port)
        start_mission(gcs, scenario)
        gcs.close()
        for _ in range(hogs):
            procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=_pinned(0)))
        with open(work / "companion.err", "w", encoding="utf-8") as err:
            companion = subprocess.Popen([str(bindir / "companion"), "run", "--fc", f"tcp:127.0.0.1:{fc_port}", "--lidar",
                                          str(lidar_link), "--log", str(logdir), "--max-runtime", f"{duration_s:g}"],
                                         stdout=subprocess.DEVNULL, stderr=err, preexec_fn=_pinned(0))
        procs.append(companion)
        companion.wait(timeout=duration_s + 60.0)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    logs = loop_logs(logdir)
    if not logs:
        raise SystemExit(f"starved_cpu: the companion wrote no log in {logdir} (see {work / 'companion.err'})")
    return figures(logs[-1])


def figures(csv_path: Path) -> dict[str, Any]:
    """Latency and failsafe lateness of one companion log (module docstring)."""
    fs = load_params(None).failsafe
    timeout = {"lidar": fs.lidar_timeout_s, "gps": fs.gps_timeout_s}
    mode_of = {"lidar": "lidar-stale", "gps": "no-gps"}
    with open(csv_path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("host_time_s")]
    t = np.array([float(r["t_s"]) for r in rows])
    host = np.array([float(r["host_time_s"]) for r in rows])
    lat = np.array([float(r["latency_ms"]) for r in rows if r.get("latency_ms")])
    out: dict[str, Any] = {"steps": len(rows), "latency_ms": {"p50": round(float(np.percentile(lat, 50)), 2),
                                                             "p99": round(float(np.percentile(lat, 99)), 2)},
                           "failsafes": []}
    for kind, start, _dur in OUTAGES:
        before = t < start
        offset = float(np.min(host[before] - t[before])) if before.any() else float("nan")
        due = start + timeout[kind]
        acted = [k for k, r in enumerate(rows) if t[k] >= start and r["mode"] == mode_of[kind]]
        if not acted:
            out["failsafes"].append({"kind": kind, "start_s": start, "late_s": None})
            continue
        k = acted[0]
        out["failsafes"].append({"kind": kind, "start_s": start, "acted_fc_s": round(float(t[k]), 3),
                                 "late_s": round(float(host[k] - (offset + due)), 3)})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hogs", type=int, default=2, help="busy-looping processes beside the companion on its core")
    p.add_argument("--duration", type=float, default=90.0, help="wall seconds of each run (default 90)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    if len(os.sched_getaffinity(0)) < 2:
        print("starved_cpu: needs 2 CPUs (the SITL on one, the companion and the hogs on the other)", file=sys.stderr)
        return 2
    result: dict[str, Any] = {"hogs": args.hogs, "load_before": os.getloadavg()[0]}
    for name, hogs in (("baseline", 0), ("starved", args.hogs)):
        work = Path(tempfile.mkdtemp(prefix=f"starved-{name}-"))
        try:
            started = time.monotonic()
            result[name] = run(hogs, args.duration, work)
            result[name]["wall_s"] = round(time.monotonic() - started, 1)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    s = result["starved"]
    late = [f["late_s"] for f in s["failsafes"]]
    result["goals"] = {"p99_le_20_ms": s["latency_ms"]["p99"] <= P99_GOAL_MS,
                       "failsafes_late_le_one_loop": all(v is not None and v <= LOOP_PERIOD_S for v in late)}
    result["load_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"companion on CPU 0 alone, then with {args.hogs} CPU hog(s) beside it; SITL x1 on CPU 1")
    print(f"{'run':<9} {'p50 ms':>7} {'p99 ms':>7}  failsafes late by (s)")
    for name in ("baseline", "starved"):
        r = result[name]
        fl = ", ".join(f"{f['kind']} {f['late_s']}" for f in r["failsafes"])
        print(f"{name:<9} {r['latency_ms']['p50']:>7.2f} {r['latency_ms']['p99']:>7.2f}  {fl}")
    g = result["goals"]
    print(f"goal p99 <= {P99_GOAL_MS:g} ms: {'met' if g['p99_le_20_ms'] else 'NOT MET'}; "
          f"every failsafe late by <= {LOOP_PERIOD_S:g} s: {'met' if g['failsafes_late_le_one_loop'] else 'NOT MET'}")
    print(f"load average {result['load_before']:.1f} before, {result['load_after']:.1f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
