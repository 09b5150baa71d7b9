"""When the companion may drive, and what it tells the crew when that changes.

The companion drives only while the flight controller's link is alive, the vehicle is
armed and it is in the engage mode from params (default MANUAL), or while an engage RC
switch is high.  When the pilot or the GCS leaves those conditions the companion must
release its overrides at once; after a lost link it re-engages only when the conditions
hold again.  This module is the pure rule; the runtime acts on its events.
"""
from __future__ import annotations

from dataclasses import dataclass

from companion.param_schema import ParamSet, param

ROVER_MODES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE", 8: "DOCK",
               9: "CIRCLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING"}
MODE_NUMBERS = {name: number for number, name in ROVER_MODES.items()}


def mode_name(custom_mode: int | None) -> str:
    if custom_mode is None:
        return "unknown"
    return ROVER_MODES.get(custom_mode, f"mode {custom_mode}")


@dataclass(frozen=True, slots=True)
class EngageParams(ParamSet):
    """When the companion may drive: the flight mode it drives in, or an RC switch."""

    mode: str = param("MANUAL", choices=tuple(MODE_NUMBERS), doc="drive only when armed in this flight mode ...")
    rc_channel: int = param(0, lo=0, hi=18, gcs="ENG_RC_CHAN", doc="... or when this RC channel is high (0: no engage switch)")
    rc_threshold_us: int = param(1700, lo=800, hi=2200, unit="us", gcs="ENG_RC_THRESH",
                                 doc="PWM above which the engage switch counts as on")


@dataclass(frozen=True, slots=True)
class EngageInputs:
    link_alive: bool
    armed: bool | None
    custom_mode: int | None
    rc_switch_us: int | None = None


@dataclass(frozen=True, slots=True)
class Engagement:
    engaged: bool
    reason: str


def evaluate_engagement(inputs: EngageInputs, params: EngageParams) -> Engagement:
    """Whether the companion may drive now, and why (not)."""
    if not inputs.link_alive:
        return Engagement(False, "flight controller link lost")
    if inputs.armed is None or inputs.custom_mode is None:
        return Engagement(False, "waiting for the flight controller's heartbeat")
    if not inputs.armed:
        return Engagement(False, "disarmed")
    switch = params.rc_channel > 0 and inputs.rc_switch_us is not None and inputs.rc_switch_us >= params.rc_threshold_us
    if switch:
        return Engagement(True, f"engage switch on RC{params.rc_channel}")
    if inputs.custom_mode == MODE_NUMBERS[params.mode]:
        return Engagement(True, f"armed in {params.mode}")
    return Engagement(False, f"in {mode_name(inputs.custom_mode)}, engage in {params.mode}")


def engagement_event(previous: Engagement | None, current: Engagement) -> str | None:
    """The STATUSTEXT for a change of engagement (None: nothing changed)."""
    if previous is not None and previous.engaged == current.engaged and previous.reason == current.reason:
        return None
    if current.engaged and (previous is None or not previous.engaged):
        return f"Companion engaged: {current.reason}"
    if not current.engaged and previous is not None and previous.engaged:
        return f"Companion released: {current.reason}"
    if previous is None or previous.reason != current.reason:
        return f"Companion standby: {current.reason}"
    return None
