"""The parameter set a command's `--params` names: a vessel of plant/params by name, a full vessel file, or
an overlay file on the Klitsa set - only the values it changes, each checked against the set it changes.

    p = resolve(None)                 # the Klitsa set (plant/params/klitsa.toml)
    p = resolve("mine.toml")          # an overlay on it (or, with a [meta] name, a vessel of its own)
    p.changes                         # {"battery.np": {"value": 24, "base": 19, "source": "..."}}

An overlay has the base file's sections and keys, each either an inline table `{ value = ..., source =
"..." }` or a bare value (its source is then the overlay file). Refused with one line naming the file,
the line, the section and the key (plant.params.ParameterError): an unknown section or key (with the
nearest known one), a value of another kind than the base value, not finite, not > 0 where the base is a
positive magnitude, not a whole number where the base is one, a string parameter outside its choices.
The parameter sets themselves - values, units, sources - are plant/params' business.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

from plant.params import ParameterError, ParameterSet, load, value_range
from rt.base.check import ConfigError, is_number, shown, suggest
from rt.base.files import key_line, load_toml


def _choices() -> dict[str, tuple[str, ...]]:
    """The string parameters with a fixed set of values: dotted key -> its values."""
    from plant.thruster import LOW_J_SOURCES
    return {"thruster.low_j_source": LOW_J_SOURCES}


def check_value(where: str, base, value, choices: tuple[str, ...] | None = None, key: str | None = None) -> None:
    """ParameterError (one line starting with `where`) unless `value` can replace the base value `base`
    of parameter `key` (dotted): of the same kind, and every number finite and within the key's range
    (plant/params/ranges.toml, `value_range`; without a key only > 0 where the base is positive)."""
    if isinstance(base, bool) or isinstance(value, bool):
        if type(base) is not type(value):
            raise ParameterError(f"{where}: {shown(value)} must be true or false like the base value")
        return
    if isinstance(base, (int, float)):
        if not is_number(value):
            raise ParameterError(f"{where}: {shown(value)} is not a finite number")
        if isinstance(base, int) and not float(value).is_integer():
            raise ParameterError(f"{where}: {shown(value)} must be a whole number like the base value {base!r}")
        _check_range(where, base, [value], key)
        return
    if isinstance(base, list):
        pairs = list(zip(_numbers(value), _numbers(base)))
        if _shape(value) != _shape(base) or not all(is_number(v) or _gap(v, b) for v, b in pairs):
            raise ParameterError(f"{where}: give {_describe(base)}")
        _check_range(where, base, [v for v, b in pairs if not _gap(v, b)], key)
        return
    if type(base) is not type(value):
        raise ParameterError(f"{where}: {shown(value)} must be a {type(base).__name__} like the base value")
    if choices is not None and value not in choices:
        raise ParameterError(f"{where}: {shown(value)} unknown{suggest(value, choices)}; choose one of "
                             f"{', '.join(choices)}")


@functools.cache
def _klitsa() -> ParameterSet:
    return load("klitsa")


def reference(key: str):
    """The Klitsa value of parameter `key` (dotted), the reference the ranges of ranges.toml are around;
    None for a key the set does not have."""
    sec, _, name = key.partition(".")
    return getattr(_klitsa(), sec).get(name) if sec in _klitsa().sections() else None


def _check_range(where: str, base, values: list, key: str | None) -> None:
    ref = reference(key) if key is not None else None
    r = value_range(key, base if ref is None else ref) if key is not None else None
    if r is None:
        if _numbers(base) and all(x > 0 for x in _numbers(base)) and not all(v > 0 for v in values):
            bad = next(v for v in values if not v > 0)
            raise ParameterError(f"{where}: {shown(bad)} outside the allowed range > 0 (the base value is a "
                                 f"physical magnitude)")
        return
    for v in values:
        if not r.lo <= v <= r.hi or (r.positive and not v > 0):
            raise ParameterError(f"{where}: {shown(v)} outside the allowed range {r.text()} ({r.source})")


def _numbers(value) -> list:
    """The leaves of a (nested) list, or [value]."""
    return [x for v in value for x in _numbers(v)] if isinstance(value, list) else [value]


def _gap(v, b) -> bool:
    """A NaN where the base value has one: a gap in the data (thesis Table 5), kept."""
    return isinstance(v, float) and isinstance(b, float) and math.isnan(v) and math.isnan(b)


def _shape(value):
    return [_shape(v) for v in value] if isinstance(value, list) else None


def _describe(base: list) -> str:
    if any(isinstance(v, list) for v in base):
        return f"{len(base)} lists of finite numbers, shaped like the base value"
    return f"{len(base)} finite numbers like the base value"


def _where(path: Path, sec: str, key: str | None = None) -> str:
    line = key_line(path, sec, key) if key is not None else key_line(path, None, sec)
    at = f"{path.name}:{line}" if line else path.name
    return f"{at}: [{sec}]" + (f" {key}" if key is not None else "")


def overlay(base: ParameterSet, path: str | Path) -> ParameterSet:
    """`base` with the values of the overlay file `path` replaced (module docstring)."""
    path = Path(path)
    data = load_toml(path, str(path), ParameterError)
    data.pop("meta", None)
    changes, sources = {}, {}
    choices = _choices()
    for sec, table in data.items():
        if sec not in base.sections():
            raise ParameterError(f"{path.name}: no section [{sec}] in {base.path.name}"
                                 + suggest(sec, base.sections()).replace("'", "[", 1).replace("'", "]", 1))
        if not isinstance(table, dict):
            raise ParameterError(f"{path.name}: '{sec}' must be a [section]")
        known = getattr(base, sec).as_dict()
        for key, leaf in table.items():
            where = _where(path, sec, key)
            if key not in known:
                raise ParameterError(f"{where}: no such parameter in [{sec}]{suggest(key, known)}")
            if isinstance(leaf, dict):
                if "value" not in leaf:
                    raise ParameterError(f"{where}: an inline table needs 'value' (and 'source')")
                value, src = leaf["value"], str(leaf.get("source") or f"overlay {path.name}")
            else:
                value, src = leaf, f"overlay {path.name}"
            check_value(where, known[key], value, choices.get(f"{sec}.{key}"), f"{sec}.{key}")
            changes[f"{sec}.{key}"] = value
            sources[f"{sec}.{key}"] = src
    out = base.replace(**changes)
    for dotted, src in sources.items():
        sec, _, key = dotted.partition(".")
        getattr(out, sec).sources[key] = src
    out.overlay_path = path
    out.changes = {d: {"value": v, "base": getattr(base, d.partition(".")[0]).get(d.partition(".")[2]),
                       "source": sources[d]} for d, v in changes.items()}
    return out


def resolve(spec: str | Path | ParameterSet | None = None) -> ParameterSet:
    """The parameter set a command's `--params` names: None or a vessel name -> that set; a .toml file
    with a [meta] name -> that full set; any other .toml file -> an overlay on klitsa (`overlay`); a
    ParameterSet -> itself."""
    if isinstance(spec, ParameterSet):
        return spec
    if spec is None or (isinstance(spec, str) and not spec.endswith(".toml")):
        return load(spec or "klitsa")
    path = Path(spec)
    meta = load_toml(path, str(path), ParameterError).get("meta", {})
    if isinstance(meta, dict) and meta.get("name") and not meta.get("overlay"):
        return check_vessel(load(path))
    return overlay(load("klitsa"), path)


def check_vessel(pset: ParameterSet) -> ParameterSet:
    """`pset`, a full vessel file, unless it lacks a section or parameter of the Klitsa set, has one the
    model does not read, or a value of another kind or outside its range (ParameterError naming the
    file, the section and the key)."""
    ref, path = _klitsa(), pset.path
    missing = [s for s in ref.sections() if s not in pset.sections()]
    if missing:
        raise ParameterError(f"{path.name}: a vessel file ([meta] name) gives every parameter, but it lacks "
                             f"[{missing[0]}]{f' and {len(missing) - 1} more section(s)' if len(missing) > 1 else ''}"
                             "; to change some values of the Klitsa set, leave out [meta] name (an overlay)")
    choices = _choices()
    for sec in pset.sections():
        if sec not in ref.sections():
            raise ParameterError(f"{path.name}: no section [{sec}] in {ref.path.name}"
                                 + suggest(sec, ref.sections()).replace("'", "[", 1).replace("'", "]", 1))
        have, known = getattr(pset, sec).as_dict(), getattr(ref, sec).as_dict()
        for key in known:
            if key not in have:
                raise ParameterError(f"{_where(path, sec)}: lacks the parameter {key} (a vessel file gives every one)")
        for key, value in have.items():
            where = _where(path, sec, key)
            if key not in known:
                raise ParameterError(f"{where}: no such parameter in [{sec}]{suggest(key, known)}")
            check_value(where, known[key], value, choices.get(f"{sec}.{key}"), f"{sec}.{key}")
    return pset


def check_params(spec, option: str = "--params") -> ParameterSet:
    """The parameter set `spec` names (None: the Klitsa set), or ConfigError (one line naming `option`) if
    it does not load."""
    try:
        return resolve(spec)
    except ParameterError as exc:
        raise ConfigError(f"{option}: {exc}") from None
