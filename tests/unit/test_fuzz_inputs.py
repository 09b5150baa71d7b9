"""The MAVLink input path under random, truncated and corrupted byte streams (hypothesis).

Bytes go in exactly as the companion's link takes them: a pymavlink ``mavfile`` whose
``recv(n)`` hands out what has "arrived" (the stream is cut into random chunks, as a
socket or a UART delivers it), :class:`companion.io.mavlink_link.FcLink` on top with its
robust, resynchronising MAVLink 2 parser, and every message through the runtime's
handler (:meth:`companion.app.Companion._on_message`, the decoders of
``mavlink_codec``, the parameter server).  Good frames are built with pymavlink's own
``MAVLink`` object, as the flight controller's would be.

Properties:

- nothing raises, whatever the bytes;
- every good frame comes out, in order, whatever junk, truncated frames or corrupted
  frames lie between them (once more traffic follows: a false start byte in the junk can
  claim up to 280 bytes, so the stream is followed by a few heartbeats, as a live link is);
- messages that decode but carry impossible numbers (NaN angles, latitudes beyond 90°)
  leave the companion's state finite, and the good messages around them still count.
"""
from __future__ import annotations

import math
import struct
from collections import deque
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.app import Companion, RunOptions
from companion.io.mavlink_link import FcLink
from companion.io.mission_io import GeoMission, GeoWaypoint
from companion.io.param_server import ParamServer
from companion.io.params import load_params

PROPERTY = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
HOME = (35.1350, 129.1450)
MAX_FRAME = 280  # MAVLink 2: 10 header + 255 payload + 2 CRC + 13 signature


class ArrivingBytes(mavutil.mavfile):
    """A pymavlink connection over bytes that arrive in the given chunks.

    ``recv(n)`` returns at most ``n`` bytes of what has arrived; when nothing is left it
    lets the next chunk arrive (b"" once all are in), as a non-blocking socket would.
    """

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = deque(chunks)
        self.arrived = bytearray()
        self.written: list[bytes] = []
        super().__init__(None, "fuzz", source_system=1, source_component=191, input=False)

    def feed(self, chunks: list[bytes]) -> None:
        self.chunks.extend(chunks)

    def recv(self, n: int | None = None) -> bytes:
        if not self.arrived and self.chunks:
            self.arrived += self.chunks.popleft()
        n = len(self.arrived) if n is None else n
        out = bytes(self.arrived[:n])
        del self.arrived[:n]
        return out

    def write(self, buf: bytes) -> None:
        self.written.append(bytes(buf))

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------------------
# frames from the flight controller, built with pymavlink
# --------------------------------------------------------------------------------------
def _encoder(sysid: int = 1, compid: int = 1) -> Any:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def _pack(mav: Any, msg: Any) -> bytes:
    return bytes(msg.pack(mav))


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False, width=32)
any_float = st.floats(width=32)  # NaN and infinities too
u8, u16, u32 = st.integers(0, 255), st.integers(0, 65535), st.integers(0, 2**32 - 1)
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)


@st.composite
def fc_message(draw: st.DrawFn, wild: bool = False) -> Any:
    """One message the companion reads, with sane fields (or any fields when ``wild``)."""
    mav = _encoder()
    f = any_float if wild else finite
    t_ms = draw(u32 if wild else st.integers(0, 10_000_000))
    kind = draw(st.sampled_from(["hb", "att", "imu", "gps", "rc", "mc", "text", "ack", "param"]))
    if kind == "hb":
        return mav.heartbeat_encode(11, 3, draw(u8), draw(u32 if wild else st.sampled_from([0, 4, 10, 16])), 4)
    if kind == "att":
        return mav.attitude_encode(t_ms, draw(f), draw(f), draw(f if wild else st.floats(-3.0, 3.0, width=32)), draw(f), draw(f), draw(f))
    if kind == "imu":
        return mav.scaled_imu_encode(t_ms, *(draw(i16) for _ in range(9)))
    if kind == "gps":
        lat = draw(i32 if wild else st.integers(int(HOME[0] * 1e7) - 2000, int(HOME[0] * 1e7) + 2000))
        lon = draw(i32 if wild else st.integers(int(HOME[1] * 1e7) - 2000, int(HOME[1] * 1e7) + 2000))
        return mav.gps_raw_int_encode(t_ms * 1000, draw(st.integers(0, 8)), lat, lon, draw(i32), draw(u16), draw(u16),
                                      draw(u16), draw(u16), draw(u8))
    if kind == "rc":
        return mav.rc_channels_encode(t_ms, 18, *(draw(u16) for _ in range(18)), draw(u8))
    if kind == "mc":
        return mav.mission_current_encode(draw(u16), draw(u16), draw(u8), draw(u8))
    if kind == "text":
        return mav.statustext_encode(draw(st.integers(0, 7)), draw(st.binary(min_size=0, max_size=50)))
    if kind == "ack":
        return mav.command_ack_encode(draw(st.sampled_from([183, 511, 400])), draw(st.integers(0, 9)))
    # a ground station's parameter set addressed to the companion
    gcs = _encoder(255, 190)
    name = draw(st.sampled_from([b"LPF_ALPHA", b"HDG_KP", b"FS_LIDAR_S", b"NOT_A_PARAM"]) | st.binary(max_size=16))
    return gcs.param_set_encode(1, 191, name, draw(any_float if wild else st.floats(0, 2, width=32)), 9)


@st.composite
def packed(draw: st.DrawFn, wild: bool = False) -> bytes:
    msg = draw(fc_message(wild))
    src = (255, 190) if msg.get_type() == "PARAM_SET" else (1, 1)
    return _pack(_encoder(*src), msg)


@st.composite
def damage(draw: st.DrawFn) -> bytes:
    """Junk between good frames: noise, a truncated frame, or a frame with bytes changed."""
    kind = draw(st.sampled_from(["noise", "truncated", "corrupted", "start-bytes"]))
    if kind == "noise":
        return draw(st.binary(min_size=1, max_size=64))
    if kind == "start-bytes":  # false starts: 0xFD/0xFE followed by plausible headers
        return bytes(draw(st.lists(st.sampled_from([0xFD, 0xFE, 0x00, 0x01, 0xFF, 0x20]), min_size=1, max_size=24)))
    frame = bytearray(draw(packed()))
    if kind == "truncated":
        return bytes(frame[: draw(st.integers(1, len(frame) - 1))])
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(frame) - 1))
        frame[i] ^= draw(st.integers(1, 255))
    return bytes(frame)


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:], strict=False) if b > a]


def _tail() -> bytes:
    """A few heartbeats after the stream (any false start in the junk is settled by then)."""
    mav = _encoder()
    hb = mav.heartbeat_encode(11, 3, 0, 0, 4)
    return b"".join(_pack(mav, hb) for _ in range(MAX_FRAME // 21 + 2))


def _link(chunks: list[bytes]) -> tuple[FcLink, ArrivingBytes]:
    src = ArrivingBytes(chunks)
    link = FcLink("fuzz", master=src)
    link.set_vehicle(1)
    return link, src


def _drain(link: FcLink, limit: int = 100_000) -> list[Any]:
    out = []
    for _ in range(limit):
        msg = link.recv(0.0)
        if msg is None:
            if not link.master.chunks and not link.master.arrived and not link.has_buffered():
                return out
            continue
        out.append(msg)
    raise AssertionError("the parser did not finish")


def _is_subsequence(wanted: list[bytes], got: list[bytes]) -> bool:
    it = iter(got)
    return all(any(w == g for g in it) for w in wanted)


# --------------------------------------------------------------------------------------
# the parser (the link's half)
# --------------------------------------------------------------------------------------
@PROPERTY
@given(st.lists(st.tuples(packed(), st.lists(damage(), max_size=2)), min_size=1, max_size=12),
       st.lists(st.integers(0, 10_000), max_size=30))
def test_good_frames_survive_junk_truncation_and_corruption(pieces: list[tuple[bytes, list[bytes]]], cuts: list[int]) -> None:
    good = [frame for frame, _ in pieces]
    stream = b"".join(frame + b"".join(junk) for frame, junk in pieces) + _tail()
    link, _ = _link(_chunks(stream, cuts))
    got = [bytes(m.get_msgbuf()) for m in _drain(link) if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_")]
    assert _is_subsequence(good, got)


@PROPERTY
@given(st.binary(max_size=2000), st.lists(st.integers(0, 10_000), max_size=20))
def test_random_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    link, _ = _link(_chunks(data, cuts))
    _drain(link)


@PROPERTY
@given(st.lists(packed(), min_size=1, max_size=8), st.integers(1, 20))
def test_a_stream_cut_short_loses_only_its_last_frame(frames: list[bytes], cut: int) -> None:
    stream = b"".join(frames)
    link, _ = _link([stream[:-cut]])
    got = [bytes(m.get_msgbuf()) for m in _drain(link) if m.get_type() != "BAD_DATA"]
    whole = [f for i, f in enumerate(frames) if sum(len(x) for x in frames[: i + 1]) <= len(stream) - cut]
    assert _is_subsequence(whole, got)


def test_a_corrupted_length_byte_does_not_swallow_the_next_frame() -> None:
    """pymavlink alone consumes the declared length of a bad frame, and the frame after it."""
    mav = _encoder()
    a = bytearray(_pack(mav, mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
    b = _pack(mav, mav.heartbeat_encode(11, 3, 0, 0, 4))
    c = _pack(mav, mav.attitude_encode(1020, 0.1, 0.2, 0.4, 0.0, 0.0, 0.0))
    a[1] = 200  # payload length 28 -> 200: the frame now claims b, c and more
    link, _ = _link([bytes(a) + b + c + _tail()])
    got = [bytes(m.get_msgbuf()) for m in _drain(link) if m.get_type() != "BAD_DATA"]
    assert got[:2] == [b, c]
    plain = mavlink2.MAVLink(None)
    plain.robust_parsing = True
    lost = plain.parse_buffer(bytes(a) + b + c) or []
    assert [m.get_type() for m in lost if m.get_type() != "BAD_DATA"] == []  # what the fix is for


# --------------------------------------------------------------------------------------
# the companion's handling (the runtime's half)
# --------------------------------------------------------------------------------------
def _companion(chunks: list[bytes]) -> tuple[Companion, ArrivingBytes]:
    c = Companion(RunOptions(fc_url="tcp:127.0.0.1:5760", params=load_params(None)))
    link, src = _link(chunks)
    c.link = link
    c.param_server = ParamServer(link, lambda: c.params, c.set_params, None)
    c._set_mission(GeoMission((GeoWaypoint(HOME[0] + 2e-4, HOME[1]),), GeoWaypoint(*HOME)))
    return c, src


def _state_is_finite(c: Companion) -> bool:
    values: list[float] = []
    for v in (c.heading_deg, c.yaw_rate_deg_s, c.speed_m_s, c.clock.t_s):
        if v is not None:
            values.append(float(v))
    for pair in (c.pos_raw, c.pos_lpf, c.accel_frd):
        if pair is not None:
            values.extend(float(x) for x in pair)
    if c.kf is not None and c.kf.initialised:
        est = c.kf.estimate()
        values.extend([est.north_m, est.east_m, est.speed_m_s])
    return all(math.isfinite(v) for v in values)


@PROPERTY
@given(st.lists(st.one_of(packed(wild=True), damage()), min_size=1, max_size=30),
       st.lists(st.integers(0, 10_000), max_size=20))
def test_the_companion_takes_any_stream_without_raising(pieces: list[bytes], cuts: list[int]) -> None:
    c, _ = _companion(_chunks(b"".join(pieces) + _tail(), cuts))
    for msg in _drain(c.link):  # type: ignore[arg-type]
        c._on_message(msg)
        assert _state_is_finite(c)


@PROPERTY
@given(st.lists(st.tuples(st.floats(-3.0, 3.0, width=32), st.lists(st.one_of(packed(wild=True), damage()), max_size=3)),
                min_size=1, max_size=10))
def test_good_attitudes_between_bad_messages_all_count(pieces: list[tuple[float, list[bytes]]]) -> None:
    """Each good ATTITUDE, whatever lies around it, becomes the companion's heading in turn."""
    mav = _encoder()
    chunks = []
    for k, (yaw, junk) in enumerate(pieces):
        chunks.append(_pack(mav, mav.attitude_encode(10_000_000 + 20 * k, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)))
        chunks.extend(junk)
    c, _ = _companion([b"".join(chunks) + _tail()])
    taken = []
    for msg in _drain(c.link):  # type: ignore[arg-type]
        c._on_message(msg)
        if msg.get_type() == "ATTITUDE" and c.heading_deg is not None and math.isfinite(msg.yaw) and math.isclose(
                c.heading_deg, math.degrees((msg.yaw + math.pi) % (2 * math.pi) - math.pi) % 360.0, abs_tol=1e-6):
            taken.append(msg.yaw)
    wanted = [struct.unpack("<f", struct.pack("<f", yaw))[0] for yaw, _ in pieces]  # as float32 on the wire
    assert _is_subsequence(wanted, taken)
    assert _state_is_finite(c)


def test_nan_attitude_is_ignored_and_the_next_good_one_taken() -> None:
    mav = _encoder()
    frames = [_pack(mav, mav.attitude_encode(1000, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)),
              _pack(mav, mav.attitude_encode(1020, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0)),
              _pack(mav, mav.attitude_encode(1040, 0.0, 0.0, math.inf, math.nan, 0.0, 0.0))]
    c, _ = _companion([b"".join(frames)])
    for msg in _drain(c.link):  # type: ignore[arg-type]
        c._on_message(msg)
    assert c.heading_deg == pytest.approx(math.degrees(0.5), abs=1e-4)


def test_impossible_gps_fix_is_ignored() -> None:
    mav = _encoder()
    good = mav.gps_raw_int_encode(1_000_000, 3, int(HOME[0] * 1e7), int(HOME[1] * 1e7), 0, 100, 100, 0, 0, 10)
    bad = mav.gps_raw_int_encode(1_100_000, 3, 2**31 - 1, -(2**31), 0, 100, 100, 0, 0, 10)
    c, _ = _companion([_pack(mav, mav.attitude_encode(900, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)), _pack(mav, good), _pack(mav, bad)])
    for msg in _drain(c.link):  # type: ignore[arg-type]
        c._on_message(msg)
    assert c.pos_raw is not None and math.hypot(*c.pos_raw) < 1.0


def test_parameter_sets_in_the_stream_are_answered() -> None:
    gcs = _encoder(255, 190)
    frames = [_pack(gcs, gcs.param_set_encode(1, 191, b"LPF_ALPHA", 1.5, 9)),
              b"\xfd\x30\x00" + bytes(20),  # a false start in between
              _pack(gcs, gcs.param_set_encode(1, 191, b"LPF_ALPHA", 0.7, 9))]
    c, src = _companion([b"".join(frames) + _tail()])
    for msg in _drain(c.link):  # type: ignore[arg-type]
        c._on_message(msg)
    assert c.params.gps_filter.alpha == pytest.approx(0.7)
    replies = mavlink2.MAVLink(None)
    replies.robust_parsing = True
    values = [m.param_value for m in replies.parse_buffer(b"".join(src.written)) or [] if m.get_type() == "PARAM_VALUE"]
    assert values == [pytest.approx(0.8), pytest.approx(0.7)]


def test_a_clock_jump_in_a_valid_frame_does_not_stall_the_filter() -> None:
    """An ATTITUDE stamped days ahead (it passed its CRC) must not make the filter predict across the gap."""
    import time

    mav = _encoder()
    frames = []
    for k in range(20):
        t_ms = 1000 + 50 * k
        frames.append(_pack(mav, mav.attitude_encode(t_ms, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0)))
        if k % 2 == 0:
            frames.append(_pack(mav, mav.gps_raw_int_encode(t_ms * 1000, 3, int(HOME[0] * 1e7), int(HOME[1] * 1e7),
                                                            0, 100, 100, 0, 0, 10)))
    frames.append(_pack(mav, mav.attitude_encode(2**32 - 1, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0)))
    frames.append(_pack(mav, mav.scaled_imu_encode(2**32 - 1, 10, 0, 1000, 0, 0, 0, 0, 0, 0)))
    c, _ = _companion([b"".join(frames)])
    started = time.monotonic()
    for msg in _drain(c.link):  # type: ignore[arg-type]
        c._on_message(msg)
    assert time.monotonic() - started < 2.0
    assert _state_is_finite(c)
    assert c.heading_deg == pytest.approx(math.degrees(0.3), abs=1e-4)
