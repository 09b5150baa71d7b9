"""Thrust percent to PWM for the three actuation methods, and engagement rules."""
import pytest

from companion.control.actuation import (
    ActuationParams,
    ActuationSettings,
    PwmChannel,
    actuation_command,
    neutral_command,
    pct_to_pwm,
    pwm_to_pct,
)
from companion.control.engagement import EngageInputs, EngageParams, engagement_event, evaluate_engagement
from companion.control.mixer import ThrustCommand
from companion.param_schema import ParamError


@pytest.mark.parametrize("pct, pwm", [(0.0, 1500), (100.0, 1900), (-100.0, 1100), (50.0, 1700), (-25.0, 1400), (150.0, 1900)])
def test_pct_to_pwm_linear_each_side(pct, pwm):
    assert pct_to_pwm(pct, PwmChannel(1)) == pwm


def test_asymmetric_trim_and_reverse():
    ch = PwmChannel(3, min_us=1000, trim_us=1400, max_us=2000)
    assert pct_to_pwm(50.0, ch) == 1700  # half of 600 above trim
    assert pct_to_pwm(-50.0, ch) == 1200  # half of 400 below
    assert pct_to_pwm(50.0, PwmChannel(3, reversed=True)) == 1300
    assert pwm_to_pct(1300, PwmChannel(3, reversed=True)) == pytest.approx(50.0)


def test_dead_zone_is_jumped():
    # ArduPilot reads (pwm - trim - dz) / (max - trim - dz): 1% must come out as 1%, not vanish.
    ch = PwmChannel(3, dead_zone_us=30)
    assert pct_to_pwm(1.0, ch) == 1534  # 1500 + 30 + 0.01·370 = 1533.7
    assert pct_to_pwm(-10.0, ch) == 1433  # 1500 - 30 - 0.1·370
    assert pct_to_pwm(100.0, ch) == 1900 and pct_to_pwm(0.0, ch) == 1500
    assert pwm_to_pct(1520, ch) == 0.0
    assert pwm_to_pct(pct_to_pwm(37.0, ch), ch) == pytest.approx(37.0, abs=0.2)


def test_rc_mixed_steering_and_throttle():
    cmd = actuation_command(ThrustCommand(60.0, 40.0), ActuationParams())
    # throttle (60+40)/2 = 50 % -> 1700 on ch3; steering (60-40)/2 = 10 % -> 1540 on ch1 (clockwise)
    assert cmd.pwm_us == {1: 1540, 3: 1700}
    pivot = actuation_command(ThrustCommand(-20.0, 20.0), ActuationParams())
    assert pivot.pwm_us == {1: 1420, 3: 1500}


def test_rc_mixed_reverses_steering_astern_like_ardurover():
    # port -60, stbd -40: throttle -50, difference -10; ArduRover flips steering when
    # backing up, so +10 % is sent to get left = -60, right = -40 out of its mixer.
    cmd = actuation_command(ThrustCommand(-60.0, -40.0), ActuationParams())
    assert cmd.pwm_us == {1: 1540, 3: 1300}


def test_rc_direct_and_servo_address_the_thrusters():
    for method in ("rc-direct", "servo"):
        cmd = actuation_command(ThrustCommand(60.0, -40.0), ActuationParams(method=method))
        assert cmd.method == method and cmd.pwm_us == {1: 1740, 3: 1340}
    assert neutral_command(ActuationParams(method="servo")).pwm_us == {1: 1500, 3: 1500}


def test_bad_actuation_params():
    with pytest.raises(ParamError, match="method"):
        ActuationParams(method="guided")
    with pytest.raises(ParamError, match="share"):
        ActuationParams(method="servo", port=PwmChannel(1), stbd=PwmChannel(1))
    with pytest.raises(ParamError, match="min < trim < max"):
        PwmChannel(1, min_us=1600)
    with pytest.raises(ParamError, match="resend"):
        ActuationParams(resend_hz=1.0)
    with pytest.raises(ParamError, match="ActuationSettings.pwm_trim_us: need min < trim < max"):
        ActuationSettings(pwm_trim_us=2000)


def test_settings_build_params():
    p = ActuationSettings(method="rc-direct", port_channel=5, stbd_channel=6, port_reversed=True).params
    assert (p.method, p.port.channel, p.stbd.channel, p.port.reversed) == ("rc-direct", 5, 6, True)


MANUAL, HOLD, AUTO = 0, 4, 10


@pytest.mark.parametrize(
    "inputs, engaged, reason",
    [
        (EngageInputs(True, True, MANUAL), True, "armed in MANUAL"),
        (EngageInputs(True, False, MANUAL), False, "disarmed"),
        (EngageInputs(True, True, HOLD), False, "in HOLD, engage in MANUAL"),
        (EngageInputs(False, True, MANUAL), False, "flight controller link lost"),
        (EngageInputs(True, None, None), False, "waiting for the flight controller's heartbeat"),
    ],
)
def test_engagement_rules(inputs, engaged, reason):
    e = evaluate_engagement(inputs, EngageParams())
    assert (e.engaged, e.reason) == (engaged, reason)


def test_engage_switch():
    params = EngageParams(mode="MANUAL", rc_channel=7, rc_threshold_us=1700)
    assert evaluate_engagement(EngageInputs(True, True, AUTO, 1900), params).engaged
    assert not evaluate_engagement(EngageInputs(True, True, AUTO, 1100), params).engaged
    assert not evaluate_engagement(EngageInputs(True, False, AUTO, 1900), params).engaged  # never disarmed
    with pytest.raises(ValueError):
        EngageParams(mode="SAIL")


def test_engagement_events():
    on = evaluate_engagement(EngageInputs(True, True, MANUAL), EngageParams())
    off = evaluate_engagement(EngageInputs(True, True, HOLD), EngageParams())
    assert engagement_event(None, on) == "Companion engaged: armed in MANUAL"
    assert engagement_event(on, on) is None
    assert engagement_event(on, off) == "Companion released: in HOLD, engage in MANUAL"
    lost = evaluate_engagement(EngageInputs(False, True, HOLD), EngageParams())
    assert engagement_event(off, lost) == "Companion standby: flight controller link lost"
