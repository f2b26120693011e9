"""The `beips` console entry point.

Each subcommand lives in its own module of this package exposing:
    HELP: str                      one-line description shown in `beips --help`
    add_arguments(parser) -> None  declares its options
    run(args) -> int               does the work, returns the exit status
Heavy imports belong inside `run`, so `beips --help` stays fast. A process' options live next to its
configuration object (rt/config/processes.py: PlantNodeConfig, CtrlConfig, RunConfig);
the ConfigError its validation raises is printed here as `beips COMMAND: message`, exit status 2.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from rt.base.check import ConfigError, check_number

# name -> module; order is the order shown in --help
COMMANDS = {
    "run": "rt.cli.run",
    "sim": "rt.cli.sim",
    "validate": "rt.cli.validate",
    "plant": "rt.cli.plant",
    "ctrl": "rt.cli.ctrl",
    "telemetry": "rt.cli.telemetry",
    "gateway": "rt.cli.gateway",
    "router": "rt.cli.router",
    "fault": "rt.cli.fault",
    "helm": "rt.cli.helm",
    "param": "rt.cli.param",
    "dbc": "rt.cli.dbc",
    "export": "rt.cli.export",
    "fmu": "rt.cli.fmu",
    "replay": "rt.cli.replay",
    "sweep": "rt.cli.sweep",
    "calibrate": "rt.cli.calibrate",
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
        mod = importlib.import_module(modname)     # a command that cannot load fails loudly
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


NEGATIVE_OK = frozenset({"--value"})        # `beips fault inject --value`: a signal value, of either sign


def _numeric_actions(parser: argparse.ArgumentParser, args) -> list[argparse.Action]:
    """The int/float options of the (sub)command `args` chose, nested subcommands included."""
    out = []
    for a in parser._actions:                               # noqa: SLF001 - argparse has no public walk
        if isinstance(a, argparse._SubParsersAction):       # noqa: SLF001
            chosen = getattr(args, a.dest, None)
            if chosen in a.choices:
                out += _numeric_actions(a.choices[chosen], args)
        elif a.option_strings and a.type in (int, float) and not a.choices:
            out.append(a)
    return out


def check_numbers(parser: argparse.ArgumentParser, args) -> None:
    """Every command: a number option is finite and, but for NEGATIVE_OK, not negative (ConfigError, by
    rt/base/check.py check_number). The commands check their own ranges beyond that."""
    for a in _numeric_actions(parser, args):
        v = getattr(args, a.dest, None)
        if v is None or v == a.default:
            continue
        flag = a.option_strings[-1]
        check_number(v, flag, None if flag in NEGATIVE_OK else 0.0)


def _logging() -> None:
    """Diagnostics (the `logging` of every module) go to stderr as `name: message`; results are printed."""
    import logging
    root = logging.getLogger()
    if not root.handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(name)s: %(message)s"))
        root.addHandler(h)
        root.setLevel(logging.WARNING)               # other libraries: warnings only
        for name in ("plant", "rt"):                 # the bench's own progress lines too
            logging.getLogger(name).setLevel(logging.INFO)


def _with_config_file(parser: argparse.ArgumentParser, argv: list[str], args) -> argparse.Namespace:
    """Parse again with the options of `--config FILE` (rt/cli/runfile.py) before those of the command line."""
    from rt.cli import runfile
    command = parser._subparsers._group_actions[0].choices[args.command]   # noqa: SLF001
    i = argv.index(args.command)
    from_file, given = runfile.file_argv(args.config, command), runfile.without_config(argv[i + 1:])
    again = parser.parse_args([*argv[:i + 1], *from_file, *given])
    again.config = args.config
    given_opts = {t.split("=", 1)[0] for t in given if t.startswith("--")}
    again._from_config = {t for t in from_file if t.startswith("--") and t not in given_opts}
    return again


NEVER_MDF4 = frozenset({"ctrl", "telemetry", "gateway", "router", "fault", "helm", "param", "dbc", "fmu"})
MDF4_IF_ASKED = frozenset({"plant", "run"})      # only with `mf4` in --formats (on the line or in --config)


def _without_mdf4(argv: list[str]) -> None:
    """A process that never writes MDF4 does not load asammdf (python-can imports it with `can`, about half
    a second of every process' start): the bench's controller, telemetry and control-plane processes, `beips
    --help`, and a plant or run whose --formats do not name mf4. Lets `import asammdf` fail inside this
    process only; MF4 logs are then refused by name (rt/bus/recorder.py check_formats)."""
    command = next((a for a in argv if not a.startswith("-")), None)
    lean = command in NEVER_MDF4 or command is None or (
        command in MDF4_IF_ASKED and "--config" not in argv and not any("mf4" in a for a in argv))
    if lean and "asammdf" not in sys.modules:
        sys.modules["asammdf"] = None            # type: ignore[assignment] - the documented import block


def main(argv: list[str] | None = None) -> int:
    from rt.timing.realtime import SINGLE_THREAD_MATH
    for k, v in SINGLE_THREAD_MATH.items():       # before numpy is first imported
        os.environ.setdefault(k, v)
    if argv is None:                              # a process of its own (not a call from a test or a tool)
        argv = sys.argv[1:]
        _without_mdf4(argv)
    argv = list(argv)
    _logging()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        if getattr(args, "_options_file", False) and args.config:     # commands whose --config holds options
            args = _with_config_file(parser, argv, args)
        check_numbers(parser, args)
        return int(args._run(args) or 0)
    except ConfigError as exc:
        opt = str(exc).split(" ", 1)[0].rstrip(":")
        where = f" (set in --config {args.config})" if opt in getattr(args, "_from_config", ()) else ""
        print(f"beips {args.command}: {exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        from rt.base.storage import STORAGE_ERRNOS, StorageError
        if exc.errno not in STORAGE_ERRNOS:
            raise
        return _storage_failed(args.command, StorageError.of(exc.filename or "a file it writes", exc))


def _storage_failed(command: str, exc) -> int:
    """A command whose output could not be written (a full disk, a file-size limit): one line where it can
    still be said, no traceback, and the standard streams quietened so that the interpreter's exit does not
    fail on them again. Exit status rt.base.storage.EXIT_STORAGE."""
    import os

    from rt.base.storage import EXIT_STORAGE
    try:
        print(f"beips {command}: storage error: {exc}", file=sys.stderr, flush=True)
    except OSError:
        pass
    for name in ("stdout", "stderr"):
        try:
            getattr(sys, name).flush()
        except (OSError, ValueError):
            setattr(sys, name, open(os.devnull, "w"))  # noqa: SIM115 - lives until the process ends
    return EXIT_STORAGE


if __name__ == "__main__":
    sys.exit(main())
