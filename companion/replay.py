"""A recorded session played back through the boat's own estimation, planner and control.

``companion replay`` reads a recording into a list of records (the replay log's, see
:mod:`companion.io.replay_log`; a ROS bag's, see :mod:`companion.io.ros_bag`) and
hands them to :func:`replay_records`, which feeds each sample to the runtime's
:class:`companion.sensor_intake.SensorIntake` and runs
:func:`companion.autopilot.autopilot_step` at each recorded step::

    records ──► SensorIntake (LPF, EKF, newest samples) ──► autopilot_inputs ──► autopilot_step
                                                                                     │
          recorded decision of the step (own logs only) ──► compare ◄────────────────┘

Pure: no I/O and no clock.  Time is the recording's; a caller that wants to pace the
replay (``--speed``) or show it (``--view``) does so in ``on_step``.

A step's command "matches" the recorded one when the mode is the same and the thrust of
each side is within :data:`THRUST_TOLERANCE_PCT`; the desired headings are compared
within :data:`HEADING_TOLERANCE_DEG`.  With the run's own parameters a replay of the
runtime's log reproduces every step (the same floats go in, in the same order).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from companion.autopilot import AutopilotInputs, AutopilotOutput, AutopilotState, autopilot_step
from companion.frames import LocalNedFrame, wrap_180_deg
from companion.io.mission_io import GeoMission, mission_in_frame
from companion.io.params import params_from_mapping
from companion.params import CompanionParams
from companion.io.replay_log import mission_from_dict
from companion.planning.guidance import Mission
from companion.sensor_intake import SensorIntake

THRUST_TOLERANCE_PCT = 0.01  # per side, percentage points
HEADING_TOLERANCE_DEG = 0.01
FIRST_DIFFERENCES = 5  # differing steps kept for the report
DECISION_COLUMNS = ("t_s", "mode", "north_m", "east_m", "heading_deg", "desired_heading_deg", "zone_bearing_deg",
                    "n_zones", "nearest_obstacle_m", "waypoint", "port_pct", "stbd_pct", "recorded_mode",
                    "recorded_port_pct", "recorded_stbd_pct", "same_command")


class ReplayError(ValueError):
    """A recording that cannot be replayed (no parameters, no mission, a malformed record)."""


@dataclass(frozen=True, slots=True)
class RecordedStep:
    """A step's decision as the runtime logged it."""

    engaged: bool
    mode: str
    port_pct: float
    stbd_pct: float
    desired_heading_deg: float | None
    waypoint_index: int
    arrived_at: int | None


@dataclass(frozen=True, slots=True)
class ReplayStep:
    """One replayed step: its inputs, its output and (own logs) the recorded decision."""

    index: int
    inputs: AutopilotInputs
    out: AutopilotOutput
    recorded: RecordedStep | None
    matches: bool | None  # None: nothing recorded to compare with
    heading_diff_deg: float | None  # |replayed - recorded| desired heading, when both have one


@dataclass
class ReplayResult:
    """What a replay found.

    ``kept`` is the step chosen for a picture (:func:`replay_records`' ``at_t_s``, else
    the one with the closest obstacle), ``trail`` the positions (north, east) of all
    steps up to the end, with their times.
    """

    steps: int = 0
    first_t_s: float | None = None
    last_t_s: float | None = None
    compared: int = 0
    matching: int = 0
    max_heading_diff_deg: float | None = None
    mode_changes: list[dict[str, Any]] = field(default_factory=list)
    arrivals: list[dict[str, Any]] = field(default_factory=list)
    recorded_arrivals: list[dict[str, Any]] = field(default_factory=list)
    differences: list[dict[str, Any]] = field(default_factory=list)
    differing: int = 0
    kept: ReplayStep | None = None
    trail: list[tuple[float, float, float]] = field(default_factory=list)  # (t_s, north_m, east_m)
    decisions: list[tuple[Any, ...]] = field(default_factory=list)  # one row of DECISION_COLUMNS a step
    mission: Mission | None = None
    params: CompanionParams | None = None
    truncated: bool = False

    @property
    def duration_s(self) -> float:
        return 0.0 if self.first_t_s is None or self.last_t_s is None else self.last_t_s - self.first_t_s

    @property
    def same_command_rate(self) -> float | None:
        """Share of compared steps whose command matches the recorded one (None: nothing recorded)."""
        return None if self.compared == 0 else self.matching / self.compared


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def _r(value: float | None, nd: int = 3) -> float | str:
    return "" if value is None else round(value, nd)


def _decision(out: AutopilotOutput | RecordedStep) -> dict[str, Any]:
    if isinstance(out, RecordedStep):
        port, stbd = out.port_pct, out.stbd_pct
    else:
        port, stbd = out.thrust.port_pct, out.thrust.stbd_pct
    return {"mode": out.mode, "port_pct": round(port, 3), "stbd_pct": round(stbd, 3),
            "desired_heading_deg": None if out.desired_heading_deg is None else round(out.desired_heading_deg, 3),
            "waypoint": out.waypoint_index}


def compare_step(out: AutopilotOutput, rec: RecordedStep) -> tuple[bool, float | None]:
    """Whether ``out`` gives the recorded command, and the desired headings' difference (deg)."""
    diff = None
    if out.desired_heading_deg is not None and rec.desired_heading_deg is not None:
        diff = abs(float(wrap_180_deg(out.desired_heading_deg - rec.desired_heading_deg)))
    same = (out.mode == rec.mode and abs(out.thrust.port_pct - rec.port_pct) <= THRUST_TOLERANCE_PCT
            and abs(out.thrust.stbd_pct - rec.stbd_pct) <= THRUST_TOLERANCE_PCT
            and (out.desired_heading_deg is None) == (rec.desired_heading_deg is None)
            and (diff is None or diff <= HEADING_TOLERANCE_DEG))
    return same, diff


class _Replayer:
    """The state of a replay in progress (one object per replay; see :func:`replay_records`)."""

    def __init__(self, params: CompanionParams | None, mission: Mission | None, frame: LocalNedFrame | None,
                 use_lidar: bool, at_t_s: float | None, on_step: Callable[[ReplayStep, _Replayer], None] | None) -> None:
        self.override = params is not None
        self.params = params
        self.fixed_mission = mission
        self.mission = mission
        self.use_lidar = use_lidar
        self.at_t_s = at_t_s
        self.on_step = on_step
        self.intake: SensorIntake | None = None
        self.state = AutopilotState()
        self.result = ReplayResult()
        self.prev_mode: str | None = None
        self.frame = frame
        if params is not None:
            self._start_intake(params)

    def _start_intake(self, params: CompanionParams) -> None:
        self.intake = SensorIntake(params.gps_filter.alpha)
        if self.frame is not None:
            self.intake.set_frame(self.frame)

    def _need(self) -> tuple[SensorIntake, CompanionParams]:
        if self.intake is None or self.params is None:
            raise ReplayError("the recording has samples before its parameters")
        return self.intake, self.params

    # -- records ---------------------------------------------------------------------------------
    def take(self, number: int, record: Sequence[Any]) -> None:
        kind = record[0]
        try:
            getattr(self, f"_on_{kind}")(*record[1:])
        except (TypeError, KeyError, ValueError) as exc:
            if isinstance(exc, ReplayError):
                raise
            raise ReplayError(f"record {number} ({kind}): {exc}") from None

    def _on_start(self, options: dict[str, Any]) -> None:
        self.use_lidar = bool(options.get("use_lidar", self.use_lidar))

    def _on_params(self, mapping: dict[str, Any]) -> None:
        if self.override:
            return  # the tuning asked for holds throughout
        params = params_from_mapping(mapping, "recorded parameters")
        first = self.params is None
        self.params = params
        if first:
            self._start_intake(params)

    def _on_mission(self, geo_dict: dict[str, Any]) -> None:
        if self.fixed_mission is not None:
            return
        intake, params = self._need()
        geo: GeoMission = mission_from_dict(geo_dict)
        home = geo.home if geo.home is not None else geo.waypoints[0]
        frame = intake.frame
        if frame is None or (geo.home is not None and (frame.origin_lat_deg, frame.origin_lon_deg) != (home.lat_deg, home.lon_deg)):
            frame = LocalNedFrame(home.lat_deg, home.lon_deg, params.guidance.projection)  # type: ignore[arg-type]
            intake.set_frame(frame)
        mission = mission_in_frame(geo, frame.to_ned)
        if self.mission is None or self.mission != mission:  # a new mission starts from its first item
            self.state = replace(self.state, progress=type(self.state.progress)())
        self.mission = mission

    def _on_reset(self, alpha: float) -> None:
        intake, params = self._need()
        intake.reset(params.gps_filter.alpha if self.override else alpha)
        self.state = AutopilotState(progress=self.state.progress)

    def _on_alpha(self, alpha: float) -> None:
        intake, _ = self._need()
        if not self.override:
            intake.set_alpha(alpha)

    def _on_att(self, t_s: float, heading_rad: float, yaw_rate_rad_s: float, roll_rad: float, pitch_rad: float) -> None:
        self._need()[0].on_attitude(t_s, heading_rad, yaw_rate_rad_s, roll_rad, pitch_rad)

    def _on_ahrs(self, t_s: float, heading_rad: float, roll_rad: float, pitch_rad: float,
                 yaw_rate_rad_s: float | None) -> None:
        self._need()[0].on_ahrs(t_s, heading_rad, roll_rad, pitch_rad, yaw_rate_rad_s)

    def _on_accel(self, t_s: float, fwd_m_s2: float, stbd_m_s2: float) -> None:
        self._need()[0].on_accel(t_s, fwd_m_s2, stbd_m_s2)

    def _on_gps(self, t_s: float, lat_deg: float, lon_deg: float, speed_m_s: float | None) -> None:
        self._need()[0].on_fix(t_s, lat_deg, lon_deg, speed_m_s)

    def _on_ned(self, t_s: float, north_m: float, east_m: float, speed_m_s: float | None) -> None:
        self._need()[0].on_fix_ned(t_s, north_m, east_m, speed_m_s)

    def _on_scan(self, t_s: float, angles_ccw_deg: Any = None, ranges_m: Any = None) -> None:
        intake, params = self._need()
        if angles_ccw_deg is None:
            raise ReplayError(f"the scan at t = {t_s} s has no beams (its scan log is missing)")
        intake.take_scan(t_s, angles_ccw_deg, ranges_m, params.lidar_tilt.scan_delay_s)

    def _on_step(self, t_s: float, *recorded: Any) -> None:
        intake, params = self._need()
        rec = None
        if recorded:
            engaged, mode, port, stbd, desired, _n0, wp, arrived = recorded[:8]
            rec = RecordedStep(bool(engaged), str(mode), float(port), float(stbd), _float(desired), int(wp),
                               None if arrived is None else int(arrived))
        if self.mission is None:
            if rec is not None:
                raise ReplayError(f"the step at t = {t_s} s comes before any mission")
            return
        inputs = intake.inputs(t_s, params.estimation.position_source)
        if inputs is None:
            return  # no heading yet: the runtime takes no step either
        failsafe = replace(params.failsafe, use_lidar=self.use_lidar)
        self.state, out = autopilot_step(self.state, inputs, self.mission, params, failsafe)
        self._account(inputs, out, rec)

    # -- the report -------------------------------------------------------------------------------
    def _account(self, inputs: AutopilotInputs, out: AutopilotOutput, rec: RecordedStep | None) -> None:
        r = self.result
        t = inputs.t_s
        if r.first_t_s is None:
            r.first_t_s = t
        r.last_t_s = t
        matches = diff = None
        if rec is not None:
            matches, diff = compare_step(out, rec)
            r.compared += 1
            r.matching += int(matches)
            if diff is not None:
                r.max_heading_diff_deg = diff if r.max_heading_diff_deg is None else max(r.max_heading_diff_deg, diff)
            if not matches:
                r.differing += 1
                if len(r.differences) < FIRST_DIFFERENCES:
                    r.differences.append({"t_s": round(t, 3), "step": r.steps,
                                          "recorded": _decision(rec), "replayed": _decision(out)})
            if rec.arrived_at is not None and self.mission is not None:
                r.recorded_arrivals.append({"t_s": round(t, 3), "waypoint": self._seq(rec.arrived_at)})
        if out.mode != self.prev_mode:
            r.mode_changes.append({"t_s": round(t, 3), "mode": out.mode})
            self.prev_mode = out.mode
        if out.arrived_at is not None:
            r.arrivals.append({"t_s": round(t, 3), "waypoint": self._seq(out.arrived_at)})
        if inputs.north_m is not None and inputs.east_m is not None:
            r.trail.append((t, inputs.north_m, inputs.east_m))
        plan = out.plan
        r.decisions.append((
            round(t, 3), out.mode, _r(inputs.north_m), _r(inputs.east_m), _r(inputs.heading_deg, 2),
            _r(out.desired_heading_deg, 2), _r(out.zone_bearing_deg, 2), "" if plan is None else len(plan.zones),
            _r(out.nearest_obstacle_m), out.waypoint_index, _r(out.thrust.port_pct, 2), _r(out.thrust.stbd_pct, 2),
            "" if rec is None else rec.mode, "" if rec is None else _r(rec.port_pct, 2),
            "" if rec is None else _r(rec.stbd_pct, 2), "" if matches is None else int(matches)))
        step = ReplayStep(r.steps, inputs, out, rec, matches, diff)
        r.steps += 1
        if self._keep(step):
            r.kept = step
        if self.on_step is not None:
            self.on_step(step, self)

    def _seq(self, step_index: int) -> int:
        """The mission item number of a mission step (1: the first after home)."""
        assert self.mission is not None
        steps = self.mission.steps
        return steps[step_index].seq if steps else step_index + 1

    def _keep(self, step: ReplayStep) -> bool:
        kept = self.result.kept
        if step.out.plan is None:
            return False
        if kept is None:
            return True
        if self.at_t_s is not None:
            return abs(step.inputs.t_s - self.at_t_s) < abs(kept.inputs.t_s - self.at_t_s)
        near, best = step.out.nearest_obstacle_m, kept.out.nearest_obstacle_m
        return near is not None and (best is None or near < best)


def replay_records(records: Iterable[Sequence[Any]], params: CompanionParams | None = None,
                   mission: Mission | None = None, frame: LocalNedFrame | None = None, use_lidar: bool = True,
                   at_t_s: float | None = None,
                   on_step: Callable[[ReplayStep, Any], None] | None = None) -> ReplayResult:
    """Replay ``records`` (replay-log records, scans with their beams) and report.

    Parameters
    ----------
    records : iterable of sequences
        ``[kind, ...]`` as in :mod:`companion.io.replay_log`, ``scan`` records carrying
        ``(t_s, angles_ccw_deg, ranges_m)``; ``step`` records may carry no recorded
        decision (a ROS bag): the step is then only computed.
    params : CompanionParams, optional
        The tuning to replay with, for the whole recording (default: the recorded ones,
        changes included).
    mission : Mission, optional
        The mission in the local frame, instead of the recorded ones (a ROS bag).
    frame : LocalNedFrame, optional
        The local frame of fixes when no recorded mission sets it (a ROS bag).
    use_lidar : bool
        Whether a silent LiDAR is a failsafe (a recorded ``start`` says it).
    at_t_s : float, optional
        Keep the step nearest this time (with a plan) in ``kept``; default: the step
        with the closest obstacle.
    on_step : callable, optional
        ``on_step(step, replayer)`` after each step (pacing, a live view).

    Raises
    ------
    ReplayError
        Samples before any parameters, a recorded step before any mission, a malformed
        record (naming its number).
    """
    replayer = _Replayer(params, mission, frame, use_lidar, at_t_s, on_step)
    for number, record in enumerate(records, start=1):
        replayer.take(number, record)
    result = replayer.result
    result.mission, result.params = replayer.mission, replayer.params
    return result


def result_dict(result: ReplayResult, source: str) -> dict[str, Any]:
    """The JSON object of ``companion replay --json``."""
    rate = result.same_command_rate
    heading = result.max_heading_diff_deg
    return {
        "source": source,
        "steps": result.steps,
        "duration_s": round(result.duration_s, 3),
        "same_command_rate": None if rate is None else round(rate, 6),
        "max_heading_diff_deg": None if heading is None else round(heading, 6),
        "mode_changes": result.mode_changes,
        "arrivals": result.arrivals,
        "recorded_arrivals": result.recorded_arrivals if result.compared else None,
        "differing_steps": result.differing if result.compared else None,
        "first_differences": result.differences,
        "tolerance": {"thrust_pct": THRUST_TOLERANCE_PCT, "heading_deg": HEADING_TOLERANCE_DEG},
        "truncated": result.truncated,
    }


__all__ = ["DECISION_COLUMNS", "HEADING_TOLERANCE_DEG", "THRUST_TOLERANCE_PCT", "RecordedStep", "ReplayError", "ReplayResult",
           "ReplayStep", "compare_step", "replay_records", "result_dict", "result_text"]



def result_text(d: dict[str, Any], name: str) -> str:
    """The human summary of ``companion replay``: a few lines and the first differing steps."""
    out = [f"replay of {name} ({d['source']}): {d['steps']} steps over {d['duration_s']:.1f} s of recording"]
    rate = d["same_command_rate"]
    if rate is None:
        out.append("open loop: a bag holds no commands; the decisions below are computed on its sensor stream")
    else:
        tol = d["tolerance"]
        same = d["steps"] - (d["differing_steps"] or 0)
        heading = d["max_heading_diff_deg"]
        out.append(f"same command as recorded: {same} of {d['steps']} steps ({100.0 * rate:.1f} %; mode equal, "
                   f"thrust within {tol['thrust_pct']:g} % per side, desired heading within {tol['heading_deg']:g} deg)")
        out.append("largest desired-heading difference: " + ("none compared" if heading is None else f"{heading:.3f} deg"))
    changes = d["mode_changes"]
    shown = " -> ".join(f"{c['mode']} {c['t_s']:.1f} s" for c in changes[:12])
    out.append(f"modes ({len(changes)} changes): {shown}" + (" ..." if len(changes) > 12 else ""))

    def arrivals(items: list[dict[str, Any]]) -> str:
        return ", ".join(f"{a['waypoint']} at {a['t_s']:.1f} s" for a in items) or "none"

    line = f"waypoints reached: {arrivals(d['arrivals'])}"
    if d.get("recorded_arrivals") is not None:
        line += f" (recorded: {arrivals(d['recorded_arrivals'])})"
    out.append(line)
    if d["first_differences"]:
        out.append("first differing steps (recorded -> replayed):")
        for diff in d["first_differences"]:
            a, b = diff["recorded"], diff["replayed"]

            def fmt(x: dict[str, Any]) -> str:
                hdg = "-" if x["desired_heading_deg"] is None else f"{x['desired_heading_deg']:.1f}"
                return f"{x['mode']} {x['port_pct']:+.1f}/{x['stbd_pct']:+.1f} % hdg {hdg}"

            out.append(f"  t = {diff['t_s']:8.2f} s  {fmt(a)}  ->  {fmt(b)}")
    if d.get("truncated"):
        out.append("warning: the recording ends early (the run was stopped abruptly): replayed up to there")
    return "\n".join(out)
