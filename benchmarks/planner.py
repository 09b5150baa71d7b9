"""Planner benchmark: time per scan of recognition + safety zones + heading.

Synthetic 360° scans (a few buoys and a slanted wall, range noise, 5 % dropouts) at
N = 360, 1440 and 8000 beams.  Each figure is the median over several repeats of the
mean time per scan over a batch.  The speed-up compares the same algorithm two ways: the
vectorised planner in the paper's configuration (widest zone, eq. 11, no dropout filling)
against the beam-by-beam reference (:mod:`companion.planning.reference_loop`), timed in
the same run.  ``ours_us`` is the companion's default planner (hull-fit zones, goal
bearing, clearance search), which does more work per scan.

    python benchmarks/planner.py [--json] [--repeats 7]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.perception.obstacles import ObstacleParams  # noqa: E402
from companion.planning.reference_loop import plan_scan_loop  # noqa: E402
from companion.planning.safety_zone import plan_scan  # noqa: E402
from companion.planning.zones import ZoneParams  # noqa: E402

PAPER_OBSTACLES = ObstacleParams(fill_gap_beams=0)
PAPER_ZONES = ZoneParams(planner="paper")

TARGETS = {360: 3.0, 8000: 10.0}  # required speed-up over the loop version


def synthetic_scan(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    angles = np.arange(n) * 360.0 / n
    th = np.radians(angles)
    ranges = np.full(n, np.nan)
    # A wall 3 m to port running fore and aft, seen at a slant.
    port = (angles > 30.0) & (angles < 150.0)
    ranges[port] = 3.0 / np.sin(th[port])
    # Buoys of 0.5 m at a few bearings and distances.
    for bearing, dist in ((0.0, 4.0), (-40.0, 2.5), (200.0, 6.0), (250.0, 3.0)):
        rel = (angles - bearing + 180.0) % 360.0 - 180.0
        half = np.degrees(np.arcsin(0.25 / dist))
        hit = np.abs(rel) <= half
        ranges[hit] = np.minimum(np.nan_to_num(ranges[hit], nan=np.inf), dist - 0.2 * np.cos(np.radians(rel[hit]) * dist / 0.25))
    ranges += rng.normal(0.0, 0.02, n)
    ranges[rng.random(n) < 0.05] = np.nan
    ranges[ranges > 12.0] = np.nan
    return angles, ranges


def time_per_scan_us(fn, scans, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a, r in scans:
            fn(a, r)
        samples.append((time.perf_counter() - t0) / len(scans) * 1e6)
    return statistics.median(samples)


def run(repeats: int = 7) -> list[dict]:
    rng = np.random.default_rng(7)
    results = []
    for n in (360, 1440, 8000):
        scans = [synthetic_scan(n, rng) for _ in range(20)]
        def paper(a, r):
            return plan_scan(a, r, PAPER_OBSTACLES, PAPER_ZONES)

        def paper_loop(a, r):
            return plan_scan_loop(a, r, PAPER_OBSTACLES, PAPER_ZONES)

        def ours(a, r):
            return plan_scan(a, r, goal_ccw_deg=0.0, goal_distance_m=20.0)

        for fn in (paper, paper_loop, ours):  # warm up
            fn(*scans[0])
        vec = time_per_scan_us(paper, scans, repeats)
        loop = time_per_scan_us(paper_loop, scans[: max(3, 20 * 360 // n)], max(3, repeats // 2))
        ours_us = time_per_scan_us(ours, scans, repeats)
        results.append({"n": n, "median_us": round(vec, 1), "loop_median_us": round(loop, 1), "speedup": round(loop / vec, 1),
                        "ours_us": round(ours_us, 1)})
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    results = run(args.repeats)
    if args.json:
        print(json.dumps({"results": results}))
        return 0
    print("paper's algorithm, vectorised vs beam by beam (same run); ours = the companion's default planner")
    print(f"{'beams':>6}  {'vectorised us/scan':>19}  {'loop us/scan':>13}  {'speed-up':>9}  {'target':<16}  {'ours us/scan':>12}")
    for row in results:
        target = TARGETS.get(row["n"])
        verdict = "" if target is None else (f">= {target:g}x " + ("met" if row["speedup"] >= target else "NOT MET"))
        print(f"{row['n']:>6}  {row['median_us']:>19.1f}  {row['loop_median_us']:>13.1f}  {row['speedup']:>8.1f}x  "
              f"{verdict:<16}  {row['ours_us']:>12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
