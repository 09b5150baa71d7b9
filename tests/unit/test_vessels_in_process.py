"""Vessels in the in-process harness (experiments/harness.py): the LiDAR sees their hulls,
their AIS reports reach the planner, and a route the harness cannot model is refused."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from companion.io.params import load_params
from experiments.harness import run_scenario
from sitl.scenario import load_scenario
from sitl.vessels import Vessel


def test_crossing_vessel_heard_on_ais_then_avoided() -> None:
    seen: list[tuple[float, int, int]] = []
    result = run_scenario("crossing-vessel", None, 0, 90.0, record=False,
                          observer=lambda t, st, inp, out: seen.append((t, len(inp.ais_tracks), out.moving_obstacles)))
    # heard on AIS from its first report (t = 0) while 21.6 m away, far beyond the LiDAR's 12 m
    assert [n for t, n, _ in seen if t <= 1.0][-1] == 1
    assert result.reached and result.collisions == 0 and result.min_clearance_m > 0.5
    # without tracking or AIS the boat runs into it (it crosses the track when the boat gets there)
    p = load_params()
    blind = replace(p, tracking=replace(p.tracking, enabled=False), ais=replace(p.ais, enabled=False))
    assert run_scenario("crossing-vessel", blind, 0, 90.0, record=False).collisions >= 1


def test_a_vessel_on_a_route_is_refused_in_process(tmp_path: Path) -> None:
    sc = load_scenario("crossing-vessel")
    v = sc.vessels[0]
    routed = replace(sc, vessels=(Vessel(v.name, v.length_m, v.beam_m, v.start_ned_m, v.speed_m_s,
                                         waypoints_ned_m=((18.0, -12.0), (30.0, -12.0))),))
    with pytest.raises(ValueError, match="keep one course"):
        run_scenario(routed, None, 0, 10.0, record=False)
