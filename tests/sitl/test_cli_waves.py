"""``boat-sitl --waves`` and ``--water-returns``: parsed into the simulation's config, bad values refused."""
from __future__ import annotations

import pytest

from sitl.boat_model import WaveParams
from sitl.cli import _config, _UsageError, build_parser


def test_waves_and_water_returns_reach_the_config() -> None:
    cfg = _config(build_parser().parse_args(["--waves", "8:3", "--water-returns", "0.3"]))
    assert cfg.waves == WaveParams(roll_amplitude_deg=8.0, pitch_amplitude_deg=8.0, period_s=3.0)
    assert cfg.lidar_water_returns == 0.3
    calm = _config(build_parser().parse_args([]))
    assert calm.waves == WaveParams() and calm.lidar_water_returns == 0.0
    assert _config(build_parser().parse_args(["--waves", "5"])).waves.period_s == 2.5


@pytest.mark.parametrize("args", [["--waves", "50"], ["--waves", "5:0"], ["--waves", "a"], ["--waves", "1:2:3"],
                                  ["--water-returns", "1.5"], ["--water-returns", "x"]])
def test_bad_waves_are_refused(args: list[str]) -> None:
    with pytest.raises(_UsageError, match=args[0]):
        build_parser().parse_args(args)
