"""RPLidar A1/A2 client: requests, response descriptors, node streams, revolutions.

Protocol (Slamtec's serial protocol, as the vendor SDK implements it)::

    request      A5 cmd                                  cmd < 0x80
                 A5 cmd size payload.. checksum          cmd >= 0x80, checksum = XOR of all
    descriptor   A5 5A  u32 LE (size:30 | mode:2 << 30)  type      mode 0 single, 1 stream
    GET_INFO     0x50 -> type 0x04, 20 bytes: model, fw minor, fw major, hardware, serial[16]
    GET_HEALTH   0x52 -> type 0x06, 3 bytes: status (0 good, 1 warning, 2 error), u16 code
    SCAN         0x20 -> type 0x81, then 5-byte nodes until STOP (0x25) or RESET (0x40)
    EXPRESS_SCAN 0x82 (payload 5 x 0: legacy mode) -> type 0x82, then 84-byte capsules

A node is ``quality << 2 | !S << 1 | S``, ``angle_q6 << 1 | 1`` (u16), ``distance_q2``
(u16): angle in 1/64 degree **clockwise** seen from above, distance in 1/4 mm, 0 for no
return, S set on the first node of each revolution.  This module keeps the device's
clockwise angles; the companion converts to its own convention in one place.

The cycle of a scan::

    bytes --RplidarNodeParser / RplidarCapsuleParser--> RplidarNode
          --ScanAssembler--> RplidarScan(angle_cw_deg, range_m, quality), one revolution

The client takes standard-scan nodes in columns (:meth:`RplidarNodeParser.feed_columns`,
:meth:`ScanAssembler.push_columns`): the same nodes and revolutions as the per-node
objects, decoded with numpy for the runs of nodes that pass every check at once.

Resynchronisation.  Nodes carry no checksum, only the S/!S pair and the check bit, so
any 5 bytes pass with probability 1/8.  The parser therefore also requires an angle
below 360 deg and a step from the previous node below ``max_step_deg`` (and S only near
0 deg).  After a bad window it slides one byte at a time and takes the first window that
passes all of these; a window that passes the bit checks but not the step check is
taken only if the window after it confirms it (so the stream can move on after lost
bytes).  Good nodes around a damaged one are kept.  Capsules have an 8-bit checksum and
resynchronise on it.  Parsers never raise on bad bytes.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import serial

__all__ = [
    "RplidarClient",
    "RplidarDescriptor",
    "RplidarError",
    "RplidarHealth",
    "RplidarInfo",
    "NodeColumns",
    "RplidarCapsuleParser",
    "RplidarNode",
    "RplidarNodeParser",
    "RplidarSampleRate",
    "RplidarScan",
    "RplidarTimeoutError",
    "ScanAssembler",
    "decode_descriptor",
    "encode_request",
]

_log = logging.getLogger(__name__)

SYNC = 0xA5
ANS_SYNC2 = 0x5A
CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59
CMD_EXPRESS_SCAN = 0x82
ANS_TYPE_DEVINFO = 0x04
ANS_TYPE_DEVHEALTH = 0x06
ANS_TYPE_SAMPLERATE = 0x15
ANS_TYPE_MEASUREMENT = 0x81
ANS_TYPE_CAPSULED = 0x82
MODE_SINGLE = 0
MODE_MULTI = 1
NODE_BYTES = 5
CAPSULE_BYTES = 84
DESCRIPTOR_BYTES = 7
HEALTH_STATUS = {0: "good", 1: "warning", 2: "error"}
_ANGLE_Q6_FULL = 360 * 64


class RplidarError(IOError):
    """The device answered wrongly, or not at all.

    Attributes
    ----------
    reason : str
        What went wrong.
    command : int or None
        The request being answered, e.g. 0x50 for GET_INFO.
    value : object
        The offending value (a descriptor, a byte count...), or None.
    """

    def __init__(self, reason: str, command: int | None = None, value: object = None) -> None:
        cmd = "" if command is None else f" (request 0x{command:02X})"
        extra = "" if value is None else f": {value!r}"
        super().__init__(f"{reason}{cmd}{extra}")
        self.reason = reason
        self.command = command
        self.value = value


class RplidarTimeoutError(RplidarError):
    """Nothing (or not enough) arrived in time."""


@dataclass(frozen=True, slots=True)
class RplidarDescriptor:
    """A response descriptor: ``size`` bytes per answer, ``mode`` 0 single / 1 stream."""

    size: int
    mode: int
    ans_type: int


@dataclass(frozen=True, slots=True)
class RplidarInfo:
    """GET_INFO answer."""

    model: int
    firmware_major: int
    firmware_minor: int
    hardware: int
    serial_number: str  # 32 upper-case hex digits, as Slamtec's tools print it


@dataclass(frozen=True, slots=True)
class RplidarHealth:
    """GET_HEALTH answer: ``status`` "good", "warning" or "error", and the device's code."""

    status: str
    error_code: int


@dataclass(frozen=True, slots=True)
class RplidarSampleRate:
    """GET_SAMPLERATE answer: time per measurement in standard and express scans, us."""

    std_sample_us: int
    express_sample_us: int


@dataclass(frozen=True, slots=True)
class RplidarNode:
    """One measurement.

    Attributes
    ----------
    start_flag : bool
        First node of a revolution.
    quality : int
        0..63 (0 for no return).
    angle_cw_deg : float
        Degrees clockwise from the device's forward mark, seen from above, [0, 360).
    range_m : float
        Distance, m; ``nan`` for no return.
    """

    start_flag: bool
    quality: int
    angle_cw_deg: float
    range_m: float


class NodeColumns(NamedTuple):
    """Nodes in columns, in stream order (what :class:`RplidarNode` holds, one array each)."""

    start_flag: np.ndarray  # bool
    quality: np.ndarray  # int64
    angle_cw_deg: np.ndarray  # float64
    range_m: np.ndarray  # float64

    @classmethod
    def of_nodes(cls, nodes: list[RplidarNode]) -> NodeColumns:
        return cls(
            np.array([n.start_flag for n in nodes], dtype=bool),
            np.array([n.quality for n in nodes], dtype=np.int64),
            np.array([n.angle_cw_deg for n in nodes], dtype=float),
            np.array([n.range_m for n in nodes], dtype=float),
        )

    @classmethod
    def concat(cls, parts: list[NodeColumns]) -> NodeColumns:
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return cls.of_nodes([])
        return cls(*(np.concatenate(column) for column in zip(*parts)))


class RplidarScan(NamedTuple):
    """One revolution, in the device's convention (unpacks as a 3-tuple).

    Attributes
    ----------
    angle_cw_deg : np.ndarray, shape (n,)
        Degrees clockwise from the device's forward mark, in the order measured.
    range_m : np.ndarray, shape (n,)
        Distances, m, ``nan`` for no return.
    quality : np.ndarray, shape (n,)
        Quality 0..63.
    """

    angle_cw_deg: np.ndarray
    range_m: np.ndarray
    quality: np.ndarray


def encode_request(cmd: int, payload: bytes = b"") -> bytes:
    """A request packet.

    Parameters
    ----------
    cmd : int
        Command byte, 0..255; 0x80 and above carry a payload (possibly empty).
    payload : bytes
        Up to 255 bytes.

    Returns
    -------
    bytes
        ``A5 cmd`` or ``A5 cmd size payload checksum``.
    """
    if not 0 <= cmd <= 0xFF:
        raise ValueError(f"command must be a byte, got {cmd!r}")
    if cmd < 0x80:
        if payload:
            raise ValueError(f"command 0x{cmd:02X} takes no payload, got {payload!r}")
        return bytes((SYNC, cmd))
    if len(payload) > 0xFF:
        raise ValueError(f"payload must be at most 255 bytes, got {len(payload)}")
    packet = bytes((SYNC, cmd, len(payload))) + payload
    checksum = 0
    for byte in packet:
        checksum ^= byte
    return packet + bytes((checksum,))


def decode_descriptor(data: bytes) -> RplidarDescriptor | None:
    """The 7-byte descriptor ``A5 5A size|mode type``; None if the sync bytes are wrong."""
    if len(data) != DESCRIPTOR_BYTES or data[0] != SYNC or data[1] != ANS_SYNC2:
        return None
    word = int.from_bytes(data[2:6], "little")
    return RplidarDescriptor(size=word & 0x3FFF_FFFF, mode=word >> 30, ans_type=data[6])


def _decode_node(buf: bytes | bytearray, pos: int) -> RplidarNode | None:
    """The node at ``buf[pos:pos+5]`` if its S/!S pair, check bit and angle are sane."""
    b0 = buf[pos]
    if ((b0 >> 1) ^ b0) & 1 == 0:  # S and !S must differ
        return None
    angle_word = buf[pos + 1] | (buf[pos + 2] << 8)
    if not angle_word & 1:  # check bit
        return None
    angle_q6 = angle_word >> 1
    if angle_q6 >= _ANGLE_Q6_FULL:
        return None
    dist_q2 = buf[pos + 3] | (buf[pos + 4] << 8)
    return RplidarNode(
        start_flag=bool(b0 & 1),
        quality=b0 >> 2,
        angle_cw_deg=angle_q6 / 64.0,
        range_m=dist_q2 / 4000.0 if dist_q2 else math.nan,
    )


class RplidarNodeParser:
    """Resumable parser of a standard-scan node stream (the bytes after the descriptor).

    Parameters
    ----------
    max_step_deg : float
        Largest plausible angle step between consecutive nodes, degrees (a real A1/A2
        steps about 1 deg or less; the SITL's coarsest LiDAR should stay below this).
    """

    BACK_TOLERANCE_DEG = 1.0  # angle jitter backwards that is still "the next node"

    def __init__(self, *, max_step_deg: float = 30.0) -> None:
        if not 0.0 < max_step_deg < 180.0:
            raise ValueError(f"max_step_deg must be in (0, 180), got {max_step_deg!r}")
        self.max_step_deg = float(max_step_deg)
        self._buf = bytearray()
        self._last: RplidarNode | None = None
        self._in_sync = True
        self.nodes_ok = 0
        self.nodes_bad = 0
        self.bytes_skipped = 0

    def _consistent(self, prev: RplidarNode, node: RplidarNode) -> bool:
        step = (node.angle_cw_deg - prev.angle_cw_deg) % 360.0
        if not (step < self.max_step_deg or step > 360.0 - self.BACK_TOLERANCE_DEG):
            return False
        if node.start_flag:
            angle = node.angle_cw_deg
            return angle < self.max_step_deg or angle > 360.0 - self.max_step_deg
        return True

    def feed(self, data: bytes) -> list[RplidarNode]:
        """Take the next chunk of the stream; return the nodes decoded from it.

        A window that needs the next node to confirm it waits for more bytes.
        """
        self._buf += data
        return self._run(final=False)

    def flush(self) -> list[RplidarNode]:
        """Decode what is held back at the end of a recording (no more bytes will come)."""
        nodes = self._run(final=True)
        self.bytes_skipped += len(self._buf)
        self._buf.clear()
        return nodes

    def feed_columns(self, data: bytes) -> NodeColumns:
        """:meth:`feed`, with the nodes in columns (the same nodes, decoded in bulk)."""
        self._buf += data
        buf = self._buf
        parts: list[NodeColumns] = []
        single: list[RplidarNode] = []
        pos = 0
        bulk = True  # try a run in bulk: at the start and after a node taken, not while sliding
        while len(buf) - pos >= NODE_BYTES:
            run = self._good_run(buf, pos) if bulk else None
            if run is not None:
                if single:
                    parts.append(NodeColumns.of_nodes(single))
                    single = []
                parts.append(run)
                pos += NODE_BYTES * len(run.angle_cw_deg)
                continue
            # out of step: one byte at a time (a bulk attempt at every byte would copy and
            # decode the rest of the buffer each time), until a node is taken again
            pos, node, stop = self._decide(buf, pos, final=False)
            bulk = node is not None
            if node is not None:
                single.append(node)
            if stop:
                break
        if single:
            parts.append(NodeColumns.of_nodes(single))
        del buf[:pos]
        out = NodeColumns.concat(parts)
        self.nodes_ok += len(out.angle_cw_deg)
        return out

    def _good_run(self, buf: bytearray, pos: int) -> NodeColumns | None:
        """The nodes from ``pos`` on that each pass every check against the one before
        (what :meth:`_decide` would take one by one); None when the first does not."""
        n = (len(buf) - pos) // NODE_BYTES
        raw = np.frombuffer(bytes(buf[pos:pos + n * NODE_BYTES]), dtype=np.uint8).reshape(n, NODE_BYTES).astype(np.int64)
        b0 = raw[:, 0]
        word = raw[:, 1] | (raw[:, 2] << 8)
        q6 = word >> 1
        angle = q6 / 64.0
        start = (b0 & 1) == 1
        good = ((((b0 >> 1) ^ b0) & 1) == 1) & ((word & 1) == 1) & (q6 < _ANGLE_Q6_FULL)
        prev = np.empty(n)
        prev[1:] = angle[:-1]
        prev[0] = self._last.angle_cw_deg if self._last is not None else 0.0
        step = np.mod(angle - prev, 360.0)
        near_zero = (angle < self.max_step_deg) | (angle > 360.0 - self.max_step_deg)
        consistent = ((step < self.max_step_deg) | (step > 360.0 - self.BACK_TOLERANCE_DEG)) & (~start | near_zero)
        if self._last is None:
            consistent[0] = True
        good &= consistent
        k = n if good.all() else int(np.argmin(good))
        if k == 0:
            return None
        dist = raw[:k, 3] | (raw[:k, 4] << 8)
        with np.errstate(invalid="ignore", divide="ignore"):
            range_m = np.where(dist > 0, dist / 4000.0, math.nan)
        run = NodeColumns(start[:k], b0[:k] >> 2, angle[:k], range_m)
        self._last = RplidarNode(bool(run.start_flag[-1]), int(run.quality[-1]), float(run.angle_cw_deg[-1]),
                                 float(run.range_m[-1]))
        self._in_sync = True
        return run

    def _decide(self, buf: bytearray, pos: int, final: bool) -> tuple[int, RplidarNode | None, bool]:
        """One decision at ``pos``: (next position, the node taken or None, wait for more bytes)."""
        node = _decode_node(buf, pos)
        accept = node is not None and (self._last is None or self._consistent(self._last, node))
        if node is not None and not accept:
            if len(buf) - pos < 2 * NODE_BYTES and not final:
                return pos, None, True  # wait for the window that could confirm it
            nxt = (
                _decode_node(buf, pos + NODE_BYTES)
                if len(buf) - pos >= 2 * NODE_BYTES
                else None
            )
            accept = nxt is not None and self._consistent(node, nxt)
        if accept and node is not None:
            self._last = node
            self._in_sync = True
            return pos + NODE_BYTES, node, False
        if self._in_sync:
            self.nodes_bad += 1
            self._in_sync = False
        self.bytes_skipped += 1
        return pos + 1, None, False

    def _run(self, final: bool) -> list[RplidarNode]:
        buf = self._buf
        nodes: list[RplidarNode] = []
        pos = 0
        while len(buf) - pos >= NODE_BYTES:
            pos, node, stop = self._decide(buf, pos, final)
            if node is not None:
                nodes.append(node)
            if stop:
                break
        del buf[:pos]
        self.nodes_ok += len(nodes)
        return nodes


@dataclass(frozen=True, slots=True)
class _Capsule:
    start_q6: int
    start_flag: bool
    distances_mm: tuple[int, ...]
    offsets_q3: tuple[int, ...]


def _decode_capsule(buf: bytes | bytearray, pos: int) -> _Capsule | None:
    if buf[pos] >> 4 != 0xA or buf[pos + 1] >> 4 != 0x5:
        return None
    checksum = 0
    for byte in buf[pos + 2 : pos + CAPSULE_BYTES]:
        checksum ^= byte
    if checksum != ((buf[pos] & 0x0F) | ((buf[pos + 1] & 0x0F) << 4)):
        return None
    word = buf[pos + 2] | (buf[pos + 3] << 8)
    distances: list[int] = []
    offsets: list[int] = []
    for cabin in range(pos + 4, pos + CAPSULE_BYTES, 5):
        w1 = buf[cabin] | (buf[cabin + 1] << 8)
        w2 = buf[cabin + 2] | (buf[cabin + 3] << 8)
        nibbles = buf[cabin + 4]
        distances += [w1 >> 2, w2 >> 2]
        offsets += [((w1 & 3) << 4) | (nibbles & 0x0F), ((w2 & 3) << 4) | (nibbles >> 4)]
    return _Capsule(word & 0x7FFF, bool(word >> 15), tuple(distances), tuple(offsets))


class RplidarCapsuleParser:
    """Resumable parser of a legacy express-scan capsule stream into nodes.

    Capsule ``c`` holds 32 distances; the ``k``-th lies at
    ``start_c + k * (start_{c+1} - start_c) / 32 - dtheta_k / 8`` degrees (dtheta a 6-bit
    q3 value, subtracted as Slamtec's SDK does), so a capsule is decoded when the next
    one arrives.  After a lost capsule the last angle step is reused; S is set on the
    node where the angle passes 360 deg.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._prev: _Capsule | None = None
        self._gap = False
        self._last_diff_q6: int | None = None
        self._last_nominal_deg: float | None = None
        self.capsules_ok = 0
        self.capsules_bad = 0
        self.bytes_skipped = 0

    def feed(self, data: bytes) -> list[RplidarNode]:
        """Take the next chunk of the stream; return the nodes decoded from it."""
        self._buf += data
        buf = self._buf
        nodes: list[RplidarNode] = []
        pos = 0
        while len(buf) - pos >= CAPSULE_BYTES:
            capsule = _decode_capsule(buf, pos)
            if capsule is None:
                if buf[pos] >> 4 == 0xA and buf[pos + 1] >> 4 == 0x5:
                    self.capsules_bad += 1
                self._gap = True
                self.bytes_skipped += 1
                pos += 1
                continue
            self.capsules_ok += 1
            pos += CAPSULE_BYTES
            nodes += self._on_capsule(capsule)
        del buf[:pos]
        return nodes

    def _on_capsule(self, capsule: _Capsule) -> list[RplidarNode]:
        prev, gap = self._prev, self._gap
        self._prev, self._gap = capsule, False
        if prev is None or capsule.start_flag:
            return []
        if gap:
            diff_q6 = self._last_diff_q6
            if diff_q6 is None:
                return []
        else:
            diff_q6 = (capsule.start_q6 - prev.start_q6) % _ANGLE_Q6_FULL
            self._last_diff_q6 = diff_q6
        nodes = []
        for k, (dist_mm, offset_q3) in enumerate(
            zip(prev.distances_mm, prev.offsets_q3, strict=True)
        ):
            nominal = (prev.start_q6 + k * diff_q6 / 32.0) / 64.0 % 360.0
            start = self._last_nominal_deg is not None and nominal < self._last_nominal_deg
            self._last_nominal_deg = nominal
            angle = (nominal - offset_q3 / 8.0) % 360.0
            nodes.append(
                RplidarNode(
                    start_flag=start,
                    quality=47 if dist_mm else 0,
                    angle_cw_deg=angle,
                    range_m=dist_mm / 1000.0 if dist_mm else math.nan,
                )
            )
        return nodes


class ScanAssembler:
    """Groups nodes into revolutions.

    A revolution starts at a node with S set -- or, when that node was lost, where the
    angle falls back by more than 180 deg -- within ``START_WINDOW_DEG`` of 0 deg.  Nodes
    before the first start (a partial revolution) are dropped, and a revolution is complete
    when the next one starts.  A revolution whose nodes leave a gap wider than
    ``360 - MIN_COVERAGE_DEG`` is dropped whole (counted in ``revolutions_dropped``): on a
    noisy line a damaged node can pass the parser's checks, and half a revolution would
    reach a planner as open water where the other half had the obstacle.
    """

    START_WINDOW_DEG = 30.0  # a revolution begins this close to 0 deg (the parser's max_step_deg)
    MIN_COVERAGE_DEG = 330.0  # a revolution whose nodes leave a gap wider than 30 deg is not emitted

    def __init__(self) -> None:
        self._parts: list[NodeColumns] = []  # the revolution so far
        self._started = False
        self._last_angle: float | None = None
        self.nodes_dropped = 0
        self.revolutions_dropped = 0

    def push(self, nodes: list[RplidarNode]) -> list[RplidarScan]:
        """Add nodes in stream order; return the revolutions they complete."""
        return self.push_columns(NodeColumns.of_nodes(nodes))

    def push_columns(self, nodes: NodeColumns) -> list[RplidarScan]:
        """:meth:`push` for nodes in columns."""
        angle = nodes.angle_cw_deg
        n = len(angle)
        if n == 0:
            return []
        prev = np.empty(n)
        prev[1:] = angle[:-1]
        prev[0] = self._last_angle if self._last_angle is not None else math.nan
        with np.errstate(invalid="ignore"):
            wrapped = angle < prev - 180.0  # nan (no node before): False
        self._last_angle = float(angle[-1])
        boundary = nodes.start_flag.copy()
        if self._started:
            boundary |= wrapped
        elif boundary.any():  # a wrap counts once a revolution has started
            first = int(np.argmax(boundary))
            boundary[first + 1:] |= wrapped[first + 1:]
        # A revolution starts near 0 deg: a "wrap" anywhere else comes from a damaged node
        # that passed the checks (a noisy line), and would cut the revolution in two.
        boundary &= (angle < self.START_WINDOW_DEG) | (angle > 360.0 - self.START_WINDOW_DEG)
        scans: list[RplidarScan] = []
        begin = 0
        for b in np.flatnonzero(boundary).tolist():
            if self._started:
                if b > begin:
                    self._parts.append(_cut(nodes, begin, b))
                if self._parts:
                    scan = self._take()
                    if scan is not None:
                        scans.append(scan)
            else:
                self.nodes_dropped += b - begin
            self._started = True
            begin = b
        if self._started:
            self._parts.append(_cut(nodes, begin, n))
        else:
            self.nodes_dropped += n - begin
        return scans

    def _take(self) -> RplidarScan | None:
        nodes = NodeColumns.concat(self._parts)
        self._parts = []
        angle = nodes.angle_cw_deg
        if len(angle) == 0 or _covered_deg(angle) < self.MIN_COVERAGE_DEG:
            # Part of a sweep (nodes lost on a noisy line, or a start damaged): a planner
            # would take the sectors it lacks for open water.  Dropped whole.
            self.nodes_dropped += len(angle)
            self.revolutions_dropped += 1
            return None
        return RplidarScan(
            np.asarray(nodes.angle_cw_deg, dtype=float),
            np.asarray(nodes.range_m, dtype=float),
            np.asarray(nodes.quality, dtype=np.int16),
        )


def _covered_deg(angle_cw_deg: np.ndarray) -> float:
    """360 minus the widest gap between consecutive node angles (round the circle), deg."""
    a = np.sort(np.mod(angle_cw_deg, 360.0))
    gaps = np.diff(np.append(a, a[0] + 360.0))
    return float(360.0 - gaps.max())


def _cut(nodes: NodeColumns, begin: int, end: int) -> NodeColumns:
    return NodeColumns(*(column[begin:end] for column in nodes))


class RplidarClient:
    """Drives an RPLidar A1/A2 over a serial port (or a pty, or a pyserial URL).

    Every wait is bounded by ``timeout_s``; errors are :class:`RplidarError`.  Motor
    control (the adapter's DTR line, or SET_MOTOR_PWM on an A2) is not handled here.

    Parameters
    ----------
    port_or_url : str or serial.SerialBase
        Device path, pty (or its symlink), pyserial URL, or an open port.
    baud : int
        115200 for the A1 and A2M8 (256000 for the A2M12 and A3).
    timeout_s : float
        Longest wait for an answer, and for the next node while scanning, s.
    reset_settle_s : float
        Wait after RESET before the boot banner is discarded, s.
    """

    def __init__(
        self,
        port_or_url: str | serial.SerialBase,
        baud: int = 115200,
        *,
        timeout_s: float = 1.0,
        reset_settle_s: float = 0.5,
    ) -> None:
        for name, value in (("timeout_s", timeout_s), ("reset_settle_s", reset_settle_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if isinstance(port_or_url, serial.SerialBase):
            self.port = port_or_url
        else:
            self.port = serial.serial_for_url(port_or_url, baudrate=baud, timeout=0.01)
            self.port.reset_input_buffer()  # bytes that queued up before we opened are stale
        self._owns_port = not isinstance(port_or_url, serial.SerialBase)
        self.timeout_s = float(timeout_s)
        self.reset_settle_s = float(reset_settle_s)
        self._rx = bytearray()
        self._mode: str | None = None
        self._node_parser: RplidarNodeParser | RplidarCapsuleParser | None = None
        self._assembler = ScanAssembler()
        self.bytes_discarded = 0

    def __enter__(self) -> RplidarClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def scanning(self) -> bool:
        """True between :meth:`start_scan` and :meth:`stop` / :meth:`reset`."""
        return self._mode is not None

    @property
    def parser(self) -> RplidarNodeParser | RplidarCapsuleParser | None:
        """The stream parser of the running scan (its counters tell what was skipped)."""
        return self._node_parser

    # -- low level ---------------------------------------------------------------------

    def _send(self, cmd: int, payload: bytes = b"") -> None:
        self.port.write(encode_request(cmd, payload))
        self.port.flush()

    def _fill(self, deadline: float) -> bool:
        """Read what is there (waiting at most until ``deadline``); True if bytes came."""
        self.port.timeout = max(0.0, min(0.01, deadline - time.monotonic()))
        data = self.port.read(max(1, self.port.in_waiting))
        if data:
            self._rx += data
        return bool(data)

    def _read_descriptor(self, cmd: int) -> RplidarDescriptor:
        deadline = time.monotonic() + self.timeout_s
        while True:
            start = self._rx.find(bytes((SYNC, ANS_SYNC2)))
            if start < 0:
                keep = 1 if self._rx[-1:] == bytes((SYNC,)) else 0
                self.bytes_discarded += len(self._rx) - keep
                del self._rx[: len(self._rx) - keep]
            else:
                self.bytes_discarded += start
                del self._rx[:start]
                descriptor = decode_descriptor(bytes(self._rx[:DESCRIPTOR_BYTES]))
                if descriptor is not None:  # None until all 7 bytes are in
                    del self._rx[:DESCRIPTOR_BYTES]
                    return descriptor
            if time.monotonic() >= deadline:
                raise RplidarTimeoutError("no response descriptor", cmd, self.timeout_s)
            self._fill(deadline)

    def _read_exact(self, n: int, cmd: int) -> bytes:
        deadline = time.monotonic() + self.timeout_s
        while len(self._rx) < n:
            if time.monotonic() >= deadline:
                raise RplidarTimeoutError(
                    f"answer cut short ({len(self._rx)} of {n} bytes)", cmd, n
                )
            self._fill(deadline)
        data = bytes(self._rx[:n])
        del self._rx[:n]
        return data

    def _request(self, cmd: int, ans_type: int, min_size: int) -> bytes:
        if self.scanning:
            self.stop()
        self._send(cmd)
        descriptor = self._read_descriptor(cmd)
        if (
            descriptor.ans_type != ans_type
            or descriptor.mode != MODE_SINGLE
            or descriptor.size < min_size
        ):
            raise RplidarError("unexpected response descriptor", cmd, descriptor)
        return self._read_exact(descriptor.size, cmd)

    def _drain(self, quiet_s: float = 0.02) -> None:
        """Discard input until the line has been quiet for ``quiet_s`` (bounded)."""
        deadline = time.monotonic() + self.timeout_s
        quiet_until = time.monotonic() + quiet_s
        while time.monotonic() < min(deadline, quiet_until):
            if self._fill(min(deadline, quiet_until)):
                quiet_until = time.monotonic() + quiet_s
        self.bytes_discarded += len(self._rx)
        self._rx.clear()
        self.port.reset_input_buffer()

    # -- requests ----------------------------------------------------------------------

    def get_info(self) -> RplidarInfo:
        """Model, firmware, hardware and serial number (GET_INFO)."""
        data = self._request(CMD_GET_INFO, ANS_TYPE_DEVINFO, 20)
        return RplidarInfo(
            model=data[0],
            firmware_major=data[2],
            firmware_minor=data[1],
            hardware=data[3],
            serial_number=data[4:20].hex().upper(),
        )

    def get_health(self) -> RplidarHealth:
        """Health status and error code (GET_HEALTH)."""
        data = self._request(CMD_GET_HEALTH, ANS_TYPE_DEVHEALTH, 3)
        return RplidarHealth(
            status=HEALTH_STATUS.get(data[0], f"unknown {data[0]}"),
            error_code=int.from_bytes(data[1:3], "little"),
        )

    def get_sample_rate(self) -> RplidarSampleRate:
        """Time per measurement in standard and express scans (GET_SAMPLERATE, fw >= 1.17)."""
        data = self._request(CMD_GET_SAMPLERATE, ANS_TYPE_SAMPLERATE, 4)
        return RplidarSampleRate(
            int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:4], "little")
        )

    def start_scan(self, express: bool = False) -> None:
        """Start streaming: SCAN (5-byte nodes) or, with ``express``, legacy EXPRESS_SCAN."""
        if self.scanning:
            self.stop()
        if express:
            self._send(CMD_EXPRESS_SCAN, bytes(5))
            descriptor = self._read_descriptor(CMD_EXPRESS_SCAN)
            expected = (ANS_TYPE_CAPSULED, CAPSULE_BYTES)
        else:
            self._send(CMD_SCAN)
            descriptor = self._read_descriptor(CMD_SCAN)
            expected = (ANS_TYPE_MEASUREMENT, NODE_BYTES)
        if (descriptor.ans_type, descriptor.size) != expected or descriptor.mode != MODE_MULTI:
            raise RplidarError(
                "unexpected scan descriptor", CMD_EXPRESS_SCAN if express else CMD_SCAN, descriptor
            )
        self._mode = "express" if express else "scan"
        self._node_parser = RplidarCapsuleParser() if express else RplidarNodeParser()
        self._assembler = ScanAssembler()

    def stop(self) -> None:
        """Stop scanning (STOP) and discard the nodes still on the way."""
        self._send(CMD_STOP)
        self._mode = None
        time.sleep(0.002)  # the protocol asks the host to wait 1 ms after STOP
        self._drain()

    def reset(self) -> None:
        """Reboot the device (RESET), wait ``reset_settle_s`` and discard its boot banner."""
        self._send(CMD_RESET)
        self._mode = None
        time.sleep(self.reset_settle_s)
        self._drain()

    def iter_scans(self, max_scans: int | None = None) -> Iterator[RplidarScan]:
        """Yield revolutions of the running scan, in the device's clockwise convention.

        Parameters
        ----------
        max_scans : int, optional
            Stop after this many revolutions (the scan keeps running).

        Yields
        ------
        RplidarScan
            ``(angle_cw_deg, range_m, quality)`` of one revolution; a revolution is
            complete when the next one starts, and the partial first one is dropped.

        Raises
        ------
        RplidarError
            If no scan is running.
        RplidarTimeoutError
            If no node arrives for ``timeout_s``.
        """
        if self._node_parser is None or not self.scanning:
            raise RplidarError("iter_scans needs a running scan; call start_scan first")
        parser = self._node_parser
        count = 0
        deadline = time.monotonic() + self.timeout_s
        while max_scans is None or count < max_scans:
            if self._rx:
                if isinstance(parser, RplidarNodeParser):
                    nodes = parser.feed_columns(bytes(self._rx))
                else:
                    nodes = NodeColumns.of_nodes(parser.feed(bytes(self._rx)))
                self._rx.clear()
                if len(nodes.angle_cw_deg):
                    deadline = time.monotonic() + self.timeout_s
                for scan in self._assembler.push_columns(nodes):
                    yield scan
                    count += 1
                    if max_scans is not None and count >= max_scans:
                        return
            if time.monotonic() >= deadline:
                cmd = CMD_EXPRESS_SCAN if self._mode == "express" else CMD_SCAN
                raise RplidarTimeoutError("no measurement nodes", cmd, self.timeout_s)
            self._fill(deadline)

    def close(self) -> None:
        """Close the port if this client opened it (a running scan is not stopped)."""
        if self._owns_port:
            self.port.close()
