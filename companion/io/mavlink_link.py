"""The companion's MAVLink link to the flight controller (pymavlink).

It speaks as the vehicle's system id with component 191 (MAV_COMP_ID_ONBOARD_COMPUTER),
type MAV_TYPE_ONBOARD_CONTROLLER, so ground stations list it.  RC overrides are the one
exception: ArduPilot takes them only from the system id in its MAV_GCS_SYSID parameter
(SYSID_MYGCS on older firmware) and silently drops the rest, so they are sent with that
source system while the heartbeat stays (vehicle sysid, 191) and never masks the flight
controller's GCS failsafe.

Every wait has a timeout; commands check COMMAND_ACK and raise :class:`CommandError`.
The link writes a ``.tlog`` (received and sent messages, pymavlink's format) when asked.

Parsing.  The link speaks MAVLink 2 from the first byte with pymavlink's parser in
robust mode (bad bytes become BAD_DATA instead of exceptions), and resynchronises after
a frame that fails: pymavlink alone consumes a failed frame whole, so a corrupted length
byte, or a false start byte in line noise, swallows the good frames that follow it.
:class:`ResyncingMAVLink` scans those bytes again from the one after the false start.

Reading.  On a TCP or UDP link the socket is read in chunks of up to
``RECV_CHUNK_BYTES`` and not at all while a whole frame is already buffered: pymavlink
alone reads each frame in two ``recv`` calls (header, then the rest), two system calls
and two parser passes per message.

Reconnection.  A TCP link that the flight controller closes (a reboot, a crash) is
reopened by the link itself, one attempt every ``RECONNECT_PERIOD_S`` and never
blocking the loop for long; :attr:`FcLink.reconnects` counts the successes so that the
runtime can ask for its message rates again (a new connection starts at the defaults).
"""
from __future__ import annotations

import logging
import re
import socket
import struct
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.io.mavlink_codec import param_id_text

mavlink = mavlink2
logger = logging.getLogger(__name__)

COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
RECONNECT_PERIOD_S = 0.5  # between attempts to reopen a closed TCP link
CONNECT_ATTEMPT_TIMEOUT_S = 1.0  # one TCP connect() may block this long
RECV_CHUNK_BYTES = 65536  # one socket read takes up to this much
_URL_RE = re.compile(r"^(tcp|tcpin|udp|udpin|udpout|udpbcast):[^:\s]+:\d{1,5}$")
_SERIAL_RE = re.compile(r"^(/dev/[^,\s]+|COM\d+)(,\d+)?$")


class LinkError(IOError):
    """The flight controller could not be reached or stopped answering."""


class CommandError(IOError):
    """A COMMAND_LONG was refused or not acknowledged.

    Attributes
    ----------
    command : int
    result : int or None
        MAV_RESULT, or None when no acknowledgement came.
    """

    def __init__(self, command: int, result: int | None, text: str) -> None:
        self.command, self.result = command, result
        super().__init__(text)


def validate_fc_url(url: str) -> str:
    """Accept pymavlink connection strings that state their direction, or a serial device.

    A bare ``host:port`` is refused: pymavlink would silently treat it as UDP.  A network
    port must be 1..65535 (port 0 would bind or dial an arbitrary port, and a larger one
    ends in an OverflowError inside the socket call).
    """
    if _URL_RE.match(url):
        port = int(url.rsplit(":", 1)[1])
        if not 0 < port < 65536:
            raise ValueError(f"flight controller {url!r}: port {port} is outside 1..65535")
        return url
    if _SERIAL_RE.match(url):
        return url
    raise ValueError(
        f"flight controller {url!r}: use a connection string such as tcp:127.0.0.1:5760, "
        "udpin:0.0.0.0:14551, udpout:HOST:PORT, or a serial device /dev/ttyACM0,115200"
    )


class ResyncingMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 parser that rescans the bytes of a frame it rejected.

    pymavlink consumes the whole declared length of a frame before it checks the CRC:
    when the start byte was noise, or the length byte was corrupted, the good frames in
    those bytes are lost with it.  After such a frame (BAD_DATA other than a bad
    prefix, or an unknown message id, which pymavlink returns without any CRC check),
    the bytes after its start byte go back in front of the buffer and are parsed again.
    Every rescan starts one byte later, so parsing always moves on.
    """

    buf: bytearray  # pymavlink's parse buffer and read position
    buf_index: int

    def parse_char(self, c: Any) -> Any:
        m = super().parse_char(c)
        if m is None:
            return None
        kind = m.get_type()
        rejected = (kind == "BAD_DATA" and getattr(m, "reason", "") != "Bad prefix") or kind.startswith("UNKNOWN_")
        data = getattr(m, "data", None)
        if rejected and data is not None and len(data) > 1:
            self.buf = bytearray(data[1:]) + self.buf[self.buf_index:]
            self.buf_index = 0
            self.expected_length = mavlink2.HEADER_LEN_V1 + 2
        return m


def frame_buffered(mav: Any) -> bool:
    """Whether the parser's buffer holds a whole frame (or bytes it will skip without more).

    MAVLink 2: 12 bytes + payload (+ 13 signature bytes when flagged); MAVLink 1: 8 bytes
    + payload; anything else is noise the parser skips.
    """
    buf, i = mav.buf, mav.buf_index
    avail = len(buf) - i
    if avail < 3:
        return False
    magic = buf[i]
    if magic == mavlink2.PROTOCOL_MARKER_V2:
        signed = buf[i + 2] & mavlink2.MAVLINK_IFLAG_SIGNED
        need = 12 + buf[i + 1] + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
    elif magic == mavlink2.PROTOCOL_MARKER_V1:
        need = 8 + buf[i + 1]
    else:
        return True
    return avail >= need


def _chunked_recv(master: Any) -> None:
    """Make a socket link read in chunks, and only when no whole frame is buffered."""
    raw_recv = master.recv

    def recv(n: int | None = None) -> Any:
        del n  # pymavlink asks for the bytes of the next parsing stage only
        if frame_buffered(master.mav):
            return b""
        return raw_recv(RECV_CHUNK_BYTES)

    master.recv = recv


def _as_mavlink2(master: Any, srcSystem: int, srcComponent: int) -> ResyncingMAVLink:
    """Give a pymavlink connection the resynchronising MAVLink 2 parser, from the first byte.

    pymavlink otherwise starts in MAVLink 1 and swaps in a new parser object on the
    first MAVLink 2 byte it hears, which drops a signing set-up made before it.
    """
    mav = ResyncingMAVLink(master, srcSystem=srcSystem, srcComponent=srcComponent)
    mav.robust_parsing = True
    master.mav = mav
    master.WIRE_PROTOCOL_VERSION = "2.0"
    master.first_byte = False
    master.robust_parsing = True
    return mav


class FcLink:
    """A MAVLink connection to one flight controller.

    Parameters
    ----------
    url : str
        pymavlink connection string (see :func:`validate_fc_url`).
    tlog_path : path, optional
        Write a telemetry log of every message received and sent.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key.
    connect_timeout_s : float
        Keep trying to open the connection this long (a TCP server not listening yet).
    master : pymavlink connection, optional
        Use this connection instead of opening ``url`` (a replay, a test's byte stream).

    Attributes
    ----------
    connected : bool
        False while a TCP link is down (between the peer closing it and a reconnect).
    reconnects : int
        Successful reconnections so far.
    """

    def __init__(self, url: str, tlog_path: str | Path | None = None, signing_key: bytes | None = None,
                 connect_timeout_s: float = 0.0, master: Any | None = None) -> None:
        self.url = url if master is not None else validate_fc_url(url)
        self.master = master if master is not None else self._open(url, connect_timeout_s)
        self._tcp = isinstance(self.master, mavutil.mavtcp)
        if self._tcp:
            # pymavlink would print, then retry connect() in a blocking loop inside recv();
            # the link marks itself disconnected instead and reconnects on its own schedule.
            self.master.handle_eof = self._on_disconnect
            self.master.handle_disconnect = self._on_disconnect
        _as_mavlink2(self.master, 1, COMPANION_COMPID)
        if isinstance(self.master, (mavutil.mavtcp, mavutil.mavudp)):
            _chunked_recv(self.master)
        self.connected = True
        self.reconnects = 0
        self._next_reconnect_s = 0.0
        self.fc_sysid: int | None = None
        self.fc_compid = 1
        self._tlog = open(tlog_path, "wb") if tlog_path else None  # noqa: SIM115 - closed in close()
        if self._tlog is not None:
            self.master.logfile = self._tlog
        if signing_key is not None:
            self.master.setup_signing(signing_key, sign_outgoing=True)
        self.sent = 0

    @staticmethod
    def _open(url: str, connect_timeout_s: float) -> Any:
        device, baud = (url.split(",") + ["115200"])[:2] if _SERIAL_RE.match(url) else (url, "115200")
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                with _connect_timeout(CONNECT_ATTEMPT_TIMEOUT_S):
                    return mavutil.mavlink_connection(
                        device, baud=int(baud), source_system=1, source_component=COMPANION_COMPID,
                        dialect="ardupilotmega", autoreconnect=True, force_connected=url.startswith("udpout"),
                        retries=0,
                    )
            except (OSError, ValueError) as exc:
                if isinstance(exc, ValueError) or time.monotonic() >= deadline:
                    raise LinkError(f"cannot open {url}: {exc}") from None
                time.sleep(min(RECONNECT_PERIOD_S, max(0.0, deadline - time.monotonic())))

    # -- connection state ----------------------------------------------------------
    def _on_disconnect(self) -> None:
        """The peer closed or reset the TCP connection (pymavlink's EOF/reset hooks)."""
        if self.connected:
            logger.warning("the flight controller closed the link %s; reconnecting", self.url)
        self.connected = False
        port = getattr(self.master, "port", None)
        if port is not None:
            try:
                port.close()
            except OSError:
                pass
            self.master.port = None
        self._next_reconnect_s = time.monotonic() + RECONNECT_PERIOD_S

    def _try_reconnect(self) -> bool:
        now = time.monotonic()
        if now < self._next_reconnect_s:
            return False
        self._next_reconnect_s = now + RECONNECT_PERIOD_S
        try:
            with _connect_timeout(CONNECT_ATTEMPT_TIMEOUT_S):
                self.master.do_connect()  # one attempt (retries=0)
        except OSError as exc:
            logger.debug("reconnect to %s failed: %s", self.url, exc)
            return False
        self.master.fd = self.master.port.fileno()  # pymavlink's mavtcp forgets this
        self.master.mav.buf = bytearray()  # bytes of the old connection
        self.master.mav.buf_index = 0
        self.master.mav.signing.stream_timestamps.clear()  # a rebooted autopilot signs from a new clock
        self.connected = True
        self.reconnects += 1
        logger.warning("reconnected to the flight controller at %s", self.url)
        return True

    # -- receiving ---------------------------------------------------------------
    def recv(self, timeout_s: float = 0.0) -> Any | None:
        """The next message, waiting at most ``timeout_s`` (0: do not wait)."""
        if not self.connected and not self._try_reconnect():
            if timeout_s > 0.0:
                time.sleep(min(timeout_s, 0.01))
            return None
        try:
            return self.master.recv_match(blocking=timeout_s > 0.0, timeout=timeout_s if timeout_s > 0.0 else None)
        except (OSError, ConnectionError) as exc:
            logger.debug("receive failed: %s", exc)
            return None

    def fileno(self) -> int | None:
        """The descriptor to wait on for incoming bytes (None: none to wait on)."""
        if not self.connected:
            return None
        fd = getattr(self.master, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def has_buffered(self) -> bool:
        """Bytes already read from the port but not yet parsed (do not wait on the port)."""
        return frame_buffered(self.master.mav)

    def wait_heartbeat(self, timeout_s: float = 10.0, abort: Callable[[], bool] | None = None) -> Any:
        """Wait for the autopilot's heartbeat; learn its system id."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if abort is not None and abort():
                raise LinkError("stopped while waiting for the flight controller")
            msg = self.recv(min(0.5, max(0.01, deadline - time.monotonic())))
            if msg is None or msg.get_type() != "HEARTBEAT":
                continue
            if msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1 and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.set_vehicle(msg.get_srcSystem())
                return msg
        raise LinkError(f"no heartbeat from a flight controller at {self.url} within {timeout_s:g} s")

    def set_vehicle(self, sysid: int) -> None:
        self.fc_sysid = sysid
        self.master.mav.srcSystem = sysid  # the companion is part of the vehicle
        self.master.target_system = sysid
        self.master.target_component = self.fc_compid

    def wait_for(self, predicate: Callable[[Any], bool], timeout_s: float, on_other: Callable[[Any], None] | None = None) -> Any | None:
        """Receive until ``predicate(msg)``; other messages go to ``on_other``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                return None
            msg = self.recv(min(left, 0.05))
            if msg is None:
                continue
            if predicate(msg):
                return msg
            if on_other is not None:
                on_other(msg)

    # -- sending -----------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        """Send a message built with ``self.master.mav.*_encode`` (logged in the tlog).

        While a TCP link is down the message is dropped (what is sent is state, and the
        runtime stops sending commands when the autopilot's heartbeat is lost).
        """
        if not self.connected:
            return
        self.master.mav.send(msg)
        self.sent += 1
        if self._tlog is not None:
            usec = int(time.time() * 1.0e6) & ~3
            self._tlog.write(struct.pack(">Q", usec) + msg.get_msgbuf())

    def send_as(self, sysid: int, msg_factory: Callable[[], Any]) -> None:
        """Send with another source system id (RC overrides as the GCS)."""
        mav = self.master.mav
        own = mav.srcSystem
        mav.srcSystem = sysid
        try:
            self.send(msg_factory())
        finally:
            mav.srcSystem = own

    def heartbeat(self) -> None:
        self.send(self.master.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.send(self.master.mav.statustext_encode(severity, text[:50].encode("utf-8", "replace")))

    def named_value_float(self, time_boot_ms: int, name: str, value: float) -> None:
        self.send(self.master.mav.named_value_float_encode(time_boot_ms & 0xFFFFFFFF, name[:10].encode(), float(value)))

    def rc_override(self, gcs_sysid: int, pwm_by_channel: dict[int, int], release: Iterable[int] = ()) -> None:
        """RC_CHANNELS_OVERRIDE from the GCS system id.

        Channels not named are left alone (UINT16_MAX on 1-8, 0 on 9-18); channels in
        ``release`` are released (0 on 1-8, UINT16_MAX - 1 on 9-18).
        """
        values = [65535] * 8 + [0] * 10
        for ch in release:
            values[ch - 1] = 0 if ch <= 8 else 65534
        for ch, pwm in pwm_by_channel.items():
            values[ch - 1] = int(pwm)
        target = self.fc_sysid or 1
        self.send_as(gcs_sysid, lambda: self.master.mav.rc_channels_override_encode(target, self.fc_compid, *values))

    def command_long(self, command: int, params: list[float], timeout_s: float = 1.5, retries: int = 2,
                     on_other: Callable[[Any], None] | None = None) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK; raise CommandError unless accepted."""
        p = (list(params) + [0.0] * 7)[:7]
        for attempt in range(retries + 1):
            self.send(self.master.mav.command_long_encode(self.fc_sysid or 1, self.fc_compid, command, attempt, *p))
            ack = self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s, on_other)
            if ack is None:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandError(command, int(ack.result), f"command {command} refused with result {ack.result}")
            return int(ack.result)
        raise CommandError(command, None, f"command {command} not acknowledged after {retries + 1} tries")

    def set_mission_current(self, seq: int) -> None:
        """MAV_CMD_DO_SET_MISSION_CURRENT (224): the item the boat now runs, for the ground
        station's display.  Sent without waiting: its COMMAND_ACK arrives with the rest."""
        self.send(self.master.mav.command_long_encode(self.fc_sysid or 1, self.fc_compid,
                                                      mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 0,
                                                      float(seq), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    def set_message_interval(self, msg_id: int, rate_hz: float, **kw: Any) -> None:
        interval_us = -1 if rate_hz <= 0 else int(1e6 / rate_hz)
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, interval_us], **kw)

    def read_param(self, name: str, timeout_s: float = 1.0, retries: int = 2,
                   on_other: Callable[[Any], None] | None = None) -> float | None:
        """Read one flight-controller parameter by name (None if it does not exist)."""
        for _ in range(retries + 1):
            self.send(self.master.mav.param_request_read_encode(self.fc_sysid or 1, self.fc_compid, name.encode(), -1))
            msg = self.wait_for(
                lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == self.fc_compid
                and param_id_text(m.param_id) == name, timeout_s, on_other)
            if msg is not None:
                return float(msg.param_value)
        return None

    def close(self) -> None:
        try:
            if self.connected or not self._tcp:
                self.master.close()
        except OSError as exc:
            logger.debug("closing %s: %s", self.url, exc)
        finally:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None


class _connect_timeout:
    """Bound a blocking TCP connect() (pymavlink creates the socket without a timeout)."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s

    def __enter__(self) -> None:
        self._old = socket.getdefaulttimeout()
        socket.setdefaulttimeout(self.timeout_s)

    def __exit__(self, *exc: object) -> None:
        socket.setdefaulttimeout(self._old)

