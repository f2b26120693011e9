"""Units between FMU variables and DBC signals (rt/fmi/units.py), against the definitions: 1 rpm = 2 pi / 60
rad/s, T[K] = T[degC] + 273.15, 1 kW = 1000 W; and an FMU's own <UnitDefinitions> before the table."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from rt.fmi.model import FmuError
from rt.fmi.units import conversion, fmu_units


def test_units_of_one_dimension_convert():
    f, o = conversion("rpm", "rad/s")
    assert (f * 60.0 + o) == pytest.approx(2.0 * math.pi)
    f, o = conversion("degC", "K")
    assert f * 25.0 + o == pytest.approx(298.15)
    f, o = conversion("K", "degC")
    assert f * 273.15 + o == pytest.approx(0.0, abs=1e-12)
    assert conversion("kW", "W") == (1000.0, 0.0) and conversion("A", "kA") == (0.001, 0.0)
    assert conversion("Nm", "N.m") == (1.0, 0.0) and conversion("", "V") == (1.0, 0.0)   # no unit: the other's


def test_units_of_different_dimensions_are_refused_naming_both():
    with pytest.raises(FmuError, match=r"units 'V' and 'rpm' do not convert \(not of one dimension\)"):
        conversion("V", "rpm")
    with pytest.raises(FmuError, match="unknown unit 'furlong'"):
        conversion("furlong", "m/s")


def test_an_fmus_own_unit_definitions_come_first():
    # an FMU that defines "rev/min" by its base units (rad s-1, factor 2 pi / 60)
    md = SimpleNamespace(unitDefinitions=[SimpleNamespace(name="rev/min", baseUnit=SimpleNamespace(
        kg=0, m=0, s=-1, A=0, K=0, mol=0, cd=0, rad=1, factor=2 * math.pi / 60, offset=0.0))])
    f, o = conversion("rpm", "rev/min", fmu_units(md))
    assert f == pytest.approx(1.0) and o == 0.0
