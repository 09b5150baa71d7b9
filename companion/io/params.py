"""Loading and validating the companion's parameter file (``params/boat.toml``).

Every key is declared in :data:`SCHEMA` with its type, range and, for scalars, the
≤ 16-character name under which a ground station sees it.  Loading is all or nothing:
unknown sections or keys, wrong types, out-of-range values and inconsistent groups (an
n0 schedule whose rows differ in length) raise :class:`ParamsError` naming the file, the
line and the reason, and no value is applied.  Keys left out take their defaults.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from companion.control.actuation import METHODS, ActuationSettings
from companion.control.engagement import MODE_NUMBERS, EngageParams
from companion.control.mixer import BaseThrustSchedule, SpeedTable, ThrustLimits
from companion.control.pid import HeadingGains
from companion.estimation.lpf import GpsFilterParams
from companion.perception.obstacles import ObstacleParams
from companion.perception.tilt import TiltParams
from companion.perception.tracking import TrackingParams
from companion.planning.colregs import ColregsParams
from companion.planning.guidance import GuidanceParams
from companion.planning.zones import ZoneParams
from companion.types import BoatDims, EstimationParams, FailsafeParams


class ParamsError(ValueError):
    """A parameter file that cannot be applied.

    Attributes
    ----------
    path : str
    line : int or None
    reason : str
    """

    def __init__(self, path: str, line: int | None, reason: str) -> None:
        self.path, self.line, self.reason = path, line, reason
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {reason}")


@dataclass(frozen=True, slots=True)
class ThrustParams:
    limits: ThrustLimits = ThrustLimits()
    schedule: BaseThrustSchedule = BaseThrustSchedule()
    n0_distance: str = "ahead"  # "ahead": nearest obstacle in the boat's corridor; "nearest": any direction
    corridor_margin_m: float = 0.15
    turn_slowdown_deg: float = 90.0  # n0 falls linearly to 0 at this heading error (0: off)

    def __post_init__(self) -> None:
        if self.n0_distance not in ("ahead", "nearest"):
            raise ValueError(f"n0_distance must be 'ahead' or 'nearest', got {self.n0_distance!r}")
        if not (math.isfinite(self.corridor_margin_m) and self.corridor_margin_m >= 0.0):
            raise ValueError(f"corridor_margin_m must be >= 0, got {self.corridor_margin_m}")
        if not (math.isfinite(self.turn_slowdown_deg) and 0.0 <= self.turn_slowdown_deg <= 180.0):
            raise ValueError(f"turn_slowdown_deg must be within 0..180, got {self.turn_slowdown_deg}")


@dataclass(frozen=True, slots=True)
class CompanionParams:
    """All the companion's parameters, one frozen dataclass per stage."""

    boat: BoatDims = BoatDims()
    heading_pid: HeadingGains = HeadingGains()
    gps_filter: GpsFilterParams = GpsFilterParams()
    guidance: GuidanceParams = GuidanceParams()
    obstacles: ObstacleParams = ObstacleParams()
    safety_zone: ZoneParams = ZoneParams()
    tracking: TrackingParams = TrackingParams()
    colregs: ColregsParams = ColregsParams()
    lidar_tilt: TiltParams = TiltParams()
    thrust: ThrustParams = ThrustParams()
    speed_table: SpeedTable = SpeedTable()
    estimation: EstimationParams = EstimationParams()
    actuation: ActuationSettings = ActuationSettings()
    engage: EngageParams = EngageParams()
    failsafe: FailsafeParams = FailsafeParams()


@dataclass(frozen=True, slots=True)
class Spec:
    """Declaration of one key: kind, inclusive range, choices and ground-station name."""

    kind: str  # "float", "int", "bool", "str", "floats", "sectors"
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    gcs_name: str | None = None
    attr: str | None = None  # field name in the stage dataclass, when it differs


SCHEMA: dict[str, dict[str, Spec]] = {
    "boat": {
        "length_m": Spec("float", 0.1, 50.0),
        "width_m": Spec("float", 0.05, 20.0),
        "height_m": Spec("float", 0.01, 20.0),
        "draft_m": Spec("float", 0.0, 10.0),
    },
    "heading_pid": {
        "kp_pct_per_deg": Spec("float", 0.0, 10.0, gcs_name="HDG_KP"),
        "ki_pct_per_deg_s": Spec("float", 0.0, 10.0, gcs_name="HDG_KI"),
        "kd_pct_s_per_deg": Spec("float", 0.0, 10.0, gcs_name="HDG_KD"),
        "output_limit_pct": Spec("float", 0.0, 100.0, gcs_name="HDG_OUT_MAX"),
        "integral_limit_pct": Spec("float", 0.0, 100.0, gcs_name="HDG_I_MAX"),
        "derivative_on_measurement": Spec("bool", gcs_name="HDG_D_ON_MEAS"),
    },
    "gps_filter": {
        "alpha": Spec("float", 0.0, 0.999, gcs_name="LPF_ALPHA"),
        "rate_hz": Spec("float", 0.1, 100.0),
    },
    "guidance": {
        "arrival_radius_m": Spec("float", 0.1, 100.0, gcs_name="WP_ARRIVE_M"),
        "projection": Spec("str", choices=("auto", "utmk", "utm")),
    },
    "obstacles": {
        "eta1_deg": Spec("float", 0.0, 90.0, gcs_name="OBS_ETA1_DEG"),
        "eta2_m": Spec("float", 0.001, 10.0, gcs_name="OBS_ETA2_M"),
        "range_min_m": Spec("float", 0.0, 10.0, gcs_name="OBS_RMIN_M"),
        "range_max_m": Spec("float", 0.1, 200.0, gcs_name="OBS_RMAX_M"),
        "mask_sectors_ccw_deg": Spec("sectors"),
        "split_spread_failures": Spec("bool", gcs_name="OBS_SPLIT"),
        "fill_gap_beams": Spec("int", 0, 50, gcs_name="OBS_FILL_GAP"),
    },
    "safety_zone": {
        "detection_range_m": Spec("float", 0.1, 200.0, gcs_name="ZONE_DETECT_M"),
        "heading_weighting": Spec("str", choices=("text", "printed")),
        "planner": Spec("str", choices=("paper", "ours")),
        "clearance_m": Spec("float", 0.0, 10.0, gcs_name="ZONE_CLEAR_M"),
        "hysteresis_deg": Spec("float", 0.0, 90.0, gcs_name="ZONE_HYST_DEG"),
        "margin_m": Spec("float", 0.0, 5.0, gcs_name="ZONE_MARGIN_M"),
        "min_margin_m": Spec("float", 0.0, 5.0, gcs_name="ZONE_MARGIN_MIN"),
        "lookahead_m": Spec("float", 0.1, 50.0, gcs_name="ZONE_LOOK_M"),
        "min_lookahead_m": Spec("float", 0.1, 50.0, gcs_name="ZONE_LOOK_MIN"),
        "margin_levels": Spec("int", 1, 20),
        "heading_step_deg": Spec("float", 0.1, 30.0),
        "level_penalty_deg": Spec("float", 0.0, 180.0),
        "turn_weight": Spec("float", 0.0, 10.0),
        "turn_overshoot": Spec("float", 0.0, 2.0),
        "los_lookahead_m": Spec("float", 0.1, 100.0),
        "ttc_s": Spec("float", 0.1, 30.0, gcs_name="ZONE_TTC_S"),
        "stop_gap_m": Spec("float", 0.0, 10.0, gcs_name="ZONE_STOP_GAP_M"),
        "slow_clearance_m": Spec("float", 0.0, 10.0, gcs_name="ZONE_SLOW_CLR_M"),
        "stop_clearance_m": Spec("float", 0.0, 10.0, gcs_name="ZONE_STOP_CLR_M"),
        "min_speed_m_s": Spec("float", 0.0, 5.0),
    },
    "lidar_tilt": {
        "enabled": Spec("bool", gcs_name="TILT_ENABLE"),
        "mount_height_m": Spec("float", 0.01, 10.0, gcs_name="TILT_LIDAR_H_M"),
        "water_margin": Spec("float", 0.0, 0.99, gcs_name="TILT_WATER_MARG"),
        "min_dip_deg": Spec("float", 0.0, 45.0),
        "scan_delay_s": Spec("float", 0.0, 1.0, gcs_name="TILT_SCAN_DLY_S"),
    },
    "tracking": {
        "enabled": Spec("bool", gcs_name="TRK_ENABLE"),
        "cluster_gap_m": Spec("float", 0.05, 5.0),
        "bridge_beams": Spec("int", 0, 10),
        "max_extent_m": Spec("float", 0.1, 20.0, gcs_name="TRK_MAX_EXT_M"),
        "gate_m": Spec("float", 0.1, 10.0, gcs_name="TRK_GATE_M"),
        "accel_sigma_m_s2": Spec("float", 0.01, 10.0),
        "meas_sigma_m": Spec("float", 0.01, 5.0),
        "min_hits": Spec("int", 1, 100, gcs_name="TRK_MIN_HITS"),
        "min_speed_m_s": Spec("float", 0.0, 10.0, gcs_name="TRK_MIN_SPD"),
        "min_travel_m": Spec("float", 0.0, 20.0, gcs_name="TRK_MIN_TRAVEL"),
        "max_speed_sigma_m_s": Spec("float", 0.01, 10.0),
        "max_age_s": Spec("float", 0.1, 10.0),
        "horizon_s": Spec("float", 0.0, 60.0, gcs_name="TRK_HORIZON_S"),
        "horizon_factor": Spec("float", 0.1, 20.0),
        "sample_s": Spec("float", 0.05, 5.0),
        "margin_m": Spec("float", 0.0, 5.0, gcs_name="TRK_MARGIN_M"),
        "clear_of_boat_m": Spec("float", 0.0, 10.0),
        "remember_hits": Spec("int", 0, 100),
    },
    "colregs": {
        "enabled": Spec("bool", gcs_name="COLREG_ENABLE"),
        "headon_rel_bearing_deg": Spec("float", 0.1, 90.0, gcs_name="COLREG_HEADON"),
        "overtaking_half_sector_deg": Spec("float", 0.1, 90.0),
        "crossing_limit_deg": Spec("float", 0.1, 179.0),
        "active_range_m": Spec("float", 0.1, 2000.0, gcs_name="COLREG_RANGE_M"),
        "release_range_m": Spec("float", 0.1, 2000.0),
        "pass_margin_m": Spec("float", 0.0, 1000.0, gcs_name="COLREG_PASS_M"),
        "horizon_s": Spec("float", 1.0, 3600.0),
        "min_alteration_deg": Spec("float", 0.0, 90.0, gcs_name="COLREG_ALTER"),
        "standon_act_tcpa_s": Spec("float", 0.1, 3600.0, gcs_name="COLREG_SO_TCPA"),
        "hold_tolerance_deg": Spec("float", 0.0, 45.0),
        "speed_fractions": Spec("floats", 0.01, 1.0),
        "speed_cost_deg": Spec("float", 0.0, 1000.0),
        "switch_cost_deg": Spec("float", 0.0, 180.0),
        "rule_cost_deg": Spec("float", 0.0, 1e6),
        "hold_cost_deg": Spec("float", 0.0, 1e6),
        "clearance_cost_deg_per_m": Spec("float", 0.0, 1e9),
        "fuse_gate_m": Spec("float", 0.01, 100.0),
        "lidar_min_speed_m_s": Spec("float", 0.0, 50.0, gcs_name="COLREG_LID_SPD"),
        "ok_latest_tcpa_s": Spec("float", 0.0, 3600.0),
        "turn_rate_deg_s": Spec("float", 0.1, 360.0),
        "close_quarters_fraction": Spec("float", 0.01, 10.0),
        "close_quarters_tcpa_s": Spec("float", 0.1, 3600.0),
    },
    "thrust": {
        "min_pct": Spec("float", -100.0, 100.0, gcs_name="THR_MIN_PCT"),
        "max_pct": Spec("float", -100.0, 100.0, gcs_name="THR_MAX_PCT"),
        "n0_distances_m": Spec("floats", 0.0, 200.0),
        "n0_pct": Spec("floats", -100.0, 100.0),
        "n0_distance": Spec("str", choices=("ahead", "nearest")),
        "corridor_margin_m": Spec("float", 0.0, 5.0, gcs_name="THR_CORR_MARG"),
        "turn_slowdown_deg": Spec("float", 0.0, 180.0, gcs_name="THR_TURN_SLOW"),
    },
    "speed_table": {
        "thrust_pct": Spec("floats", -100.0, 100.0),
        "speed_m_s": Spec("floats", 0.0, 20.0),
    },
    "estimation": {
        "position_source": Spec("str", choices=("kf", "lpf", "raw")),
    },
    "actuation": {
        "method": Spec("str", choices=METHODS),
        "steering_channel": Spec("int", 1, 8),
        "throttle_channel": Spec("int", 1, 8),
        "port_channel": Spec("int", 1, 16),
        "stbd_channel": Spec("int", 1, 16),
        "pwm_min_us": Spec("int", 800, 2200, gcs_name="ACT_PWM_MIN"),
        "pwm_trim_us": Spec("int", 800, 2200, gcs_name="ACT_PWM_TRIM"),
        "pwm_max_us": Spec("int", 800, 2200, gcs_name="ACT_PWM_MAX"),
        "port_reversed": Spec("bool", gcs_name="ACT_PORT_REV"),
        "stbd_reversed": Spec("bool", gcs_name="ACT_STBD_REV"),
        "resend_hz": Spec("float", 5.0, 50.0, gcs_name="ACT_RESEND_HZ"),
    },
    "engage": {
        "mode": Spec("str", choices=tuple(MODE_NUMBERS)),
        "rc_channel": Spec("int", 0, 18, gcs_name="ENG_RC_CHAN"),
        "rc_threshold_us": Spec("int", 800, 2200, gcs_name="ENG_RC_THRESH"),
    },
    "failsafe": {
        "lidar_timeout_s": Spec("float", 0.05, 60.0, gcs_name="FS_LIDAR_S"),
        "gps_timeout_s": Spec("float", 0.1, 60.0, gcs_name="FS_GPS_S"),
        "fc_heartbeat_timeout_s": Spec("float", 0.5, 60.0, gcs_name="FS_FC_HB_S"),
    },
}

THRUST_KEYS = {"min_pct": ("limits", "min_pct"), "max_pct": ("limits", "max_pct"),
               "n0_distances_m": ("schedule", "distances_m"), "n0_pct": ("schedule", "n0_pct"),
               "n0_distance": ("", "n0_distance"), "corridor_margin_m": ("", "corridor_margin_m"),
               "turn_slowdown_deg": ("", "turn_slowdown_deg")}


def _locate(text: str) -> dict[tuple[str, str | None], int]:
    """Line numbers of section headers (key None) and of ``key =`` lines, 1-based."""
    where: dict[tuple[str, str | None], int] = {}
    section = ""
    header = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-]+)\s*\]")
    assignment = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")
    for number, line in enumerate(text.splitlines(), start=1):
        m = header.match(line)
        if m:
            section = m.group(1)
            where.setdefault((section, None), number)
            continue
        m = assignment.match(line)
        if m:
            where.setdefault((section, m.group(1)), number)
    return where


def _check_value(spec: Spec, value: Any, where: str) -> Any:
    """Type and range check one value; return it converted.  Raises ValueError(reason)."""
    def in_range(x: float) -> float:
        if not math.isfinite(x):
            raise ValueError(f"{where} must be finite, got {x}")
        if (spec.lo is not None and x < spec.lo) or (spec.hi is not None and x > spec.hi):
            raise ValueError(f"{where} = {x} is outside [{spec.lo}, {spec.hi}]")
        return float(x)

    if spec.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where} must be a number, got {value!r}")
        return in_range(float(value))
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
            raise ValueError(f"{where} must be an integer, got {value!r}")
        return int(in_range(float(value)))
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str) or value not in spec.choices:
            raise ValueError(f"{where} must be one of {', '.join(map(repr, spec.choices))}, got {value!r}")
        return value
    if spec.kind == "floats":
        if not isinstance(value, list) or not value:
            raise ValueError(f"{where} must be a non-empty list of numbers, got {value!r}")
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ValueError(f"{where} must be a list of numbers, got element {x!r}")
        return tuple(in_range(float(x)) for x in value)
    if spec.kind == "sectors":
        if not isinstance(value, list):
            raise ValueError(f"{where} must be a list of [start_deg, end_deg] pairs, got {value!r}")
        out = []
        for pair in value:
            if (not isinstance(pair, list) or len(pair) != 2
                    or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in pair)):
                raise ValueError(f"{where} must be a list of [start_deg, end_deg] pairs, got element {pair!r}")
            out.append((float(pair[0]), float(pair[1])))
        return tuple(out)
    raise ValueError(f"unknown kind {spec.kind!r}")  # pragma: no cover - schema error


def params_from_mapping(data: dict[str, Any], path: str = "<params>", text: str = "",
                        base: CompanionParams | None = None) -> CompanionParams:
    """Validate a parsed mapping of sections and build :class:`CompanionParams` from it."""
    lines = _locate(text)
    base = base if base is not None else CompanionParams()
    if not isinstance(data, dict):
        raise ParamsError(path, None, "the file must be a table of sections")
    stages: dict[str, Any] = {}
    for section, entries in data.items():
        if section not in SCHEMA:
            known = ", ".join(SCHEMA)
            raise ParamsError(path, lines.get((section, None)), f"unknown section [{section}] (known: {known})")
        if not isinstance(entries, dict):
            raise ParamsError(path, lines.get((section, None)), f"{section} must be a [{section}] table")
        changes: dict[str, Any] = {}
        for key, value in entries.items():
            spec = SCHEMA[section].get(key)
            line = lines.get((section, key), lines.get((section, None)))
            if spec is None:
                known = ", ".join(SCHEMA[section])
                raise ParamsError(path, line, f"unknown key {section}.{key} (known: {known})")
            try:
                changes[key] = _check_value(spec, value, f"{section}.{key}")
            except ValueError as exc:
                raise ParamsError(path, line, str(exc)) from None
        try:
            stages[section] = _build_stage(getattr(base, section), section, changes)
        except ValueError as exc:
            raise ParamsError(path, lines.get((section, None)), f"[{section}]: {exc}") from None
    try:
        params = replace(base, **stages)
        _check_across(params)
    except ValueError as exc:
        raise ParamsError(path, None, str(exc)) from None
    return params


def _build_stage(current: Any, section: str, changes: dict[str, Any]) -> Any:
    if section == "thrust":
        limits = {attr: v for k, v in changes.items() for part, attr in [THRUST_KEYS[k]] if part == "limits"}
        sched = {attr: v for k, v in changes.items() for part, attr in [THRUST_KEYS[k]] if part == "schedule"}
        own = {attr: v for k, v in changes.items() for part, attr in [THRUST_KEYS[k]] if part == ""}
        return replace(current, limits=replace(current.limits, **limits), schedule=replace(current.schedule, **sched), **own)
    return replace(current, **changes)


def _check_across(p: CompanionParams) -> None:
    if p.safety_zone.detection_range_m > p.obstacles.range_max_m:
        raise ValueError(
            f"safety_zone.detection_range_m ({p.safety_zone.detection_range_m}) exceeds "
            f"obstacles.range_max_m ({p.obstacles.range_max_m}): nothing could be seen that far"
        )


def load_params(path: str | Path | None = None) -> CompanionParams:
    """Load and validate a parameter file (default: the shipped ``params/boat.toml``)."""
    if path is None:
        from params import DEFAULT_PARAMS_PATH

        path = DEFAULT_PARAMS_PATH
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParamsError(str(p), None, "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParamsError(str(p), None, f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise ParamsError(str(p), int(m.group(1)) if m else None, f"not valid TOML: {exc}") from None
    return params_from_mapping(data, str(p), text)


def gcs_parameters(params: CompanionParams) -> dict[str, float]:
    """The scalar parameters as a ground station sees them: {GCS name: value}."""
    out: dict[str, float] = {}
    for section, keys in SCHEMA.items():
        stage = getattr(params, section)
        for key, spec in keys.items():
            if spec.gcs_name is None:
                continue
            if section == "thrust":
                part, attr = THRUST_KEYS[key]
                value = getattr(getattr(stage, part) if part else stage, attr)
            else:
                value = getattr(stage, key)
            out[spec.gcs_name] = float(value)
    return out


__all__ = [
    "CompanionParams", "ParamsError", "SCHEMA", "Spec", "ThrustParams",
    "gcs_parameters", "load_params", "params_from_mapping",
]
