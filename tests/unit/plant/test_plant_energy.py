"""Energy conservation of the whole electrical plant (issue 3) and the charger + battery + charge
controller in-process through KlitsaPlant.

The closed loop here is written out in the test (KlitsaPlant + the three controllers, no runner): a
scenario with traction, regeneration (the motors are slowed to idle while the ship, prescribed, still
moves: the propellers windmill and the drives brake), a hotel load with an equipment peak, and a shore
rapid charge in berth. The balance is summed step by step from the components' instantaneous outputs
(power x dt), independently of the plant's own cumulative bookkeeping (`energy_residual()`), which must
agree with it.
"""
from __future__ import annotations


import pytest

from controllers.charge import (CHARGE_FULL, CHARGE_RAPID, MODE_CC, MODE_COMPLETE, MODE_CV, ChargeController,
                                ChargeIn)
from controllers.drive import DriveController, DriveCtrlIn
from controllers.load_sharing import LoadSharingController, LoadSharingIn
from plant.klitsa import KlitsaPlant, PlantIn
from plant.params import load

P = load("klitsa")
DRIVE_EVERY, CHG_EVERY = 1, 10        # controller periods 10 ms / 100 ms at the 10 ms plant step (DBC)


def _ramp(t, t0, t1, a, b):
    if t <= t0:
        return a
    if t >= t1:
        return b
    return a + (b - a) * (t - t0) / (t1 - t0)


def scenario(t: float) -> dict:
    """Push-back at idle, ramp to 1400 rpm with the ship accelerating to 3.9 m/s (prescribed), hold; at
    120 s the clutches open and the motors are braked 1400 -> 200 rpm in 0.6 s (regeneration: the rotor
    inertia is braked electrically; with the clutch in, the propeller load and the 28 kW damping floor
    absorb a ramp-down and the drives never regenerate), then back to idle 650 rpm declutched while the
    ship coasts to the berth (175 s); shore connected at 180 s with a rapid-charge request."""
    if t < 120.0:
        rpm = _ramp(t, 5.0, 60.0, 650.0, 1400.0)
    elif t < 125.0:
        rpm = _ramp(t, 120.0, 120.6, 1400.0, 200.0)
    else:
        rpm = _ramp(t, 125.0, 130.0, 200.0, 650.0)
    u = _ramp(t, 5.0, 80.0, 0.0, 3.9) if t < 126.0 else _ramp(t, 126.0, 175.0, 3.9, 0.0)
    hotel = 11.6e3 + (28e3 if 90.0 <= t < 100.0 else 0.0)     # mean 11.6 kW + an equipment peak
    berth = t >= 175.0
    return dict(rpm=rpm, u=-u, hotel=hotel, berth=berth, shore=t >= 180.0, charge=t >= 180.0,
                clutch=t < 120.0)


class Loop:
    """KlitsaPlant + load sharing + charge + two drive controllers at a 10 ms plant step."""

    def __init__(self, soc0: float, dt: float = 0.01, charge_mode: int = CHARGE_RAPID):
        self.dt = dt
        self.plant = KlitsaPlant(P, dynamics="prescribed", soc0=soc0)
        self.plant.reset_ship(motor_speed_rpm=(650.0, 650.0))
        self.ls = LoadSharingController(P.ctrl_converter)
        self.cc = ChargeController(P.ctrl_charge, P.battery)
        self.dc = (DriveController(P.ctrl_drive), DriveController(P.ctrl_drive))
        self.inp = PlantIn()
        self.k = 0
        self.charge_mode = charge_mode
        self.chg = None

    def step(self, sc: dict):
        k, dt, inp, out = self.k, self.dt, self.inp, self.plant.out
        b, g, c = out.battery, out.grid, out.charger
        if sc.get("drives", True):
            idr, iqr = [0.0, 0.0], [0.0, 0.0]
            en = [False, False]
            for j in (0, 1):
                co = self.dc[j].step(dt, DriveCtrlIn(speed_ref_rpm=sc["rpm"], speed_rpm=out.ship.motor_speed_rpm[j],
                                                     v_dc=g.v_bus, enable=True))
                idr[j], iqr[j], en[j] = co.id_ref, co.iq_ref, co.enable
            inp.id_ref, inp.iq_ref, inp.drive_enable = tuple(idr), tuple(iqr), tuple(en)
        else:
            inp.drive_enable = (False, False)
        if k % CHG_EVERY == 0:
            co = self.chg = self.cc.step(CHG_EVERY * dt, ChargeIn(
                shore_connected=c.connected, request=sc["charge"], charge_mode=self.charge_mode, v_batt=b.v_term,
                i_batt=b.current, contactor_closed=c.contactor_closed, i_avail=c.i_avail))
            inp.charger_contactor_req, inp.charger_i_ref, inp.charger_v_limit = co.contactor_req, co.i_ref, co.v_limit
        p_meas = out.drives[0].p_dc + out.drives[1].p_dc + out.islanding.p_dc
        lo = self.ls.step(dt, LoadSharingIn(p_meas=p_meas, v_batt=b.v_term, i_batt_max_discharge=b.i_max_discharge,
                                            i_batt_max_charge=b.i_max_charge, i_charger=c.i_out))
        inp.conv_enable = lo.enables
        inp.v_set, inp.i_lim_discharge, inp.i_lim_charge = lo.v_set, lo.i_lim_discharge, lo.i_lim_charge
        c_in = sc.get("clutch", True)
        inp.clutch = (c_in, c_in)
        inp.hotel_ac_w = sc["hotel"]
        inp.prescribed_speed = sc["u"]
        inp.berth = sc["berth"]
        inp.shore_connected = sc["shore"]
        self.k += 1
        return self.plant.step(dt, inp)


def _mag_energy(drive) -> float:
    """Magnetic energy of the machine inductances, 3/2 (Ld i_od^2 + Lq i_oq^2) / 2 (eq. 5-19 'stored')."""
    iod, ioq = drive.x[0], drive.x[1]
    return 0.75 * (drive.Ld * iod * iod + drive.Lq * ioq * ioq)


@pytest.fixture(scope="module")
def run():
    return run_scenario()


def run_scenario() -> dict:
    """260 s of the scenario at 10 ms, summed step by step from the component outputs."""
    lp = Loop(soc0=0.9)
    dt = lp.dt
    acc = dict(batt=0.0, batt_abs=0.0, chg=0.0, shaft=0.0, drive_loss=0.0, drive_st=0.0, hotel=0.0, isl_loss=0.0,
               conv_loss=0.0, bus_dW=0.0, chop=0.0, unserved=0.0, regen=0.0, conv_buck=0.0, ocv=0.0, batt_loss=0.0,
               hotel_dc=0.0)
    drv = [dict(dc=0.0, shaft=0.0, loss=0.0, st=0.0, dc_abs=0.0) for _ in (0, 1)]
    conv_resid, conv_abs = 0.0, 0.0
    bus_resid = 0.0
    w_mag0 = [_mag_energy(d) for d in lp.plant.drives]
    e_rc0 = lp.plant.out.battery.energy_rc_J
    modes = []
    for _ in range(26000):
        o = lp.step(scenario(lp.k * dt))
        b, c, g, io = o.battery, o.charger, o.grid, o.islanding
        pb = b.v_term * b.current
        acc["batt"] += pb * dt
        acc["batt_abs"] += abs(pb) * dt
        acc["ocv"] += b.v_oc * b.current * dt
        acc["batt_loss"] += b.p_loss * dt
        acc["chg"] += c.p_out * dt
        for j, d in enumerate(o.drives):
            loss = d.p_copper + d.p_iron + d.p_inverter
            acc["shaft"] += d.p_mech * dt
            acc["drive_loss"] += loss * dt
            acc["drive_st"] += d.p_stored * dt
            if d.p_dc < 0.0:
                acc["regen"] += -d.p_dc * dt
            dj = drv[j]
            dj["dc"] += d.p_dc * dt
            dj["dc_abs"] += abs(d.p_dc) * dt
            dj["shaft"] += d.p_mech * dt
            dj["loss"] += loss * dt
            dj["st"] += d.p_stored * dt
        acc["hotel"] += o.hotel_ac_w * dt
        acc["hotel_dc"] += io.p_dc * dt
        acc["isl_loss"] += io.p_loss * dt
        acc["conv_loss"] += g.p_loss * dt
        acc["bus_dW"] += g.dW
        acc["chop"] += g.p_chopper * dt
        acc["unserved"] += g.p_unserved * dt
        if g.p_batt_side < 0.0:
            acc["conv_buck"] += -g.p_batt_side * dt
        # each converter: battery side = bus side + loss (per step)
        for cv in (g.conv1, g.conv2):
            conv_resid += (cv.p_in - cv.p_out - cv.p_loss) * dt
            conv_abs += abs(cv.p_in) * dt
        # the 750 V bus node: converters in = drives + islanding + capacitor + chopper - unserved
        bus_resid += (g.p_conv - o.drives[0].p_dc - o.drives[1].p_dc - io.p_dc - g.p_chopper + g.p_unserved) * dt \
            - g.dW
        if lp.chg is not None and (not modes or modes[-1] != lp.chg.mode):
            modes.append(lp.chg.mode)
    acc["w_mag"] = [_mag_energy(d) - w0 for d, w0 in zip(lp.plant.drives, w_mag0)]
    acc["e_rc"] = lp.plant.out.battery.energy_rc_J - e_rc0
    return dict(lp=lp, acc=acc, drv=drv, conv=(conv_resid, conv_abs), bus=bus_resid, modes=modes)


@pytest.mark.slow
def test_scenario_covers_traction_regen_hotel_and_charge(run):
    a = run["acc"]
    assert a["shaft"] > 5 * 3.6e6                       # > 5 kWh of traction at the shafts
    assert a["regen"] > 2e3                             # the drives regenerated (braking the rotors)
    assert a["conv_buck"] > 0.0                         # power flowed back through the converters (buck)
    assert a["hotel"] > 11.6e3 * 200                    # hotel served all along
    assert a["chg"] > 5 * 3.6e6                         # > 5 kWh from shore
    assert MODE_CC in run["modes"]


@pytest.mark.slow
def test_whole_plant_balance_step_by_step(run):
    """battery terminal energy + charger energy = shaft + all losses + storage changes (within 0.5 %)."""
    a = run["acc"]
    src = a["batt"] + a["chg"]
    sink = (a["shaft"] + a["drive_loss"] + a["drive_st"] + a["hotel"] + a["isl_loss"] + a["conv_loss"] + a["bus_dW"]
            + a["chop"] - a["unserved"])
    throughput = a["batt_abs"] + a["chg"]
    assert abs(src - sink) < 0.005 * throughput, (src / 3.6e6, sink / 3.6e6, throughput / 3.6e6)
    # hotel through the islanding converter at its constant 93 % (ch. 5.2.5)
    assert a["hotel"] / a["hotel_dc"] == pytest.approx(P.hotel.eta_islanding, rel=1e-6)
    # battery: chemical (OCV) energy = terminal + internal loss + RC storage
    assert a["ocv"] == pytest.approx(a["batt"] + a["batt_loss"] + a["e_rc"], abs=0.005 * throughput)
    # the plant's own cumulative bookkeeping agrees with the step-by-step sum
    resid, ref = run["lp"].plant.energy_residual()
    assert abs(resid) < 0.005 * ref
    e = run["lp"].plant.energy
    assert e.battery_out + e.charger_out == pytest.approx(src, rel=0.005)
    assert sum(e.motor_shaft) == pytest.approx(a["shaft"], rel=1e-9)
    assert e.battery_loss == pytest.approx(a["batt_loss"], rel=0.005)


@pytest.mark.slow
def test_each_drive_dc_equals_shaft_plus_losses_plus_stored(run):
    for j, d in enumerate(run["drv"]):
        assert d["dc"] == pytest.approx(d["shaft"] + d["loss"] + d["st"], abs=0.005 * d["dc_abs"])
        # the stored term integrates to the change of the magnetic energy (independent of p_stored)
        assert d["st"] == pytest.approx(run["acc"]["w_mag"][j], abs=1e-4 * d["dc_abs"] + 50.0)
        # losses are a plausible share of the DC energy (drive efficiency 80-98 % over this cycle)
        assert 0.02 * d["dc_abs"] < d["loss"] < 0.2 * d["dc_abs"]


@pytest.mark.slow
def test_converters_battery_side_equals_bus_side_plus_loss(run):
    resid, through = run["conv"]
    assert abs(resid) < 1e-6 * through
    a = run["acc"]
    assert abs(run["bus"]) < 0.005 * (a["batt_abs"] + a["chg"])
    # losses are what a > 97 % converter gives (ch. 5.2.2), well below 5 % of the throughput
    assert 0.0 < a["conv_loss"] < 0.05 * through


def test_full_cccv_through_klitsa_plant():
    """Shore connected in berth with a full-charge request: CC at 5C until the battery reaches 630 V,
    then CV holding 630 V until the current falls below 0.5 A, charge complete, contactors open."""
    lp = Loop(soc0=0.8, dt=0.05, charge_mode=CHARGE_FULL)
    sc = dict(rpm=0.0, u=0.0, hotel=11.6e3, berth=True, shore=True, charge=True, drives=False)
    v_lim = P.ctrl_charge.v_limit
    i_set = ChargeController(P.ctrl_charge, P.battery).i_set
    hist = []
    t_cv = None
    mode_prev = None
    for _ in range(int(3000 / lp.dt)):
        o = lp.step(sc)
        m = lp.chg.mode
        hist.append((lp.k * lp.dt, m, o.battery.v_term, -o.battery.current, o.charger.contactor_closed, o.battery.soc))
        if m == MODE_CV and t_cv is None:
            t_cv = len(hist) - 1
            assert mode_prev == MODE_CC                   # CC -> CV, nothing in between
        mode_prev = m
        if lp.chg.done and not o.charger.contactor_closed:
            break
    assert t_cv is not None, "never entered CV"
    cc = [h for h in hist if h[1] == MODE_CC]
    # CC: the battery charge current settles at the 5C setpoint, or at what the 2.76 MW rating leaves
    # once the charger also carries the hotel load (Table 29: 2.76 MW = 5000 A x 552 V nominal, so near
    # 600 V the power rating binds): i = min(5000, 2.76 MW / v) - i_hotel
    p_max, i_max = P.charger.p_max, P.charger.i_max
    for h in cc[int(10.0 / lp.dt)::200]:                 # past the closing + 1 s PI transient, every 10 s
        t, _, v, i_chg, _, _ = h
        i_exp = min(i_set, min(i_max, p_max / v) - 11.6e3 / P.hotel.eta_islanding / v / 0.8)   # DC/DC >= 80 % at 4 % load
        i_exp_hi = min(i_set, min(i_max, p_max / v) - 11.6e3 / P.hotel.eta_islanding / v)
        assert i_exp - 0.01 * i_set < i_chg < i_exp_hi + 0.01 * i_set, (t, v, i_chg, i_exp, i_exp_hi)
    # the transition happens at the voltage limit: just before it v_term is within 1 % below 630 V
    v_before = hist[t_cv - 1][2]
    assert 0.99 * v_lim <= v_before <= v_lim + 2.0
    # CV: voltage held at the limit (no overshoot beyond the trip margin), current decays
    cv = [h for h in hist if h[1] == MODE_CV]
    assert max(h[2] for h in cv) < v_lim + P.ctrl_charge.v_trip_margin
    assert max(h[3] for h in cv) <= hist[t_cv - 1][3] + 0.01 * i_set    # no wind-up spike at the mode change
    v_cv = [h[2] for h in cv[len(cv) // 10:]]
    assert max(abs(v - v_lim) for v in v_cv) < 2.0
    # the end: complete, contactors open, current < 0.5 A just before, SOC near full (ch. 5.2.4)
    assert lp.chg.mode == MODE_COMPLETE and lp.chg.charge_complete
    assert not hist[-1][4]
    last_cv = cv[-1]
    assert abs(last_cv[3]) < P.ctrl_charge.i_cutoff + 1.0
    assert hist[-1][5] > 0.97
    # a full charge ends below SOC 1 (OCV(1) = 630 V is only reached at zero current): the SOC window of
    # the protection (trip at SOC >= 1 while charging) and the battery's SOC clamp never act
    assert sum(lp.plant.out.protection.trips.values()) == 0
    # the charger's output voltage limit (plant/charger.py) holds the node at 630 V: above it at most by the
    # rise of the pack's Thevenin voltage within one step, dt x I x (dOCV/dSOC / Q + 1/C1 + 1/C2) with the
    # Table 15 values at the top of the table (pack: C x 20/3, OCV slope to 630 V at SOC 1)
    b = P.battery
    rate = max(h[3] for h in hist) * ((630.0 - 3 * b.ocv_table[-1]) / (1.0 - b.soc_table[-1]) / 3.6e6
                                      + 3 / (20 * b.c1_table[-1]) + 3 / (20 * b.c2_table[-1]))
    assert max(h[2] for h in hist) <= v_lim + lp.dt * rate
    assert lp.plant.out.battery.soc_clamps == 0 and max(h[5] for h in hist) < 1.0
