"""LiDAR tilt in waves: the paper's second named limit, measured.

``boat-sitl experiment lidar-tilt [--n N] [--seed S] [--json] [--plot OUT]``

The KABOAT course in waves: the hull rolls and pitches sinusoidally (period 2.5 s, pitch a
quarter period behind roll, so the scan plane tilts round in a circle, the phase drawn per
run) with amplitudes of 0°, 4° and 8°, and the choppy surface returns 30 % of the beams
that meet it (``water_return_prob``).  The scan centre is 0.3 m above the water, so a beam
dipping by 4° meets the water at 4.3 m, by 8° at 2.2 m — inside the 5 m at which the
planner starts avoiding.  Each run is made two ways on the same sensor noise and waves:

- ``no_compensation``: our planner with ``[lidar_tilt] enabled = false`` — every return is
  an obstacle, as in the paper;
- ``compensated``: our planner with the default tilt compensation
  (``companion.perception.tilt``): the AHRS roll and pitch say which beams dip and where
  each meets the water; returns there are taken out.

Keys of ``--json``: per amplitude (``"0deg"``, ``"4deg"``, ``"8deg"``) and config, the
campaign's figures (``success_rate``, ``collision_rate``, ``timeout_rate``,
``mean_path_length_ratio``, ``min_clearance_m_p5``) and ``mean_time_s`` of the runs that
reached the goal.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from companion.io.params import load_params
from companion.params import CompanionParams
from experiments.harness import run_scenario, with_planner
from experiments.navigation import ExperimentError, run_tasks, scenario_result, summarise
from sitl.boat_model import WaveParams
from sitl.scenario import load_scenario
from sitl.sensors import LidarParams

CONFIGS = ("no_compensation", "compensated")
AMPLITUDES_DEG = (0.0, 4.0, 8.0)
WAVE_PERIOD_S = 2.5
WATER_RETURN_PROB = 0.3


def config_params(params: CompanionParams, config: str) -> CompanionParams:
    """The parameters of one of :data:`CONFIGS` (our planner either way)."""
    if config not in CONFIGS:
        raise ExperimentError(f"config must be one of {CONFIGS}, got {config!r}")
    p = with_planner(params, "ours")
    return replace(p, lidar_tilt=replace(p.lidar_tilt, enabled=config == "compensated"))


def waves_for(seed: int, index: int, amplitude_deg: float) -> WaveParams:
    """The waves of run ``index``: the amplitude given, a phase drawn from the seed."""
    phase = float(np.random.default_rng([seed, index, 11]).uniform(0.0, 2.0 * math.pi))
    return WaveParams(roll_amplitude_deg=amplitude_deg, pitch_amplitude_deg=amplitude_deg, period_s=WAVE_PERIOD_S,
                      roll_phase_rad=phase, pitch_phase_rad=phase - 0.5 * math.pi)


@dataclass(frozen=True, slots=True)
class TiltTask:
    seed: int
    index: int
    amplitude_deg: float
    config: str
    max_time_s: float
    params: CompanionParams | None = None


def run_tilt(task: TiltTask) -> dict[str, Any]:
    """One run (in a worker process)."""
    sc = load_scenario("kaboat")
    base = task.params if task.params is not None else load_params()
    params = config_params(base, task.config)
    lidar = LidarParams(range_max_m=params.obstacles.range_max_m, water_return_prob=WATER_RETURN_PROB,
                        mount_height_m=params.lidar_tilt.mount_height_m)
    run = run_scenario(sc, params, task.seed * 100_003 + task.index, task.max_time_s, lidar=lidar, record=False,
                       waves=waves_for(task.seed, task.index, task.amplitude_deg))
    result = scenario_result(run, sc, task.config)
    start, goal = (sc.start_north_m, sc.start_east_m), sc.mission_ned_m[-1]
    result.update(index=task.index, config=task.config, amplitude_deg=task.amplitude_deg,
                  straight_m=math.hypot(goal[0] - start[0], goal[1] - start[1]))
    return result


def lidar_tilt(n: int = 10, seed: int = 0, workers: int | None = None, max_time_s: float = 120.0,
               params: CompanionParams | None = None, progress: TextIO | None = sys.stderr,
               runs: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """``n`` runs per wave amplitude and config; figures per amplitude and config."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ExperimentError(f"n must be a positive integer, got {n!r}")
    tasks = [TiltTask(seed, i, a, c, max_time_s, params) for a in AMPLITUDES_DEG for i in range(n) for c in CONFIGS]
    t0 = time.monotonic()
    results = run_tasks(run_tilt, tasks, workers, None, progress)
    results.sort(key=lambda r: (r["amplitude_deg"], r["index"], CONFIGS.index(r["config"])))
    if runs is not None:
        runs.extend(results)
    out: dict[str, Any] = {}
    for a in AMPLITUDES_DEG:
        key = f"{a:g}deg"
        out[key] = {}
        for c in CONFIGS:
            rows = [r for r in results if r["amplitude_deg"] == a and r["config"] == c]
            fig = summarise(rows)
            reached = [r["time_s"] for r in rows if r["reached"] and r["collisions"] == 0]
            fig["mean_time_s"] = round(float(np.mean(reached)), 1) if reached else None
            out[key][c] = fig
    out.update(n=n, seed=seed, wall_time_s=round(time.monotonic() - t0, 1))
    return out


# --------------------------------------------------------------------------------------
# ``boat-sitl experiment lidar-tilt``
# --------------------------------------------------------------------------------------

def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=10, help="runs per wave amplitude (2 configs each; default 10)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument("--max-time", type=float, default=120.0, help="simulated time limit of each run, s")


def _run(args: argparse.Namespace) -> dict[str, Any]:
    return lidar_tilt(args.n, args.seed, args.workers, getattr(args, "max_time", 120.0))


def _print(result: dict[str, Any]) -> None:
    print(f"LiDAR tilt: the KABOAT course in waves (period {WAVE_PERIOD_S} s, {WATER_RETURN_PROB:.0%} of the beams "
          f"that meet the water return), {result['n']} runs each")
    print("  the paper: tilt spoils detection (its second named limit); no figure")
    print(f"  {'roll = pitch amplitude':24s} {'':14s} {'no compensation':>16s} {'compensated':>12s}")
    for amp, figs in ((k, v) for k, v in result.items() if k.endswith("deg")):
        for key in ("success_rate", "collision_rate", "timeout_rate", "mean_time_s", "min_clearance_m_p5"):
            a, b = figs["no_compensation"][key], figs["compensated"][key]
            fmt = (lambda v: f"{v:.0%}") if key.endswith("_rate") else (lambda v: str(v))
            print(f"  {amp:24s} {key:14s} {fmt(a):>16s} {fmt(b):>12s}")
    print(f"  wall time {result['wall_time_s']} s")


def _plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """The 5th-percentile clearance and the mean time to the goal against the wave amplitude."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    amps = list(AMPLITUDES_DEG)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for c, colour, label in (("no_compensation", "tab:red", "every return an obstacle"),
                             ("compensated", "tab:blue", "water returns taken out")):
        rows = [result[f"{a:g}deg"][c] for a in amps]
        ax1.plot(amps, [r["min_clearance_m_p5"] for r in rows], "o-", color=colour,
                 label=f"{label}; reached: {min(r['success_rate'] for r in rows):.0%} at worst")
        ax2.plot(amps, [r["mean_time_s"] if r["mean_time_s"] is not None else math.nan for r in rows], "o-",
                 color=colour, label=label)
    ax1.axhline(0.25, color="k", ls=":", lw=1)
    ax1.set_xlabel("roll and pitch amplitude (deg)")
    ax1.set_ylabel("5th percentile of the runs' min clearance (m)")
    ax2.set_xlabel("roll and pitch amplitude (deg)")
    ax2.set_ylabel("mean time to the goal (s)")
    ax1.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"KABOAT course in waves, {result['n']} runs per point", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return [out]


def _registry() -> dict[str, Any]:
    from experiments.common import Experiment

    return {"lidar-tilt": Experiment(_run, _print, _plot, _arguments,
                                     "the KABOAT course in waves: LiDAR tilt with and without compensation")}


EXPERIMENTS = _registry()
