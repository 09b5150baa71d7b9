"""The live view's server over real loopback HTTP (urllib), on a free port.

127.0.0.2 is loopback on Linux, but the server is told it only by the address: binding it
with a token exercises the path of a non-default address (token required, 401 without).
"""
from __future__ import annotations

import json
import socket
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from companion.autopilot import AutopilotInputs, AutopilotState, autopilot_step
from companion.io.params import load_params
from companion.planning.guidance import Mission, Waypoint
from companion.view.server import ViewError, ViewServer, is_loopback, parse_view_address, read_token

pytestmark = pytest.mark.slow
PARAMS = load_params(None)
MISSION = Mission((Waypoint(20.0, 0.0),))


def _values(t_s: float, north_m: float) -> dict:
    angles = np.arange(360.0)
    ranges = np.full(360, np.inf)
    ranges[80:101] = 3.0
    inputs = AutopilotInputs(t_s, north_m, 0.0, 0.0, scan=(angles, ranges), lidar_age_s=0.0, gps_age_s=0.0)
    _, out = autopilot_step(AutopilotState(), inputs, MISSION, PARAMS)
    return {"t_s": t_s, "out": out, "north_m": north_m, "east_m": 0.0, "heading_deg": 0.0,
            "scan": (angles, ranges), "mission": MISSION}


@pytest.fixture
def server():
    srv = ViewServer("127.0.0.1", 0)
    srv.start()
    yield srv
    srv.stop()


def _get(url: str, headers: dict | None = None) -> tuple[int, bytes]:
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=5) as resp:
            return resp.status, resp.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def test_state_json_is_the_newest_snapshot_and_the_page_is_served(server: ViewServer) -> None:
    assert server.port > 0
    status, body = _get(server.url + "state.json")
    assert (status, json.loads(body)) == (200, {})  # nothing published yet
    server.publish(**_values(1.0, 0.0))
    server.publish(**_values(2.0, 1.0))
    status, body = _get(server.url + "state.json")
    snap = json.loads(body)
    assert status == 200 and snap["t_s"] == 2.0 and snap["north_m"] == 1.0
    assert snap["chosen_zone"] == 0 and snap["zones"][0]["start_ccw_deg"] == 100.0
    assert snap["trail"] == [[0.0, 0.0], [1.0, 0.0]]
    status, page = _get(server.url)
    assert status == 200 and b"<canvas" in page and b"EventSource" in page
    assert _get(server.url + "nothing")[0] == 404


def test_the_stream_delivers_at_the_publish_rate_and_never_holds_up_the_publisher(server: ViewServer) -> None:
    stop = threading.Event()
    publish_s: list[float] = []

    def loop() -> None:  # the companion's loop at 20 Hz
        k = 0
        while not stop.is_set():
            v = _values(k * 0.05, k * 0.01)
            t0 = time.thread_time()  # the loop thread's own CPU: not the waits for a core on a busy host
            server.publish(**v)
            publish_s.append(time.thread_time() - t0)
            k += 1
            time.sleep(0.05)

    th = threading.Thread(target=loop)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # as ``companion run`` sets it
    th.start()
    try:
        with urllib.request.urlopen(server.url + "events", timeout=5) as resp:
            assert resp.headers["Content-Type"].startswith("text/event-stream")
            t_first = None
            times = []
            while len(times) < 25:
                line = resp.readline()
                if line.startswith(b"data: "):
                    times.append(json.loads(line[6:])["t_s"])
                    t_first = t_first or time.monotonic()
            elapsed = time.monotonic() - t_first
        # a slow reader: open a stream and read nothing while the loop publishes
        slow = socket.create_connection(("127.0.0.1", server.port))
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
        time.sleep(1.5)
        slow.close()
    finally:
        stop.set()
        th.join()
        sys.setswitchinterval(switch)
    rate = 24 / elapsed
    assert rate >= 10.0, rate  # 20 Hz published
    assert times == sorted(times) and len(set(times)) == len(times)  # newest each time, never twice
    # a slot, not a send: the loop's thread spends no time building or sending the snapshot
    # (about 0.5-1 ms of CPU each), even with a reader that never reads
    print("publish CPU s: median", np.median(publish_s), "p95", np.percentile(publish_s, 95))
    assert float(np.median(publish_s)) < 0.0002 and float(np.percentile(publish_s, 95)) < 0.0004, publish_s


def test_non_loopback_needs_a_token_and_requests_without_it_get_401(tmp_path) -> None:
    with pytest.raises(ViewError, match="needs --view-token"):
        ViewServer("0.0.0.0", 0)
    with pytest.raises(ViewError, match="needs --view-token"):
        ViewServer("boat.local", 0)
    srv = ViewServer("127.0.0.2", 0, token="s3cret-token")
    srv.start()
    try:
        srv.publish(**_values(5.0, 2.0))
        base = f"http://127.0.0.2:{srv.port}/"
        assert _get(base + "state.json")[0] == 401
        assert _get(base)[0] == 401
        assert _get(base + "events")[0] == 401
        assert _get(base + "state.json?token=wrong")[0] == 401
        assert _get(base + "state.json", {"Authorization": "Bearer wrong"})[0] == 401
        status, body = _get(base + "state.json?token=s3cret-token")
        assert status == 200 and json.loads(body)["t_s"] == 5.0
        status, body = _get(base + "state.json", {"Authorization": "Bearer s3cret-token"})
        assert status == 200 and json.loads(body)["north_m"] == 2.0
    finally:
        srv.stop()


def test_addresses_tokens_and_a_port_in_use(tmp_path) -> None:
    assert parse_view_address("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_view_address("[::1]:9000") == ("::1", 9000)
    for bad in ("8080", "127.0.0.1:", "127.0.0.1:http", "127.0.0.1:70000"):
        with pytest.raises(ViewError):
            parse_view_address(bad)
    assert is_loopback("127.0.0.2") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    tok = tmp_path / "token"
    tok.write_text("abc123\n")
    assert read_token(str(tok)) == "abc123"
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ViewError, match="empty"):
        read_token(str(tmp_path / "empty"))
    with pytest.raises(ViewError, match="missing"):
        read_token(str(tmp_path / "missing"))
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with pytest.raises(ViewError, match=str(busy.getsockname()[1])):
            ViewServer("127.0.0.1", busy.getsockname()[1]).start()
    finally:
        busy.close()
