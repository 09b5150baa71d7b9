"""The parameter server over real MAVLink on loopback UDP: a pymavlink ground station sets and reads.

The table a ground station sees is derived from the declarations; a PARAM_SET out of
range is refused (the unchanged value echoed, a STATUSTEXT with the reason), a good one
is applied and saved to the file.
"""
from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.io.mavlink_link import FcLink
from companion.io.param_server import ENTRIES, ParamServer
from companion.io.params import load_params
from companion.params import CompanionParams
from params import DEFAULT_PARAMS_PATH

COMPANION = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Rig:
    """The companion's link and parameter server, and a ground station, on one loopback port."""

    def __init__(self, path: Path) -> None:
        port = _free_udp_port()
        self.link = FcLink(f"udpin:127.0.0.1:{port}")
        self.link.set_vehicle(1)
        self.gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                              dialect="ardupilotmega")
        self.params = load_params(path)
        self.server = ParamServer(self.link, lambda: self.params, self._set, path)

    def _set(self, new: CompanionParams) -> None:
        self.params = new

    def close(self) -> None:
        self.link.close()
        self.gcs.close()

    def serve(self, send) -> list:
        """The ground station sends; the companion handles what arrives; the replies it got."""
        send(self.gcs.mav)
        deadline = time.monotonic() + 3.0
        handled = False
        while time.monotonic() < deadline and not handled:
            msg = self.link.recv(0.05)
            if msg is not None and msg.get_type().startswith("PARAM_"):
                handled = self.server.handle(msg)
        assert handled, "the companion never saw the request"
        replies, quiet = [], time.monotonic() + 0.3
        while time.monotonic() < quiet:
            m = self.gcs.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_srcComponent() == COMPANION:
                replies.append(m)
                quiet = time.monotonic() + 0.3
        return replies


@pytest.fixture()
def rig(tmp_path: Path):
    path = tmp_path / "boat.toml"
    path.write_text(DEFAULT_PARAMS_PATH.read_text(encoding="utf-8"), encoding="utf-8")
    r = Rig(path)
    r.gcs.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # the udpin learns its peer
    assert r.link.recv(2.0) is not None
    yield r
    r.close()


def test_an_out_of_range_set_is_refused_and_a_good_one_applied_and_saved(rig: Rig, tmp_path: Path) -> None:
    replies = rig.serve(lambda mav: mav.param_set_send(1, COMPANION, b"AP_STUCK_S", 0.1, mavlink2.MAV_PARAM_TYPE_REAL32))
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    values = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert texts == ["AP_STUCK_S refused: 0.1 is outside [0.5, 600.0]"]
    assert [(v.param_id, v.param_value) for v in values] == [("AP_STUCK_S", 8.0)]  # the unchanged value
    assert rig.params.autopilot.stuck_s == 8.0
    replies = rig.serve(lambda mav: mav.param_set_send(1, COMPANION, b"AP_STUCK_S", 12.5, mavlink2.MAV_PARAM_TYPE_REAL32))
    assert [(m.param_id, m.param_value) for m in replies if m.get_type() == "PARAM_VALUE"] == [("AP_STUCK_S", 12.5)]
    assert not [m for m in replies if m.get_type() == "STATUSTEXT"]
    assert rig.params.autopilot.stuck_s == 12.5
    saved = (tmp_path / "boat.toml").read_text(encoding="utf-8")
    line = next(row for row in saved.splitlines() if row.startswith("stuck_s ="))
    assert line.startswith("stuck_s = 12.5 ") and "# standing still" in line
    assert load_params(tmp_path / "boat.toml").autopilot.stuck_s == 12.5


def test_the_list_is_the_derived_table(rig: Rig) -> None:
    replies = rig.serve(lambda mav: mav.param_request_list_send(1, COMPANION))
    values = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert [v.param_id for v in values] == [e.gcs for e in ENTRIES]
    assert {v.param_count for v in values} == {len(ENTRIES)} == {90}
    by_name = {v.param_id: v.param_value for v in values}
    assert by_name["HDG_KP"] == 1.5 and by_name["AP_BACKOUT_PCT"] == -25.0 and by_name["OBS_FILL_GAP"] == 2.0
    replies = rig.serve(lambda mav: mav.param_request_read_send(1, COMPANION, b"AP_HOLD_SPD", -1))
    (value,) = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert value.param_value == pytest.approx(0.4) and value.param_index == [e.gcs for e in ENTRIES].index("AP_HOLD_SPD")
