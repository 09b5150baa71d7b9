"""The companion against the SITL over MAVLink on loopback: latency, start-up, memory, pace.

One session (:func:`session`) is what ``experiments.demo`` does, without the pictures:

1. ``boat-sitl`` on a scenario, with a MAVLink TCP port for the companion, one for the
   ground station, and the RPLidar on a pseudo-terminal; at full speed (``speedup`` 0) in
   lockstep with the companion (``--lockstep``: each scan waits for its command);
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
  in its ``.tlog``, between its first and its last command
  (``experiments.demo.tlog_figures``);
- the outcome from the SITL's ground truth (``experiments.demo.evaluate``), to show that
  the loop still did its job at that pace.
"""
from __future__ import annotations

import csv
import math
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.demo import run_session, session_outcome, tlog_figures  # noqa: E402


def _latencies_ms(csv_path: Path) -> np.ndarray:
    with open(csv_path, newline="", encoding="utf-8") as fh:
        values = [float(r["latency_ms"]) for r in csv.DictReader(fh) if r.get("latency_ms")]
    return np.asarray(values, dtype=float)


def session(scenario_name: str = "towing-tank-1", speedup: float = 1.0, seed: int = 0, timeout_s: float = 180.0,
            keep: Path | None = None, lockstep: bool | None = None,
            companion_args: tuple[str, ...] = ()) -> dict[str, Any]:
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
    lockstep : bool, optional
        ``boat-sitl --lockstep``; default: at full speed only.
    companion_args : tuple of str
        More arguments for ``companion run`` (``--view HOST:PORT``, ...).

    Returns
    -------
    dict
        ``latency_ms`` {p50, p99, n}, ``startup_s``, ``rss_mb`` (peak VmRSS), ``hwm_mb``,
        ``fast_time_factor``, ``outcome`` (reached, collisions, ...), ``summary_line``.
    """
    step_locked = speedup == 0 if lockstep is None else lockstep
    run = run_session(scenario_name, seed=seed, speedup=speedup, lockstep=step_locked, timeout_s=timeout_s,
                      companion_args=companion_args)
    try:
        lat = _latencies_ms(run.companion_csv) if run.companion_csv else np.empty(0)
        figures = tlog_figures(run.companion_tlog, run.launched_wall_s) if run.companion_tlog else \
            {"startup_s": None, "fast_time_factor": None}
        outcome = session_outcome(run, scenario_name)
        summary = next((line for line in run.companion_stdout.splitlines() if line.startswith("loop latency")), "")
        result = {
            "scenario": scenario_name,
            "speedup": speedup,
            "lockstep": step_locked,
            "latency_ms": {
                "p50": float(np.percentile(lat, 50)) if lat.size else math.nan,
                "p99": float(np.percentile(lat, 99)) if lat.size else math.nan,
                "n": int(lat.size),
            },
            "startup_s": figures["startup_s"],
            "rss_mb": run.rss_peak_kb / 1024.0 if run.rss_peak_kb else None,
            "hwm_mb": run.hwm_kb / 1024.0 if run.hwm_kb else None,
            "fast_time_factor": figures["fast_time_factor"],
            "outcome": outcome,
            "summary_line": summary,
        }
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            for p in run.workdir.rglob("*"):
                if p.is_file():
                    shutil.copy2(p, keep / p.name)
    finally:
        shutil.rmtree(run.workdir, ignore_errors=True)
    return result


if __name__ == "__main__":
    import json

    speed = float(sys.argv[1]) if len(sys.argv) > 1 else 1.0
    print(json.dumps(session(speedup=speed), default=str))
