"""``gcs`` command line: the ground station, and ``gcs demo`` with its own vehicle.

    gcs [--connect udpin://127.0.0.1:14550] [--host 127.0.0.1] [--port 8080]
    gcs demo [--port 8080] [--speed X]      # starts one ``sitl run`` and connects to it
    gcs replay FILE.tlog [--ghost B.tlog] [--port 8080] [--host 127.0.0.1]
    gcs ... --signing-key FILE              # sign every frame (the demo's vehicle gets FILE)
    gcs ... --token TOKEN | --token-file FILE  # the page needs a token (also env GCS_TOKEN)
    gcs ... --param-meta parameters.json    # ranges, units, enums and descriptions for the editor
    gcs log summary FILE [--json] | gcs log export FILE --csv DIR | gcs log plot FILE --out DIR

Ctrl-C stops everything (the demo's vehicle too) without a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from gcs.access import TOKEN_ENV, TokenError, TokenProxy, guarded_upstream, resolve_token
from gcs.gamepad import EvdevBackend, Gamepad, GamepadError, PygameBackend
from gcs.link import LinkError, UdpLink, parse_endpoint
from gcs.logtools import LogError
from gcs.param_meta import ParamMetadata, ParamMetaError
from gcs.signing import GcsSigning
from mavcommon.signing import SigningKeyError

if TYPE_CHECKING:
    from gcs.client import GcsClient
    from gcs.replay import ReplaySource
    from gcs.view import GcsView

DEFAULT_CONNECT = "udpin://127.0.0.1:14550"
# The vehicle prints its parameters.json with this; the demo asks its own vehicle's code.
PARAM_META_COMMAND = ("-m", "sitl.cli", "params", "--json")
PARAM_META_TIMEOUT_S = 30.0


class CliError(Exception):
    """A user error: one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise CliError(message)


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {value}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _add_page_options(p: argparse.ArgumentParser, defaults: argparse.Namespace | None) -> None:
    def d(value: object) -> object:
        return value if defaults is not None else argparse.SUPPRESS

    p.add_argument("--host", default=d("127.0.0.1"), help="web page address (default 127.0.0.1)")
    p.add_argument("--port", type=_port, default=d(8080), help="web page port (default 8080)")
    p.add_argument("--logs", type=Path, default=d(Path("logs")), help="tlog folder (default logs/)")
    p.add_argument("--no-log", action="store_true", default=d(False), help="do not write a tlog")
    p.add_argument("--duration", type=_positive, default=d(None), help="exit after S seconds")
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        default=d(None),
        help="MAVLink 2 signing key (32 raw bytes or 64 hex digits): sign every frame sent",
    )


def _add_token_options(p: argparse.ArgumentParser, defaults: argparse.Namespace | None) -> None:
    def d(value: object) -> object:
        return value if defaults is not None else argparse.SUPPRESS

    p.add_argument(
        "--token", default=d(None), help=f"the page needs this access token (or env {TOKEN_ENV})"
    )
    p.add_argument(
        "--token-file", type=Path, metavar="FILE", default=d(None), help="read the token from FILE"
    )


def _add_client_options(p: argparse.ArgumentParser, defaults: argparse.Namespace | None) -> None:
    p.add_argument(
        "--param-meta",
        type=Path,
        metavar="FILE",
        default=None if defaults is not None else argparse.SUPPRESS,
        help="the vehicle's parameters.json (PX4 component metadata) for the parameter editor",
    )
    p.add_argument(
        "--gamepad",
        metavar="SPEC",
        default=None if defaults is not None else argparse.SUPPRESS,
        help="a host gamepad for the sticks: pygame[:INDEX] (SDL2) or evdev:/dev/input/eventN",
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gcs", description="Ground station for PX4-like vehicles (web view)")
    p.add_argument("--connect", default=DEFAULT_CONNECT, help=f"default {DEFAULT_CONNECT}")
    p.add_argument("--fleet", action="store_true", help="every vehicle on the link (a swarm)")
    _add_page_options(p, argparse.Namespace())
    _add_token_options(p, argparse.Namespace())
    _add_client_options(p, argparse.Namespace())
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    d = sub.add_parser("demo", help="start one simulated vehicle and fly it from the page")
    # Accept the page options after "demo" too, without overwriting ones given before it.
    _add_page_options(d, None)
    _add_token_options(d, None)
    _add_client_options(d, None)
    d.add_argument("--speed", type=_positive, default=1.0, help="simulation speed factor")
    d.add_argument("--seed", type=int, default=0)
    r = sub.add_parser("replay", help="replay a .tlog in the same web view")
    r.add_argument("file", type=Path, help="the .tlog to replay")
    r.add_argument("--ghost", type=Path, help="a second .tlog drawn beside it")
    r.add_argument("--host", default=argparse.SUPPRESS, help="web page address")
    r.add_argument("--port", type=_port, default=argparse.SUPPRESS, help="web page port")
    r.add_argument("--duration", type=_positive, default=argparse.SUPPRESS, help="exit after S s")
    _add_token_options(r, None)
    lg = sub.add_parser("log", help="summarise, export or plot a .tlog")
    lsub = lg.add_subparsers(dest="log_command", required=True, parser_class=_Parser)
    ls = lsub.add_parser("summary", help="flight time, distance, modes, rates, tracking error")
    ls.add_argument("file", type=Path)
    ls.add_argument("--json", action="store_true", help="one JSON object")
    le = lsub.add_parser("export", help="one CSV per message type")
    le.add_argument("file", type=Path)
    le.add_argument("--csv", type=Path, required=True, metavar="DIR")
    lp = lsub.add_parser("plot", help="PNG plots")
    lp.add_argument("file", type=Path)
    lp.add_argument("--out", type=Path, required=True, metavar="DIR")
    return p


def _log_command(args: argparse.Namespace) -> int:
    from gcs.logtools import export_csv, load_tlog, plot_log, summarize

    log = load_tlog(args.file)
    if log.corruption_text != "clean":
        print(f"gcs: {args.file}: {log.corruption_text}", file=sys.stderr)
    if args.log_command == "summary":
        s = summarize(log)
        print(s.to_json() if args.json else s.to_text())
    elif args.log_command == "export":
        paths = export_csv(log, args.csv)
        print(f"gcs: {len(paths)} CSV files in {args.csv}")
    else:
        written = plot_log(log, args.out)
        print(f"gcs: {len(written)} plots in {args.out}: {', '.join(p.name for p in written)}")
    return 0


class _Page:
    """The view, and the token proxy in front of it when the page needs a token."""

    def __init__(self, source: GcsClient | ReplaySource, args: argparse.Namespace) -> None:
        from gcs.view import GcsView, warn_if_public

        token: str | None = args.token_value
        warning = warn_if_public(args.host, token is not None)
        if warning:
            print(warning, file=sys.stderr)
        where = f"{args.host}:{args.port}"
        try:
            if token is None:
                self.view: GcsView = GcsView(source, host=args.host, port=args.port)
                self.proxy: TokenProxy | None = None
                return
            # viser itself stays on loopback; only the proxy faces the network. Its
            # start-up banner would advertise the internal, token-less address: hidden.
            # Guarded: a request that did not come through the proxy is refused there too.
            secret = secrets.token_urlsafe(32)
            with contextlib.redirect_stdout(io.StringIO()), guarded_upstream(secret):
                self.view = GcsView(source, host="127.0.0.1", port=0)
        except OSError as exc:
            raise CliError(f"cannot serve on {where}: {exc.strerror or exc}") from None
        self.proxy = TokenProxy(
            token, self.view.port, host=args.host, port=args.port, upstream_secret=secret
        )
        try:
            self.proxy.start()
        except OSError as exc:
            self.view.close()
            raise CliError(f"cannot serve on {where}: {exc.strerror or exc}") from None

    @property
    def url(self) -> str:
        return self.view.url if self.proxy is None else self.proxy.url(with_token=True)

    def start(self) -> None:
        self.view.start()

    def close(self) -> None:
        if self.proxy is not None:
            self.proxy.close()
        self.view.close()


def _replay(args: argparse.Namespace) -> int:
    from gcs.logtools import load_tlog
    from gcs.replay import ReplaySource

    log = load_tlog(args.file)
    ghost = load_tlog(args.ghost) if args.ghost is not None else None
    for lg in (log, ghost):
        if lg is not None and lg.corruption_text != "clean":
            print(f"gcs: {lg.path}: {lg.corruption_text}", file=sys.stderr)
    source = ReplaySource(log, ghost=ghost)
    view = _Page(source, args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    view.start()
    print(
        f"gcs: replay of {args.file} ({log.duration_s:.1f} s, {len(log.messages)} records) "
        f"on {view.url}; Ctrl-C to quit",
        flush=True,
    )
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.wait(0.2):
            if deadline is not None and time.monotonic() >= deadline:
                break
    except KeyboardInterrupt:
        pass
    finally:
        view.close()
    return 0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# PX4 SITL's ports for instance 0: GCS 14550, API 14540, and the vehicle's own 18570/14580.
_PX4_PORTS = (14550, 14540, 18570, 14580)


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _demo_ports() -> tuple[int, list[int]]:
    """PX4's ports when all are free, so a MAVSDK script on udpin://0.0.0.0:14540 can join
    the demo; otherwise free ports (another vehicle or ground station holds them)."""
    if all(_udp_port_free(p) for p in _PX4_PORTS):
        return _PX4_PORTS[0], list(_PX4_PORTS[1:])
    return 0, [_free_udp_port() for _ in range(3)]


def _start_vehicle(
    gcs_port: int, speed: float, seed: int, ports: list[int], signing_key: Path | None = None
) -> subprocess.Popen[bytes]:
    cmd = [
        sys.executable, "-m", "sitl.cli", "run", "--speed", str(speed), "--seed", str(seed),
        "--gcs-port", str(gcs_port), "--api-port", str(ports[0]),
        "--listen-port", str(ports[1]), "--api-listen-port", str(ports[2]),
    ]  # fmt: skip
    if signing_key is not None:
        cmd += ["--signing-key", str(signing_key)]
    # Own process group: the terminal's Ctrl-C reaches us only, and we stop the child.
    return subprocess.Popen(cmd, start_new_session=True)


def _stop_vehicle(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5.0)


def _start_param_meta_fetch(
    command: Sequence[str] = (sys.executable, *PARAM_META_COMMAND),
) -> subprocess.Popen[str]:
    """Ask the vehicle's code for its parameters.json, beside the vehicle starting up."""
    return subprocess.Popen(
        list(command),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )


def _finish_param_meta_fetch(
    proc: subprocess.Popen[str], timeout_s: float = PARAM_META_TIMEOUT_S
) -> ParamMetadata | None:
    """The metadata, or None and a one-line notice: the editor then works without it."""
    what = " ".join(["python", *map(str, proc.args[1:])])  # type: ignore[index]
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate(timeout=5.0)
        problem = f"no answer within {timeout_s:g} s"
    else:
        if proc.returncode == 0:
            try:
                return ParamMetadata.from_json(out, what)
            except ParamMetaError as exc:
                problem = str(exc)
        else:
            last = (err.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
            problem = last
    print(
        f"gcs: notice: no parameter metadata ({what}: {problem}); "
        "the parameter editor shows names and values only",
        file=sys.stderr,
        flush=True,
    )
    return None


def open_gamepad(spec: str) -> Gamepad:
    """``pygame``, ``pygame:1`` or ``evdev:/dev/input/event3``; a bad spec, a missing
    backend or no device is one CliError line."""
    kind, _, where = spec.partition(":")
    try:
        if kind == "pygame":
            if where and not where.isdigit():
                raise CliError(f"--gamepad pygame:INDEX needs a joystick number, got {where!r}")
            return Gamepad(PygameBackend(int(where or 0)))
        if kind == "evdev":
            if not where:
                raise CliError("--gamepad evdev:PATH needs a device, e.g. evdev:/dev/input/event3")
            return Gamepad(EvdevBackend(where))
    except GamepadError as exc:
        raise CliError(str(exc)) from None
    raise CliError(f"--gamepad: use pygame[:INDEX] or evdev:PATH, not {spec!r}")


def _serve(
    args: argparse.Namespace,
    link: UdpLink,
    vehicle: subprocess.Popen[bytes] | None,
    param_meta: ParamMetadata | None = None,
) -> int:
    from gcs.client import GcsClient
    from gcs.tlog import ConnectionLog

    log = None if args.no_log else ConnectionLog(args.logs, time.time)
    client = GcsClient(link, log=log, param_meta=param_meta, stream_truth=True)
    try:
        if getattr(args, "gamepad", None):
            client.attach_gamepad(open_gamepad(args.gamepad))
        view = _Page(client, args)
    except CliError:
        client.close()
        raise
    stop = threading.Event()
    # Handled explicitly: a shell that starts us in the background ignores SIGINT,
    # and Ctrl-C must still stop the page, the link and the demo's vehicle.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    client.start()
    view.start()
    signed = "signed" if link.signing is not None else "unsigned"
    print(
        f"gcs: {view.url}  (vehicle link {link.description}, {signed}; Ctrl-C to quit)",
        flush=True,
    )
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.wait(0.2):
            if deadline is not None and time.monotonic() >= deadline:
                break
            if vehicle is not None and vehicle.poll() is not None:
                print(f"gcs: the vehicle exited with code {vehicle.returncode}", file=sys.stderr)
                break
    except KeyboardInterrupt:
        pass
    finally:
        view.close()
        client.close()
        if vehicle is not None:
            _stop_vehicle(vehicle)
        if log is not None and log.path is not None:
            print(f"gcs: telemetry log {log.path}", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "log":
            return _log_command(args)
        # Both checked before anything starts: a bad key or token is one line, exit 2.
        args.token_value = resolve_token(args.token, args.token_file)
        if args.command == "replay":
            return _replay(args)
        signing = None if args.signing_key is None else GcsSigning.from_file(args.signing_key)
        meta = None if args.param_meta is None else ParamMetadata.load(args.param_meta)
        if args.command == "demo":
            gcs_port, vehicle_ports = _demo_ports()
            link = UdpLink(parse_endpoint(f"udpin://127.0.0.1:{gcs_port}"), signing=signing)
            fetch = _start_param_meta_fetch() if meta is None else None
            vehicle = _start_vehicle(
                link.local_port, args.speed, args.seed, vehicle_ports, args.signing_key
            )
            if gcs_port:
                print(
                    f"gcs: PX4 SITL ports; MAVSDK scripts can connect to "
                    f"udpin://0.0.0.0:{vehicle_ports[0]}",
                    flush=True,
                )
            try:
                if fetch is not None:
                    meta = _finish_param_meta_fetch(fetch)
                return _serve(args, link, vehicle, meta)
            finally:
                if fetch is not None and fetch.poll() is None:
                    fetch.kill()
                    fetch.wait(timeout=5.0)
                _stop_vehicle(vehicle)
        if args.fleet and args.token_value is None and signing is None:
            from gcs.view.fleet import serve_fleet  # the multi-vehicle page (docs/swarm.md)

            logs = None if args.no_log else args.logs
            return serve_fleet(args.connect, args.host, args.port, args.duration, logs)
        if args.fleet:
            raise CliError("--fleet takes neither a token nor a signing key yet")
        link = UdpLink(parse_endpoint(args.connect), signing=signing)
        return _serve(args, link, None, meta)
    except (CliError, LinkError, LogError, ParamMetaError, SigningKeyError, TokenError) as exc:
        print(f"gcs: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
