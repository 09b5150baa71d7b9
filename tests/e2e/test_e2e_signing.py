"""MAVLink 2 signing end to end: companion ↔ SITL ↔ ground station, parameters included.

One key (a passphrase, SHA-256 as MAVProxy derives it) on the SITL (``--signing-key``),
the companion (``--signing-key``, ``--gcs-sysid fc``) and a pymavlink ground station
(``setup_signing``).  The companion reaches the SITL through a tap: a man in the middle
on its TCP link that forwards every byte (frame by frame toward the companion), keeps
the signed PARAM_SETs it sees and can put bytes of its own on the wire, as an attacker
on a radio link could.  A third SITL endpoint takes a second ground station, signed with
the same key but with another system id (77), or not signed at all.

What must hold:

(a) the mission runs; the ground station reads and sets a companion parameter, every
    message signed;
(b) a signed frame captured and sent again later, with its old timestamp, has no effect
    and no answer, at the SITL (a PARAM_SET of its own) and at the companion (the
    PARAM_SET the SITL forwarded to it, replayed by the tap);
(c) an unsigned PARAM_SET or COMMAND_LONG has no effect and no answer at either;
(d) with ``--gcs-sysid fc`` the companion takes parameter sets only from the flight
    controller's MAV_GCS_SYSID (255): a signed PARAM_SET from system 77 is ignored, while
    its reads are answered.
"""
from __future__ import annotations

import hashlib
import math
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from e2e_harness import COMPANION_COMPID, Gcs, Processes, Rig, fnum, free_port, start_mission

pytestmark = pytest.mark.slow

PASSPHRASE = "signing test passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
COMPANION = (1, COMPANION_COMPID)
SITL = (1, 1)
QUIET_S = 2.0  # how long to listen for an answer that must not come


class Tap:
    """A TCP man in the middle between the companion and the SITL's companion endpoint."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = int(self.listener.getsockname()[1])
        self.param_sets: list[bytes] = []  # signed PARAM_SETs seen on their way to the companion
        self._down: socket.socket | None = None
        self._up: socket.socket | None = None
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._accept, name="tap", daemon=True)]
        self._threads[0].start()

    def _accept(self) -> None:
        try:
            down, _ = self.listener.accept()
            up = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=10.0)
        except OSError:
            return
        up.settimeout(None)
        self._down, self._up = down, up
        for target in (self._to_companion, self._to_sitl):
            t = threading.Thread(target=target, name=target.__name__, daemon=True)
            t.start()
            self._threads.append(t)

    def _to_sitl(self) -> None:
        assert self._down is not None and self._up is not None
        try:
            while data := self._down.recv(65536):
                self._up.sendall(data)
        except OSError:
            pass

    def _to_companion(self) -> None:
        assert self._down is not None and self._up is not None
        parser = mavlink2.MAVLink(None)  # no key: it frames signed messages without checking them
        parser.robust_parsing = True
        try:
            while data := self._up.recv(65536):
                for msg in parser.parse_buffer(data) or []:
                    frame = bytes(msg.get_msgbuf())
                    if msg.get_type() == "PARAM_SET":
                        self.param_sets.append(frame)
                    with self._lock:  # whole frames only, so an injection never splits one
                        self._down.sendall(frame)
        except OSError:
            pass

    def inject(self, frame: bytes) -> None:
        """Put ``frame`` on the wire toward the companion, between two forwarded frames."""
        assert self._down is not None, "the companion never connected"
        with self._lock:
            self._down.sendall(frame)

    def close(self) -> None:
        for s in (self.listener, self._down, self._up):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        for t in self._threads:
            t.join(timeout=2.0)


def unsigned_frame(build: Callable[[Any], Any], sysid: int = 255, compid: int = 190) -> bytes:
    """The bytes of a message packed by pymavlink without signing."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(build(mav).pack(mav))


def send_keeping_bytes(gcs: Gcs, build: Callable[[Any], Any]) -> bytes:
    """Send a message from the ground station (signed) and return the bytes it went out as."""
    kept: list[bytes] = []

    def send(mav: Any) -> None:
        msg = build(mav)
        mav.send(msg)
        kept.append(bytes(msg.get_msgbuf()))

    gcs.send(send)
    return kept[0]


def write_raw(gcs: Gcs, frame: bytes) -> None:
    gcs.send(lambda mav: gcs.conn.write(frame))


def param_set(name: str, value: float, target: tuple[int, int]) -> Callable[[Any], Any]:
    return lambda mav: mav.param_set_encode(target[0], target[1], name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32)


def answered(gcs: Gcs, name: str, src: tuple[int, int], value: float, since_wall_s: float) -> bool:
    """Whether a PARAM_VALUE ``name`` = ``value`` from ``src`` was heard since then."""
    return any(m.param_id == name and math.isclose(m.param_value, value, rel_tol=1e-6)
               for m in gcs.messages("PARAM_VALUE", since_wall_s, src))


@pytest.fixture(scope="module")
def signed(processes: Processes) -> Rig:
    key_file = processes.workdir / "signing.key"
    key_file.write_text(PASSPHRASE + "\n", encoding="utf-8")
    third_port = free_port()
    sitl = processes.sitl("signing", "open-water", 1.0, lidar=False,
                          extra=("--signing-key", str(key_file), "--mavlink", f"tcpin:127.0.0.1:{third_port}"))
    gcs = processes.gcs(sitl.gcs_port, signing_key=KEY)
    start_mission(gcs, sitl)
    tap = Tap(sitl.fc_port)
    notes: dict[str, Any] = {}
    try:
        companion = processes.companion("signing-companion", f"tcp:127.0.0.1:{tap.port}", "--lidar", "none",
                                        "--signing-key", str(key_file), "--gcs-sysid", "fc")
        engaged = gcs.wait_text("Companion engaged", timeout_s=40.0, since_wall_s=0.0)
        notes["engaged"] = engaged is not None
        notes["t_engaged"] = gcs.fc_time_s
        assert engaged is not None, companion.stderr[-2000:]

        # (a) read and set a companion parameter over the signed links
        first = gcs.read_param("HDG_KP", target=COMPANION)
        notes["hdg_kp_read"] = None if first is None else (first.param_value, first.get_signed())
        since = time.time()
        captured_set = send_keeping_bytes(gcs, param_set("HDG_KP", 1.25, COMPANION))
        echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "HDG_KP" and m.get_srcComponent() == COMPANION_COMPID,
                        timeout_s=5.0, since_wall_s=since)
        notes["hdg_kp_set"] = None if echo is None else (echo.param_value, echo.get_signed())
        forwarded = [f for f in tap.param_sets if f == captured_set]
        notes["tap_saw_the_set"] = bool(forwarded)
        echo2 = gcs.set_param("HDG_KP", 1.75, target=COMPANION)
        notes["hdg_kp_second"] = None if echo2 is None else echo2.param_value

        # (a) and a parameter of the SITL itself, whose frame is kept for (b)
        since = time.time()
        captured_sitl_set = send_keeping_bytes(gcs, param_set("WP_RADIUS", 3.0, SITL))
        notes["wp_radius_set"] = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "WP_RADIUS" and m.get_srcComponent() == 1,
                                          timeout_s=5.0, since_wall_s=since) is not None
        echo = gcs.set_param("WP_RADIUS", 4.0)
        notes["wp_radius_second"] = None if echo is None else echo.param_value

        # (b) replays: the SITL's own PARAM_SET again on its link; the companion's through the tap
        since = time.time()
        write_raw(gcs, captured_sitl_set)
        write_raw(gcs, captured_set)
        if forwarded:
            tap.inject(forwarded[0])
        time.sleep(QUIET_S)
        notes["replay_sitl_answered"] = answered(gcs, "WP_RADIUS", SITL, 3.0, since)
        notes["replay_companion_answered"] = answered(gcs, "HDG_KP", COMPANION, 1.25, since)
        notes["after_replay"] = (gcs.read_param("WP_RADIUS").param_value, gcs.read_param("HDG_KP", target=COMPANION).param_value)
        # the same path with a fresh signed frame (packed by the ground station, never sent by it): taken
        fresh: list[bytes] = []
        gcs.send(lambda mav: fresh.append(bytes(param_set("HDG_KP", 1.875, COMPANION)(mav).pack(mav))))
        since = time.time()
        tap.inject(fresh[0])
        time.sleep(QUIET_S)
        notes["fresh_injection_answered"] = answered(gcs, "HDG_KP", COMPANION, 1.875, since)

        # (c) unsigned frames: a PARAM_SET to each, and a COMMAND_LONG (HOLD) to the SITL
        since = time.time()
        write_raw(gcs, unsigned_frame(param_set("WP_RADIUS", 5.0, SITL)))
        write_raw(gcs, unsigned_frame(lambda mav: mav.command_long_encode(
            1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0, 0, 0, 0, 0)))
        tap.inject(unsigned_frame(param_set("HDG_KP", 2.0, COMPANION)))
        time.sleep(QUIET_S)
        notes["unsigned_answers"] = (answered(gcs, "WP_RADIUS", SITL, 5.0, since), answered(gcs, "HDG_KP", COMPANION, 2.0, since),
                                     bool([a for a in gcs.messages("COMMAND_ACK", since, SITL)
                                           if a.command == mavlink2.MAV_CMD_DO_SET_MODE]))
        hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        notes["mode_after_unsigned"] = None if hb is None else hb.custom_mode
        notes["after_unsigned"] = (gcs.read_param("WP_RADIUS").param_value, gcs.read_param("HDG_KP", target=COMPANION).param_value)

        # (d) a signed ground station with another system id
        intruder = Gcs(third_port, sysid=77, signing_key=KEY)
        processes.items.append(intruder)
        read = intruder.read_param("HDG_KP", target=COMPANION)
        notes["intruder_read"] = None if read is None else read.param_value
        since = time.time()
        intruder.send(lambda mav: mav.param_set_send(1, COMPANION_COMPID, b"HDG_KP", 2.5, mavlink2.MAV_PARAM_TYPE_REAL32))
        time.sleep(QUIET_S)
        notes["intruder_answered"] = answered(intruder, "HDG_KP", COMPANION, 2.5, since) or answered(
            gcs, "HDG_KP", COMPANION, 2.5, since)
        notes["after_intruder"] = gcs.read_param("HDG_KP", target=COMPANION).param_value
        # while the ground station's own set still goes through
        echo = gcs.set_param("HDG_KP", 1.5, target=COMPANION)
        notes["gcs_still_sets"] = None if echo is None else echo.param_value
        notes["t_stop"] = gcs.fc_time_s
        notes["status"] = companion.stop()
        # the .tlog holds each frame as sent; MAVLINK_IFLAG_SIGNED in its incompat flags (byte 2)
        notes["companion_sent"] = [(m.get_type(), bool(m.get_msgbuf()[2] & mavlink2.MAVLINK_IFLAG_SIGNED))
                                   for m in companion.sent()]
        notes["heard_from_companion"] = [m.get_signed() for m in gcs.messages("HEARTBEAT", src=COMPANION)]
    finally:
        tap.close()
        sitl.stop()
        gcs.close()
    return Rig(processes.workdir, sitl, gcs, companion, notes)


def test_a_the_mission_runs_and_a_companion_parameter_is_read_and_set_over_signed_links(signed: Rig) -> None:
    n = signed.notes
    assert n["engaged"] and n["status"] == 0, signed.companion.stderr[-2000:]
    rows = [r for r in signed.sitl.truth() if n["t_engaged"] <= fnum(r, "t_s") <= n["t_stop"]]
    moved_m = math.hypot(fnum(rows[-1], "north_m") - fnum(rows[0], "north_m"), fnum(rows[-1], "east_m") - fnum(rows[0], "east_m"))
    assert moved_m > 5.0
    assert n["hdg_kp_read"] == (pytest.approx(1.5), True)  # params/boat.toml, in a signed PARAM_VALUE
    assert n["hdg_kp_set"] == (pytest.approx(1.25), True)
    assert n["hdg_kp_second"] == pytest.approx(1.75)
    assert n["tap_saw_the_set"]  # the SITL forwarded the ground station's signed frame as it was
    assert n["wp_radius_set"] and n["wp_radius_second"] == pytest.approx(4.0)
    assert n["heard_from_companion"] and all(n["heard_from_companion"])


def test_b_a_replayed_signed_frame_has_no_effect_and_no_answer(signed: Rig) -> None:
    n = signed.notes
    assert not n["replay_sitl_answered"]
    assert not n["replay_companion_answered"]
    assert n["after_replay"] == (pytest.approx(4.0), pytest.approx(1.75))
    # the tap's path works: a fresh signed frame put on the wire the same way is taken
    assert n["fresh_injection_answered"]


def test_c_unsigned_frames_have_no_effect_and_no_answer(signed: Rig) -> None:
    n = signed.notes
    assert n["unsigned_answers"] == (False, False, False)
    assert n["mode_after_unsigned"] == 0  # still MANUAL: the unsigned HOLD was dropped
    assert n["after_unsigned"] == (pytest.approx(4.0), pytest.approx(1.875))


def test_d_parameters_are_set_only_from_the_flight_controllers_gcs_sysid(signed: Rig) -> None:
    n = signed.notes
    assert n["intruder_read"] == pytest.approx(1.875)  # its frames reach the companion: reads are answered
    assert not n["intruder_answered"]
    assert n["after_intruder"] == pytest.approx(1.875)
    assert n["gcs_still_sets"] == pytest.approx(1.5)
    assert "PARAM_SET HDG_KP from system 77 ignored: parameters are set only from system 255" in signed.companion.stderr


def test_everything_the_companion_sent_was_signed(signed: Rig) -> None:
    sent = signed.notes["companion_sent"]
    assert len(sent) > 100 and {"HEARTBEAT", "RC_CHANNELS_OVERRIDE", "PARAM_VALUE"} <= {k for k, _ in sent}
    assert [k for k, is_signed in sent if not is_signed] == []
