"""The checks of what a user gives the bench - option values, entries of input files, control requests -
and their one-line errors. Every room checks its input with these, so a bad value reads the same wherever
it was given:

    check_number(1.5, "--soc0", 0.0, 1.0, lo_open=True)   # ConfigError: --soc0 1.5: must be <= 1
    check_choice("lockstp", "--mode", ("lockstep", "realtime"))
                                                 # ConfigError: --mode 'lockstp': choose from lockstep,
                                                 #   realtime - did you mean 'lockstep'?
    unknown("key", "profle", ("profile", "until"))  # "unknown key 'profle' - did you mean 'profile'?; known: ..."
    suggest("profle", ("profile", "until"))      # " - did you mean 'profile'?" (the one did-you-mean)
    assignments(["Drv1SpeedRef=900"], "SIGNAL=NUMBER")   # {"Drv1SpeedRef": 900}
    shown("x" * 10**7)                           # a value as an error line shows it: cut to 40 characters

Each check takes `error=`, the exception class to raise (a ValueError subclass: ConfigError by default;
FaultSpecError, LiveParamError, FmuError, ... for the rooms that have their own), so the caller's
`except` stays what it was. The checks of whole things (a record directory, a parameter set) are here too.
Loading the files themselves, a load profile included (`check_profile`): rt/base/files.py.
"""
from __future__ import annotations

import difflib
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


class ConfigError(ValueError):
    """A bad configuration value; its message is one line naming the option, key or field."""


SHOWN_MAX = 40          # characters of a value an error line shows


def shown(value, limit: int = SHOWN_MAX) -> str:
    """`repr(value)` cut to `limit` characters (a 10 MB value must not make a 10 MB error line)."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):      # a 200,000-deep list; an int of 10^5000 digits
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def suggest(name, known: Iterable[str], cutoff: float = 0.6) -> str:
    """" - did you mean 'x'?" for the known name nearest to `name`, or "" if none is near."""
    near = difflib.get_close_matches(str(name)[:200], list(known), n=1, cutoff=cutoff)
    return f" - did you mean {near[0]!r}?" if near else ""


def unknown(what: str, name, known: Iterable[str], *, listing: bool = True, cutoff: float = 0.6) -> str:
    """The line for an unknown `what` (key, section, signal, ...): the nearest known one, or with
    `listing` (and no near one) all of them."""
    known = list(known)
    hint = suggest(name, known, cutoff)
    text = f"unknown {what} {shown(name)}{hint}"
    return text + (f"; known: {', '.join(map(str, known))}" if listing and known and not hint else "")


def is_number(v) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v)


def _finite(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:                     # an int beyond the float range (10^400)
        return False


def check_number(value, option: str, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False, hi_open: bool = False, unit: str = "", integer: bool = False,
                 error: type[ValueError] = ConfigError):
    """`value` unless it is not a finite number within [lo, hi] (`lo_open`/`hi_open`: bound excluded;
    `integer`: a whole number); then `error` naming `option`. None (not given) passes."""
    if value is None:
        return None
    u = f" {unit}" if unit else ""
    if not is_number(value):
        raise error(f"{option} {shown(value)}: give a finite number")
    if integer and not float(value).is_integer():
        raise error(f"{option} {value:g}: give a whole number")
    if lo is not None and (value <= lo if lo_open else value < lo):
        hi_text = f" and {'<' if hi_open else '<='} {hi:g}{u}" if hi is not None else ""
        raise error(f"{option} {value:g}{u}: must be {'>' if lo_open else '>='} {lo:g}{u}{hi_text}")
    if hi is not None and (value >= hi if hi_open else value > hi):
        raise error(f"{option} {value:g}{u}: must be {'<' if hi_open else '<='} {hi:g}{u}")
    return value


def check_choice(value, option: str, choices: Iterable, *, error: type[ValueError] = ConfigError):
    """`value` unless it is not one of `choices`; then `error` naming `option`, the choices and the nearest."""
    choices = tuple(choices)
    if value in choices:
        return value
    raise error(f"{option} {shown(value)}: choose from {', '.join(map(str, choices))}"
                f"{suggest(value, map(str, choices))}")


def check_keys(given: Iterable[str], known: Iterable[str], where: str, what: str = "key", *,
               error: type[ValueError] = ConfigError) -> None:
    """`error` ("where: unknown key ...") for the first of `given` not in `known`."""
    known = list(known)
    for k in given:
        if k not in known:
            raise error(f"{where}: {unknown(what, k, known)}")


def assignments(items: Iterable[str], form: str) -> dict | str:
    """{NAME: number} from NAME=NUMBER items (whole numbers as int), or why not (one line naming `form`,
    e.g. "SIGNAL=NUMBER, e.g. Drv1SpeedRef=900")."""
    out = {}
    for item in items:
        name, eq, text = item.partition("=")
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not eq or not name or not math.isfinite(v):
            return f"{shown(item)}: expected {form}"
        out[name] = int(v) if v.is_integer() else v
    return out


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
        raise ConfigError(f"{option} {shown(str(path))}: cannot write there ({exc.strerror or exc})") from None
