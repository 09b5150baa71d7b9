"""Thrust mixer (eq. 3-4), base thrust schedule and Table 5."""
import numpy as np
import pytest

from companion.control.mixer import (
    BaseThrustSchedule,
    MixerInputError,
    SpeedTable,
    ThrustLimits,
    base_thrust_pct,
    mix_thrust,
    speed_for_thrust_m_s,
    thrust_for_speed_pct,
)
from companion.control.pid import HeadingGains, PidState, heading_pid_step
from companion.param_schema import ParamError


def test_positive_error_turns_clockwise_port_up():
    _, out = heading_pid_step(PidState(), 30.0, 0.0, 0.0, HeadingGains())  # target clockwise of heading
    cmd = mix_thrust(40.0, out.output_pct)
    assert cmd.port_pct == pytest.approx(40.0 + 13.5)
    assert cmd.stbd_pct == pytest.approx(40.0 - 13.5)
    assert cmd.port_pct > cmd.stbd_pct


def test_pivot_in_place():
    cmd = mix_thrust(0.0, -25.0)
    assert (cmd.port_pct, cmd.stbd_pct) == (-25.0, 25.0)


def test_saturation_keeps_the_turn():
    cmd = mix_thrust(80.0, 40.0)  # plain clipping would give 100 / 40
    assert (cmd.port_pct, cmd.stbd_pct) == (100.0, 20.0)
    cmd = mix_thrust(-90.0, -30.0)
    assert (cmd.port_pct, cmd.stbd_pct) == (-100.0, -40.0)


def test_turn_larger_than_range_is_limited():
    cmd = mix_thrust(0.0, 250.0)
    assert (cmd.port_pct, cmd.stbd_pct) == (100.0, -100.0)


def test_custom_limits():
    cmd = mix_thrust(50.0, 10.0, ThrustLimits(min_pct=0.0, max_pct=55.0))
    assert (cmd.port_pct, cmd.stbd_pct) == (55.0, 35.0)
    with pytest.raises(ParamError, match="max_pct: must exceed min_pct"):
        ThrustLimits(min_pct=10.0, max_pct=5.0)
    with pytest.raises(MixerInputError):
        mix_thrust(float("nan"), 0.0)


def test_n0_schedule_slows_near_obstacles_and_stops():
    s = BaseThrustSchedule(distances_m=(1.0, 2.0, 4.0), n0_pct=(0.0, 30.0, 60.0))
    assert base_thrust_pct(None, s) == 60.0  # nothing seen: cruise
    assert base_thrust_pct(float("inf"), s) == 60.0
    assert base_thrust_pct(10.0, s) == 60.0
    assert base_thrust_pct(3.0, s) == pytest.approx(45.0)  # halfway between 30 % at 2 m and 60 % at 4 m
    assert base_thrust_pct(1.5, s) == pytest.approx(15.0)
    assert base_thrust_pct(1.0, s) == 0.0
    assert base_thrust_pct(0.3, s) == 0.0  # too close: stop
    assert s.stop_distance_m == 1.0 and s.cruise_pct == 60.0


def test_bad_schedules():
    with pytest.raises(ParamError, match="ascending"):
        BaseThrustSchedule(distances_m=(2.0, 1.0), n0_pct=(0.0, 10.0))
    with pytest.raises(ParamError, match="equally long"):
        BaseThrustSchedule(distances_m=(1.0, 2.0), n0_pct=(0.0,))
    with pytest.raises(MixerInputError):
        base_thrust_pct(-1.0)


def test_table5_interpolation():
    assert speed_for_thrust_m_s(40.0) == pytest.approx(1.2)
    assert speed_for_thrust_m_s(50.0) == pytest.approx(1.35)
    assert thrust_for_speed_pct(1.5) == pytest.approx(60.0)
    assert thrust_for_speed_pct(1.65) == pytest.approx(70.0)
    with pytest.raises(ParamError, match="thrust_pct: must be strictly ascending"):
        SpeedTable(thrust_pct=(30.0, 20.0), speed_m_s=(1.0, 1.2))


def test_interp_one_is_numpys_interp() -> None:
    from companion.control.mixer import interp_one

    rng = np.random.default_rng(0)
    for _ in range(2000):
        n = int(rng.integers(1, 6))
        xp = tuple(np.sort(rng.choice(np.arange(50) * 0.37, n, replace=False)).tolist())
        fp = tuple((rng.normal(size=n) * 30.0).tolist())
        for x in (float(rng.uniform(-5.0, 25.0)), *xp, xp[0] - 1e-12, xp[-1] + 1e-12):
            assert interp_one(x, xp, fp) == float(np.interp(x, xp, fp))
