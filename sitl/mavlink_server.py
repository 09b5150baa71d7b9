"""MAVLink 2 face of the emulated flight controller: links, routing, streams, protocols.

A thin adapter between pymavlink connections and :class:`sitl.fc.FlightController`.
It owns no simulation state; the simulation loop calls, once per step::

    server.poll(t_s)                 # read every link, route, hand messages to the FC
    server.update(t_s, telemetry)    # due streams, status texts, protocol timeouts

Links are pymavlink connection strings that state their direction (``tcpin:host:port``,
``tcp:host:port``, ``udpin:host:port``, ``udpout:host:port``); a bare ``host:port`` is
refused.  The vehicle is ``MAV_SYSID`` (1) / component 1, speaking MAVLink 2.

Routing follows ArduPilot's ``MAVLink_routing``: every link learns the ``(sysid, compid)``
pairs it hears; a message with a target goes to the links that know the target (and is
processed here when it is for this vehicle); a message without a target, or to sysid 0,
goes to every other link and is processed here too.

Output is batched: what a link sends during one :meth:`MavlinkServer.poll` or
:meth:`MavlinkServer.update` (streams, replies, forwarded messages, in that order) goes
out in one write at its end, one system call per link and step instead of one per
message.

Streams run on simulated time: each message at 1 Hz by default, changed per link with
``MAV_CMD_SET_MESSAGE_INTERVAL`` or ``REQUEST_DATA_STREAM``; ``time_boot_ms`` and
``time_usec`` are simulated time since boot.  As on ArduPilot, an interval shorter than
25 ms (faster than 40 Hz) is refused with DENIED and the message keeps its rate, and
GLOBAL_POSITION_INT reads lat = lon = 0 until the EKF's origin is set.  GCS-facing protocol timeouts (mission
upload re-requests and abandonment) run on the wall clock, so that a GCS is not timed
out by a fast simulation.

Missions: the plan's id (``FlightController.mission_id``, a CRC-32 of items 1..N) travels
in the MAVLink 2 extension fields that the pymavlink dialect in use lacks:
MISSION_CURRENT ``mission_id`` (with ``total``, ``mission_state``, ``mission_mode``),
MISSION_COUNT ``opaque_id`` on download and MISSION_ACK ``opaque_id`` when an upload or a
clear is accepted; the messages are packed here with those fields appended.

Signing: with a key, every link signs what it sends and refuses unsigned or badly signed
messages except RADIO_STATUS (as ArduPilot's ``accept_unsigned_callback``), so unsigned
commands, overrides, parameter sets and mission uploads are dropped while telemetry
keeps flowing.
"""
from __future__ import annotations

import hashlib
import logging
import math
import re
import select
import struct
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.fc import (
    FlightController,
    MavResult,
    MissionItem,
    Mode,
    StatusText,
)
from sitl.fc_params import ALIASES, ParamError, UnknownParamError
from sitl.vessels import AisReport

__all__ = [
    "DEFAULT_STREAMS",
    "EndpointError",
    "MavlinkServer",
    "SigningKeyError",
    "Telemetry",
    "load_signing_key",
    "validate_endpoint",
]

logger = logging.getLogger(__name__)

VEHICLE_COMPID = 1
UINT16_MAX = 65535
_ENDPOINT_RE = re.compile(r"^(tcpin|tcp|udpin|udpout):([^:\s]+):(\d{1,5})$")

MSG = mavlink2  # message ids and enums, MAVLink 2
#: Messages streamed at 1 Hz by default, by id.
DEFAULT_STREAMS: tuple[int, ...] = (
    MSG.MAVLINK_MSG_ID_HEARTBEAT,
    MSG.MAVLINK_MSG_ID_SYS_STATUS,
    MSG.MAVLINK_MSG_ID_SYSTEM_TIME,
    MSG.MAVLINK_MSG_ID_GPS_RAW_INT,
    MSG.MAVLINK_MSG_ID_SCALED_IMU,
    MSG.MAVLINK_MSG_ID_RAW_IMU,
    MSG.MAVLINK_MSG_ID_ATTITUDE,
    MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    MSG.MAVLINK_MSG_ID_MISSION_CURRENT,
    MSG.MAVLINK_MSG_ID_RC_CHANNELS,
    MSG.MAVLINK_MSG_ID_VFR_HUD,
    MSG.MAVLINK_MSG_ID_HOME_POSITION,
)
_ON_REQUEST_ONLY = (MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)

#: REQUEST_DATA_STREAM groups (ArduPilot's GCS_MAVLink stream sets, reduced to ours).
_DATA_STREAMS: dict[int, tuple[int, ...]] = {
    MSG.MAV_DATA_STREAM_RAW_SENSORS: (MSG.MAVLINK_MSG_ID_RAW_IMU, MSG.MAVLINK_MSG_ID_SCALED_IMU),
    MSG.MAV_DATA_STREAM_EXTENDED_STATUS: (
        MSG.MAVLINK_MSG_ID_SYS_STATUS,
        MSG.MAVLINK_MSG_ID_GPS_RAW_INT,
        MSG.MAVLINK_MSG_ID_MISSION_CURRENT,
    ),
    MSG.MAV_DATA_STREAM_RC_CHANNELS: (MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, MSG.MAVLINK_MSG_ID_RC_CHANNELS),
    MSG.MAV_DATA_STREAM_POSITION: (MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    MSG.MAV_DATA_STREAM_EXTRA1: (MSG.MAVLINK_MSG_ID_ATTITUDE,),
    MSG.MAV_DATA_STREAM_EXTRA2: (MSG.MAVLINK_MSG_ID_VFR_HUD,),
    MSG.MAV_DATA_STREAM_EXTRA3: (MSG.MAVLINK_MSG_ID_SYSTEM_TIME, MSG.MAVLINK_MSG_ID_HOME_POSITION),
}
_DATA_STREAMS[MSG.MAV_DATA_STREAM_ALL] = tuple(sorted({m for ms in _DATA_STREAMS.values() for m in ms}))

#: The shortest interval SET_MESSAGE_INTERVAL accepts: ArduPilot answers DENIED to a
#: shorter one and keeps the old rate (seen on its Rover SITL, ARDUPILOT.md).
MIN_INTERVAL_US = 25_000
_UNSIGNED_ALLOWED = frozenset({MSG.MAVLINK_MSG_ID_RADIO_STATUS})
_PARAMS_PER_UPDATE = 40
_MAX_MESSAGES_PER_POLL = 500
MISSION_UPLOAD_TIMEOUT_S = 8.0  # ArduPilot's upload_timeout_ms
MISSION_REREQUEST_S = 1.0  # ArduPilot re-requests an item after 1 s (plus stream slowdown)
_MAG_HORIZONTAL_MGAUSS = 300.0
_MAG_DOWN_MGAUSS = 400.0
_BATTERY_V = 14.8  # the boat's 4S Li-Po (SPEC.md), no battery model


class EndpointError(ValueError):
    """A connection string does not name a direction, host and port."""


class SigningKeyError(ValueError):
    """A signing key file is missing, empty or malformed."""


def validate_endpoint(endpoint: str) -> str:
    """Return ``endpoint`` if it is ``tcpin|tcp|udpin|udpout:host:port``, else raise.

    A bare ``host:port`` is refused: pymavlink would silently take it as UDP.
    """
    m = _ENDPOINT_RE.match(endpoint.strip())
    if m is None:
        raise EndpointError(
            f"bad MAVLink endpoint {endpoint!r}: use tcpin:HOST:PORT, tcp:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT"
        )
    port = int(m.group(3))
    if not 0 < port < 65536:
        raise EndpointError(f"bad port {port} in MAVLink endpoint {endpoint!r}")
    return endpoint.strip()


def load_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key file.

    The file holds either the 32-byte key itself, or 64 hex digits, or a passphrase whose
    SHA-256 is the key (as MAVProxy's ``signing setup PASSPHRASE`` derives it).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {str(p)!r}: {exc.strerror}") from None
    if len(data) == 32:
        return data
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise SigningKeyError(f"signing key {str(p)!r} is neither 32 raw bytes nor text ({len(data)} bytes)") from None
    if not text:
        raise SigningKeyError(f"signing key file {str(p)!r} is empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


@dataclass(frozen=True, slots=True)
class Telemetry:
    """What the flight controller's sensors and estimator report at ``t_s``.

    Everything here is measured (with the sensors' errors), not ground truth.
    Angles: radians, heading clockwise from north, roll starboard-down, pitch bow-up.
    Vectors are FRD (body) or NED (world) as named.
    """

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    gps_fix_type: int
    satellites: int
    hdop: float
    vel_north_m_s: float
    vel_east_m_s: float
    ground_speed_m_s: float
    course_rad: float
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    gyro_frd_rad_s: tuple[float, float, float]
    accel_frd_m_s2: tuple[float, float, float]
    compass_heading_rad: float


class _Batch:
    """The file a link's MAVLink encoder writes to: bytes wait here until :meth:`flush`.

    ``drop`` discards them instead (a link blacked out); ``corrupt`` passes them through a
    noisy line first (:meth:`MavlinkServer.set_corruption`).
    """

    __slots__ = ("conn", "buf", "drop", "corrupt")

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.buf = bytearray()
        self.drop = False
        self.corrupt: Callable[[bytes], bytes] | None = None

    def write(self, data: bytes) -> None:
        self.buf += data

    def flush(self) -> None:
        if self.buf:
            data = bytes(self.buf)
            self.buf.clear()
            if self.drop:
                return
            if self.corrupt is not None:
                data = self.corrupt(data)
            self.conn.write(data)


@dataclass(slots=True)
class _Link:
    index: int
    endpoint: str
    conn: Any
    routes: set[tuple[int, int]]
    intervals_s: dict[int, float | None]
    next_due_s: dict[int, float]
    param_queue: deque[int]
    out: _Batch
    earliest_due_s: float = -math.inf  # min of next_due_s; -inf: recompute on the next update

    @property
    def mav(self) -> Any:
        return self.conn.mav


@dataclass(slots=True)
class _Upload:
    link: _Link
    sysid: int
    compid: int
    request_i: int
    request_last: int
    last_receive_wall_s: float
    last_request_wall_s: float


class _MissionCurrentExt(mavlink2.MAVLink_mission_current_message):
    """MISSION_CURRENT with its MAVLink 2 extensions ``mission_id``, ``fence_id`` and
    ``rally_points_id`` (common.xml since 2023; the pymavlink dialect here stops at
    ``mission_mode``).  Extensions follow the base fields in declaration order and are
    not part of CRC_EXTRA, so any MAVLink 2 parser reads the message; an older one just
    ignores the extra bytes."""

    def __init__(self, seq: int, total: int, mission_state: int, mission_mode: int, mission_id: int) -> None:
        super().__init__(seq, total, mission_state, mission_mode)
        self.mission_id = mission_id
        self.fence_id = 0
        self.rally_points_id = 0

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack(
            "<HHBBIII", self.seq, self.total, self.mission_state, self.mission_mode,
            self.mission_id, self.fence_id, self.rally_points_id,
        )
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


class _MissionCountExt(mavlink2.MAVLink_mission_count_message):
    """MISSION_COUNT with its MAVLink 2 extension ``opaque_id`` (the plan's id on download)."""

    def __init__(self, target_system: int, target_component: int, count: int, mission_type: int, opaque_id: int) -> None:
        super().__init__(target_system, target_component, count, mission_type)
        self.opaque_id = opaque_id

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack(
            "<HBBBI", self.count, self.target_system, self.target_component, self.mission_type, self.opaque_id
        )
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


class _MissionAckExt(mavlink2.MAVLink_mission_ack_message):
    """MISSION_ACK with its MAVLink 2 extension ``opaque_id`` (the new plan's id on upload)."""

    def __init__(self, target_system: int, target_component: int, type: int, mission_type: int, opaque_id: int) -> None:  # noqa: A002
        super().__init__(target_system, target_component, type, mission_type)
        self.opaque_id = opaque_id

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack(
            "<BBBBI", self.target_system, self.target_component, self.type, self.mission_type, self.opaque_id
        )
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def _deg_e7(value_deg: float) -> int:
    return int(round(value_deg * 1e7))


def _cdeg_360(angle_rad: float) -> int:
    return int(round(math.degrees(angle_rad) * 100.0)) % 36000


def _clamp_int(value: float, lo: int, hi: int) -> int:
    return int(max(lo, min(hi, round(value))))


class MavlinkServer:
    """The vehicle's MAVLink links, bound to one flight controller.

    Parameters
    ----------
    fc : FlightController
        The controller whose state is reported and which receives commands.
    endpoints : sequence of str
        pymavlink connection strings, see :func:`validate_endpoint`.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key; None disables signing.
    param_save_path : str or Path, optional
        Where ``PREFLIGHT_STORAGE`` and every accepted ``PARAM_SET`` save the parameters
        (``.parm``); None keeps them in memory only.
    epoch_unix_s : float
        UNIX time at simulated time 0, for SYSTEM_TIME.
    wall_clock : callable
        Wall clock for protocol timeouts (injected for tests), default ``time.monotonic``.
    """

    def __init__(
        self,
        fc: FlightController,
        endpoints: Sequence[str],
        *,
        signing_key: bytes | None = None,
        param_save_path: str | Path | None = None,
        epoch_unix_s: float = 1_596_240_000.0,
        wall_clock: Callable[[], float] = time.monotonic,
        min_interval_us: int = MIN_INTERVAL_US,
    ) -> None:
        if not endpoints:
            raise EndpointError("at least one MAVLink endpoint is needed")
        checked = [validate_endpoint(e) for e in endpoints]
        if signing_key is not None and len(signing_key) != 32:
            raise SigningKeyError(f"signing key must be 32 bytes, got {len(signing_key)}")
        self.fc = fc
        self.sysid = fc.sysid
        self.compid = VEHICLE_COMPID
        self.signing_key = signing_key
        self.param_save_path = Path(param_save_path) if param_save_path is not None else None
        self.epoch_unix_s = epoch_unix_s
        self.min_interval_us = min_interval_us  # a shorter SET_MESSAGE_INTERVAL is DENIED
        self._wall = wall_clock
        self._links: list[_Link] = []
        self._upload: _Upload | None = None
        self._t_s = 0.0
        self._last_telem: Telemetry | None = None
        self.received_count = 0
        self.rejected_count = 0
        #: Commands that drive the outputs received so far (RC_CHANNELS_OVERRIDE, and
        #: DO_SET_SERVO in COMMAND_LONG / COMMAND_INT): what a lockstep simulation waits for.
        self.drive_commands = 0
        self._blackout = False
        try:
            for i, endpoint in enumerate(checked):
                self._links.append(self._open(i, endpoint))
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ links
    def _open(self, index: int, endpoint: str) -> _Link:
        try:
            conn = mavutil.mavlink_connection(endpoint, source_system=self.sysid, source_component=self.compid)
        except OSError as exc:
            raise EndpointError(f"cannot open MAVLink endpoint {endpoint!r}: {exc.strerror or exc}") from None
        # speak MAVLink 2 from the first byte, without touching pymavlink's global dialect;
        # the encoder writes to a batch that flush() sends in one write
        out = _Batch(conn)
        conn.mav = mavlink2.MAVLink(out, srcSystem=self.sysid, srcComponent=self.compid)
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        if self.signing_key is not None:
            conn.setup_signing(
                self.signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=self._accept_unsigned,
                link_id=index + 1,
            )
        logger.info("MAVLink link %d on %s", index, endpoint)
        return _Link(index, endpoint, conn, set(), {m: 1.0 for m in DEFAULT_STREAMS}, {}, deque(), out)

    # ------------------------------------------------------------------ faults
    @property
    def blackout(self) -> bool:
        """While True every link is silent both ways: what arrives is read and dropped,
        nothing is sent (a telemetry radio out of range, or the flight controller off)."""
        return self._blackout

    @blackout.setter
    def blackout(self, on: bool) -> None:
        on = bool(on)
        if on != self._blackout:
            self._blackout = on
            for link in self._links:
                link.out.drop = on
                link.out.buf.clear()

    def set_corruption(self, corrupt_in: Callable[[bytes], bytes] | None,
                       corrupt_out: Callable[[bytes], bytes] | None) -> None:
        """Pass the bytes each link receives through ``corrupt_in`` before the parser, and
        those it sends through ``corrupt_out`` (None: clean), as a noisy radio does."""
        for link in self._links:
            link.out.corrupt = corrupt_out
            conn = link.conn
            if corrupt_in is None:
                conn.__dict__.pop("recv", None)  # the class's own recv again
            else:
                clean = type(conn).recv.__get__(conn)
                conn.recv = lambda n=None, _clean=clean, _c=corrupt_in: _c(_clean(n))

    def rebooted(self, fc: FlightController) -> None:
        """The flight controller rebooted: serve ``fc`` from now on, with the links' stream
        rates back to their defaults, no parameter stream and no upload in progress (what
        a companion set before the reboot is gone, as on ArduPilot)."""
        self.fc = fc
        self._upload = None
        for link in self._links:
            link.intervals_s = {m: 1.0 for m in DEFAULT_STREAMS}
            link.next_due_s = {}
            link.param_queue.clear()
            link.earliest_due_s = -math.inf

    @staticmethod
    def _accept_unsigned(mav: Any, msg_id: int) -> bool:
        del mav
        return msg_id in _UNSIGNED_ALLOWED

    @property
    def endpoints(self) -> tuple[str, ...]:
        return tuple(link.endpoint for link in self._links)

    def flush(self) -> None:
        """Send what every link has batched."""
        for link in self._links:
            try:
                link.out.flush()
            except OSError as exc:
                logger.warning("link %s: %s", link.endpoint, exc)

    def close(self) -> None:
        """Close every link (idempotent)."""
        self.flush()
        for link in self._links:
            try:
                link.conn.close()
            except OSError as exc:
                logger.warning("closing %s: %s", link.endpoint, exc)
        self._links = []

    def __enter__(self) -> MavlinkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stream_interval_s(self, link_index: int, msg_id: int) -> float | None:
        """Current interval of ``msg_id`` on a link (None: not streamed)."""
        return self._links[link_index].intervals_s.get(msg_id)

    # ------------------------------------------------------------------ receive and route
    def poll(self, t_s: float) -> int:
        """Read what every link has; route and handle it. Returns messages handled."""
        self._t_s = t_s
        handled = 0
        for link in self._links_with_input():
            for _ in range(_MAX_MESSAGES_PER_POLL):
                try:
                    msg = link.conn.recv_msg()
                except (OSError, mavlink2.MAVError) as exc:
                    logger.warning("link %s: %s", link.endpoint, exc)
                    break
                if msg is None:
                    break
                if self._blackout:
                    continue
                if msg.get_type() == "BAD_DATA":
                    if "signature" in str(getattr(msg, "reason", "")).lower():
                        self.rejected_count += 1
                    continue
                handled += 1
                self.received_count += 1
                self._route(link, msg)
        if handled:
            self.flush()
        return handled

    def wait_input(self, timeout_s: float) -> bool:
        """Block until a link has bytes (or a connection) to read, at most ``timeout_s`` (wall).

        True when something is readable or already buffered; a link whose descriptor
        cannot be selected on counts as readable (the caller polls it).
        """
        fds = []
        for link in self._links:
            fd = getattr(link.conn, "fd", None)
            if not (isinstance(fd, int) and fd >= 0) or link.conn.mav.buf_len() > 0:
                return True
            fds.append(fd)
        if not fds:
            return False
        try:
            return bool(select.select(fds, [], [], max(0.0, timeout_s))[0])
        except (OSError, ValueError):  # a descriptor closed under us: let the caller poll
            return True

    def _links_with_input(self) -> list[_Link]:
        """Links with bytes to read, or a message already buffered by pymavlink's parser.

        One ``select`` for all links: cheaper than a ``recv`` (and, on an idle ``tcpin``,
        an ``accept``) per link and step.  A link whose descriptor cannot be selected on
        is always read.
        """
        links = list(self._links)
        fds = [getattr(link.conn, "fd", None) for link in links]
        selectable = [fd for fd in fds if isinstance(fd, int) and fd >= 0]
        try:
            readable = set(select.select(selectable, [], [], 0)[0]) if selectable else set()
        except (OSError, ValueError):  # a descriptor closed under us: read everything
            return links
        return [
            link
            for link, fd in zip(links, fds, strict=True)
            if not (isinstance(fd, int) and fd >= 0) or fd in readable or link.conn.mav.buf_len() > 0
        ]

    def _route(self, link: _Link, msg: Any) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src[0] != 0 and src != (self.sysid, self.compid):
            link.routes.add(src)
        fields = msg.get_fieldnames()
        target_sys = int(msg.target_system) if "target_system" in fields else -1
        target_comp = int(msg.target_component) if "target_component" in fields else -1
        broadcast_sys = target_sys in (0, -1)
        broadcast_comp = target_comp in (0, -1)
        match_sys = broadcast_sys or target_sys == self.sysid
        local = match_sys and (broadcast_comp or target_comp == self.compid)
        forwarded = False
        if not (local and not broadcast_sys and not broadcast_comp):
            buf = msg.get_msgbuf()
            for other in self._links:
                if other is link:
                    continue
                if broadcast_sys or any(
                    s == target_sys and (broadcast_comp or c == target_comp) for s, c in other.routes
                ):
                    other.out.write(buf)
                    forwarded = True
        if local or (not forwarded and match_sys):
            self._handle(link, msg)

    # ------------------------------------------------------------------ local handling
    def _handle(self, link: _Link, msg: Any) -> None:
        kind = msg.get_type()
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is not None:
            handler(link, msg)

    def _on_heartbeat(self, link: _Link, msg: Any) -> None:
        del link
        self.fc.handle_heartbeat(self._t_s, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_rc_channels_override(self, link: _Link, msg: Any) -> None:
        del link
        values = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
        self.fc.handle_rc_override(self._t_s, msg.get_srcSystem(), values)
        self.drive_commands += 1

    def _on_set_mode(self, link: _Link, msg: Any) -> None:
        ok = bool(msg.base_mode & MSG.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self.fc.set_mode(self._t_s, msg.custom_mode)
        result = MavResult.ACCEPTED if ok else MavResult.FAILED
        link.mav.command_ack_send(MSG.MAVLINK_MSG_ID_SET_MODE, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_command_long(self, link: _Link, msg: Any) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(link, msg, int(msg.command), params)

    def _on_command_int(self, link: _Link, msg: Any) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._command(link, msg, int(msg.command), params)

    def _command(self, link: _Link, msg: Any, command: int, params: list[float]) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if command == MSG.MAV_CMD_DO_SET_SERVO:
            self.drive_commands += 1
        then: int | None = None  # a message to send after the ACK, as ArduPilot defers it
        if command == MSG.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(link, int(params[0]), params[1])
        elif command == MSG.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(params[0])
            interval = link.intervals_s.get(msg_id)
            link.mav.message_interval_send(msg_id, -1 if interval is None else int(interval * 1e6))
            result = MavResult.ACCEPTED
        elif command == MSG.MAV_CMD_REQUEST_MESSAGE:
            then = int(params[0])
            known = then in DEFAULT_STREAMS or then in _ON_REQUEST_ONLY
            result = MavResult.ACCEPTED if known else MavResult.FAILED
        elif command == MSG.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            then = MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            result = MavResult.ACCEPTED
        elif command == MSG.MAV_CMD_PREFLIGHT_STORAGE:
            result = self._storage(int(round(params[0])))
        else:
            result = self.fc.command(self._t_s, command, params, src[0], src[1]).result
            if command == MSG.MAV_CMD_DO_SET_MISSION_CURRENT:
                then = MSG.MAVLINK_MSG_ID_MISSION_CURRENT  # as MISSION_SET_CURRENT does
        link.mav.command_ack_send(command, int(result), 0, 0, src[0], src[1])
        if then is not None and result == MavResult.ACCEPTED:
            self._send_one(link, then, self._last_telem)
        self._flush_statustexts()

    def _set_message_interval(self, link: _Link, msg_id: int, interval_us: float) -> MavResult:
        if msg_id not in DEFAULT_STREAMS and msg_id not in _ON_REQUEST_ONLY:
            return MavResult.FAILED
        if 0 < interval_us < self.min_interval_us:
            # ArduPilot refuses faster than 40 Hz and keeps the message's old rate
            logger.info("link %d: message %d interval %g us refused (< %d)", link.index, msg_id, interval_us,
                        self.min_interval_us)
            return MavResult.DENIED
        if interval_us < 0:
            link.intervals_s[msg_id] = None
        elif interval_us == 0:
            link.intervals_s[msg_id] = 1.0 if msg_id in DEFAULT_STREAMS else None
        else:
            link.intervals_s[msg_id] = interval_us * 1e-6
        link.next_due_s.pop(msg_id, None)
        link.earliest_due_s = -math.inf
        logger.info("link %d: message %d interval %s", link.index, msg_id, link.intervals_s[msg_id])
        return MavResult.ACCEPTED

    def _on_request_data_stream(self, link: _Link, msg: Any) -> None:
        ids = _DATA_STREAMS.get(int(msg.req_stream_id), ())
        for msg_id in ids:
            if msg.start_stop == 0 or msg.req_message_rate == 0:
                link.intervals_s[msg_id] = None
            else:
                link.intervals_s[msg_id] = 1.0 / msg.req_message_rate
            link.next_due_s.pop(msg_id, None)
        link.earliest_due_s = -math.inf

    def _storage(self, action: int) -> MavResult:
        if action == 1:  # write parameters
            return MavResult.ACCEPTED if self._save_params() else MavResult.FAILED
        return MavResult.ACCEPTED

    def _save_params(self) -> bool:
        if self.param_save_path is None:
            return True
        try:
            self.fc.params.save_parm(self.param_save_path)
        except OSError as exc:
            logger.error("saving parameters to %s: %s", self.param_save_path, exc)
            return False
        return True

    def _on_set_position_target_local_ned(self, link: _Link, msg: Any) -> None:
        del link
        if not msg.type_mask & 0b111:  # position given
            self.fc.set_guided_target(self._t_s, float(msg.x), float(msg.y))

    def _on_set_position_target_global_int(self, link: _Link, msg: Any) -> None:
        del link
        if not msg.type_mask & 0b111:
            north_m, east_m = self.fc.local_ne_m(msg.lat_int * 1e-7, msg.lon_int * 1e-7)
            self.fc.set_guided_target(self._t_s, north_m, east_m)

    # ------------------------------------------------------------------ parameters
    def _send_param(self, link: _Link, name: str, index: int) -> None:
        params = self.fc.params
        mav_type = params.mav_type(name)
        link.mav.param_value_send(name.encode("ascii"), float(params.get(name)), mav_type, params.count, index)

    def _on_param_request_list(self, link: _Link, msg: Any) -> None:
        del msg
        link.param_queue = deque(range(self.fc.params.count))

    def _on_param_request_read(self, link: _Link, msg: Any) -> None:
        params = self.fc.params
        if msg.param_index >= 0:
            if msg.param_index >= params.count:
                return  # no reply, as ArduPilot
            self._send_param(link, params.name_at(msg.param_index), msg.param_index)
            return
        name = _param_name(msg.param_id)
        try:
            index = params.index_of(name)
        except UnknownParamError:
            return
        # asked by an old name (alias): answer under that name, as the asker expects
        self._send_param(link, name.upper() if name.upper() in ALIASES else params.canonical(name), index)

    def _on_param_set(self, link: _Link, msg: Any) -> None:
        params = self.fc.params
        name = _param_name(msg.param_id)
        try:
            canonical = params.canonical(name)
            params.set(name, float(msg.param_value))
        except (UnknownParamError, ParamError) as exc:
            logger.info("PARAM_SET %r ignored: %s", name, exc)
            return  # no reply, as ArduPilot
        index = params.index_of(canonical)
        for each in self._links:  # ArduPilot reports a change on every link
            self._send_param(each, canonical, index)
        if name.upper() != canonical:
            self._send_param(link, name.upper(), UINT16_MAX)
        self._save_params()

    def _stream_params(self, link: _Link) -> None:
        for _ in range(min(_PARAMS_PER_UPDATE, len(link.param_queue))):
            index = link.param_queue.popleft()
            self._send_param(link, self.fc.params.name_at(index), index)

    # ------------------------------------------------------------------ missions
    def _mission_ack(self, link: _Link, sysid: int, compid: int, result: int, mission_type: int = 0) -> None:
        # an accepted upload or clear carries the new plan's id (opaque_id), others 0
        ok = result == MSG.MAV_MISSION_ACCEPTED and mission_type == MSG.MAV_MISSION_TYPE_MISSION
        link.mav.send(_MissionAckExt(sysid, compid, result, mission_type, self.fc.mission_id if ok else 0))

    def _on_mission_count(self, link: _Link, msg: Any) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", 0) != MSG.MAV_MISSION_TYPE_MISSION:
            self._mission_ack(link, *src, MSG.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        if self._upload is not None and (self._upload.sysid, self._upload.compid) != src:
            self._mission_ack(link, *src, MSG.MAV_MISSION_DENIED)
            return
        if msg.count > self.fc.config.max_mission_items:
            self._mission_ack(link, *src, MSG.MAV_MISSION_NO_SPACE)
            return
        self.fc.mission_truncate(msg.count)
        if msg.count == 0:
            self._upload = None
            self.fc.mission_clear()
            self._mission_ack(link, *src, MSG.MAV_MISSION_ACCEPTED)
            return
        now = self._wall()
        self._upload = _Upload(link, src[0], src[1], 0, msg.count - 1, now, now)
        link.mav.mission_request_int_send(src[0], src[1], 0, MSG.MAV_MISSION_TYPE_MISSION)

    def _on_mission_item_int(self, link: _Link, msg: Any) -> None:
        self._mission_item(link, msg, int(msg.x), int(msg.y))

    def _on_mission_item(self, link: _Link, msg: Any) -> None:
        self._mission_item(link, msg, _deg_e7(msg.x), _deg_e7(msg.y))

    def _mission_item(self, link: _Link, msg: Any, x: int, y: int) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        up = self._upload
        if up is None:
            self._mission_ack(link, *src, MSG.MAV_MISSION_ERROR)
            return
        if msg.seq != up.request_i:
            self._mission_ack(link, *src, MSG.MAV_MISSION_INVALID_SEQUENCE)
            return
        if src != (up.sysid, up.compid):
            self._mission_ack(link, *src, MSG.MAV_MISSION_DENIED)
            return
        item = MissionItem(
            seq=int(msg.seq),
            command=int(msg.command),
            frame=int(msg.frame),
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
        )
        if not self.fc.mission_store_item(item):
            self._mission_ack(link, *src, MSG.MAV_MISSION_ERROR)
            self._upload = None
            return
        up.last_receive_wall_s = self._wall()
        up.request_i += 1
        if up.request_i > up.request_last:
            self._upload = None
            self._mission_ack(link, *src, MSG.MAV_MISSION_ACCEPTED)
            logger.info("mission of %d items received", len(self.fc.mission))
            return
        up.last_request_wall_s = up.last_receive_wall_s
        link.mav.mission_request_int_send(up.sysid, up.compid, up.request_i, MSG.MAV_MISSION_TYPE_MISSION)

    def _mission_timeouts(self) -> None:
        up = self._upload
        if up is None:
            return
        now = self._wall()
        if now - up.last_receive_wall_s > MISSION_UPLOAD_TIMEOUT_S:
            self._upload = None
            self._mission_ack(up.link, up.sysid, up.compid, MSG.MAV_MISSION_OPERATION_CANCELLED)
            logger.warning("mission upload timed out at item %d", up.request_i)
        elif now - up.last_request_wall_s > MISSION_REREQUEST_S:
            up.last_request_wall_s = now
            up.link.mav.mission_request_int_send(up.sysid, up.compid, up.request_i, MSG.MAV_MISSION_TYPE_MISSION)

    def _on_mission_request_list(self, link: _Link, msg: Any) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", 0) != MSG.MAV_MISSION_TYPE_MISSION:
            link.mav.mission_count_send(src[0], src[1], 0, msg.mission_type)
            return
        if self._upload is not None:
            self._mission_ack(link, *src, MSG.MAV_MISSION_DENIED)
            return
        link.mav.send(
            _MissionCountExt(src[0], src[1], len(self.fc.mission), MSG.MAV_MISSION_TYPE_MISSION, self.fc.mission_id)
        )

    def _on_mission_request_int(self, link: _Link, msg: Any) -> None:
        self._mission_request(link, msg, as_int=True)

    def _on_mission_request(self, link: _Link, msg: Any) -> None:
        self._mission_request(link, msg, as_int=False)

    def _mission_request(self, link: _Link, msg: Any, *, as_int: bool) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None:
            self._mission_ack(link, *src, MSG.MAV_MISSION_DENIED)
            return
        item = self.fc.mission_item(int(msg.seq))
        if item is None or getattr(msg, "mission_type", 0) != MSG.MAV_MISSION_TYPE_MISSION:
            self._mission_ack(link, *src, MSG.MAV_MISSION_INVALID_SEQUENCE)
            return
        current = 1 if item.seq == self.fc.mission_current else 0
        if as_int:
            link.mav.mission_item_int_send(
                src[0], src[1], item.seq, item.frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, 0,
            )
        else:
            link.mav.mission_item_send(
                src[0], src[1], item.seq, item.frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.lat_deg, item.lon_deg, item.z, 0,
            )

    def _on_mission_clear_all(self, link: _Link, msg: Any) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None:
            self._mission_ack(link, *src, MSG.MAV_MISSION_ERROR)
            return
        self.fc.mission_clear()
        self._mission_ack(link, *src, MSG.MAV_MISSION_ACCEPTED)

    def _on_mission_set_current(self, link: _Link, msg: Any) -> None:
        if not self.fc.mission_set_current(int(msg.seq)):
            logger.info("MISSION_SET_CURRENT %d: no such item", msg.seq)
        self._send_one(link, MSG.MAVLINK_MSG_ID_MISSION_CURRENT, self._last_telem)

    # ------------------------------------------------------------------ sending
    def update(self, t_s: float, telemetry: Telemetry | None) -> None:
        """Send what is due at ``t_s``: streams, status texts, parameters, re-requests."""
        self._t_s = t_s
        if telemetry is not None:
            self._last_telem = telemetry
        self._flush_statustexts()
        for link in self._links:
            if t_s + 1e-9 >= link.earliest_due_s:
                earliest = math.inf
                for msg_id, interval in link.intervals_s.items():
                    if interval is None:
                        continue
                    due = link.next_due_s.get(msg_id)
                    if due is None or t_s + 1e-9 >= due:
                        if self._send_one(link, msg_id, self._last_telem):
                            nxt = (due if due is not None else t_s) + interval
                            due = link.next_due_s[msg_id] = nxt if nxt > t_s else t_s + interval
                        else:
                            due = -math.inf  # not sendable yet: try again next step
                    earliest = min(earliest, due)
                link.earliest_due_s = earliest
            if link.param_queue:
                self._stream_params(link)
        self._mission_timeouts()
        self.flush()

    def _flush_statustexts(self) -> None:
        for text in self.fc.drain_statustexts():
            self.send_statustext(text)

    def send_statustext(self, text: StatusText) -> None:
        """Queue a STATUSTEXT on every link (sent at the next flush: the end of this poll or update)."""
        for link in self._links:
            link.mav.statustext_send(text.severity, text.text.encode("ascii", "replace")[:50])

    def send_ais(self, report: AisReport) -> None:
        """Queue one AIS_VESSEL (id 301) on every link, from the vehicle (sent at the next flush).

        ArduPilot's AP_AIS sends each vessel's report to every ground-station link when its
        receiver has decoded a new one; there is no stream rate to set.
        """
        r = report
        for link in self._links:
            link.mav.ais_vessel_send(
                r.MMSI, r.lat, r.lon, r.COG, r.heading, r.velocity, r.turn_rate, r.navigational_status, r.type,
                r.dimension_bow, r.dimension_stern, r.dimension_port, r.dimension_starboard,
                r.callsign.encode("ascii"), r.name.encode("ascii"), r.tslc, r.flags,
            )

    def _send_one(self, link: _Link, msg_id: int, tm: Telemetry | None) -> bool:
        """Send message ``msg_id`` now on ``link``; False if it cannot be sent (yet)."""
        fc = self.fc
        mav = link.mav
        t_s = self._t_s
        boot_ms = int(t_s * 1000.0) & 0xFFFFFFFF
        usec = int(t_s * 1e6)
        if msg_id == MSG.MAVLINK_MSG_ID_HEARTBEAT:
            if fc.mode == Mode.INITIALISING:
                status = MSG.MAV_STATE_CALIBRATING
            elif fc.failsafe_active:
                status = MSG.MAV_STATE_CRITICAL
            else:
                status = MSG.MAV_STATE_ACTIVE if fc.armed else MSG.MAV_STATE_STANDBY
            mav.heartbeat_send(
                MSG.MAV_TYPE_SURFACE_BOAT, MSG.MAV_AUTOPILOT_ARDUPILOTMEGA, fc.base_mode, int(fc.mode), status
            )
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_SYSTEM_TIME:
            mav.system_time_send(int((self.epoch_unix_s + t_s) * 1e6), boot_ms)
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            mav.servo_output_raw_send(usec & 0xFFFFFFFF, 0, *fc.servo_pwm)
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_RC_CHANNELS:
            chans = list(fc.rc_in_pwm) + [UINT16_MAX, UINT16_MAX]
            mav.rc_channels_send(boot_ms, len(fc.rc_in_pwm), *chans, 255)
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_MISSION_CURRENT:
            total = max(len(fc.mission) - 1, 0)  # home (item 0) excluded, as ArduPilot
            mav.send(_MissionCurrentExt(fc.mission_current, total, fc.mission_state, fc.mission_mode, fc.mission_id))
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_HOME_POSITION:
            home = fc.home
            if home is None:
                return False
            mav.home_position_send(
                _deg_e7(home.lat_deg), _deg_e7(home.lon_deg), int(home.alt_m * 1000), 0.0, 0.0, 0.0,
                (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, usec,
            )
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                MSG.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MSG.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | MSG.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MSG.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | MSG.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MSG.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            )
            version = (4 << 24) | (6 << 16) | (0 << 8) | 255  # 4.6.0 official
            mav.autopilot_version_send(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (
                MSG.MAV_SYS_STATUS_SENSOR_3D_GYRO
                | MSG.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | MSG.MAV_SYS_STATUS_SENSOR_3D_MAG
                | MSG.MAV_SYS_STATUS_SENSOR_GPS
                | MSG.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                | MSG.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            )
            healthy = sensors if tm is not None and tm.gps_fix_type >= 3 else sensors & ~MSG.MAV_SYS_STATUS_SENSOR_GPS
            mav.sys_status_send(sensors, sensors, healthy, 100, int(_BATTERY_V * 1000), -1, -1, 0, 0, 0, 0, 0, 0)
            return True
        if tm is None:
            return False
        if msg_id == MSG.MAVLINK_MSG_ID_GPS_RAW_INT:
            mav.gps_raw_int_send(
                usec, tm.gps_fix_type, _deg_e7(tm.lat_deg), _deg_e7(tm.lon_deg), int(tm.alt_m * 1000),
                _clamp_int(tm.hdop * 100, 0, UINT16_MAX - 1), UINT16_MAX, _clamp_int(tm.ground_speed_m_s * 100, 0, UINT16_MAX - 1),
                _cdeg_360(tm.course_rad), tm.satellites,
            )
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            home_alt = fc.home.alt_m if fc.home is not None else tm.alt_m
            origin = fc.ekf_origin_set  # before the EKF's origin: lat = lon = 0, as ArduPilot
            mav.global_position_int_send(
                boot_ms, _deg_e7(tm.lat_deg) if origin else 0, _deg_e7(tm.lon_deg) if origin else 0,
                int(tm.alt_m * 1000), int((tm.alt_m - home_alt) * 1000),
                _clamp_int(tm.vel_north_m_s * 100, -32768, 32767), _clamp_int(tm.vel_east_m_s * 100, -32768, 32767), 0,
                _cdeg_360(tm.heading_rad),
            )
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_ATTITUDE:
            mav.attitude_send(boot_ms, tm.roll_rad, tm.pitch_rad, tm.heading_rad, *tm.gyro_frd_rad_s)
            return True
        if msg_id in (MSG.MAVLINK_MSG_ID_SCALED_IMU, MSG.MAVLINK_MSG_ID_RAW_IMU):
            g = 9.80665
            acc = [_clamp_int(a / g * 1000.0, -32768, 32767) for a in tm.accel_frd_m_s2]
            gyr = [_clamp_int(w * 1000.0, -32768, 32767) for w in tm.gyro_frd_rad_s]
            h = tm.compass_heading_rad
            mag = [
                _clamp_int(_MAG_HORIZONTAL_MGAUSS * math.cos(h), -32768, 32767),
                _clamp_int(-_MAG_HORIZONTAL_MGAUSS * math.sin(h), -32768, 32767),
                int(_MAG_DOWN_MGAUSS),
            ]
            if msg_id == MSG.MAVLINK_MSG_ID_SCALED_IMU:
                mav.scaled_imu_send(boot_ms, *acc, *gyr, *mag)
            else:
                mav.raw_imu_send(usec, *acc, *gyr, *mag)
            return True
        if msg_id == MSG.MAVLINK_MSG_ID_VFR_HUD:
            heading_deg = int(round(math.degrees(tm.heading_rad))) % 360
            mav.vfr_hud_send(
                tm.ground_speed_m_s, tm.ground_speed_m_s, heading_deg, int(round(abs(fc.throttle_pct))), tm.alt_m, 0.0
            )
            return True
        return False


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()

