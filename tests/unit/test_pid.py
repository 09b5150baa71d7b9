"""Heading PID (eq. 1-2, Table 2) with the numbers worked out by hand."""
import pytest

from companion.control.pid import HeadingGains, PidInputError, PidState, heading_pid_step
from companion.param_schema import ParamError

PAPER = HeadingGains()  # kp 0.45, ki 0.01, kd 0.2 (Table 2)
PAPER_FORM = HeadingGains(derivative_on_measurement=False)


def test_table2_defaults():
    assert (PAPER.kp_pct_per_deg, PAPER.ki_pct_per_deg_s, PAPER.kd_pct_s_per_deg) == (0.45, 0.01, 0.2)


def test_first_step_is_proportional_only():
    _, out = heading_pid_step(PidState(), 90.0, 0.0, 0.0, PAPER)
    assert out.error_deg == 90.0
    assert out.output_pct == pytest.approx(0.45 * 90.0)  # 40.5
    assert (out.i_pct, out.d_pct) == (0.0, 0.0)


def test_second_step_by_hand():
    state, _ = heading_pid_step(PidState(), 90.0, 0.0, 0.0, PAPER)
    state, out = heading_pid_step(state, 90.0, 2.0, 0.1, PAPER)
    # e = 88: P = 39.6; I = 0.01·(88·0.1) = 0.088; D = -0.2·(2-0)/0.1 = -4.0
    assert out.p_pct == pytest.approx(39.6)
    assert out.i_pct == pytest.approx(0.088)
    assert out.d_pct == pytest.approx(-4.0)
    assert out.output_pct == pytest.approx(35.688)


def test_paper_form_derivative_of_error():
    state, _ = heading_pid_step(PidState(), 90.0, 0.0, 0.0, PAPER_FORM)
    _, out = heading_pid_step(state, 90.0, 2.0, 0.1, PAPER_FORM)
    assert out.d_pct == pytest.approx(0.2 * (88.0 - 90.0) / 0.1)  # -4.0 as well while ψd is constant


def test_error_wraps_350_from_10_is_minus_20():
    _, out = heading_pid_step(PidState(), 350.0, 10.0, 0.0, PAPER)
    assert out.error_deg == pytest.approx(-20.0)
    assert out.output_pct == pytest.approx(-9.0)
    _, out = heading_pid_step(PidState(), 10.0, 350.0, 0.0, PAPER)
    assert out.error_deg == pytest.approx(20.0)


def test_no_derivative_kick_when_target_jumps():
    state, _ = heading_pid_step(PidState(), 0.0, 0.0, 0.0, PAPER)
    _, out = heading_pid_step(state, 90.0, 0.0, 0.1, PAPER)
    assert out.d_pct == 0.0
    state, _ = heading_pid_step(PidState(), 0.0, 0.0, 0.0, PAPER_FORM)
    _, out = heading_pid_step(state, 90.0, 0.0, 0.1, PAPER_FORM)
    assert out.d_pct == pytest.approx(0.2 * 90.0 / 0.1)  # the paper's form kicks: 180 %


def test_derivative_across_north_is_wrapped():
    state, _ = heading_pid_step(PidState(), 0.0, 359.0, 0.0, PAPER)
    _, out = heading_pid_step(state, 0.0, 1.0, 0.1, PAPER)
    assert out.d_pct == pytest.approx(-0.2 * 2.0 / 0.1)  # +2° in 0.1 s, not -358°


def test_measured_yaw_rate_is_used_when_given():
    _, out = heading_pid_step(PidState(), 90.0, 0.0, 0.0, PAPER, yaw_rate_deg_s=30.0)
    assert out.d_pct == pytest.approx(-6.0)


def test_output_limit():
    gains = HeadingGains(kp_pct_per_deg=2.0, output_limit_pct=50.0)
    _, out = heading_pid_step(PidState(), 90.0, 0.0, 0.0, gains)
    assert out.output_pct == 50.0 and out.saturated
    _, out = heading_pid_step(PidState(), -90.0, 0.0, 0.0, gains)
    assert out.output_pct == -50.0


def test_integral_clamped_by_its_limit():
    gains = HeadingGains(kp_pct_per_deg=0.0, kd_pct_s_per_deg=0.0, ki_pct_per_deg_s=0.01, integral_limit_pct=5.0)
    state = PidState()
    for k in range(200):  # e = 10° for 20 s would integrate to 200 deg·s (2 %) ... then more
        state, out = heading_pid_step(state, 100.0, 0.0, k * 1.0, gains)
    assert out.i_pct == pytest.approx(5.0)  # 10°·199 s·0.01 = 19.9 % without the clamp


def test_no_windup_while_saturated():
    gains = HeadingGains(kp_pct_per_deg=2.0, ki_pct_per_deg_s=0.1, kd_pct_s_per_deg=0.0, output_limit_pct=50.0, integral_limit_pct=100.0)
    state = PidState()
    for k in range(100):
        state, out = heading_pid_step(state, 90.0, 0.0, k * 0.1, gains)
    assert out.saturated
    assert state.integral_deg_s == 0.0  # frozen: P alone already saturates


def test_same_timestamp_adds_no_integral():
    state, _ = heading_pid_step(PidState(), 10.0, 0.0, 1.0, PAPER)
    state2, out = heading_pid_step(state, 10.0, 0.0, 1.0, PAPER)
    assert state2.integral_deg_s == 0.0 and out.d_pct == 0.0


def test_bad_inputs():
    with pytest.raises(PidInputError, match="backwards"):
        state, _ = heading_pid_step(PidState(), 10.0, 0.0, 1.0, PAPER)
        heading_pid_step(state, 10.0, 0.0, 0.5, PAPER)
    with pytest.raises(PidInputError, match="heading_deg"):
        heading_pid_step(PidState(), 10.0, float("nan"), 0.0, PAPER)
    with pytest.raises(ParamError, match="kp"):
        HeadingGains(kp_pct_per_deg=-1.0)
