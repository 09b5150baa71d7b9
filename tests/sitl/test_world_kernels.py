"""The compiled inner loops of the world (sitl._world_kernels) give exactly the reference answers.

Every comparison runs the same input twice, once with the compiled module and once with
``COMPILED`` switched off (the NumPy and plain-float code a machine without a C compiler
runs), and asks for identical results: the same ranges to the last bit, the same
clearances, collision counts and tracker state, the same harness trajectory.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import _world_kernels
from sitl.sensors import LidarParams, lidar_scan_from_variates
from sitl.world import (
    Circle,
    HullClearanceTracker,
    Polygon,
    World,
    list_scenarios,
    load_scenario,
    random_buoy_field,
    raycast_detailed,
    raycast_scan,
    scan_beam_angles_ccw_rad,
)
from tests.kernel_paths import both_paths, needs_compiled
from tests.sitl.test_fast_paths import _bounds, _moving_variant

pytestmark = needs_compiled(_world_kernels)


def _both(monkeypatch, fn):
    return both_paths(monkeypatch, _world_kernels, fn)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.view(np.int64), b.view(np.int64))


def _worlds() -> list[tuple[str, World]]:
    """Every bundled scenario, still and moving, and random KABOAT buoy fields."""
    out = []
    for name in list_scenarios():
        world = load_scenario(name).world
        out.append((name, world))
        out.append((name + "-moving", _moving_variant(world, np.random.default_rng(sum(map(ord, name))))))
    rng = np.random.default_rng(2024)
    for n_buoys in (12, 18, 24):
        out.append((f"random-{n_buoys}", random_buoy_field(rng, n_buoys).world))
    return out


WORLDS = _worlds()


def test_the_build_compiled_the_kernels() -> None:
    assert _world_kernels.COMPILED and _world_kernels.__file__.endswith((".so", ".pyd"))


@pytest.mark.skipif(not _world_kernels.PY_HYPOT_PORTED, reason="math.hypot of another CPython version")
def test_the_ported_hypot_is_math_hypot() -> None:
    rng = np.random.default_rng(5)
    n = 400_000
    scale = 10.0 ** rng.integers(-12, 12, (2, n))
    xs = (rng.standard_normal((2, n)) * scale).tolist()
    cases = list(zip(xs[0], xs[1], strict=True))
    cases += [(3.0, 4.0), (0.0, 0.0), (-0.0, 0.0), (0.0, -2.5), (1e-310, 3e-312), (5e-324, 5e-324), (1e308, 1e308),
              (math.inf, math.nan), (math.nan, 1.0), (-math.inf, 2.0), (1.0, 1e-30), (2.0**-1022, 2.0**-1023)]
    for x, y in cases:
        a, b = math.hypot(x, y), _world_kernels.py_hypot(x, y)
        assert a == b or (math.isnan(a) and math.isnan(b)), (x, y)


# --------------------------------------------------------------------------------------
# Ray casting a level revolution
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[w[0] for w in WORLDS])
def test_random_scans_are_the_same_bits(monkeypatch, name: str, world: World) -> None:
    rng = np.random.default_rng(sum(map(ord, name)))
    lo, hi = _bounds(world)
    for i in range(120):
        t_s = float(rng.uniform(-5.0, 40.0))
        origin = (float(rng.uniform(lo[0], hi[0])), float(rng.uniform(lo[1], hi[1])))
        heading_rad = float(rng.uniform(-math.pi, math.pi)) if i % 7 else round(float(rng.uniform(-4, 4))) * math.pi / 2
        n_beams = (360, 360, 16, 90, 720, 1000, 17)[i % 7]
        max_range_m = (12.0, 3.0, 40.0)[i % 3]
        mount_m = (0.3, 0.3, 0.6, 0.05)[i % 4]  # 0.6: the 0.5 m buoys and boxes drop out
        tilt = (0.0, 0.0) if i % 5 else (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05)))
        args = (world, t_s, origin, heading_rad, n_beams, max_range_m, *tilt, mount_m)
        (ref, ref_water), (fast, fast_water) = _both(monkeypatch, lambda: raycast_scan(*args))
        assert _same_bits(ref, fast) and np.array_equal(ref_water, fast_water), (name, i)
        general, _ = raycast_detailed(world, t_s, origin, heading_rad, scan_beam_angles_ccw_rad(n_beams), max_range_m,
                                      *tilt, mount_m)
        assert _same_bits(general, fast), (name, i)


def test_scans_from_on_and_near_the_outlines(monkeypatch) -> None:
    # Origins on a wall's line, on the wall, at its ends and a corner, on a buoy's outline,
    # a micrometre either side of it and at its centre; beams grazing ends and tangents.
    world = World(walls=(((5.0, -1.0), (5.0, 1.0), (8.0, 1.0)),), circles=(Circle((10.0, 1.0), 1.0),),
                  polygons=(Polygon(((-3.0, -3.0), (-3.0, -2.0), (-2.0, -2.0), (-2.0, -2.0 + 1e-12))),))
    origins = [(5.0, -4.0), (5.0, 3.0), (5.0, 0.5), (5.0, 1.0), (8.0, 1.0), (0.0, 0.0), (10.0, 0.0), (9.0, 1.0),
               (9.0 - 1e-6, 1.0), (9.0 + 1e-6, 1.0), (10.0, 1.0), (-2.0, -2.0), (-3.0, -2.5)]
    for origin in origins:
        for heading_rad in (0.0, 0.25 * math.pi, 0.5 * math.pi, -math.pi, math.radians(1.0), 1e-15):
            for n_beams in (16, 360, 1000):
                args = (world, 0.0, origin, heading_rad, n_beams, 12.0)
                (ref, _), (fast, _) = _both(monkeypatch, lambda: raycast_scan(*args))
                assert _same_bits(ref, fast), (origin, heading_rad, n_beams)


def test_the_lidar_scan_is_the_same(monkeypatch) -> None:
    world = load_scenario("kaboat").world
    params = LidarParams(dropout_prob=0.05)
    rng = np.random.default_rng(8)
    for i in range(50):
        noise, u_drop, u_water = rng.standard_normal(360), rng.random(360), rng.random(360)
        pose = (float(rng.uniform(0.0, 30.0)), float(rng.uniform(-3.0, 23.0)), float(rng.uniform(-6.0, 6.0)),
                float(rng.uniform(-math.pi, math.pi)))
        (a0, r0), (a1, r1) = _both(monkeypatch, lambda: lidar_scan_from_variates(world, *pose, params, noise, u_drop,
                                                                                 u_water))
        assert _same_bits(a0, a1) and _same_bits(r0, r1), i


# --------------------------------------------------------------------------------------
# The hull clearance tracker
# --------------------------------------------------------------------------------------


def _trajectory(world: World, rng: np.random.Generator, steps: int = 1500) -> tuple[list[float], ...]:
    """A boat-like random track across the world: turns, reversals, a heading past ±pi."""
    lo, hi = _bounds(world)
    n, e = rng.uniform(lo, hi)
    h = float(rng.uniform(-math.pi, math.pi))
    speed = 1.0
    ts, ns, es, hs = [], [], [], []
    for k in range(steps):
        if k % 150 == 0:
            speed = float(rng.uniform(-0.5, 2.0))
        h += float(rng.normal(0.0, 0.03))
        if h > math.pi:
            h -= 2.0 * math.pi
        elif h < -math.pi:
            h += 2.0 * math.pi
        n += 0.01 * speed * math.cos(h)
        e += 0.01 * speed * math.sin(h)
        if k % 400 == 399:  # a jump: the bound has to reach the level
            n, e = rng.uniform(lo, hi)
        ts.append(0.01 * k)
        ns.append(float(n))
        es.append(float(e))
        hs.append(h)
    return ts, ns, es, hs


def _state(tracker: HullClearanceTracker) -> tuple:
    return (tracker.min_clearance_m, tracker.collisions, tracker.in_collision, tracker.window_min_m,
            tracker.evaluations, tracker._moved_m, tracker._last, tracker._min_key, tracker._min_poly_key,
            tracker._inside_value, list(tracker._keys), list(tracker._poly_keys), list(tracker._poly_inside))


def _feed(monkeypatch, compiled, world: World, track, windows: bool, block: int = 10) -> list[tuple]:
    """The tracker's state after every block (``compiled(k)``: whether block ``k`` is)."""
    tracker = HullClearanceTracker(world, windows=windows)
    states = []
    for j, k in enumerate(range(0, len(track[0]), block)):
        monkeypatch.setattr(_world_kernels, "COMPILED", compiled(j))
        tracker.update(*(x[k : k + block] for x in track))
        states.append(_state(tracker))
        if windows:
            states.append(tracker.take_window_min())
    monkeypatch.setattr(_world_kernels, "COMPILED", True)
    return states


@pytest.mark.parametrize("windows", [False, True])
@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[w[0] for w in WORLDS])
def test_random_tracks_track_the_same(monkeypatch, name: str, world: World, windows: bool) -> None:
    rng = np.random.default_rng(sum(map(ord, name)) + windows)
    collisions = 0
    for _ in range(4):
        track = _trajectory(world, rng)
        reference = _feed(monkeypatch, lambda j: False, world, track, windows)
        assert _feed(monkeypatch, lambda j: True, world, track, windows) == reference, name
        assert _feed(monkeypatch, lambda j: j % 3 == 1, world, track, windows) == reference, name  # switching
        collisions += reference[-2 if windows else -1][1]
    if name.startswith("towing"):
        assert collisions > 0  # the tracks run into the walls


def test_tracks_through_a_box_and_into_a_moving_buoy(monkeypatch) -> None:
    # Inside a polygon (minus the half width), out again, then hit from astern by a buoy.
    world = World(polygons=(Polygon(((-5.0, 5.0), (5.0, 5.0), (5.0, 15.0), (-5.0, 15.0))),),
                  circles=(Circle((0.0, -6.0), 0.25, velocity_ned_m_s=(0.0, 0.25)),))
    es = np.concatenate([np.linspace(0.0, 10.0, 1001), np.linspace(10.0, 0.0, 1001)[1:], np.zeros(400)]).tolist()
    ts = [0.01 * k for k in range(len(es))]
    track = (ts, [0.0] * len(es), es, [math.pi / 2] * len(es))
    for windows in (False, True):
        reference = _feed(monkeypatch, lambda j: False, world, track, windows)
        assert _feed(monkeypatch, lambda j: True, world, track, windows) == reference
    assert reference[-2][1] == 2 and reference[-2][0] < -0.32  # two collisions, the buoy the deeper


def test_other_sequences_and_unequal_lengths(monkeypatch) -> None:
    world = load_scenario("towing-tank-1").world
    track = _trajectory(world, np.random.default_rng(3), 200)
    as_arrays = tuple(np.array(x) for x in track)
    reference = _feed(monkeypatch, lambda j: False, world, track, True)
    assert _feed(monkeypatch, lambda j: True, world, as_arrays, True) == reference
    assert _feed(monkeypatch, lambda j: True, world, tuple(tuple(x) for x in track), True) == reference
    for compiled in (False, True):
        monkeypatch.setattr(_world_kernels, "COMPILED", compiled)
        with pytest.raises(ValueError):
            HullClearanceTracker(world).update([0.0, 0.01], [0.0], [2.0, 2.0], [0.0, 0.0])


# --------------------------------------------------------------------------------------
# Whole runs
# --------------------------------------------------------------------------------------


def test_a_harness_run_is_the_same_run(monkeypatch) -> None:
    from experiments.harness import run_scenario

    a, b = _both(monkeypatch, lambda: run_scenario("towing-tank-1", seed=0, record=True))
    assert a.reached and b.reached and a.collisions == b.collisions == 0
    assert a.time_s == b.time_s and a.min_clearance_m == b.min_clearance_m
    assert np.array_equal(a.north_m, b.north_m) and np.array_equal(a.heading_deg, b.heading_deg)
    assert np.array_equal(a.clearance_m, b.clearance_m) and np.array_equal(a.nearest_m, b.nearest_m, equal_nan=True)
    a, b = _both(monkeypatch, lambda: run_scenario("kaboat", seed=0, record=False))
    assert (a.reached, a.collisions, a.time_s, a.min_clearance_m) == (b.reached, b.collisions, b.time_s,
                                                                      b.min_clearance_m)
