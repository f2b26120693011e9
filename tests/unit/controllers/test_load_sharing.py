"""Converter load-sharing state machine (thesis ch. 5.2.2): 270 kW cut-in, 20 kW hysteresis, both
directions of power flow, no chatter, faults/limp-home, battery limits."""
import numpy as np
import pytest

from controllers.load_sharing import ONE, TWO, LoadSharingController, LoadSharingIn
from plant.dcbus import DCGrid, DCGridIn
from plant.params import load

P = load("klitsa")
CUT_IN = P.ctrl_converter.p_cut_in
CUT_OUT = P.ctrl_converter.p_cut_in - P.ctrl_converter.p_hysteresis


def test_thresholds_are_the_thesis_figures():
    assert CUT_IN == 270e3 and CUT_OUT == 250e3   # ch. 5.2.2: 270 kW (90 % of 300 kW), 20 kW loop


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_switches_at_270_up_and_250_down_both_directions(sign):
    ctrl = LoadSharingController(P.ctrl_converter)
    up = np.arange(200e3, 320e3 + 1, 100.0)
    down = up[::-1]
    n_seen = []
    for p in np.concatenate([up, down]):
        o = ctrl.step(1e-3, LoadSharingIn(p_meas=sign * p))
        n_seen.append((p, o.n_active))
    # first sample with two converters on the way up is the first one above 270 kW
    k_in = next(i for i, (_, n) in enumerate(n_seen) if n == 2)
    assert n_seen[k_in][0] == pytest.approx(CUT_IN + 100.0)
    assert n_seen[k_in - 1][0] == pytest.approx(CUT_IN)
    # on the way down, two converters are held until the first sample below 250 kW
    k_out = next(i for i, (_, n) in enumerate(n_seen) if i > k_in and n == 1)
    assert n_seen[k_out][0] == pytest.approx(CUT_OUT - 100.0)
    assert all(n == 2 for _, n in n_seen[k_in:k_out])
    assert ctrl.switch_count == 2
    assert o.v_set == 750.0


def test_no_chatter_on_noisy_260_280_kW_ramp():
    rng = np.random.default_rng(20240601)
    t = np.arange(0.0, 60.0, 1e-3)
    ramp = 260e3 + 20e3 * t / t[-1]
    noisy = ramp + rng.uniform(-9e3, 9e3, t.size)   # noise band 18 kW < 20 kW hysteresis
    # up-ramp then the same noisy signal down
    for sig in (noisy, noisy[::-1]):
        ctrl = LoadSharingController(P.ctrl_converter)
        changes = 0
        last = None
        for p in sig:
            o = ctrl.step(1e-3, LoadSharingIn(p_meas=p))
            if last is not None and o.n_active != last:
                changes += 1
            last = o.n_active
        # the noisy signal crosses 270 kW thousands of times, the machine switches once at most
        assert int(np.sum(np.diff((sig > CUT_IN).astype(int)) != 0)) > 100
        assert changes <= 1
        assert ctrl.switch_count == changes
        assert o.n_active == 2       # 270 kW is exceeded somewhere, 250 kW never undercut
    # the same noise around the cut-in WITHOUT hysteresis would chatter (the test can fail)
    nohyst = LoadSharingController(P.replace(**{"ctrl_converter.p_hysteresis": 0.0}).ctrl_converter)
    for p in noisy:
        nohyst.step(1e-3, LoadSharingIn(p_meas=p))
    assert nohyst.switch_count > 100


def test_faults_limp_home_and_lead_handover():
    ctrl = LoadSharingController(P.ctrl_converter)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=100e3))
    assert (o.enable1, o.enable2, o.lead, o.state) == (True, False, 1, ONE)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=100e3, faults=(True, False)))
    assert (o.enable1, o.enable2, o.lead) == (False, True, 2)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=290e3, faults=(True, False)))
    assert (o.enable1, o.enable2, o.n_active, o.state) == (False, True, 1, TWO)   # limp-home
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=290e3))
    assert (o.enable1, o.enable2, o.n_active) == (True, True, 2)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=290e3, faults=(True, True)))
    assert o.n_active == 0
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=290e3, run=False))
    assert o.n_active == 0


def test_alternate_lead_rotates_at_cut_out():
    ctrl = LoadSharingController(P.replace(**{"ctrl_converter.alternate_lead": True}).ctrl_converter)
    leads = []
    for _ in range(3):
        for p in (100e3, 300e3, 100e3):
            o = ctrl.step(1e-3, LoadSharingIn(p_meas=p))
        leads.append((o.lead, o.enable1, o.enable2))
    assert leads == [(2, False, True), (1, True, False), (2, False, True)]


TAPER = P.replace(**{"ctrl_converter.v_taper": 5.0}).ctrl_converter


def test_battery_limits_passed_through_with_charger_node_correction():
    ctrl = LoadSharingController(P.ctrl_converter)
    for v in (480.0, 552.0, 630.0):   # default: no taper, the battery status is already voltage-derated
        o = ctrl.step(1e-3, LoadSharingIn(v_batt=v, i_batt_max_discharge=3000.0, i_batt_max_charge=7000.0))
        assert (o.i_lim_discharge, o.i_lim_charge) == (3000.0, 7000.0)
    # shore charger pushing 5000 A into the node: battery current = i_conv - 5000 within [-7000, 3000]
    o = ctrl.step(1e-3, LoadSharingIn(i_batt_max_discharge=3000.0, i_batt_max_charge=7000.0, i_charger=5000.0))
    assert (o.i_lim_discharge, o.i_lim_charge) == (8000.0, 2000.0)
    o = ctrl.step(1e-3, LoadSharingIn(i_batt_max_discharge=3000.0, i_batt_max_charge=1000.0, i_charger=5000.0))
    assert o.i_lim_charge == 0.0


def test_optional_taper_at_pack_voltage_limits():
    ctrl = LoadSharingController(TAPER)
    o = ctrl.step(1e-3, LoadSharingIn(v_batt=552.0, i_batt_max_discharge=3000.0, i_batt_max_charge=7000.0))
    assert (o.i_lim_discharge, o.i_lim_charge) == (3000.0, 7000.0)
    for _ in range(3000):   # 3 s >> tau_taper
        o = ctrl.step(1e-3, LoadSharingIn(v_batt=P.ctrl_converter.v_batt_max, i_batt_max_discharge=3000.0,
                                          i_batt_max_charge=7000.0))
    assert o.i_lim_charge < 1.0 and o.i_lim_discharge == 3000.0


@pytest.mark.parametrize("dt", [1e-3, 10e-3])
def test_charge_taper_loop_through_battery_resistance_is_stable(dt):
    """Regen into a nearly full battery: v = OCV - R i (R of the 3S20P pack from Table 15 ESR, ~7.5 mOhm);
    the current limit must settle (no limit cycle) with the terminal voltage at or just below 630 V."""
    r_pack = 0.0500 * 3 / 20
    ocv = 626.0
    ctrl = LoadSharingController(TAPER)
    i = 0.0
    hist = []
    for _ in range(int(3.0 / dt)):
        v = ocv - r_pack * i
        o = ctrl.step(dt, LoadSharingIn(p_meas=-400e3, v_batt=v, i_batt_max_charge=7000.0))
        i = -min(400e3 / v, o.i_lim_charge)       # battery current, negative = charging
        hist.append(v)
    tail = np.array(hist[-int(0.5 / dt):])
    assert tail.max() - tail.min() < 0.05
    assert TAPER.v_batt_max - TAPER.v_taper < tail[-1] <= TAPER.v_batt_max


def test_closed_loop_with_grid_ramp_through_threshold():
    """Controller fed the measured converter power of the previous step; a 200 -> 320 -> 200 kW ramp
    switches twice and the bus stays within 2 % of 750 V at 1 ms and 10 ms."""
    for dt in (1e-3, 10e-3):
        g = DCGrid(P.converter, P.dcbus)
        ctrl = LoadSharingController(P.ctrl_converter)
        p_meas = 0.0
        vmax_dev = 0.0
        n = int(round(20.0 / dt))
        for k in range(n):
            t = k * dt
            p = 200e3 + 120e3 * (1 - abs(t - 10.0) / 10.0)
            c = ctrl.step(dt, LoadSharingIn(p_meas=p_meas, v_batt=552.0))
            o = g.step(dt, DCGridIn(c.enables, c.v_set, p / 2, p / 2, 0.0, 552.0,
                                    c.i_lim_discharge, c.i_lim_charge))
            p_meas = o.p_conv
            vmax_dev = max(vmax_dev, abs(o.v_bus - 750.0))
            if c.n_active == 2:
                assert o.conv1.p_out == pytest.approx(o.conv2.p_out)   # equal split, Table 24
        assert c.switch_count == 2
        assert vmax_dev < 0.02 * 750.0


# ---- a design with another converter count (design studies; the ship has two, Table 24) ----------------
def _ramp_transitions(ctrl, top):
    """(power, n_active) at every change of n_active over a 1 kW ramp 0 -> top -> 0."""
    up = np.arange(0.0, top + 1, 1e3)
    seen, last = [], None
    for p in np.concatenate([up, up[::-1]]):
        o = ctrl.step(1e-3, LoadSharingIn(p_meas=p))
        if o.n_active != last:
            seen.append((p, o.n_active))
            last = o.n_active
    return seen


def test_three_converters_cut_in_whenever_the_active_ones_reach_90_percent():
    # the thesis' rule per unit (ch. 5.2.2: "above 270 kW, or 90 % output" of a 300 kW converter):
    # the third cuts in above 2 x 270 kW and out below 2 x 270 - 20 kW
    seen = _ramp_transitions(LoadSharingController(P.ctrl_converter, n_converters=3), 700e3)
    assert seen == [(0.0, 1), (271e3, 2), (541e3, 3), (519e3, 2), (249e3, 1)]


def test_two_converters_keep_the_thesis_thresholds_in_the_general_rule():
    seen = _ramp_transitions(LoadSharingController(P.ctrl_converter, n_converters=2), 700e3)
    assert seen == [(0.0, 1), (271e3, 2), (249e3, 1)]


def test_a_spare_converter_stands_in_for_a_faulted_one():
    ctrl = LoadSharingController(P.ctrl_converter, n_converters=3)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=400e3))
    assert (o.enables, o.state) == ((True, True, False), TWO)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=400e3, faults=(True,)))          # converter 1 trips
    assert (o.enables, o.lead, o.n_active) == ((False, True, True), 2, 2)
    o = ctrl.step(1e-3, LoadSharingIn(p_meas=400e3, faults=(True, True)))     # and converter 2
    assert (o.enables, o.lead, o.n_active) == ((False, False, True), 3, 1)   # limp-home on the third


def test_a_single_converter_carries_every_load_alone():
    ctrl = LoadSharingController(P.ctrl_converter, n_converters=1)
    for p in (10e3, 500e3, -400e3, 10e3):
        o = ctrl.step(1e-3, LoadSharingIn(p_meas=p))
        assert (o.enables, o.n_active) == ((True,), 1)
    assert ctrl.switch_count == 0
    with pytest.raises(ValueError, match="at least one"):
        LoadSharingController(P.ctrl_converter, n_converters=0)
