"""The RPLidar client on a noisy line: revolutions are whole or not at all.

The SITL's RPLidar encoder writes standard-scan nodes of a scene with an obstacle ahead;
the bytes pass through the soak's noisy line (``experiments.soak.corrupter``: flipped,
dropped and doubled bytes, chunks cut short) and the client's parser and assembler read
them.  Before, a damaged node that passed the checks could cut a revolution in two, and
the half without the obstacle went to the planner as open water.
"""
from __future__ import annotations

import numpy as np
import pytest

from drivers.rplidar import NodeColumns, RplidarNodeParser, ScanAssembler, encode_request
from experiments.soak import corrupter
from sitl.serial_devices.rplidar import RplidarDevice

ANGLES = np.arange(360.0)
AHEAD = (ANGLES > 340.0) | (ANGLES < 20.0)  # 39 beams
RANGES = np.where(AHEAD, 2.0, 8.0)


def _scans(byte_prob: float, revolutions: int = 200, seed: int = 1):
    dev = RplidarDevice()
    dev.feed(encode_request(0x20))  # SCAN
    parser, asm = RplidarNodeParser(), ScanAssembler()
    noisy = corrupter(seed, byte_prob)
    scans = []
    for _ in range(revolutions):
        data = dev.scan_bytes(ANGLES, RANGES)
        scans += asm.push_columns(parser.feed_columns(noisy(data) if byte_prob else data))
    return scans, asm


@pytest.mark.parametrize("byte_prob", [0.001, 0.003])
def test_no_revolution_reaches_the_planner_without_the_obstacle_ahead(byte_prob: float) -> None:
    scans, asm = _scans(byte_prob)
    assert scans, "every revolution dropped"
    for s in scans:
        ahead = (s.angle_cw_deg > 340.0) | (s.angle_cw_deg < 20.0)
        assert int((ahead & (s.range_m < 2.5)).sum()) >= 15  # most of the obstacle's 39 beams
        gaps = np.diff(np.append(np.sort(s.angle_cw_deg), np.sort(s.angle_cw_deg)[0] + 360.0))
        assert gaps.max() <= 30.0 + 1e-9  # whole: no sector missing
    # and most revolutions still come through (0.1 %: ~2 damaged bytes a revolution)
    assert len(scans) >= (0.7 if byte_prob == 0.001 else 0.4) * 200
    assert asm.revolutions_dropped > 0


def test_a_clean_line_gives_every_revolution_whole() -> None:
    scans, asm = _scans(0.0)
    assert len(scans) == 199 and asm.revolutions_dropped == 0  # the first completes when the second starts
    assert all(s.angle_cw_deg.size == 360 for s in scans)


def test_a_wrap_away_from_zero_does_not_cut_a_revolution() -> None:
    asm = ScanAssembler()
    angles = np.arange(0.0, 360.0, 1.0)
    start = np.zeros(360, dtype=bool)
    start[0] = True
    ranges = np.full(360, 5.0)
    q = np.full(360, 47)
    asm.push_columns(NodeColumns(start, q, angles, ranges))
    # the second revolution carries one damaged node at 350 deg among those near 100 deg
    bad = angles.copy()
    bad[100] = 350.0
    out = asm.push_columns(NodeColumns(start, q, bad, ranges))
    out += asm.push_columns(NodeColumns(start[:1], q[:1], angles[:1], ranges[:1]))
    assert [s.angle_cw_deg.size for s in out] == [360, 360]  # not 101 + 259


def test_a_revolution_with_a_missing_sector_is_dropped() -> None:
    asm = ScanAssembler()
    start = np.zeros(360, dtype=bool)
    start[0] = True
    angles = np.arange(0.0, 360.0, 1.0)
    full = NodeColumns(start, np.full(360, 47), angles, np.full(360, 5.0))
    keep = (angles < 100.0) | (angles > 160.0)  # 60 deg of nodes lost
    partial = NodeColumns(start[keep], np.full(int(keep.sum()), 47), angles[keep], np.full(int(keep.sum()), 5.0))
    out = asm.push_columns(full) + asm.push_columns(partial) + asm.push_columns(full) + asm.push_columns(full)
    assert [s.angle_cw_deg.size for s in out] == [360, 360]  # the first and the third; the partial one dropped
    assert asm.revolutions_dropped == 1 and asm.nodes_dropped == int(keep.sum())
