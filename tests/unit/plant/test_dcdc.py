"""DC/DC converters, DC bus, DC grid, hotel/islanding: validation against the thesis (ch. 5.2.2, 5.2.5,
Tables 23-24) and physics (exact closed-loop bus response, energy balance)."""
import math

import numpy as np
import pytest

from controllers.load_sharing import LoadSharingController, LoadSharingIn
from plant.dcbus import DCBus, DCBusIn, DCGrid, DCGridIn
from plant.dcdc import BOOST, BUCK, FAULT, OFF, ConverterIn, DCDCConverter
from plant.hotel import HotelLoad, HotelLoadIn, IslandingConverter, IslandingIn
from plant.params import load

P = load("klitsa")
RATED = P.converter.p_rated
VB = 552.0  # nominal pack voltage, Table 19


def conv_step(c, p_ref, v_batt=VB, i_dis=3000.0, i_ch=7000.0, enable=True, fault=False):
    return c.step(1e-3, ConverterIn(enable=enable, p_ref=p_ref, v_bus=750.0, v_batt=v_batt,
                                    i_batt_max_discharge=i_dis, i_batt_max_charge=i_ch, fault=fault))


# ---------------------------------------------------------------- converter loss curve
def test_efficiency_above_97_percent_above_15_percent_both_directions():
    c = DCDCConverter(P.converter)
    for x in np.linspace(0.15, 1.0, 86):
        o = conv_step(c, x * RATED)
        assert o.mode == BOOST
        eta_boost = o.p_out / o.p_in                 # bus / battery
        o = conv_step(c, -x * RATED)
        assert o.mode == BUCK
        eta_buck = (-o.p_in) / (-o.p_out)            # battery / bus
        assert eta_boost > 0.97 and eta_buck > 0.97, (x, eta_boost, eta_buck)
        assert abs(eta_boost - eta_buck) < 1.5e-3    # same loss curve both ways
    # the curve is a real curve: it falls off at light load (thesis: best efficiency needs load)
    assert conv_step(c, 0.05 * RATED).p_out / conv_step(c, 0.05 * RATED).p_in < 0.95


def test_loss_curve_passes_stated_anchor_points():
    c = DCDCConverter(P.converter)
    for x, eta in zip(P.converter.eff_cf, P.converter.eff_eta):
        o = conv_step(c, x * RATED)
        assert o.p_out / o.p_in == pytest.approx(eta, abs=1e-9)
        assert o.capacity_factor == pytest.approx(x)


def test_converter_power_balance_modes_and_currents():
    c = DCDCConverter(P.converter)
    for p_ref in (-250e3, -40e3, 0.0, 40e3, 250e3):
        o = conv_step(c, p_ref)
        assert o.p_in == pytest.approx(o.p_out + o.p_loss, rel=1e-12)
        assert o.p_loss > 0.0
        assert o.i_in == pytest.approx(o.p_in / VB)
        assert o.i_out == pytest.approx(o.p_out / 750.0)
    assert conv_step(c, 100e3, enable=False).mode == OFF
    o = conv_step(c, 100e3, fault=True)
    assert o.mode == FAULT and o.p_out == 0.0 and o.p_in == 0.0 and o.p_loss == 0.0


def test_converter_limits_rating_and_battery_currents():
    c = DCDCConverter(P.converter)
    assert conv_step(c, 400e3).p_out == pytest.approx(RATED)
    assert conv_step(c, -400e3).p_out == pytest.approx(-RATED)
    # battery discharge limit 150 A at 552 V -> battery-side power exactly 82.8 kW
    o = conv_step(c, 200e3, i_dis=150.0)
    assert o.limited and o.i_in == pytest.approx(150.0, rel=1e-9)
    # battery charge limit 100 A -> exactly 100 A into the battery
    o = conv_step(c, -200e3, i_ch=100.0)
    assert o.limited and o.i_in == pytest.approx(-100.0, rel=1e-9)


# ---------------------------------------------------------------- DC bus: exact, stable at 1 ms and 10 ms
def analytic_v(t, dp, c=P.dcbus.C, v0=P.dcbus.v_nom, f=P.dcbus.f_bw):
    """Critically damped loop s^2 + 2 w s + w^2 on e = W* - W, load step dp at t=0 from equilibrium:
    e(t) = dp t exp(-w t) (independent closed form)."""
    w = 2 * math.pi * f
    e = dp * t * math.exp(-w * t)
    return math.sqrt(2 * (0.5 * c * v0 ** 2 - e) / c)


@pytest.mark.parametrize("dt", [1e-3, 10e-3])
@pytest.mark.parametrize("dp", [250e3, -250e3, 35e3 / 0.93])
def test_bus_load_step_exact_and_within_2_percent(dt, dp):
    assert P.dcbus.zeta == 1.0  # analytic_v assumes critical damping
    bus = DCBus(P.dcbus)
    n = int(round(0.05 / dt))
    vs = []
    for k in range(1, n + 1):
        o = bus.step(dt, DCBusIn(v_set=750.0, p_load=dp, p_min=-600e3, p_max=600e3))
        assert not o.saturated
        assert o.v_bus == pytest.approx(analytic_v(k * dt, dp), rel=1e-9, abs=1e-9)
        vs.append(o.v_bus)
    assert max(abs(v - 750.0) for v in vs) < 0.02 * 750.0
    assert vs[-1] == pytest.approx(750.0, abs=1e-3)
    # the continuous-time worst dip (t = 1/w) between samples is also inside 2 %
    w = 2 * math.pi * P.dcbus.f_bw
    assert abs(analytic_v(1 / w, dp) - 750.0) < 0.02 * 750.0


def test_grid_1ms_and_10ms_agree_on_a_load_sequence():
    seq = [(0.0, 0.0), (0.05, 150e3), (0.10, 250e3), (0.15, 50e3), (0.20, -120e3), (0.25, 40e3)]
    # load steps of at most 250 kW (one drive from zero to rated)

    def run(dt):
        g = DCGrid(P.converter, P.dcbus)
        out = {}
        n = int(round(0.3 / dt))
        for k in range(n):
            t = k * dt
            pd = [p for ts, p in seq if ts <= t + 1e-12][-1]
            o = g.step(dt, DCGridIn(enable=(True, True), p_drive1=pd, p_drive2=0.0,
                                    p_hotel_dc=12e3, v_batt=VB))
            out[round((k + 1) * dt, 6)] = o.v_bus
        return out

    a, b = run(1e-3), run(10e-3)
    assert max(abs(v - 750.0) for v in a.values()) < 15.0
    common = sorted(set(a) & set(b))
    assert len(common) == 30
    assert max(abs(a[t] - b[t]) for t in common) < 1e-6


def test_bus_power_balance_every_step():
    rng = np.random.default_rng(3)
    g = DCGrid(P.converter, P.dcbus)
    ctrl = LoadSharingController(P.ctrl_converter)
    isl = IslandingConverter(P.hotel)
    hotel = HotelLoad.from_params(P.hotel, "synthetic")
    e_in = e_out = e_cap = e_loss = e_batt = 0.0
    for dt in (1e-3, 10e-3):
        for k in range(400):
            if k % 40 == 0:
                p1, p2 = rng.uniform(-150e3, 260e3, 2)
            h = hotel.step(dt, HotelLoadIn())
            ho = isl.step(dt, IslandingIn(h.p_ac, g.v_bus))
            c = ctrl.step(dt, LoadSharingIn(p_meas=p1 + p2 + ho.p_dc, v_batt=VB))
            o = g.step(dt, DCGridIn(c.enables, c.v_set, p1, p2, ho.p_dc, VB,
                                    c.i_lim_discharge, c.i_lim_charge))
            # bus: energy in = energy out + capacitor energy change (+ clamps, zero here)
            lhs = o.p_conv * dt
            rhs = o.p_load * dt + o.dW
            scale = max(abs(o.conv1.p_out) + abs(o.conv2.p_out), o.p_load, 1e3) * dt
            assert abs(lhs - rhs) < 1e-3 * scale
            # converters: battery side = bus side + losses
            assert o.p_batt_side == pytest.approx(o.p_conv + o.p_loss, rel=1e-9, abs=1e-6)
            assert o.i_batt_side == pytest.approx(o.p_batt_side / VB)
            assert o.p_unserved == 0.0 and o.p_chopper == 0.0
            e_in += o.p_conv * dt
            e_out += o.p_load * dt
            e_cap += o.dW
            e_loss += o.p_loss * dt
            e_batt += o.p_batt_side * dt
    assert abs(e_in - e_out - e_cap) < 1e-3 * abs(e_out)
    assert abs(e_batt - (e_out + e_cap + e_loss)) < 1e-3 * abs(e_batt)


# ---------------------------------------------------------------- Tables 23-24 capacity factors
CASES = {  # engine output fraction of the 250 kW drive rating, hotel load (Tables 23-24)
    "transit low": (0.40, 10e3, 0.70, 0.35),
    "transit high": (0.80, 35e3, 0.73, 0.73),
    "berth low": (0.10, 10e3, 0.20, 0.10),
    "berth high": (0.15, 35e3, 0.367, 0.183),
}
P_DRIVE_RATED = 250e3  # Table 25/27


def settle(g, ctrl, p_eng, p_hotel, t=0.3, dt=1e-3):
    for _ in range(int(t / dt)):
        c = ctrl.step(dt, LoadSharingIn(p_meas=2 * p_eng + p_hotel, v_batt=VB))
        o = g.step(dt, DCGridIn(c.enables, c.v_set, p_eng, p_eng, p_hotel, VB,
                                c.i_lim_discharge, c.i_lim_charge))
    return c, o


@pytest.mark.parametrize("case", list(CASES))
def test_tables_23_24_capacity_factors(case):
    frac, hotel, cf_two_thesis, cf_one_thesis = CASES[case]
    p_eng = frac * P_DRIVE_RATED
    load_w = 2 * p_eng + hotel                          # "Load Operational" of the tables
    # two 300 kW converters with the 270/250 kW rule (Table 24)
    n_expect = 2 if load_w > P.ctrl_converter.p_cut_in else 1
    cf_expect = load_w / n_expect / RATED
    g = DCGrid(P.converter, P.dcbus)
    c, o = settle(g, LoadSharingController(P.ctrl_converter), p_eng, hotel)
    assert c.n_active == n_expect
    assert o.conv1.capacity_factor == pytest.approx(cf_expect, rel=1e-6)
    assert o.conv2.capacity_factor == pytest.approx(cf_expect if n_expect == 2 else 0.0, abs=1e-9)
    assert o.conv1.capacity_factor == pytest.approx(cf_two_thesis, abs=0.006)   # thesis rounding
    # single 600 kW converter (Table 23)
    p600 = P.replace(**{"converter.p_rated": 600e3})
    g1 = DCGrid(p600.converter, P.dcbus)
    for _ in range(300):
        o1 = g1.step(1e-3, DCGridIn((True, False), 750.0, p_eng, p_eng, hotel, VB, 3000.0, 7000.0))
    assert o1.conv1.capacity_factor == pytest.approx(load_w / 600e3, rel=1e-6)
    assert o1.conv1.capacity_factor == pytest.approx(cf_one_thesis, abs=0.006)
    # thesis' conclusion: at berth loads the two-converter scheme loses less than one 600 kW unit
    if case.startswith("berth"):
        assert o.p_loss < o1.p_loss


# ---------------------------------------------------------------- limp-home
def test_limp_home_one_converter_faulted_carries_up_to_rating():
    dt = 1e-3
    g = DCGrid(P.converter, P.dcbus)
    ctrl = LoadSharingController(P.ctrl_converter)
    for p_tot in (150e3, 290e3):
        for _ in range(300):
            c = ctrl.step(dt, LoadSharingIn(p_meas=p_tot, v_batt=VB, faults=(True, False)))
            o = g.step(dt, DCGridIn(c.enables, c.v_set, p_tot / 2, p_tot / 2, 0.0, VB,
                                    c.i_lim_discharge, c.i_lim_charge, fault=(True, False)))
            assert abs(o.v_bus - 750.0) < 15.0
        assert c.enable1 is False and c.enable2 is True and c.lead == 2
        assert o.conv1.mode == FAULT and o.conv2.mode == BOOST
        assert o.conv2.p_out == pytest.approx(p_tot, rel=1e-6)
    # overload beyond one converter's rating: it delivers exactly its rating, the bus sags and flags
    for _ in range(300):
        o = g.step(dt, DCGridIn((False, True), 750.0, 175e3, 175e3, 0.0, VB, 3000.0, 7000.0, fault=(True, False)))
    assert o.conv2.p_out == pytest.approx(RATED)
    assert o.saturated and o.undervoltage and o.p_unserved > 0.0
    assert o.p_conv + o.p_unserved == pytest.approx(o.p_load + o.dW / dt, rel=1e-9)
    # load removed: the bus recovers to the setpoint without wind-up
    for _ in range(300):
        o = g.step(dt, DCGridIn((False, True), 750.0, 100e3, 100e3, 0.0, VB, 3000.0, 7000.0, fault=(True, False)))
    assert o.v_bus == pytest.approx(750.0, abs=0.5) and not o.saturated


def test_regen_with_charge_limit_raises_bus_and_clamps_at_ceiling():
    dt = 10e-3
    g = DCGrid(P.converter, P.dcbus)
    for _ in range(200):
        o = g.step(dt, DCGridIn((True, True), 750.0, -100e3, -100e3, 0.0, VB, 3000.0, 50.0))
    assert o.i_batt_side == pytest.approx(-50.0, rel=1e-9)   # charge limit respected
    assert o.overvoltage and o.p_chopper > 0.0
    assert o.p_conv == pytest.approx(o.p_load + o.p_chopper + o.dW / dt, rel=1e-9)


# ---------------------------------------------------------------- hotel + islanding converter
def test_islanding_converter_93_percent_and_hotel_profiles():
    isl = IslandingConverter(P.hotel)
    o = isl.step(1e-3, IslandingIn(p_ac=35e3, v_bus=750.0))
    assert o.p_dc == pytest.approx(35e3 / 0.93)
    assert o.p_loss == pytest.approx(35e3 / 0.93 - 35e3)
    assert o.i_dc == pytest.approx(35e3 / 0.93 / 750.0)
    assert isl.step(1e-3, IslandingIn(p_ac=-5e3)).p_dc == 0.0   # unidirectional
    assert HotelLoad.from_params(P.hotel, "low").step(1.0, HotelLoadIn()).p_ac == 10e3
    assert HotelLoad.from_params(P.hotel, "high").step(1.0, HotelLoadIn()).p_ac == 35e3
    h = HotelLoad([0.0, 10.0, 20.0], [0.0, 10e3, 0.0])
    assert h.at(5.0) == pytest.approx(5e3) and h.at(15.0) == pytest.approx(5e3)
    assert h.at(25.0) == pytest.approx(5e3)   # periodic, period 20 s
    # step energy equals the integral of the piecewise-linear profile
    e = sum(h.step(0.1, HotelLoadIn()).p_ac * 0.1 for _ in range(200))
    assert e == pytest.approx(0.5 * 20.0 * 10e3, rel=1e-9)


def _loss(p_out: float) -> float:
    """P_loss of one converter at bus-side power p_out, from the per-unit curve fitted here to the
    parameter file's anchor points (plant/dcdc.py docstring), independent of the converter's own fit."""
    x = np.asarray(P.converter.eff_cf, dtype=float)
    l_pu = x * (1.0 / np.asarray(P.converter.eff_eta, dtype=float) - 1.0)
    l0, l1, l2 = np.linalg.solve(np.vstack([np.ones_like(x), x, x * x]).T, l_pu)
    c = abs(p_out) / RATED
    return float((l0 + l1 * c + l2 * c * c) * RATED)


def test_three_converters_share_in_thirds_with_each_ones_losses():
    g = DCGrid(P.converter, P.dcbus, n_converters=3)
    for _ in range(300):
        o = g.step(1e-3, DCGridIn((True, True, True), 750.0, 200e3, 200e3, 50e3, VB, 3000.0, 7000.0,
                                  (False, False, False)))
    assert len(o.convs) == 3 and o.n_active == 3
    for c in o.convs:                                       # equal converters: equal thirds of 450 kW
        assert c.p_out == pytest.approx(450e3 / 3, rel=1e-4)
        assert c.p_in - c.p_out == pytest.approx(_loss(c.p_out), rel=1e-6)
        assert c.capacity_factor == pytest.approx(0.5, rel=1e-4)
    assert o.p_loss == pytest.approx(sum(_loss(c.p_out) for c in o.convs), rel=1e-6)


def test_one_converter_cannot_serve_more_than_its_rating():
    g = DCGrid(P.converter, P.dcbus, n_converters=1)
    for _ in range(300):
        o = g.step(1e-3, DCGridIn((True,), 750.0, 200e3, 200e3, 0.0, VB, 3000.0, 7000.0, (False,)))
    assert o.conv2.p_out == 0.0 and len(o.convs) == 1
    assert o.conv1.p_out == pytest.approx(RATED, rel=1e-9) and o.saturated
    assert o.p_unserved == pytest.approx(400e3 - RATED, rel=1e-3)        # the bus sits at its floor
