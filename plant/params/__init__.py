"""Vessel parameter sets with provenance (in the spirit of PyBaMM's parameter sets).

One TOML file per vessel, e.g. `plant/params/klitsa.toml`. Every leaf parameter is an inline table

    Ld = { value = 241.4e-6, unit = "H", source = "thesis Table 26" }

(`unit` optional, `source` mandatory: a thesis table/equation, a datasheet, or "assumption: why").
Tables may carry arrays as values. Plain scalars/arrays without provenance are rejected, naming the
file and the key, so no number enters the model without a source.

    >>> p = load("klitsa")
    >>> p.drive.Ld                  # the value
    >>> p.source("drive.Ld")        # where it comes from

The allowed range of every number parameter is in `plant/params/ranges.toml` (`value_range`: its entry
there, or the file's rule around the reference value), with its source.

A run's `--params` (a vessel name, a vessel file, or an overlay file changing some values of klitsa) is
resolved by the runtime (rt/base/params.py `resolve`), which checks the user's file against this set.
"""
from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PARAM_DIR = Path(__file__).resolve().parent
RANGES_FILE = PARAM_DIR / "ranges.toml"      # the allowed range of every value (not a vessel)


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


def vessels() -> list[str]:
    """The vessels of plant/params (its parameter files but the ranges)."""
    return sorted(p.stem for p in PARAM_DIR.glob("*.toml") if p != RANGES_FILE)


def load(vessel: str | Path = "klitsa") -> ParameterSet:
    """Load a vessel parameter set by name (a file in plant/params/) or by path."""
    path = Path(vessel)
    if path.suffix != ".toml":
        path = PARAM_DIR / f"{vessel}.toml"
    if path.resolve() == RANGES_FILE or not path.exists():
        known = vessels()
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


# ---------------------------------------------------------------------------------------------- ranges

@dataclass(frozen=True, slots=True)
class Range:
    """The allowed values of a number parameter (each number of a list parameter): lo <= v <= hi, and
    v > 0 with `positive`."""
    lo: float
    hi: float
    source: str
    positive: bool = False

    def text(self) -> str:
        return f"{'(0' if self.positive and self.lo <= 0 else '[' + format(self.lo, 'g')}, {self.hi:g}]"


@functools.cache
def _ranges() -> tuple[dict[str, Range], float, str]:
    data = tomllib.loads(RANGES_FILE.read_text())
    rule = data.pop("rule")["factor"]
    explicit = {f"{sec}.{key}": Range(float(e["min"]), float(e["max"]), e["source"])
                for sec, table in data.items() for key, e in table.items()}
    return explicit, float(rule["value"]), rule["source"]


def _numbers(value) -> list[float]:
    """The numbers of a value: itself, or those of a (nested) list."""
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return [value] if isinstance(value, (int, float)) and not isinstance(value, bool) else []


def value_range(dotted: str, ref) -> Range | None:
    """The allowed range of parameter `dotted` ("battery.n_parallel") whose reference value (the Klitsa
    set's) is `ref`: its entry in ranges.toml, else the file's rule (module docstring); None for a
    parameter without numbers or a non-positive reference value the file does not list."""
    explicit, factor, _why = _ranges()
    if dotted in explicit:
        return explicit[dotted]
    nums = [abs(x) for x in _numbers(ref) if math.isfinite(x)]
    if not nums or max(nums) == 0:
        return None
    near = f"within x{factor:g} of the Klitsa value{'s' if isinstance(ref, list) else ''}: {RANGES_FILE.name} [rule]"
    if all(x > 0 for x in _numbers(ref)):
        return Range(min(nums) / factor, max(nums) * factor, near, positive=True)
    if isinstance(ref, list):
        return Range(-factor * max(nums), factor * max(nums), near)
    return None
