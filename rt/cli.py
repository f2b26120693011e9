"""The `beips` console entry point.

Each subcommand lives in its own module under `rt/commands/` exposing:
    HELP: str                      one-line description shown in `beips --help`
    add_arguments(parser) -> None  declares its options
    run(args) -> int               does the work, returns the exit status
Heavy imports belong inside `run`, so `beips --help` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> module; order is the order shown in --help
COMMANDS = {
    "run": "rt.commands.run",
    "sim": "rt.commands.sim",
    "plant": "rt.commands.plant",
    "ctrl": "rt.commands.ctrl",
    "helm": "rt.commands.helm",
    "telemetry": "rt.commands.telemetry",
    "gateway": "rt.commands.gateway",
    "fault": "rt.commands.fault",
    "dbc": "rt.commands.dbc",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="beips",
        description=(
            "HIL/SIL testbench for the battery-electric integrated power system (BEIPS) of the "
            "M.V. Klitsa ferry. Buses are given as URLs: socketcan:vcan0, virtual:NAME, "
            "zenoh:CHANNEL[?connect=tcp/127.0.0.1:7447&listen=...], or "
            "<python-can interface>:<channel>[@bitrate] (e.g. pcan:PCAN_USBBUS1@500000)."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:
                continue  # subcommand not built yet
            raise
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
