"""Battery pack model vs thesis Tables 15/18/19, eqs. 2-41..2-53 and ch. 5.2.4.

Expected values are computed here independently (numpy interpolation of the raw Table 15 numbers from the
parameter file, the series/parallel network built from complex impedances, Coulomb counting by hand,
closed-form RC responses, scipy curve fits), never copied from the model's output.
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq, curve_fit

from plant.battery import Battery, BatteryIn, scale_to_pack
from plant.params import load

P = load("klitsa")
B = P.battery
SOC = np.array(B.soc_table)
NS, NP = 3, 20                                  # Table 19: 3 modules in series x 20 branches


def tab(name, s):
    """Module-level Table 15 value at soc s (held outside the table, like the model's stated rule)."""
    return float(np.interp(s, SOC, np.array(getattr(B, name))))


def pack_ocv(s):
    """Pack OCV: Table 15 x ns, extended linearly to 160 V @ SOC 0 and 210 V @ SOC 1 (Table 18)."""
    xs = np.r_[0.0, SOC, 1.0]
    ys = np.r_[160.0, np.array(B.ocv_table), 210.0] * NS
    return float(np.interp(s, xs, ys))


def rest_after_1c_discharge():
    """Thesis ch. 5.2.4 / Figure 90: 1C for 3000 s from 100 %, charger engaged at 3200 s."""
    b = Battery(B, soc0=1.0)
    for _ in range(3000):
        o = b.step(1.0, BatteryIn(1000.0, True))
    for _ in range(200):
        o = b.step(1.0, BatteryIn(0.0, True))
    return b, o


# ---- pack parameters -------------------------------------------------------------------------------
def test_pack_ratings_match_table19():
    b = Battery(B)
    assert b.capacity_Ah == pytest.approx(B.pack_capacity_Ah)     # 50 Ah x 20
    assert b.v_nom == pytest.approx(B.pack_v_nom)                 # 184 V x 3
    assert b.v_max == pytest.approx(B.pack_v_max)                 # 210 V x 3
    assert b.v_min == pytest.approx(B.pack_v_min)                 # 160 V x 3
    assert b.energy_nom_Wh == pytest.approx(B.pack_energy_kWh * 1e3)
    assert b.i_1c == pytest.approx(1000.0)
    assert b.capacity_Ah * b.v_nom == pytest.approx(B.pack_energy_kWh * 1e3)   # 1000 Ah x 552 V


@pytest.mark.parametrize("s", [0.132, 0.2, 0.333, 0.48, 0.6, 0.736, 0.9, 0.937])
def test_pack_values_are_module_values_scaled(s):
    b = Battery(B)
    r0, r1, c1, r2, c2 = b.rc_params(s)
    # eqs. 2-46/2-47/2-51/2-52: R x ns / np ; eqs. 2-48/2-53: C x np / ns
    assert r0 == pytest.approx(tab("r0_table", s) * NS / NP, rel=1e-12)
    assert r1 == pytest.approx(tab("r1_table", s) * NS / NP, rel=1e-12)
    assert r2 == pytest.approx(tab("r2_table", s) * NS / NP, rel=1e-12)
    assert c1 == pytest.approx(tab("c1_table", s) * NP / NS, rel=1e-12)
    assert c2 == pytest.approx(tab("c2_table", s) * NP / NS, rel=1e-12)
    assert b.ocv(s) == pytest.approx(tab("ocv_table", s) * NS, rel=1e-12)
    # time constants are invariant under the scaling
    t1, t2 = b.tau(s)
    assert t1 == pytest.approx(tab("r1_table", s) * tab("c1_table", s), rel=1e-12)
    assert t2 == pytest.approx(tab("r2_table", s) * tab("c2_table", s), rel=1e-12)
    assert scale_to_pack(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, NS, NP) == pytest.approx(
        (0.15, 0.15, 20 / 3, 0.15, 20 / 3, 3.0))


def test_pack_impedance_equals_series_parallel_network():
    """eqs. 2-44 and 2-49/2-50: the impedance of the actual 3S20P network of module impedances equals
    the impedance of the scaled pack circuit at every frequency."""
    b = Battery(B)
    s = 0.55
    r0m, r1m, c1m, r2m, c2m = (tab(n, s) for n in ("r0_table", "r1_table", "c1_table", "r2_table", "c2_table"))
    r0, r1, c1, r2, c2 = b.rc_params(s)
    for w in (1e-4, 1e-2, 0.3, 10.0, 1e3):
        zm = r0m + r1m / (1 + 1j * w * r1m * c1m) + r2m / (1 + 1j * w * r2m * c2m)
        z_branch = sum([zm] * NS)                   # modules in series: impedances add
        z_net = 1.0 / sum([1.0 / z_branch] * NP)    # branches in parallel: admittances add
        zp = r0 + r1 / (1 + 1j * w * r1 * c1) + r2 / (1 + 1j * w * r2 * c2)
        assert abs(zp - z_net) <= 1e-12 * abs(z_net)


def test_extrapolation_outside_table():
    b = Battery(B)
    assert b.ocv(0.0) == pytest.approx(B.pack_v_min)       # empty at rest = Table 18/19 minimum
    assert b.ocv(1.0) == pytest.approx(B.pack_v_max)       # full at rest = Table 18/19 maximum
    assert b.ocv(0.97) == pytest.approx(3 * (200.5 + (210.0 - 200.5) * (0.97 - 0.937) / (1 - 0.937)))
    assert b.ocv(0.05) == pytest.approx(3 * (160.0 + (169.3 - 160.0) * 0.05 / 0.132))
    assert b.rc_params(0.02) == pytest.approx(b.rc_params(0.132))   # R, C held below the table
    assert b.rc_params(0.99) == pytest.approx(b.rc_params(0.937))   # ... and above it
    # monotone OCV over the whole range (needed for a unique SOC <-> voltage relation)
    v = [b.ocv(x) for x in np.linspace(0, 1, 201)]
    assert all(v2 > v1 for v1, v2 in zip(v, v[1:]))


# ---- thesis ch. 5.2.4 discharge / charge cycle -------------------------------------------------------
def test_1c_discharge_3000s_ends_near_17_percent():
    b = Battery(B, soc0=1.0)
    vmin = 1e9
    for _ in range(3000):
        o = b.step(1.0, BatteryIn(1000.0, True))
        vmin = min(vmin, o.v_term)
        # terminal voltage below OCV by at least the ohmic drop (polarisation adds to it)
        assert o.v_term <= o.v_oc - 1000.0 * b.r0(o.soc) + 1e-9
    expected = 1.0 - 1000.0 * 3000.0 / (B.pack_capacity_Ah * 3600.0)   # Coulomb counting: 0.1667
    assert o.soc == pytest.approx(expected, abs=1e-9)
    assert abs(o.soc - 0.17) < 0.01                                    # thesis: "sits at 17% SOC"
    assert vmin > B.pack_v_min                                         # 1C stays inside the window
    assert o.charge_out_C == pytest.approx(1000.0 * 3000.0)


def test_5c_charge_to_630V_cutoff_vs_thesis():
    """Ideal 5C (5000 A) charge from the end of the 1C discharge until v_term reaches 630 V.

    Thesis (Figure 90): ~92 % SOC, ~75 % of the energy restored, ~8 min.  The thesis used its own
    fitted pack model (not published), so the Table 15 model is held to physics-based bounds:
    * upper bound: at the cut-off v_term = OCV + I R0 + |v1 + v2| = 630 V, so OCV + I R0 <= 630 V; the
      SOC where OCV + I R0 = 630 V (no polarisation) bounds the cut-off SOC from above;
    * quasi-static estimate: near the cut-off the RC time constants (Table 15: <= 25 s above 60 % SOC)
      are short against the ~70 s a 5C charge needs per 10 % SOC, so v_k ~ I R_k and the cut-off lies
      within 1 % SOC of the root of OCV + I (R0 + R1 + R2) = 630 V;
    * time = delta SOC x capacity / 5000 A (Coulomb counting)."""
    b, o = rest_after_1c_discharge()
    soc_start = o.soc
    e0_out, e0_ocv = o.energy_out_J, o.energy_ocv_J
    dt, t = 0.1, 0.0
    while o.v_term < 630.0:
        o = b.step(dt, BatteryIn(-5000.0, True))
        t += dt
        assert t < 1200.0
    soc_cut, dsoc = o.soc, o.soc - soc_start
    e_term_kWh = -(o.energy_out_J - e0_out) / 3.6e6
    e_stored_kWh = -(o.energy_ocv_J - e0_ocv) / 3.6e6
    i = 5000.0
    r = lambda s, *names: sum(tab(n, s) for n in names) * NS / NP
    s_r0 = brentq(lambda s: pack_ocv(s) + i * r(s, "r0_table") - 630.0, 0.5, 1.0)
    s_qs = brentq(lambda s: pack_ocv(s) + i * r(s, "r0_table", "r1_table", "r2_table") - 630.0, 0.5, 1.0)
    print(f"\n5C cut-off: SOC {soc_cut:.3f} (thesis ~0.92; no-polarisation bound {s_r0:.3f}, quasi-static "
          f"{s_qs:.3f}), dSOC {dsoc:.3f} (thesis ~0.75), terminal energy {e_term_kWh:.1f} kWh = "
          f"{e_term_kWh / 552:.1%}, stored {e_stored_kWh:.1f} kWh = {e_stored_kWh / 552:.1%} of 552 kWh, "
          f"time {t / 60:.2f} min (thesis ~8)")
    assert o.v1 + o.v2 < 0.0                           # charge polarisation at the cut-off
    assert soc_cut < s_r0
    assert abs(soc_cut - s_qs) < 0.01
    assert t == pytest.approx(dsoc * B.pack_capacity_Ah * 3600.0 / i, abs=dt)
    # loose agreement with the thesis figures (its own fitted model): within 10 points / 3 minutes
    assert abs(soc_cut - 0.92) < 0.10
    assert abs(dsoc - 0.75) < 0.10
    assert abs(t / 60.0 - 8.0) < 3.0


# ---- HPPC pulse: R0 jump and two RC relaxations --------------------------------------------------------
def test_hppc_pulse_r0_jump_and_rc_relaxations():
    s0, i, t_pulse = 0.55, 2000.0, 30.0
    b = Battery(B, soc0=s0)
    o = b.step(1.0, BatteryIn(0.0, True))
    v_rest = o.v_term
    o = b.step(1e-7, BatteryIn(i, True))               # current step: only R0 acts instantly
    assert v_rest - o.v_term == pytest.approx(i * tab("r0_table", s0) * NS / NP, rel=1e-4)
    for _ in range(int(t_pulse / 0.1)):
        o = b.step(0.1, BatteryIn(i, True))
    s1, v_load = o.soc, o.v_term
    assert s1 == pytest.approx(s0 - i * (t_pulse + 1e-7) / 3.6e6, abs=1e-9)
    o = b.step(1e-7, BatteryIn(0.0, True))              # current off: the same ohmic jump back
    assert o.v_term - v_load == pytest.approx(i * tab("r0_table", s1) * NS / NP, rel=1e-4)
    ts, vs = [], []
    t = 0.0
    for _ in range(800):
        o = b.step(0.5, BatteryIn(0.0, True))
        t += 0.5
        ts.append(t)
        vs.append(o.v_term)
    ts, vs = np.array(ts), np.array(vs)
    ocv = pack_ocv(s1)
    assert vs[-1] == pytest.approx(ocv, abs=0.02)       # relaxes to the OCV of the new SOC

    def model(t, a1, k1, a2, k2):
        return ocv - a1 * np.exp(-t / k1) - a2 * np.exp(-t / k2)
    (a1, k1, a2, k2), _ = curve_fit(model, ts, vs, p0=(1.0, 3.0, 1.0, 60.0))
    if k1 > k2:
        a1, k1, a2, k2 = a2, k2, a1, k1
    tau1 = tab("r1_table", s1) * tab("c1_table", s1)    # pack tau = module tau (R x ns/np x C x np/ns)
    tau2 = tab("r2_table", s1) * tab("c2_table", s1)
    assert k1 == pytest.approx(tau1, rel=0.01)
    assert k2 == pytest.approx(tau2, rel=0.01)
    # amplitudes: RC voltages built up during the pulse, v_k ~ I R_k (1 - exp(-T/tau_k))
    sm = 0.5 * (s0 + s1)
    r1p, r2p = tab("r1_table", sm) * NS / NP, tab("r2_table", sm) * NS / NP
    t1m, t2m = tab("r1_table", sm) * tab("c1_table", sm), tab("r2_table", sm) * tab("c2_table", sm)
    assert a1 == pytest.approx(i * r1p * (1 - math.exp(-t_pulse / t1m)), rel=0.02)
    assert a2 == pytest.approx(i * r2p * (1 - math.exp(-t_pulse / t2m)), rel=0.02)
    # at t = tau2 after the pulse (RC1 long gone) the slow deviation has fallen to 1/e
    k = int(round(tau2 / 0.5)) - 1
    dev = ocv - vs[k] - a1 * math.exp(-ts[k] / k1)
    assert dev == pytest.approx(a2 * math.exp(-ts[k] / tau2), rel=0.01)


# ---- numerics ------------------------------------------------------------------------------------------
def test_rc_update_exact_in_held_region_any_dt():
    """Above SOC 0.937 the R/C are held: the RC voltages must equal the closed form at any dt, even
    dt = 7 s > tau1 (explicit Euler would oscillate)."""
    i = 1000.0
    r0, r1, c1, r2, c2 = (tab(n, 0.937) * k for n, k in
                          (("r0_table", NS / NP), ("r1_table", NS / NP), ("c1_table", NP / NS),
                           ("r2_table", NS / NP), ("c2_table", NP / NS)))
    b = Battery(B, soc0=1.0)
    t = 0.0
    for _ in range(25):
        o = b.step(7.0, BatteryIn(i, True))
        t += 7.0
        v1 = i * r1 * (1 - math.exp(-t / (r1 * c1)))
        v2 = i * r2 * (1 - math.exp(-t / (r2 * c2)))
        soc = 1.0 - i * t / 3.6e6
        assert o.soc > 0.937
        assert o.v1 == pytest.approx(v1, abs=1e-9)
        assert o.v2 == pytest.approx(v2, abs=1e-9)
        assert o.v_term == pytest.approx(pack_ocv(soc) - i * r0 - v1 - v2, abs=1e-8)


@pytest.mark.parametrize("s0", [0.9, 0.5, 0.2])
def test_dt_1s_equals_dt_10ms_constant_current(s0):
    runs = {}
    for dt in (1.0, 0.01):
        b = Battery(B, soc0=s0)
        n = int(round(1.0 / dt))
        rows = []
        for _ in range(300):
            for _ in range(n):
                o = b.step(dt, BatteryIn(1000.0, True))
            rows.append((o.v_term, o.v1, o.v2, o.soc))
        runs[dt] = np.array(rows)
    err = np.abs(runs[1.0] - runs[0.01]).max(axis=0)
    assert err[0] < 1e-3 and err[1] < 1e-3 and err[2] < 1e-3    # V (parameters vary with SOC)
    assert err[3] < 1e-11


# ---- limits, contactor, energy -------------------------------------------------------------------------
def test_current_limits_c_rate_and_voltage_window():
    b = Battery(B, soc0=0.5)
    o = b.step(1.0, BatteryIn(0.0, True))
    assert o.i_max_discharge == pytest.approx(3.0 * 1000.0)         # 3C (Table 19), window not binding
    assert o.i_max_charge == pytest.approx(7.0 * 1000.0)            # 7C ceiling (ch. 5.2.4)
    # near empty the 480 V minimum binds: I = (OCV - v_min) / R0 at rest
    b = Battery(B, soc0=0.05)
    o = b.step(1e-6, BatteryIn(0.0, True))
    exp_dis = (pack_ocv(0.05) - 480.0) / (tab("r0_table", 0.05) * NS / NP)
    assert exp_dis < 3000.0
    assert o.i_max_discharge == pytest.approx(exp_dis, rel=1e-6)
    o = b.step(1e-6, BatteryIn(o.i_max_discharge, True))
    assert o.v_term == pytest.approx(480.0, abs=1e-3)               # the limit lands on v_min
    # near full the 630 V maximum binds for charging
    b = Battery(B, soc0=0.95)
    o = b.step(1e-6, BatteryIn(0.0, True))
    exp_chg = (630.0 - pack_ocv(0.95)) / (tab("r0_table", 0.95) * NS / NP)
    assert o.i_max_charge == pytest.approx(exp_chg, rel=1e-6)
    o = b.step(1e-6, BatteryIn(-o.i_max_charge, True))
    assert o.v_term == pytest.approx(630.0, abs=1e-3)
    o = Battery(B, soc0=1.0).step(1e-3, BatteryIn(0.0, True))
    assert o.i_max_charge == 0.0 and o.temp_c == 40.0


def test_contactor_open_forces_zero_current_and_relaxes():
    b = Battery(B, soc0=0.6)
    for _ in range(60):
        b.step(1.0, BatteryIn(2000.0, True))
    soc = b.soc
    prev = None
    for _ in range(600):
        o = b.step(1.0, BatteryIn(2000.0, False))      # current request ignored: contactor open
        assert o.current == 0.0 and not o.contactor_closed and o.p_loss < 1e4
        assert o.soc == soc
        assert o.v_term == pytest.approx(o.v_oc - o.v1 - o.v2, abs=1e-9)
        if prev is not None:
            assert o.v_term >= prev                    # recovers monotonically after a discharge
        prev = o.v_term
    assert o.v_term == pytest.approx(pack_ocv(soc), abs=0.01)


def test_energy_bookkeeping_cycle():
    """Energy into the terminals = delta stored (integral OCV dQ) + losses, within 0.5 %, for the 1C
    discharge and for the 5C charge + rest, integrated here from the instantaneous outputs (trapezoid
    inside constant-current stretches).  The residual is the energy left in / moved by the RC
    capacitances, which the counters report separately (exact identity)."""
    b = Battery(B, soc0=1.0)
    o = b.step(1e-9, BatteryIn(0.0, True))

    def phase(o, dt, i, n, stop_at_630=False):
        e = np.zeros(3)                                  # terminal out, OCV dQ out, losses
        for _ in range(n):
            o2 = b.step(dt, BatteryIn(i, True))
            same = o.current == o2.current
            e += [(0.5 * (o.p_terminal + o2.p_terminal) if same else o2.p_terminal) * dt,
                  0.5 * (o.v_oc + o2.v_oc) * o2.current * dt,
                  (0.5 * (o.p_loss + o2.p_loss) if same else o2.p_loss) * dt]
            o = o2
            if stop_at_630 and o.v_term >= 630.0:
                i = 0.0
        return o, e

    o, dis = phase(o, 1.0, 1000.0, 3000)
    o, rest = phase(o, 1.0, 0.0, 200)
    o, chg = phase(o, 0.5, -5000.0, 1200, stop_at_630=True)
    o, rest2 = phase(o, 1.0, 0.0, 400)
    chg = chg + rest2
    assert dis[0] > 400 * 3.6e6 and -chg[0] > 350 * 3.6e6
    assert dis[0] == pytest.approx(dis[1] - dis[2], rel=0.005)           # out = stored - losses
    assert -chg[0] == pytest.approx(-chg[1] + chg[2], rel=0.005)         # in = stored + losses
    assert abs(rest[0]) < 1.0 and rest[2] > 0.0                          # rest: RC energy dissipated
    # the model's exact counters: out = OCV dQ - losses - RC storage, and agree with the trapezoid sums
    assert o.energy_out_J == pytest.approx(o.energy_ocv_J - o.energy_loss_J - o.energy_rc_J,
                                           abs=1e-9 * o.energy_loss_J)
    assert o.energy_out_J == pytest.approx(dis[0] + rest[0] + chg[0], rel=1e-3)
    assert o.energy_loss_J == pytest.approx(dis[2] + rest[2] + chg[2], rel=5e-3)
