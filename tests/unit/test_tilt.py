"""A tilted scan plane: water returns found from the attitude, hand-worked and against the SITL."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.param_schema import ParamError
from companion.perception.tilt import TiltParams, beam_dip_sin, drop_water_returns
from sitl.geometry import Circle, World
from sitl.sensors import LidarParams, lidar_scan

ANGLES = np.arange(360.0)


def test_dip_by_hand() -> None:
    # Bow down 5° (pitch -5°): the bow beam dips by 5°, the stern beam rises by 5°.
    s = beam_dip_sin(ANGLES, 0.0, math.radians(-5.0))
    assert s[0] == pytest.approx(math.sin(math.radians(5.0)))
    assert s[180] == pytest.approx(-math.sin(math.radians(5.0)))
    assert s[90] == pytest.approx(0.0, abs=1e-15)
    # Starboard down 10° (roll +10°): the starboard beam (270° CCW) dips, the port one rises.
    s = beam_dip_sin(ANGLES, math.radians(10.0), 0.0)
    assert s[270] == pytest.approx(math.sin(math.radians(10.0)))
    assert s[90] == pytest.approx(-math.sin(math.radians(10.0)))
    assert s[0] == pytest.approx(0.0, abs=1e-15)


def test_water_returns_go_and_nearer_ones_stay_on_the_level() -> None:
    # Bow down 5°, scan centre 0.3 m up: the bow beam meets the water at
    # 0.3 / sin 5° = 3.442 m; with a 25 % margin anything from 2.58 m on is water.
    r = np.full(360, np.nan)
    r[0], r[1], r[2], r[180] = 3.44, 2.6, 2.5, 3.44
    out, n_water = drop_water_returns(ANGLES, r, 0.0, math.radians(-5.0))
    assert n_water == 2
    assert np.isnan(out[0]) and np.isnan(out[1])
    assert out[2] == pytest.approx(2.5 * math.cos(math.radians(5.0)), rel=1e-4)  # 2.4905 m over the water
    assert out[180] == pytest.approx(3.44 * math.cos(math.radians(5.0)), rel=1e-9)  # a rising beam: solid
    assert r[0] == 3.44  # the input is not changed


def test_a_level_scan_is_left_alone() -> None:
    r = np.full(360, 5.0)
    out, n = drop_water_returns(ANGLES, r, math.radians(0.5), math.radians(-0.5))
    assert out is r and n == 0


def test_the_sitls_water_returns_are_all_found_and_a_buoy_is_kept() -> None:
    # The SITL's own geometry: open water, bow down 6° and starboard down 4°, and the water
    # returns every beam that meets it.  A buoy 2 m ahead is nearer than the water there.
    roll, pitch = math.radians(4.0), math.radians(-6.0)
    lidar = LidarParams(range_sigma_m=0.01, dropout_prob=0.0, water_return_prob=1.0, mount_height_m=0.3)
    _, r = lidar_scan(World(), 0.0, 0.0, 0.0, 0.0, lidar, np.random.default_rng(0), roll, pitch)
    n_returns = int(np.isfinite(r).sum())
    assert n_returns > 100  # an arc of "obstacles" 2-4 m around the bow and the starboard side
    out, n_water = drop_water_returns(ANGLES, r, roll, pitch, TiltParams(mount_height_m=0.3))
    assert n_water == n_returns and not np.isfinite(out).any()
    buoy = World(circles=(Circle((2.0, 0.0), 0.25, height_m=1.0),))
    _, r = lidar_scan(buoy, 0.0, 0.0, 0.0, 0.0, lidar, np.random.default_rng(0), roll, pitch)
    out, _ = drop_water_returns(ANGLES, r, roll, pitch, TiltParams(mount_height_m=0.3))
    assert np.isfinite(out[0]) and out[0] == pytest.approx(1.75, abs=0.05)


def test_bad_tilt_params_are_refused() -> None:
    with pytest.raises(ParamError, match="mount_height_m"):
        TiltParams(mount_height_m=0.0)
    with pytest.raises(ParamError, match="water_margin"):
        TiltParams(water_margin=1.0)
    with pytest.raises(ParamError, match="min_dip_deg"):
        TiltParams(min_dip_deg=-1.0)


def test_in_waves_the_boat_is_not_held_up_by_the_water() -> None:
    # The KABOAT course with 8° of roll and pitch (period 2.5 s) and 30 % of the dipping
    # beams returned by the water: without compensation the water is "obstacles" all round
    # and the boat crawls; with it, the runs that the attitude explains are taken out.
    from dataclasses import replace

    from companion.io.params import load_params
    from experiments.harness import run_scenario
    from experiments.tilt import waves_for

    base = load_params()
    lidar = LidarParams(water_return_prob=0.3, mount_height_m=base.lidar_tilt.mount_height_m)
    taken: list[int] = []
    runs = {}
    for enabled in (False, True):
        p = replace(base, lidar_tilt=replace(base.lidar_tilt, enabled=enabled))
        runs[enabled] = run_scenario("kaboat", p, seed=1, max_time_s=120.0, lidar=lidar, record=False,
                                     waves=waves_for(0, 1, 8.0),
                                     observer=(lambda t, s, i, o: taken.append(o.water_returns)) if enabled else None)
    assert runs[True].reached and runs[True].collisions == 0
    assert runs[True].time_s < 0.8 * runs[False].time_s
    assert max(taken) >= 10


def test_the_tilt_experiment_reports_each_amplitude_and_config() -> None:
    from experiments.tilt import AMPLITUDES_DEG, CONFIGS, lidar_tilt

    out = lidar_tilt(n=1, seed=0, workers=1, max_time_s=60.0, progress=None)
    for a in AMPLITUDES_DEG:
        for c in CONFIGS:
            fig = out[f"{a:g}deg"][c]
            assert fig["runs"] == 1
            assert set(fig) >= {"success_rate", "collision_rate", "timeout_rate", "mean_time_s", "min_clearance_m_p5"}


def test_the_attitude_of_a_scan_is_interpolated_at_its_instant() -> None:
    from companion.perception.tilt import attitude_at

    samples = [(1.00, 2.0, -4.0), (1.02, 3.0, -5.0), (1.04, 5.0, -5.0)]
    assert attitude_at(samples, 1.01) == pytest.approx((2.5, -4.5))
    assert attitude_at(samples, 1.03) == pytest.approx((4.0, -5.0))
    assert attitude_at(samples, 1.02) == pytest.approx((3.0, -5.0))
    assert attitude_at(samples, 0.5) == (2.0, -4.0)  # before the first: the first
    assert attitude_at(samples, 9.0) == (5.0, -5.0)  # after the last: the last
    assert attitude_at([], 1.0) is None
    with pytest.raises(ParamError, match="scan_delay_s"):
        TiltParams(scan_delay_s=2.0)


def test_where_the_tilt_may_hide_an_obstacle() -> None:
    from companion.perception.tilt import tilt_may_hide

    # Bow up 5°, heading north: a buoy (0.25 m) ahead is under a rising beam; astern the
    # beam dips and meets the water at 0.3 / sin 5° = 3.44 m, so a buoy whose near side is
    # beyond 0.75 × 3.44 = 2.58 m may be hidden (5 m astern) and one at 2 m may not; abeam
    # the beam is level.
    n = np.array([5.0, -5.0, -2.25, 0.0])
    e = np.array([0.0, 0.0, 0.0, 5.0])
    hide = tilt_may_hide(n, e, np.full(4, 0.25), 0.0, 0.0, 0.0, 0.0, math.radians(5.0))
    assert hide.tolist() == [True, True, False, False]
    # heading east, starboard down 5°: the port beam (north) rises
    assert tilt_may_hide(np.array([5.0]), np.array([0.0]), np.array([0.25]), 0.0, 0.0, 90.0,
                         math.radians(5.0), 0.0).tolist() == [True]
