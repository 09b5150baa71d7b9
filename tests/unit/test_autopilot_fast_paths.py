"""The control step's fast paths change nothing: the same outcomes, the same objects.

The closed-loop outcomes below were recorded from the control step as it was before its
fast paths (plain constructors, one call per stage).  The objects the fast constructors build must be those
of the public constructors: the same class and fields, equal, with the same ``repr`` and
hash, immutable and picklable.
"""
from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from companion.planning.colregs import Encounter
from companion.autopilot import (AutopilotInputs, AutopilotOutput, AutopilotState, _new_output, _new_state,
                                 autopilot_step)
from companion.control import mixer, pid
from companion.control.mixer import ThrustCommand, ThrustLimits, mix_thrust
from companion.control.pid import HeadingGains, PidInputError, PidOutput, PidState, heading_pid_step
from companion.io.params import load_params
from companion.planning import guidance, mode
from companion.planning.guidance import (GuidanceOutput, Mission, MissionError, MissionProgress, Waypoint,
                                         guidance_step, guidance_values)
from companion.planning.mode import HeadingDecision, heading_choice, select_heading
from companion.types import FailsafeParams, clamp, frozen_constructor
from experiments.harness import run_scenario

#: (scenario, seed, time_s, min_clearance_m, path_length_m) of runs recorded before the fast paths
REFERENCE_RUNS = [
    ("towing-tank-1", 0, 34.2, 0.396, 34.95),
    ("kaboat", 0, 34.8, 0.354, 27.60),
    ("towing-tank-2", 1, 34.0, 0.422, 35.04),
]


@pytest.mark.parametrize("scenario, seed, time_s, min_clearance_m, path_length_m", REFERENCE_RUNS)
def test_closed_loop_runs_keep_their_outcome(scenario, seed, time_s, min_clearance_m, path_length_m):
    # The goal reached without a collision, in the recorded time and clearance and along
    # the recorded path, within what floating-point rounding on another machine could move.
    run = run_scenario(scenario, seed=seed, record=True)
    assert run.reached and run.collisions == 0
    assert run.time_s == pytest.approx(time_s, abs=1.0)
    assert run.min_clearance_m == pytest.approx(min_clearance_m, abs=0.05)
    assert run.path_length_m == pytest.approx(path_length_m, rel=0.03)


def test_a_seeded_run_repeats_exactly():
    a = run_scenario("towing-tank-1", seed=0, record=True)
    b = run_scenario("towing-tank-1", seed=0, record=True)
    assert a.time_s == b.time_s and a.min_clearance_m == b.min_clearance_m and a.modes == b.modes
    assert np.array_equal(a.north_m, b.north_m) and np.array_equal(a.heading_deg, b.heading_deg)


def _field_values(obj) -> tuple:
    return tuple(getattr(obj, f.name) for f in dataclasses.fields(obj))


def _assert_same_object(fast, public) -> None:
    assert type(fast) is type(public)
    assert fast == public and not fast != public
    assert repr(fast) == repr(public)
    assert all(a is b for a, b in zip(_field_values(fast), _field_values(public)))
    assert not hasattr(fast, "__dict__")
    restored = pickle.loads(pickle.dumps(fast))
    assert type(restored) is type(public) and restored == public
    first = dataclasses.fields(fast)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(fast, first, None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        delattr(fast, first)
    assert dataclasses.replace(fast) == public


THRUST = ThrustCommand(12.5, -3.0)
PID_OUT = PidOutput(7.0, -2.5, 6.0, 0.5, 0.5, False)
SAMPLES = [
    (ThrustCommand, (12.5, -0.0)),
    (ThrustCommand, (0, 100)),
    (PidState, (0.25, 3.5, -12.0, 359.0)),
    (PidState, (0.0, None, None, None)),
    (PidOutput, (100.0, 45.0, 67.5, 0.2, -1.0, True)),
    (GuidanceOutput, (MissionProgress(1, False), 123.0, 4.5, 0)),
    (HeadingDecision, ("avoid", 271.5, 1.25)),
    (AutopilotState, (MissionProgress(2, True), PidState(1.0, 2.0, 3.0, 4.0), 90.0, (1.0, -2.0), 5.0,
                      AutopilotState().tracks, None, 7.5, AutopilotState().colregs, 1.2)),
    (AutopilotOutput, ("waypoint", THRUST, 12.0, -3.0, 45.0, 7.0, PID_OUT, None, 8.0, 1, 3.25, None, None, 2, 5,
                       (Encounter("ais:1", "give-way", 1.0, 350.0),))),
    (AutopilotOutput, ("no-gps", THRUST, None, None, 0.0, 0.0, None, None, None, 0, None, None, None, 0, 0, ())),
]


@pytest.mark.parametrize("cls, values", SAMPLES, ids=[f"{c.__name__}-{i}" for i, (c, _) in enumerate(SAMPLES)])
def test_fast_constructor_builds_the_public_object(cls, values):
    fast = frozen_constructor(cls)(*values)
    public = cls(*values)
    _assert_same_object(fast, public)
    assert hash(fast) == hash(public)


def test_module_constructors_are_the_fast_paths_of_their_classes():
    for make, cls in ((_new_state, AutopilotState), (_new_output, AutopilotOutput), (pid._new_pid_state, PidState),
                      (pid._new_pid_output, PidOutput), (mixer._new_thrust_command, ThrustCommand),
                      (guidance._new_guidance_output, GuidanceOutput), (mode._new_heading_decision, HeadingDecision)):
        values = next(v for c, v in SAMPLES if c is cls)
        _assert_same_object(make(*values), cls(*values))


def test_fast_constructor_takes_every_field_positionally():
    make = frozen_constructor(PidState)
    with pytest.raises(TypeError):
        make(1.0, 2.0)  # no defaults
    with pytest.raises(TypeError):
        make(integral_deg_s=1.0, prev_t_s=2.0, prev_error_deg=3.0, prev_heading_deg=4.0)


@dataclasses.dataclass(frozen=True)
class _NoSlots:
    x: float


@dataclasses.dataclass(slots=True)
class _NotFrozen:
    x: float


@dataclasses.dataclass(frozen=True, slots=True)
class _Derived:
    x: float
    y: float = dataclasses.field(init=False, default=0.0)


@pytest.mark.parametrize("cls", [FailsafeParams, Waypoint, HeadingGains, ThrustLimits, _NoSlots, _NotFrozen, _Derived,
                                 dict])
def test_fast_constructor_refuses_what_it_would_not_build_faithfully(cls):
    # A __post_init__ (validation) would be skipped; without frozen slots there is nothing to gain.
    with pytest.raises(TypeError):
        frozen_constructor(cls)


def test_clamp_is_min_of_max_to_the_object():
    values = [0, 1, -1, 0.0, -0.0, 0.5, -2.5, 1e308, math.inf, -math.inf, math.nan, 3, -3.0, 100, -100.0]
    for value in values:
        for low in values:
            for high in values:
                # both give back one of the arguments: the same one (signed zeros and NaN included)
                assert clamp(value, low, high) is min(max(value, low), high)


def _random_numbers(rng, n):
    special = [0, 1, 0.0, -0.0, 180.0, -180.0, 360.0, math.inf, -math.inf, math.nan]
    out = []
    for _ in range(n):
        r = rng.random()
        out.append(special[int(rng.integers(len(special)))] if r < 0.2 else float(rng.normal(0.0, 200.0)))
    return out


def test_tuple_variants_give_the_public_functions_fields():
    rng = np.random.default_rng(3)
    mission = Mission((Waypoint(5.0, 0.0), Waypoint(5.0, 5.0, 1.0), Waypoint(0.0, 0.0)))
    for _ in range(2000):
        progress = MissionProgress(int(rng.integers(0, 3)), bool(rng.random() < 0.1))
        north, east = (float(v) for v in rng.uniform(-2.0, 7.0, 2))
        step = guidance_step(progress, mission, north, east, 2.5)
        assert type(step) is GuidanceOutput
        assert _field_values(step) == guidance_values(progress, mission, north, east, 2.5)
    with pytest.raises(MissionError, match="waypoint index 3 outside a mission of 3"):
        guidance_step(MissionProgress(3), mission, 0.0, 0.0)
    with pytest.raises(MissionError, match="arrival radius must be > 0 m, got 0.0"):
        guidance_step(MissionProgress(0), mission, 0.0, 0.0, 0.0)

    class Plan:
        def __init__(self, nearest, bearing, n_in_range):
            self.nearest_obstacle_m, self.desired_bearing_deg = nearest, bearing
            self.obstacle_in_range = n_in_range > 0

    for heading, goal, nearest, bearing in zip(*(iter(_random_numbers(rng, 4000)),) * 4):
        plan = None if rng.random() < 0.3 else Plan(nearest, None if rng.random() < 0.3 else bearing,
                                                   int(rng.integers(0, 2)))
        goal = None if rng.random() < 0.2 else goal
        decision = select_heading(plan, heading, goal)
        assert type(decision) is HeadingDecision
        assert repr(_field_values(decision)) == repr(heading_choice(plan, heading, goal))


def test_public_errors_are_unchanged():
    gains = HeadingGains()
    for args, message in (((math.nan, 0.0, 0.0), "target_deg must be finite, got nan"),
                          ((0.0, math.inf, math.nan), "heading_deg must be finite, got inf"),
                          ((0.0, 0.0, -math.inf), "t_s must be finite, got -inf")):
        with pytest.raises(PidInputError, match=message):
            heading_pid_step(PidState(), *args, gains)
    with pytest.raises(PidInputError, match="time went backwards"):
        heading_pid_step(PidState(0.0, 2.0, 0.0, 0.0), 10.0, 0.0, 1.0, gains)
    with pytest.raises(mixer.MixerInputError, match="n0 and n must be finite, got n0 = nan, n = 0.0"):
        mix_thrust(math.nan, 0.0)


def test_step_outputs_are_plain_dataclass_objects():
    params = load_params()
    mission = Mission.from_points([(6.0, 0.0)])
    angles = np.arange(360.0)
    ranges = np.full(360, np.nan)
    ranges[10:20] = 3.0
    state = AutopilotState()
    for k in range(5):
        inputs = AutopilotInputs(0.1 * k, 0.1 * k, 0.0, 5.0, 1.0, (angles, ranges), 0.0, 0.0, 0.3, 0.3, 0.5, -0.5)
        state, out = autopilot_step(state, inputs, mission, params)
        _assert_same_object(state, AutopilotState(*_field_values(state)))
        _assert_same_object(out.pid, PidOutput(*_field_values(out.pid)))
        _assert_same_object(out.thrust, ThrustCommand(*_field_values(out.thrust)))
        public_out = AutopilotOutput(*_field_values(out))
        assert type(out) is AutopilotOutput and repr(out) == repr(public_out)
        assert all(a is b for a, b in zip(_field_values(out), _field_values(public_out)))
    state, out = autopilot_step(state, AutopilotInputs(1.0, None, None, 5.0), mission, params)
    assert out.mode == "no-gps" and state.pid == PidState() and state.last_desired_deg is not None
