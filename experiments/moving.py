"""Moving obstacles: the paper's first named limit, measured.

``boat-sitl experiment moving-obstacles [--n N] [--seed S] [--json] [--plot OUT]``

Each encounter is open water with the goal 30 m north of the start and one drifting buoy
(radius 0.25, 0.4 or 0.6 m) set on a collision course: it reaches a point of the track
10-20 m ahead when a boat cruising straight at 1.4 m/s would (within ±0.5 m of the track),
moving at 0.2-1.0 m/s in a direction drawn uniformly over the half circle — overtaken
(0°, slower than the boat, ahead on the track), crossing from either side (90°) or head-on
(180°).  Each encounter is run three times on the same sensor noise:

- ``paper``: the paper's method as written (:func:`experiments.harness.with_planner`
  ``"paper"``), which knows nothing of motion;
- ``ours_static``: our planner with moving-obstacle tracking switched off
  (``[tracking] enabled = false``): every scan is taken as a still picture;
- ``ours``: our planner with tracking (``companion.perception.tracking``): buoys are
  tracked across scans and the path each moving one will sweep is planned around.

Keys of ``--json``: ``paper``, ``ours_static`` and ``ours``, each ``{success_rate,
collision_rate, timeout_rate, mean_path_length_ratio, min_clearance_m_p5}`` as the
campaign's, and per speed band (``by_speed``) the collision rates.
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
from experiments.navigation import ExperimentError, draw_world, run_tasks, scenario_result, summarise
from sitl.geometry import Circle, World
from sitl.scenario import Scenario, load_scenario

CONFIGS = ("paper", "ours_static", "ours")
CRUISE_M_S = 1.4  # the boat's straight-line speed in open water with the default thrust schedule
START_DELAY_S = 1.5  # time to get under way
BUOY_RADII_M = (0.25, 0.4, 0.6)
SPEED_BANDS_M_S = ((0.2, 0.5), (0.5, 0.8), (0.8, 1.0))


def encounter(seed: int, index: int) -> Scenario:
    """Encounter ``index`` of the experiment with ``seed`` (deterministic)."""
    rng = np.random.default_rng([seed, index, 7])
    base = load_scenario("crossing-buoy")
    for _ in range(100):
        meet_n = float(rng.uniform(10.0, 20.0))
        meet_e = float(rng.uniform(-0.5, 0.5))
        speed = float(rng.uniform(0.2, 1.0))
        direction = math.radians(float(rng.uniform(0.0, 180.0))) * float(rng.choice((-1.0, 1.0)))
        radius = float(rng.choice(BUOY_RADII_M))
        t_meet = START_DELAY_S + meet_n / CRUISE_M_S
        vn, ve = speed * math.cos(direction), speed * math.sin(direction)
        start_n, start_e = meet_n - vn * t_meet, meet_e - ve * t_meet
        if math.hypot(start_n, start_e) - radius >= 4.0:  # not on top of the boat at the start
            break
    circle = Circle((start_n, start_e), radius, velocity_ned_m_s=(vn, ve))
    desc = (f"buoy r {radius} m at {speed:.2f} m/s heading {math.degrees(direction) % 360:.0f} deg, "
            f"on the track at ({meet_n:.1f}, {meet_e:.1f}) m at t = {t_meet:.1f} s")
    return replace(base, name=f"moving-{seed}-{index}", description=desc, world=World(circles=(circle,)))


def config_params(params: CompanionParams, config: str) -> CompanionParams:
    """The parameters of one of :data:`CONFIGS`."""
    if config == "paper":
        p = with_planner(params, "paper")
        return replace(p, tracking=replace(p.tracking, enabled=False))
    if config == "ours_static":
        p = with_planner(params, "ours")
        return replace(p, tracking=replace(p.tracking, enabled=False))
    if config == "ours":
        p = with_planner(params, "ours")
        return replace(p, tracking=replace(p.tracking, enabled=True))
    raise ExperimentError(f"config must be one of {CONFIGS}, got {config!r}")


@dataclass(frozen=True, slots=True)
class EncounterTask:
    seed: int
    index: int
    config: str
    max_time_s: float
    params: CompanionParams | None = None


def run_encounter(task: EncounterTask) -> dict[str, Any]:
    """One run (in a worker process)."""
    sc = encounter(task.seed, task.index)
    params = config_params(task.params if task.params is not None else load_params(), task.config)
    run = run_scenario(sc, params, task.seed * 100_003 + task.index, task.max_time_s, record=False)
    result = scenario_result(run, sc, task.config)
    circle = sc.world.circles[0]
    goal = sc.mission_ned_m[-1]
    result.update(index=task.index, config=task.config, straight_m=math.hypot(goal[0], goal[1]),
                  buoy_speed_m_s=round(math.hypot(*circle.velocity_ned_m_s), 3))
    return result


def moving_obstacles(n: int = 60, seed: int = 0, workers: int | None = None, max_time_s: float = 90.0,
                     params: CompanionParams | None = None, progress: TextIO | None = sys.stderr,
                     runs: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """``n`` encounters, each run with the three :data:`CONFIGS`; figures per config."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ExperimentError(f"n must be a positive integer, got {n!r}")
    tasks = [EncounterTask(seed, i, c, max_time_s, params) for i in range(n) for c in CONFIGS]
    t0 = time.monotonic()
    results = run_tasks(run_encounter, tasks, workers, None, progress)
    results.sort(key=lambda r: (r["index"], CONFIGS.index(r["config"])))
    if runs is not None:
        runs.extend(results)
    out: dict[str, Any] = {c: summarise(r for r in results if r["config"] == c) for c in CONFIGS}
    by_speed: dict[str, dict[str, float]] = {}
    for lo, hi in SPEED_BANDS_M_S:
        band = [r for r in results if lo <= r["buoy_speed_m_s"] < hi or (hi == SPEED_BANDS_M_S[-1][1] and r["buoy_speed_m_s"] == hi)]
        by_speed[f"{lo}-{hi} m/s"] = {c: round(sum(r["collisions"] > 0 for r in band if r["config"] == c)
                                              / max(1, sum(r["config"] == c for r in band)), 3) for c in CONFIGS}
    out.update(by_speed=by_speed, n=n, seed=seed, wall_time_s=round(time.monotonic() - t0, 1))
    return out


# --------------------------------------------------------------------------------------
# ``boat-sitl experiment moving-obstacles``
# --------------------------------------------------------------------------------------

def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=60, help="number of encounters (3 runs each; default 60)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument("--max-time", type=float, default=90.0, help="simulated time limit of each run, s")


def _run(args: argparse.Namespace) -> dict[str, Any]:
    runs: list[dict[str, Any]] = []
    result = moving_obstacles(args.n, args.seed, args.workers, getattr(args, "max_time", 90.0), runs=runs)
    result["_runs"] = runs
    return result


def _print(result: dict[str, Any]) -> None:
    print(f"moving obstacles: {result['n']} encounters with a drifting buoy on a collision course (0.2-1.0 m/s)")
    print("  the paper: static obstacles only (its first named limit); no figure")
    print(f"  {'figure':26s} {'paper':>10s} {'ours, static':>13s} {'ours':>10s}")
    def cell(key: str, value: Any) -> str:
        return f"{value:.1%}" if key.endswith("_rate") and isinstance(value, float) else str(value)

    for key in result["ours"]:
        print(f"  {key:26s} {cell(key, result['paper'].get(key)):>10s} {cell(key, result['ours_static'].get(key)):>13s}"
              f" {cell(key, result['ours'].get(key)):>10s}")
    print("  collision rate by buoy speed:")
    for band, rates in result["by_speed"].items():
        print(f"    {band:12s} {rates['paper']:>10.1%} {rates['ours_static']:>13.1%} {rates['ours']:>10.1%}")
    print(f"  wall time {result['wall_time_s']} s")


def _plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """Outcome rates per config, and one encounter's three paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax_bar, ax_map) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [1, 1.2]})
    x = np.arange(len(CONFIGS))
    bottom = np.zeros(len(CONFIGS))
    for key, colour in (("success_rate", "tab:green"), ("collision_rate", "tab:red"), ("timeout_rate", "tab:orange")):
        vals = np.array([result[c][key] for c in CONFIGS])
        ax_bar.bar(x, vals, bottom=bottom, color=colour, label=key.replace("_rate", ""))
        bottom += vals
    ax_bar.set_xticks(x, ["paper", "ours, static", "ours, tracking"])
    ax_bar.set_ylabel(f"fraction of {result['n']} encounters")
    ax_bar.legend(loc="lower right")
    # the first encounter where tracking changed the outcome, else the first one
    runs = result.get("_runs", [])
    pick = 0
    for i in range(result["n"]):
        rows = {r["config"]: r for r in runs if r["index"] == i}
        if rows and rows["ours_static"]["collisions"] > 0 and rows["ours"]["collisions"] == 0:
            pick = i
            break
    sc = encounter(result["seed"], pick)
    draw_world(ax_map, sc)
    base = load_params()
    for config, colour in (("paper", "tab:red"), ("ours_static", "tab:orange"), ("ours", "tab:blue")):
        run = run_scenario(sc, config_params(base, config), result["seed"] * 100_003 + pick, 90.0)
        ax_map.plot(run.east_m, run.north_m, color=colour, lw=1.5,
                    label=f"{config}: {'collision' if run.collisions else 'clear'}")
    c = sc.world.circles[0]
    t = np.linspace(0.0, 40.0, 9)
    ax_map.plot(c.center_ned_m[1] + c.velocity_ned_m_s[1] * t, c.center_ned_m[0] + c.velocity_ned_m_s[0] * t,
                "k.:", lw=0.8, label="buoy every 5 s")
    ax_map.set_xlim(-15, 15)
    ax_map.set_ylim(-2, 32)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("east (m)")
    ax_map.set_ylabel("north (m)")
    ax_map.set_title(f"encounter {pick}: {sc.description}", fontsize=7)
    ax_map.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return [out]


def _registry() -> dict[str, Any]:
    from experiments.common import Experiment

    return {"moving-obstacles": Experiment(_run, _print, _plot, _arguments,
                                           "drifting buoys on a collision course: paper vs ours without and with tracking")}


EXPERIMENTS = _registry()
