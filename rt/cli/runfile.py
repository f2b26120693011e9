"""`--config FILE.toml`: a command's options kept in a file (a bench setup in the user's repository).

Each key is an option's long name without the dashes (`ack-timeout` or `ack_timeout`), each value what
the option takes: a string or number, `true` for a flag (`restart = true`; a `--no-X` flag also as
`X = false`), a list for an option taking several values (`external = ["DRV1_CTRL"]`). Relative paths
(`params`, `faults`, `record`, a profile CSV, the files of `fmu = ["NODE=FILE.fmu"]`) are relative to the file. Options on the command line come
after the file's and win. Unknown keys, wrong types and unreadable files are refused with one line naming
the file and the key (exit status 2, rt/cli/__init__.py).

    profile = "LP2"
    params = "overlays/two_strings.toml"
    external = ["DRV1_CTRL"]
    faults = "faults/drive_trip.toml"
    record = "runs/lp2-ecu"
    soc0 = 0.9
"""
from __future__ import annotations

import argparse
from pathlib import Path

from rt.base.check import ConfigError, shown, unknown

from rt.base.files import load_toml

PATH_KEYS = frozenset({"params", "faults", "record"})
NODE_PATH_KEYS = frozenset({"fmu", "fmu-map"})
PROFILE_SUFFIXES = (".csv", ".toml", ".json")


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    out = {}
    for a in parser._actions:                                  # noqa: SLF001 - argparse has no public walk
        for o in a.option_strings:
            if o.startswith("--") and o not in ("--help", "--config"):
                out[o[2:]] = a
    return out


def _path(value: str, base: Path) -> str:
    p = Path(value).expanduser()
    return str(p if p.is_absolute() else base / p)


def _tokens(key: str, value, opts: dict[str, argparse.Action], base: Path, where: str) -> list[str]:
    name = key.replace("_", "-")
    if name not in opts and isinstance(value, bool) and f"no-{name}" in opts:
        if value:
            return []                                          # `telemetry = true`: the default
        name, value = f"no-{name}", True
    a = opts.get(name)
    if a is None:
        raise ConfigError(f"{where}: {unknown('key', key, sorted(opts))}")
    flag = f"--{name}"
    if a.nargs == 0:                                           # store_true / store_false / store_const
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key} is a flag: give true or false, not {shown(value)}")
        return [flag] if value else []
    many = a.nargs in ("*", "+") or isinstance(a.nargs, int) and a.nargs > 1
    values = value if isinstance(value, list) else [value]
    if isinstance(value, list) and not many:
        raise ConfigError(f"{where}: {key} takes one value, not a list")
    if any(isinstance(v, (dict, list, bool)) for v in values):
        raise ConfigError(f"{where}: {key} = {shown(value)}: give a string or a number")
    strs = [str(v) for v in values]
    if name in PATH_KEYS or (name == "profile" and strs[0].lower().endswith(PROFILE_SUFFIXES)):
        strs = [_path(v, base) for v in strs]
    elif name in NODE_PATH_KEYS:                              # NODE=FILE: the file relative to the config
        strs = [f"{n}={_path(p, base)}" if eq else n for n, eq, p in (v.partition("=") for v in strs)]
    return [flag, *strs] if many else [flag, strs[0]]


def file_argv(path: str, parser: argparse.ArgumentParser) -> list[str]:
    """The options of the TOML file `path` as command-line tokens for `parser` (a command's parser)."""
    where = f"--config {path}"
    data = load_toml(path, where)
    opts = _options(parser)
    base = Path(path).resolve().parent
    out: list[str] = []
    for key, value in data.items():
        out += _tokens(key, value, opts, base, where)
    return out


def without_config(argv: list[str]) -> list[str]:
    """argv with its `--config FILE` / `--config=FILE` removed."""
    out, skip = [], False
    for tok in argv:
        if skip:
            skip = False
        elif tok == "--config":
            skip = True
        elif not tok.startswith("--config="):
            out.append(tok)
    return out
