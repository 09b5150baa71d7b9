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
from dataclasses import dataclass, field
from typing import Any

from companion.control.mixer import ThrustCommand

METHODS = ("rc-mixed", "rc-direct", "servo")


class ActuationError(ValueError):
    """Bad PWM limits, channels or method."""


@dataclass(frozen=True, slots=True)
class PwmChannel:
    channel: int
    min_us: int = 1100
    trim_us: int = 1500
    max_us: int = 1900
    reversed: bool = False
    dead_zone_us: int = 0  # the flight controller's RCn_DZ for this input (rc-mixed)

    def __post_init__(self) -> None:
        if not 0 <= self.dead_zone_us < min(self.max_us - self.trim_us, self.trim_us - self.min_us):
            raise ActuationError(f"dead zone {self.dead_zone_us} us does not fit inside {self.min_us}..{self.max_us}")
        if not 1 <= self.channel <= 16:
            raise ActuationError(f"channel must be 1..16, got {self.channel}")
        if not 800 <= self.min_us < self.trim_us < self.max_us <= 2200:
            raise ActuationError(f"need 800 <= min < trim < max <= 2200 us, got {self.min_us}, {self.trim_us}, {self.max_us}")


@dataclass(frozen=True, slots=True)
class ActuationParams:
    method: str = "rc-mixed"
    # rc-mixed: steering and throttle inputs of ArduRover
    steering: PwmChannel = field(default_factory=lambda: PwmChannel(1))
    throttle: PwmChannel = field(default_factory=lambda: PwmChannel(3))
    # rc-direct and servo: the thruster outputs (or their passthrough RC channels)
    port: PwmChannel = field(default_factory=lambda: PwmChannel(1))
    stbd: PwmChannel = field(default_factory=lambda: PwmChannel(3))
    resend_hz: float = 10.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ActuationError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.port.channel == self.stbd.channel:
            raise ActuationError(f"port and starboard share channel {self.port.channel}")
        if self.steering.channel == self.throttle.channel:
            raise ActuationError(f"steering and throttle share channel {self.steering.channel}")
        if not (math.isfinite(self.resend_hz) and 5.0 <= self.resend_hz <= 50.0):
            raise ActuationError(f"resend_hz must be within 5..50 Hz, got {self.resend_hz}")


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
class ActuationSettings:
    """The ``[actuation]`` section of params: flat values a ground station can set."""

    method: str = "rc-mixed"
    steering_channel: int = 1
    throttle_channel: int = 3
    port_channel: int = 1
    stbd_channel: int = 3
    pwm_min_us: int = 1100
    pwm_trim_us: int = 1500
    pwm_max_us: int = 1900
    port_reversed: bool = False
    stbd_reversed: bool = False
    resend_hz: float = 10.0

    def __post_init__(self) -> None:
        self.params  # noqa: B018 - validates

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
