"""All the companion's parameters: one frozen dataclass per stage, and the table derived from them.

Each stage declares its parameters where it uses them (:func:`companion.param_schema.param`:
range, unit, ground-station name, description, citation).  This module gathers them into
:class:`CompanionParams`, one section per stage as in ``params/boat.toml``, and derives
from those declarations

- :data:`SCHEMA`: ``{section: {key: Entry}}``, every key a file may set;
- :data:`GCS_ENTRIES`: the parameters a ground station sees, in a stable order;
- :func:`with_changes`: a new ``CompanionParams`` with some keys changed, all or nothing,
  refusing bad values with :class:`~companion.param_schema.ParamError`.

The file format (TOML, line numbers) is ``companion/io/params.py``; the MAVLink parameter
protocol is ``companion/io/param_server.py``.  This module does no I/O, so the pure core
(:mod:`companion.autopilot`) imports it.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from typing import Any

from companion.control.actuation import ActuationSettings
from companion.control.engagement import EngageParams
from companion.control.mixer import BaseThrustSchedule, SpeedTable, ThrustLimits
from companion.control.pid import HeadingGains
from companion.estimation.lpf import GpsFilterParams
from companion.param_schema import (
    Param,
    ParamError,
    ParamSet,
    declared_fields,
    param,
    section,
    subsection,
)
from companion.perception.ais_tracks import AisParams
from companion.perception.obstacles import ObstacleParams
from companion.perception.tilt import TiltParams
from companion.perception.tracking import TrackingParams
from companion.planning.colregs import ColregsParams
from companion.planning.guidance import GuidanceParams
from companion.planning.zones import ZoneParams
from companion.types import BoatDims, EstimationParams, FailsafeParams


@dataclass(frozen=True, slots=True)
class ThrustParams(ParamSet):
    """The ``[thrust]`` section: limits, the n0 schedule (eq. 3-4, section 3.2) and what sets n0."""

    limits: ThrustLimits = section(ThrustLimits())
    schedule: BaseThrustSchedule = section(BaseThrustSchedule())
    n0_distance: str = param("ahead", choices=("ahead", "nearest"), cite="ours (nearest: paper, section 3.2)",
                             doc="ahead: the nearest obstacle in the boat's corridor ahead sets n0 (a wall alongside does "
                                 "not slow it); nearest: the nearest in any direction")
    corridor_margin_m: float = param(0.15, lo=0.0, hi=5.0, unit="m", gcs="THR_CORR_MARG",
                                     doc="the corridor ahead is the hull's half width plus this on each side")
    turn_slowdown_deg: float = param(90.0, lo=0.0, hi=180.0, unit="deg", gcs="THR_TURN_SLOW", cite="ours (0: paper)",
                                     doc="n0 shrinks linearly with the heading error, to 0 at this error (turn first, then go); 0: off")


@dataclass(frozen=True, slots=True)
class AutopilotParams(ParamSet):
    """The ``[autopilot]`` section: braking, the final approach, turning at speed, dead ends, holds.

    All ours (the paper stops by setting n0 = 0 and has no holds); see
    :mod:`companion.autopilot` for where each one acts.
    """

    brake_until_m_s: float = param(0.15, lo=0.0, hi=2.0, unit="m/s", gcs="AP_BRAKE_UNTIL",
                                   doc="once the mission is done (or inside a hold's inner circle), brake astern until this slow")
    brake_pct_per_m_s: float = param(30.0, lo=0.0, hi=200.0, unit="%/(m/s)", gcs="AP_BRAKE_GAIN",
                                     doc="astern thrust per m/s of speed (above the limit) while braking ...")
    brake_max_pct: float = param(40.0, lo=0.0, hi=100.0, unit="%", gcs="AP_BRAKE_MAX_PCT", doc="... at most this much astern")
    brake_max_s: float = param(4.0, lo=0.0, hi=60.0, unit="s", gcs="AP_BRAKE_MAX_S",
                               doc="after the mission ends or the GPS is lost, brake for at most this long (a speed without sign "
                                   "cannot tell astern; without GPS the speed is dead-reckoned)")
    brake_decel_m_s2: float = param(0.7, lo=0.05, hi=10.0, unit="m/s^2", gcs="AP_BRAKE_DECEL",
                                    doc="what braking astern achieves, conservatively (about 0.9 m/s^2 at -40 %): the stopping distance")
    overspeed_m_s: float = param(0.2, lo=0.0, hi=5.0, unit="m/s", gcs="AP_OVERSPEED",
                                 doc="faster than a speed limit by more than this: brake (speed estimates are noisy)")
    approach_ramp_m: float = param(4.0, lo=0.1, hi=50.0, unit="m", gcs="AP_APPR_RAMP_M",
                                   doc="n0 ramps down over this distance before the last waypoint's (or a hold's) circle ...")
    approach_min_fraction: float = param(0.3, lo=0.0, hi=1.0, gcs="AP_APPR_MIN_FRAC", doc="... to this fraction of itself")
    fence_reach_m: float = param(10.0, lo=0.0, hi=200.0, unit="m", gcs="AP_FENCE_REACH_M",
                                 doc="keep-in fence edges farther than this are left out of the planner's scan")
    turn_after_stop_deg: float = param(45.0, lo=0.0, hi=180.0, unit="deg", gcs="AP_TURN_STOP_DEG",
                                       doc="a heading error beyond this while braking at more than turn_speed_m_s, with the way "
                                           "ahead free for the stopping distance: hold the heading and stop straight first")
    turn_speed_m_s: float = param(0.4, lo=0.0, hi=5.0, unit="m/s", gcs="AP_TURN_SPD",
                                  doc="the speed below which a sharp turn no longer swings the hull wide")
    stuck_s: float = param(8.0, lo=0.5, hi=600.0, unit="s", gcs="AP_STUCK_S",
                           doc="standing still this long, aligned with a heading whose way is shut: a dead end ...")
    stuck_speed_m_s: float = param(0.25, lo=0.0, hi=2.0, unit="m/s", gcs="AP_STUCK_SPD",
                                   doc="... standing still is slower than this (the estimate of a boat at rest reads 0.1-0.15 m/s) ...")
    stuck_error_deg: float = param(20.0, lo=0.0, hi=180.0, unit="deg", gcs="AP_STUCK_ERR_DEG",
                                   doc="... and aligned is a heading error below this")
    back_out_s: float = param(3.0, lo=0.0, hi=30.0, unit="s", gcs="AP_BACKOUT_S",
                              doc="out of a dead end: back out astern this long (about half a metre) ...")
    back_out_pct: float = param(-25.0, lo=-100.0, hi=0.0, unit="%", gcs="AP_BACKOUT_PCT", doc="... at this thrust, then plan again")
    back_out_free_m: float = param(1.5, lo=0.0, hi=20.0, unit="m", gcs="AP_BACKOUT_FREE",
                                   doc="back out only if nothing is nearer than this astern (the stern is 0.6 m behind the scan centre) ...")
    back_out_sector_deg: float = param(30.0, lo=0.0, hi=180.0, unit="deg", gcs="AP_BACKOUT_SECT",
                                       doc="... within this half-width of the sector astern")
    swing_margin_m: float = param(0.1, lo=0.0, hi=2.0, unit="m", gcs="AP_SWING_MARGIN",
                                  doc="with the planner ours, a return ahead nearer than the hull's swing radius (half its "
                                      "diagonal, 0.68 m) plus this, and a turn over stuck_error_deg to make: back off astern "
                                      "before turning in place (a pivot sweeps the bow into it)")
    hold_inner_fraction: float = param(0.5, lo=0.0, hi=1.0, gcs="AP_HOLD_INNER",
                                       cite="ours (as Rover's loiter)",
                                       doc="holding at a loiter point, the thrusters rest inside this fraction of its radius ...")
    hold_speed_m_s: float = param(0.4, lo=0.0, hi=5.0, unit="m/s", gcs="AP_HOLD_SPD",
                                  doc="... and beyond it the boat creeps back at up to this speed ...")
    hold_gain_1_s: float = param(0.5, lo=0.0, hi=10.0, unit="1/s", gcs="AP_HOLD_GAIN",
                                 doc="... this much (m/s) per metre past the inner circle")
    reset_no_arrival_s: float = param(10.0, lo=0.0, hi=120.0, unit="s", gcs="AP_RESET_NOARR",
                                      cite="ours (a 20 m GPS jump taken by the filter counted a waypoint 21 m away "
                                           "in the soak)",
                                      doc="after the filter's position jumps to a GPS it had refused, no waypoint "
                                          "counts as reached for this long (nor while it refuses the GPS)")


@dataclass(frozen=True, slots=True)
class CompanionParams(ParamSet):
    """All the companion's parameters, one frozen dataclass per section of ``params/boat.toml``."""

    boat: BoatDims = subsection(BoatDims())
    heading_pid: HeadingGains = subsection(HeadingGains())
    gps_filter: GpsFilterParams = subsection(GpsFilterParams())
    guidance: GuidanceParams = subsection(GuidanceParams())
    obstacles: ObstacleParams = subsection(ObstacleParams())
    safety_zone: ZoneParams = subsection(ZoneParams())
    lidar_tilt: TiltParams = subsection(TiltParams())
    tracking: TrackingParams = subsection(TrackingParams())
    thrust: ThrustParams = subsection(ThrustParams())
    speed_table: SpeedTable = subsection(SpeedTable())
    estimation: EstimationParams = subsection(EstimationParams())
    actuation: ActuationSettings = subsection(ActuationSettings())
    engage: EngageParams = subsection(EngageParams())
    failsafe: FailsafeParams = subsection(FailsafeParams())
    autopilot: AutopilotParams = subsection(AutopilotParams())
    ais: AisParams = subsection(AisParams())
    colregs: ColregsParams = subsection(ColregsParams())

    def _check(self) -> None:
        detect, reach = self.safety_zone.detection_range_m, self.obstacles.range_max_m
        if detect > reach:
            raise ParamError(f"detection range {detect} m exceeds obstacles.range_max_m ({reach} m): nothing could be seen that far",
                             "safety_zone.detection_range_m", owner=CompanionParams, attr="safety_zone.detection_range_m")


@dataclass(frozen=True, slots=True)
class Entry:
    """One key of the file: where it lives in :class:`CompanionParams` and its declaration."""

    section: str
    key: str
    path: tuple[str, ...]  # attributes from the section's dataclass down to the field
    spec: Param
    owner: type  # the dataclass that declares the field
    attr: str  # the field's name in ``owner``

    @property
    def name(self) -> str:
        return f"{self.section}.{self.key}"

    @property
    def gcs(self) -> str | None:
        return self.spec.gcs

    def value(self, params: CompanionParams) -> Any:
        obj: Any = getattr(params, self.section)
        for attr in self.path:
            obj = getattr(obj, attr)
        return obj

    def default(self) -> Any:
        return self.value(_DEFAULTS)


def _entries(section_name: str, cls: type, prefix: tuple[str, ...] = ()) -> Iterator[Entry]:
    for attr, spec, nested in declared_fields(cls):
        if spec is None:
            yield from _entries(section_name, nested, prefix + (attr,))  # type: ignore[arg-type]
        elif spec.in_file:
            yield Entry(section_name, spec.key or attr, prefix + (attr,), spec, cls, attr)


def _schema() -> dict[str, dict[str, Entry]]:
    out: dict[str, dict[str, Entry]] = {}
    owners: set[type] = set()
    for name, _, cls in declared_fields(CompanionParams):
        entries = list(_entries(name, cls))  # type: ignore[arg-type]
        out[name] = {e.key: e for e in entries}
        if len(out[name]) != len(entries):
            raise TypeError(f"[{name}] declares a key twice")
        classes = {e.owner for e in entries}
        if classes & owners:
            raise TypeError(f"{sorted(c.__name__ for c in classes & owners)} appear in more than one section")
        owners |= classes
    gcs = [e.gcs for keys in out.values() for e in keys.values() if e.gcs]
    if len(gcs) != len(set(gcs)):
        raise TypeError(f"ground-station names are not unique: {sorted(n for n in gcs if gcs.count(n) > 1)}")
    return out


_DEFAULTS = CompanionParams()

#: ``{section: {key: Entry}}``: every key a parameter file may set, derived from the declarations.
SCHEMA: dict[str, dict[str, Entry]] = _schema()

#: The parameters a ground station sees, in the order of their index (PARAM_VALUE.param_index).
GCS_ENTRIES: tuple[Entry, ...] = tuple(e for keys in SCHEMA.values() for e in keys.values() if e.gcs)
GCS_BY_NAME: dict[str, Entry] = {e.gcs: e for e in GCS_ENTRIES}  # type: ignore[misc]

_BY_OWNER: dict[tuple[type, str], Entry] = {(e.owner, e.attr): e for keys in SCHEMA.values() for e in keys.values()}


def entry_for(error: ParamError) -> Entry | None:
    """The file key a dataclass's refusal is about (None when it names no single key)."""
    if error.owner is None or error.attr is None:
        return None
    return _BY_OWNER.get((error.owner, error.attr))


def _build(obj: Any, changes: dict[tuple[str, ...], Any]) -> Any:
    own: dict[str, Any] = {}
    nested: dict[str, dict[tuple[str, ...], Any]] = {}
    for path, value in changes.items():
        if len(path) == 1:
            own[path[0]] = value
        else:
            nested.setdefault(path[0], {})[path[1:]] = value
    for attr, sub in nested.items():
        own[attr] = _build(getattr(obj, attr), sub)
    return replace(obj, **own)


def with_changes(base: CompanionParams, changes: Mapping[str, Any]) -> CompanionParams:
    """``base`` with ``{section: {key: value}}`` applied: all or nothing.

    Values may be as TOML gives them (lists for tuples, ints for floats).  Raises
    :class:`ParamError` naming ``section.key`` (an unknown section: ``section``) with the
    reason; ``file`` and ``line`` are left to the caller.
    """
    stages: dict[str, Any] = {}
    for section_name, entries in changes.items():
        keys = SCHEMA.get(section_name)
        if keys is None:
            raise ParamError(f"unknown section [{section_name}] (known: {', '.join(SCHEMA)})", section_name)
        if not isinstance(entries, Mapping):
            raise ParamError(f"must be a [{section_name}] table, got {entries!r}", section_name)
        by_path: dict[tuple[str, ...], Any] = {}
        for key, value in entries.items():
            entry = keys.get(key)
            if entry is None:
                raise ParamError(f"unknown key {section_name}.{key} (known: {', '.join(keys)})", f"{section_name}.{key}")
            by_path[entry.path] = value
        try:
            stages[section_name] = _build(getattr(base, section_name), by_path)
        except ParamError as exc:
            entry = entry_for(exc)
            raise exc.at(name=entry.name if entry is not None else section_name) from None
    return replace(base, **stages)  # the rules across sections (CompanionParams._check)


def param_value(params: CompanionParams, section_name: str, key: str) -> Any:
    """The value of ``section.key`` in ``params``."""
    return SCHEMA[section_name][key].value(params)


def gcs_parameters(params: CompanionParams) -> dict[str, float]:
    """The scalar parameters as a ground station sees them: {GCS name: value}."""
    return {e.gcs: float(e.value(params)) for e in GCS_ENTRIES}  # type: ignore[misc]


__all__ = ["GCS_BY_NAME", "GCS_ENTRIES", "SCHEMA", "AutopilotParams", "CompanionParams", "Entry", "ParamError",
           "ThrustParams", "entry_for", "gcs_parameters", "param_value", "with_changes"]
