"""Loading a user's input files - TOML, JSON and load-profile CSV - bounded and with one-line errors.

    data = load_toml("mine.toml", "--params mine.toml")       # dict, or ConfigError "--params mine.toml: ..."
    data = load_json("faults.json", "--faults faults.json", error=FaultSpecError)
    prof = load_profile("mine.csv")                           # a user's load profile, bounded and checked
    line = key_line("mine.toml", "battery", "n_paralel")      # 7: where an error about that key points

Bounds, checked before anything is parsed: the file must be a regular file (a FIFO would hang, /dev/zero
fill the memory), at most `max_bytes` long (default 16 MiB) and UTF-8 text; after parsing, no deeper than
`max_depth` (default 32) tables or lists, and no string longer than `max_string` characters (default
65,536; a TOML line that long is refused before parsing). A syntax error names the line and column (tomllib's and json's own words). Every error is the
class given as `error` (a ValueError subclass, ConfigError by default), its message starting with `where`.
"""
from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

from rt.base.check import ConfigError, shown

MAX_BYTES = 16 * 1024 * 1024
MAX_DEPTH = 32
MAX_STRING = 65536


def regular_file(path, where: str, error: type[ValueError] = ConfigError) -> os.stat_result:
    """The stat of `path` if it is a regular file; `error` naming `where` and what it is if not (missing, a
    directory, a FIFO, device or socket - which an input would block on or read without end)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise error(f"{where}: cannot read it ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file (a FIFO, device or socket)"
        raise error(f"{where}: {kind}; give a file")
    return st


def read_text(path, where: str, *, max_bytes: int = MAX_BYTES, error: type[ValueError] = ConfigError) -> str:
    """The UTF-8 text of the regular file `path`, at most `max_bytes` long; `error` naming `where` if not."""
    p = Path(path)
    st = regular_file(p, where, error)
    if st.st_size > max_bytes:
        raise error(f"{where}: {st.st_size:,} bytes, more than the {max_bytes:,} an input file may have")
    try:
        with open(p, "rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{where}: cannot read it ({exc.strerror or exc})") from None
    if len(raw) > max_bytes:
        raise error(f"{where}: more than the {max_bytes:,} bytes an input file may have")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise error(f"{where}: not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line})") from None


def check_shape(data, where: str, *, max_depth: int = MAX_DEPTH, max_string: int = MAX_STRING,
                error: type[ValueError] = ConfigError) -> None:
    """`error` if `data` nests deeper than `max_depth` or holds a string longer than `max_string`."""
    stack = [(data, 1, "")]
    while stack:
        node, depth, key = stack.pop()
        if isinstance(node, str):
            if len(node) > max_string:
                raise error(f"{where}: {key or 'a value'} is a string of {len(node):,} characters "
                            f"(at most {max_string:,}): {shown(node)}")
            continue
        if not isinstance(node, (dict, list)):
            continue
        if depth > max_depth:
            raise error(f"{where}: nested deeper than {max_depth} tables or lists (at {key or 'the top'})")
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in items:
            stack.append((v, depth + 1, f"{key}.{k}" if key else str(k)))


def load_toml(path, where: str, error: type[ValueError] = ConfigError, **bounds) -> dict:
    """The TOML file `path` as a dict, bounded (module docstring); `error` (one line starting with `where`)."""
    import tomllib
    text = read_text(path, where, error=error, **{k: v for k, v in bounds.items() if k == "max_bytes"})
    longest = bounds.get("max_string", MAX_STRING) + 1024          # a line holds a key and a string
    for i, line in enumerate(text.splitlines(), 1):
        if len(line) > longest:
            raise error(f"{where}: line {i} is {len(line):,} characters long (a value is at most "
                        f"{longest - 1024:,}): {shown(line)}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{where}: not valid TOML syntax ({exc})") from None
    except RecursionError:
        raise error(f"{where}: nested too deeply to read") from None
    check_shape(data, where, error=error, **{k: v for k, v in bounds.items() if k != "max_bytes"})
    return data


def load_json(path, where: str, error: type[ValueError] = ConfigError, **bounds):
    """The JSON file `path`, bounded (module docstring); `error` (one line starting with `where`)."""
    text = read_text(path, where, error=error, **{k: v for k, v in bounds.items() if k == "max_bytes"})
    return parse_json(text, where, error=error, **{k: v for k, v in bounds.items() if k != "max_bytes"})


def parse_json(text: str | bytes, where: str, error: type[ValueError] = ConfigError, *,
               max_depth: int = MAX_DEPTH, max_string: int = MAX_STRING, constants: bool = False):
    """JSON text parsed with the same bounds (a control request, a record's line); `error` naming `where`.
    The nesting is counted before parsing, so a 200,000-deep document costs no recursion. `constants`:
    NaN and Infinity are taken (the bench's own records, where a metric may be infinite); else refused."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise error(f"{where}: not UTF-8 text") from None
    depth = deepest = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > max_depth:
                raise error(f"{where}: nested deeper than {max_depth} objects or arrays")
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    try:
        data = json.loads(text, **({} if constants else {"parse_constant": _no_constant}))
    except (json.JSONDecodeError, ValueError) as exc:
        raise error(f"{where}: not valid JSON syntax ({shown(str(exc), 120)})") from None
    check_shape(data, where, max_depth=max_depth, max_string=max_string, error=error)
    return data


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def load_profile(spec, where: str = "--profile"):
    """The load profile `spec` names: a profile of plant/profiles by name, or a user's CSV file read
    bounded (`read_text`: a regular file, at most 16 MiB, UTF-8) and parsed by plant/profiles, every
    value checked against its column's range; ConfigError (one line starting with `where`) if not."""
    from plant.profiles import ProfileError, load_profile as packaged, parse_csv
    p = Path(str(spec))
    try:
        if p.suffix.lower() != ".csv":
            return packaged(str(spec))
        return parse_csv(read_text(p, f"{where} {shown(str(spec), 80)}"), p.name, p.stem, p)
    except ProfileError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def check_profile(profile, option: str = "--profile") -> None:
    """ConfigError unless `profile` names a load profile that loads (`load_profile`)."""
    load_profile(profile, option)


def key_line(path, section: str | None, key: str) -> int | None:
    """The line number of `key` in `[section]` (None: the top level) of the TOML file `path`, or None if it
    cannot be found (for errors that point at an entry)."""
    try:
        lines = Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return None
    in_section = section is None
    head = re.compile(r"^\s*\[+\s*([^\]]+?)\s*\]+")
    entry = re.compile(r"^\s*[\"']?" + re.escape(key) + r"[\"']?\s*=")
    for i, line in enumerate(lines, 1):
        m = head.match(line)
        if m:
            in_section = section is not None and m.group(1).strip().strip("\"'") == section
            continue
        if in_section and entry.match(line):
            return i
    return None
