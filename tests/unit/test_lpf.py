"""The paper's low-pass filter (eq. 6-7) and speed estimate (eq. 12)."""
import math

import pytest

from companion.estimation.lpf import FilterInputError, GpsFilterParams, LpfState, PositionLpf, lpf_step, speed_from_fixes
from companion.param_schema import ParamError


def test_first_fix_initialises_then_alpha_weights():
    # α = 0.8: x̂1 = 10 (first fix); x̂2 = 0.8·10 + 0.2·20 = 12; x̂3 = 0.8·12 + 0.2·20 = 13.6
    f = PositionLpf(alpha=0.8)
    assert f.update(10.0, -5.0) == (10.0, -5.0)
    assert f.update(20.0, 5.0) == pytest.approx((12.0, -3.0))
    assert f.update(20.0, 5.0) == pytest.approx((13.6, -1.4))


def test_step_response_converges_geometrically():
    state = lpf_step(LpfState(), 0.0, 0.0, 0.8)
    for _ in range(10):
        state = lpf_step(state, 1.0, 1.0, 0.8)
    assert state.north_m == pytest.approx(1.0 - 0.8**10)


def test_alpha_zero_passes_fixes_through():
    state = lpf_step(lpf_step(LpfState(), 3.0, 4.0, 0.0), 7.0, 8.0, 0.0)
    assert (state.north_m, state.east_m) == (7.0, 8.0)


@pytest.mark.parametrize("alpha", [1.0, -0.1, 1.5])
def test_bad_alpha(alpha):
    with pytest.raises(FilterInputError, match="alpha"):
        PositionLpf(alpha)
    with pytest.raises(ParamError, match="GpsFilterParams.alpha"):
        GpsFilterParams(alpha=alpha)


def test_non_finite_fix_is_rejected_and_state_kept():
    f = PositionLpf()
    f.update(1.0, 1.0)
    with pytest.raises(FilterInputError):
        f.update(float("nan"), 1.0)
    assert f.state == LpfState(1.0, 1.0)


def test_speed_eq12():
    # 3-4-5 triangle in 0.1 s: 50 m/s; 0.15 m and 0.2 m in 0.1 s: 2.5 m/s
    assert speed_from_fixes(0.0, 0.0, 0.0, 3.0, 4.0, 0.1) == pytest.approx(50.0)
    assert speed_from_fixes(1.0, 2.0, 10.0, 1.15, 2.2, 10.1) == pytest.approx(2.5)


@pytest.mark.parametrize("t1", [0.0, -0.1])
def test_speed_needs_increasing_time(t1):
    with pytest.raises(FilterInputError, match="increase"):
        speed_from_fixes(0.0, 0.0, 0.0, 1.0, 1.0, t1)


def test_speed_of_stationary_boat_is_zero():
    assert speed_from_fixes(5.0, 5.0, 1.0, 5.0, 5.0, 1.1) == 0.0
    assert math.isfinite(speed_from_fixes(0, 0, 0, 1e-9, 0, 1e-3))
