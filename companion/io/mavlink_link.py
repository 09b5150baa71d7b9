"""The companion's MAVLink link to the flight controller (pymavlink).

It speaks as the vehicle's system id with component 191 (MAV_COMP_ID_ONBOARD_COMPUTER),
type MAV_TYPE_ONBOARD_CONTROLLER, so ground stations list it.  RC overrides are the one
exception: ArduPilot takes them only from the system id in its MAV_GCS_SYSID parameter
(SYSID_MYGCS on older firmware) and silently drops the rest, so they are sent with that
source system while the heartbeat stays (vehicle sysid, 191) and never masks the flight
controller's GCS failsafe.

Every wait has a timeout; commands check COMMAND_ACK and raise :class:`CommandError`.
The link writes a ``.tlog`` (received and sent messages, pymavlink's format) when asked.
"""
from __future__ import annotations

import logging
import re
import struct
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from pymavlink import mavutil

mavlink = mavutil.mavlink
logger = logging.getLogger(__name__)

COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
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

    A bare ``host:port`` is refused: pymavlink would silently treat it as UDP.
    """
    if _URL_RE.match(url) or _SERIAL_RE.match(url):
        return url
    raise ValueError(
        f"flight controller {url!r}: use a connection string such as tcp:127.0.0.1:5760, "
        "udpin:0.0.0.0:14551, udpout:HOST:PORT, or a serial device /dev/ttyACM0,115200"
    )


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
    """

    def __init__(self, url: str, tlog_path: str | Path | None = None, signing_key: bytes | None = None) -> None:
        self.url = validate_fc_url(url)
        device, baud = (url.split(",") + ["115200"])[:2] if _SERIAL_RE.match(url) else (url, "115200")
        try:
            self.master = mavutil.mavlink_connection(
                device, baud=int(baud), source_system=1, source_component=COMPANION_COMPID,
                dialect="ardupilotmega", autoreconnect=True, force_connected=url.startswith("udpout"),
            )
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {url}: {exc}") from None
        self.master.mav.robust_parsing = True
        self.fc_sysid: int | None = None
        self.fc_compid = 1
        self._tlog = open(tlog_path, "wb") if tlog_path else None  # noqa: SIM115 - closed in close()
        if self._tlog is not None:
            self.master.logfile = self._tlog
        if signing_key is not None:
            self.master.setup_signing(signing_key, sign_outgoing=True)
        self.sent = 0

    # -- receiving ---------------------------------------------------------------
    def recv(self, timeout_s: float = 0.0) -> Any | None:
        """The next message, waiting at most ``timeout_s`` (0: do not wait)."""
        try:
            return self.master.recv_match(blocking=timeout_s > 0.0, timeout=timeout_s if timeout_s > 0.0 else None)
        except (OSError, ConnectionError) as exc:
            logger.debug("receive failed: %s", exc)
            return None

    def wait_heartbeat(self, timeout_s: float = 10.0) -> Any:
        """Wait for the autopilot's heartbeat; learn its system id."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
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
        """Send a message built with ``self.master.mav.*_encode`` (logged in the tlog)."""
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
                and _param_id(m.param_id) == name, timeout_s, on_other)
            if msg is not None:
                return float(msg.param_value)
        return None

    def close(self) -> None:
        try:
            self.master.close()
        finally:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")
