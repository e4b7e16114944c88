"""``sitl`` command line: headless scenarios, the MAVLink vehicle (``sitl run``) and the
parameter table (``sitl params``, ``--json`` for PX4's parameters.json)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    # argparse prints the usage block and then the error; users asked for one
    # clear line, so the usage stays available through --help only.
    def error(self, message: str) -> NoReturn:
        raise CliError(message)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sitl", description="Quadcopter SITL: scenarios and MAVLink vehicle")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sc = sub.add_parser("scenario", help="run a named headless scenario")
    sc.add_argument("name", nargs="?", help="scenario name (see --list)")
    sc.add_argument("--list", action="store_true", help="list the scenarios and exit")
    sc.add_argument("--duration", type=_positive_float, help="simulated seconds")
    sc.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    sc.add_argument("--json", action="store_true", help="print one JSON object")
    sc.add_argument("--plot", type=Path, metavar="DIR", help="write PNG plots into DIR")
    sc.add_argument(
        "--airframe",
        metavar="NAME|FILE",
        help="airframe preset (default, paper000, paper001) or a .toml/.json airframe file",
    )
    sc.add_argument(
        "--quick", action="store_true", help="a small, fast subset (scenarios that have one)"
    )
    sc.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario-specific option (repeatable)",
    )

    pa = sub.add_parser("params", help="the parameter table (PX4 parameters.json with --json)")
    pa.add_argument(
        "--json", action="store_true", help="print PX4's parameters.json (component metadata)"
    )
    pa.add_argument("--out", type=Path, metavar="FILE", help="write it to FILE, not stdout")

    run = sub.add_parser("run", help="run the vehicle, speaking MAVLink 2 over UDP like PX4 SITL")
    run.add_argument("--instance", type=_instance, default=0, help="instance N: sysid N+1")
    pace = run.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=_positive_float, help="simulated seconds per wall second")
    pace.add_argument("--realtime", action="store_true", help="×1 (the default)")
    pace.add_argument("--afap", action="store_true", help="as fast as possible")
    run.add_argument(
        "--link-clock",
        choices=("wall", "sim"),
        help="clock the link-loss timeouts (COM_DL_LOSS_T, COM_RC_LOSS_T, COM_OF_LOSS_T) "
        "run on: wall for wall-clock clients such as MAVSDK or QGroundControl (default when "
        "paced), sim for lockstep clients (default with --afap)",
    )
    run.add_argument("--home", type=_home, help="LAT,LON,ALT (deg, deg, m AMSL)")
    run.add_argument("--seed", type=_seed, default=0)
    run.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    run.add_argument(
        "--airframe",
        metavar="NAME|FILE",
        help="airframe preset (default, paper000, paper001) or a .toml/.json airframe file",
    )
    run.add_argument(
        "--log",
        type=Path,
        metavar="FILE.tlog",
        help="write a .tlog of the ground-station link (the one towards 14550)",
    )
    run.add_argument(
        "--log-links",
        choices=("gcs", "all"),
        default="gcs",
        help="with --log: 'all' also writes every other link to a file of its own beside "
        "FILE (FILE.api.tlog for the API link); default gcs",
    )
    ulog = run.add_mutually_exclusive_group()
    ulog.add_argument(
        "--ulog-dir",
        type=Path,
        metavar="DIR",
        help="write a ULog per flight (arm to disarm) into DIR/YYYY-MM-DD/HH_MM_SS.ulg "
        "and serve them over the MAVLink log protocol (default logs/sys<SYSID>)",
    )
    ulog.add_argument("--no-ulog", action="store_true", help="write no flight logs")
    run.add_argument("--duration", type=_positive_float, help="stop after S simulated seconds")
    run.add_argument("--port-offset", type=int, default=0, help="add to every port (tests)")
    run.add_argument("--gcs-port", type=_port, help="ground-station port (default 14550)")
    run.add_argument("--api-port", type=_port, help="API port base (default 14540, +N)")
    run.add_argument("--listen-port", type=_port, help="own GCS-link port base (default 18570, +N)")
    run.add_argument(
        "--api-listen-port", type=_port, help="own API-link port base (default 14580, +N)"
    )
    run.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds the 32-byte key (raw or 64 hex digits); "
        "state-changing messages must then be signed",
    )
    swarm = run.add_argument_group(
        "swarm",
        "several vehicles from one command, ports and system ids as PX4's multi-vehicle SITL",
    )
    swarm.add_argument(
        "--count",
        type=_count,
        metavar="N",
        help="run N vehicles in one lockstep loop: instances K..K+N-1 (see --instance-base)",
    )
    swarm.add_argument(
        "--spawn",
        metavar="line|grid|circle[:SPACING_M]",
        help="with --count: where the vehicles' homes stand around --home "
        "(default line:3, north of home)",
    )
    swarm.add_argument(
        "--instance-base",
        type=_instance,
        metavar="K",
        help="with --count: the first vehicle's instance (default 0); for swarms side by side",
    )
    swarm.add_argument(
        "--workers",
        type=_count,
        metavar="W",
        help="with --count: spread the vehicles over W processes, same ports and ids (default 1)",
    )
    swarm.add_argument(
        "--downwash",
        action="store_true",
        default=None,
        help="with --count: a vehicle under another loses thrust in its wake (off by default)",
    )
    run.add_argument("-v", "--verbose", action="store_true", help="debug logging")

    from sitl.sweep.cli import add_sweep_parser

    add_sweep_parser(sub)
    return parser


def _instance(text: str) -> int:
    value = _seed(text)
    if value > 253:
        raise argparse.ArgumentTypeError(f"instance must be 0..253, got {value}")
    return value


def _count(text: str) -> int:
    value = _seed(text)
    if not 1 <= value <= 254:
        raise argparse.ArgumentTypeError(f"expected 1..254, got {value}")
    return value


def _port(text: str) -> int:
    value = _seed(text)
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 1..65535, got {value}")
    return value


def _home(text: str):
    from sitl.vehicle_api import GeoPoint

    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -500 <= alt <= 9000):
        raise argparse.ArgumentTypeError(f"home {text!r} is out of range")
    return GeoPoint(lat, lon, alt)


def _parse_params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise CliError(f"--param expects NAME=VALUE, got {item!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise CliError(f"--param {name}: {value!r} is not a number") from None
    return out


def _cmd_run(args: argparse.Namespace) -> int:
    import logging
    import signal
    import threading

    from sitl.clock import Pacer, default_link_clock, link_timeout_warning
    from sitl.mavlink.tlog import LinkTlogs
    from sitl.mavlink.transport import UdpPorts, UdpTransport
    from sitl.runner import VehicleRunner
    from sitl.vehicle import DEFAULT_HOME, SitlVehicle, VehicleConfig

    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    from controllers.airframe import DEFAULT_AIRFRAME, load_airframe

    speed = None if args.afap else (args.speed if args.speed is not None else 1.0)
    swarm_flags = (args.spawn, args.instance_base, args.workers, args.downwash)
    if args.count is not None or any(f is not None for f in swarm_flags):
        return _cmd_swarm(args, speed)
    cfg = VehicleConfig(
        instance=args.instance,
        home=args.home or DEFAULT_HOME,
        seed=args.seed,
        params=_parse_params(args.param),
        airframe=DEFAULT_AIRFRAME if args.airframe is None else load_airframe(args.airframe),
    )
    ports_kw: dict[str, int] = {"instance": args.instance, "port_offset": args.port_offset}
    for flag, key in (
        ("gcs_port", "gcs_remote_port"),
        ("api_port", "api_remote_base"),
        ("listen_port", "gcs_local_base"),
        ("api_listen_port", "api_local_base"),
    ):
        if getattr(args, flag) is not None:
            ports_kw[key] = getattr(args, flag)
    ports = UdpPorts(**ports_kw)  # type: ignore[arg-type]
    signing = None
    if args.signing_key is not None:
        from sitl.mavlink.signing import MavlinkSigning, load_key, unix_to_timestamp

        # Signing timestamps are wall time by the MAVLink spec; they never reach the simulation.
        signing = MavlinkSigning(load_key(args.signing_key), lambda: unix_to_timestamp(time.time()))
    vehicle = SitlVehicle(cfg, signing=signing)
    transport = UdpTransport(ports)
    try:
        transport.open()
    except OSError as exc:
        raise CliError(str(exc.strerror or exc)) from None
    if args.log is None and args.log_links != "gcs":
        transport.close()
        raise CliError("--log-links needs --log FILE.tlog")
    tlog = None
    if args.log is not None:
        try:
            tlog = LinkTlogs(
                args.log,
                transport.gcs_link,
                all_links=args.log_links == "all",
                names={transport.api_link: "api"},
            )
        except OSError as exc:
            transport.close()
            raise CliError(f"cannot open log {args.log}: {exc.strerror or exc}") from None
    recorder = None
    if not args.no_ulog:
        from sitl.ulog.recorder import FlightRecorder

        ulog_dir = args.ulog_dir if args.ulog_dir is not None else Path("logs") / f"sys{cfg.sysid}"
        recorder = FlightRecorder(vehicle, ulog_dir)
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    pace = "as fast as possible" if speed is None else f"x{speed:g}"
    print(
        f"sitl: instance {args.instance} (sysid {cfg.sysid}) {pace}; "
        f"GCS link {ports.gcs_local[1]} -> {ports.gcs_remote[1]}, "
        f"API link {ports.api_local[1]} -> {ports.api_remote[1]}"
        + ("; MAVLink 2 signing on" if signing is not None else "")
        + (f"; flight logs in {recorder.store.root}" if recorder is not None else ""),
        flush=True,
    )
    link_kind = args.link_clock or default_link_clock(speed)
    timeouts = ("COM_DL_LOSS_T", "COM_OF_LOSS_T", "COM_RC_LOSS_T")
    warning = link_timeout_warning(
        speed, link_kind, {n: float(vehicle.params.get(n)) for n in timeouts}
    )
    if warning is not None:
        print(f"sitl: warning: {warning}", file=sys.stderr, flush=True)
    runner = VehicleRunner(vehicle, transport, Pacer(speed), tlog, link_kind)
    try:
        runner.run(duration_s=args.duration, stop=stop)
    finally:
        transport.close()
        if tlog is not None:
            tlog.close()
        if recorder is not None:
            recorder.close()
    return 0


def _cmd_swarm(args: argparse.Namespace, speed: float | None) -> int:
    import signal
    import threading

    from controllers.airframe import DEFAULT_AIRFRAME, load_airframe
    from sitl.clock import default_link_clock, link_timeout_warning
    from sitl.swarm import PortPlan, Spawn, SwarmConfig, SwarmError, describe, run_swarm
    from sitl.vehicle import DEFAULT_HOME, SitlVehicle, VehicleConfig

    if args.count is None:
        raise CliError("--spawn, --instance-base, --workers and --downwash need --count N")
    if args.instance != 0:
        raise CliError("--count numbers its vehicles from --instance-base K, not --instance")
    plan: dict[str, int] = {"port_offset": args.port_offset}
    for flag, key in (
        ("gcs_port", "gcs_remote_port"),
        ("api_port", "api_remote_base"),
        ("listen_port", "gcs_local_base"),
        ("api_listen_port", "api_local_base"),
    ):
        if getattr(args, flag) is not None:
            plan[key] = getattr(args, flag)
    try:
        config = SwarmConfig(
            count=args.count,
            instance_base=args.instance_base or 0,
            spawn=Spawn() if args.spawn is None else Spawn.parse(args.spawn),
            home=args.home or DEFAULT_HOME,
            seed=args.seed,
            params=_parse_params(args.param),
            airframe=args.airframe,
            speed=speed,
            link_clock=args.link_clock,
            duration_s=args.duration,
            ports=PortPlan(**plan),
            log=args.log,
            log_links=args.log_links,
            ulog_dir=args.ulog_dir,
            ulog=not args.no_ulog,
            signing_key=args.signing_key,
            workers=args.workers or 1,
            downwash=bool(args.downwash),
        )
    except SwarmError as exc:
        raise CliError(str(exc)) from None
    # A bad --param or airframe is refused before any socket is bound or process started.
    probe = SitlVehicle(
        VehicleConfig(
            instance=config.instance_base,
            home=config.home,
            params=config.params,
            airframe=DEFAULT_AIRFRAME if args.airframe is None else load_airframe(args.airframe),
        )
    )
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    link_kind = args.link_clock or default_link_clock(speed)
    timeouts = ("COM_DL_LOSS_T", "COM_OF_LOSS_T", "COM_RC_LOSS_T")
    warning = link_timeout_warning(
        speed, link_kind, {n: float(probe.params.get(n)) for n in timeouts}
    )

    def _ready() -> None:
        print(describe(config), flush=True)
        if warning is not None:
            print(f"sitl: warning: {warning}", file=sys.stderr, flush=True)

    try:
        stats = run_swarm(config, stop, _ready)
    except SwarmError as exc:
        raise CliError(str(exc)) from None
    cpu_pct = 100.0 * stats.cpu_s / stats.wall_s if stats.wall_s > 0 else 0.0
    print(
        f"sitl: swarm ran {stats.sim_s:.2f} s simulated in {stats.wall_s:.2f} s wall "
        f"({stats.real_time_factor:.2f}x real time, {cpu_pct:.0f} % CPU)",
        flush=True,
    )
    return 0


def _parse_options(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise CliError(f"--option expects KEY=VALUE, got {item!r}")
        out[key] = value
    return out


def _cmd_scenario(args: argparse.Namespace) -> int:
    from sitl.scenarios import SCENARIOS, ScenarioConfig, get_scenario

    if args.list:
        width = max(len(n) for n in SCENARIOS)
        for name in sorted(SCENARIOS):
            s = SCENARIOS[name]
            print(f"{name:<{width}}  {s.description} (default {s.default_duration_s:g} s)")
        return 0
    if not args.name:
        raise CliError("scenario: give a scenario name or --list")
    scenario = get_scenario(args.name)
    options = _parse_options(args.option)
    if args.quick:
        options.setdefault("quick", "1")
    cfg = ScenarioConfig(
        duration_s=args.duration if args.duration is not None else scenario.default_duration_s,
        seed=args.seed,
        options=options,
        airframe=args.airframe,
    )
    wall0 = time.perf_counter()
    result = scenario.run(cfg)
    wall_s = time.perf_counter() - wall0
    rtf = result.duration_s / wall_s if wall_s > 0 else float("inf")
    written: list[Path] = []
    if args.plot is not None:
        if scenario.plot is None:
            raise CliError(f"scenario {scenario.name!r} has no plots")
        try:
            written = scenario.plot(result, args.plot)
        except OSError as exc:
            raise CliError(f"cannot write plots to {args.plot}: {exc.strerror or exc}") from None
    if args.json:
        out = result.to_json_dict(real_time_factor=rtf)
        if written:
            out["plots"] = [str(p) for p in written]
        print(json.dumps(out, indent=2))
    else:
        print(
            f"scenario {result.scenario}: {result.duration_s:g} s simulated, {rtf:.1f}x real time"
        )
        pos = result.final_state["pos_ned_m"]
        print(f"  final position NED [m]: {pos[0]:+.4f} {pos[1]:+.4f} {pos[2]:+.4f}")
        for key, value in result.metrics.items():
            print(f"  {key}: {_fmt(value)}")
        for name, table in result.tables.items():
            print(f"\n{name}\n{table}")
        for p in written:
            print(f"  plot: {p}")
    return 0


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return json.dumps(value, default=lambda o: round(float(o), 6))
    return str(value)


def _cmd_params(args: argparse.Namespace) -> int:
    from sitl.params import PARAM_TABLE, px4_metadata_json

    if args.json or args.out is not None:
        text = px4_metadata_json() + "\n"
        if args.out is None:
            sys.stdout.write(text)
        else:
            try:
                args.out.write_text(text, encoding="utf-8")
            except OSError as exc:
                raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        return 0
    width = max(len(d.name) for d in PARAM_TABLE)
    for d in PARAM_TABLE:
        unit = f" {d.unit}" if d.unit else ""
        mark = "  (not supported)" if d.unsupported else ""
        print(f"{d.name:<{width}}  {d.default:<12g}{unit:<7} {d.short_desc}{mark}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command == "scenario":
            return _cmd_scenario(args)
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "sweep":
            return args.run_command(args)
        if args.command == "params":
            return _cmd_params(args)
        raise CliError(f"unknown command {args.command!r}")
    except CliError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # ScenarioError and configuration errors
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sitl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
