"""The compiled sensor models (sitl._sensor_kernels) give exactly the reference answers.

Every comparison runs the same input twice, once with the compiled module and once with
``COMPILED`` switched off (the plain-float and NumPy code a machine without a C compiler
runs), and asks for identical results to the last bit.  The harness's own block loop has
no switch for all of its parts, so whole runs are also held to figures recorded from it
before it was restructured.
"""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from experiments.harness import run_scenario
from sitl import _sensor_kernels, sensors
from sitl.boat_model import WaveParams
from sitl.sensors import (
    GpsErrorState,
    GpsNoiseParams,
    ImuNoiseParams,
    ImuState,
    LidarParams,
    SensorError,
    gps_error_from_normals,
    gps_error_step,
    imu_measure,
    imu_measure_series,
    lidar_scan,
    lidar_scan_from_variates,
    stationary_gps_figures,
)
from sitl.world import load_scenario, raycast_scan
from tests.kernel_paths import both_paths, needs_compiled

pytestmark = needs_compiled(_sensor_kernels)


def _both(monkeypatch, fn):
    return both_paths(monkeypatch, _sensor_kernels, fn)


def _bits(x, types: bool = True):
    """``x`` with every float replaced by its bit pattern (so -0.0 and nan payloads count), and
    by its type unless ``types`` is false (NumPy floats then match Python floats)."""
    if isinstance(x, np.ndarray):
        return x.dtype.str, x.shape, x.tobytes()
    if isinstance(x, float):
        return type(x).__name__ if types else "float", np.float64(x).view(np.int64).item()
    if isinstance(x, (tuple, list)):
        return type(x).__name__, [_bits(v, types) for v in x]
    if hasattr(x, "__dataclass_fields__"):
        return type(x).__name__, [_bits(getattr(x, f), types) for f in x.__dataclass_fields__]
    return x


def _same(a, b, types: bool = True) -> bool:
    return _bits(a, types) == _bits(b, types)


def test_the_build_compiled_the_kernels() -> None:
    assert _sensor_kernels.COMPILED and _sensor_kernels.__file__.endswith((".so", ".pyd"))


# --------------------------------------------------------------------------------------
# IMU
# --------------------------------------------------------------------------------------


def _imu_case(rng: np.random.Generator, i: int):
    n = int(rng.integers(0, 9)) if i % 5 else 5
    state = ImuState(tuple(rng.normal(0.0, 0.01, 3).tolist()), tuple(rng.normal(0.0, 0.05, 3).tolist()),
                     float(rng.normal(0.0, 0.05)))
    params = ImuNoiseParams() if i % 3 else ImuNoiseParams(gyro_noise_sigma_rad_s=float(rng.uniform(0.0, 0.1)),
                                                            compass_bias_sigma_rad=float(rng.uniform(0.0, 0.5)),
                                                            compass_noise_sigma_rad=float(rng.uniform(0.0, 0.5)),
                                                            gravity_m_s2=9.78)
    dt_s = (0.02, 0.02, 0.0, 0.5)[i % 4]
    roll, pitch = (0.0, 0.0) if i % 4 == 1 else (float(rng.normal(0.0, 0.2)), float(rng.normal(0.0, 0.2)))
    heading = rng.uniform(-math.pi, math.pi, n)
    if i % 6 == 0 and n:  # at the wrap: just below pi, at -pi, and outside [-pi, pi)
        heading[: min(n, 3)] = [math.pi - 1e-15, -math.pi, 7.0][: min(n, 3)]
    motion = (heading.tolist(), rng.normal(0.0, 0.5, n).tolist(), rng.normal(0.0, 1.0, n).tolist(),
              rng.normal(0.0, 1.0, n).tolist())
    return state, params, dt_s, rng.standard_normal(17 * n), roll, pitch, motion


def test_random_imu_series_are_the_same_bits(monkeypatch) -> None:
    rng = np.random.default_rng(17)
    for i in range(3000):
        state, params, dt_s, normals, roll, pitch, motion = _imu_case(rng, i)
        for w in (normals.tolist(), normals, tuple(normals.tolist())):
            ref, fast = _both(monkeypatch, lambda: imu_measure_series(state, params, dt_s, w, roll, pitch, *motion))
            assert _same(ref, fast, types=w is not normals), i  # from an array, the reference has NumPy floats
            coeffs = sensors._imu_coeffs(params, dt_s)
            assert _sensor_kernels.imu_series(ImuState, sensors.ImuSeries, state, coeffs, w, roll, pitch,
                                              *motion) is not None  # the kernel took it


def test_imu_inputs_the_kernel_leaves_to_the_plain_code(monkeypatch) -> None:
    rng = np.random.default_rng(3)
    state, params, dt_s, normals, roll, pitch, motion = _imu_case(rng, 1)
    n = len(motion[0])
    w = normals.tolist()
    cases = [
        (state, w, np.float32(roll), pitch, motion),  # another precision
        (state, normals.astype(np.float32), roll, pitch, motion),
        (ImuState((0, 0, 0), (0.0, 0.0, 0.0), 0), w, roll, pitch, motion),  # ints
        (state, w, roll, pitch, (motion[0], [1] * n, motion[2], motion[3])),
        (state, w, roll, pitch, tuple(np.array(m, dtype=np.float32) for m in motion)),
        (state, w, 1, 0, motion),
    ]
    for st, ww, r, p, m in cases:
        ref, fast = _both(monkeypatch, lambda: imu_measure_series(st, params, dt_s, ww, r, p, *m))
        assert _same(ref[0], fast[0]) and _same(ref[1], fast[1])
    long_rng = np.random.default_rng(5)  # more samples than the kernel holds
    m = 100
    motion = [long_rng.normal(0.0, 1.0, m).tolist() for _ in range(4)]
    w = long_rng.standard_normal(17 * m).tolist()
    ref, fast = _both(monkeypatch, lambda: imu_measure_series(state, params, dt_s, w, roll, pitch, *motion))
    assert _same(ref, fast)
    bad = [
        (w[:-1], roll, motion),
        (w, roll, (motion[0][:-1], *motion[1:])),
        (w, math.nan, motion),
        (w, roll, (motion[0][:-1] + [math.inf], *motion[1:])),
        (w, roll, (*motion[:3], motion[3][:-1] + [math.nan])),
    ]
    for ww, r, mm in bad:
        messages = []
        for compiled in (False, True):
            monkeypatch.setattr(_sensor_kernels, "COMPILED", compiled)
            with pytest.raises(SensorError) as err:
                imu_measure_series(state, params, dt_s, ww, r, pitch, *mm)
            messages.append(str(err.value))
        assert messages[0] == messages[1]


def test_imu_measure_is_the_same(monkeypatch) -> None:
    def samples():
        rng = np.random.default_rng(9)
        state, out = ImuState(), []
        for k in range(400):
            state, reading = imu_measure(state, ImuNoiseParams(), 0.02, rng, 0.05 * math.sin(k), -0.03, 3.0 - 0.02 * k,
                                         0.4, 0.1, -0.2)
            out.append(reading)
        return state, out
    ref, fast = _both(monkeypatch, samples)
    assert _same(ref, fast)


# --------------------------------------------------------------------------------------
# GPS
# --------------------------------------------------------------------------------------


def test_random_gps_errors_are_the_same_bits(monkeypatch) -> None:
    rng = np.random.default_rng(23)
    for i in range(3000):
        state = GpsErrorState(*rng.normal(0.0, 1.0, 2).tolist()) if i % 7 else GpsErrorState()
        params = GpsNoiseParams() if i % 2 else GpsNoiseParams(*rng.uniform(0.0, 2.0, 2).tolist(),
                                                                float(rng.uniform(1.0, 100.0)), 10.0)
        dt_s = (0.1, 0.0, 1.0, 0.37)[i % 4]
        normals = rng.standard_normal(4)
        for k, w in enumerate((normals.tolist(), normals, tuple(normals.tolist()), [1, 2, 3, 4],
                               normals.astype(np.float32))):
            ref, fast = _both(monkeypatch, lambda: gps_error_from_normals(state, params, dt_s, w))
            assert _same(ref, fast), i
            phi, q = sensors._gauss_markov_coeffs(dt_s, params.bias_tau_s, params.bias_sigma_m)
            assert (_sensor_kernels.gps_error(GpsErrorState, state, phi, q, params.white_sigma_m, w) is None) == (k > 2)
    ref, fast = _both(monkeypatch, lambda: gps_error_from_normals(GpsErrorState(1, 0), GpsNoiseParams(), 0.1, normals))
    assert _same(ref, fast)
    for compiled in (False, True):
        monkeypatch.setattr(_sensor_kernels, "COMPILED", compiled)
        with pytest.raises(SensorError):
            gps_error_from_normals(GpsErrorState(), GpsNoiseParams(), -0.1, normals)


def test_gps_steps_and_the_stationary_figures_are_the_same(monkeypatch) -> None:
    def fixes():
        rng = np.random.default_rng(4)
        state, out = GpsErrorState(), []
        for _ in range(500):
            state, err = gps_error_step(state, GpsNoiseParams(), 0.1, rng)
            out.append(err)
        return state, out
    ref, fast = _both(monkeypatch, fixes)
    assert _same(ref, fast)
    ref, fast = _both(monkeypatch, lambda: stationary_gps_figures(duration_s=120.0, seed=2))
    assert ref == fast


# --------------------------------------------------------------------------------------
# LiDAR
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["kaboat", "towing-tank-1"])
def test_random_lidar_scans_are_the_same_bits(monkeypatch, name: str) -> None:
    world = load_scenario(name).world
    rng = np.random.default_rng(sum(map(ord, name)))
    kept_water = 0
    for i in range(240):
        params = LidarParams(n_beams=(360, 360, 90, 17, 1000, 1)[i % 6], range_max_m=(12.0, 5.0, 30.0)[i % 3],
                             range_min_m=(0.15, 0.0, 1.0)[i % 3], range_sigma_m=(0.02, 0.0, 0.5)[i % 3],
                             dropout_prob=(0.01, 0.0, 0.3, 1.0)[i % 4], mount_height_m=(0.3, 0.1, 0.6)[i % 3],
                             water_return_prob=(0.0, 0.3, 1.0, 0.7)[i % 4])
        n = params.n_beams
        noise, u_drop, u_water = rng.standard_normal(n), rng.random(n), rng.random(n)
        pose = (float(rng.uniform(0.0, 40.0)), float(rng.uniform(-3.0, 23.0)), float(rng.uniform(-6.0, 6.0)),
                float(rng.uniform(-math.pi, math.pi)))
        tilt = (0.0, 0.0) if i % 3 == 0 else (float(rng.normal(0.0, 0.12)), float(rng.normal(0.0, 0.12)))
        ref, fast = _both(monkeypatch, lambda: lidar_scan_from_variates(world, *pose, params, noise, u_drop, u_water,
                                                                        *tilt))
        assert _same(ref, fast), i
        _, water = raycast_scan(world, pose[0], pose[1:3], pose[3], n, params.range_max_m, *tilt, params.mount_height_m)
        kept_water += int(np.count_nonzero(water & np.isfinite(fast[1])))
        views = (noise[::-1].copy()[::-1], u_drop, np.asfortranarray(u_water))  # strided and readonly variates
        views[1].flags.writeable = False
        ref, fast = _both(monkeypatch, lambda: lidar_scan_from_variates(world, *pose, params, *views, *tilt))
        assert _same(ref, fast), i
        _sensor_kernels.lidar_returns(np.zeros(n), water, *views, 0.02, 0.01, 0.0, 0.15, 12.0)  # takes them
    assert kept_water > 100  # the tilted scans returned from the water


def test_lidar_variates_the_kernel_leaves_to_numpy(monkeypatch) -> None:
    world = load_scenario("kaboat").world
    rng = np.random.default_rng(6)
    noise, u_drop, u_water = rng.standard_normal(360), rng.random(360), rng.random(360)
    for args in ((noise.astype(np.float32), u_drop, u_water), (noise, u_drop.astype(np.float32), u_water),
                 (noise.astype(">f8"), u_drop, u_water)):
        ref, fast = _both(monkeypatch, lambda: lidar_scan_from_variates(world, 10.0, 5.0, 0.0, 0.3, LidarParams(),
                                                                        *args, 0.05, 0.0))
        assert _same(ref, fast)
    for compiled in (False, True):
        monkeypatch.setattr(_sensor_kernels, "COMPILED", compiled)
        with pytest.raises(SensorError):
            lidar_scan_from_variates(world, 10.0, 5.0, 0.0, 0.3, LidarParams(), noise[:-1], u_drop, u_water)


def test_lidar_scans_from_a_generator_are_the_same(monkeypatch) -> None:
    world = load_scenario("kaboat").world

    def scans():
        rng = np.random.default_rng(12)
        params = LidarParams(water_return_prob=0.4, dropout_prob=0.05)
        return [lidar_scan(world, 0.1 * k, 2.0 + 0.1 * k, 10.0, 0.01 * k, params, rng, 0.08 * math.sin(k), 0.02)
                for k in range(60)]
    ref, fast = _both(monkeypatch, scans)
    assert _same(ref, fast)


# --------------------------------------------------------------------------------------
# The harness's block bookkeeping and whole runs
# --------------------------------------------------------------------------------------


def test_block_times_and_path_length_are_the_plain_loop() -> None:
    rng = np.random.default_rng(31)
    path = 0.0
    for i in range(3000):
        k0, n = int(rng.integers(0, 20000)), int(rng.integers(1, 12))
        prev = rng.normal(0.0, 30.0, 2).tolist()
        ns = (prev[0] + np.cumsum(rng.normal(0.0, 0.02 if i % 9 else 1e-9, n))).tolist()
        es = (prev[1] + np.cumsum(rng.normal(0.0, 0.02, n))).tolist()
        ts = [(k0 + j) * 0.01 for j in range(1, n + 1)]
        expected = path
        prev_n, prev_e = prev
        for n_m, e_m in zip(ns, es):
            expected += math.hypot(n_m - prev_n, e_m - prev_e)
            prev_n, prev_e = n_m, e_m
        got_ts, path = _sensor_kernels.block_track(k0, n, 0.01, prev[0], prev[1], ns, es, path)
        assert _same(got_ts, ts) and _same(path, expected), i


def _checksum(run) -> str:
    h = hashlib.sha256()
    for a in (run.t_s, run.north_m, run.east_m, run.heading_deg, run.est_north_m, run.est_east_m, run.clearance_m):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


_WAVES = WaveParams(roll_amplitude_deg=6.0, pitch_amplitude_deg=6.0, period_s=2.5, roll_phase_rad=0.7,
                    pitch_phase_rad=0.7 - 0.5 * math.pi)
#: (scenario, keyword arguments, time_s, min_clearance_m, path_length_m, records, checksum), recorded from the
#: harness's block loop before it was restructured.
RUNS = [
    ("towing-tank-1", {"seed": 0}, 34.2, 0.39633046078736317, 34.95068639722189, 342, "bb463f3f399a6150"),
    ("kaboat", {"seed": 0}, 34.800000000000004, 0.35370716274034697, 27.602204265373135, 348, "9ee14fc696d68e74"),
    ("kaboat", {"seed": 3, "waves": _WAVES, "lidar": LidarParams(water_return_prob=0.3, dropout_prob=0.05)}, 34.2,
     0.373929805188155, 26.699773046079287, 342, "3388f5525bbf0a97"),
]


@pytest.mark.parametrize(("name", "kwargs", "time_s", "clearance_m", "path_m", "records", "checksum"), RUNS,
                         ids=["towing-tank-1", "kaboat", "kaboat-waves"])
def test_harness_runs_are_the_same_runs(monkeypatch, name, kwargs, time_s, clearance_m, path_m, records,
                                       checksum) -> None:
    a, b = _both(monkeypatch, lambda: run_scenario(name, record=True, **kwargs))
    for run in (a, b):
        assert run.reached and run.collisions == 0
        assert (run.time_s, run.min_clearance_m, run.path_length_m, len(run.t_s)) == (time_s, clearance_m, path_m,
                                                                                       records)
        assert _checksum(run) == checksum
    assert a.max_heading_error_deg == b.max_heading_error_deg and a.modes == b.modes
    for field in ("north_m", "east_m", "heading_deg", "est_north_m", "est_east_m", "clearance_m", "speed_m_s"):
        assert _same(getattr(a, field), getattr(b, field)), field
    quick = run_scenario(name, record=False, **kwargs)
    assert (quick.time_s, quick.min_clearance_m, quick.collisions, quick.path_length_m) == (time_s, clearance_m, 0,
                                                                                            path_m)
