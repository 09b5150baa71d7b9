"""The emulated serial sensors on pseudo-terminals, fed by the SITL (:class:`SerialDevices`).

Nothing here ever blocks the simulator: output goes to a bounded queue per device that is
drained with non-blocking writes (see :mod:`sitl.serial_devices`).
"""

from __future__ import annotations

import errno
import fcntl
import logging
import math
import os
import select
import struct
import termios
import threading
import tty
from collections.abc import Callable

import numpy as np

from sitl.serial_devices import DEVICE_NAMES, SerialDeviceError, _check_finite
from sitl.serial_devices.nmea_gps import DEFAULT_UTC_EPOCH_S, encode_gga, encode_rmc, encode_vtg
from sitl.serial_devices.rplidar import RplidarDevice, ccw_to_device_cw_deg
from sitl.serial_devices.wit_imu import encode_wit_packets

__all__ = ["SerialDevices"]

_log = logging.getLogger(__name__)




class _PtyPort:
    """One pty: the device writes the master, a client opens the slave (or its symlink).

    The SITL does not keep the slave open itself, so the master reports a hang-up
    (``POLLHUP``) whenever no client has the device open: then nothing is encoded or
    written, as nothing would come out of an unplugged adapter.  When the last client
    closes, what it left unread is discarded, so the next client starts on fresh data.
    A client that has the device open but does not read fills the kernel's buffer and
    then :attr:`pending`; beyond ``max_pending_bytes`` frames are dropped whole, and
    while the queue stays above half of that, new frames are skipped before they are
    encoded (:meth:`ready`).
    """

    _EVENTS = select.POLLIN | select.POLLOUT

    def __init__(self, name: str, link: str | None, max_pending_bytes: int) -> None:
        self.name = name
        self.master_fd, slave_fd = os.openpty()
        try:
            tty.setraw(slave_fd)  # the line discipline keeps raw mode after the close
            flags = fcntl.fcntl(self.master_fd, fcntl.F_GETFL)
            fcntl.fcntl(self.master_fd, fcntl.F_SETFL, flags | os.O_NONBLOCK)
            self.slave_name = os.ttyname(slave_fd)
            self.link = None
            if link is not None:
                _replace_symlink(link, self.slave_name)
                self.link = link
        except BaseException:
            os.close(self.master_fd)
            os.close(slave_fd)
            raise
        os.close(slave_fd)
        self._poller = select.poll()
        self._poller.register(self.master_fd, self._EVENTS)
        self.max_pending_bytes = max_pending_bytes
        self.pending = bytearray()
        self.bytes_written = 0
        self.dropped_bytes = 0
        self.dropped_frames = 0
        self.skipped_frames = 0
        self.client_open = False
        self.readable = False
        #: While set, every chunk written goes through it first (a noisy line: see
        #: :meth:`SerialDevices.set_corruption`).
        self.corrupt: Callable[[bytes], bytes] | None = None
        self._dropping = False
        self.closed = False

    @property
    def path(self) -> str:
        return self.link if self.link is not None else self.slave_name

    def refresh(self) -> bool:
        """Poll the master once: is a client there, has it written?  Returns client_open."""
        events = self._poller.poll(0)
        ev = events[0][1] if events else 0
        was_open = self.client_open
        self.client_open = not ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL)
        self.readable = self.client_open and bool(ev & select.POLLIN)
        if was_open and not self.client_open:
            self._discard_unread()
        return self.client_open

    def _discard_unread(self) -> None:
        """The client went away: drop the queue and what it left unread in the pty."""
        self.pending.clear()
        self._dropping = False
        try:
            fd = os.open(self.slave_name, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:  # the client may be reopening it right now
            _log.debug("%s: could not discard unread bytes: %s", self.name, exc)
            return
        try:
            termios.tcflush(fd, termios.TCIFLUSH)
        except termios.error as exc:
            _log.debug("%s: tcflush: %s", self.name, exc)
        finally:
            os.close(fd)

    def unread_bytes(self) -> int | None:
        """Bytes written that the client has not read yet: the pty's queue and :attr:`pending`.

        The kernel's queue is the slave's, so it is asked through a short-lived descriptor
        of the slave (only while a client has it open; None when there is none, or the
        slave cannot be opened).
        """
        if self.closed or not self.client_open:
            return None
        try:
            fd = os.open(self.slave_name, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return None
        try:
            queued = struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]
        except OSError:
            return None
        finally:
            os.close(fd)
        return queued + len(self.pending)

    def ready(self) -> bool:
        """Whether a new frame would be written: a client has the device open and keeps up.

        False skips the frame before it is encoded (counted in :attr:`skipped_frames`).
        """
        if self.closed:
            return False
        if not self.client_open and not self.refresh():
            self.skipped_frames += 1
            return False
        if self._dropping:
            self.flush()
            if len(self.pending) > self.max_pending_bytes // 2:
                self.skipped_frames += 1
                return False
            self._dropping = False
        return True

    def send(self, data: bytes) -> None:
        if not data or not self.client_open:
            return
        if self.corrupt is not None:
            data = self.corrupt(data)
        if len(self.pending) + len(data) > self.max_pending_bytes:
            self.flush()
        if len(self.pending) + len(data) > self.max_pending_bytes:
            if self.dropped_frames == 0:
                _log.warning("%s: client is not reading, dropping output", self.name)
            self.dropped_bytes += len(data)
            self.dropped_frames += 1
            self._dropping = True
            return
        self.pending += data
        self.flush()

    def flush(self) -> None:
        while self.pending:
            try:
                n = os.write(self.master_fd, self.pending)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    return
                raise
            if n <= 0:
                return
            self.bytes_written += n
            del self.pending[:n]

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                chunk = os.read(self.master_fd, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break
                raise
            if not chunk:
                break
            chunks.append(chunk)
        self.readable = False
        return b"".join(chunks)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.client_open = False
        if self.link is not None:
            try:
                if os.path.islink(self.link) and os.readlink(self.link) == self.slave_name:
                    os.unlink(self.link)
            except OSError as exc:
                _log.warning("%s: could not remove %s: %s", self.name, self.link, exc)
        os.close(self.master_fd)


def _replace_symlink(link: str, target: str) -> None:
    """Point ``link`` at ``target`` atomically, replacing an old symlink but no real file."""
    if os.path.lexists(link) and not os.path.islink(link):
        raise FileExistsError(
            errno.EEXIST, "refusing to replace a file that is not a symlink", link
        )
    tmp = f"{link}.{os.getpid()}.tmp"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, link)


class _RateGate:
    """Lets one call through per period of simulated time, on a fixed grid."""

    def __init__(self, rate_hz: float | None) -> None:
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise SerialDeviceError(f"rate must be positive and finite or None, got {rate_hz!r}")
        self.period_s = None if rate_hz is None else 1.0 / rate_hz
        self.next_due_s = -math.inf

    def due(self, t_s: float) -> bool:
        if self.period_s is None:
            return True
        eps = 1e-6 * self.period_s
        if t_s + eps < self.next_due_s:
            return False
        self.next_due_s = (math.floor((t_s + eps) / self.period_s) + 1.0) * self.period_s
        return True


class SerialDevices:
    """The boat's serial sensors on pseudo-terminals, fed by the SITL.

    Parameters
    ----------
    lidar_link, gps_link, imu_link : str, optional
        Where to create a symlink to each device's pty slave, so that a client can open a
        fixed path before the pty exists (a stale symlink is replaced; a real file there
        is an error).  A link for a device not in ``enable`` is an error.
    enable : tuple of str
        Which of ``"gps"``, ``"imu"``, ``"lidar"`` to emulate.
    utc_epoch_s : float
        UTC (POSIX s) written by the GPS at simulated time 0.
    gps_rate_hz, imu_rate_hz : float or None
        Output rates in simulated time; ``publish_*`` calls in between are skipped.
        None writes on every call.  A WT901 can be set from 0.2 to 200 Hz.
    max_pending_bytes : int
        Per-device output queue; beyond it new frames are dropped and counted.
    lidar : RplidarDevice, optional
        The LiDAR state machine (default: an A1M8, 0.15..12 m).
    """

    def __init__(
        self,
        lidar_link: str | None = None,
        gps_link: str | None = None,
        imu_link: str | None = None,
        enable: tuple[str, ...] = DEVICE_NAMES,
        *,
        utc_epoch_s: float = DEFAULT_UTC_EPOCH_S,
        gps_rate_hz: float | None = 10.0,
        imu_rate_hz: float | None = 50.0,
        max_pending_bytes: int = 64 * 1024,
        lidar: RplidarDevice | None = None,
    ) -> None:
        unknown = [name for name in enable if name not in DEVICE_NAMES]
        if unknown:
            raise SerialDeviceError(f"unknown serial device(s) {unknown!r}; known: {DEVICE_NAMES}")
        links = {"gps": gps_link, "imu": imu_link, "lidar": lidar_link}
        stray = [name for name, link in links.items() if link is not None and name not in enable]
        if stray:
            raise SerialDeviceError(f"a link was given for disabled device(s) {stray!r}")
        if max_pending_bytes < 1024:
            raise SerialDeviceError(f"max_pending_bytes must be >= 1024, got {max_pending_bytes!r}")
        self.utc_epoch_s = _check_finite("utc_epoch_s", utc_epoch_s)
        self.lidar = lidar if lidar is not None else RplidarDevice()
        self._gps_gate = _RateGate(gps_rate_hz)
        self._imu_gate = _RateGate(imu_rate_hz)
        self._lock = threading.Lock()
        self._lidar_outage = False
        self._ports: dict[str, _PtyPort] = {}
        try:
            for name in DEVICE_NAMES:
                if name in enable:
                    self._ports[name] = _PtyPort(name, links[name], max_pending_bytes)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> SerialDevices:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def paths(self) -> dict[str, str]:
        """Device name -> the path a client opens (the symlink if given, else the pty)."""
        return {name: port.path for name, port in self._ports.items()}

    @property
    def dropped_bytes(self) -> dict[str, int]:
        """Device name -> bytes dropped because the client was not reading."""
        return {name: port.dropped_bytes for name, port in self._ports.items()}

    @property
    def bytes_written(self) -> dict[str, int]:
        """Device name -> bytes written to the pty so far."""
        return {name: port.bytes_written for name, port in self._ports.items()}

    @property
    def skipped_frames(self) -> dict[str, int]:
        """Device name -> frames not even encoded: no client had the device open, or the
        client was not reading (its queue still full after a drop)."""
        return {name: port.skipped_frames for name, port in self._ports.items()}

    @property
    def connected(self) -> dict[str, bool]:
        """Device name -> whether a client has the device open (as of the last poll)."""
        return {name: port.client_open for name, port in self._ports.items()}

    @property
    def lidar_outage(self) -> bool:
        """True while the LiDAR is failed: it writes nothing and ignores every request."""
        return self._lidar_outage

    def set_corruption(self, corrupt: Callable[[bytes], bytes] | None) -> None:
        """Pass every device's output through ``corrupt`` (flipped, dropped or inserted
        bytes: a noisy line), or write it clean again (None)."""
        for port in self._ports.values():
            port.corrupt = corrupt

    def set_lidar_outage(self, active: bool) -> None:
        """Fail the LiDAR (``True``) or bring it back (``False``).

        While failed the scanner is silent, as one whose data line is cut or whose
        firmware has hung: no measurement nodes, no answers, and requests sent meanwhile
        are lost.  When it comes back it carries on in the mode it was in (a scan that was
        running streams again; an express scan starts a fresh capsule sequence).
        """
        with self._lock:
            active = bool(active)
            if active and not self._lidar_outage:
                self.lidar.interrupt()
                _log.info("lidar: outage begins")
            elif self._lidar_outage and not active:
                _log.info("lidar: outage ends")
            self._lidar_outage = active

    def lidar_unread_bytes(self) -> int | None:
        """Bytes of LiDAR output its client has not read yet (None: no client, no LiDAR)."""
        port = self._ports.get("lidar")
        if port is None:
            return None
        with self._lock:
            if port.pending:
                port.flush()
            return port.unread_bytes()

    def lidar_wants_scan(self) -> bool:
        """Whether :meth:`publish_scan` would write a revolution now.

        The simulation asks before ray casting: False when the LiDAR is disabled, failed,
        not scanning, or nobody is reading it.
        """
        port = self._ports.get("lidar")
        with self._lock:
            if port is None or port.closed or self._lidar_outage or not self.lidar.scanning:
                return False
            return port.client_open or port.refresh()

    def publish_gps(
        self,
        t_s: float,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        speed_m_s: float,
        course_deg: float,
        fix: bool = True,
        num_sats: int = 10,
        hdop: float = 0.9,
    ) -> None:
        """Write one GPS epoch (RMC, VTG, GGA -- a u-blox receiver's order) when due.

        Parameters
        ----------
        t_s : float
            Simulated time, s; the sentences carry UTC ``utc_epoch_s + t_s``.
        lat_deg, lon_deg : float
            WGS-84 position, degrees.
        alt_m : float
            Altitude above mean sea level, m.
        speed_m_s : float
            Speed over ground, m/s (>= 0).
        course_deg : float
            Course over ground, degrees clockwise from true north.
        fix : bool
            False writes "no fix" sentences (GGA quality 0, RMC status V).
        num_sats : int
            Satellites used.
        hdop : float
            Horizontal dilution of precision.
        """
        t_s = _check_finite("t_s", t_s)
        port = self._ports.get("gps")
        if port is None or port.closed or not self._gps_gate.due(t_s):
            return
        with self._lock:
            if not port.ready():
                return
        utc_s = self.utc_epoch_s + t_s
        data = (
            encode_rmc(utc_s, lat_deg, lon_deg, speed_m_s, course_deg, fix)
            + encode_vtg(speed_m_s, course_deg, fix)
            + encode_gga(utc_s, lat_deg, lon_deg, alt_m, 1 if fix else 0, num_sats, hdop)
        )
        with self._lock:
            port.send(data)

    def publish_imu(
        self,
        t_s: float,
        roll_rad: float,
        pitch_rad: float,
        heading_rad: float,
        gyro_frd_rad_s: tuple[float, float, float],
        accel_frd_m_s2: tuple[float, float, float],
    ) -> None:
        """Write one WT901 output cycle (0x51, 0x52, 0x53) when due.

        Parameters
        ----------
        t_s : float
            Simulated time, s (the WT901's default output carries no time stamp).
        roll_rad, pitch_rad, heading_rad : float
            Attitude: roll starboard down, pitch bow up, heading clockwise from north, rad.
        gyro_frd_rad_s : tuple of 3 float
            Body rates, FRD, rad/s.
        accel_frd_m_s2 : tuple of 3 float
            Specific force, FRD, m/s^2 (level at rest: (0, 0, -g)).
        """
        port = self._ports.get("imu")
        if port is None or port.closed or not self._imu_gate.due(_check_finite("t_s", t_s)):
            return
        with self._lock:
            if not port.ready():
                return
        data = encode_wit_packets(roll_rad, pitch_rad, heading_rad, gyro_frd_rad_s, accel_frd_m_s2)
        with self._lock:
            port.send(data)

    def publish_scan(self, t_s: float, angles_ccw_deg: np.ndarray, ranges_m: np.ndarray) -> None:
        """Write one LiDAR revolution, if the client has started a scan.

        Nothing is written (or encoded) while the LiDAR is failed
        (:meth:`set_lidar_outage`), or when no client has it open or reads it.

        Parameters
        ----------
        t_s : float
            Simulated time of the revolution, s.
        angles_ccw_deg : np.ndarray, shape (n,)
            Beam angles, degrees counter-clockwise from the bow (the SITL's convention).
        ranges_m : np.ndarray, shape (n,)
            Ranges, m, ``nan`` for no return.
        """
        port = self._ports.get("lidar")
        if port is None or port.closed:
            return
        _check_finite("t_s", t_s)
        with self._lock:
            if self._lidar_outage:
                return
            if port.client_open or port.refresh():
                incoming = port.read()  # a STOP sent before this revolution must win
                if incoming:
                    port.send(self.lidar.feed(incoming))
            if self.lidar.scanning and port.ready():
                port.send(self.lidar.scan_bytes(ccw_to_device_cw_deg(angles_ccw_deg), ranges_m))

    def poll(self) -> None:
        """Answer pending RPLidar requests and flush queued output; never blocks.

        One ``poll(2)`` per device tells whether a client has it open and has written to
        it.  Input to the GPS and IMU (receiver or module configuration) is read and
        ignored; input to a failed LiDAR is lost.  After :meth:`close` this does nothing.
        """
        with self._lock:
            for name, port in self._ports.items():
                if port.closed or not port.refresh():
                    continue
                if port.readable:
                    incoming = port.read()
                    if name == "lidar" and incoming and not self._lidar_outage:
                        port.send(self.lidar.feed(incoming))
                if port.pending:
                    port.flush()

    def close(self) -> None:
        """Close the ptys and remove the symlinks this object made (idempotent).

        ``publish_*`` and ``poll`` do nothing afterwards.
        """
        with self._lock:
            for port in self._ports.values():
                port.close()

