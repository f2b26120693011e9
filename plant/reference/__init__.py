"""The thesis' results the bench compares itself with (plant/reference/thesis.toml): Table 34 (propulsive
energy per phase of LP1-LP3), Table 31 (berth times), Table 32 (the error bars), Table 13 (CFD hull
resistance), Table 33 (the sub-models' uncertainty ranking), Table 29 (the charger and its 5C charge),
the cycle life of ch. 8.1 - each once, with its source. Pure data: the model's parameters are plant/params'.

    from plant import reference
    reference.table34()["LP1"]["model_revised"]     # (transit, manoeuvring, berth) in kWh
    reference.source("table34")                     # "thesis Table 34: ..."
"""
from __future__ import annotations

import functools
import math
import tomllib
from pathlib import Path

FILE = Path(__file__).resolve().parent / "thesis.toml"


@functools.cache
def _data() -> dict:
    return tomllib.loads(FILE.read_text())


def source(table: str) -> str:
    return _data()[table]["source"]


def _row(values) -> tuple:
    return tuple(None if isinstance(v, float) and math.isnan(v) else v for v in values)


@functools.cache
def table34() -> dict[str, dict[str, tuple]]:
    """profile -> column -> (transit, manoeuvring, berth) [kWh] (None where the thesis gives no figure);
    the column model_revised_rel_error is the relative error the thesis printed."""
    t = _data()["table34"]
    return {lp: {col: _row(v) for col, v in cols.items()} for lp, cols in t.items() if isinstance(cols, dict)
            and lp.startswith("LP")}


def table31_berth_s() -> dict[str, float]:
    return dict(_data()["table31"]["berth_s"])


def table32_bar() -> tuple[float, float, float]:
    return tuple(_data()["table32"]["bar"])


def table13() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(ship speed [m/s], CFD hull resistance [kN])."""
    t = _data()["table13"]
    return tuple(t["speed_m_s"]), tuple(t["resistance_kn"])


def table33() -> dict[str, tuple[str, str]]:
    """sub-model -> (confidence, description), thesis Table 33."""
    t = _data()["table33"]
    return {m: (c, d) for m, c, d in zip(t["sub_models"], t["confidence"], t["description"])}


def table29() -> dict:
    """The charger of Table 29: c_rate, current_a, power_w, cutoff_v."""
    return {k: v for k, v in _data()["table29"].items() if k != "source"}


def cycle_life_ch8_1() -> dict:
    """ch. 8.1: dod, cycles, years, crossings_per_day."""
    return {k: v for k, v in _data()["ch8_1_cycle_life"].items() if k != "source"}
