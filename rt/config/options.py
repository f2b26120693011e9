"""Option tables: the one-to-one part of a process configuration and its command line, read both ways.

A process configuration (rt/config/processes.py) declares the options that map one to one onto a field
once, as (field, option) pairs - the parsed name is the option's (`--ack-timeout` -> args.ack_timeout) -
and flags as (field, option, value of the field when the flag is given):

    cfg = Config(**fields_from_args(args, OPTIONS, FLAGS))         # parsed options -> fields
    argv = options_argv(cfg, OPTIONS, FLAGS, command_parser(add))  # fields -> the argv that gives them
    check_choices(cfg, OPTIONS, command_parser(add))               # a field outside its option's choices
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
from typing import Iterable

from rt.base.check import check_choice

Options = tuple[tuple[str, str], ...]                 # (field, --option)
Flags = tuple[tuple[str, str, bool], ...]             # (field, --flag, field value when given)


def dest(option: str) -> str:
    """The attribute argparse stores an option under: --ack-timeout -> ack_timeout."""
    return option.lstrip("-").replace("-", "_")


@functools.cache
def command_parser(add_arguments) -> argparse.ArgumentParser:
    """A parser holding only the options `add_arguments` declares (their defaults and choices)."""
    p = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    add_arguments(p)
    return p


def fields_from_args(args, options: Options, flags: Flags) -> dict:
    """The field values of parsed options (the one to one part of a from_args)."""
    out = {f: getattr(args, dest(o)) for f, o in options}
    out.update({f: (on if getattr(args, dest(o)) else not on) for f, o, on in flags})
    return out


def options_argv(cfg, options: Options, flags: Flags, parser: argparse.ArgumentParser) -> list[str]:
    """argv of the one to one options: each option whose field differs from the option's default (None
    is never given), each flag whose field has its flagged value."""
    out: list[str] = []
    for f, o in options:
        v = getattr(cfg, f)
        if v is not None and v != parser.get_default(dest(o)):
            out += [o, str(v)]
    out += [o for f, o, on in flags if getattr(cfg, f) == on]
    return out


def check_choices(cfg, options: Options, parser: argparse.ArgumentParser) -> None:
    """ConfigError for a field outside the choices its option declares."""
    by_dest = {a.dest: a for a in parser._actions}   # noqa: SLF001 - argparse has no public accessor
    for f, o in options:
        a = by_dest.get(dest(o))
        v = getattr(cfg, f)
        if a is not None and a.choices is not None and v is not None:
            check_choice(v, o, a.choices)


def without_option(cfg, fields: Iterable[str]) -> list[str]:
    """The fields among `fields` whose values differ from the dataclass defaults (no option carries them)."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    return [f for f in fields if getattr(cfg, f) != defaults[f]]


def add_priority_argument(parser, note: str, default: int | None = 0) -> None:
    """The `--rt-priority N` option every process command shares; `note` says who else gets that priority."""
    parser.add_argument("--rt-priority", type=int, default=default, metavar="N",
                        help="run every thread of the process (Zenoh's too) at SCHED_FIFO priority N, 1..99, "
                             "when permitted - root or CAP_SYS_NICE; otherwise reported and ignored. " + note)
