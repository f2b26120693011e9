"""What the process configurations share: the error of a bad option and the mapping between an option
table and an argv.

A process configuration (rt/nodes/plant_config.py `PlantNodeConfig`, rt/nodes/ctrl_config.py `CtrlConfig`,
rt/run/launcher.py `RunConfig`) is one dataclass with, next to each other:

    add_arguments(parser)   the options of its `beips` command (help texts, defaults)
    from_args(args)         the configuration those parsed options give, validated
    validate()              every check of the values, in one place: raises ConfigError
    to_argv()               (plant, ctrl) the `beips ...` argv that reproduces it

`beips` turns a ConfigError into `beips COMMAND: message` and exit status 2 (rt/cli/__init__.py).

The options that map one to one onto a field are declared once, as (field, option) pairs - the parsed
name is the option's (`--ack-timeout` -> args.ack_timeout) - and flags as (field, option, value of the
field when the flag is given); `fields_from_args` and `options_argv` read those tables both ways.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import tempfile
from pathlib import Path
from typing import Iterable


class ConfigError(ValueError):
    """A bad configuration value; its message is one line naming the option."""


def load_toml(path, where: str, error: type[ValueError] = ConfigError) -> dict:
    """The TOML file `path` as a dict; `error` (one line starting with `where`) if it cannot be read."""
    import tomllib
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise error(f"{where}: cannot read it ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{where}: not valid TOML ({exc})") from None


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
        if a is not None and a.choices is not None and v is not None and v not in a.choices:
            raise ConfigError(f"{o} {v!r}: choose from {', '.join(map(str, a.choices))}")


def check_number(value, option: str, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False, unit: str = "") -> None:
    """ConfigError unless `value` (None: not given, fine) is a finite number within [lo, hi] ((lo, hi] with
    `lo_open`)."""
    if value is None:
        return
    u = f" {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{option} {value!r}: give a finite number")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ConfigError(f"{option} {value:g}{u}: must be {'>' if lo_open else '>='} {lo:g}{u}"
                          + (f" and <= {hi:g}{u}" if hi is not None else ""))
    if hi is not None and value > hi:
        raise ConfigError(f"{option} {value:g}{u}: must be <= {hi:g}{u}")


def check_record_dir(path, option: str = "--record") -> None:
    """ConfigError unless `path` (None: fine) is, or can be made, a directory this process can write in:
    it is created (as the run would) and a file is written and removed in it."""
    if path is None:
        return
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p, prefix=".beips-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"{option} {str(path)!r}: cannot write there ({exc.strerror or exc})") from None


def check_profile(profile, option: str = "--profile") -> None:
    """ConfigError unless `profile` names a load profile that loads (plant/profiles)."""
    from plant.profiles import ProfileError, load_profile
    try:
        load_profile(profile)
    except ProfileError as exc:
        raise ConfigError(f"{option}: {exc}") from None


def check_params(spec, option: str = "--params", *, on_can: bool = False) -> None:
    """ConfigError unless `spec` (None: the Klitsa set) names a parameter set or overlay that loads; with
    `on_can` (a bench behind the CAN database) also unless its design fits the database's frames."""
    if spec is None:
        return
    from plant.params import ParameterError, resolve
    try:
        p = resolve(spec)
    except ParameterError as exc:
        raise ConfigError(f"{option}: {exc}") from None
    if on_can:
        try:
            check_can_design(p)
        except ValueError as exc:
            raise ConfigError(f"{option}: {exc}") from None


def check_can_design(p) -> None:
    """ValueError unless the parameter set's design fits the CAN database: it carries two DC/DC converters
    (Conv_Cmd Conv1Enable/Conv2Enable, Conv1_Status, Conv2_Status)."""
    n = int(p.converter.n_converters)
    if n != 2:
        raise ValueError(f"converter.n_converters = {n}: the CAN database carries two converters (Conv_Cmd "
                         "Conv1Enable/Conv2Enable, Conv1_Status/Conv2_Status); other counts run offline "
                         "(beips sim, beips sweep)")


def without_option(cfg, fields: Iterable[str]) -> list[str]:
    """The fields among `fields` whose values differ from the dataclass defaults (no option carries them)."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    return [f for f in fields if getattr(cfg, f) != defaults[f]]
