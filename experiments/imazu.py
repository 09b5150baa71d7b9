"""The Imazu problems: the 22 standard ship encounters, run by the boat in one process.

``boat-sitl experiment imazu [--json] [--plot OUT.png] [--case N] [--workers W]``

Each case of ``experiments/data/imazu.toml`` (the table, its sources and the scale) puts
1-3 target ships on a collision course with the boat: hull rectangles
(``length_m`` × ``beam_m``, moving :class:`sitl.geometry.Polygon`) that keep course and
speed, seen by the simulated LiDAR like any obstacle.  The boat (1.0 m/s, by a
DO_CHANGE_SPEED) goes 120 m north through the meeting point.  Each case is run:

- tier ``lidar``: the targets are known only through the LiDAR (tracks of
  :mod:`companion.perception.tracking`, 12 m of range);
- tier ``ais``: the targets also carry AIS: their position reports (every 10 s, the class A
  rate at their speed) become the companion's AIS tracks, fused with the LiDAR's, as
  AIS_VESSEL from the flight controller does on the boat
  (:mod:`companion.perception.ais_tracks`);

each with the paper's method (which knows no targets, so its run is the same in both
tiers) and ours (COLREGs, :mod:`companion.planning.colregs`).

Figures per run: ``collided`` (the hulls touched), ``min_cpa_m`` (the closest centre to
centre distance to any target), ``path_ratio`` (path length over the 120 m straight line)
and ``colregs_ok`` (:func:`judge`).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

import numpy as np

from companion.frames import wrap_180_deg
from companion.io.params import CompanionParams, load_params
from companion.planning.colregs import ColregsParams, Target, classify, cpa_tcpa, safe_distance_m
from companion.planning.guidance import Mission, MissionStep, Waypoint
from experiments.common import ExperimentError
from experiments.harness import RunResult, run_scenario, with_planner
from experiments.navigation import run_tasks
from sitl.geometry import World
from sitl.scenario import load_scenario
from sitl.vessels import Vessel

DATA_PATH = Path(__file__).with_name("data") / "imazu.toml"
TIERS = ("lidar", "ais")
PLANNERS = ("paper", "ours")
GOAL_NORTH_M = 120.0
ARRIVAL_RADIUS_M = 2.5
MAX_TIME_S = 200.0
MMSI_BASE = 440_000_000  # the targets' MMSIs: 440000001.. (a made-up block)


@dataclass(frozen=True, slots=True)
class ShipStart:
    """A target ship at t = 0: centre (local NED, m), velocity (m/s), hull (m)."""

    north_m: float
    east_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    length_m: float
    beam_m: float

    @property
    def course_deg(self) -> float:
        return math.degrees(math.atan2(self.vel_east_m_s, self.vel_north_m_s)) % 360.0

    def at(self, t_s: float) -> tuple[float, float]:
        return self.north_m + self.vel_north_m_s * t_s, self.east_m + self.vel_east_m_s * t_s


def load_cases(path: Path = DATA_PATH) -> dict[int, tuple[ShipStart, ...]]:
    """The cases of the table: {case: target ships at t = 0}, scaled (see the file's header)."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ExperimentError(f"{path}: {exc}") from None
    own = float(data["own_speed_m_s"])
    meet_m = float(data["meet_nm"]) * float(data["m_per_nm"])
    t_meet = meet_m / own
    cases: dict[int, tuple[ShipStart, ...]] = {}
    for key, ships in data["cases"].items():
        out = []
        for ship in ships:
            speed = own * (float(data["slow_ratio"]) if ship.get("slow", False) else 1.0)
            c = math.radians(float(ship["course_deg"]))
            vn, ve = speed * math.cos(c), speed * math.sin(c)
            out.append(ShipStart(meet_m - vn * t_meet, -ve * t_meet, vn, ve, float(data["length_m"]),
                                 float(data["beam_m"])))
        cases[int(key)] = tuple(out)
    return dict(sorted(cases.items()))


def vessels(ships: tuple[ShipStart, ...], ais: bool) -> tuple[Vessel, ...]:
    """The ships as the scenario's vessels: hull rectangles on their courses, which the LiDAR
    sees; with ``ais``, each also sends AIS position reports at the class A rate for its
    speed, which reach the autopilot through the companion's AIS tracks as on the boat."""
    return tuple(Vessel(f"target {i + 1}", s.length_m, s.beam_m, (s.north_m, s.east_m),
                        math.hypot(s.vel_north_m_s, s.vel_east_m_s), s.course_deg, ais=ais,
                        mmsi=MMSI_BASE + i + 1 if ais else 0)
                 for i, s in enumerate(ships))


def case_mission(own_speed_m_s: float = 1.0) -> Mission:
    """DO_CHANGE_SPEED to the own ship's speed, then the goal 120 m north."""
    wp = Waypoint(GOAL_NORTH_M, 0.0, ARRIVAL_RADIUS_M)
    return Mission((wp,), steps=(MissionStep("speed", 1, speed_m_s=own_speed_m_s), MissionStep("waypoint", 2, wp)))


def run_case(case: int, ships: tuple[ShipStart, ...], tier: str, planner: str, params: CompanionParams,
             seed: int = 0) -> RunResult:
    """One run of a case (recorded, for the figures)."""
    base = load_scenario("open-water")
    sc = replace(base, name=f"imazu-{case}", description=f"Imazu problem {case}",
                 world=World(), vessels=vessels(ships, ais=tier == "ais" and planner == "ours"),
                 mission_ned_m=((GOAL_NORTH_M, 0.0),), arrival_radius_m=ARRIVAL_RADIUS_M)
    return run_scenario(sc, with_planner(params, planner), seed * 1009 + case, MAX_TIME_S, mission=case_mission())


def distances_m(run: RunResult, ships: tuple[ShipStart, ...]) -> np.ndarray:
    """Centre-to-centre distance to each ship at each recorded step, shape (steps, ships)."""
    cols = []
    for s in ships:
        n, e = s.north_m + s.vel_north_m_s * run.t_s, s.east_m + s.vel_east_m_s * run.t_s
        cols.append(np.hypot(n - run.north_m, e - run.east_m))
    return np.stack(cols, axis=1) if cols else np.empty((run.t_s.size, 0))


def initial_roles(ships: tuple[ShipStart, ...], own_length_m: float, cp: ColregsParams) -> list[str]:
    """Each ship's encounter as it stands at the start (own ship north at 1 m/s), at any range."""
    judge_p = replace(cp, active_range_m=2000.0)  # the largest allowed: every start of the table is nearer
    roles = []
    for i, s in enumerate(ships):
        tg = Target(s.north_m, s.east_m, s.vel_north_m_s, s.vel_east_m_s, s.length_m, s.beam_m, "truth", i)
        roles.append(classify(0.0, 0.0, 0.0, 1.0, 0.0, tg, own_length_m, judge_p)[0])
    return roles


def judge(run: RunResult, ships: tuple[ShipStart, ...], own_length_m: float, cp: ColregsParams) -> bool:
    """Whether the run kept the rules with every ship, by its role at the start.

    Each ship's duty runs from when it comes inside ``active_range_m`` (head-on: twice it)
    to the closest approach.

    - give-way or head-on: measured from the mission's course (north) or from the heading
      when the duty begins (the boat may be coming back from an earlier manoeuvre), the
      first manoeuvre (the heading off it by more than ``hold_tolerance_deg``, or already
      off it when the duty begins) is to starboard,
      reaches ``min_alteration_deg`` before the heading goes to port of the course, and
      begins while the TCPA (on the boat's heading at the mission's 1 m/s) is above
      ``ok_latest_tcpa_s``; no manoeuvre is needed when the ship is passed at
      ``pass_margin_m`` or more anyway and no risk of collision arose in the window (the
      CPA on the boat's heading at or beyond the pass distance throughout);
    - stand-on or overtaken: the heading when the duty begins (``c0``) is held within
      ``hold_tolerance_deg`` until the act threshold (the CPA on ``c0`` short of the pass
      distance with a TCPA of at most ``standon_act_tcpa_s``, 1 s of slack); not judged
      when a duty to keep clear of another ship (give-way, head-on, overtaking) overlaps,
      or when the boat is still off the course from an earlier manoeuvre;
    - overtaking: the ship is passed at ``pass_margin_m`` or more.
    """
    roles = initial_roles(ships, own_length_m, cp)
    if run.t_s.size == 0:
        return False
    d = distances_m(run, ships)
    windows = []
    for j, role in enumerate(roles):
        reach = cp.active_range_m * (2.0 if role == "head-on" else 1.0)
        inside = np.nonzero(d[:, j] < reach)[0]
        k0 = int(inside[0]) if inside.size else 0
        k1 = max(k0, int(np.argmin(d[:, j])))
        windows.append((k0, k1))
    give = [j for j, r in enumerate(roles) if r in ("give-way", "head-on", "overtaking")]
    for j, role in enumerate(roles):
        k0, k1 = windows[j]
        if role == "overtaking" and d[:, j].min() < cp.pass_margin_m:
            return False
        if role in ("give-way", "head-on"):
            if not _gave_way(run, ships[j], k0, k1, d[:, j].min(), own_length_m, cp):
                return False
        if role in ("stand-on", "overtaken"):
            overlap = any(windows[g][0] <= k1 and k0 <= windows[g][1] for g in give)
            off_course = abs(wrap_180_deg(float(run.heading_deg[k0]))) > cp.hold_tolerance_deg
            if not overlap and not off_course and not _stood_on(run, ships[j], k0, k1, own_length_m, cp):
                return False
    return True


def _deviation_deg(run: RunResult, k0: int, k1: int) -> np.ndarray:
    c0 = float(run.heading_deg[k0])
    return wrap_180_deg(run.heading_deg[k0 : k1 + 1] - c0)


def _gave_way(run: RunResult, ship: ShipStart, k0: int, k1: int, min_d: float, own_length_m: float,
              cp: ColregsParams) -> bool:
    """The give-way test from the mission's course (north), or from the heading when the duty began.

    Rules 14 and 15 bind vessels meeting or crossing "so as to involve risk of collision":
    when the CPA on the boat's heading (at the mission's speed) is at or beyond the pass
    distance all through the duty's window -- the boat, manoeuvring for another ship, never
    stood into danger with this one -- and the ship is passed at ``pass_margin_m`` or more,
    it has kept out of the way without a manoeuvre of its own."""
    if min_d >= cp.pass_margin_m and not _at_risk(run, ship, k0, k1, own_length_m, cp):
        return True
    return any(_gave_way_from(run, ship, k0, k1, min_d, ref, cp) for ref in (0.0, float(run.heading_deg[k0])))


def _at_risk(run: RunResult, ship: ShipStart, k0: int, k1: int, own_length_m: float, cp: ColregsParams) -> bool:
    """Whether, at some step of ``k0..k1``, the CPA on the boat's heading at 1 m/s (the range
    then, once the range opens) falls short of the pass distance."""
    tg = Target(ship.north_m, ship.east_m, ship.vel_north_m_s, ship.vel_east_m_s, ship.length_m, ship.beam_m,
                "truth", 0)
    pass_m = safe_distance_m(own_length_m, tg, cp)
    for k in range(k0, k1 + 1):
        n, e = ship.at(float(run.t_s[k]))
        h = math.radians(float(run.heading_deg[k]))
        if cpa_tcpa(n - run.north_m[k], e - run.east_m[k], ship.vel_north_m_s - math.cos(h),
                    ship.vel_east_m_s - math.sin(h))[0] < pass_m:
            return True
    return False


def _gave_way_from(run: RunResult, ship: ShipStart, k0: int, k1: int, min_d: float, ref_deg: float,
                   cp: ColregsParams) -> bool:
    dev = wrap_180_deg(run.heading_deg[k0 : k1 + 1] - ref_deg)  # starboard > 0
    off = np.nonzero(np.abs(dev) > cp.hold_tolerance_deg)[0]
    if off.size == 0:
        return min_d >= cp.pass_margin_m
    first = int(off[0])
    if dev[first] < 0.0:
        return False
    reached = np.nonzero(dev >= cp.min_alteration_deg)[0]
    if reached.size == 0 or dev[first : int(reached[0]) + 1].min() < -cp.hold_tolerance_deg:
        return False
    return _tcpa_at(run, ship, k0 + first) > cp.ok_latest_tcpa_s


def _stood_on(run: RunResult, ship: ShipStart, k0: int, k1: int, own_length_m: float, cp: ColregsParams) -> bool:
    dev = _deviation_deg(run, k0, k1)
    off = np.nonzero(np.abs(dev) > cp.hold_tolerance_deg)[0]
    if off.size == 0:
        return True
    k = k0 + int(off[0])
    c0 = math.radians(float(run.heading_deg[k0]))
    n, e = ship.at(float(run.t_s[k]))
    cpa, tcpa = cpa_tcpa(n - run.north_m[k], e - run.east_m[k], ship.vel_north_m_s - math.cos(c0),
                         ship.vel_east_m_s - math.sin(c0))
    tg = Target(n, e, ship.vel_north_m_s, ship.vel_east_m_s, ship.length_m, ship.beam_m, "truth", 0)
    return cpa < safe_distance_m(own_length_m, tg, cp) and tcpa <= cp.standon_act_tcpa_s + 1.0


def _tcpa_at(run: RunResult, ship: ShipStart, k: int) -> float:
    """TCPA with the ship at step ``k``, on the boat's heading at the mission's speed (1 m/s)."""
    n, e = ship.at(float(run.t_s[k]))
    h = math.radians(float(run.heading_deg[k]))
    return cpa_tcpa(n - run.north_m[k], e - run.east_m[k], ship.vel_north_m_s - math.cos(h),
                    ship.vel_east_m_s - math.sin(h))[1]


@dataclass(frozen=True, slots=True)
class CaseTask:
    case: int
    tier: str
    planner: str
    seed: int = 0
    params: CompanionParams | None = None


def run_case_task(task: CaseTask) -> dict[str, Any]:
    """One run's figures (in a worker process)."""
    ships = load_cases()[task.case]
    params = task.params if task.params is not None else load_params()
    run = run_case(task.case, ships, task.tier, task.planner, params, task.seed)
    d = distances_m(run, ships)
    return {"case": task.case, "tier": task.tier, "planner": task.planner, "collided": run.collisions > 0,
            "reached": run.reached, "min_cpa_m": round(float(d.min()) if d.size else math.inf, 3),
            "colregs_ok": judge(run, ships, params.boat.length_m, params.colregs),
            "path_ratio": round(run.path_length_m / GOAL_NORTH_M, 3), "time_s": round(run.time_s, 1)}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    return {"runs": n, "collisions": sum(r["collided"] for r in rows),
            "reached": sum(r["reached"] for r in rows),
            "min_cpa_m": min((r["min_cpa_m"] for r in rows), default=None),
            "colregs_ok_rate": round(sum(r["colregs_ok"] for r in rows) / n, 3) if n else None,
            "mean_path_ratio": round(sum(r["path_ratio"] for r in rows) / n, 3) if n else None}


def imazu(cases: list[int] | None = None, seed: int = 0, workers: int | None = None,
          params: CompanionParams | None = None, progress: TextIO | None = sys.stderr) -> dict[str, Any]:
    """Every case (or ``cases``) in both tiers with both planners; the paper's run once per case."""
    table = load_cases()
    chosen = list(table) if not cases else cases
    for c in chosen:
        if c not in table:
            raise ExperimentError(f"case must be one of 1..{len(table)}, got {c}")
    tasks = [CaseTask(c, "lidar", "paper", seed, params) for c in chosen]
    tasks += [CaseTask(c, tier, "ours", seed, params) for c in chosen for tier in TIERS]
    t0 = time.monotonic()
    results = run_tasks(run_case_task, tasks, workers, None, progress)
    rows = []
    for r in results:
        if r["planner"] == "paper":  # it knows no targets: the same run in both tiers
            rows += [dict(r, tier=tier) for tier in TIERS]
        else:
            rows.append(r)
    rows.sort(key=lambda r: (r["case"], TIERS.index(r["tier"]), PLANNERS.index(r["planner"])))
    summary = {tier: {pl: summarise([r for r in rows if r["tier"] == tier and r["planner"] == pl]) for pl in PLANNERS}
               for tier in TIERS}
    return {"cases": rows, "summary": summary, "seed": seed, "wall_time_s": round(time.monotonic() - t0, 1)}


# --------------------------------------------------------------------------------------
# ``boat-sitl experiment imazu``
# --------------------------------------------------------------------------------------

def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--case", type=int, action="append", default=None,
                        help="run only this case (1-22; may be repeated); --plot draws the first")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")


def _run(args: argparse.Namespace) -> dict[str, Any]:
    result = imazu(args.case, args.seed, args.workers)
    result["_plot_case"] = args.case[0] if args.case else 5
    return result


def _print(result: dict[str, Any]) -> None:
    print("Imazu problems (Imazu 1987; Sawada et al. 2021, Table 4), scaled 10 m per nm, own ship 1.0 m/s")
    print(f"  {'tier':6s} {'planner':8s} {'runs':>5s} {'collisions':>11s} {'min CPA':>9s} {'COLREGs ok':>11s}"
          f" {'path ratio':>11s}")
    for tier in TIERS:
        for pl in PLANNERS:
            s = result["summary"][tier][pl]
            print(f"  {tier:6s} {pl:8s} {s['runs']:5d} {s['collisions']:11d} {s['min_cpa_m']:8.2f}m"
                  f" {s['colregs_ok_rate']:11.1%} {s['mean_path_ratio']:11.3f}")
    print(f"  {'case':>4s} {'tier':6s} {'planner':8s} {'collided':>8s} {'min CPA':>8s} {'ok':>5s} {'ratio':>6s}")
    for r in result["cases"]:
        print(f"  {r['case']:4d} {r['tier']:6s} {r['planner']:8s} {str(r['collided']):>8s} {r['min_cpa_m']:7.2f}m"
              f" {str(r['colregs_ok']):>5s} {r['path_ratio']:6.3f}")
    print(f"  wall time {result['wall_time_s']} s")


def _plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """One case: the boat's paths (ours in both tiers, the paper's) and the targets', CPAs marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    case = int(result.get("_plot_case", 5))
    ships = load_cases()[case]
    params = load_params()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 7.5))
    for tier, planner, colour in (("lidar", "paper", "tab:red"), ("lidar", "ours", "tab:orange"),
                                  ("ais", "ours", "tab:blue")):
        run = run_case(case, ships, tier, planner, params, int(result.get("seed", 0)))
        d = distances_m(run, ships)
        label = "paper" if planner == "paper" else f"ours, {tier}"
        ax.plot(run.east_m, run.north_m, color=colour, lw=1.6,
                label=f"{label}: min CPA {d.min():.1f} m{', collision' if run.collisions else ''}")
        k = int(np.argmin(d.min(axis=1)))
        j = int(np.argmin(d[k]))
        n, e = ships[j].at(float(run.t_s[k]))
        ax.plot([run.east_m[k], e], [run.north_m[k], n], color=colour, ls=":", lw=1.0)
        ax.plot(run.east_m[k], run.north_m[k], "o", color=colour, ms=4)
        if planner == "ours" and tier == "ais":
            for jj, s in enumerate(ships):
                tt = run.t_s
                ax.plot(s.east_m + s.vel_east_m_s * tt, s.north_m + s.vel_north_m_s * tt, color="0.4", lw=0.8)
                marks = np.arange(0.0, tt[-1], 20.0)
                ax.plot(s.east_m + s.vel_east_m_s * marks, s.north_m + s.vel_north_m_s * marks, ".", color="0.4", ms=4)
                ax.annotate("", (s.east_m + 8.0 * s.vel_east_m_s, s.north_m + 8.0 * s.vel_north_m_s),
                            (s.east_m, s.north_m), arrowprops={"arrowstyle": "->", "color": "0.3"})
                ax.annotate(f"target {jj + 1}", (s.east_m, s.north_m), fontsize=7, color="0.3")
    ax.plot([0.0], [GOAL_NORTH_M], "g*", ms=10, label="goal")
    ax.set_aspect("equal")
    ax.set_xlim(-60, 60)
    ax.set_ylim(-5, 130)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"Imazu problem {case} (10 m per nm); targets every 20 s; dotted: the closest approach",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return [out]


def _registry() -> dict[str, Any]:
    from experiments.common import Experiment

    return {"imazu": Experiment(_run, _print, _plot, _arguments,
                                "the 22 Imazu ship encounters: COLREGs with LiDAR only and with AIS, paper vs ours")}


EXPERIMENTS = _registry()
