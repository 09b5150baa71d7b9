"""Fuzz campaign at scale: every byte parser of the companion against damaged streams.

    python benchmarks/fuzz_parsers.py [--streams N] [--seed S] [--parsers a,b] [--json]

Each parser gets ``N`` streams (default 100 000).  A stream is a run of good frames built
by the encoders the SITL uses for its devices (pymavlink's ``MAVLink`` for MAVLink), with
damage between them: random bytes, a good frame cut short, a good frame with 1-3 bytes
changed, or runs of the protocol's own start bytes (false starts).  One stream in ten is
random bytes only.  The stream then arrives in random chunks, as a UART or a socket
delivers it, and goes through the parser exactly as the driver feeds it.  A few good
frames follow (not counted), as on a live link, so that a false start in the last damage
is settled.

Counted per parser:

- ``exceptions``: exceptions that escaped the parser (must be 0; the first few are
  printed with the stream's seed);
- ``recovered_pct``: good frames that came out, in order (a greedy subsequence match), of
  those injected; ``spurious``: frames that came out but were never injected (damage
  that happens to pass the protocol's checks: a LiDAR node has no checksum);
- throughput: streams, MB and good frames per second of parsing (generation excluded).

Parsers: ``mavlink`` (:class:`companion.io.mavlink_link.ResyncingMAVLink`, pymavlink's
MAVLink 2 parser in robust mode as the companion's link uses it), ``nmea``
(:class:`drivers.nmea_gps.NmeaGpsParser`: GGA + RMC epochs, one fix each), ``rplidar``
(:meth:`drivers.rplidar.RplidarNodeParser.feed_columns`, standard-scan nodes, as the
client reads them), ``rplidar-express`` (:class:`drivers.rplidar.RplidarCapsuleParser`,
84-byte capsules), ``wit`` (:class:`drivers.wit_imu.WitPacketParser`, 11-byte packets).

One process: the parsers are single-threaded Python and the machine's two cores are
shared.  ``tests/unit/test_fuzz_parsers_campaign.py`` runs the same generators with 200
streams per parser so that this script cannot rot.  The figures measured are in
README.md ("Reliability").
"""
from __future__ import annotations

import argparse
import bisect
import json
import math
import random
import sys
import time
import traceback
from collections.abc import Callable, Hashable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from companion.io.mavlink_link import ResyncingMAVLink  # noqa: E402
from drivers.nmea_gps import NmeaGpsParser  # noqa: E402
from drivers.rplidar import RplidarCapsuleParser, RplidarNodeParser  # noqa: E402
from drivers.wit_imu import WitPacketParser  # noqa: E402
from sitl.serial_devices.nmea_gps import encode_gga, encode_rmc  # noqa: E402
from sitl.serial_devices.rplidar import encode_express_capsule, encode_rplidar_nodes  # noqa: E402
from sitl.serial_devices.wit_imu import encode_wit_packet  # noqa: E402

RANDOM_ONLY_SHARE = 0.1  # streams of random bytes only
MAX_GOOD_FRAMES = 12
MAX_CHUNK_BYTES = 300


@dataclass
class Stream:
    """One generated stream: its chunks, the keys of the good frames in it, and the tail."""

    chunks: list[bytes]
    injected: list[Hashable]
    n_bytes: int
    damage_pieces: int = 0
    tail: list[Hashable] = field(default_factory=list)


@dataclass
class Figures:
    """What one parser did with its streams."""

    parser: str
    streams: int = 0
    bytes: int = 0
    exceptions: int = 0
    frames_injected: int = 0
    frames_recovered: int = 0
    damage_pieces: int = 0
    spurious: int | None = 0
    parse_s: float = 0.0
    first_errors: list[str] = field(default_factory=list)

    @property
    def recovered_pct(self) -> float:
        return 100.0 * self.frames_recovered / self.frames_injected if self.frames_injected else math.nan

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["recovered_pct"] = round(self.recovered_pct, 4)
        s = max(self.parse_s, 1e-9)
        d["streams_per_s"] = round(self.streams / s, 1)
        d["mb_per_s"] = round(self.bytes / s / 1e6, 3)
        d["frames_per_s"] = round(self.frames_injected / s, 1)
        d["parse_s"] = round(self.parse_s, 3)
        return d


class Protocol:
    """A parser under test: how to make its good frames and damage, and how to run it."""

    name = ""
    start_bytes: bytes = b""

    def good(self, rng: random.Random, index: int) -> tuple[bytes, Hashable]:
        """One good frame and the key it comes out as."""
        raise NotImplementedError

    def tail(self, rng: random.Random, index: int) -> list[tuple[bytes, Hashable]]:
        """Good frames after the stream (not counted)."""
        return [self.good(rng, index + k) for k in range(self.tail_frames)]

    tail_frames = 2

    def damaged(self, rng: random.Random, index: int) -> bytes:
        """A good frame to cut short or corrupt as damage."""
        return self.good(rng, index)[0]

    def run(self, chunks: Sequence[bytes]) -> list[Hashable]:
        """Feed the chunks; the keys of what came out, in order."""
        raise NotImplementedError


def damage(rng: random.Random, proto: Protocol, index: int) -> bytes:
    """Junk between good frames: noise, a cut frame, a corrupted frame, false starts."""
    kind = rng.random()
    if kind < 0.3:
        return rng.randbytes(rng.randint(1, 64))
    if kind < 0.55:
        frame = proto.damaged(rng, index)
        return frame[: rng.randint(1, len(frame) - 1)]
    if kind < 0.85:
        frame = bytearray(proto.damaged(rng, index))
        for _ in range(rng.randint(1, 3)):
            frame[rng.randrange(len(frame))] ^= rng.randint(1, 255)
        return bytes(frame)
    pool = proto.start_bytes + b"\x00\xff"
    return bytes(rng.choice(pool) for _ in range(rng.randint(1, 24)))


def make_stream(rng: random.Random, proto: Protocol) -> Stream:
    pieces: list[bytes] = []
    injected: list[Hashable] = []
    n_damage = 0
    if rng.random() < RANDOM_ONLY_SHARE:
        pieces.append(rng.randbytes(rng.randint(1, 2000)))
        n_damage = 1
        index = 0
    else:
        index = 0
        for _ in range(rng.randint(1, MAX_GOOD_FRAMES)):
            frame, key = proto.good(rng, index)
            index += 1
            pieces.append(frame)
            injected.append(key)
            for _ in range(rng.choice((0, 0, 1, 1, 2))):
                pieces.append(damage(rng, proto, 10_000 + index))
                n_damage += 1
    tail = proto.tail(rng, index)
    pieces += [frame for frame, _ in tail]
    data = b"".join(pieces)
    cuts = sorted({0, len(data), *(rng.randint(0, len(data)) for _ in range(rng.randint(0, len(data) // 40 + 1)))})
    chunks = [data[a:b] for a, b in zip(cuts, cuts[1:]) if b > a]
    # no chunk longer than a serial read or a socket read would give
    out: list[bytes] = []
    for c in chunks:
        out.extend(c[i:i + MAX_CHUNK_BYTES] for i in range(0, len(c), MAX_CHUNK_BYTES))
    return Stream(out, injected, len(data), n_damage, [key for _, key in tail])


def match(injected: Sequence[Hashable], got: Sequence[Hashable], tail: Sequence[Hashable] = ()) -> tuple[int, int]:
    """(recovered, spurious): ``injected`` matched in order in ``got``, a lost one skipped.

    Each injected frame takes its first occurrence after the previous match (greedy).
    Spurious: frames out that are neither injected nor the tail's.
    """
    positions: dict[Hashable, list[int]] = {}
    for i, g in enumerate(got):
        positions.setdefault(g, []).append(i)
    recovered, pos = 0, 0
    for want in injected:
        where = positions.get(want)
        if not where:
            continue
        k = bisect.bisect_left(where, pos)
        if k < len(where):
            recovered += 1
            pos = where[k] + 1
    known = set(injected) | set(tail)
    spurious = sum(1 for g in got if g not in known)
    return recovered, spurious


# --------------------------------------------------------------------------------------
# the protocols
# --------------------------------------------------------------------------------------
class Mavlink(Protocol):
    name = "mavlink"
    start_bytes = bytes((mavlink2.PROTOCOL_MARKER_V2, mavlink2.PROTOCOL_MARKER_V1))
    tail_frames = 5  # 5 x 62 bytes: more than the 280 a false start can claim

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def good(self, rng: random.Random, index: int) -> tuple[bytes, Hashable]:
        mav, t = self.mav, index * 20 + rng.randint(0, 10)
        kind = rng.randrange(6)
        if kind == 0:
            msg = mav.heartbeat_encode(11, 3, rng.randint(0, 255), rng.choice((0, 4, 10)), 4)
        elif kind == 1:
            msg = mav.attitude_encode(t, *(rng.uniform(-3.0, 3.0) for _ in range(6)))
        elif kind == 2:
            msg = mav.gps_raw_int_encode(t * 1000, 3, rng.randint(-900_000_000, 900_000_000),
                                         rng.randint(-1_800_000_000, 1_800_000_000), 0, 100, 100, 50, 9000, 10)
        elif kind == 3:
            msg = mav.scaled_imu_encode(t, *(rng.randint(-32768, 32767) for _ in range(9)))
        elif kind == 4:
            msg = mav.rc_channels_encode(t, 18, *(rng.randint(900, 2100) for _ in range(18)), 255)
        else:
            msg = mav.statustext_encode(6, rng.randbytes(rng.randint(1, 50)))
        frame = bytes(msg.pack(mav))
        return frame, frame

    def tail(self, rng: random.Random, index: int) -> list[tuple[bytes, Hashable]]:
        mav = self.mav
        frames = [bytes(mav.statustext_encode(6, b"t" * 50).pack(mav)) for _ in range(self.tail_frames)]
        return [(f, f) for f in frames]

    def run(self, chunks: Sequence[bytes]) -> list[Hashable]:
        parser = ResyncingMAVLink(None)
        parser.robust_parsing = True
        out: list[Hashable] = []
        for chunk in chunks:
            for m in parser.parse_buffer(chunk) or ():
                kind = m.get_type()
                if kind != "BAD_DATA" and not kind.startswith("UNKNOWN_"):
                    out.append(bytes(m.get_msgbuf()))
        while (m := parser.parse_char(b"")) is not None:  # what is left in the buffer
            if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_"):
                out.append(bytes(m.get_msgbuf()))
        return out


class Nmea(Protocol):
    """A GGA + RMC epoch a second; a fix comes out per epoch, keyed by its UTC time."""

    name = "nmea"
    start_bytes = b"$$*\r\n"
    T0_S = 1_596_240_000.0

    def good(self, rng: random.Random, index: int) -> tuple[bytes, Hashable]:
        utc = self.T0_S + index
        lat, lon = 35.13 + rng.uniform(-0.01, 0.01), 129.10 + rng.uniform(-0.01, 0.01)
        data = encode_gga(utc, lat, lon, 5.0) + encode_rmc(utc, lat, lon, rng.uniform(0, 3), rng.uniform(0, 359))
        return data, round(utc % 86400.0, 2)

    def damaged(self, rng: random.Random, index: int) -> bytes:
        """One sentence (a damaged pair would leave its other sentence a fix of its own)."""
        utc = self.T0_S + index
        return encode_gga(utc, 35.13, 129.10, 5.0) if rng.random() < 0.5 else encode_rmc(utc, 35.13, 129.10, 1.0, 90.0)

    def run(self, chunks: Sequence[bytes]) -> list[Hashable]:
        parser = NmeaGpsParser()
        fixes = []
        for k, chunk in enumerate(chunks):
            fixes += parser.feed(chunk, 0.001 * k)
        fixes += parser.flush()
        return [round(f.utc_time_of_day_s, 2) if f.utc_time_of_day_s is not None else None for f in fixes]


class RplidarNodes(Protocol):
    """Standard-scan nodes stepping about 1 deg, as an A1 sends them."""

    name = "rplidar"
    start_bytes = bytes((0xA5, 0x5A, 0x3E, 0x01))

    def __init__(self) -> None:
        self._angle = 0.0

    def good(self, rng: random.Random, index: int) -> tuple[bytes, Hashable]:
        if index == 0 or index >= 10_000:  # a stream's first node, or a node for damage
            self._angle = rng.uniform(0.0, 360.0) if index == 0 else self._angle
        angle = (self._angle + (0.0 if index == 0 else rng.uniform(0.5, 1.5))) % 360.0 if index < 10_000 else (
            rng.uniform(0.0, 360.0))
        if index < 10_000:
            self._angle = angle
        range_m = rng.uniform(0.15, 12.0)
        quality = rng.randint(1, 63)
        frame = encode_rplidar_nodes(np.array([angle]), np.array([range_m]), np.array([quality]),
                                     start_of_revolution=False)
        return frame, frame

    tail_frames = 4

    def run(self, chunks: Sequence[bytes]) -> list[Hashable]:
        parser = RplidarNodeParser()
        out: list[Hashable] = []
        for chunk in chunks:
            cols = parser.feed_columns(chunk)
            out += _node_frames(cols)
        for node in parser.flush():
            out.append(_node_frame(node.angle_cw_deg, node.range_m, node.quality, node.start_flag))
        return out


def _node_frame(angle_cw_deg: float, range_m: float, quality: int, start: bool) -> bytes:
    """The 5 bytes a decoded node was read from (the key of a node)."""
    q6 = int(round(angle_cw_deg * 64.0))
    d = 0 if not math.isfinite(range_m) else int(round(range_m * 4000.0))
    b0 = (quality << 2) | (0 if start else 2) | (1 if start else 0)
    return bytes((b0, ((q6 << 1) | 1) & 0xFF, (q6 << 1 | 1) >> 8, d & 0xFF, d >> 8))


def _node_frames(cols: Any) -> list[Hashable]:
    return [_node_frame(float(a), float(r), int(q), bool(s))
            for a, r, q, s in zip(cols.angle_cw_deg, cols.range_m, cols.quality, cols.start_flag)]


class RplidarExpress(Protocol):
    """Legacy express-scan capsules; a capsule's 32 distances come out as 32 nodes."""

    name = "rplidar-express"
    start_bytes = bytes((0xA5, 0x5A, 0xA0, 0x50))

    def __init__(self) -> None:
        self._angle = 0.0

    def good(self, rng: random.Random, index: int) -> tuple[bytes, Hashable]:
        if index == 0:
            self._angle = rng.uniform(0.0, 300.0)
        elif index < 10_000:
            self._angle = (self._angle + 1.4) % 360.0
        distances = tuple(rng.randint(150, 12_000) for _ in range(32))
        angle = self._angle if index < 10_000 else rng.uniform(0.0, 360.0)
        return encode_express_capsule(angle, distances), distances


    def run(self, chunks: Sequence[bytes]) -> list[Hashable]:
        parser = RplidarCapsuleParser()
        ranges: list[int] = []
        for chunk in chunks:
            ranges += [0 if not math.isfinite(n.range_m) else int(round(n.range_m * 1000.0)) for n in parser.feed(chunk)]
        # a capsule comes out as 32 nodes in a row: every window of 32 is a candidate
        return [tuple(ranges[i:i + 32]) for i in range(max(0, len(ranges) - 31))]


class Wit(Protocol):
    name = "wit"
    start_bytes = bytes((0x55, 0x51, 0x52, 0x53))

    def good(self, rng: random.Random, index: int) -> tuple[bytes, Hashable]:
        kind = rng.choice((0x51, 0x52, 0x53, 0x54))
        words = tuple(rng.randint(-32768, 32767) for _ in range(4))
        return encode_wit_packet(kind, words), (kind, words)

    def run(self, chunks: Sequence[bytes]) -> list[Hashable]:
        parser = WitPacketParser()
        out: list[Hashable] = []
        for chunk in chunks:
            out += [(p.kind, tuple(p.words)) for p in parser.feed(chunk)]
        return out


PROTOCOLS: dict[str, Callable[[], Protocol]] = {
    "mavlink": Mavlink, "nmea": Nmea, "rplidar": RplidarNodes, "rplidar-express": RplidarExpress, "wit": Wit,
}


def campaign(name: str, streams: int, seed: int, max_errors: int = 3) -> Figures:
    """Run ``streams`` streams through one parser; never raises on the parser's account."""
    proto = PROTOCOLS[name]()
    rng = random.Random(f"{seed}:{name}")
    fig = Figures(name)
    for k in range(streams):
        stream = make_stream(rng, proto)
        fig.streams += 1
        fig.bytes += stream.n_bytes
        fig.frames_injected += len(stream.injected)
        fig.damage_pieces += stream.damage_pieces
        started = time.perf_counter()
        try:
            got = proto.run(stream.chunks)
        except Exception:  # noqa: BLE001 - counting what escapes is the point
            fig.parse_s += time.perf_counter() - started
            fig.exceptions += 1
            if len(fig.first_errors) < max_errors:
                fig.first_errors.append(f"stream {k} (seed {seed}):\n{traceback.format_exc()}")
            continue
        fig.parse_s += time.perf_counter() - started
        recovered, spurious = match(stream.injected, got, stream.tail)
        fig.frames_recovered += recovered
        if fig.spurious is not None:
            fig.spurious += spurious
    if name == "rplidar-express":
        fig.spurious = None  # its keys are overlapping windows of nodes, not frames
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--streams", type=int, default=100_000, help="streams per parser (default 100000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--parsers", default=",".join(PROTOCOLS), help="comma-separated: " + ", ".join(PROTOCOLS))
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    names = [n for n in args.parsers.split(",") if n]
    unknown = [n for n in names if n not in PROTOCOLS]
    if unknown or args.streams < 1:
        print(f"fuzz_parsers: error: unknown parser(s) {unknown} or --streams < 1", file=sys.stderr)
        return 2
    results = [campaign(n, args.streams, args.seed) for n in names]
    if args.json:
        print(json.dumps({"streams": args.streams, "seed": args.seed, "parsers": {f.parser: f.as_dict() for f in results}}))
    else:
        print(f"{'parser':<16} {'streams':>8} {'MB':>7} {'damage':>7} {'exceptions':>10} {'recovered':>25} "
              f"{'spurious':>8} {'streams/s':>9} {'MB/s':>6}")
        for f in results:
            d = f.as_dict()
            print(f"{f.parser:<16} {f.streams:>8} {f.bytes / 1e6:>7.1f} {f.damage_pieces:>7} {f.exceptions:>10} "
                  f"{f.frames_recovered:>7}/{f.frames_injected:<7} {d['recovered_pct']:>7.3f} % {str(f.spurious):>8} "
                  f"{d['streams_per_s']:>9.0f} {d['mb_per_s']:>6.2f}")
    for f in results:
        for err in f.first_errors:
            print(f"{f.parser}: exception in {err}", file=sys.stderr)
    return 1 if any(f.exceptions for f in results) else 0


if __name__ == "__main__":
    sys.exit(main())
