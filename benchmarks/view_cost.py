"""What the live view costs the companion: latency, start-up and memory, with it off and on.

``python benchmarks/view_cost.py [--runs N] [--speedup X] [--json]``

Runs of :func:`benchmarks.mavlink_loop.session` (the SITL's towing tank and ``companion
run`` over loopback MAVLink and the LiDAR's pty, at ``--speedup``, default real time),
alternating:

- ``off``: ``companion run`` as shipped (no ``--view``: aiohttp is not even imported);
- ``on``: ``--view 127.0.0.1:PORT`` with a headless Chromium (Debian's ``chromium``)
  showing the page for the whole run, as a user on the boat's own computer would; the
  browser starts as soon as the view answers.

Each figure is the median over the runs of a kind, with the range: the loop latency p50
and p99 (the companion's own CSV), the start-up (launch to the first command) and the peak
resident memory.  Goals (the view's): RSS at most 150 MB and p99 at most 5 ms with it on.
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.mavlink_loop import session  # noqa: E402
from experiments.demo import free_port  # noqa: E402

GOALS = {"rss_mb": 150.0, "p99_ms": 5.0}


class _Browser:
    """A headless Chromium on ``url`` from the moment it answers until :meth:`stop`."""

    def __init__(self, url: str, chromium: str) -> None:
        self.url, self.chromium = url, chromium
        self.proc: subprocess.Popen[bytes] | None = None
        self.profile = Path(tempfile.mkdtemp(prefix="view-cost-chromium-"))
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with urllib.request.urlopen(self.url + "state.json", timeout=1.0):
                    break
            except OSError:
                time.sleep(0.1)
        if self._stop.is_set():
            return
        self.proc = subprocess.Popen(
            [self.chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={self.profile}", "--window-size=900,700", "--remote-debugging-port=0", self.url],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self) -> bool:
        """Stop it; whether it had started."""
        self._stop.set()
        self.thread.join(5.0)
        started = self.proc is not None
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)
        return started


def one_run(kind: str, speedup: float, chromium: str | None) -> dict[str, Any]:
    if kind == "off":
        r = session(speedup=speedup)
        r["browser"] = False
        return r
    if chromium is None:
        raise SystemExit("view_cost.py: error: the 'on' runs need Debian's chromium (apt-get install chromium)")
    port = free_port()
    browser = _Browser(f"http://127.0.0.1:{port}/", chromium)
    try:
        r = session(speedup=speedup, companion_args=("--view", f"127.0.0.1:{port}"))
    finally:
        r_browser = browser.stop()
    r["browser"] = r_browser
    return r


def _median_range(values: list[float]) -> dict[str, float | None]:
    v = [x for x in values if x is not None]
    if not v:
        return {"median": None, "min": None, "max": None}
    return {"median": round(statistics.median(v), 3), "min": round(min(v), 3), "max": round(max(v), 3)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="runs of each kind (default 3)")
    ap.add_argument("--speedup", type=float, default=1.0, help="the SITL's pace (default 1: real time)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error(f"--runs must be >= 1, got {args.runs}")
    chromium = shutil.which("chromium")
    runs: dict[str, list[dict[str, Any]]] = {"off": [], "on": []}
    for i in range(args.runs):
        for kind in ("off", "on"):
            r = one_run(kind, args.speedup, chromium)
            runs[kind].append(r)
            print(f"view_cost: run {i + 1}/{args.runs} {kind}: p50 {r['latency_ms']['p50']:.2f} ms, "
                  f"p99 {r['latency_ms']['p99']:.2f} ms, start-up {r['startup_s']}, RSS {r['rss_mb']:.0f} MB, "
                  f"reached {r['outcome'].get('reached')}", file=sys.stderr)
    summary = {}
    for kind, rs in runs.items():
        summary[kind] = {"runs": len(rs),
                         "p50_ms": _median_range([r["latency_ms"]["p50"] for r in rs]),
                         "p99_ms": _median_range([r["latency_ms"]["p99"] for r in rs]),
                         "startup_s": _median_range([r["startup_s"] for r in rs]),
                         "rss_mb": _median_range([r["rss_mb"] for r in rs]),
                         "reached": sum(bool(r["outcome"].get("reached")) for r in rs),
                         "browser": sum(bool(r["browser"]) for r in rs)}
    on = summary["on"]
    summary["goals_met"] = {"rss_mb": on["rss_mb"]["max"] is not None and on["rss_mb"]["max"] <= GOALS["rss_mb"],
                            "p99_ms": on["p99_ms"]["max"] is not None and on["p99_ms"]["max"] <= GOALS["p99_ms"]}
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{'view':5s} {'p50 ms':>16s} {'p99 ms':>16s} {'start-up s':>16s} {'RSS MB':>16s} reached")
    for kind in ("off", "on"):
        s = summary[kind]

        def cell(d: dict[str, float | None]) -> str:
            return "-" if d["median"] is None else f"{d['median']:.2f} ({d['min']:.2f}-{d['max']:.2f})"
        print(f"{kind:5s} {cell(s['p50_ms']):>16s} {cell(s['p99_ms']):>16s} {cell(s['startup_s']):>16s} "
              f"{cell(s['rss_mb']):>16s} {s['reached']}/{s['runs']}")
    print(f"goals with the view on: RSS <= {GOALS['rss_mb']:.0f} MB {summary['goals_met']['rss_mb']}, "
          f"p99 <= {GOALS['p99_ms']:.0f} ms {summary['goals_met']['p99_ms']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
