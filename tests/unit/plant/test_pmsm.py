"""PMSM drive plant (plant/pmsm.py): nameplate, steady state vs eqs. 2-64..2-66, loss model, power balance,
discretisation error vs solve_ivp, limits. Reference values are computed here from the parameters / thesis."""
import math

import pytest
from scipy.integrate import solve_ivp

from controllers.drive import MODE_TORQUE, DriveController, DriveCtrlIn
from plant.params import load
from plant.pmsm import (FAULT_OVERSPEED, FAULT_PEAK_DERATE, WARN_CURRENT_LIMIT, WARN_VOLTAGE_SAT, DriveIn,
                        PMSMDrive)

P = load("klitsa")
D = P.drive
RPM = math.pi / 30.0


def steady(torque, rpm, v_dc=750.0, dt=1e-3, n=60, drive=None):
    """Hold a torque at a fixed speed (controller in torque mode) until steady state."""
    d = drive or PMSMDrive(D)
    c = DriveController(P.ctrl_drive)
    for _ in range(n):
        co = c.step(dt, DriveCtrlIn(rpm, rpm, v_dc, True, MODE_TORQUE, torque))
        o = d.step(dt, DriveIn(co.id_ref, co.iq_ref, co.enable, v_dc, rpm * RPM))
    return o, co


def magnetising(o):
    """Magnetising currents/voltages from the terminal quantities (Fig. 12): v_o = v - Rs i, i_o = i - v_o/Ri."""
    vod, voq = o.vd - D.Rs * o.id, o.vq - D.Rs * o.iq
    return o.id - vod / D.Ri, o.iq - voq / D.Ri, vod, voq


# ---------------------------------------------------------------------------------------------- Table 27
def test_table27_nameplate_from_table26_and_bus():
    vdc = 750.0
    v_ln_pk = vdc / math.sqrt(3.0)                 # SVPWM linear range amplitude
    v_ll_pk = v_ln_pk * math.sqrt(3.0)
    v_ln_rms = v_ln_pk / math.sqrt(2.0)
    v_ll_rms = v_ll_pk / math.sqrt(2.0)
    i_rms = 250e3 / (3.0 * v_ln_rms * 0.9)         # P = 3 V I PF
    i_pk = i_rms * math.sqrt(2.0)
    for got, thesis in ((v_ln_pk, 433.0), (v_ll_pk, 750.0), (v_ln_rms, 306.2), (v_ll_rms, 530.3),
                        (i_rms, 302.4), (i_pk, 427.7)):
        assert got == pytest.approx(thesis, abs=0.06)
    assert D.v_dc_nom == vdc and D.P_max == 250e3 and D.power_factor == 0.9
    # Table 27 is inconsistent on the MTPA curve of Table 26 (closed form, computed here): its 427.7 A
    # gives only ~1481 N m, not the 1500 N m continuous torque, and 3500 N m needs ~882 A. The parameter
    # file resolves it by keeping the torques (manufacturer map) and deriving the currents from them.
    dL = D.Lq - D.Ld
    c = D.psi_m / (2 * dL)

    def t_at(i_mag):
        lo, hi = 0.0, i_mag                         # bisection on iq along the MTPA curve |i| = i_mag
        for _ in range(80):
            iq = 0.5 * (lo + hi)
            idd = c - math.sqrt(c * c + iq * iq)
            lo, hi = (lo, iq) if idd * idd + iq * iq > i_mag ** 2 else (iq, hi)
        return 1.5 * D.pole_pairs * (D.psi_m * iq + (D.Ld - D.Lq) * idd * iq)
    assert t_at(i_pk) == pytest.approx(1481.0, abs=1.0)            # Table 27's current: 1.3 % short
    assert t_at(D.I_cont) == pytest.approx(D.T_cont, rel=1e-3)      # the resolution: 1500 N m continuous
    assert D.I_cont == pytest.approx(432.7, abs=0.05)
    assert t_at(882.0) == pytest.approx(D.T_peak, rel=1e-3)         # the peak torque needs 882 A ...
    assert t_at(D.I_peak) >= D.T_peak                                # ... which I_peak covers


def test_operating_point_is_a_steady_state():
    """set_operating_point: the drive, stepped with the references it holds, stays at the torque (closed-form
    MTPA at 650 rpm: the plant's start at idle) - no transient, eq. 2-64 torque."""
    d = PMSMDrive(D)
    wm = 650.0 * RPM
    o0 = d.set_operating_point(411.0, wm, 750.0)
    assert o0.torque == pytest.approx(411.0, rel=1e-9)
    for _ in range(50):
        o = d.step(0.01, DriveIn(o0.id, o0.iq, True, 750.0, wm))
        assert o.torque == pytest.approx(411.0, rel=1e-6) and not o.fault & WARN_VOLTAGE_SAT
    # above base speed no steady state exists within the SVPWM circle: the drive is left off
    assert d.set_operating_point(1500.0, 2400.0 * RPM, 750.0).torque == 0.0 and d.x == [0.0] * 6


# ------------------------------------------------------------------------------- steady state physics
@pytest.mark.parametrize("torque,rpm", [(1000.0, 600.0), (1500.0, 1500.0), (-1500.0, 1500.0), (1100.0, 2000.0)])
def test_steady_state_matches_eqs_2_64_to_2_66(torque, rpm):
    o, co = steady(torque, rpm)
    w = D.pole_pairs * rpm * RPM
    iod, ioq, vod, voq = magnetising(o)
    k = 1.0 + D.Rs / D.Ri
    # eqs. 2-65/2-66 (steady state with iron loss)
    assert o.vq == pytest.approx(D.Rs * ioq + k * w * (D.Ld * iod + D.psi_m), abs=0.05)
    assert o.vd == pytest.approx(D.Rs * iod - k * w * D.Lq * ioq, abs=0.05)
    # eq. 2-64 from the magnetising currents reproduces the requested torque
    t = 1.5 * D.pole_pairs * (D.psi_m * ioq + (D.Ld - D.Lq) * iod * ioq)
    assert o.torque == pytest.approx(t, rel=1e-6)
    assert o.torque == pytest.approx(torque, rel=0.005)
    # stator currents track the controller references
    assert o.id == pytest.approx(co.id_ref, abs=0.2) and o.iq == pytest.approx(co.iq_ref, abs=0.2)
    assert math.hypot(o.vd, o.vq) <= 750.0 / math.sqrt(3.0)
    assert o.fault == 0


def test_loss_terms_and_power_balance():
    for torque, rpm in ((1500.0, 1500.0), (-2000.0, 1200.0), (600.0, 900.0)):
        o, _ = steady(torque, rpm)
        iod, ioq, vod, voq = magnetising(o)
        assert o.p_copper == pytest.approx(1.5 * D.Rs * (o.id ** 2 + o.iq ** 2), rel=1e-9)
        assert o.p_iron == pytest.approx(1.5 * (vod ** 2 + voq ** 2) / D.Ri, rel=1e-6)
        assert o.p_mech == pytest.approx(o.torque * rpm * RPM, rel=1e-12)
        assert o.i_dc * 750.0 == pytest.approx(o.p_dc, rel=1e-12)
        p_ac = 1.5 * (o.vd * o.id + o.vq * o.iq)     # eq. 2-60
        assert o.p_dc == pytest.approx(p_ac + o.p_inverter, rel=1e-9)
        total = o.p_mech + o.p_copper + o.p_iron + o.p_stored + o.p_inverter     # eq. 5-19
        assert abs(o.p_dc - total) <= 0.005 * abs(o.p_dc)
        assert abs(o.p_stored) < 1e-3 * abs(o.p_dc)   # steady state


def test_power_balance_during_transients():
    d = PMSMDrive(D)
    refs = [(0.0, 0.0), (-136.0, 405.0), (-60.0, 200.0), (-300.0, -500.0), (0.0, 50.0)]
    for k in range(50):
        idr, iqr = refs[(k // 10) % len(refs)]
        o = d.step(1e-3, DriveIn(idr, iqr, True, 740.0, (900.0 + 10 * k) * RPM))
        total = o.p_mech + o.p_copper + o.p_iron + o.p_stored + o.p_inverter
        assert abs(o.p_dc - total) <= 0.005 * max(abs(o.p_dc), 1e3)


def test_inverter_losses_eqs_2_68_to_2_71():
    o, _ = steady(1500.0, 1500.0)
    i_line = math.hypot(o.id, o.iq)
    i_dev = i_line / 3.0                                      # one phase current over three devices
    v = math.hypot(o.vd, o.vq)
    m = 2.0 * v / 750.0
    cos_d = (o.vd * o.id + o.vq * o.iq) / (v * i_line)
    e_sw = (D.E_on + D.E_off + D.E_rec) * (750.0 / D.V_ref) * (i_dev / D.I_ref) / math.pi * D.f_sw
    p_t = D.V_ce0 * i_dev / (2 * math.pi) * (1 + math.pi / 4 * m * cos_d) \
        + D.R_ce * i_dev ** 2 / 8 * (1 + 8 / (3 * math.pi) * m * cos_d)
    p_d = D.V_f0 * i_dev / (2 * math.pi) * (1 - math.pi / 4 * m * cos_d) \
        + D.R_f * i_dev ** 2 / 8 * (1 - 8 / (3 * math.pi) * m * cos_d)
    n_pairs = 6 * 3                                           # three 3-phase bridges of 6 switch pairs
    assert o.p_inverter == pytest.approx(n_pairs * (e_sw + p_t + p_d), rel=1e-9)
    assert 0.97 < 1.0 - o.p_inverter / o.p_dc < 0.995        # inverter efficiency ~98-99 %


@pytest.mark.parametrize("torque,rpm", [(1500.0, 1500.0), (None, 1500.0), (None, 2000.0), (None, 2250.0)])
def test_efficiency_at_rated_points(torque, rpm):
    # Table 27: continuous 1500 N m at 1500 rpm; 250 kW at 1500, 2000 and 2250 rpm
    if torque is None:
        torque = D.P_max / (rpm * RPM)
    o, _ = steady(torque, rpm)
    print(f"\n{torque:7.1f} N m {rpm:6.0f} rpm: efficiency {o.p_mech / o.p_dc:.4f} (copper {o.p_copper / 1e3:.1f} kW, "
          f"iron {o.p_iron / 1e3:.2f} kW, inverter {o.p_inverter / 1e3:.2f} kW)")
    assert 0.90 <= o.p_mech / o.p_dc <= 0.97
    assert o.efficiency == pytest.approx(o.p_mech / o.p_dc)


def test_regeneration_sign_and_efficiency():
    o, _ = steady(-1200.0, 1800.0)
    assert o.torque < 0 and o.p_mech < 0 and o.p_dc < 0 and o.i_dc < 0
    assert 0.9 < o.efficiency < 1.0 and o.efficiency == pytest.approx(o.p_dc / o.p_mech)


# -------------------------------------------------------------------------- discretisation vs solve_ivp
def _reference_rhs(t, x, idr, iqr, wm_of_t, vmax):
    """Continuous-time closed current loop written from the model description (independent of pmsm.py)."""
    iod, ioq, xd, xq, vd, vq = x
    w = D.pole_pairs * wm_of_t(t)
    wc = 2 * math.pi * D.cr_bandwidth_hz
    vod = (vd - D.Rs * iod) / (1 + D.Rs / D.Ri)          # terminal = Rs (i_o + v_o/Ri) + v_o
    voq = (vq - D.Rs * ioq) / (1 + D.Rs / D.Ri)
    i_d, i_q = iod + vod / D.Ri, ioq + voq / D.Ri
    ed, eq = idr - i_d, iqr - i_q
    ud = wc * D.Ld * ed + xd - w * D.Lq * i_q
    uq = wc * D.Lq * eq + xq + w * (D.Ld * i_d + D.psi_m)
    mag = math.hypot(ud, uq)
    sat = mag > vmax
    if sat:
        ud, uq = ud * vmax / mag, uq * vmax / mag
    tau = 1.0 / D.f_sw
    return [(vod + w * D.Lq * ioq) / D.Ld, (voq - w * D.Ld * iod - w * D.psi_m) / D.Lq,
            0.0 if sat else wc * D.Rs * ed, 0.0 if sat else wc * D.Rs * eq, (ud - vd) / tau, (uq - vq) / tau]


_REF_CACHE = {}


def _reference(name, segments, wm_of_t, v_dc=750.0):
    """solve_ivp (DOP853, rtol 1e-10) of the reference loop, sampled every 1 ms (same for every dt)."""
    if name in _REF_CACHE:
        return _REF_CACHE[name]
    x = [0.0] * 6
    vmax = v_dc / math.sqrt(3.0)
    out = []
    for seg, (idr, iqr) in enumerate(segments):
        wm_seg = wm_of_t(None, seg)
        wm_fn = (lambda _t, w=wm_seg: w) if wm_seg is not None else (lambda _t, s=seg: wm_of_t(_t, s))
        t0 = seg * 0.01
        sol = solve_ivp(_reference_rhs, (t0, t0 + 0.01), x, method="DOP853", rtol=1e-10, atol=1e-9,
                        args=(idr, iqr, wm_fn, vmax), t_eval=[t0 + 1e-3 * k for k in range(1, 11)])
        for k in range(10):
            xs = sol.y[:, k]
            vod = (xs[4] - D.Rs * xs[0]) / (1 + D.Rs / D.Ri)
            voq = (xs[5] - D.Rs * xs[1]) / (1 + D.Rs / D.Ri)
            torque = 1.5 * D.pole_pairs * (D.psi_m * xs[1] + (D.Ld - D.Lq) * xs[0] * xs[1])
            out.append((xs[0] + vod / D.Ri, xs[1] + voq / D.Ri, torque))
        x = list(sol.y[:, -1])
    _REF_CACHE[name] = out
    return out


def _compare(dt, name, segments, wm_of_t, v_dc=750.0):
    """Model at step dt vs the reference over 10 ms segments of constant references: max |di| (A), |dT| (N m)."""
    ref = _reference(name, segments, wm_of_t, v_dc)
    d = PMSMDrive(D)
    err_i = err_t = 0.0
    n_sat = 0
    nstep = round(0.01 / dt)
    for seg, (idr, iqr) in enumerate(segments):
        for k in range(nstep):
            t = seg * 0.01 + k * dt
            wm = wm_of_t(None, seg)
            o = d.step(dt, DriveIn(idr, iqr, True, v_dc, wm if wm is not None else wm_of_t(t, seg)))
            n_sat += bool(o.fault & WARN_VOLTAGE_SAT)
            i_d, i_q, torque = ref[round((t + dt) / 1e-3) - 1]
            err_i = max(err_i, abs(o.id - i_d), abs(o.iq - i_q))
            err_t = max(err_t, abs(o.torque - torque))
    return err_i, err_t, n_sat


LINEAR = [(-20.0, 100.0), (-50.0, 180.0), (-30.0, 120.0), (-80.0, 220.0), (0.0, 0.0), (-40.0, -150.0)]
_C = DriveController(P.ctrl_drive)
_MT = lambda torque: _C.stator_refs(*_C.mtpa(torque, 1500.0, 750.0), 1500.0 * RPM)
# MTPA steps 0 -> 1500 N m -> -2000 N m (transient saturation), an infeasible reference (persistent), 0
SATURATING = [_MT(1500.0), _MT(1500.0), _MT(-2000.0), _MT(-2000.0), (-400.0, 600.0), (0.0, 0.0)]


@pytest.mark.parametrize("dt", [1e-3, 5e-3, 10e-3])
def test_discretisation_error_vs_solve_ivp(dt):
    # (a) linear regime, speed piecewise constant per step: exact ZOH (only Phi-table interpolation error)
    ei_a, et_a, ns_a = _compare(dt, "lin", LINEAR, lambda t, seg: (300.0 + 100.0 * seg) * RPM)
    # (b) large reference steps at 1500 rpm: voltage saturation -> RK4 sub-steps + exact remainder
    ei_b, et_b, ns_b = _compare(dt, "sat", SATURATING, lambda t, seg: 1500.0 * RPM)
    # (c) continuous speed ramp 1400 -> 1600 rpm in 60 ms (reference sees w(t), model w at step start)
    ramp = lambda t, seg: None if t is None else (1400.0 + 200.0 * t / 0.06) * RPM
    ei_c, et_c, ns_c = _compare(dt, "ramp", [(-200.0, 250.0)] * 6, ramp)
    print(f"\ndt={dt * 1e3:4.0f} ms  max|di| linear {ei_a:.2e} A  saturating {ei_b:.2e} A ({ns_b} sat steps, "
          f"|dT| {et_b:.2e} N m)  speed-ramp {ei_c:.2e} A")
    assert ns_a == 0 and ns_b > 0 and ns_c <= 1        # (c): only the initial 250 A step
    assert ei_a < 1e-3                 # exact discretisation
    assert ei_b < 1.0                  # < 0.25 % of the 440 A step
    assert ei_c < 0.5                  # frozen-speed approximation over the step


# ------------------------------------------------------------------------------------ limits and flags
def test_current_limit_peak_time_and_derate():
    d = PMSMDrive(D)
    wm = 300 * RPM
    o = d.step(1e-3, DriveIn(-600.0, 1500.0, True, 750.0, wm))
    assert o.fault & WARN_CURRENT_LIMIT and o.overload
    for _ in range(20):
        o = d.step(1e-3, DriveIn(-600.0, 1500.0, True, 750.0, wm))
    assert math.hypot(o.id, o.iq) == pytest.approx(D.I_peak, rel=2e-3)
    assert o.id == pytest.approx(-600.0, abs=1.0)                 # d-axis priority
    t = 0.021
    while not o.fault & FAULT_PEAK_DERATE:
        o = d.step(0.01, DriveIn(-600.0, 1500.0, True, 750.0, wm))
        t += 0.01
        assert t < D.t_peak + 0.5
    assert t == pytest.approx(D.t_peak, abs=0.05)
    for _ in range(5):
        o = d.step(0.01, DriveIn(-600.0, 1500.0, True, 750.0, wm))
    assert math.hypot(o.id, o.iq) == pytest.approx(D.I_cont, rel=2e-3)
    # recovery: derated until the budget is back, t_cool / t_peak times the overload time at <= I_cont
    n = 0
    while o.fault & FAULT_PEAK_DERATE or n == 0:
        o = d.step(0.1, DriveIn(-50.0, 200.0, True, 750.0, wm))
        n += 1
        assert n * 0.1 < D.t_cool + 1.0
    assert n * 0.1 == pytest.approx(D.t_cool, abs=0.2)
    assert not o.overload


def test_overspeed_flag_disable_and_large_steps_stable():
    d = PMSMDrive(D)
    o = d.step(0.01, DriveIn(-100.0, 100.0, True, 750.0, 1.2 * D.n_max_rpm * RPM))
    assert o.fault & FAULT_OVERSPEED
    o = d.step(0.01, DriveIn(-100.0, 100.0, False, 750.0, 1000 * RPM))
    assert o.torque == 0.0 and o.i_dc == 0.0 and o.p_dc == 0.0
    # 10 ms steps through a speed sweep with alternating references stay bounded
    for k in range(300):
        o = d.step(0.01, DriveIn(-200.0 if k % 2 else -50.0, 300.0 if k % 3 else -300.0, True, 750.0,
                                 (k * 8.0) * RPM))
        assert math.hypot(o.id, o.iq) < 1.05 * D.I_peak and abs(o.torque) < 4000
