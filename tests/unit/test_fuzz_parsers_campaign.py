"""The fuzz campaign's script (benchmarks/fuzz_parsers.py) on 200 streams per parser.

The campaign itself (100 000 streams per parser) is not a CI test; this runs the same
generators and parsers small, so that the script cannot rot, and checks what must hold
at any size: nothing escapes a parser, and the parsers with a checksum recover every
good frame (MAVLink, NMEA) or nearly (WitMotion's 8-bit sum; RPLidar nodes carry no
checksum).
The greedy in-order matcher is checked on cases worked out by hand.
"""
from __future__ import annotations

import importlib.util
import json
import random
import sys
from pathlib import Path
from types import ModuleType

import pytest

from drivers.rplidar import RplidarNodeParser

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "fuzz_parsers.py"


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("fuzz_parsers", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_parsers"] = module
    spec.loader.exec_module(module)
    return module


fp = _load()

#: Lowest recovery on 200 streams, seeds 0..9: MAVLink and NMEA 100 % (CRC-16, XOR
#: checksum per line), WitMotion 99.7 % (an 8-bit sum: 1 junk window in 256 passes and can
#: cover the next packet), RPLidar nodes and capsules 80-90 % (no checksum on a node; a
#: capsule's angles need the capsule after it).
LEAST_RECOVERED = {"mavlink": 0.999, "nmea": 0.999, "wit": 0.99, "rplidar": 0.7, "rplidar-express": 0.65}


@pytest.mark.parametrize("name", list(fp.PROTOCOLS))
def test_200_streams_per_parser_nothing_escapes(name: str) -> None:
    fig = fp.campaign(name, 200, seed=7)
    assert fig.streams == 200
    assert fig.exceptions == 0, fig.first_errors
    assert fig.frames_injected > 500 and fig.damage_pieces > 300  # the streams hold frames and damage
    assert fig.frames_recovered >= LEAST_RECOVERED[name] * fig.frames_injected


def test_the_column_and_node_paths_of_the_lidar_parser_agree_on_fuzzed_streams() -> None:
    proto = fp.RplidarNodes()
    rng = random.Random(3)
    for _ in range(100):
        stream = fp.make_stream(rng, proto)
        by_node = RplidarNodeParser()
        nodes = [n for chunk in stream.chunks for n in by_node.feed(chunk)] + by_node.flush()
        assert proto.run(stream.chunks) == [fp._node_frame(n.angle_cw_deg, n.range_m, n.quality, n.start_flag)
                                            for n in nodes]


def test_random_bytes_are_not_a_frame() -> None:
    """A random-only stream injects nothing; a MAVLink parser finds no good frame in it."""
    proto = fp.Mavlink()
    rng = random.Random(11)
    data = rng.randbytes(5000)
    assert [g for g in proto.run([data]) if g not in {f for f, _ in proto.tail(rng, 0)}] == []


@pytest.mark.parametrize(("injected", "got", "expected"), [
    (["a", "b", "c"], ["a", "b", "c"], (3, 0)),
    (["a", "b", "c"], ["x", "b", "c"], (2, 1)),  # a lost, and a frame that was never sent
    (["a", "b", "c"], ["c", "a", "b"], (2, 0)),  # out of order: c before a does not count
    (["a", "a", "b"], ["a", "b"], (2, 0)),
    ([], ["t"], (0, 0)),  # the tail's frame is neither recovered nor spurious
])
def test_the_matcher(injected: list[str], got: list[str], expected: tuple[int, int]) -> None:
    assert fp.match(injected, got, tail=["t"]) == expected


def test_the_command_line_prints_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert fp.main(["--streams", "20", "--seed", "1", "--parsers", "wit,mavlink", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["parsers"]) == {"wit", "mavlink"} and out["streams"] == 20
    assert out["parsers"]["wit"]["exceptions"] == 0 and out["parsers"]["wit"]["streams"] == 20
    assert fp.main(["--parsers", "nope"]) == 2
