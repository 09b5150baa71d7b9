"""Running a mission as ArduPilot's AUTO runs it: waypoints, holds, speeds, jumps, home.

A pure core: :func:`mission_values` takes where the boat is in the mission
(:class:`~companion.planning.guidance.MissionProgress`), its position and the time, and
gives the target to steer at and what happened in this step.  The cycle, as AP_Mission
and Rover's mode AUTO do it:

- a *navigation* step (``waypoint``, ``loiter_time``, ``loiter_unlim``, ``rtl``) is the
  target until it is done: a waypoint when the boat is inside its acceptance radius; a
  loiter-time after the boat has stayed ``hold_s`` from the moment it first came inside
  the radius; a loiter-unlimited never; a return-to-launch when the boat is home, which
  completes the mission;
- then the *do* steps up to the next navigation step run at once: ``speed`` sets the
  speed for the legs that follow, ``set_home`` moves home, and ``jump`` sends the mission
  back to its target ``repeat`` more times (-1: forever) before it carries on past it.

At most one navigation step is finished per call, so each arrival is reported.
:func:`plan_route` runs the same core over the plan with the boat placed on each target
in turn, for a listing of the legs before the boat goes out.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from math import hypot

from companion.planning.guidance import (NAV_KINDS, Mission, MissionError, MissionProgress, MissionStep, Waypoint,
                                         bearing_to_deg)
from companion.types import frozen_constructor

# MAV_CMD numbers of the items a boat runs (common.xml)
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_SPLINE_WAYPOINT = 82
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
RUN_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_SPLINE_WAYPOINT,
                DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME)
POSITIONAL_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_SPLINE_WAYPOINT)
MAX_DO_STEPS = 10_000  # do steps run between two navigation steps before the plan counts as a loop without an end


@dataclass(frozen=True, slots=True)
class ItemNed:
    """A mission item the boat runs, its position in the local NED frame (m).

    ``north_m``/``east_m`` are None for an item without a position, and for a
    navigation item at 0°, 0°, which ArduPilot takes as "where the vehicle is"
    (Location::sanitize): the previous point.
    """

    seq: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    north_m: float | None = None
    east_m: float | None = None


def mission_from_items(items: tuple[ItemNed, ...] | list[ItemNed], home_ned_m: tuple[float, float] = (0.0, 0.0),
                       keep_in_ned_m: tuple[tuple[float, float], ...] = ()) -> Mission:
    """The :class:`Mission` of the items a boat runs (commands in :data:`RUN_COMMANDS`).

    NAV_WAYPOINT and NAV_SPLINE_WAYPOINT become waypoints (param2: acceptance radius, 0:
    the default); NAV_LOITER_TIME holds param1 seconds inside radius param3;
    NAV_LOITER_UNLIM holds (radius param3); NAV_RETURN_TO_LAUNCH goes home;
    DO_CHANGE_SPEED sets param2 m/s (-1 or 0: unchanged); DO_JUMP goes to item param1
    param2 more times (-1: forever); DO_SET_HOME (param1 = 1: where the boat is, else the
    item's position).  A jump to an item not kept goes to the next kept item after it.
    """
    steps: list[MissionStep] = []
    seqs = [it.seq for it in items]
    prev: tuple[float, float] | None = None
    pending_jumps: list[tuple[int, int]] = []  # (step index, target seq)
    for it in items:
        cmd = it.command
        point = None
        if cmd in POSITIONAL_COMMANDS:
            if it.north_m is None or it.east_m is None:
                if prev is None:
                    raise MissionError(f"item {it.seq} is at 0°, 0° (no position set) and has no point before it")
                n, e = prev
            else:
                n, e = it.north_m, it.east_m
            prev = (n, e)
            r = it.param3 if cmd in (NAV_LOITER_TIME, NAV_LOITER_UNLIM) else it.param2
            point = Waypoint(n, e, abs(r) if r and abs(r) > 0.0 else None)  # a loiter's radius may be signed (direction)
        if cmd in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT):
            steps.append(MissionStep("waypoint", it.seq, point))
        elif cmd == NAV_LOITER_TIME:
            steps.append(MissionStep("loiter_time", it.seq, point, hold_s=max(0.0, it.param1)))
        elif cmd == NAV_LOITER_UNLIM:
            steps.append(MissionStep("loiter_unlim", it.seq, point))
        elif cmd == NAV_RETURN_TO_LAUNCH:
            steps.append(MissionStep("rtl", it.seq))
            prev = home_ned_m
        elif cmd == DO_CHANGE_SPEED:
            steps.append(MissionStep("speed", it.seq, speed_m_s=it.param2 if it.param2 > 0.0 else None))
        elif cmd == DO_JUMP:
            pending_jumps.append((len(steps), int(round(it.param1))))
            steps.append(MissionStep("jump", it.seq, repeat=max(-1, int(round(it.param2)))))
        elif cmd == DO_SET_HOME:
            here = int(round(it.param1)) == 1 or it.north_m is None or it.east_m is None
            steps.append(MissionStep("set_home", it.seq, None if here else Waypoint(it.north_m, it.east_m)))  # type: ignore[arg-type]
        else:
            raise MissionError(f"item {it.seq}: command {cmd} is not one a boat runs")
    for k, target_seq in pending_jumps:
        later = [i for i, s in enumerate(steps) if s.seq >= target_seq]
        if target_seq < 0 or target_seq > max(seqs, default=0) or not later:
            raise MissionError(f"item {steps[k].seq}: DO_JUMP to item {target_seq}, which is not in the mission")
        steps[k] = replace(steps[k], jump_to=later[0])
    points = tuple(Waypoint(*home_ned_m) if s.kind == "rtl" or s.point is None else s.point for s in steps
                   if s.kind in ("waypoint", "loiter_time", "loiter_unlim", "rtl"))
    if not points:
        raise MissionError("no item to navigate to (waypoint, loiter or return to launch)")
    return Mission(points, keep_in_ned_m, tuple(steps), home_ned_m)


@dataclass(frozen=True, slots=True)
class MissionValues:
    """What :func:`mission_values` found at one step.

    ``target`` is the point steered at (None once the mission is complete), with its
    ``radius_m``, ``distance_m`` and ``bearing_deg`` (clockwise from north);
    ``arrived_at`` the step index reached in this call (a waypoint, a loiter's circle,
    home), ``finished_at`` a loiter whose hold ended in this call, ``left`` the point the
    next leg starts from (set when a step was finished); ``holding``: keep station at
    ``target``; ``stop_at_target``: the boat must stop there (a loiter, or the last
    point); ``speed_m_s``: the speed set by DO_CHANGE_SPEED, None for the boat's own.
    """

    progress: MissionProgress
    target: Waypoint | None
    radius_m: float | None
    distance_m: float | None
    bearing_deg: float | None
    arrived_at: int | None
    finished_at: int | None
    left: Waypoint | None
    holding: bool
    stop_at_target: bool
    speed_m_s: float | None


_values = frozen_constructor(MissionValues)


def _home(progress: MissionProgress, mission: Mission) -> Waypoint:
    n, e = progress.home_ned_m if progress.home_ned_m is not None else mission.home_ned_m
    return Waypoint(n, e)


def next_nav(progress: MissionProgress, mission: Mission, index: int, north_m: float, east_m: float) -> MissionProgress:
    """Run the do steps from step ``index`` up to the next navigation step (or the end).

    Returns the progress at that navigation step (its hold clock cleared), or complete.
    """
    steps = mission.steps
    speed, home, jumps = progress.speed_m_s, progress.home_ned_m, dict(progress.jumps)
    for _ in range(MAX_DO_STEPS):
        if index >= len(steps):
            break
        s = steps[index]
        if s.kind == "speed":
            speed = s.speed_m_s if s.speed_m_s is not None else speed
            index += 1
        elif s.kind == "set_home":
            home = (north_m, east_m) if s.point is None else (s.point.north_m, s.point.east_m)
            index += 1
        elif s.kind == "jump":
            done = jumps.get(index, 0)
            if s.repeat < 0 or done < s.repeat:
                jumps[index] = done + 1
                index = s.jump_to
            else:
                index += 1
        else:
            return MissionProgress(index, False, speed, None, tuple(sorted(jumps.items())), home)
    return MissionProgress(len(steps) - 1, True, speed, None, tuple(sorted(jumps.items())), home)


def _is_last(progress: MissionProgress, mission: Mission, index: int) -> bool:
    """Whether nothing is left to navigate to after the navigation step ``index``."""
    steps = mission.steps
    if index + 1 >= len(steps):
        return True
    if steps[index + 1].kind in NAV_KINDS:
        return False
    return next_nav(progress, mission, index + 1, 0.0, 0.0).complete


def mission_values(progress: MissionProgress, mission: Mission, north_m: float, east_m: float, t_s: float,
                   arrival_radius_m: float = 2.5, may_arrive: bool = True) -> MissionValues:
    """Advance through the mission at time ``t_s`` with the boat at (north, east), m.

    ``may_arrive`` False: the position is not to be trusted for arrivals (just reset to a
    GPS the filter had refused); the boat steers on it, but reaches nothing."""
    steps = mission.steps
    if progress.complete:
        return _values(progress, None, None, None, None, None, None, None, False, False, progress.speed_m_s)
    if not 0 <= progress.index < len(steps):
        raise MissionError(f"waypoint index {progress.index} outside a mission of {len(steps)}")
    s = steps[progress.index]
    if s.kind == "waypoint":  # the common case, on the way to a waypoint: nothing happens
        point = s.point
        radius = point.radius_m if point.radius_m is not None else arrival_radius_m  # type: ignore[union-attr]
        distance = hypot(point.north_m - north_m, point.east_m - east_m)  # type: ignore[union-attr]
        if radius > 0.0 and not (may_arrive and distance < radius):
            return _values(progress, point, radius, distance,
                           bearing_to_deg(north_m, east_m, point.north_m, point.east_m),  # type: ignore[union-attr]
                           None, None, None, False, _is_last(progress, mission, progress.index), progress.speed_m_s)
    if steps[progress.index].kind not in NAV_KINDS:
        progress = next_nav(progress, mission, progress.index, north_m, east_m)  # a plan that starts with do items
        if progress.complete:
            return _values(progress, None, None, None, None, None, None, None, False, False, progress.speed_m_s)
    arrived_at = finished_at = None
    left: Waypoint | None = None
    for _ in range(2):  # the current target, and the next one when the current is finished now
        index = progress.index
        s = steps[index]
        point = _home(progress, mission) if s.kind == "rtl" else s.point
        assert point is not None  # MissionStep checks it
        radius = point.radius_m if point.radius_m is not None else arrival_radius_m
        if not radius > 0.0:
            raise MissionError(f"arrival radius must be > 0 m, got {radius}")
        distance = hypot(point.north_m - north_m, point.east_m - east_m)
        inside = may_arrive and distance < radius
        holding = False
        finished = False
        if arrived_at is not None or finished_at is not None:
            pass  # a target just taken: judged at the next call
        elif s.kind == "waypoint":
            finished = inside
            arrived_at = index if inside else None
        elif s.kind == "rtl":
            if inside:
                return _values(replace(progress, complete=True), None, None, None, None, index, None, point,
                                     False, False, progress.speed_m_s)
        else:  # loiter_time, loiter_unlim: the clock starts on arrival inside the radius
            if progress.hold_since_s is None and inside:
                progress = replace(progress, hold_since_s=t_s)
                arrived_at = index
            if progress.hold_since_s is not None:
                holding = True
                if s.kind == "loiter_time" and t_s - progress.hold_since_s >= s.hold_s:
                    finished, holding, finished_at = True, False, index
        if finished:
            left = point
            progress = next_nav(progress, mission, index + 1, north_m, east_m)
            if progress.complete:
                return _values(progress, None, None, None, None, arrived_at, finished_at, left, False, False,
                                     progress.speed_m_s)
            continue
        loiter = s.kind == "loiter_time" or s.kind == "loiter_unlim"
        if loiter:
            holding = progress.hold_since_s is not None
        stop = loiter or _is_last(progress, mission, index)
        return _values(progress, point, radius, distance, bearing_to_deg(north_m, east_m, point.north_m, point.east_m),
                             arrived_at, finished_at, left, holding, stop, progress.speed_m_s)
    raise AssertionError("unreachable")  # pragma: no cover - the loop returns


@dataclass(frozen=True, slots=True)
class RouteLeg:
    """One leg of :func:`plan_route`: from a point to the target of step ``to_step``."""

    from_ned_m: tuple[float, float]
    to_ned_m: tuple[float, float]
    to_step: int
    to_seq: int
    to_kind: str
    distance_m: float
    speed_m_s: float | None  # set by DO_CHANGE_SPEED; None: the boat's own
    hold_s: float | None  # the hold at the target (loiter time); None: none
    after_jump: str = ""  # "jump at 7: 1 of 2" when a DO_JUMP was taken just before this leg


@dataclass(frozen=True, slots=True)
class Route:
    """The legs a mission makes the boat run, jumps unrolled.

    ``ends``: ``complete`` (ran to its end or home), ``repeats forever`` (a DO_JUMP with
    repeat -1: listed once round), ``holds until changed`` (a NAV_LOITER_UNLIM) or
    ``too long`` (more than the bound on legs).
    """

    legs: tuple[RouteLeg, ...]
    ends: str
    forever_jump_seq: int | None = None

    @property
    def length_m(self) -> float:
        return sum(leg.distance_m for leg in self.legs)

    @property
    def hold_s(self) -> float:
        return sum(leg.hold_s or 0.0 for leg in self.legs)


def plan_route(mission: Mission, start_ned_m: tuple[float, float] = (0.0, 0.0), max_legs: int = 10_000) -> Route:
    """The legs :func:`mission_values` runs, with the boat placed on each target in turn.

    The boat starts at ``start_ned_m`` (home).  A jump that repeats forever is followed
    up to where it is taken: its section is listed once.
    """
    steps = mission.steps
    progress = MissionProgress()
    here = start_ned_m
    t_s = 0.0
    legs: list[RouteLeg] = []
    forever = [k for k, s in enumerate(steps) if s.kind == "jump" and s.repeat < 0]
    pending: set[int] = set()  # jumps taken when the last target was finished
    while len(legs) < max_legs:
        before = dict(progress.jumps)
        if steps[progress.index].kind not in NAV_KINDS:
            progress = next_nav(progress, mission, progress.index, here[0], here[1])
        taken = dict(progress.jumps)
        jumped = [k for k, n in taken.items() if n > before.get(k, 0) or k in pending]
        pending = set()
        note = ", ".join(f"jump at {steps[k].seq}: {taken[k]} of "
                         f"{'forever' if steps[k].repeat < 0 else steps[k].repeat}" for k in sorted(jumped))
        again = [k for k in forever if taken.get(k, 0) >= 1]
        if again:
            return Route(tuple(legs), "repeats forever", steps[again[0]].seq)
        if progress.complete:
            return Route(tuple(legs), "complete")
        step: MissionStep = steps[progress.index]
        target = _home(progress, mission) if step.kind == "rtl" else step.point
        assert target is not None
        to = (target.north_m, target.east_m)
        legs.append(RouteLeg(here, to, progress.index, step.seq, step.kind, hypot(to[0] - here[0], to[1] - here[1]),
                             progress.speed_m_s, step.hold_s if step.kind == "loiter_time" else None, note))
        if step.kind == "loiter_unlim":
            return Route(tuple(legs), "holds until changed")
        here = to
        arrived_with = dict(progress.jumps)
        progress = mission_values(progress, mission, here[0], here[1], t_s).progress  # arrive (a hold starts)
        if step.kind == "loiter_time" and progress.index == steps.index(step) and not progress.complete:
            t_s += step.hold_s
            progress = mission_values(progress, mission, here[0], here[1], t_s).progress
        pending = {k for k, n in dict(progress.jumps).items() if n > arrived_with.get(k, 0)}  # taken on arrival
    return Route(tuple(legs), "too long")
