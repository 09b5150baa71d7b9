"""The track-error experiment (experiments/track_error.py) on single encounters."""
from __future__ import annotations

import pytest

from experiments.track_error import one_case


def test_a_crossing_vessel_is_tracked_within_the_goal_with_the_true_pose() -> None:
    # 1 m/s, first seen 6 m dead ahead, crossing (90 deg off the line to the boat)
    row = one_case(1.0, 6.0, 0.0, 90.0, 1.0, seed=0)
    assert row is not None
    assert row["first_seen_s"] == 0.0 and row["hits"] >= 15  # 21 scans in 2 s, a few lost to dropouts
    assert abs(row["speed_error_m_s"]) <= 0.15
    assert abs(row["course_error_deg"]) <= 15.0
    # the centre of a round object put on a rectangle seen side-on: within half its length
    assert row["position_error_m"] < 0.8


def test_a_bad_pose_option_is_refused() -> None:
    with pytest.raises(ValueError, match="pose must be one of"):
        one_case(1.0, 6.0, 0.0, 90.0, 1.0, seed=0, pose="lidar")


def test_the_boats_own_position_estimate_adds_to_the_error() -> None:
    # the same encounter placed by the navigation filter: the hull middle is off by the
    # filter's error (of the order of the GPS's metre), the velocity still near the truth
    exact = one_case(1.0, 6.0, 0.0, 90.0, 1.0, seed=3)
    filtered = one_case(1.0, 6.0, 0.0, 90.0, 1.0, seed=3, pose="kf")
    assert exact is not None and filtered is not None
    assert filtered["position_error_m"] > exact["position_error_m"]
    assert abs(filtered["speed_error_m_s"]) < 0.5 and abs(filtered["course_error_deg"]) < 45.0
