"""Units between an FMU variable and a DBC signal: the linear map `si = factor * value + offset` of each
unit, and the conversion between two units of one dimension (rpm <-> rad/s, kW <-> W, degC <-> K, ...).

    conversion("rad/s", "rpm")          # (factor, offset): rpm value = factor * rad/s value + offset
    conversion("V", "A")                # FmuError naming both units

An FMU's own <UnitDefinitions> (BaseUnit exponents, factor, offset; FMI 2.0 and 3.0) take precedence over
the table here, which covers the units the DBC files use and their usual neighbours. Units that are
equal by name need no conversion, nor does a side that declares no unit (it is taken to be in the other
side's unit, as most FMUs and DBC files leave units out).
"""
from __future__ import annotations

import math

from rt.fmi.model import FmuError

# name -> (dimension: exponents of kg, m, s, A, K, mol, cd, rad; factor to SI; offset to SI)
_POWER = (1, 2, -3, 0, 0, 0, 0, 0)
_VOLT = (1, 2, -3, -1, 0, 0, 0, 0)
_CURRENT = (0, 0, 0, 1, 0, 0, 0, 0)
_TORQUE = (1, 2, -2, 0, 0, 0, 0, 0)
_ANGLE = (0, 0, 0, 0, 0, 0, 0, 1)
_ANGULAR_SPEED = (0, 0, -1, 0, 0, 0, 0, 1)
_FREQUENCY = (0, 0, -1, 0, 0, 0, 0, 0)
_TEMP = (0, 0, 0, 0, 1, 0, 0, 0)
_TIME = (0, 0, 1, 0, 0, 0, 0, 0)
_ENERGY = (1, 2, -2, 0, 0, 0, 0, 0)
_SPEED = (0, 1, -1, 0, 0, 0, 0, 0)
_NONE = (0,) * 8

UNITS: dict[str, tuple[tuple, float, float]] = {
    "W": (_POWER, 1.0, 0.0), "kW": (_POWER, 1e3, 0.0), "MW": (_POWER, 1e6, 0.0),
    "V": (_VOLT, 1.0, 0.0), "kV": (_VOLT, 1e3, 0.0), "mV": (_VOLT, 1e-3, 0.0),
    "A": (_CURRENT, 1.0, 0.0), "kA": (_CURRENT, 1e3, 0.0), "mA": (_CURRENT, 1e-3, 0.0),
    "N.m": (_TORQUE, 1.0, 0.0), "Nm": (_TORQUE, 1.0, 0.0), "kN.m": (_TORQUE, 1e3, 0.0), "kNm": (_TORQUE, 1e3, 0.0),
    "rad": (_ANGLE, 1.0, 0.0), "deg": (_ANGLE, math.pi / 180.0, 0.0),
    "rad/s": (_ANGULAR_SPEED, 1.0, 0.0), "rpm": (_ANGULAR_SPEED, 2.0 * math.pi / 60.0, 0.0),
    "1/min": (_ANGULAR_SPEED, 2.0 * math.pi / 60.0, 0.0), "deg/s": (_ANGULAR_SPEED, math.pi / 180.0, 0.0),
    "Hz": (_FREQUENCY, 1.0, 0.0), "1/s": (_FREQUENCY, 1.0, 0.0),
    "K": (_TEMP, 1.0, 0.0), "degC": (_TEMP, 1.0, 273.15), "°C": (_TEMP, 1.0, 273.15),
    "degF": (_TEMP, 5.0 / 9.0, 273.15 - 32.0 * 5.0 / 9.0),
    "s": (_TIME, 1.0, 0.0), "ms": (_TIME, 1e-3, 0.0), "min": (_TIME, 60.0, 0.0), "h": (_TIME, 3600.0, 0.0),
    "J": (_ENERGY, 1.0, 0.0), "kJ": (_ENERGY, 1e3, 0.0), "Wh": (_ENERGY, 3600.0, 0.0), "kWh": (_ENERGY, 3.6e6, 0.0),
    "m/s": (_SPEED, 1.0, 0.0), "kn": (_SPEED, 1852.0 / 3600.0, 0.0), "km/h": (_SPEED, 1.0 / 3.6, 0.0),
    "%": (_NONE, 0.01, 0.0), "": (_NONE, 1.0, 0.0), "1": (_NONE, 1.0, 0.0), "-": (_NONE, 1.0, 0.0),
}
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def fmu_units(md) -> dict[str, tuple[tuple, float, float]]:
    """The units an FMU defines (its <UnitDefinitions> with a <BaseUnit>), as UNITS entries."""
    out = {}
    for u in getattr(md, "unitDefinitions", None) or ():
        b = getattr(u, "baseUnit", None)
        if u.name and b is not None:
            dim = tuple(int(getattr(b, k, 0) or 0) for k in _BASE)
            out[u.name] = (dim, float(getattr(b, "factor", 1.0) or 1.0), float(getattr(b, "offset", 0.0) or 0.0))
    return out


def _lookup(unit: str, defined: dict):
    return defined.get(unit) or UNITS.get(unit) or UNITS.get(unit.strip())


def conversion(src: str, dst: str, defined: dict | None = None) -> tuple[float, float]:
    """(factor, offset) with dst_value = factor * src_value + offset; FmuError naming both units if they
    are of different dimensions or one is unknown."""
    src, dst = str(src or ""), str(dst or "")
    if src == dst or not src or not dst:          # a side that declares no unit takes the other's
        return 1.0, 0.0
    defined = defined or {}
    a, b = _lookup(src, defined), _lookup(dst, defined)
    if a is None or b is None or a[0] != b[0]:
        why = (f"unknown unit {src if a is None else dst!r}" if a is None or b is None
               else "not of one dimension")
        raise FmuError(f"units {src or '(none)'!r} and {dst or '(none)'!r} do not convert ({why})")
    # si = fa * src + oa = fb * dst + ob  ->  dst = (fa / fb) * src + (oa - ob) / fb
    (_, fa, oa), (_, fb, ob) = a, b
    return fa / fb, (oa - ob) / fb
