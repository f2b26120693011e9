"""Physical protections of the plant (plant/protection.py): each one provoked on the pure KlitsaPlant,
its action and its recovery (with the stated hysteresis); the flags as the plant node publishes them."""
from __future__ import annotations

import can
import pytest

from plant.klitsa import KlitsaPlant, PlantIn
from plant.params import load
from plant.protection import BATT_FAULT_OVERCURRENT_CHG, BATT_FAULT_OVERVOLTAGE

DT = 0.01


def run(plant, inp, seconds, until=None):
    for _ in range(int(round(seconds / DT))):
        o = plant.step(DT, inp)
        if until is not None and until(o):
            return o
    return plant.out


@pytest.fixture(scope="module")
def params():
    return load("klitsa")


def charging_input(i_ref=5000.0, v_limit=630.0):
    return PlantIn(shore_connected=True, charger_contactor_req=True, charger_i_ref=i_ref, charger_v_limit=v_limit,
                   berth=True, prescribed_speed=0.0)


def test_battery_overvoltage_opens_contactor(params):
    """A nearly full pack (SOC 0.99) charged at 5C by a charger whose own voltage limit and over-voltage
    backup are out of action (limit 700 V, margin 100 V): the terminal voltage passes 630 + 10 V (the
    5000 A x R0 drop alone is ~36 V) before the pack is full, the battery contactor opens (latched) with
    the over-voltage code, and recloses only after batt_reclose_s with the voltage back inside 630 V (10 V
    hysteresis)."""
    p = params.replace(**{"charger.v_trip_margin": 100.0, "charger.v_max": 700.0})
    q = p.protection
    plant = KlitsaPlant(p, dynamics="prescribed", soc0=0.99)
    inp = charging_input(v_limit=700.0)
    o = run(plant, inp, 10.0, until=lambda o: o.protection.battery_trip)
    assert o.protection.battery_trip, f"no trip, v_term {o.battery.v_term:.1f} V"
    assert o.protection.battery_fault == BATT_FAULT_OVERVOLTAGE
    v_trip = 3 * p.battery.module_v_max + q.batt_v_margin
    assert o.protection.trips["battery"] == 1
    o = plant.step(DT, inp)
    assert not o.battery.contactor_closed and o.battery.current == 0.0
    # the charger keeps trying: the contactor stays open; withdraw the charge and wait for the reclose
    inp.charger_contactor_req, inp.charger_i_ref = False, 0.0
    o = run(plant, inp, q.batt_reclose_s - 0.5)
    assert o.protection.battery_trip, "reclosed before batt_reclose_s"
    o = run(plant, inp, 1.0)
    assert not o.protection.battery_trip and o.battery.contactor_closed
    assert o.protection.battery_fault == 0 and o.protection.battery_fault_last == BATT_FAULT_OVERVOLTAGE
    assert o.battery.v_term <= v_trip - q.batt_v_hyst + 1e-6


def test_battery_overcurrent_opens_contactor(params):
    """Charge current above the trip setting (set to 2000 A here, below the 5000 A charge) opens the
    contactor after the debounce, not before."""
    p = params.replace(**{"protection.batt_i_chg_trip": 2000.0})
    plant = KlitsaPlant(p, dynamics="prescribed", soc0=0.5)
    inp = charging_input()
    t_over = None
    for k in range(500):
        o = plant.step(DT, inp)
        if t_over is None and -o.battery.current > 2000.0:
            t_over = plant.t
        if o.protection.battery_trip:
            break
    assert o.protection.battery_trip and o.protection.battery_fault == BATT_FAULT_OVERCURRENT_CHG
    assert plant.t - t_over >= p.protection.batt_delay_s - DT - 1e-9


def test_dcbus_undervoltage_trips_and_restarts_converters(params):
    """Both converters disabled under a 200 kW drive load: the bus collapses, the converters trip
    (FAULT) below 562.5 V; after bus_retry_s they restart and hold 750 V again once enabled."""
    from plant import dcdc
    plant = KlitsaPlant(params, dynamics="prescribed", soc0=0.8)
    inp = PlantIn(conv_enable=(False, False), hotel_ac_w=150e3)
    o = run(plant, inp, 5.0, until=lambda o: o.protection.conv_trip)
    assert o.protection.conv_trip, f"bus {o.grid.v_bus:.1f} V, no trip"
    assert o.protection.trips["dcbus"] == 1
    o = plant.step(DT, inp)
    assert o.grid.conv1.mode == dcdc.FAULT and o.grid.conv2.mode == dcdc.FAULT
    inp.conv_enable = (True, False)
    o = run(plant, inp, params.protection.bus_retry_s - 0.1)
    assert o.protection.conv_trip, "restarted before bus_retry_s"
    o = run(plant, inp, 3.0)
    assert not o.protection.conv_trip
    assert abs(o.grid.v_bus - 750.0) < 10.0
    assert o.protection.trips["dcbus"] == 1


def test_dcbus_overvoltage_trips_converters(params):
    """A bus set-point of 950 V (a bad command) drives the bus past 862.5 V: the converters trip."""
    plant = KlitsaPlant(params, dynamics="prescribed", soc0=0.8)
    inp = PlantIn(v_set=950.0, hotel_ac_w=20e3)
    o = run(plant, inp, 10.0, until=lambda o: o.protection.conv_trip)
    assert o.protection.conv_trip
    assert o.grid.v_bus > params.protection.bus_v_ov_trip - 5.0


def test_motor_overspeed_trips_drive(params):
    """Motor 1 at 2600 rpm (> 2475 rpm): drive 1 disabled (no current), drive 2 untouched; it may
    restart only below 2250 rpm after drive_reset_s."""
    plant = KlitsaPlant(params, dynamics="prescribed", soc0=0.8)
    plant.reset_ship(motor_speed_rpm=(2600.0, 1000.0), clutch=(False, True))
    inp = PlantIn(id_ref=(0.0, 0.0), iq_ref=(200.0, 200.0), drive_enable=(True, True), clutch=(False, True))
    o = plant.step(DT, inp)
    assert o.protection.drive_trip == (True, False)
    o = plant.step(DT, inp)
    assert o.drives[0].iq == 0.0 and abs(o.drives[1].iq) > 0.0
    for _ in range(int(2.0 * params.protection.drive_reset_s / DT)):   # held at 2300 rpm
        plant.reset_ship(motor_speed_rpm=(2300.0, 1000.0), clutch=(False, True))
        o = plant.step(DT, PlantIn(clutch=(False, True)))
    assert o.protection.drive_trip[0], "reset above the 2250 rpm hysteresis"
    plant.reset_ship(motor_speed_rpm=(1000.0, 1000.0), clutch=(False, True))
    o = plant.step(DT, PlantIn(clutch=(False, True)))
    assert o.protection.drive_trip == (False, False)
    assert o.protection.trips["overspeed"] == 1


def test_charger_overcurrent_opens_contactors(params):
    """Charger output above its over-current setting (3000 A here, charging at 5000 A): the charger
    contactors open; cleared when the contactor request is withdrawn."""
    p = params.replace(**{"protection.chg_i_trip": 3000.0})
    plant = KlitsaPlant(p, dynamics="prescribed", soc0=0.5)
    inp = charging_input()
    o = run(plant, inp, 10.0, until=lambda o: o.protection.charger_trip)
    assert o.protection.charger_trip
    o = run(plant, inp, 0.5)
    assert not o.charger.contactor_closed and o.charger.i_out == 0.0
    inp.charger_contactor_req = False
    o = plant.step(DT, inp)
    assert not o.protection.charger_trip


def test_no_trip_in_normal_operation(params):
    """The settings sit outside the operating windows: an ordinary 5C rapid charge from SOC 0.5 and a
    300 kW bus load do not trip anything."""
    plant = KlitsaPlant(params, dynamics="prescribed", soc0=0.5)
    o = run(plant, charging_input(), 5.0)
    o = run(plant, PlantIn(hotel_ac_w=150e3), 5.0)
    assert sum(o.protection.trips.values()) == 0


def test_protection_flags_in_status_messages():
    """The plant node publishes the trips: Batt_Limits.ContactorState FAULT, Drv1_Status.Fault,
    Chg_Status.Fault, Conv1Mode/Conv2Mode FAULT, and counts them in the summary's faults."""
    from rt.frames.codec import Codec
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    bus = can.Bus(interface="virtual", channel="prot-flags", receive_own_messages=False)
    try:
        node = PlantNode(bus, PlantNodeConfig(profile="LP1", mode="realtime", progress=False, control=False))
        pr = node.plant.protection.out
        pr.battery_trip, pr.drive_trip, pr.conv_trip = True, (True, False), True
        pr.trips["battery"] += 1
        node.apply_commands()
        node.physics_step()          # the converter trip acts on this step
        pr.charger_trip = True       # (cleared by the step: no contactor request here)
        c = Codec()
        sig = {n: c.decode(c.encode(n, node._signals(n), clamp=True)).signals
               for n in ("Batt_Limits", "Drv1_Status", "Drv2_Status", "Chg_Status", "DcBus_Status")}
        assert sig["Batt_Limits"]["ContactorState"] == 3
        assert sig["Drv1_Status"]["Fault"] == 1 and sig["Drv2_Status"]["Fault"] == 0
        assert sig["Chg_Status"]["Fault"] == 1
        assert sig["DcBus_Status"]["Conv1Mode"] == 3 and sig["DcBus_Status"]["Conv2Mode"] == 3
        s = node.fault_summary()
        assert s["protection"]["battery_open"] and s["protection"]["trips"]["battery"] >= 1
        assert node.faults["protection_trips"] >= 1
    finally:
        bus.shutdown()
