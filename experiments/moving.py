"""Moving obstacles: the paper's first named limit, measured.

``boat-sitl experiment moving-obstacles [--n N] [--seed S] [--configs C,...] [--json] [--plot OUT]``

Each encounter is open water with the goal 30 m north of the start and one target set on a
collision course: it reaches a point of the track 10-20 m ahead when a boat cruising
straight at :data:`CRUISE_M_S` would (within ±0.5 m of the track).  The target is drawn
as follows (:func:`encounter`, deterministic per seed and index):

- its speed uniformly over 0.2-2.1 m/s (up to 1.5 times the boat's cruise speed);
- the bearing it is seen at from the boat (constant on a collision course: the bearing it
  approaches from) uniformly over the bearings a target of that speed can approach from:
  all of them for a target faster than the boat (from astern, it overtakes the boat), those
  within ``asin(speed / cruise)`` of the bow for a slower one (it crosses, comes head-on,
  or is overtaken; of the two courses that do it at one bearing, one is drawn);
- its kind: a drifting buoy (radius 0.25, 0.4 or 0.6 m, 40 %), a vessel without AIS
  (30 %) or a vessel with AIS (30 %): a hull rectangle 1.0-2.0 m long with a beam of 0.4 of
  its length, on the course of its velocity (:class:`sitl.vessels.Vessel`, stand-on; the
  LiDAR sees it; with AIS it reports at the class A rate).

The bearing sectors (:data:`SECTORS`): ahead (within 22.5° of the bow: head-on or
overtaken), crossing from starboard or from port (22.5-112.5°) and from astern (more than
22.5° abaft the beam: a faster target overtaking the boat).

Each encounter is run with each of :data:`CONFIGS` (``--configs`` picks some) on the same
sensor noise:

- ``paper``: the paper's method as written (:func:`experiments.harness.with_planner`
  ``"paper"``), which knows nothing of motion;
- ``ours_static``: our planner with moving-obstacle tracking switched off
  (``[tracking] enabled = false``): every scan is taken as a still picture;
- ``ours``: our planner with tracking (``companion.perception.tracking``): targets are
  tracked across scans and the path each moving one will sweep is planned around.

Keys of ``--json``: one per config run (``paper``, ``ours_static``, ``ours``), each
``{success_rate, collision_rate, timeout_rate, left_course_rate, mean_path_length_ratio,
min_clearance_m_p5, runs}`` as the campaign's; ``by_speed`` (per band of
:data:`SPEED_BANDS_M_S`), ``by_kind`` (per :data:`KINDS`) and ``by_bearing`` (per
:data:`SECTORS`), each ``{encounters, <config>: collision rate, ...}``; ``collisions``,
the encounters that ended in a collision for some config (index, kind, speed, bearing,
configs); ``n``, ``seed``, ``configs`` and ``wall_time_s``.
"""
from __future__ import annotations

import argparse
import math
import sys
import textwrap
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple, TextIO

import numpy as np

from companion.frames import wrap_180_deg
from companion.io.params import load_params
from companion.params import CompanionParams
from experiments.harness import run_scenario, with_planner
from experiments.navigation import ExperimentError, draw_world, run_tasks, scenario_result, summarise
from sitl.geometry import Circle, World
from sitl.scenario import Scenario, load_scenario
from sitl.vessels import Vessel

CONFIGS = ("paper", "ours_static", "ours")
CRUISE_M_S = 1.4  # the boat's straight-line speed in open water with the default thrust schedule
START_DELAY_S = 1.5  # time to get under way
BUOY_RADII_M = (0.25, 0.4, 0.6)
MIN_SPEED_M_S = 0.2
MAX_SPEED_M_S = 1.5 * CRUISE_M_S  # 2.1 m/s
SPEED_BANDS_M_S = ((0.2, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.1))
#: Target kinds and their shares of the encounters.
KINDS = ("buoy", "vessel", "vessel_ais")
KIND_SHARES = (0.4, 0.3, 0.3)
VESSEL_LENGTHS_M = (1.0, 2.0)  # drawn uniformly; the tracker takes clusters up to 2 m (``max_extent_m``)
VESSEL_BEAM_RATIO = 0.4
#: Bearing sectors (relative bearing the target is seen at, deg clockwise from the bow).
SECTORS = ("ahead", "starboard", "port", "astern")
AHEAD_HALF_DEG = 22.5
ABAFT_DEG = 112.5  # 22.5° abaft the beam (COLREGs rule 13)
MIN_START_GAP_M = 4.0  # the target starts at least this far from the boat (centre to its edge)


def sector(bearing_deg: float) -> str:
    """The sector of a relative bearing (deg clockwise from the bow, any wrap)."""
    b = wrap_180_deg(bearing_deg)
    if abs(b) <= AHEAD_HALF_DEG:
        return "ahead"
    if abs(b) > ABAFT_DEG:
        return "astern"
    return "starboard" if b > 0.0 else "port"


class EncounterTarget(NamedTuple):
    """The target of one encounter, as drawn (local NED, the boat starting at the origin
    heading north)."""

    kind: str  # one of KINDS
    speed_m_s: float
    course_deg: float  # its course over ground, deg clockwise from north
    bearing_deg: float  # where the boat sees it, deg clockwise from the bow, in (-180, 180]
    start_ned_m: tuple[float, float]
    meet_ned_m: tuple[float, float]  # the point of the track it reaches when the boat would
    t_meet_s: float
    radius_m: float  # a buoy's radius; a vessel's half diagonal
    length_m: float = 0.0  # a vessel's hull (0 for a buoy)
    beam_m: float = 0.0

    @property
    def sector(self) -> str:
        return sector(self.bearing_deg)

    @property
    def velocity_ned_m_s(self) -> tuple[float, float]:
        c = math.radians(self.course_deg)
        return self.speed_m_s * math.cos(c), self.speed_m_s * math.sin(c)


def _target_velocity(rng: np.random.Generator, speed_m_s: float) -> tuple[float, float, float] | None:
    """A relative bearing (deg, clockwise from the bow) drawn uniformly over those a target at
    ``speed_m_s`` can approach a boat going north at :data:`CRUISE_M_S` from, and the
    target's velocity (north, east) that closes along it; None if the closing speed is nil.

    On a collision course the target stays at one bearing β: the boat's velocity less the
    target's, ``v_b - v_t = k·u(β)`` with ``k > 0`` the closing speed, so ``|v_b - k·u| = s``
    and ``k = v_b cos β ± sqrt(s² - v_b² sin² β)``.  A faster target (``s > v_b``) has one
    root at every bearing; a slower one needs ``|sin β| <= s / v_b`` ahead of the beam, and
    then has two (overtaken, or coming at the boat), of which one is drawn.
    """
    vb, s = CRUISE_M_S, speed_m_s
    if s > vb:
        beta = float(rng.uniform(-180.0, 180.0))
    else:
        half = math.degrees(math.asin(s / vb))
        beta = float(rng.uniform(-half, half))
    b = math.radians(beta)
    root = math.sqrt(max(0.0, s * s - (vb * math.sin(b)) ** 2))
    sign = 1.0 if s > vb else float(rng.choice((-1.0, 1.0)))
    k = vb * math.cos(b) + sign * root
    if k <= 1e-6:
        return None
    return beta, vb - k * math.cos(b), -k * math.sin(b)


def encounter_target(seed: int, index: int) -> EncounterTarget:
    """The target of encounter ``index`` of the experiment with ``seed`` (deterministic)."""
    rng = np.random.default_rng([seed, index, 7])
    kind = str(rng.choice(KINDS, p=KIND_SHARES))
    if kind == "buoy":
        radius, length, beam = float(rng.choice(BUOY_RADII_M)), 0.0, 0.0
    else:
        length = float(rng.uniform(*VESSEL_LENGTHS_M))
        beam = VESSEL_BEAM_RATIO * length
        radius = 0.5 * math.hypot(length, beam)
    speed = float(rng.uniform(MIN_SPEED_M_S, MAX_SPEED_M_S))
    for _ in range(1000):  # the bearing and the meeting point again until the target starts clear of the boat
        meet_n = float(rng.uniform(10.0, 20.0))
        meet_e = float(rng.uniform(-0.5, 0.5))
        drawn = _target_velocity(rng, speed)
        if drawn is None:
            continue
        beta, vn, ve = drawn
        t_meet = START_DELAY_S + meet_n / CRUISE_M_S
        start_n, start_e = meet_n - vn * t_meet, meet_e - ve * t_meet
        if math.hypot(start_n, start_e) - radius >= MIN_START_GAP_M:  # not on top of the boat at the start
            course = math.degrees(math.atan2(ve, vn)) % 360.0
            return EncounterTarget(kind, speed, course, beta, (start_n, start_e), (meet_n, meet_e), t_meet,
                                   radius, length, beam)
    raise ExperimentError(f"no encounter found for seed {seed}, index {index}")  # pragma: no cover


def encounter(seed: int, index: int) -> Scenario:
    """Encounter ``index`` of the experiment with ``seed`` (deterministic)."""
    tg = encounter_target(seed, index)
    base = load_scenario("crossing-buoy")
    what = (f"buoy r {tg.radius_m} m" if tg.kind == "buoy" else
            f"vessel {tg.length_m:.1f} x {tg.beam_m:.1f} m{' (AIS)' if tg.kind == 'vessel_ais' else ''}")
    desc = (f"{what} at {tg.speed_m_s:.2f} m/s on {tg.course_deg:.0f} deg, seen at {tg.bearing_deg:+.0f} deg, "
            f"on the track at ({tg.meet_ned_m[0]:.1f}, {tg.meet_ned_m[1]:.1f}) m at t = {tg.t_meet_s:.1f} s")
    name = f"moving-{seed}-{index}"
    if tg.kind == "buoy":
        circle = Circle(tg.start_ned_m, tg.radius_m, velocity_ned_m_s=tg.velocity_ned_m_s)
        return replace(base, name=name, description=desc, world=World(circles=(circle,)))
    ais = tg.kind == "vessel_ais"
    vessel = Vessel(name=f"target {index}"[:20], length_m=tg.length_m, beam_m=tg.beam_m, start_ned_m=tg.start_ned_m,
                    speed_m_s=tg.speed_m_s, course_deg=tg.course_deg, ais=ais,
                    mmsi=(200_000_000 + index % 100_000_000) if ais else 0)
    return replace(base, name=name, description=desc, world=World(), vessels=(vessel,))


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
    tg = encounter_target(task.seed, task.index)
    params = config_params(task.params if task.params is not None else load_params(), task.config)
    run = run_scenario(sc, params, task.seed * 100_003 + task.index, task.max_time_s, record=False)
    result = scenario_result(run, sc, task.config)
    goal = sc.mission_ned_m[-1]
    result.update(index=task.index, config=task.config, straight_m=math.hypot(goal[0], goal[1]),
                  kind=tg.kind, target_speed_m_s=round(tg.speed_m_s, 3), bearing_deg=round(tg.bearing_deg, 1),
                  sector=tg.sector, speed_band=speed_band(tg.speed_m_s))
    return result


def speed_band(speed_m_s: float) -> str:
    """The label of the band of :data:`SPEED_BANDS_M_S` a speed falls in (the last one
    includes its upper end)."""
    for lo, hi in SPEED_BANDS_M_S:
        if lo <= speed_m_s < hi or (hi == SPEED_BANDS_M_S[-1][1] and speed_m_s == hi):
            return f"{lo}-{hi} m/s"
    raise ExperimentError(f"speed {speed_m_s!r} m/s is outside the bands {SPEED_BANDS_M_S}")


def _collision_rates(results: list[dict[str, Any]], configs: tuple[str, ...], key: str,
                     labels: list[str]) -> dict[str, dict[str, Any]]:
    """Per label of ``key`` (the encounters with that label): how many, and per config the
    fraction that ended in a collision."""
    out: dict[str, dict[str, Any]] = {}
    for label in labels:
        group = [r for r in results if r[key] == label]
        row: dict[str, Any] = {"encounters": sum(r["config"] == configs[0] for r in group)}
        for c in configs:
            runs = [r for r in group if r["config"] == c]
            row[c] = round(sum(r["collisions"] > 0 for r in runs) / len(runs), 3) if runs else None
        out[label] = row
    return out


def parse_configs(text: str | tuple[str, ...] | None) -> tuple[str, ...]:
    """Configs to run, in the order of :data:`CONFIGS`: a comma-separated list or a tuple."""
    if text is None:
        return CONFIGS
    names = tuple(s.strip() for s in text.split(",") if s.strip()) if isinstance(text, str) else tuple(text)
    bad = [c for c in names if c not in CONFIGS]
    if bad or not names:
        raise ExperimentError(f"configs must be some of {CONFIGS}, got {text!r}")
    return tuple(c for c in CONFIGS if c in names)


def moving_obstacles(n: int = 60, seed: int = 0, workers: int | None = None, max_time_s: float = 90.0,
                     params: CompanionParams | None = None, progress: TextIO | None = sys.stderr,
                     runs: list[dict[str, Any]] | None = None,
                     configs: tuple[str, ...] = CONFIGS) -> dict[str, Any]:
    """``n`` encounters, each run with ``configs`` (default all :data:`CONFIGS`); figures per
    config, per speed band, per target kind and per bearing sector."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ExperimentError(f"n must be a positive integer, got {n!r}")
    configs = parse_configs(configs)
    tasks = [EncounterTask(seed, i, c, max_time_s, params) for i in range(n) for c in configs]
    t0 = time.monotonic()
    results = run_tasks(run_encounter, tasks, workers, None, progress)
    results.sort(key=lambda r: (r["index"], CONFIGS.index(r["config"])))
    if runs is not None:
        runs.extend(results)
    out: dict[str, Any] = {c: summarise(r for r in results if r["config"] == c) for c in configs}
    bands = [f"{lo}-{hi} m/s" for lo, hi in SPEED_BANDS_M_S]
    collided = []
    for i in range(n):
        rows = [r for r in results if r["index"] == i]
        hit = [r["config"] for r in rows if r["collisions"] > 0]
        if hit:
            r0 = rows[0]
            collided.append({"index": i, "kind": r0["kind"], "target_speed_m_s": r0["target_speed_m_s"],
                             "bearing_deg": r0["bearing_deg"], "sector": r0["sector"], "configs": hit})
    out.update(by_speed=_collision_rates(results, configs, "speed_band", bands),
               by_kind=_collision_rates(results, configs, "kind", list(KINDS)),
               by_bearing=_collision_rates(results, configs, "sector", list(SECTORS)),
               collisions=collided, n=n, seed=seed, configs=list(configs),
               wall_time_s=round(time.monotonic() - t0, 1))
    return out


# --------------------------------------------------------------------------------------
# ``boat-sitl experiment moving-obstacles``
# --------------------------------------------------------------------------------------

def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=60, help="number of encounters (one run per config each; default 60)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument("--max-time", type=float, default=90.0, help="simulated time limit of each run, s")
    parser.add_argument("--configs", type=str, default=",".join(CONFIGS),
                        help=f"comma-separated configs to run (default: {','.join(CONFIGS)})")


def _run(args: argparse.Namespace) -> dict[str, Any]:
    runs: list[dict[str, Any]] = []
    result = moving_obstacles(args.n, args.seed, args.workers, getattr(args, "max_time", 90.0), runs=runs,
                              configs=parse_configs(getattr(args, "configs", None)))
    result["_runs"] = runs
    return result


def _print(result: dict[str, Any]) -> None:
    configs = result["configs"]
    print(f"moving obstacles: {result['n']} encounters with a buoy or a vessel on a collision course "
          f"({MIN_SPEED_M_S}-{MAX_SPEED_M_S:.1f} m/s, from every bearing)")
    print("  the paper: static obstacles only (its first named limit); no figure")

    def cell(key: str, value: Any) -> str:
        if value is None:
            return "-"
        return f"{value:.1%}" if key.endswith("_rate") and isinstance(value, float) else str(value)

    print(f"  {'figure':26s}" + "".join(f" {c:>12s}" for c in configs))
    for key in result[configs[0]]:
        print(f"  {key:26s}" + "".join(f" {cell(key, result[c].get(key)):>12s}" for c in configs))
    for title, table in (("target speed", "by_speed"), ("target kind", "by_kind"), ("bearing", "by_bearing")):
        print(f"  collision rate by {title}:")
        for label, row in result[table].items():
            print(f"    {label:12s} ({row['encounters']:4d})" + "".join(f" {cell('_rate', row[c]):>12s}" for c in configs))
    print(f"  wall time {result['wall_time_s']} s")


def _plot(result: dict[str, Any], out_path: Path) -> list[Path]:
    """Outcome rates per config, the collision rates per speed band and per bearing sector,
    and the paths of one encounter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    configs = tuple(result["configs"])
    colours = {"paper": "tab:red", "ours_static": "tab:orange", "ours": "tab:blue"}
    labels = {"paper": "paper", "ours_static": "ours, static", "ours": "ours, tracking"}
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.6), gridspec_kw={"width_ratios": [0.8, 1, 1, 1.1]})
    ax_bar, ax_speed, ax_sector, ax_map = axes
    x = np.arange(len(configs))
    bottom = np.zeros(len(configs))
    for key, colour in (("success_rate", "tab:green"), ("collision_rate", "tab:red"), ("timeout_rate", "tab:orange"),
                        ("left_course_rate", "0.5")):
        vals = np.array([result[c][key] for c in configs])
        ax_bar.bar(x, vals, bottom=bottom, color=colour, label=key.replace("_rate", ""))
        bottom += vals
    ax_bar.set_xticks(x, [labels[c] for c in configs], fontsize=8)
    ax_bar.set_ylabel(f"fraction of {result['n']} encounters")
    ax_bar.legend(loc="lower right", fontsize=7)
    for ax, table, title in ((ax_speed, "by_speed", "target speed"), (ax_sector, "by_bearing", "bearing sector")):
        groups = list(result[table])
        width = 0.8 / len(configs)
        for j, c in enumerate(configs):
            rates = [100.0 * (result[table][g][c] or 0.0) for g in groups]
            ax.bar(np.arange(len(groups)) + (j - 0.5 * (len(configs) - 1)) * width, rates, width, color=colours[c],
                   label=labels[c])
        ax.set_xticks(np.arange(len(groups)), [f"{g}\n({result[table][g]['encounters']})" for g in groups], fontsize=7)
        ax.set_ylabel("collision rate (%)")
        ax.set_title(f"collisions by {title}", fontsize=9)
        ax.legend(fontsize=7)
    # the first encounter where the paper's method collided and ours did not, else the first one
    runs = result.get("_runs", [])
    pick = 0
    for i in range(result["n"]):
        rows = {r["config"]: r for r in runs if r["index"] == i}
        if "paper" in rows and "ours" in rows and rows["paper"]["collisions"] > 0 and rows["ours"]["collisions"] == 0:
            pick = i
            break
    sc = encounter(result["seed"], pick)
    tg = encounter_target(result["seed"], pick)
    base = load_params()
    t_end = 0.0
    for config in configs:
        run = run_scenario(sc, config_params(base, config), result["seed"] * 100_003 + pick, 90.0)
        t_end = max(t_end, float(run.time_s))
        ax_map.plot(run.east_m, run.north_m, color=colours[config], lw=1.5,
                    label=f"{labels[config]}: {'collision' if run.collisions else 'clear'}")
    vn, ve = tg.velocity_ned_m_s
    t = np.arange(0.0, t_end + 1e-9, 5.0)
    ax_map.plot(tg.start_ned_m[1] + ve * t, tg.start_ned_m[0] + vn * t, "k.:", lw=0.8,
                label=f"{tg.kind.replace('_', ' with ')} every 5 s")
    draw_world(ax_map, sc)
    ax_map.set_xlim(-15, 15)
    ax_map.set_ylim(-2, 32)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("east (m)")
    ax_map.set_ylabel("north (m)")
    ax_map.set_title(textwrap.fill(f"encounter {pick}: {sc.description}", 60), fontsize=7)
    ax_map.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return [out]


def _registry() -> dict[str, Any]:
    from experiments.common import Experiment

    return {"moving-obstacles": Experiment(_run, _print, _plot, _arguments,
                                           "buoys and vessels on a collision course from every bearing: paper vs ours without and with tracking")}


EXPERIMENTS = _registry()
