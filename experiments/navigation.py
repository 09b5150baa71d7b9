"""Navigation experiments: the paper's towing tank (Figs. 12-13), the KABOAT course, a campaign.

Each scenario experiment runs the companion's own autopilot in the closed loop of
:mod:`experiments.harness` (fast time, deterministic for a seed) and returns one flat
dict with the keys of :data:`SCENARIO_KEYS`:

- ``reached`` -- the mission finished inside the arrival circle;
- ``collisions`` -- how many times the hull went from clear to touching (any overlap of
  the 1.2 m x 0.64 m hull rectangle at its true pose with a wall or an obstacle);
- ``min_clearance_m`` -- the smallest distance between that rectangle and any wall or
  obstacle over the run (negative: a penetration depth);
- ``time_s`` -- simulated time at the end of the run;
- ``max_heading_error_deg`` -- the largest |ψd - ψ| the controller saw.

Extra keys: ``path_length_m``, ``left_course`` (the hull centre left the course's
keep-in polygon, where the scenario has one: KABOAT's sides are a failure line the
LiDAR cannot see) and ``planner``.

Over real MAVLink (``--mavlink``, :func:`mavlink_navigation`): the same scenario with
the SITL and ``companion run`` as processes (:func:`experiments.demo.run_session`, the
SITL as fast as it goes in lockstep with the companion), figured from the SITL's ground
truth (``experiments.demo.evaluate``) and the companion's log, next to the in-process
run of the same seed.  The two paths share the models and the companion's code, not the
noise draws or the start-up (the processes spend simulated time connecting), so they
agree in outcome, not to the centimetre.  ``time_s`` differs by definition: in process
the end of the run (5 s after arrival), over MAVLink from the first thrust to the
arrival circle; ``time_to_goal_s`` is that same figure for both.

``campaign(n, seed, workers, scheduler)`` draws ``n`` random buoy fields
(:func:`campaign_field`) and runs each with the paper's planner and with ours, on the
same field and the same sensor noise.  The runs go to a
:class:`concurrent.futures.ProcessPoolExecutor` over the local cores, or, given a Dask
scheduler address, to that cluster through ``dask.distributed.Client.get_executor`` --
the same ``submit`` / ``as_completed`` code path either way.  A progress bar goes to
stderr.

Outcomes of a campaign run, in this order: ``collision`` (the hull touched anything),
``left`` (the hull centre left the course), ``timeout`` (not arrived within the time
limit), else ``success``.
"""
from __future__ import annotations

import concurrent.futures
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterable, TextIO

import numpy as np

from companion.io.params import load_params
from companion.params import CompanionParams
from experiments.buoy_fields import BuoyFieldSpec, random_buoy_field
from experiments.harness import RunResult, run_scenario, with_planner
from sitl.geometry import World
from sitl.scenario import Scenario, load_scenario

SCENARIO_KEYS = ("reached", "collisions", "min_clearance_m", "time_s", "max_heading_error_deg")
CAMPAIGN_KEYS = ("success_rate", "collision_rate", "timeout_rate", "mean_path_length_ratio", "min_clearance_m_p5")
PLANNERS = ("paper", "ours")
FIELD_KINDS = ("grid", "narrow", "decoy")


class ExperimentError(ValueError):
    """A bad argument to an experiment (a negative count, an unknown planner)."""


# --------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------


def _inside_polygon(north_m: np.ndarray, east_m: np.ndarray, polygon: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Even-odd test of points against a polygon given as (north, east) vertices."""
    inside = np.zeros(north_m.shape, dtype=bool)
    n = len(polygon)
    for i in range(n):  # a loop over the polygon's edges
        (n1, e1), (n2, e2) = polygon[i], polygon[(i + 1) % n]
        if e1 == e2:
            continue
        crosses = (e1 > east_m) != (e2 > east_m)
        n_at = n1 + (east_m - e1) * (n2 - n1) / (e2 - e1)
        inside ^= crosses & (north_m < n_at)
    return inside


def left_course(run: RunResult, scenario: Scenario) -> bool:
    """Whether the hull centre ever left the scenario's keep-in polygon (False without one)."""
    if not scenario.keep_in_ned_m or run.north_m.size == 0:
        return False
    return bool(not _inside_polygon(run.north_m, run.east_m, scenario.keep_in_ned_m).all())


def scenario_result(run: RunResult, scenario: Scenario, planner: str) -> dict[str, Any]:
    """The flat result dict of a scenario experiment (keys: module docstring)."""
    return {
        "reached": bool(run.reached),
        "collisions": int(run.collisions),
        "min_clearance_m": round(float(run.min_clearance_m), 3),
        "time_s": round(float(run.time_s), 2),
        "max_heading_error_deg": round(float(run.max_heading_error_deg), 1),
        "path_length_m": round(float(run.path_length_m), 2),
        "left_course": left_course(run, scenario),
        "planner": planner,
    }


def outcome(result: dict[str, Any]) -> str:
    """``collision``, ``left``, ``timeout`` or ``success`` (checked in that order)."""
    if result["collisions"] > 0:
        return "collision"
    if result["left_course"]:
        return "left"
    if not result["reached"]:
        return "timeout"
    return "success"


def summarise(results: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Campaign figures of one planner over its runs.

    ``mean_path_length_ratio`` is the mean, over the successful runs, of the path length
    divided by the straight distance from start to goal (``straight_m`` of each run);
    ``min_clearance_m_p5`` is the 5th percentile (linear interpolation) of the runs'
    minimum clearances, all runs included.  Rates are fractions of all runs.
    """
    rows = list(results)
    n = len(rows)
    if n == 0:
        raise ExperimentError("no runs to summarise")
    kinds = [outcome(r) for r in rows]
    ratios = [r["path_length_m"] / r["straight_m"] for r, k in zip(rows, kinds) if k == "success"]
    clear = np.array([r["min_clearance_m"] for r in rows], dtype=float)
    return {
        "success_rate": kinds.count("success") / n,
        "collision_rate": kinds.count("collision") / n,
        "timeout_rate": kinds.count("timeout") / n,
        "left_course_rate": kinds.count("left") / n,
        "mean_path_length_ratio": round(float(np.mean(ratios)), 3) if ratios else None,
        "min_clearance_m_p5": round(float(np.percentile(clear, 5.0)), 3),
        "runs": n,
    }


# --------------------------------------------------------------------------------------
# Scenario experiments
# --------------------------------------------------------------------------------------


def _params(params: CompanionParams | None, planner: str) -> CompanionParams:
    if planner not in PLANNERS:
        raise ExperimentError(f"planner must be one of {PLANNERS}, got {planner!r}")
    return with_planner(params if params is not None else load_params(), planner)


def run_navigation(
    scenario: Scenario | str,
    planner: str = "ours",
    seed: int = 0,
    params: CompanionParams | None = None,
    max_time_s: float = 180.0,
    plot: str | Path | None = None,
) -> tuple[dict[str, Any], RunResult, Scenario]:
    """One closed-loop run; the result dict, the run with its time series, the scenario.

    ``plot``: write the Fig. 12/13-style panels (:func:`plot_run`) to this PNG file.
    """
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    run = run_scenario(sc, _params(params, planner), seed, max_time_s)
    result = scenario_result(run, sc, planner)
    if plot is not None:
        plot_run(run, sc, plot, f"{sc.name}, planner {planner}, seed {seed}")
    return result, run, sc


def time_to_goal_s(run: RunResult, scenario: Scenario) -> float | None:
    """Simulated time from the start to the first step inside the last waypoint's arrival circle."""
    goal = scenario.mission_ned_m[-1]
    if run.t_s.size == 0:
        return None
    inside = np.hypot(run.north_m - goal[0], run.east_m - goal[1]) < scenario.arrival_radius_m
    return round(float(run.t_s[np.argmax(inside)]), 2) if inside.any() else None


def mavlink_navigation(name: str, seed: int = 0, timeout_s: float = 120.0,
                       progress: TextIO | None = sys.stderr) -> dict[str, Any]:
    """Scenario ``name`` over real MAVLink (module docstring): the :data:`SCENARIO_KEYS` and more.

    Extra keys: ``time_to_goal_s``, ``closest_to_goal_m``, ``fast_time_factor`` (simulated
    s per wall s while the companion drove, from its ``.tlog``:
    :func:`experiments.demo.tlog_figures`), ``wall_s`` (the companion's start to its
    exit), ``latency_ms`` (p50, p99 of the companion's log), ``companion_status`` (its
    exit status) and ``_sitl_log`` (what the SITL printed).

    Raises
    ------
    ExperimentError
        When the processes cannot be started or the SITL does not answer.
    """
    import shutil
    import subprocess

    from experiments.demo import run_session, session_outcome, tlog_figures

    try:
        session = run_session(name, seed=seed, speedup=0.0, lockstep=True, timeout_s=timeout_s, progress=progress)
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        raise ExperimentError(f"the run over MAVLink failed: {exc}") from exc
    try:
        result = session_outcome(session, name)
        result["time_to_goal_s"] = result["time_s"] if result["reached"] else None
        latencies: list[float] = []
        if session.companion_csv is not None:
            import csv

            with open(session.companion_csv, newline="", encoding="utf-8") as fh:
                latencies = [float(row["latency_ms"]) for row in csv.DictReader(fh) if row.get("latency_ms")]
        lat = np.asarray(latencies)
        result["latency_ms"] = {"p50": round(float(np.percentile(lat, 50)), 3) if lat.size else None,
                                "p99": round(float(np.percentile(lat, 99)), 3) if lat.size else None}
        pace = tlog_figures(session.companion_tlog, session.launched_wall_s) if session.companion_tlog else {}
        factor = pace.get("fast_time_factor")
        result["fast_time_factor"] = round(factor, 1) if factor is not None else None
        result["wall_s"] = round(session.wall_s, 2)
        result["companion_status"] = session.companion_status
        result["_sitl_log"] = session.sitl_stdout
    finally:
        shutil.rmtree(session.workdir, ignore_errors=True)
    return result


def towing_tank_1(seed: int = 0, planner: str = "ours", plot: str | Path | None = None,
                  params: CompanionParams | None = None) -> dict[str, Any]:
    """The paper's towing tank, case 1 (heading east, Fig. 12)."""
    return run_navigation("towing-tank-1", planner, seed, params, plot=plot)[0]


def towing_tank_2(seed: int = 0, planner: str = "ours", plot: str | Path | None = None,
                  params: CompanionParams | None = None) -> dict[str, Any]:
    """The paper's towing tank, case 2 (heading west, Fig. 13)."""
    return run_navigation("towing-tank-2", planner, seed, params, plot=plot)[0]


def kaboat(seed: int = 0, planner: str = "ours", plot: str | Path | None = None,
           params: CompanionParams | None = None) -> dict[str, Any]:
    """The KABOAT buoy course (SPEC.md's layout)."""
    return run_navigation("kaboat", planner, seed, params, plot=plot)[0]


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------


def draw_world(ax: Any, scenario: Scenario) -> None:
    """Walls, boxes and buoys of a scenario on axes whose x is east and y is north, m."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon as PolygonPatch

    world = scenario.world
    for wall in world.walls:
        p = np.asarray(wall)
        ax.plot(p[:, 1], p[:, 0], color="0.2", lw=1.5)
    for poly in world.polygons:
        v = np.asarray(poly.vertices_ned_m)
        ax.add_patch(PolygonPatch(v[:, ::-1], closed=True, facecolor="0.55", edgecolor="0.3"))
    for c in world.circles:
        ax.add_patch(CirclePatch((c.center_ned_m[1], c.center_ned_m[0]), c.radius_m, facecolor="tab:orange",
                                 edgecolor="0.3", lw=0.5))
    if scenario.keep_in_ned_m:
        k = np.asarray(scenario.keep_in_ned_m + scenario.keep_in_ned_m[:1])
        ax.plot(k[:, 1], k[:, 0], color="tab:red", lw=0.8, ls="--")


def plot_run(run: RunResult, scenario: Scenario, out_path: str | Path, title: str = "",
             hull_every_s: float = 1.0) -> Path:
    """Fig. 12/13-style panels of one run, to a PNG file.

    Panels: the trajectory over the obstacles (hull outlines every ``hull_every_s``, red
    where the clearance fell below 0.25 m), ψ and ψd, the heading error, the speed, and
    the port and starboard thrust.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon as PolygonPatch

    from sitl.geometry import hull_corners_ned_m

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(11, 11))
    grid = fig.add_gridspec(5, 1, height_ratios=[2.2, 1, 1, 1, 1], hspace=0.45)
    ax = fig.add_subplot(grid[0])
    draw_world(ax, scenario)
    ax.plot(run.east_m, run.north_m, color="tab:blue", lw=1.2, label="true track")
    ax.plot(run.est_east_m, run.est_north_m, color="tab:cyan", lw=0.6, alpha=0.7, label="estimate")
    t = run.t_s
    if t.size:
        marks = np.unique(np.searchsorted(t, np.arange(t[0], t[-1], hull_every_s)))
        for k in marks.tolist():
            corners = hull_corners_ned_m(run.north_m[k], run.east_m[k], math.radians(run.heading_deg[k]))
            tight = run.clearance_m.size > k and run.clearance_m[k] < 0.25
            ax.add_patch(PolygonPatch(corners[:, ::-1], closed=True, fill=False, lw=0.6,
                                      edgecolor="tab:red" if tight else "0.45"))
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title or scenario.name)
    ax.legend(loc="best", fontsize=8)
    panels = [
        ("heading (deg)", [(run.heading_deg, "ψ"), (run.desired_deg, "ψd")]),
        ("heading error (deg)", [(run.error_deg, "e")]),
        ("speed (m/s)", [(run.speed_m_s, "U")]),
        ("thrust (%)", [(run.port_pct, "port"), (run.stbd_pct, "starboard")]),
    ]
    for i, (label, series) in enumerate(panels):
        a = fig.add_subplot(grid[i + 1])
        for y, name in series:
            a.plot(t, y, lw=0.9, label=name)
        a.set_ylabel(label)
        a.grid(alpha=0.3)
        if len(series) > 1:
            a.legend(loc="upper right", fontsize=8)
    a.set_xlabel("time (s)")
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def plot_field(results: dict[str, tuple[RunResult, dict[str, Any]]], scenario: Scenario, out_path: str | Path,
               title: str = "") -> Path:
    """Tracks of several planners over one field (``{planner: (run, result)}``), to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 8))
    draw_world(ax, scenario)
    colours = {"paper": "tab:red", "ours": "tab:blue"}
    for name, (run, res) in results.items():
        ax.plot(run.east_m, run.north_m, color=colours.get(name, "k"), lw=1.2,
                label=f"{name}: {outcome(res)}, clearance {res['min_clearance_m']:.2f} m")
    ax.plot([scenario.start_east_m], [scenario.start_north_m], "k^")
    goal = scenario.mission_ned_m[-1]
    ax.plot([goal[1]], [goal[0]], "k*", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title or scenario.name)
    ax.legend(loc="lower left", fontsize=7)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------------------
# Campaign
# --------------------------------------------------------------------------------------

_BUOY_RADII_M = (0.15, 0.25, 0.4)  # several sizes: fenders to large mooring buoys


def _barrier_sites(rng: np.random.Generator, spec: BuoyFieldSpec, x_m: float, open_side: int,
                   pitch_m: float) -> list[tuple[float, float]]:
    """A row of buoys across the course at ``x_m``: a narrow gap near the centre line, and
    a wide opening toward the side ``open_side`` (+1 or -1), away from the goal."""
    r = spec.buoy_radius_m
    gap_centre = float(rng.uniform(-1.0, 1.0))
    gap_free = float(rng.uniform(1.4, 2.0))  # the hull (0.64 m) plus 0.38..0.68 m
    limit = spec.half_width_m - spec.side_margin_m
    open_edge = float(rng.uniform(1.5, 2.5))  # the row stops this far out on the open side
    sites = []
    for side in (+1, -1):
        y = gap_centre + side * (0.5 * gap_free + r)
        stop = open_edge if side == open_side else limit
        while abs(y) <= stop:
            sites.append((x_m, y))
            y += side * pitch_m
    return sites


def campaign_field(seed: int, index: int) -> tuple[str, Scenario]:
    """The ``index``-th random field of a campaign: ``(kind, scenario)``, deterministic.

    Kinds, in turn:

    - ``grid``: the KABOAT rules (:func:`experiments.buoy_fields.random_buoy_field`), 12-24 buoys,
      each of 0.15, 0.25 or 0.4 m radius;
    - ``narrow``: 18-24 buoys jittered by ±0.8 m only 1.9 m apart, radius up to 0.35 m:
      many gaps narrower than the hull plus margins, a few barely wide enough;
    - ``decoy``: two rows across the course, each with a narrow gap (1.4-2.0 m free)
      near the centre line and a wide opening toward a side, the far side from the goal
      (the two rows open to opposite sides); the sides are the course's keep-in line,
      which the LiDAR does not see.

    Every field keeps a free path for a disc of the hull's half width plus 0.15 m
    (checked by ``random_buoy_field``); shrinking buoys afterwards only widens gaps.
    """
    rng = np.random.default_rng([int(seed), int(index), 20201])
    kind = FIELD_KINDS[index % len(FIELD_KINDS)]
    name = f"campaign-{seed}-{index}-{kind}"
    if kind == "grid":
        spec = BuoyFieldSpec(buoy_radius_m=max(_BUOY_RADII_M))
        sc = random_buoy_field(rng, int(rng.integers(12, 25)), spec, name=name)
        radius_choices: tuple[float, ...] = _BUOY_RADII_M
    elif kind == "narrow":
        spec = BuoyFieldSpec(buoy_radius_m=0.35, jitter_m=0.8, min_spacing_m=1.9)
        sc = random_buoy_field(rng, int(rng.integers(18, 25)), spec, name=name)
        radius_choices = (0.25, 0.35)
    else:
        base = BuoyFieldSpec(buoy_radius_m=0.25, jitter_m=0.05, min_spacing_m=1.25)
        first = int(rng.choice((-1, 1)))
        pitch = float(rng.uniform(1.3, 1.45))  # 0.8-0.95 m free between row buoys: too narrow
        sites = (_barrier_sites(rng, base, float(rng.uniform(6.0, 8.0)), first, pitch)
                 + _barrier_sites(rng, base, float(rng.uniform(13.0, 15.0)), -first, pitch))
        spec = replace(base, sites_xy_m=tuple(sites), min_buoys=1, max_buoys=len(sites))
        sc = random_buoy_field(rng, len(sites), spec, name=name)
        radius_choices = (0.25,)
    gates = set(spec.gate_buoys())
    circles = tuple(c if c in gates else replace(c, radius_m=min(c.radius_m, float(rng.choice(radius_choices))))
                    for c in sc.world.circles)
    world = World(walls=sc.world.walls, circles=circles, polygons=sc.world.polygons)
    return kind, replace(sc, world=world, description=f"{kind} field: {sc.description}")


@dataclass(frozen=True, slots=True)
class CampaignTask:
    """One campaign run: field ``index`` of campaign ``seed`` with ``planner``."""

    seed: int
    index: int
    planner: str
    max_time_s: float
    params: CompanionParams | None = None


def run_campaign_task(task: CampaignTask) -> dict[str, Any]:
    """Run one campaign task (in a worker process or on a Dask worker)."""
    kind, sc = campaign_field(task.seed, task.index)
    run_seed = task.seed * 100_003 + task.index  # the same sensor noise for both planners
    result, _, _ = run_navigation(sc, task.planner, run_seed, task.params, task.max_time_s)
    start = (sc.start_north_m, sc.start_east_m)
    goal = sc.mission_ned_m[-1]
    result.update(index=task.index, kind=kind, straight_m=math.hypot(goal[0] - start[0], goal[1] - start[1]))
    return result


class ProgressBar:
    """A one-line text progress bar (stderr by default); silent when ``stream`` is None."""

    def __init__(self, total: int, stream: TextIO | None = sys.stderr, width: int = 30,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.stream, self.width, self.clock = total, stream, width, clock
        self.done = 0
        self.t0 = clock()

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.stream is None:
            return
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        elapsed = self.clock() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else math.nan
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} runs"
                          f"  {elapsed:6.0f} s elapsed, {eta:5.0f} s to go")
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _executor(workers: int | None, scheduler: str | None) -> tuple[concurrent.futures.Executor, Callable[[], None]]:
    """A process pool over the local cores, or a Dask cluster's executor; and its closer."""
    if scheduler is None:
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1)
        return pool, lambda: pool.shutdown(wait=True)
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise ExperimentError(
            "a Dask scheduler was given but dask.distributed is not installed: "
            "pip install 'pass-autopilot[cluster]'") from exc
    client = Client(scheduler)
    executor = client.get_executor(pure=False)

    def close() -> None:
        executor.shutdown(wait=True)
        client.close()

    return executor, close


def run_tasks(fn: Callable[[Any], dict[str, Any]], tasks: list[Any], workers: int | None = None,
              scheduler: str | None = None, progress: TextIO | None = sys.stderr) -> list[dict[str, Any]]:
    """``fn(task)`` for every task, on a process pool of ``workers`` (default: all cores) or
    on the Dask cluster at ``scheduler``; results in the order they finish, with a progress bar."""
    bar = ProgressBar(len(tasks), progress)
    executor, close = _executor(workers, scheduler)
    results: list[dict[str, Any]] = []
    try:
        for future in concurrent.futures.as_completed([executor.submit(fn, task) for task in tasks]):
            results.append(future.result())
            bar.update()
    finally:
        close()
    return results


def campaign(
    n: int,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    max_time_s: float = 120.0,
    params: CompanionParams | None = None,
    progress: TextIO | None = sys.stderr,
    runs: list[dict[str, Any]] | None = None,
    planners: tuple[str, ...] = PLANNERS,
) -> dict[str, Any]:
    """``n`` random fields, each run with the paper's planner and with ours.

    Parameters
    ----------
    n : int
        Number of fields (``2 n`` runs).
    seed : int
        Campaign seed: fields and sensor noise follow from it.
    workers : int, optional
        Local worker processes (default: all cores); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://HOST:PORT``): run there instead.
    max_time_s : float
        Time limit of each run, s (simulated).
    params : CompanionParams, optional
        Parameters of both planners (default: ``params/boat.toml``); the paper's run
        applies :func:`experiments.harness.with_planner` ``"paper"`` to them.
    progress : text stream or None
        Where the progress bar goes (None: nowhere).
    runs : list, optional
        When given, every run's result dict is appended to it (for diagnosis).
    planners : tuple of str
        The planners to run (default both).

    Returns
    -------
    dict
        ``{"paper": {...}, "ours": {...}, "n": n, "seed": seed, "wall_time_s": ...}``
        with the figures of :func:`summarise` per planner.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ExperimentError(f"n must be a positive integer, got {n!r}")
    for planner in planners:
        if planner not in PLANNERS:
            raise ExperimentError(f"planner must be one of {PLANNERS}, got {planner!r}")
    tasks = [CampaignTask(seed, i, planner, max_time_s, params) for i in range(n) for planner in planners]
    t0 = time.monotonic()
    results = run_tasks(run_campaign_task, tasks, workers, scheduler, progress)
    results.sort(key=lambda r: (r["index"], r["planner"]))
    if runs is not None:
        runs.extend(results)
    out: dict[str, Any] = {name: summarise(r for r in results if r["planner"] == name) for name in planners}
    out.update(n=n, seed=seed, wall_time_s=round(time.monotonic() - t0, 1))
    return out


# The experiments of this module by name, as plain functions.
NAVIGATION_EXPERIMENTS: dict[str, Callable[..., dict[str, Any]]] = {
    "towing-tank-1": towing_tank_1,
    "towing-tank-2": towing_tank_2,
    "kaboat": kaboat,
    "campaign": campaign,
}


# --------------------------------------------------------------------------------------
# ``boat-sitl experiment NAME`` (experiments/cli.py merges EXPERIMENTS)
# --------------------------------------------------------------------------------------

PAPER_OUTCOME = {"towing-tank-1": "reached, no collision (Fig. 12)", "towing-tank-2": "reached, no collision (Fig. 13)",
                 "kaboat": "obstacles avoided (Fig. 14-15, KABOAT 2020)"}
SCENARIO_GOALS = {"reached": "True", "collisions": "0", "min_clearance_m": ">= 0.25"}


def _scenario_arguments(parser: Any) -> None:
    from experiments.common import add_gains_argument

    add_gains_argument(parser)
    parser.add_argument("--params", default=None, help="companion parameter file (default: the shipped boat.toml)")
    parser.add_argument("--max-time", type=float, default=180.0, help="simulated time limit, s (default 180)")
    parser.add_argument("--mavlink", action="store_true",
                        help="also run it over real MAVLink: the SITL and the companion as processes (lockstep), "
                             "next to the in-process run")
    parser.add_argument("--timeout", type=float, default=120.0, help="--mavlink: wall seconds the companion may run")


def _scenario_experiment(name: str) -> tuple[Callable[..., Any], Callable[..., Any], Callable[..., Any]]:
    def run(args: Any) -> dict[str, Any]:
        from experiments.common import companion_params

        params = companion_params(args)
        max_time = getattr(args, "max_time", 180.0)
        ours, run_ours, sc = run_navigation(name, "ours", args.seed, params, max_time)
        if getattr(args, "mavlink", False):
            if getattr(args, "params", None) is not None or getattr(args, "gains", "params") != "params":
                raise ExperimentError("--mavlink runs the companion with its shipped parameters: "
                                      "leave out --params and --gains")
            ours["time_to_goal_s"] = time_to_goal_s(run_ours, sc)
            over = mavlink_navigation(name, args.seed, getattr(args, "timeout", 120.0))
            result = {"path": "mavlink", **over}
            result["in_process"] = ours
            result["_runs"] = {"ours": run_ours, "scenario": sc}
            return result
        paper, run_paper, _ = run_navigation(name, "paper", args.seed, params, max_time)
        result = dict(ours)
        result["paper_planner"] = paper
        result["_runs"] = {"ours": run_ours, "paper": run_paper, "scenario": sc}
        return result

    def print_mavlink_table(result: dict[str, Any]) -> None:
        print(f"{name}: the companion over real MAVLink (SITL and companion as processes, lockstep) "
              f"and in process, same seed")
        print(f"  the paper: {PAPER_OUTCOME[name]}")
        print(f"  {'figure':24s} {'in process':>12s} {'MAVLink':>10s}   goal")
        inproc = result["in_process"]
        for key in (*SCENARIO_KEYS, "time_to_goal_s"):
            print(f"  {key:24s} {str(inproc.get(key)):>12s} {str(result.get(key)):>10s}   {SCENARIO_GOALS.get(key, '')}")
        lat = result.get("latency_ms") or {}
        print(f"  MAVLink: x{result.get('fast_time_factor')} fast time, {result.get('wall_s')} s wall, "
              f"latency p50 {lat.get('p50')} ms, p99 {lat.get('p99')} ms")

    def print_table(result: dict[str, Any]) -> None:
        if result.get("path") == "mavlink":
            print_mavlink_table(result)
            return
        print(f"{name}: the companion's own code in the loop on the SITL's boat, world and sensors")
        print(f"  the paper: {PAPER_OUTCOME[name]}")
        print(f"  {'figure':24s} {'paper planner':>14s} {'ours':>10s}   goal (ours)")
        for key in (*SCENARIO_KEYS, "path_length_m", "left_course"):
            print(f"  {key:24s} {str(result['paper_planner'][key]):>14s} {str(result[key]):>10s}"
                  f"   {SCENARIO_GOALS.get(key, '')}")

    def plot(result: dict[str, Any], out_path: Path) -> list[Path]:
        runs = result["_runs"]
        out = Path(out_path)
        ours_png = plot_run(runs["ours"], runs["scenario"], out, f"{name}, planner ours")
        if "paper" not in runs:
            return [ours_png]
        paper_png = plot_run(runs["paper"], runs["scenario"], out.with_name(out.stem + "-paper" + out.suffix),
                             f"{name}, planner paper")
        return [ours_png, paper_png]

    return run, print_table, plot


def _campaign_arguments(parser: Any) -> None:
    parser.add_argument("--n", type=int, default=50, help="number of random obstacle fields (2 runs each)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address, e.g. tcp://HOST:8786")
    parser.add_argument("--max-time", type=float, default=120.0, help="simulated time limit of each run, s")


def _campaign_run(args: Any) -> dict[str, Any]:
    runs: list[dict[str, Any]] = []
    result = campaign(args.n, args.seed, args.workers, args.scheduler, getattr(args, "max_time", 120.0), runs=runs)
    result["_runs"] = runs
    return result


def _campaign_print(result: dict[str, Any]) -> None:
    print(f"campaign: {result.get('n', '?')} random buoy fields, each with the paper's planner and ours")
    print(f"  {'figure':26s} {'paper':>10s} {'ours':>10s}")
    for key in result["ours"]:
        print(f"  {key:26s} {str(result['paper'].get(key)):>10s} {str(result['ours'].get(key)):>10s}")
    if "wall_time_s" in result:
        print(f"  wall time {result['wall_time_s']} s")


def _campaign_plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """Histograms of the runs' minimum clearances, ours and the paper's method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    for planner, colour in (("paper", "tab:red"), ("ours", "tab:blue")):
        c = [r["min_clearance_m"] for r in result["_runs"] if r["planner"] == planner]
        ax.hist(c, bins=40, alpha=0.6, color=colour, label=f"{planner}: success {result[planner]['success_rate']:.1%}")
    ax.axvline(0.25, color="k", ls=":", lw=1)
    ax.set_xlabel("minimum hull clearance of a run (m)")
    ax.set_ylabel("runs")
    ax.legend()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return [out]


def _registry() -> dict[str, Any]:
    from experiments.common import Experiment

    entries = {}
    for name in ("towing-tank-1", "towing-tank-2", "kaboat"):
        run, print_table, plot = _scenario_experiment(name)
        entries[name] = Experiment(run, print_table, plot, _scenario_arguments,
                                   f"{name}: reached / collisions / clearance, paper planner vs ours")
    entries["campaign"] = Experiment(_campaign_run, _campaign_print, _campaign_plot, _campaign_arguments,
                                     "random buoy fields: success, collision and timeout rates, paper vs ours")
    return entries


EXPERIMENTS = _registry()


def main(argv: list[str] | None = None) -> int:
    """``python -m experiments.navigation NAME [--seed S] [--planner P] [--plot OUT] [--json]``,
    or ``... campaign --n N [--seed S] [--workers W] [--scheduler tcp://HOST:PORT]``."""
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m experiments.navigation", description=main.__doc__)
    ap.add_argument("name", choices=sorted(NAVIGATION_EXPERIMENTS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planner", choices=PLANNERS, default="ours")
    ap.add_argument("--plot", default=None, help="PNG file for the Fig. 12/13-style panels")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--n", type=int, default=100, help="campaign: number of fields")
    ap.add_argument("--workers", type=int, default=None, help="campaign: local worker processes")
    ap.add_argument("--scheduler", default=None, help="campaign: Dask scheduler address, tcp://HOST:PORT")
    args = ap.parse_args(argv)
    if args.name == "campaign":
        result = campaign(args.n, args.seed, args.workers, args.scheduler)
    else:
        result = NAVIGATION_EXPERIMENTS[args.name](seed=args.seed, planner=args.planner, plot=args.plot)
    if args.json:
        print(json.dumps(result))
    else:
        rows = result.items() if args.name != "campaign" else (
            (f"{planner}.{key}", value) for planner in PLANNERS for key, value in result[planner].items())
        for key, value in rows:
            print(f"{key:32s} {value}")
        if args.name == "campaign":
            print(f"{'wall_time_s':32s} {result['wall_time_s']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
