"""``boat-sitl``: run the boat simulation with its emulated ArduPilot Rover.

Plain form (runs until Ctrl-C, SIGTERM or ``--duration``)::

    boat-sitl --scenario towing-tank-1 --mavlink tcpin:127.0.0.1:5760 \\
              --mavlink udpout:127.0.0.1:14550 --speedup 1 [--seed N] [--duration S] \\
              [--lockstep [--lockstep-timeout S]] [--start-speedup N] \\
              [--log FILE] [--params FILE.parm] [--signing-key FILE] \\
              [--lidar-link PATH] [--gps-link PATH] [--imu-link PATH] [--lidar-beams N] \\
              [--no-mission] [--gps-outage START:DURATION]... [--lidar-outage START:DURATION]...

Subcommands: ``boat-sitl NAME ...`` runs the subcommand registered under ``NAME`` in
:data:`SUBCOMMANDS` (a function ``argv -> exit status``); ``boat-sitl run ...`` is the
plain form spelled out.  Any first argument that is not a registered name is parsed as
the plain form, so adding subcommands never breaks it.

A bad argument, scenario, parameter file, key file or endpoint prints one line on stderr
and exits with status 2.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any, NoReturn

from sitl.boat_model import WaveParams
from sitl.mavlink_server import MIN_INTERVAL_US, load_signing_key, validate_endpoint
from sitl.serial_devices import DEVICE_NAMES
from sitl.sim import Outage, OutageError, SimConfig, Simulation

__all__ = ["SUBCOMMANDS", "build_parser", "main", "run_guarded", "run_main"]

logger = logging.getLogger(__name__)

PROG = "boat-sitl"
DEFAULT_ENDPOINT = "tcpin:127.0.0.1:5760"


class _UsageError(Exception):
    """argparse found a bad argument (reported in one line, status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _nonneg_float(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _min_interval(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer number of microseconds, got {text}") from None
    if not 0 < value <= 10_000_000:
        raise argparse.ArgumentTypeError(f"must be in 1..10000000 us, got {text}")
    return value


def _endpoint(text: str) -> str:
    try:
        return validate_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _outage(text: str) -> Outage:
    try:
        return Outage.parse(text)
    except OutageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _waves(text: str) -> WaveParams:
    parts = text.split(":")
    try:
        amp = float(parts[0])
        period = float(parts[1]) if len(parts) > 1 else 2.5
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected DEG[:PERIOD_S], got {text!r}") from None
    if len(parts) > 2 or not (math.isfinite(amp) and 0.0 <= amp < 45.0) or not (math.isfinite(period) and period > 0.0):
        raise argparse.ArgumentTypeError(f"expected DEG in [0, 45) and PERIOD_S > 0, got {text!r}")
    return WaveParams(roll_amplitude_deg=amp, pitch_amplitude_deg=amp, period_s=period)


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be within [0, 1], got {text}")
    return value


def _serial_list(text: str) -> tuple[str, ...]:
    if text.strip().lower() == "none":
        return ()
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in DEVICE_NAMES]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown device(s) {', '.join(bad)}; choose from {', '.join(DEVICE_NAMES)} or none")
    return names


def build_parser() -> argparse.ArgumentParser:
    """Parser of the plain form (also used by ``boat-sitl run``)."""
    p = _Parser(prog=PROG, description="Boat SITL: emulated ArduPilot Rover (boat, skid steering) over MAVLink 2.")
    p.add_argument("--scenario", default="towing-tank-1", help="scenario name or TOML path (default towing-tank-1)")
    p.add_argument(
        "--mavlink",
        action="append",
        type=_endpoint,
        metavar="ENDPOINT",
        help=f"MAVLink endpoint, repeatable: tcpin:H:P, tcp:H:P, udpin:H:P, udpout:H:P (default {DEFAULT_ENDPOINT})",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=_nonneg_float, default=1.0, help="simulated s per wall s; 0 = as fast as possible")
    pace.add_argument("--fast", action="store_true", help="as fast as possible (same as --speedup 0)")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="after each LiDAR revolution, hold simulated time until the companion's command arrives",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=_positive_float,
        default=0.5,
        metavar="S",
        help="wall seconds to wait for that command before running on (default 0.5)",
    )
    p.add_argument(
        "--start-speedup",
        type=_nonneg_float,
        metavar="N",
        help="the pace until the first command to the outputs arrives (then --speedup): a companion's "
             "start-up costs simulated time at this pace",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="stop after S simulated seconds")
    p.add_argument("--log", metavar="FILE", help="write ground truth as CSV")
    p.add_argument("--params", metavar="FILE", help=".parm applied over the boat's defaults")
    p.add_argument("--param-save", metavar="FILE", help="where PREFLIGHT_STORAGE and PARAM_SET save the parameters")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key: 32 bytes, 64 hex digits or a passphrase")
    p.add_argument("--lidar-link", metavar="PATH", help="symlink to the LiDAR pty")
    p.add_argument("--gps-link", metavar="PATH", help="symlink to the GPS pty")
    p.add_argument("--imu-link", metavar="PATH", help="symlink to the IMU pty")
    p.add_argument("--lidar-beams", type=int, default=360, metavar="N", help="beams per LiDAR revolution (default 360)")
    p.add_argument(
        "--serial",
        type=_serial_list,
        default=DEVICE_NAMES,
        metavar="LIST",
        help="serial devices to emulate: comma list of gps,imu,lidar, or none (default all)",
    )
    p.add_argument("--waves", type=_waves, default=None, metavar="DEG[:PERIOD_S]",
                   help="roll and pitch the hull by DEG in waves of PERIOD_S (default 2.5 s); the LiDAR's plane tilts")
    p.add_argument("--water-returns", type=_probability, default=0.0, metavar="P",
                   help="probability that a LiDAR beam meeting the water returns (a choppy surface; default 0)")
    p.add_argument("--gps-fix-delay", type=_nonneg_float, default=1.0, metavar="S", help="time to first GPS fix (default 1)")
    p.add_argument(
        "--no-mission",
        action="store_true",
        help="start with an empty mission store (default: the scenario's mission, as if uploaded)",
    )
    p.add_argument(
        "--gps-outage",
        action="append",
        type=_outage,
        default=[],
        metavar="START:DURATION",
        help="repeatable; no GPS fix from START for DURATION simulated seconds",
    )
    p.add_argument(
        "--lidar-outage",
        action="append",
        type=_outage,
        default=[],
        metavar="START:DURATION",
        help="repeatable; the LiDAR is silent from START for DURATION simulated seconds",
    )
    p.add_argument("--min-interval-us", type=_min_interval, default=MIN_INTERVAL_US, metavar="US",
                   help="refuse SET_MESSAGE_INTERVAL shorter than US with DENIED, as ArduPilot does under 25000 "
                        "(default); larger values act as a slow telemetry link")
    p.add_argument("--ais-period", type=_positive_float, default=None, metavar="S",
                   help="seconds between AIS_VESSEL reports of a vessel whose scenario sets no ais_period_s "
                        "(default: the class A interval for its speed, 10 s below 14 knots)")
    p.add_argument("--view", metavar="HOST:PORT",
                   help="serve a live view of the ground truth (the true boat, obstacles and scan) at HOST:PORT "
                        "(loopback unless --view-token); off by default")
    p.add_argument("--view-token", metavar="FILE", help="token (first line of FILE) every view request must carry; "
                                                        "needed for a non-loopback --view")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    return p


def _config(args: argparse.Namespace) -> SimConfig:
    key = load_signing_key(args.signing_key) if args.signing_key else None
    return SimConfig(
        scenario=args.scenario,
        endpoints=tuple(args.mavlink or (DEFAULT_ENDPOINT,)),
        speedup=0.0 if args.fast else args.speedup,
        seed=args.seed,
        duration_s=args.duration,
        log_path=args.log,
        params_path=args.params,
        param_save_path=args.param_save,
        signing_key=key,
        serial=args.serial,
        lidar_link=args.lidar_link,
        gps_link=args.gps_link,
        imu_link=args.imu_link,
        lidar_beams=args.lidar_beams,
        lidar_water_returns=args.water_returns,
        **({"waves": args.waves} if args.waves is not None else {}),
        gps_fix_delay_s=args.gps_fix_delay,
        preload_mission=not args.no_mission,
        gps_outages=tuple(args.gps_outage),
        lidar_outages=tuple(args.lidar_outage),
        lockstep=args.lockstep,
        lockstep_timeout_s=args.lockstep_timeout,
        start_speedup=args.start_speedup,
        min_interval_us=args.min_interval_us,
        ais_period_s=args.ais_period,
    )


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


#: Builds the ground-truth view for ``--view``: ``(address, token_file, sim) -> viewer`` with
#: ``viewer.observe(sim)``, ``viewer.url`` and ``viewer.stop()``; ValueError for a bad
#: address or token.  ``sitl`` imports nothing of ``companion``, whose web view it is, so the
#: ``boat-sitl`` script (:mod:`experiments.cli`) hands it in.
ViewFactory = Callable[[str, "str | None", Simulation], Any]


def run_main(argv: Sequence[str], view_factory: ViewFactory | None = None) -> int:
    """The plain form: build the simulation, print what it serves, run it."""
    try:
        args = build_parser().parse_args(list(argv))
    except _UsageError as exc:
        return _fail(str(exc))
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if args.view_token and not args.view:
        return _fail("--view-token needs --view HOST:PORT")
    if args.view and view_factory is None:
        return _fail("--view needs the companion package's web view: run the boat-sitl command")
    try:
        config = _config(args)
        sim = Simulation(config)
    except (ValueError, OSError) as exc:
        return _fail(str(exc))
    viewer = None
    if args.view and view_factory is not None:
        try:
            viewer = view_factory(args.view, args.view_token, sim)
        except ValueError as exc:
            sim.close()
            return _fail(str(exc))
    previous: dict[signal.Signals, Any] = {}

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        logger.info("signal %d: stopping", signum)
        sim.request_stop()

    try:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, _on_signal)
        pace = "as fast as possible" if config.speedup == 0 else f"speedup {config.speedup:g}"
        if config.start_speedup is not None:
            pace += f" from the first command, {config.start_speedup:g} until then"
        if config.lockstep:
            pace += f", lockstep with the companion (timeout {config.lockstep_timeout_s:g} s)"
        print(f"{PROG}: scenario {sim.scenario.name}, seed {config.seed}, {pace}", flush=True)
        for endpoint in config.endpoints:
            print(f"{PROG}: MAVLink {endpoint} (sysid {sim.fc.sysid}, compid 1)", flush=True)
        links = {"gps": config.gps_link, "imu": config.imu_link, "lidar": config.lidar_link}
        for name, path in sim.serial_paths.items():
            link = f" (link {links[name]})" if links.get(name) else ""
            print(f"{PROG}: {name} on {path}{link}", flush=True)
        if config.preload_mission:
            print(f"{PROG}: mission of {len(sim.scenario.mission_ned_m)} waypoint(s) loaded (mission_id {sim.fc.mission_id})", flush=True)
        for name, outages in (("GPS", config.gps_outages), ("LiDAR", config.lidar_outages)):
            for o in outages:
                print(f"{PROG}: {name} outage from t = {o.start_s:g} s to {o.end_s:g} s", flush=True)
        if config.log_path:
            print(f"{PROG}: logging ground truth to {config.log_path}", flush=True)
        if viewer is not None:
            print(f"{PROG}: ground-truth view on {viewer.url}", flush=True)
        summary = sim.run(viewer.observe if viewer is not None else None)
    except KeyboardInterrupt:
        summary = None
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if viewer is not None:
            viewer.stop()
        sim.close()
    if summary is not None:
        print(
            f"{PROG}: stopped at t = {summary.sim_time_s:.1f} s after {summary.wall_time_s:.1f} s wall "
            f"(x{summary.realtime_factor:.1f})"
            + (f"; {sim.lockstep_holds} lockstep holds ({sim.lockstep_wait_s:.1f} s wall), "
               f"{sim.lockstep_timeouts} timed out" if config.lockstep else ""),
            flush=True,
        )
    return 0


#: Subcommand name -> function(argv) -> exit status.  ``run`` is the plain form.
SUBCOMMANDS: dict[str, Callable[[Sequence[str]], int]] = {"run": run_main}


def run_guarded(prog: str, body: Callable[[], int]) -> int:
    """``body()``, with its output flushed; a reader that went away gives one line, status 2.

    When stdout is a pipe whose reader stops early (``boat-sitl ... | head -c 10``), a write
    or the final flush raises BrokenPipeError.  As the Python documentation recommends
    (signal module, "Note on SIGPIPE"), stdout is then pointed at ``os.devnull`` so that
    the interpreter's own flush at exit cannot fail again, and the program ends.
    """
    try:
        status = body()
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        try:
            print(f"{prog}: error: output closed before it was all written (broken pipe)", file=sys.stderr, flush=True)
        except OSError:
            pass
        return 2


def _dispatch(args: list[str], view_factory: ViewFactory | None = None) -> int:
    command = SUBCOMMANDS.get(args[0]) if args else None
    try:
        if command is run_main:
            return run_main(args[1:], view_factory)
        if command is not None:
            return command(args[1:])
        return run_main(args, view_factory)
    except SystemExit as exc:  # --help and friends
        return exc.code if isinstance(exc.code, int) else 0


def main(argv: Sequence[str] | None = None, view_factory: ViewFactory | None = None) -> int:
    """Entry point of ``boat-sitl``; returns the exit status.  ``view_factory`` serves ``--view``."""
    args = list(sys.argv[1:] if argv is None else argv)
    return run_guarded(PROG, lambda: _dispatch(args, view_factory))


if __name__ == "__main__":
    raise SystemExit(main())
