"""The compiled tracking loops (companion.perception._tracking_kernels) against NumPy references.

Every comparison runs the same input twice, once through the tracker (the compiled loops)
and once through the vectorised references of ``tests/tracking_reference.py``, and asks
for the same clusters, tracks and ranges within floating-point tolerance (the loops take
libm's sine, cosine and hypot, NumPy and Python their own), the same track identities,
hit counts and types.  Closed-loop runs are checked by their outcome.
"""
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.io.params import load_params
from companion.perception import _tracking_kernels, tracking
from companion.perception.tracking import (
    NO_CLUSTERS,
    Clusters,
    Track,
    TrackingParams,
    TrackSet,
    _remembered_params,
    inject_predicted,
    inject_remembered,
    moving_tracks,
    remembered_tracks,
    scan_clusters,
    track_step,
)
from tests import tracking_reference as ref
from tests.unit.test_scan_cost_paths import _random_scan
from tests.unit.test_tracking import circle_scan

TOL = {"rtol": 1e-9, "atol": 1e-9}
_REFERENCES = ("scan_clusters", "track_step", "moving_tracks", "inject_predicted")


def _both(monkeypatch, fn):
    """``fn()`` on the NumPy references, then on the tracker."""
    with monkeypatch.context() as m:
        for name in _REFERENCES:
            m.setitem(globals(), name, getattr(ref, name))
            m.setattr(tracking, name, getattr(ref, name))  # inject_remembered calls inject_predicted
        reference = fn()
    return reference, fn()


def _assert_same_clusters(a, b, what):
    assert type(a) is type(b) is Clusters and len(a) == len(b), what
    for x, y in zip(a, b):
        assert type(x) is type(y) is np.ndarray and x.dtype == y.dtype and x.shape == y.shape, what
        assert_allclose(x, y, **TOL, err_msg=str(what))


def _assert_same_tracks(a, b, what):
    assert len(a) == len(b), what
    for ta, tb in zip(a, b):
        assert type(ta) is type(tb), what
        assert (ta.track_id, ta.hits) == (tb.track_id, tb.hits), what
        assert (ta.first_north_m is None) == (tb.first_north_m is None), what
        va = [ta.t_s, ta.north_m, ta.east_m, ta.vel_north_m_s, ta.vel_east_m_s, *ta.p_north, *ta.p_east, ta.radius_m]
        vb = [tb.t_s, tb.north_m, tb.east_m, tb.vel_north_m_s, tb.vel_east_m_s, *tb.p_north, *tb.p_east, tb.radius_m]
        assert_allclose(va, vb, **TOL, err_msg=str(what))


def _assert_same_ranges(a, b, what):
    assert type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape, what
    assert_allclose(a, b, **TOL, equal_nan=True, err_msg=str(what))


def test_the_install_compiled_the_tracking_kernels():
    assert _tracking_kernels.__file__.endswith((".so", ".pyd"))


def _buoy_scan(rng, angles):
    """Ranges of a few round buoys (some across the array's ends), a wall piece and dropouts."""
    r = np.full(angles.size, np.inf)
    for _ in range(int(rng.integers(0, 6))):
        bearing, dist = rng.uniform(0.0, 2.0 * math.pi), rng.uniform(1.0, 11.0)
        r = np.fmin(r, circle_scan(dist * math.cos(bearing), dist * math.sin(bearing), rng.uniform(0.1, 1.2),
                                   angles=angles))
    if rng.random() < 0.3:
        c = int(rng.integers(0, angles.size))
        seg = np.arange(c, c + int(rng.integers(5, 60))) % angles.size
        r[seg] = np.fmin(r[seg], rng.uniform(2.0, 8.0) + 0.05 * np.arange(seg.size))
    r[rng.random(angles.size) < 0.03] = np.nan
    return r


def test_random_scans_cluster_identically(monkeypatch):
    # Full circles and partial fields of view, buoys, walls, dropouts, NaN, inf and the boat
    # itself, clusters through the array's ends, infinite range limits, every bridge width.
    rng = np.random.default_rng(2024)
    found = 0
    for i in range(1500):
        n = int(rng.choice([90, 360, 720, 1000]))
        if i % 2:
            a, r = _random_scan(rng, n, bool(rng.random() < 0.6))
        else:
            a = np.arange(n) * (360.0 / n) - (180.0 if rng.random() < 0.3 else 0.0)
            r = _buoy_scan(rng, a)
        params = TrackingParams(cluster_gap_m=float(rng.uniform(0.1, 1.0)), bridge_beams=int(rng.integers(0, 5)),
                                max_extent_m=float(rng.uniform(0.3, 3.0)))
        pose = (float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)), float(rng.uniform(-360, 360)))
        r_min, r_max = float(rng.choice([0.0, 0.15])), float(rng.choice([12.0, 8.0, math.inf]))
        ca, cb = _both(monkeypatch, lambda: scan_clusters(a, r, *pose, r_min, r_max, params))
        _assert_same_clusters(ca, cb, i)
        found += len(cb)
    assert found > 1000


def test_small_and_odd_scans_cluster_identically(monkeypatch):
    scans = [(np.empty(0), np.empty(0)), (np.array([0.0]), np.array([3.0])),
             (np.array([0.0, 1.0]), np.array([3.0, 3.0])), (np.array([0.0, 1.0, 2.0]), np.array([np.inf, 3.0, np.inf])),
             (np.arange(360.0), np.full(360, 5.0)), (np.arange(360.0), np.full(360, np.nan)),
             (np.arange(360.0), circle_scan(4.0, 0.0, 0.5)), ([0.0, 1.0, 2.0, 3.0], [9.0, 3.0, 3.1, 9.0])]
    for i, (a, r) in enumerate(scans):
        ca, cb = _both(monkeypatch, lambda: scan_clusters(a, r, 1.5, -2.0, 33.0, 0.15, 12.0))
        _assert_same_clusters(ca, cb, i)


def _clusters(rng, objects):
    """A scan's clusters: the objects seen (with noise), some missed, some spurious."""
    seen = objects[rng.random(len(objects)) < 0.8]
    extra = rng.uniform(-12.0, 12.0, (int(rng.integers(0, 3)), 2))
    pos = np.concatenate((seen + rng.normal(0.0, 0.05, seen.shape), extra))
    return Clusters(pos[:, 0].copy(), pos[:, 1].copy(), rng.uniform(0.1, 1.0, pos.shape[0]))


def test_random_track_sequences_step_identically(monkeypatch):
    # Buoy fields drifting and crossing, scans missed, late or repeated, time going back,
    # clusters within the gate of several tracks, tracks dropped and started.
    rng = np.random.default_rng(99)
    for run in range(30):
        params = TrackingParams(gate_m=float(rng.uniform(0.5, 3.0)), max_age_s=float(rng.uniform(0.2, 2.0)))
        k = int(rng.integers(1, 25))
        start = rng.uniform(-10.0, 10.0, (k, 2))
        vel = rng.uniform(-1.0, 1.0, (k, 2)) * (rng.random((k, 1)) < 0.5)
        ts, t = TrackSet(), 0.0
        for step in range(120):
            t += float(rng.choice([0.1, 0.1, 0.1, 0.0, 0.35, -0.5]))
            cl = _clusters(rng, start + vel * t)
            a, b = _both(monkeypatch, lambda: track_step(ts, cl, t, params))
            assert a.next_id == b.next_id, (run, step)
            _assert_same_tracks(a.tracks, b.tracks, (run, step))
            ts = a
        assert ts.next_id > 1


def test_equal_distances_are_resolved_alike(monkeypatch):
    # Two clusters exactly as far from one track (and two tracks from one cluster): the
    # closest pairs first, then the earlier track, then the earlier cluster.
    tracks = TrackSet((Track(1, 0.0, 0.0, 0.0, 0.0, 0.0, (0.04, 0.0, 1.0), (0.04, 0.0, 1.0), 0.3, 1, 0.0, 0.0),
                       Track(2, 0.0, 2.0, 0.0, 0.0, 0.0, (0.04, 0.0, 1.0), (0.04, 0.0, 1.0), 0.3, 1, 2.0, 0.0)), 3)
    for cn, ce in (([0.5, -0.5], [0.0, 0.0]), ([1.0], [0.0]), ([1.0, 1.0, 0.0], [0.0, 0.0, 0.5]), ([], [])):
        cl = Clusters(np.array(cn, dtype=float), np.array(ce, dtype=float), np.full(len(cn), 0.4))
        a, b = _both(monkeypatch, lambda: track_step(tracks, cl, 0.1, TrackingParams()))
        assert a.next_id == b.next_id
        _assert_same_tracks(a.tracks, b.tracks, cn)


def test_clusters_of_other_types_step_alike(monkeypatch):
    # Float32 or big-endian clusters are converted for the compiled tracker.
    tracks = track_step(TrackSet(), Clusters(np.array([1.0]), np.array([2.0]), np.array([0.3])), 0.0)
    for dtype in (np.float32, ">f8"):
        cl = Clusters(np.array([1.1, 5.0], dtype=dtype), np.array([2.0, 1.0], dtype=dtype), np.array([0.3, 0.2]))
        a, b = _both(monkeypatch, lambda: track_step(tracks, cl, 0.1, TrackingParams()))
        assert a.next_id == b.next_id
        _assert_same_tracks(a.tracks, b.tracks, cl)



def test_a_step_without_clusters_is_the_full_step(monkeypatch):
    # Without clusters every track coasts: the tracks come back unchanged (the same set)
    # when none is too old, and otherwise as the full step (a list of tracks takes it) gives them.
    rng = np.random.default_rng(17)
    for i in range(400):
        tracks = TrackSet(_random_tracks(rng, int(rng.integers(1, 8))), 40)
        t = float(rng.choice([0.0, 1.0, 2.0, 2.5, 3.5, float(rng.uniform(-1.0, 4.0))]))
        params = TrackingParams(max_age_s=float(rng.choice([0.5, 1.0, 3.0])))
        quick = track_step(tracks, NO_CLUSTERS, t, params)
        full = track_step(TrackSet(list(tracks.tracks), tracks.next_id), NO_CLUSTERS, t, params)
        assert type(quick.tracks) is type(full.tracks) is tuple and quick.next_id == full.next_id, i
        assert quick.tracks == full.tracks, i
        if quick.tracks == tracks.tracks:
            assert quick is tracks, i


def test_clusters_come_as_separate_float_arrays(monkeypatch):
    # The compiled clusters are three 1-D float64 arrays, each written without touching the others.
    rng = np.random.default_rng(3)
    angles = np.linspace(0.0, 359.0, 360)
    for i in range(50):
        ranges = _buoy_scan(rng, angles)
        cl = scan_clusters(angles, ranges, 1.0, -2.0, 30.0, 0.15, 12.0)
        if len(cl) == 0:
            continue
        before = [x.copy() for x in cl]
        for k, x in enumerate(cl):
            assert x.ndim == 1 and x.dtype == np.float64 and x.flags.c_contiguous, i
            x[:] = -1.0
            for j, y in enumerate(cl):
                if j > k:
                    assert np.array_equal(y, before[j]), i


def test_water_returns_follow_each_params_min_dip():
    # The sine of min_dip_deg is kept for the last parameters given: alternating parameters
    # must each get their own.
    from companion.perception.tilt import TiltParams, beam_dip_sin, drop_water_returns

    angles = np.linspace(-180.0, 179.0, 360)
    ranges = np.full(360, 3.0)
    wide, narrow = TiltParams(min_dip_deg=8.0), TiltParams(min_dip_deg=0.5)
    roll, pitch = 0.0, math.radians(-5.0)
    for _ in range(3):
        out_wide, n_wide = drop_water_returns(angles, ranges, roll, pitch, wide)
        assert out_wide is ranges and n_wide == 0
        out_narrow, n_narrow = drop_water_returns(angles, ranges, roll, pitch, narrow)
        assert out_narrow is not ranges and n_narrow > 0
        s = beam_dip_sin(angles, roll, pitch)
        assert np.array_equal(out_narrow[np.isfinite(out_narrow)],
                              (ranges * np.sqrt(np.maximum(0.0, 1.0 - s * s)))[np.isfinite(out_narrow)])

def _random_tracks(rng, count):
    out = []
    for i in range(count):
        vn, ve = (float(rng.choice([0.0, -0.0, rng.uniform(-1.5, 1.5)])) for _ in range(2))
        var_n, var_e = (float(rng.uniform(0.0, 0.06)) for _ in range(2))
        n, e = float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20))
        first = (n + float(rng.uniform(-3, 3)), e + float(rng.uniform(-3, 3))) if rng.random() < 0.8 else (None, None)
        out.append(Track(i + 1, float(rng.uniform(0.0, 2.0)), n, e, vn, ve, (0.04, 0.0, var_n), (0.04, 0.0, var_e),
                         float(rng.uniform(0.1, 1.5)), int(rng.integers(1, 30)), *first))
    return tuple(out)


def test_random_track_sets_move_identically(monkeypatch):
    # Confirmed or not, sure or not, gone far enough or not, with and without the shared
    # apparent motion (odd and even counts, ties and signed zeros among the velocities).
    rng = np.random.default_rng(5)
    moved = 0
    for i in range(3000):
        ts = TrackSet(_random_tracks(rng, int(rng.integers(0, 12))), 50)
        params = TrackingParams(min_hits=int(rng.integers(1, 20)), min_speed_m_s=float(rng.uniform(0.0, 0.8)))
        a, b = _both(monkeypatch, lambda: moving_tracks(ts, params))
        assert type(a) is type(b) is tuple
        _assert_same_tracks(a, b, i)
        moved += len(b)
        ra, rb = _both(monkeypatch, lambda: remembered_tracks(ts, 1.0, b, params))
        _assert_same_tracks(ra, rb, i)
    assert moved > 1000


def _random_angles(rng):
    kind = int(rng.integers(0, 5))
    n = int(rng.choice([1, 2, 90, 360, 720]))
    if kind == 0:
        return np.arange(n) * (360.0 / n)  # a full circle
    if kind == 1:
        return np.arange(n) * (360.0 / n) - 180.0
    if kind == 2:
        return np.sort(rng.uniform(-120.0, 120.0, n))  # a partial field of view
    if kind == 3:
        return rng.permutation(np.arange(n) * (360.0 / n))  # not in order: every beam against every sample
    return np.arange(n) * (360.0 / n) + float(rng.uniform(-720.0, 720.0))


def test_random_sweeps_inject_identically(monkeypatch):
    # Moving tracks near and far, coasting or not, ahead, abeam and astern, the boat still or
    # under way; full circles, partial and unordered scans; returns nearer and farther than
    # the sweep, NaN, inf, 0 and negative ranges; the sweeps and the remembered obstacles.
    rng = np.random.default_rng(8)
    changed = 0
    for i in range(1500):
        a = _random_angles(rng)
        r = rng.uniform(0.5, 12.0, a.size)
        r[rng.random(a.size) < 0.5] = np.inf
        r[rng.random(a.size) < 0.05] = np.nan
        r[rng.random(a.size) < 0.02] = 0.0
        r[rng.random(a.size) < 0.02] = -1.0
        tracks = _random_tracks(rng, int(rng.integers(0, 5)))
        pose = (float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), float(rng.uniform(-400, 400)))
        t_s = float(rng.uniform(0.0, 3.0))
        speed = rng.choice([None, 0.0, 0.3, 1.5, 3.0])
        params = TrackingParams(horizon_s=float(rng.choice([0.0, 5.0, 30.0])),
                                horizon_factor=float(rng.uniform(0.5, 10.0)),
                                sample_s=float(rng.choice([0.1, 0.25, 0.7])), margin_m=float(rng.uniform(0.0, 0.5)),
                                clear_of_boat_m=float(rng.choice([0.0, 1.5])))
        r_max = float(rng.choice([12.0, 30.0, math.inf]))
        pa, pb = _both(monkeypatch, lambda: inject_predicted(a, r, tracks, t_s, *pose, speed, r_max, params))
        _assert_same_ranges(pa, pb, i)
        changed += not np.array_equal(pb, r, equal_nan=True)
        qa, qb = _both(monkeypatch, lambda: inject_remembered(a, r, tracks, t_s, *pose, r_max, params))
        _assert_same_ranges(qa, qb, i)
    assert changed > 500
    r = np.full(360, np.inf)
    assert inject_predicted(np.arange(360.0), r, (), 0.0, 0.0, 0.0, 0.0, 1.0, 12.0) is r
    assert inject_remembered(np.arange(360.0), r, (), 0.0, 0.0, 0.0, 0.0, 12.0) is r
    assert _remembered_params(TrackingParams()).horizon_s == 0.0


def test_closed_loop_runs_with_tracking_keep_their_outcome():
    # The towing tank and the KABOAT course (a score of buoys tracked at once, scan after
    # scan): reached without a collision, in the recorded time and clearance.
    from experiments.harness import run_scenario

    for scenario, time_s, clearance_m in (("towing-tank-1", 34.2, 0.396), ("kaboat", 34.8, 0.354)):
        r = run_scenario(scenario, seed=0, record=True)
        assert r.reached and r.collisions == 0, scenario
        assert r.time_s == pytest.approx(time_s, abs=1.0) and r.min_clearance_m == pytest.approx(clearance_m, abs=0.05)


def test_a_moving_obstacle_encounter_is_tracked_and_avoided():
    # An encounter of the moving-obstacles experiment with tracking on (seed 0, encounter 0: a
    # 0.25 m buoy crossing from starboard at 1.76 m/s): the buoy is tracked as moving and its
    # path is swept into the scans; the boat gets through untouched.
    from experiments.harness import run_scenario
    from experiments.moving import config_params, encounter, encounter_target

    params = config_params(load_params(), "ours")
    moving = []

    def observer(t, state, inputs, out):
        moving.append(out.moving_obstacles)

    assert encounter_target(0, 0).kind == "buoy"
    r = run_scenario(encounter(0, 0), params, 0, 90.0, record=True, observer=observer)
    assert r.reached and r.collisions == 0 and r.min_clearance_m > 0.0
    assert sum(moving) > 50  # seen as moving for over 5 s of the 10 Hz steps (0 with tracking off)
