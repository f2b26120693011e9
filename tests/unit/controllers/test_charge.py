"""Shore charger + battery + CC/CV charge controller in-process (thesis ch. 5.2.4, Table 29, Figs. 88-91).

The loop wires the three models as on the ship: the charger sits at the battery terminals in parallel
with the battery, so battery current = i_load - charger i_out (+ = discharge).  Figures asserted come
from the thesis (630 V cut-off, 5C = 5000 A, 2.76 MW, 0.5 A CV cut-off) or from physics computed here.
"""
import numpy as np
import pytest

from controllers import charge as cc
from controllers.charge import CHARGE_FULL, CHARGE_RAPID, ChargeController, ChargeIn
from plant.battery import Battery, BatteryIn
from plant.charger import ChargerIn, ShoreCharger
from plant.params import load

P = load("klitsa")
V_LIM, I_5C, P_MAX, I_CUT = 630.0, 5000.0, 2.76e6, 0.5     # Table 29, ch. 5.2.4


def discharged_battery():
    """1C for 3000 s from 100 %, rest until the charger is engaged at 3200 s (thesis Figure 90)."""
    b = Battery(P.battery, soc0=1.0)
    for _ in range(3000):
        o = b.step(1.0, BatteryIn(1000.0, True))
    for _ in range(200):
        o = b.step(1.0, BatteryIn(0.0, True))
    return b, o


def run_charge(charge_mode, i_set=None, dt=0.1, i_load=0.0, t_max=6000.0, shore_off_at=None,
               ctrl=None):
    b, bo = discharged_battery()
    ch = ShoreCharger(P.charger)
    ctl = ctrl or ChargeController(P.ctrl_charge, P.battery)
    co = ch.step(dt, ChargerIn(True, False, 0.0, V_LIM, i_load, bo.v_term))
    rows, t = [], 0.0
    start = (bo.soc, bo.energy_out_J, bo.energy_ocv_J, bo.energy_loss_J)
    while t < t_max:
        shore = shore_off_at is None or t < shore_off_at
        o = ctl.step(dt, ChargeIn(shore, True, charge_mode, bo.v_term, bo.current,
                                  co.contactor_closed, co.i_avail, i_set))
        co = ch.step(dt, ChargerIn(shore, o.contactor_req, o.i_ref, o.v_limit, i_load, bo.v_term))
        bo = b.step(dt, BatteryIn(i_load - co.i_out, True))
        t += dt
        rows.append((t, o.state, o.mode, o.i_ref, co.i_out, bo.v_term, bo.soc, bo.current,
                     co.contactor_closed, o.contactor_req, co.i_avail, bo.p_terminal, bo.v_oc,
                     bo.p_loss, co.p_out, int(o.charge_complete), int(o.done)))
        if o.done or o.fault:
            for _ in range(5):                   # a few more steps to see the latched outputs
                o = ctl.step(dt, ChargeIn(shore, True, charge_mode, bo.v_term, bo.current,
                                          co.contactor_closed, co.i_avail, i_set))
                co = ch.step(dt, ChargerIn(shore, o.contactor_req, o.i_ref, o.v_limit, i_load, bo.v_term))
                bo = b.step(dt, BatteryIn(i_load - co.i_out, True))
            break
    cols = ("t state mode i_ref i_out v soc i_batt closed req i_avail p_term v_oc p_loss p_chg "
            "complete done").split()
    a = np.array(rows, dtype=float)
    return {c: a[:, k] for k, c in enumerate(cols)}, o, co, bo, b, start


@pytest.fixture(scope="module")
def rapid():
    return run_charge(CHARGE_RAPID)


@pytest.fixture(scope="module")
def full5c():
    return run_charge(CHARGE_FULL, dt=0.2)


def first(mask):
    return int(np.argmax(mask))


def test_mode_constants_match_dbc():
    assert (cc.MODE_OFF, cc.MODE_CC, cc.MODE_CV, cc.MODE_COMPLETE, cc.MODE_FAULT) == (0, 1, 2, 3, 4)
    import dbc
    if not dbc.HIL.exists():
        pytest.skip("dbc/beips_hil.dbc not present")
    cantools = pytest.importorskip("cantools")
    db = cantools.database.load_file(str(dbc.HIL))
    modes = {str(v): int(k) for k, v in db.get_message_by_name("Chg_Cmd").get_signal_by_name("Mode").choices.items()}
    assert modes == {"OFF": cc.MODE_OFF, "CC": cc.MODE_CC, "CV": cc.MODE_CV,
                     "COMPLETE": cc.MODE_COMPLETE, "FAULT": cc.MODE_FAULT}
    req = {str(v): int(k) for k, v in
           db.get_message_by_name("Helm_ShoreCmd").get_signal_by_name("ChargeModeReq").choices.items()}
    assert req == {"NONE": cc.CHARGE_NONE, "RAPID": cc.CHARGE_RAPID, "FULL": cc.CHARGE_FULL}


def test_contactor_sequencing_before_current(rapid):
    r = rapid[0]
    k_cc = first(r["state"] == cc.ST_CC)
    # no current reference before the contactors are closed; closing takes t_close
    assert np.all(r["i_ref"][:k_cc] == 0.0) and np.all(r["i_out"][:k_cc] == 0.0)
    assert r["t"][k_cc] == pytest.approx(P.charger.t_close, abs=0.11)
    assert r["closed"][k_cc] == 1.0 and r["req"][0] == 1.0


def test_rapid_mode_stops_at_630V_and_opens_contactors(rapid):
    r, o, co, bo, b, (soc0, *_) = rapid
    k_end = first(r["state"] == cc.ST_OPENING)
    assert np.all(r["mode"][first(r["state"] == cc.ST_CC):k_end] == cc.MODE_CC)
    v_cut = r["v"][k_end - 1]                      # battery voltage the controller saw
    assert V_LIM <= v_cut < V_LIM + 0.1            # cut-off at the limit (one 0.1 s step of rise)
    assert np.all(r["v"][:k_end - 1] < V_LIM)      # ... and not before
    assert r["v"].max() < V_LIM + 0.1              # no overshoot after the cut-off (current ramps down)
    assert o.done and not o.charge_complete and o.mode == cc.MODE_OFF
    assert not o.contactor_req and not co.contactor_closed and co.i_out == 0.0
    assert r["t"][-1] - r["t"][k_end] < P.ctrl_charge.t_open_timeout + 0.5
    # charger ratings (Table 29): i_out <= min(5000 A, 2.76 MW / v), v = the voltage the charger was
    # given this step (the battery voltage of the previous step)
    lim = np.minimum(I_5C, P_MAX / r["v"][:-1])
    assert np.all(r["i_out"][1:] <= lim * (1 + 1e-9) + 1e-6)
    assert np.all(r["p_chg"] <= P_MAX * 1.001)
    soc_cut = r["soc"][k_end]
    t_cc = r["t"][k_end] - r["t"][first(r["state"] == cc.ST_CC)]
    print(f"\nrapid (charger in loop, 2.76 MW limit): cut-off SOC {soc_cut:.3f} (thesis ~0.92), "
          f"dSOC {soc_cut - soc0:.3f} (thesis ~0.75), CC time {t_cc / 60:.2f} min (thesis ~8), "
          f"charge current at cut-off {-r['i_batt'][k_end - 1]:.0f} A (2.76 MW / 630 V = {P_MAX / V_LIM:.0f} A)")
    # above 552 V the power rating, not 5000 A, limits the charger (2.76 MW = 5000 A x 552 V)
    assert -r["i_batt"][k_end - 1] == pytest.approx(P_MAX / v_cut, rel=0.01)
    # Coulomb count: charge delivered equals the SOC gain
    q = -np.sum(r["i_batt"]) * 0.1
    assert bo.soc - soc0 == pytest.approx(q / 3.6e6, rel=1e-6)
    # a rapid charge latches DONE: no restart when the voltage relaxes below 630 V
    assert bo.v_term < V_LIM - 20.0


def test_cc_tracks_setpoint_with_load_carried_by_shore():
    """1C CC with 400 A of propulsion/hotel load on the battery node: the charger supplies load +
    charge current, the battery sees the setpoint."""
    r, o, co, bo, b, _ = run_charge(CHARGE_RAPID, i_set=1000.0, i_load=400.0, t_max=200.0)
    k = first(r["t"] > 60.0)
    assert np.allclose(-r["i_batt"][k:], 1000.0, atol=1.0)
    assert np.allclose(r["i_out"][k:], 1400.0, atol=1.0)
    assert np.all(-r["i_batt"] <= 1000.0 + 1.0)    # no overshoot of the setpoint


def test_full_cccv_5c_transition_bumpless_and_complete(full5c):
    r, o, co, bo, b, _ = full5c
    k_cv = first(r["state"] == cc.ST_CV)
    assert k_cv > 0
    # CC -> CV happens at the voltage limit
    assert V_LIM <= r["v"][k_cv - 1] < V_LIM + 0.2 and np.all(r["v"][:k_cv - 1] < V_LIM)
    # bumpless: the reference is continuous across the mode change (a PI restarted from zero would
    # drop it by ~4000 A; one that kept the wound-up current integrator would overshoot)
    u = r["i_ref"]
    i_cc = u[k_cv - 1]
    assert i_cc > 4000.0
    assert abs(u[k_cv] - i_cc) < 0.01 * I_5C
    assert np.max(np.abs(np.diff(u[k_cv - 1:]))[:-5]) < 0.01 * I_5C + 1e-9
    assert np.all(u[k_cv:] <= i_cc + 1.0)          # no wind-up spike after the change
    # CV holds the limit (after a few closed-loop time constants)
    k_end = first(r["state"] == cc.ST_OPENING)
    seg = r["v"][k_cv + 50:k_end]
    assert np.all(np.abs(seg - V_LIM) < 0.3)
    # full charge ends near 100 % with |I| < 0.5 A, charge-complete flag, contactors open
    assert abs(r["i_batt"][k_end - 1]) < I_CUT
    assert bo.soc > 0.995
    assert o.charge_complete and o.done and o.mode == cc.MODE_COMPLETE
    assert not o.contactor_req and not co.contactor_closed
    print(f"\nfull CC/CV 5C: CV at SOC {r['soc'][k_cv]:.3f} t={r['t'][k_cv]:.0f} s, complete at "
          f"SOC {r['soc'][k_end]:.4f} t={r['t'][k_end]:.0f} s")


def test_full_cccv_1c_like_thesis_fig91():
    r, o, co, bo, b, _ = run_charge(CHARGE_FULL, i_set=1000.0, dt=0.2)
    k_cv = first(r["state"] == cc.ST_CV)
    k_end = first(r["state"] == cc.ST_OPENING)
    assert V_LIM <= r["v"][k_cv - 1] < V_LIM + 0.2
    assert abs(r["i_ref"][k_cv] - 1000.0) < 10.0
    assert abs(r["i_batt"][k_end - 1]) < I_CUT and bo.soc > 0.995 and o.charge_complete
    # CV current decays roughly exponentially (OCV slope acting as a capacitance through R)
    i_cv = -r["i_batt"][k_cv + 100:k_end]
    assert np.all(np.diff(i_cv) < 1e-6)
    print(f"\nfull CC/CV 1C: CV at SOC {r['soc'][k_cv]:.3f}, complete SOC {r['soc'][k_end]:.4f} "
          f"after {r['t'][k_end] / 60:.0f} min")


def test_energy_bookkeeping_closed_loop(rapid):
    """Energy into the battery terminals = delta stored (integral OCV dQ) + losses within 0.5 %;
    and (no load) the charger output equals the battery terminal input."""
    r, o, co, bo, b, (soc0, e_out0, e_ocv0, e_loss0) = rapid
    dt = 0.1
    e_in = -np.sum(r["p_term"]) * dt
    e_stored = -np.sum(r["v_oc"] * r["i_batt"]) * dt
    e_loss = np.sum(r["p_loss"]) * dt
    e_chg = np.sum(r["p_chg"]) * dt
    assert e_in > 300 * 3.6e6
    assert e_in == pytest.approx(e_stored + e_loss, rel=0.005)
    assert e_chg == pytest.approx(e_in, rel=0.005)
    # the battery's exact counters agree with the sums over the outputs
    assert -(bo.energy_out_J - e_out0) == pytest.approx(e_in, rel=0.005)
    # stored energy also equals integral of OCV over the SOC gain (independent of the time series)
    s = np.linspace(soc0, bo.soc, 2001)
    e_ocv_soc = np.trapezoid([b.ocv(x) for x in s], s) * 3.6e6
    assert e_stored == pytest.approx(e_ocv_soc, rel=0.005)


def test_shore_loss_faults_and_opens():
    r, o, co, bo, b, _ = run_charge(CHARGE_FULL, t_max=60.0, shore_off_at=20.0)
    assert o.fault and o.mode == cc.MODE_FAULT and not o.contactor_req
    assert not co.contactor_closed and co.i_out == 0.0
    k = first(r["t"] > 20.0)
    assert np.all(r["i_out"][k + 1:] == 0.0)
    # withdrawing the request clears the fault
    ctl = ChargeController(P.ctrl_charge, P.battery)
    ctl.state = cc.ST_FAULT
    out = ctl.step(0.1, ChargeIn(True, False, CHARGE_FULL, 600.0, 0.0, False))
    assert out.state == cc.ST_IDLE and not out.fault


def test_anti_windup_when_charger_power_limited(rapid):
    r = rapid[0]
    k0, k1 = first(r["state"] == cc.ST_CC), first(r["state"] == cc.ST_OPENING)
    # the reference never exceeds what the charger reports available (clamped, integrator frozen)
    # (i_avail as reported by the charger on the previous step, i.e. what the controller saw)
    assert np.all(r["i_ref"][k0:k1] <= np.minimum(I_5C, r["i_avail"][k0 - 1:k1 - 1]) + 1e-9)
    # ... and it follows the falling power limit (2.76 MW / v) without lagging behind it
    k = first(r["v"] > 600.0)
    assert r["i_ref"][k] == pytest.approx(r["i_avail"][k - 1], rel=1e-6)


def test_controller_without_avail_info_does_not_wind_up():
    """With no i_avail from the charger the current integrator still cannot exceed the clamp, so the
    reference at CC -> CV cannot spike above i_set."""
    r = run_charge(CHARGE_FULL, dt=0.2, t_max=700.0, ctrl=_NoAvailCtrl(P.ctrl_charge, P.battery))[0]
    assert np.all(r["i_ref"] <= I_5C + 1e-9)
    k_cv = first(r["state"] == cc.ST_CV)
    assert k_cv > 0 and np.all(r["i_ref"][k_cv:] <= r["i_ref"][k_cv - 1] + 1.0)


class _NoAvailCtrl(ChargeController):
    def step(self, dt, inp):
        inp.i_avail = float("inf")
        return super().step(dt, inp)


def test_request_withdrawn_mid_charge_ramps_down_then_opens():
    b = Battery(P.battery, soc0=0.5)
    ch, ctl = ShoreCharger(P.charger), ChargeController(P.ctrl_charge, P.battery)
    bo = b.step(0.1, BatteryIn(0.0, True))
    co = ch.step(0.1, ChargerIn(True, False, 0.0, V_LIM, 0.0, bo.v_term))
    states, reqs, closed_at_open, i_ch = [], [], [], []
    for k in range(400):
        req = k < 200                                      # withdraw after 20 s of CC
        o = ctl.step(0.1, ChargeIn(True, req, CHARGE_FULL, bo.v_term, bo.current, co.contactor_closed,
                                   co.i_avail, 1000.0))
        if reqs and reqs[-1] and not o.contactor_req:
            closed_at_open.append(-bo.current)             # charge current when the opening was ordered
        co = ch.step(0.1, ChargerIn(True, o.contactor_req, o.i_ref, o.v_limit, 0.0, bo.v_term))
        bo = b.step(0.1, BatteryIn(-co.i_out, True))
        states.append(o.state)
        reqs.append(o.contactor_req)
        i_ch.append(-bo.current)
    assert cc.ST_CC in states and cc.ST_OPENING in states
    assert states[-1] == cc.ST_IDLE and not co.contactor_closed and co.i_out == 0.0
    # contactors were opened only after the current had been ramped below i_open (no breaking at 1000 A)
    assert max(i_ch[:200]) == pytest.approx(1000.0, abs=2.0)    # it was charging at the 1C setpoint
    assert len(closed_at_open) == 1 and closed_at_open[0] < P.ctrl_charge.i_open


def test_cc_level_and_cv_limit_follow_the_pack():
    """The Klitsa pack (20 strings of 50 Ah modules, 3 in series) is charged at 5C = 5000 A to 630 V
    (thesis Table 29, Table 19); a pack of 8 strings at the same 5C of its own 400 Ah, never above the
    pack's 7C charge rating (ch. 5.2.4); a 2-series pack is cut off at its own 2 x 210 V (Table 18)."""
    from controllers.charge import pack_setpoints
    from plant import reference
    t29 = reference.table29()
    assert pack_setpoints(P.battery, P.ctrl_charge) == (t29["current_a"], t29["cutoff_v"]) == (I_5C, V_LIM)
    ctl = ChargeController(P.ctrl_charge, P.battery)
    assert (ctl.i_set, ctl.v_limit) == (I_5C, V_LIM)
    p8 = P.replace(**{"battery.n_parallel": 8})
    assert pack_setpoints(p8.battery, p8.ctrl_charge) == (5.0 * 8 * 50.0, V_LIM)
    p10c = P.replace(**{"ctrl_charge.c_rate_cc": 10.0})
    assert pack_setpoints(p10c.battery, p10c.ctrl_charge)[0] == 7.0 * 1000.0
    p2s = P.replace(**{"battery.n_series": 2})
    assert pack_setpoints(p2s.battery, p2s.ctrl_charge)[1] == 2 * 210.0
    # the controller's CC reference stays at the small pack's level on a charger that could give more
    b = Battery(p8.battery, soc0=0.3)
    ch, ctl = ShoreCharger(p8.charger), ChargeController(p8.ctrl_charge, p8.battery)
    bo = b.step(0.0, BatteryIn(0.0, True))
    co = ch.step(0.1, ChargerIn(True, False, 0.0, V_LIM, 0.0, bo.v_term))
    i_seen = []
    for _ in range(600):
        o = ctl.step(0.1, ChargeIn(True, True, CHARGE_RAPID, bo.v_term, bo.current, co.contactor_closed,
                                   co.i_avail))
        co = ch.step(0.1, ChargerIn(True, o.contactor_req, o.i_ref, o.v_limit, 0.0, bo.v_term,
                                    bo.v_oc - bo.v1 - bo.v2, bo.r0))
        bo = b.step(0.1, BatteryIn(-co.i_out, True))
        i_seen.append(-bo.current)
    assert max(i_seen) <= 2000.0 * 1.01 and max(i_seen[-100:]) > 2000.0 * 0.98
