"""Backing out of a dead end: standing still, aligned, with the chosen heading's way shut."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from companion.autopilot import AutopilotInputs, _astern_free
from companion.io.params import load_params
from companion.params import AutopilotParams
from experiments.navigation import campaign_field, run_navigation

ANGLES = np.arange(360.0)


def _inputs(ranges: np.ndarray | None) -> AutopilotInputs:
    scan = None if ranges is None else (ANGLES, ranges)
    return AutopilotInputs(10.0, 0.0, 0.0, 0.0, 0.0, scan, 0.0, 0.0, 0.0)


def test_astern_must_be_free_to_back_out() -> None:
    r = np.full(360, np.nan)
    assert _astern_free(_inputs(r), 0.15)
    r[180] = 1.0  # a buoy 1 m astern
    assert not _astern_free(_inputs(r), 0.15)
    r[180] = 2.0  # 2 m astern: room for half a metre
    assert _astern_free(_inputs(r), 0.15)
    r[151], r[209] = 1.0, 1.0  # just inside the ±30° sector
    assert not _astern_free(_inputs(r), 0.15)
    r[:] = np.nan
    r[140], r[90] = 0.5, 0.5  # abeam and off the quarter: not in the way
    assert _astern_free(_inputs(r), 0.15)
    r[180] = 0.1  # the boat's own hull (below range_min_m) is not an obstacle
    assert _astern_free(_inputs(r), 0.15)
    assert not _astern_free(_inputs(None), 0.15)  # nothing seen: do not reverse blind
    # the sector and the free distance are [autopilot] parameters
    r[:] = np.nan
    r[140] = 1.0  # 40° off the stern, 1 m away: outside the default ±30°, inside ±45°
    assert _astern_free(_inputs(r), 0.15)
    assert not _astern_free(_inputs(r), 0.15, AutopilotParams(back_out_sector_deg=45.0))
    assert _astern_free(_inputs(r), 0.15, AutopilotParams(back_out_sector_deg=45.0, back_out_free_m=0.9))


def test_a_boat_wedged_in_a_gap_backs_out_and_gets_through() -> None:
    # Campaign field 479 of seed 0 (a decoy row): the boat noses into the narrow centre gap
    # at an angle, 0.1 m from a buoy, and the only heading worth taking is shut ahead.
    kind, sc = campaign_field(0, 479)
    assert kind == "decoy"
    result, run, _ = run_navigation(sc, "ours", 479, None, 120.0)
    assert result["reached"] and result["collisions"] == 0
    assert "back-out" in run.modes
    # The buoy is inside the hull's swing radius (0.68 m + autopilot.swing_margin_m), so the
    # boat backs off before it would turn in place (room to turn), long before the dead-end
    # timer (stuck_s, 8 s) runs out: with that timer off it gets through all the same.
    first_back_out_s = run.t_s[list(run.modes).index("back-out")]
    params = load_params()
    never = replace(params, autopilot=replace(params.autopilot, stuck_s=600.0))  # longer than the run
    timer_off, run_off, _ = run_navigation(sc, "ours", 479, never, 120.0)
    assert timer_off["reached"] and timer_off["collisions"] == 0 and "back-out" in run_off.modes
    assert run_off.t_s[list(run_off.modes).index("back-out")] == first_back_out_s
