"""SOC and current window of the battery (plant/protection.py, plant/battery.py) against a misbehaving
controller that commands the plant directly, as an external ECU would: in each direction the contactor
opens with its fault code, and the battery model itself never leaves SOC 0..1 (a counted clamp).

Expected values come from Coulomb counting by hand (Table 19: 1000 Ah pack) and from the stated trip
settings, not from the model's output.
"""
from __future__ import annotations

import pytest

from plant.battery import Battery, BatteryIn
from plant.klitsa import KlitsaPlant, PlantIn
from plant.params import load
from plant.protection import BATT_FAULT_SOC_HIGH, BATT_FAULT_SOC_LOW

P = load("klitsa")
Q_AS = 1000.0 * 3600.0            # thesis Table 19: 1000 Ah
DT = 0.01


def _run(plant, inp, seconds):
    """Step the plant; per step (t, soc, v_term, contactor closed, battery trip, fault code)."""
    rows = []
    for _ in range(int(round(seconds / DT))):
        o = plant.step(DT, inp)
        pr = o.protection
        rows.append((o.t, o.battery.soc, o.battery.v_term, o.battery.contactor_closed, pr.battery_trip,
                     pr.battery_fault))
    return rows


def _charge_500A(p, soc0=0.99, seconds=900.0):
    plant = KlitsaPlant(p, dynamics="prescribed", soc0=soc0)
    inp = PlantIn(shore_connected=True, charger_contactor_req=True, charger_i_ref=500.0, charger_v_limit=700.0,
                  berth=True, prescribed_speed=0.0, hotel_ac_w=0.0)
    return plant, _run(plant, inp, seconds)


@pytest.mark.slow
def test_shore_charge_500A_from_soc_099_held_by_the_chargers_630V_limit():
    """A charge controller that never stops and asks for 700 V: 500 A from SOC 0.99 for 900 s (the audit's
    case reached SOC 1.115 at 635 V). The shore charger's own output limit (Table 29: 630 V) holds the
    node at 630 V: the current tapers as the OCV approaches 630 V = OCV(1), the SOC stays below 1 and
    nothing trips."""
    plant, rows = _charge_500A(P)
    assert max(r[1] for r in rows) < 1.0
    assert max(r[2] for r in rows) <= 630.0 + 0.01            # at most one step's rise (plant/charger.py)
    assert not any(r[4] for r in rows) and plant.out.battery.soc_clamps == 0
    assert plant.out.battery.soc > 0.999                        # it did charge to (nearly) full


@pytest.mark.slow
def test_shore_charge_500A_from_soc_099_trips_at_full():
    """The same with a shore charger whose own limit is set for another pack (700 V): the pack is full after
    (1 - 0.99) Q / 500 A = 72 s; the contactor opens with SOC_HIGH within the debounce (the voltage,
    ~634 V, is still inside the 640 V trip), the SOC never exceeds 1, and every reclose that meets the
    same charge trips again."""
    plant, rows = _charge_500A(P.replace(**{"charger.v_max": 700.0, "charger.v_trip_margin": 100.0}))
    assert max(r[1] for r in rows) <= 1.0
    first = next(r for r in rows if r[4])
    t_full = (1.0 - 0.99) * Q_AS / 500.0
    # the charger's 0.5 s contactor closing and its 0.5 s current lag delay the full point by about 1 s
    assert t_full < first[0] < t_full + 2.0 + P.protection.batt_delay_s, first
    assert first[5] == BATT_FAULT_SOC_HIGH and first[1] == pytest.approx(1.0, abs=1e-9)
    assert first[2] < 640.0                                     # the voltage window alone would not trip
    pr = plant.out.protection
    assert pr.battery_fault_last == BATT_FAULT_SOC_HIGH
    assert pr.trips["battery"] >= 2                       # the misbehaving charge retried after each reclose
    # the charge forced past full is bounded by the debounce of each episode (500 A x (delay + a step))
    b = plant.out.battery
    assert b.soc_clamps > 0
    assert -b.charge_clamp_C <= pr.trips["battery"] * 500.0 * (P.protection.batt_delay_s + 2 * DT) + 1e-6
    assert any(not r[3] for r in rows)


@pytest.mark.slow
def test_hotel_load_60kW_from_soc_001_trips_at_empty():
    """A supervisor that never sheds load: a 60 kW hotel load from SOC 0.01 (the audit's case reached
    SOC -0.024 at 477 V, above the 470 V voltage trip). The contactor opens with SOC_LOW as the pack
    reaches empty; the SOC never goes below 0. Time to empty by hand: 60 kW / 0.93 (islanding, ch. 5.2.5)
    / eta_DC/DC (0.95..0.985) at about 480 V is 132..138 A, i.e. 0.01 Q / I = 261..273 s."""
    plant = KlitsaPlant(P, dynamics="prescribed", soc0=0.01)
    inp = PlantIn(hotel_ac_w=60e3, berth=True, prescribed_speed=0.0)
    rows = _run(plant, inp, 600.0)
    assert min(r[1] for r in rows) >= 0.0
    first = next(r for r in rows if r[4])
    assert first[5] == BATT_FAULT_SOC_LOW and first[1] == pytest.approx(0.0, abs=1e-9)
    i_lo, i_hi = 60e3 / 0.93 / 0.985 / 490.0, 60e3 / 0.93 / 0.95 / 475.0
    assert 0.01 * Q_AS / i_hi - 5.0 < first[0] < 0.01 * Q_AS / i_lo + 5.0, first
    assert plant.out.protection.battery_fault_last == BATT_FAULT_SOC_LOW


@pytest.mark.parametrize("soc0, current", [(0.905, -5000.0), (0.102, 3000.0)])
def test_battery_model_alone_clamps_soc(soc0, current):
    """The battery model driven alone (no protection): 5C charge from 0.905 / 3C discharge from 0.102 for
    600 s. The SOC stops at the edge (after 68.4 s / 122.4 s); the charge beyond it is counted exactly (Coulomb count by hand),
    its OCV energy at the edge's held OCV (630 V full, 480 V empty: Table 18 window x 3); the energy
    identity terminal = OCV energy - losses - RC storage still holds."""
    b = Battery(P.battery, soc0=soc0)
    o = None
    for _ in range(600):
        o = b.step(1.0, BatteryIn(current, True))
        assert 0.0 <= o.soc <= 1.0
    edge = 1.0 if current < 0 else 0.0
    assert o.soc == edge
    q_passed = current * 600.0                            # + = discharge
    q_moved = (soc0 - edge) * Q_AS                        # charge that changed the SOC
    assert o.charge_clamp_C == pytest.approx(q_passed - q_moved, rel=1e-9)
    v_edge = 630.0 if current < 0 else 480.0
    assert o.energy_clamp_J == pytest.approx(o.charge_clamp_C * v_edge, rel=1e-9)
    t_edge = abs(q_moved / current)                       # s until the edge
    assert o.soc_clamps == 600 - int(t_edge)              # every later step clamps (t_edge not integral)
    assert o.energy_out_J == pytest.approx(o.energy_ocv_J - o.energy_loss_J - o.energy_rc_J,
                                           abs=1e-9 * abs(o.energy_ocv_J))

