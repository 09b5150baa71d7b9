"""The RPLidar client's bulk path decodes exactly what the per-node path decodes.

``RplidarNodeParser.feed_columns`` / ``ScanAssembler.push_columns`` (numpy, used by
``RplidarClient.iter_scans``) against ``feed`` / ``push`` (one node at a time): the same
nodes, counters and revolutions on clean streams, damaged streams and any chunking.
"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from drivers.rplidar import NodeColumns, RplidarNodeParser, ScanAssembler

PROPERTY = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _node(angle_deg: float, range_m: float, quality: int = 47, start: bool = False) -> bytes:
    q6 = int(round(angle_deg * 64.0)) % (360 * 64)
    dist_q2 = 0 if math.isnan(range_m) else int(round(range_m * 4000.0))
    b0 = (quality << 2) | ((0 if start else 1) << 1) | int(start)
    return bytes((b0,)) + ((q6 << 1) | 1).to_bytes(2, "little") + dist_q2.to_bytes(2, "little")


def _revolutions(n_rev: int, beams: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    out = bytearray()
    for _ in range(n_rev):
        for i in range(beams):
            r = float(rng.uniform(0.15, 12.0)) if rng.random() > 0.2 else math.nan
            out += _node(i * 360.0 / beams, r, int(rng.integers(0, 64)), start=i == 0)
    return bytes(out)


def _columns_equal(a: NodeColumns, b: NodeColumns) -> None:
    for x, y in zip(a, b, strict=True):
        assert_array_equal(x, y)


def _both(chunks: list[bytes]) -> tuple[RplidarNodeParser, RplidarNodeParser, NodeColumns, NodeColumns]:
    one, bulk = RplidarNodeParser(), RplidarNodeParser()
    nodes = []
    parts = []
    for chunk in chunks:
        nodes += one.feed(chunk)
        parts.append(bulk.feed_columns(chunk))
    return one, bulk, NodeColumns.of_nodes(nodes), NodeColumns.concat(parts)


def test_a_clean_revolution_decodes_to_its_angles_and_ranges() -> None:
    data = _node(0.0, 1.0, start=True) + _node(90.0, 2.5) + _node(180.0, math.nan) + _node(270.0, 0.25)
    cols = RplidarNodeParser(max_step_deg=100.0).feed_columns(data)
    assert_array_equal(cols.angle_cw_deg, [0.0, 90.0, 180.0, 270.0])
    assert_array_equal(cols.range_m[[0, 1, 3]], [1.0, 2.5, 0.25])
    assert math.isnan(cols.range_m[2])
    assert_array_equal(cols.start_flag, [True, False, False, False])
    assert_array_equal(cols.quality, [47, 47, 47, 47])


@PROPERTY
@given(st.integers(0, 2**31), st.integers(1, 4), st.sampled_from([12, 90, 360]),
       st.lists(st.tuples(st.integers(0, 100_000), st.binary(min_size=0, max_size=7)), max_size=6),
       st.lists(st.integers(0, 100_000), max_size=12))
def test_bulk_and_per_node_paths_agree(seed: int, n_rev: int, beams: int, damage: list[tuple[int, bytes]],
                                       cuts: list[int]) -> None:
    data = bytearray(_revolutions(n_rev, beams, seed))
    for at, junk in damage:  # insert noise or drop bytes
        i = at % (len(data) + 1)
        if junk:
            data[i:i] = junk
        else:
            del data[i:i + 3]
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    chunks = [bytes(data[a:b]) for a, b in zip(points, points[1:]) if b > a]
    one, bulk, nodes, cols = _both(chunks)
    _columns_equal(nodes, cols)
    assert (one.nodes_ok, one.nodes_bad, one.bytes_skipped) == (bulk.nodes_ok, bulk.nodes_bad, bulk.bytes_skipped)
    a, b = ScanAssembler(), ScanAssembler()
    scans_a = a.push([n for n in RplidarNodeParser().feed(bytes(data))])
    scans_b = b.push_columns(RplidarNodeParser().feed_columns(bytes(data)))
    assert len(scans_a) == len(scans_b)
    for x, y in zip(scans_a, scans_b):
        for u, v in zip(x, y, strict=True):
            assert_array_equal(u, v)
    assert a.nodes_dropped == b.nodes_dropped


def test_revolutions_come_out_when_the_next_starts() -> None:
    data = _revolutions(3, 90, 7)
    assembler = ScanAssembler()
    scans = assembler.push_columns(RplidarNodeParser().feed_columns(data))
    assert len(scans) == 2  # the third ends when a fourth starts
    assert all(len(s.angle_cw_deg) == 90 for s in scans)
    assert_array_equal(scans[0].angle_cw_deg, np.arange(90) * 4.0)
    assert scans[0].quality.dtype == np.int16
