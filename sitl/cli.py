"""``sitl`` command line: headless scenarios now, the MAVLink vehicle (``sitl run``)."""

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
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario-specific option (repeatable)",
    )
    return parser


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
    cfg = ScenarioConfig(
        duration_s=args.duration if args.duration is not None else scenario.default_duration_s,
        seed=args.seed,
        options=_parse_options(args.option),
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command == "scenario":
            return _cmd_scenario(args)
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
