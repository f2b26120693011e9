"""Vessel parameter sets with provenance (in the spirit of PyBaMM's parameter sets).

One TOML file per vessel, e.g. `plant/params/klitsa.toml`. Every leaf parameter is an inline table

    Ld = { value = 241.4e-6, unit = "H", source = "thesis Table 26" }

(`unit` optional, `source` mandatory: a thesis table/equation, a datasheet, or "assumption: why").
Tables may carry arrays as values. Plain scalars/arrays without provenance are rejected, naming the
file and the key, so no number enters the model without a source.

    >>> p = load("klitsa")
    >>> p.drive.Ld                  # the value
    >>> p.source("drive.Ld")        # where it comes from
    >>> q = resolve("mine.toml")    # an overlay on klitsa: only the values it changes (see `overlay`)
    >>> q.changes                   # {"battery.np": {"value": 24, "base": 19, "source": "..."}}
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

PARAM_DIR = Path(__file__).resolve().parent


class ParameterError(ValueError):
    """A parameter file is malformed; the message names the file and the key."""


class Section:
    """Attribute access to one section's values; `.sources` / `.units` hold provenance."""

    def __init__(self, name: str, values: dict[str, Any], sources: dict[str, str], units: dict[str, str]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", values)
        object.__setattr__(self, "sources", sources)
        object.__setattr__(self, "units", units)

    def __getattr__(self, key: str) -> Any:
        try:
            return self._values[key]
        except KeyError:
            raise AttributeError(f"parameter section [{self._name}] has no parameter '{key}'") from None

    def __setattr__(self, key, value):
        raise AttributeError("parameter sets are read-only; use ParameterSet.replace()")

    def __contains__(self, key: str) -> bool:
        return key in self._values

    def get(self, key: str, default: Any = None) -> Any:
        return self._values.get(key, default)

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)

    def __repr__(self) -> str:
        return f"Section({self._name!r}, {sorted(self._values)})"


class ParameterSet:
    def __init__(self, name: str, path: Path, sections: dict[str, Section], meta: dict[str, Any]):
        self.name = name
        self.path = path
        self._sections = sections
        self.meta = meta
        self.overlay_path: Path | None = None      # the overlay file applied (`overlay`), if any
        self.changes: dict[str, dict] = {}          # dotted key -> value, base value, source of each change

    def __getattr__(self, key: str) -> Section:
        if key.startswith("_"):
            raise AttributeError(key)
        try:
            return self._sections[key]
        except KeyError:
            raise AttributeError(f"{self.path.name} has no section [{key}]") from None

    def sections(self) -> list[str]:
        return list(self._sections)

    def source(self, dotted: str) -> str:
        sec, _, key = dotted.partition(".")
        return self._sections[sec].sources[key]

    def replace(self, **changes: Any) -> "ParameterSet":
        """A copy with some values replaced: replace(**{"battery.np": 19}) (source becomes 'override')."""
        secs = {n: (dict(s._values), dict(s.sources), dict(s.units)) for n, s in self._sections.items()}
        for dotted, value in changes.items():
            sec, _, key = dotted.partition(".")
            if sec not in secs or key not in secs[sec][0]:
                raise ParameterError(f"cannot override unknown parameter '{dotted}'")
            secs[sec][0][key] = value
            secs[sec][1][key] = "override"
        return ParameterSet(self.name, self.path,
                            {n: Section(n, v, s, u) for n, (v, s, u) in secs.items()}, self.meta)


def _parse_section(path: Path, name: str, table: dict[str, Any]) -> Section:
    values, sources, units = {}, {}, {}
    for key, leaf in table.items():
        where = f"{path.name}: [{name}] {key}"
        if not isinstance(leaf, dict) or "value" not in leaf:
            raise ParameterError(f"{where}: expected an inline table {{ value = ..., source = \"...\" }}")
        if not isinstance(leaf.get("source"), str) or not leaf["source"].strip():
            raise ParameterError(f"{where}: missing 'source' (thesis table/equation, datasheet or 'assumption: why')")
        unknown = set(leaf) - {"value", "unit", "source", "note"}
        if unknown:
            raise ParameterError(f"{where}: unknown field(s) {sorted(unknown)}")
        values[key] = leaf["value"]
        sources[key] = leaf["source"]
        units[key] = leaf.get("unit", "")
    return Section(name, values, sources, units)


def load(vessel: str | Path = "klitsa") -> ParameterSet:
    """Load a vessel parameter set by name (a file in plant/params/) or by path."""
    path = Path(vessel)
    if path.suffix != ".toml":
        path = PARAM_DIR / f"{vessel}.toml"
    if not path.exists():
        known = sorted(p.stem for p in PARAM_DIR.glob("*.toml"))
        raise ParameterError(f"no parameter file '{path}'; known vessels: {', '.join(known)}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: {exc}") from None
    meta = data.pop("meta", {})
    sections = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise ParameterError(f"{path.name}: top-level key '{name}' must be a [section]")
        sections[name] = _parse_section(path, name, table)
    return ParameterSet(str(meta.get("name", path.stem)), path, sections, meta)


def _is_number(v) -> bool:
    import math
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_overlay_value(where: str, base, value) -> None:
    if isinstance(base, bool) or isinstance(value, bool):
        if type(base) is not type(value):
            raise ParameterError(f"{where}: {value!r} must be true or false like the base value")
        return
    if isinstance(base, (int, float)):
        if not _is_number(value):
            raise ParameterError(f"{where}: {value!r} is not a finite number")
        if base > 0 and not value > 0:
            raise ParameterError(f"{where}: {value!r} outside the allowed range > 0 (the base value "
                                 f"{base!r} is a physical magnitude)")
        if isinstance(base, int) and not float(value).is_integer():
            raise ParameterError(f"{where}: {value!r} must be a whole number like the base value {base!r}")
        return
    if isinstance(base, list):
        if not isinstance(value, list) or len(value) != len(base) or not all(_is_number(x) for x in value):
            raise ParameterError(f"{where}: give {len(base)} finite numbers like the base value")
        return
    if type(base) is not type(value):
        raise ParameterError(f"{where}: {value!r} must be a {type(base).__name__} like the base value")


def overlay(base: ParameterSet, path: str | Path) -> ParameterSet:
    """`base` with the values of the overlay file `path` replaced. The overlay has the base file's sections
    and keys, each either an inline table `{ value = ..., source = "..." }` or a bare value (its source is
    then the overlay file). Unknown sections and keys are refused with the nearest known one; a value of
    another kind than the base value, not finite, or not > 0 where the base is a positive magnitude, is
    refused naming the file, the key and the allowed range."""
    import difflib
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read the parameter overlay ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: {exc}") from None
    data.pop("meta", None)
    changes, sources = {}, {}
    for sec, table in data.items():
        if sec not in base._sections:
            near = difflib.get_close_matches(sec, base.sections(), n=1)
            raise ParameterError(f"{path.name}: no section [{sec}] in {base.path.name}"
                                 + (f" - did you mean [{near[0]}]?" if near else ""))
        if not isinstance(table, dict):
            raise ParameterError(f"{path.name}: '{sec}' must be a [section]")
        known = base._sections[sec]._values
        for key, leaf in table.items():
            where = f"{path.name}: [{sec}] {key}"
            if key not in known:
                near = difflib.get_close_matches(key, list(known), n=1)
                raise ParameterError(f"{where}: no such parameter in [{sec}]"
                                     + (f" - did you mean '{near[0]}'?" if near else ""))
            if isinstance(leaf, dict):
                if "value" not in leaf:
                    raise ParameterError(f"{where}: an inline table needs 'value' (and 'source')")
                value, src = leaf["value"], str(leaf.get("source") or f"overlay {path.name}")
            else:
                value, src = leaf, f"overlay {path.name}"
            _check_overlay_value(where, known[key], value)
            changes[f"{sec}.{key}"] = value
            sources[f"{sec}.{key}"] = src
    out = base.replace(**changes)
    for dotted, src in sources.items():
        sec, _, key = dotted.partition(".")
        out._sections[sec].sources[key] = src
    out.overlay_path = path
    out.changes = {d: {"value": v, "base": base._sections[d.partition(".")[0]]._values[d.partition(".")[2]],
                       "source": sources[d]} for d, v in changes.items()}
    return out


def resolve(spec: str | Path | None = None) -> ParameterSet:
    """The parameter set a command's `--params` names: None or a vessel name -> that set; a .toml file
    with a [meta] name -> that full set; any other .toml file -> an overlay on klitsa (`overlay`)."""
    if spec is None or (isinstance(spec, str) and not spec.endswith(".toml")):
        return load(spec or "klitsa")
    path = Path(spec)
    try:
        meta = tomllib.loads(path.read_text()).get("meta", {})
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read the parameter file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: {exc}") from None
    if isinstance(meta, dict) and meta.get("name") and not meta.get("overlay"):
        return load(path)
    return overlay(load("klitsa"), path)
