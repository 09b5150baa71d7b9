"""The emulated flight controller's pure core: parameters, modes, overrides, mixer, outputs.

Expected PWM figures come from ArduPilot's own Rover SITL (motorboat-skid, RC and SERVO
ranges 1000..2000 as in its default params), see /work/shared/ARDUPILOT.md.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from sitl.boat_model import BoatParams, BoatState, boat_step
from sitl.fc import (
    ARM_FORCE_MAGIC,
    FcConfig,
    FcError,
    FlightController,
    GpsFix,
    MavResult,
    MissionItem,
    Mode,
    skid_steer_mix,
)
from sitl.fc_params import (
    MAV_PARAM_TYPE_INT8,
    MAV_PARAM_TYPE_INT16,
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamError,
    ParamFileError,
    ParamStore,
    UnknownParamError,
)

REPO = Path(__file__).resolve().parents[2]
BOAT_PARM = REPO / "params" / "ardupilot" / "pass-mk1.parm"
GCS = 255
NO_CHANGE = [65535] * 8 + [0] * 10
HOME_LAT, HOME_LON = 35.1330, 129.1060
DT = 0.02


def overrides(**channels: int) -> list[int]:
    """An 18-value RC_CHANNELS_OVERRIDE payload; ``ch3=1800`` sets channel 3."""
    values = list(NO_CHANGE)
    for key, value in channels.items():
        values[int(key[2:]) - 1] = value
    return values


class Clock:
    """Simulated time for a controller: step it in fixed increments."""

    def __init__(self, fc: FlightController, t_s: float = 0.0) -> None:
        self.fc = fc
        self.t_s = t_s

    def run(self, duration_s: float) -> None:
        for _ in range(round(duration_s / DT)):
            self.t_s += DT
            self.fc.step(self.t_s)


def boat_fc(extra: dict[str, float] | None = None) -> FlightController:
    params = ParamStore()
    params.load_parm(BOAT_PARM)
    if extra:
        params.apply(extra)
    return FlightController(params)


def ready(fc: FlightController, *, arm: bool = True) -> Clock:
    """Give the controller a GPS fix (home) and optionally arm it."""
    clock = Clock(fc)
    fc.step(0.0)
    fc.update_gps(0.0, GpsFix(HOME_LAT, HOME_LON, 5.0, 0.0, 0.0))
    clock.run(0.1)
    if arm:
        assert fc.arm(clock.t_s)
    return clock


# ---------------------------------------------------------------- parameters
def test_defaults_names_and_types() -> None:
    p = ParamStore()
    assert p.get("SERVO1_FUNCTION") == 73
    assert p.get("SERVO3_FUNCTION") == 74
    assert p.get("MAV_GCS_SYSID") == 255
    assert p.get("MAV_SYSID") == 1
    assert p.get("FRAME_CLASS") == 2
    assert p.get("RC_OVERRIDE_TIME") == 3.0
    assert p.get("FS_ACTION") == 2
    assert p.get("FS_TIMEOUT") == 1.5
    assert p.get("FS_GCS_ENABLE") == 0
    assert_allclose(p.get("MOT_STR_THR_MIX"), 0.5)
    assert p.get("RC1_DZ") == 30 and p.get("RC2_DZ") == 0
    assert p.mav_type("FS_TIMEOUT") == MAV_PARAM_TYPE_REAL32
    assert p.mav_type("SERVO1_FUNCTION") == MAV_PARAM_TYPE_INT16
    assert p.mav_type("FS_ACTION") == MAV_PARAM_TYPE_INT8
    assert p.mav_type("ARMING_SKIPCHK") == MAV_PARAM_TYPE_INT32
    assert all(len(n) <= 16 for n in p.names)
    assert "SYSID_MYGCS" not in p.names  # aliases have no index of their own


def test_aliases_share_the_value() -> None:
    p = ParamStore()
    assert p.set("SYSID_MYGCS", 250) == 250
    assert p.get("MAV_GCS_SYSID") == 250
    p.set("MAV_GCS_SYSID", 254)
    assert p.get("SYSID_MYGCS") == 254
    assert p.canonical("sysid_thismav") == "MAV_SYSID"
    assert p.index_of("SYSID_MYGCS") == p.index_of("MAV_GCS_SYSID")


@pytest.mark.parametrize(("check", "skip"), [(1, 0), (0, -1), (8 | 16, ~(8 | 16))])
def test_arming_check_is_the_inverse_of_skipchk(check: int, skip: int) -> None:
    p = ParamStore()
    p.set("ARMING_CHECK", check)
    assert p.get("ARMING_SKIPCHK") == skip
    assert p.get("ARMING_CHECK") == check


@pytest.mark.parametrize(
    ("name", "value", "stored"),
    [("SERVO1_MIN", 1000.6, 1000), ("SERVO1_MIN", 999.995, 1000), ("FS_ACTION", 300, 127), ("SERVO1_TRIM", -3.5, -3)],
)
def test_integer_values_are_coerced_as_ardupilot(name: str, value: float, stored: float) -> None:
    p = ParamStore()
    assert p.set(name, value) == stored


def test_unknown_and_non_finite_values_raise() -> None:
    p = ParamStore()
    with pytest.raises(UnknownParamError, match="NOPE"):
        p.get("NOPE")
    with pytest.raises(ParamError, match="nan"):
        p.set("FS_TIMEOUT", math.nan)
    with pytest.raises(UnknownParamError):
        p.apply({"FS_TIMEOUT": 2.0, "NOPE": 1})
    assert p.get("FS_TIMEOUT") == 1.5  # nothing applied


def test_parm_round_trip(tmp_path: Path) -> None:
    p = ParamStore()
    p.apply({"WP_RADIUS": 2.5, "SERVO1_FUNCTION": 51, "MAV_GCS_SYSID": 200, "MOT_STR_THR_MIX": 0.75})
    path = tmp_path / "saved.parm"
    p.save_parm(path)
    q = ParamStore()
    assert q.load_parm(path).applied == p.count
    assert q.as_dict() == p.as_dict()


def test_parm_formats_comments_commas_and_aliases() -> None:
    p = ParamStore()
    n = p.load_parm_text("# boat\nWP_RADIUS,3.5\n\nSYSID_MYGCS 250   # old name\nFS_ACTION\t1\n", "x.parm")
    assert n.applied == 3 and n.skipped == ()
    assert (p.get("WP_RADIUS"), p.get("MAV_GCS_SYSID"), p.get("FS_ACTION")) == (3.5, 250, 1)


@pytest.mark.parametrize(
    ("text", "line", "reason"),
    [
        ("WP_RADIUS 3\nNOT_A_PARAM x\n", 2, "bad value 'x' for NOT_A_PARAM"),
        ("WP_RADIUS 3\nSIM_TIDE_0.5\n", 2, "expected 'NAME VALUE', got 'SIM_TIDE_0.5'"),
        ("WP_RADIUS 3\nSIM-TIDE 0.5\n", 2, "bad parameter name 'SIM-TIDE'"),
        ("WP_RADIUS 3\nA_NAME_OF_17_CHRS 0.5\n", 2, "bad parameter name"),
        ("WP_RADIUS 3\n# c\nFS_ACTION two\n", 3, "bad value 'two'"),
        ("WP_RADIUS\n", 1, "expected 'NAME VALUE'"),
        ("FS_ACTION 1000\n", 1, "out of range"),
        ("FS_TIMEOUT inf\n", 1, "bad value"),
    ],
)
def test_bad_parm_line_names_file_and_line_and_applies_nothing(tmp_path: Path, text: str, line: int, reason: str) -> None:
    path = tmp_path / "bad.parm"
    path.write_text(text)
    p = ParamStore()
    with pytest.raises(ParamFileError) as info:
        p.load_parm(path)
    assert info.value.line_no == line
    assert info.value.path == str(path)
    assert reason in str(info.value)
    assert p.get("WP_RADIUS") == 2.0


def test_shipped_boat_parm_loads() -> None:
    p = ParamStore()
    assert p.load_parm(BOAT_PARM, strict=True).applied > 10
    assert (p.get("SERVO1_FUNCTION"), p.get("SERVO3_FUNCTION")) == (73, 74)
    assert (p.get("RC3_MIN"), p.get("RC3_MAX"), p.get("SERVO3_MIN"), p.get("SERVO3_MAX")) == (1000, 2000, 1000, 2000)


# ---------------------------------------------------------------- modes and arming
def test_boots_initialising_then_manual_when_home_is_set() -> None:
    fc = boat_fc()
    fc.step(0.0)
    assert fc.mode == Mode.INITIALISING and fc.home is None
    fc.update_gps(1.0, GpsFix(HOME_LAT, HOME_LON, 5.0, 0.0, 0.0, fix_type=1))
    fc.step(1.0)
    assert fc.mode == Mode.INITIALISING
    fc.update_gps(1.1, GpsFix(HOME_LAT, HOME_LON, 5.0, 0.0, 0.0))
    fc.step(1.1)
    assert fc.mode == Mode.MANUAL  # INITIAL_MODE 0
    assert fc.home is not None and fc.home.lat_deg == HOME_LAT
    assert any(s.text == "Home set" for s in fc.drain_statustexts())


def test_arming_refused_while_initialising_unless_forced_or_skipped() -> None:
    fc = boat_fc()
    fc.step(0.0)
    r = fc.command(0.0, 400, [1, 0, 0, 0, 0, 0, 0], GCS, 190)
    assert r.result == MavResult.FAILED and not fc.armed
    assert fc.drain_statustexts()[-1].text == "Arm: Mode not armable"
    r = fc.command(0.0, 400, [1, ARM_FORCE_MAGIC, 0, 0, 0, 0, 0], GCS, 190)
    assert r.result == MavResult.ACCEPTED and fc.armed
    assert fc.command(0.1, 400, [0, 0, 0, 0, 0, 0, 0], GCS, 190).result == MavResult.ACCEPTED
    assert not fc.armed
    fc.params.set("ARMING_SKIPCHK", -1)
    assert fc.arm(0.2) and fc.armed


def test_set_mode_rules() -> None:
    fc = boat_fc()
    clock = ready(fc, arm=False)
    assert fc.command(clock.t_s, 176, [1, 4, 0, 0, 0, 0, 0], GCS, 190).result == MavResult.ACCEPTED
    assert fc.mode == Mode.HOLD
    assert not fc.set_mode(clock.t_s, Mode.AUTO)  # no mission
    assert not fc.set_mode(clock.t_s, Mode.LOITER)  # not emulated
    assert not fc.set_mode(clock.t_s, 2)  # not a Rover mode
    assert fc.set_mode(clock.t_s, Mode.GUIDED) and fc.mode == Mode.GUIDED
    assert fc.command(clock.t_s, 176, [0, 0, 0, 0, 0, 0, 0], GCS, 190).result == MavResult.FAILED
    assert fc.command(clock.t_s, 12345, [0] * 7, GCS, 190).result == MavResult.UNSUPPORTED
    assert fc.base_mode & 1
    fc.arm(clock.t_s)
    assert fc.base_mode & 128


# ---------------------------------------------------------------- mixer and overrides
def test_throttle_override_drives_both_thrusters_as_ardupilot() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=1800))
    clock.run(0.9)  # MOT_SLEWRATE 100 %/s: 57 % is reached after 0.57 s (inside RC_OVERRIDE_TIME, 1 s)
    assert fc.servo_pwm[0] == 1785 and fc.servo_pwm[2] == 1785
    assert_allclose(fc.thrust_pct(), (57.0, 57.0))


def test_steering_override_pivots_clockwise_as_ardupilot() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1800))
    clock.run(0.1)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1787, 1213)
    port, stbd = fc.thrust_pct()
    assert port > 0 > stbd  # more port thrust: clockwise


def test_steering_reverses_when_backing_up() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1800, ch3=1200))
    clock.run(0.9)
    left, right = fc.servo_pwm[0], fc.servo_pwm[2]
    # stick right while backing: steering is reversed, the port thruster backs hardest
    assert (left, right) == (1000, 1501)


def test_two_paddles_steer_type_maps_ch1_ch3_to_left_right() -> None:
    fc = boat_fc({"PILOT_STEER_TYPE": 1})
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1800, ch3=1500))
    clock.run(0.9)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1787, 1500)


@pytest.mark.parametrize(
    ("steer", "thr", "mix", "asym", "expected"),
    [
        (0.0, 0.57, 0.5, 1.0, (0.57, 0.57)),
        (0.5, 0.0, 0.5, 1.0, (0.5, -0.5)),
        (1.0, 1.0, 0.5, 1.0, (1.0, 0.0)),  # fair share at saturation
        (1.0, 1.0, 1.0, 1.0, (1.0, -1.0)),  # steering first
        (1.0, 1.0, 0.2, 1.0, (1.0, 0.6)),  # throttle first
        (0.0, -1.0, 0.5, 2.0, (-1.0, -1.0)),  # astern limited to -1/asym, scaled back up
        (0.3, -0.2, 0.5, 1.0, (0.1, -0.5)),
    ],
)
def test_skid_steer_mixer(steer: float, thr: float, mix: float, asym: float, expected: tuple[float, float]) -> None:
    assert_allclose(skid_steer_mix(steer, thr, mix, asym), expected, atol=1e-9)


def test_overrides_from_another_sysid_are_ignored() -> None:
    fc = boat_fc()
    clock = ready(fc)
    assert not fc.handle_rc_override(clock.t_s, 1, overrides(ch3=1800))
    clock.run(1.0)
    assert fc.servo_pwm[0] == 1500 and fc.servo_pwm[2] == 1500
    fc.params.set("SYSID_MYGCS", 1)  # now the companion's sysid is the GCS
    assert fc.handle_rc_override(clock.t_s, 1, overrides(ch3=1800))
    clock.run(0.9)
    assert fc.servo_pwm[0] == 1785


def test_zero_releases_and_65535_leaves_alone() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1600, ch3=1800))
    clock.run(0.5)
    fc.handle_rc_override(clock.t_s, GCS, overrides())  # all 65535: nothing changes
    assert fc.radio_in(3) == 1800
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=0))
    clock.run(0.4)  # ch1's override is 0.9 s old: within RC_OVERRIDE_TIME (1 s)
    assert fc.radio_in(3) == 1500 and fc.radio_in(1) == 1600


def test_channels_9_to_18_use_65534_to_release() -> None:
    fc = boat_fc({"SERVO9_FUNCTION": 59})  # RCIN9 passthrough makes ch9 visible
    clock = ready(fc)
    clock.run(1.0)  # output map refresh
    values = overrides()
    values[8] = 1700
    fc.handle_rc_override(clock.t_s, GCS, values)
    clock.run(0.1)
    assert fc.servo_pwm[8] == 1700
    values[8] = 0  # ignored on ch9..18
    fc.handle_rc_override(clock.t_s, GCS, values)
    clock.run(0.1)
    assert fc.servo_pwm[8] == 1700
    values[8] = 65534
    fc.handle_rc_override(clock.t_s, GCS, values)
    clock.run(0.1)
    assert fc.servo_pwm[8] == 1500


@pytest.mark.parametrize("timeout_s", [None, 3.0])  # the boat's file (1 s), ArduPilot's default
def test_overrides_time_out_after_rc_override_time(timeout_s: float | None) -> None:
    fc = boat_fc(None if timeout_s is None else {"RC_OVERRIDE_TIME": timeout_s})
    expected_s = float(fc.params.get("RC_OVERRIDE_TIME"))
    assert expected_s == (1.0 if timeout_s is None else timeout_s)
    clock = ready(fc)
    t_last = clock.t_s
    fc.handle_rc_override(t_last, GCS, overrides(ch3=1800))
    clock.run(0.6)
    assert fc.servo_pwm[0] == 1785  # driven: the throttle reached 57 %
    back_at = None
    while clock.t_s < t_last + 6.0:
        clock.run(DT)
        if back_at is None and fc.servo_pwm[0] == 1500:
            back_at = clock.t_s - t_last
    assert back_at is not None
    # the timeout, then the throttle slews down from 57 % at 100 %/s (ArduPilot at 3 s: ~3.4 s seen)
    assert expected_s <= back_at <= expected_s + 0.7
    assert fc.servo_pwm[2] == 1500


def test_override_time_minus_one_never_times_out_and_zero_disables() -> None:
    fc = boat_fc({"RC_OVERRIDE_TIME": -1})
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=1800))
    clock.run(30.0)
    assert fc.servo_pwm[0] == 1785
    fc.params.set("RC_OVERRIDE_TIME", 0)
    clock.run(1.0)
    assert fc.servo_pwm[0] == 1500


def test_rc_options_bit1_ignores_overrides() -> None:
    fc = boat_fc({"RC_OPTIONS": 2})
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=1800))
    clock.run(1.0)
    assert fc.servo_pwm[0] == 1500


def test_hold_keeps_thrusters_neutral_whatever_the_overrides() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1700, ch3=1800))
    clock.run(1.0)
    assert fc.servo_pwm[0] != 1500
    assert fc.set_mode(clock.t_s, Mode.HOLD)
    clock.run(1.0)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1500, 1500)
    assert fc.thrust_pct() == (0.0, 0.0)


def test_disarmed_outputs_trim_and_safe_disarm_outputs_nothing() -> None:
    fc = boat_fc()
    clock = ready(fc, arm=False)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=1800))
    clock.run(1.0)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1500, 1500)
    fc.params.set("MOT_SAFE_DISARM", 1)
    clock.run(0.1)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (0, 0)
    assert fc.thrust_pct() == (0.0, 0.0)


@pytest.mark.parametrize("mode", [Mode.AUTO, Mode.GUIDED])
def test_pilot_overrides_do_not_steer_in_auto_and_guided(mode: Mode) -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.mission_truncate(2)
    fc.mission_store_item(MissionItem(seq=1, x=round(HOME_LAT * 1e7), y=round(HOME_LON * 1e7)))
    assert fc.set_mode(clock.t_s, mode)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1900, ch3=1900))
    clock.run(1.0)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1500, 1500)  # at the target already: stopped


# ---------------------------------------------------------------- passthrough and DO_SET_SERVO
def test_rcin_passthrough_follows_override_and_bypasses_mixer() -> None:
    fc = boat_fc({"SERVO1_FUNCTION": 51, "SERVO3_FUNCTION": 53})
    clock = ready(fc, arm=False)  # passthrough ignores arming, as in ArduPilot
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1650, ch3=1400))
    clock.run(0.1)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1650, 1400)
    assert_allclose(fc.thrust_pct(), (30.0, -20.0))


def test_do_set_servo_fails_on_a_motor_output_with_statustext() -> None:
    fc = boat_fc()
    clock = ready(fc)
    r = fc.command(clock.t_s, 183, [1, 1700, 0, 0, 0, 0, 0], GCS, 190)
    assert r.result == MavResult.FAILED
    assert fc.drain_statustexts()[-1].text == "ServoRelayEvent: Channel 1 is already in use"


def test_do_set_servo_on_disabled_output_drives_one_thruster_without_timeout() -> None:
    fc = boat_fc({"SERVO1_FUNCTION": 0})
    clock = ready(fc)
    clock.run(1.0)
    assert fc.servo_pwm[0] == 0  # disabled output: no pulses
    assert fc.command(clock.t_s, 183, [1, 1700, 0, 0, 0, 0, 0], GCS, 190).result == MavResult.ACCEPTED
    clock.run(120.0)
    assert fc.servo_pwm[0] == 1700  # no timeout
    port, stbd = fc.thrust_pct()
    assert_allclose(port, 40.0)
    assert stbd == 0.0


def test_do_set_servo_on_passthrough_holds_until_rc_moves_past_dead_zone() -> None:
    fc = boat_fc({"SERVO1_FUNCTION": 51})
    clock = ready(fc)
    clock.run(1.0)
    assert fc.do_set_servo(clock.t_s, 1, 1700)
    clock.run(0.5)
    assert fc.servo_pwm[0] == 1700
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1520))  # within RC1_DZ 30
    clock.run(0.1)
    assert fc.servo_pwm[0] == 1700
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch1=1600))
    clock.run(0.1)
    assert fc.servo_pwm[0] == 1600


def test_function_change_takes_effect_at_the_next_second() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.params.set("SERVO1_FUNCTION", 0)
    assert fc.do_set_servo(clock.t_s, 1, 1700)  # accepted: the parameter says disabled
    clock.run(0.1)
    assert fc.servo_pwm[0] == 1500  # ...but the mixer still owns the output and writes over it
    clock.run(1.0)
    assert fc.servo_pwm[0] == 0
    assert fc.do_set_servo(clock.t_s, 1, 1700)
    clock.run(0.1)
    assert fc.servo_pwm[0] == 1700


def test_reversed_output_and_thrust_pct() -> None:
    fc = boat_fc({"SERVO3_REVERSED": 1})
    clock = ready(fc)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=1800))
    clock.run(0.9)
    assert (fc.servo_pwm[0], fc.servo_pwm[2]) == (1785, 1215)
    assert_allclose(fc.thrust_pct(), (57.0, 57.0))


def test_thrust_pct_follows_configured_esc_wiring() -> None:
    params = ParamStore()
    params.load_parm(BOAT_PARM)
    params.apply({"SERVO2_FUNCTION": 73, "SERVO1_FUNCTION": 0})
    fc = FlightController(params, FcConfig(port_esc_output=2, stbd_esc_output=3))
    clock = ready(fc)
    clock.run(1.0)
    fc.handle_rc_override(clock.t_s, GCS, overrides(ch3=1800))
    clock.run(1.0)
    assert fc.servo_pwm[1] > 1500
    assert fc.thrust_pct()[0] > 0


# ---------------------------------------------------------------- failsafe
def test_gcs_failsafe_holds_after_lost_heartbeats() -> None:
    fc = boat_fc({"FS_GCS_ENABLE": 1})
    clock = ready(fc)
    for _ in range(5):
        clock.run(1.0)
        fc.handle_heartbeat(clock.t_s, GCS, 190)
    fc.handle_heartbeat(clock.t_s, 1, 191)  # the companion's heartbeat does not count
    fc.handle_rc_override(clock.t_s, 7, overrides(ch3=1800))  # nor do others' overrides
    clock.run(6.4)  # FS_GCS_TIMEOUT 5 s + FS_TIMEOUT 1.5 s not yet over
    assert fc.mode == Mode.MANUAL
    clock.run(0.2)
    assert fc.mode == Mode.HOLD and fc.failsafe_active
    assert "GCS Failsafe" in [s.text for s in fc.drain_statustexts()]
    fc.handle_heartbeat(clock.t_s, GCS, 190)
    clock.run(0.2)
    assert not fc.failsafe_active


SERVO_MODE = {"SERVO1_FUNCTION": 0, "SERVO3_FUNCTION": 1}  # outputs DO_SET_SERVO may drive


def _servo_fc(extra: dict[str, float]) -> tuple[FlightController, Clock]:
    """Servo mode, the GCS failsafe watching the companion's sysid (1), outputs driven ahead."""
    fc = boat_fc({**SERVO_MODE, "FS_GCS_ENABLE": 1, "MAV_GCS_SYSID": 1, "FS_GCS_TIMEOUT": 2, "FS_TIMEOUT": 1, **extra})
    clock = ready(fc)
    clock.run(1.0)  # the new output functions take effect at the next whole second
    fc.handle_heartbeat(clock.t_s, 1, 191)
    assert fc.do_set_servo(clock.t_s, 1, 1800) and fc.do_set_servo(clock.t_s, 3, 1700)
    clock.run(0.1)
    assert fc.servo_pwm[0] == 1800 and fc.servo_pwm[2] == 1700
    return fc, clock


def test_gcs_failsafe_hold_leaves_do_set_servo_outputs_driven() -> None:
    """Hold stops the motors, not outputs set by DO_SET_SERVO (AP_ServoRelayEvents: no timeout)."""
    fc, clock = _servo_fc({"FS_ACTION": 2})
    clock.run(3.2)  # FS_GCS_TIMEOUT 2 s + FS_TIMEOUT 1 s since the companion's last heartbeat
    assert fc.mode == Mode.HOLD and fc.failsafe_active
    assert fc.servo_pwm[0] == 1800 and fc.servo_pwm[2] == 1700
    assert fc.thrust_pct()[0] == pytest.approx(60.0)  # (1800 - 1500) / (SERVO1_MAX 2000 - 1500)


def test_gcs_failsafe_terminate_with_safety_on_disarm_stops_the_pulses() -> None:
    fc, clock = _servo_fc({"FS_ACTION": 5, "BRD_SAFETYOPTION": 3 | 8})
    fc.drain_statustexts()
    clock.run(2.9)  # 2 s + 1 s not yet over
    assert fc.armed and fc.servo_pwm[0] == 1800
    clock.run(0.2)
    texts = [t.text for t in fc.drain_statustexts()]
    assert texts[:2] == ["GCS Failsafe", "Throttle disarmed"]
    assert not fc.armed and fc.safety_on
    assert fc.servo_pwm[0] == 0 and fc.servo_pwm[2] == 0 and fc.thrust_pct() == (0.0, 0.0)
    # re-arming waits for the safety switch; switching it off gives back the old PWM
    fc.handle_heartbeat(clock.t_s, 1, 191)
    clock.run(0.2)
    assert not fc.arm(clock.t_s)
    assert "PreArm: Hardware safety switch" in [t.text for t in fc.drain_statustexts()]
    dangerous = [1.0] + [0.0] * 6  # SAFETY_SWITCH_STATE_DANGEROUS: safety off
    assert fc.command(clock.t_s, 5300, dangerous, GCS, 190).result == MavResult.ACCEPTED
    assert not fc.safety_on and fc.arm(clock.t_s)
    assert fc.servo_pwm[0] == 1800  # a DO_SET_SERVO value survives: the companion sets neutral first
    assert fc.command(clock.t_s, 5300, [2.0] + [0.0] * 6, GCS, 190).result == MavResult.DENIED


def test_terminate_without_the_safety_option_leaves_the_outputs() -> None:
    """BRD_SAFETYOPTION 3 (ArduPilot's default): a disarm alone does not stop DO_SET_SERVO outputs."""
    fc, clock = _servo_fc({"FS_ACTION": 5})
    clock.run(3.2)
    assert not fc.armed and not fc.safety_on
    assert fc.servo_pwm[0] == 1800 and fc.servo_pwm[2] == 1700


def test_the_safety_mask_keeps_its_outputs_pulsing() -> None:
    fc, clock = _servo_fc({"FS_ACTION": 5, "BRD_SAFETYOPTION": 8, "BRD_SAFETY_MASK": 1 << 2})
    clock.run(3.2)
    assert fc.safety_on and fc.servo_pwm[0] == 0 and fc.servo_pwm[2] == 1700


def test_no_gcs_failsafe_when_disabled_or_never_seen() -> None:
    fc = boat_fc({"FS_GCS_ENABLE": 1})
    clock = ready(fc)
    clock.run(20.0)
    assert fc.mode == Mode.MANUAL
    fc.params.set("FS_GCS_ENABLE", 0)
    fc.handle_heartbeat(clock.t_s, GCS, 190)
    clock.run(20.0)
    assert fc.mode == Mode.MANUAL


# ---------------------------------------------------------------- mission
def _wp(seq: int, north_m: float, east_m: float) -> MissionItem:
    lat = HOME_LAT + math.degrees(north_m / 6378100.0)
    lon = HOME_LON + math.degrees(east_m / (6378100.0 * math.cos(math.radians(HOME_LAT))))
    return MissionItem(seq=seq, x=round(lat * 1e7), y=round(lon * 1e7), param2=2.0)


def test_mission_store_item_zero_is_home() -> None:
    fc = boat_fc()
    ready(fc, arm=False)
    fc.mission_truncate(4)
    for seq in range(4):
        assert fc.mission_store_item(_wp(seq, 10.0 * seq, 0.0))
    assert not fc.mission_store_item(_wp(6, 0, 0))  # gap
    assert len(fc.mission) == 4
    home = fc.mission_item(0)
    assert home is not None and home.x == round(HOME_LAT * 1e7)
    assert fc.mission_item(4) is None
    assert fc.mission_set_current(2) and fc.mission_current == 2
    assert not fc.mission_set_current(9)
    fc.mission_truncate(2)
    assert len(fc.mission) == 2
    fc.mission_clear()
    assert len(fc.mission) == 1


def test_auto_follows_mission_on_its_own_estimate() -> None:
    """AUTO drives the boat model around two waypoints, fed only GPS and heading."""
    fc = boat_fc()
    clock = ready(fc)
    fc.mission_truncate(3)
    fc.mission_store_item(_wp(0, 0, 0))
    fc.mission_store_item(_wp(1, 15.0, 0.0))
    fc.mission_store_item(_wp(2, 15.0, 15.0))
    assert fc.set_mode(clock.t_s, Mode.AUTO)
    boat, bp = BoatState(), BoatParams()
    reached = []
    for _ in range(round(90.0 / DT)):
        clock.t_s += DT
        port, stbd = fc.thrust_pct()
        boat = boat_step(boat, port, stbd, bp, DT)
        lat = HOME_LAT + math.degrees(boat.north_m / 6378100.0)
        lon = HOME_LON + math.degrees(boat.east_m / (6378100.0 * math.cos(math.radians(HOME_LAT))))
        fc.update_gps(clock.t_s, GpsFix(lat, lon, 5.0, abs(boat.surge_m_s), boat.heading_rad))
        fc.update_attitude(clock.t_s, boat.heading_rad, boat.yaw_rate_rad_s)
        fc.step(clock.t_s)
        reached += [s.text for s in fc.drain_statustexts() if s.text.startswith(("Reached", "Mission"))]
        if "Mission Complete" in reached:
            break
    assert [r.split(" dist")[0] for r in reached] == ["Reached waypoint #1", "Reached waypoint #2", "Mission Complete"]
    assert math.hypot(boat.north_m - 15.0, boat.east_m - 15.0) < 3.0
    clock.run(5.0)
    assert fc.mode == Mode.AUTO and fc.thrust_pct() == (0.0, 0.0)


# ---------------------------------------------------------------- input validation
def test_bad_inputs_raise() -> None:
    fc = boat_fc()
    fc.step(1.0)
    with pytest.raises(FcError, match="18"):
        fc.handle_rc_override(1.0, GCS, [1500] * 8)
    with pytest.raises(FcError, match="backwards"):
        fc.step(0.5)
    with pytest.raises(FcError, match="7 params"):
        fc.command(1.0, 400, [1], GCS, 190)
    with pytest.raises(FcError, match="port_esc_output"):
        FcConfig(port_esc_output=0)


# ---------------------------------------------------------------- mission id and state
def test_mission_id_is_a_crc_of_the_plan_and_changes_with_it() -> None:
    fc = boat_fc()
    ready(fc, arm=False)
    empty_id = fc.mission_id
    assert empty_id != 0 and fc.mission_state == 1  # MISSION_STATE_NO_MISSION
    plan = [_wp(1, 10.0, 0.0), _wp(2, 10.0, 10.0)]
    fc.mission_load(plan)
    loaded_id = fc.mission_id
    assert loaded_id not in (0, empty_id)
    assert [item.seq for item in fc.mission] == [0, 1, 2]
    assert fc.mission_state == 2  # NOT_STARTED
    # the same items uploaded one by one give the same id; home (item 0) is not part of it
    other = boat_fc()
    ready(other, arm=False)
    other.mission_truncate(3)
    for item in (_wp(0, 50.0, 50.0), *plan):
        assert other.mission_store_item(item)
    assert other.mission_id == loaded_id
    # any change of an item changes it
    other.mission_store_item(replace(plan[1], param2=3.0))
    assert other.mission_id not in (loaded_id, empty_id)
    fc.mission_set_current(2)  # the current item is not part of the plan
    assert fc.mission_id == loaded_id
    fc.mission_clear()
    assert fc.mission_id == empty_id and fc.mission_state == 1


def test_do_set_mission_current_sets_the_item_not_the_plan() -> None:
    """MAV_CMD_DO_SET_MISSION_CURRENT (224), as the companion sends it in MANUAL."""
    fc = boat_fc()
    ready(fc, arm=False)
    fc.mission_load([_wp(1, 10.0, 0.0), _wp(2, 10.0, 10.0), _wp(3, 0.0, 10.0)])
    plan_id = fc.mission_id
    assert fc.command(0.0, 224, [2, 0, 0, 0, 0, 0, 0], GCS, 191).result == MavResult.ACCEPTED
    assert fc.mission_current == 2 and fc.mission_id == plan_id and len(fc.mission) == 4
    assert fc.command(0.0, 224, [7, 0, 0, 0, 0, 0, 0], GCS, 191).result == MavResult.FAILED  # no item 7
    assert fc.mission_current == 2


def test_mission_state_follows_auto() -> None:
    fc = boat_fc()
    clock = ready(fc)
    fc.mission_load([_wp(1, 0.5, 0.0)])  # half a metre ahead: reached at once
    assert fc.set_mode(clock.t_s, Mode.AUTO)
    assert (fc.mission_state, fc.mission_mode) == (3, 1)  # ACTIVE, in mission mode
    clock.run(0.1)
    assert fc.mission_state == 5  # COMPLETE
    assert fc.set_mode(clock.t_s, Mode.HOLD)
    assert (fc.mission_state, fc.mission_mode) == (5, 2)
    assert fc.set_mode(clock.t_s, Mode.AUTO)  # restarts the mission
    fc.mission_set_current(1)
    assert fc.set_mode(clock.t_s, Mode.MANUAL)
    assert fc.mission_state == 4  # PAUSED: started, left AUTO


def test_mission_load_checks_numbering_and_size() -> None:
    fc = FlightController(config=FcConfig(max_mission_items=3))
    with pytest.raises(FcError, match="seq 2; items must be numbered 1..N"):
        fc.mission_load([_wp(2, 0.0, 0.0)])
    with pytest.raises(FcError, match="3 mission items exceed max_mission_items = 3"):
        fc.mission_load([_wp(k, 0.0, 0.0) for k in (1, 2, 3)])
    assert len(fc.mission) == 1
