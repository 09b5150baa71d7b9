"""From thrust percent per side to what the flight controller takes.

Three ways to drive an ArduPilot Rover boat (``actuation.method`` in params):

- ``rc-mixed``: RC_CHANNELS_OVERRIDE of steering (ch1) and throttle (ch3), for ArduRover's
  own skid-steer mixer in MANUAL.  That mixer makes ``left = throttle + steering`` and
  ``right = throttle - steering``, so we send ``throttle = (port + stbd) / 2`` and
  ``steering = (port - stbd) / 2``.  ArduRover reverses steering when backing up (its
  default PILOT_STEER_TYPE), so with negative throttle the steering sign is flipped to
  keep the same turn.
- ``rc-direct``: RC overrides of the two thruster channels, for outputs set to RC
  passthrough (SERVO1_FUNCTION = 51 RCIN1, SERVO3_FUNCTION = 53 RCIN3).
- ``servo``: MAV_CMD_DO_SET_SERVO per thruster output (outputs whose function is 0, 1 or
  RCINn).  Such a value never times out on the flight controller.

Thrust percent maps to PWM linearly on each side of the trim, through per-channel
``min_us``/``trim_us``/``max_us`` and ``reversed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from companion.control.mixer import ThrustCommand
from companion.param_schema import ParamError, ParamSet, param, section

METHODS = ("rc-mixed", "rc-direct", "servo")


class ActuationError(ValueError):
    """A non-finite thrust to actuate (bad PWM limits, channels or method raise ParamError)."""


@dataclass(frozen=True, slots=True)
class PwmChannel(ParamSet):
    """One PWM input or output of the flight controller, as the companion drives it."""

    channel: int = param(1, lo=1, hi=16, doc="RC input or servo output number")
    min_us: int = param(1100, lo=800, hi=2200, unit="us", doc="PWM at -100 %")
    trim_us: int = param(1500, lo=800, hi=2200, unit="us", doc="PWM at 0 %")
    max_us: int = param(1900, lo=800, hi=2200, unit="us", doc="PWM at 100 %")
    reversed: bool = param(False, doc="the channel pushes the other way")
    dead_zone_us: int = param(0, lo=0, hi=1400, unit="us", doc="the flight controller's RCn_DZ for this input (rc-mixed)")

    def _check(self) -> None:
        if not self.min_us < self.trim_us < self.max_us:
            self._refuse("trim_us", f"need min < trim < max, got {self.min_us}, {self.trim_us}, {self.max_us} us")
        if not self.dead_zone_us < min(self.max_us - self.trim_us, self.trim_us - self.min_us):
            self._refuse("dead_zone_us", f"dead zone {self.dead_zone_us} us does not fit inside {self.min_us}..{self.max_us}")


@dataclass(frozen=True, slots=True)
class ActuationParams(ParamSet):
    """What :func:`actuation_command` needs: the method and its channels (built from :class:`ActuationSettings`)."""

    method: str = param("rc-mixed", choices=METHODS, doc="how thrust reaches the flight controller")
    # rc-mixed: steering and throttle inputs of ArduRover
    steering: PwmChannel = section(PwmChannel(1))
    throttle: PwmChannel = section(PwmChannel(3))
    # rc-direct and servo: the thruster outputs (or their passthrough RC channels)
    port: PwmChannel = section(PwmChannel(1))
    stbd: PwmChannel = section(PwmChannel(3))
    resend_hz: float = param(10.0, lo=5.0, hi=50.0, unit="Hz", doc="overrides are resent at this rate even when unchanged")

    def _check(self) -> None:
        if self.port.channel == self.stbd.channel:
            self._refuse("stbd", f"port and starboard share channel {self.port.channel}")
        if self.steering.channel == self.throttle.channel:
            self._refuse("throttle", f"steering and throttle share channel {self.steering.channel}")


@dataclass(frozen=True, slots=True)
class ActuationCommand:
    """PWM per channel (RC channel for overrides, servo output for ``servo``)."""

    method: str
    pwm_us: dict[int, int]


def pct_to_pwm(value_pct: float, ch: PwmChannel) -> int:
    """-100..100 % to PWM, linear on each side of the trim; 0 % is the trim.

    With a dead zone (ArduPilot's RCn_DZ, 30 µs on Rover's steering and throttle by
    default) a non-zero value starts just outside it, as ``RC_Channel::pwm_to_angle_dz``
    reads it back: without this, small thrusts (a gentle turn, a slow approach) would
    vanish inside the dead zone.
    """
    if not math.isfinite(value_pct):
        raise ActuationError(f"thrust must be finite, got {value_pct}")
    v = max(-100.0, min(100.0, value_pct)) / 100.0
    if ch.reversed:
        v = -v
    if v == 0.0:
        return ch.trim_us
    dz = ch.dead_zone_us
    span = (ch.max_us - ch.trim_us - dz) if v > 0.0 else (ch.trim_us - ch.min_us - dz)
    return int(round(ch.trim_us + math.copysign(dz, v) + v * span))


def pwm_to_pct(pwm_us: float, ch: PwmChannel) -> float:
    """Inverse of :func:`pct_to_pwm` (clamped to ±100 %; inside the dead zone: 0)."""
    dz = ch.dead_zone_us
    if abs(pwm_us - ch.trim_us) <= dz:
        return 0.0
    if pwm_us > ch.trim_us:
        v = (pwm_us - ch.trim_us - dz) / (ch.max_us - ch.trim_us - dz)
    else:
        v = (pwm_us - ch.trim_us + dz) / (ch.trim_us - ch.min_us - dz)
    v = max(-1.0, min(1.0, v))
    return 100.0 * (-v if ch.reversed else v)


def actuation_command(thrust: ThrustCommand, params: ActuationParams) -> ActuationCommand:
    """The PWM values that realise a thrust command with the chosen method."""
    if params.method == "rc-mixed":
        throttle = 0.5 * (thrust.port_pct + thrust.stbd_pct)
        steering = 0.5 * (thrust.port_pct - thrust.stbd_pct)
        if throttle < 0.0:
            steering = -steering  # ArduRover reverses steering when backing up
        return ActuationCommand(
            params.method,
            {params.steering.channel: pct_to_pwm(steering, params.steering), params.throttle.channel: pct_to_pwm(throttle, params.throttle)},
        )
    return ActuationCommand(
        params.method,
        {params.port.channel: pct_to_pwm(thrust.port_pct, params.port), params.stbd.channel: pct_to_pwm(thrust.stbd_pct, params.stbd)},
    )


def neutral_command(params: ActuationParams) -> ActuationCommand:
    """Both thrusters at trim (what ``servo`` must leave behind on every exit path)."""
    return actuation_command(ThrustCommand(0.0, 0.0), params)


@dataclass(frozen=True, slots=True)
class ActuationSettings(ParamSet):
    """The ``[actuation]`` section of params: flat values a ground station can set."""

    method: str = param("rc-mixed", choices=METHODS,
                        doc="rc-mixed: ch1 steering + ch3 throttle in MANUAL; rc-direct: RC passthrough; servo: DO_SET_SERVO")
    steering_channel: int = param(1, lo=1, hi=8, doc="rc-mixed: ArduRover's steering input (RCMAP default)")
    throttle_channel: int = param(3, lo=1, hi=8, doc="rc-mixed: ArduRover's throttle input (RCMAP default)")
    port_channel: int = param(1, lo=1, hi=16, doc="rc-direct / servo: output (or RC channel) of the port thruster")
    stbd_channel: int = param(3, lo=1, hi=16, doc="rc-direct / servo: output (or RC channel) of the starboard thruster")
    pwm_min_us: int = param(1100, lo=800, hi=2200, unit="us", gcs="ACT_PWM_MIN", cite="ArduPilot SERVOn_MIN default",
                            doc="PWM at -100 %")
    pwm_trim_us: int = param(1500, lo=800, hi=2200, unit="us", gcs="ACT_PWM_TRIM", cite="ArduPilot SERVOn_TRIM default",
                             doc="PWM at 0 %")
    pwm_max_us: int = param(1900, lo=800, hi=2200, unit="us", gcs="ACT_PWM_MAX", cite="ArduPilot SERVOn_MAX default",
                            doc="PWM at 100 %")
    port_reversed: bool = param(False, gcs="ACT_PORT_REV", doc="the port thruster pushes astern for PWM above trim")
    stbd_reversed: bool = param(False, gcs="ACT_STBD_REV", doc="the same for starboard")
    resend_hz: float = param(10.0, lo=5.0, hi=50.0, unit="Hz", gcs="ACT_RESEND_HZ",
                             doc="overrides are resent at this rate even when unchanged (ArduPilot drops them after RC_OVERRIDE_TIME)")

    def _check(self) -> None:
        try:
            self.params  # noqa: B018 - the channels and PWM limits must make a valid ActuationParams
        except ParamError as exc:
            attr = {"trim_us": "pwm_trim_us", "dead_zone_us": "pwm_trim_us", "stbd": "stbd_channel",
                    "throttle": "throttle_channel"}.get(exc.attr or "", "method")
            self._refuse(attr, exc.reason)

    @property
    def params(self) -> ActuationParams:
        pwm: dict[str, Any] = dict(min_us=self.pwm_min_us, trim_us=self.pwm_trim_us, max_us=self.pwm_max_us)
        return ActuationParams(
            self.method,
            PwmChannel(self.steering_channel, **pwm),
            PwmChannel(self.throttle_channel, **pwm),
            PwmChannel(self.port_channel, reversed=self.port_reversed, **pwm),
            PwmChannel(self.stbd_channel, reversed=self.stbd_reversed, **pwm),
            self.resend_hz,
        )
