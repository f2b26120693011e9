"""Speed/MTPA drive controller (controllers/drive.py) and the MTPA table (tools/mtpa_tables.py).

Checks the committed table against the closed-form MTPA (PARAMETERS.md s.4), the torque equation (eq. 5-14),
the current/voltage limits (5-17/5-18), a brute-force optimality scan, partial regeneration, and the closed
loop 0 -> 2000 rpm speed step (ch. 5.2.3.4) with the plant model, an inertia and a propeller-law load."""
import math
import sys
from pathlib import Path

import pytest

from controllers.drive import MODE_OFF, MODE_SPEED, MODE_TORQUE, DriveController, DriveCtrlIn, load_table
from plant.params import load
from plant.pmsm import WARN_VOLTAGE_SAT, DriveIn, PMSMDrive

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tools"))
import mtpa_tables  # noqa: E402

P = load("klitsa")
D, C = P.drive, P.ctrl_drive
TABLE = load_table(C.mtpa_table)
RPM = math.pi / 30.0
T_GRID, N_GRID = TABLE["grid"]["torque_Nm"], TABLE["grid"]["speed_rpm"]


def torque_of(iod, ioq):
    return 1.5 * D.pole_pairs * (D.psi_m * ioq + (D.Ld - D.Lq) * iod * ioq)


def stator(iod, ioq, n_rpm):
    w = D.pole_pairs * n_rpm * RPM
    return iod - w * D.Lq * ioq / D.Ri, ioq + w * (D.Ld * iod + D.psi_m) / D.Ri


def volt(iod, ioq, n_rpm):                                  # eq. 5-18 (steady state, with Rs and Ri)
    w, k = D.pole_pairs * n_rpm * RPM, 1 + D.Rs / D.Ri
    return D.Rs * iod - k * w * D.Lq * ioq, D.Rs * ioq + k * w * (D.Ld * iod + D.psi_m)


VMAX = C.mtpa_v_margin * D.v_dc_nom / math.sqrt(3.0)


def points(feasible=True):
    for j, n in enumerate(N_GRID):
        for i, t in enumerate(T_GRID):
            if bool(TABLE["feasible"][j][i]) == feasible:
                yield j, i, n, t, TABLE["iod_A"][j][i], TABLE["ioq_A"][j][i]


# ---------------------------------------------------------------------------------------- the table
def test_table_header_matches_parameters_and_partial_regeneration():
    assert TABLE["generator_version"] == mtpa_tables.GENERATOR_VERSION
    assert TABLE["param_hash"] == mtpa_tables.param_hash(P), "stale table: run tools/mtpa_tables.py"
    assert TABLE["params"]["drive.Ld"] == D.Ld and TABLE["params"]["drive.I_peak"] == D.I_peak
    assert T_GRID[0] == -C.mtpa_T_max and T_GRID[-1] == C.mtpa_T_max and N_GRID[-1] == C.mtpa_n_max_rpm
    assert TABLE["solver_failures"] == 0
    # regenerate three speed rows (low, field weakening, top) and compare exactly with the committed rows
    rows = [2, 30, 50]
    part = mtpa_tables.build_table(P, rows=rows)
    for k, j in enumerate(rows):
        for key in ("iod_A", "ioq_A", "feasible"):
            assert part[key][k] == TABLE[key][j]
        assert part["T_max_Nm"][k] == TABLE["T_max_Nm"][j]


def test_mtpa_agrees_with_closed_form_below_base_speed():
    dL = D.Lq - D.Ld
    n_checked = 0
    for j, i, n, t, iod, ioq in points():
        vd, vq = volt(iod, ioq, n)
        if t == 0 or math.hypot(vd, vq) > 0.999 * VMAX:
            continue                                    # voltage limit active: field weakening, not MTPA
        id_cf = D.psi_m / (2 * dL) - math.sqrt(D.psi_m ** 2 / (4 * dL ** 2) + ioq ** 2)
        # within 1 % of the current magnitude everywhere (iron loss shifts the optimum at high speed and
        # low torque); the d current itself within 1 % below 1000 rpm
        assert abs(iod - id_cf) <= 0.01 * math.hypot(iod, ioq)
        if n <= 1000:
            assert iod == pytest.approx(id_cf, rel=0.01, abs=0.01)
        n_checked += 1
    # most of the grid at <= 1000 rpm is plain MTPA (field weakening starts above ~1000 rpm even at the
    # 3500 N m peak: closed form, PARAMETERS.md s.4)
    assert n_checked > 0.7 * sum(1 for n in N_GRID if n <= 1000) * (len(T_GRID) - 1)
    # the PARAMETERS.md example: iq 300 A -> id about -78 A, T about 1043 N m (via the interpolated lookup)
    id_ex = D.psi_m / (2 * dL) - math.sqrt(D.psi_m ** 2 / (4 * dL ** 2) + 300.0 ** 2)
    t_ex = torque_of(id_ex, 300.0)
    assert id_ex == pytest.approx(-78, abs=0.5) and t_ex == pytest.approx(1043, abs=1)
    iod, ioq = DriveController(C).mtpa(t_ex, 0.0, 750.0)
    assert iod == pytest.approx(id_ex, rel=0.01) and ioq == pytest.approx(300.0, rel=0.01)


def test_torque_equation_reproduces_the_grid_and_limits_hold():
    for j, i, n, t, iod, ioq in points():
        assert torque_of(iod, ioq) == pytest.approx(t, abs=0.02)               # eq. 5-14 (rounded to 1 mA)
        sd, sq = stator(iod, ioq, n)
        assert math.hypot(sd, sq) <= D.I_peak * (1 + 1e-6)                      # eq. 5-17
        assert math.hypot(*volt(iod, ioq, n)) <= VMAX * (1 + 1e-5)              # eq. 5-18
        assert iod <= 0.0 and (ioq * t > 0.0 or ioq == t == 0.0)               # eqs. 5-15/5-16
    n_inf = 0
    for j, i, n, t, iod, ioq in points(feasible=False):
        n_inf += 1
        env = TABLE["T_max_Nm"][j] if t > 0 else TABLE["T_min_Nm"][j]
        assert abs(t) > abs(env)                                                # really outside the envelope
        assert torque_of(iod, ioq) == pytest.approx(env, abs=0.05)              # stores the max-torque point
        sd, sq = stator(iod, ioq, n)
        on_i = math.hypot(sd, sq) > D.I_peak * 0.999
        on_v = math.hypot(*volt(iod, ioq, n)) > VMAX * 0.999
        assert on_i or on_v                                                     # envelope is on a limit
    assert n_inf > 0
    # envelope: full peak torque at low speed, falling above base speed (Fig. 73 shape)
    assert TABLE["T_max_Nm"][0] >= D.T_peak and TABLE["T_max_Nm"][N_GRID.index(600.0)] >= D.T_peak
    assert TABLE["T_max_Nm"][N_GRID.index(2250.0)] < TABLE["T_max_Nm"][N_GRID.index(1500.0)] < D.T_peak
    # continuous envelope: the MTPA torque at I_cont at standstill (closed form, 1500 N m by the Table 27
    # resolution), never above the peak envelope, and falling in field weakening
    dL = D.Lq - D.Ld
    i_lo, i_hi = 0.0, D.I_cont
    for _ in range(80):
        iq = 0.5 * (i_lo + i_hi)
        idd = D.psi_m / (2 * dL) - math.sqrt(D.psi_m ** 2 / (4 * dL * dL) + iq * iq)
        i_lo, i_hi = (i_lo, iq) if math.hypot(idd, iq) > D.I_cont else (iq, i_hi)
    assert TABLE["T_max_cont_Nm"][0] == pytest.approx(torque_of(idd, iq), abs=0.05)
    assert all(c <= p + 0.01 for c, p in zip(TABLE["T_max_cont_Nm"], TABLE["T_max_Nm"]))
    assert all(-c <= -p + 0.01 for c, p in zip(TABLE["T_min_cont_Nm"], TABLE["T_min_Nm"]))
    assert TABLE["T_max_cont_Nm"][N_GRID.index(2250.0)] < TABLE["T_max_cont_Nm"][N_GRID.index(1000.0)]
    # the drive limits the controller enforces are the plant's [drive] values (one set)
    for k in ("I_cont", "I_peak", "t_peak", "t_cool", "T_cont", "T_peak", "P_max", "n_max_rpm"):
        assert TABLE["params"][f"drive.{k}"] == getattr(D, k), k


@pytest.mark.parametrize("n,t", [(0.0, 1500.0), (800.0, -2500.0), (1500.0, 1500.0), (2000.0, 1200.0), (2250.0, 600.0)])
def test_table_point_is_minimum_current_brute_force(n, t):
    j, i = N_GRID.index(n), T_GRID.index(t)
    iod_t, ioq_t = TABLE["iod_A"][j][i], TABLE["ioq_A"][j][i]
    best = math.hypot(*stator(iod_t, ioq_t, n))
    # scan i_od; i_oq from the torque equation; keep feasible points
    for k in range(20001):
        iod = -D.I_peak * k / 20000
        den = 1.5 * D.pole_pairs * (D.psi_m + (D.Ld - D.Lq) * iod)
        ioq = t / den
        if math.hypot(*volt(iod, ioq, n)) > VMAX:
            continue
        assert math.hypot(*stator(iod, ioq, n)) >= best * (1 - 1e-5)


# ----------------------------------------------------------------------------------- the controller
def test_gains_stated_against_the_drivetrain_inertia():
    j = D.J_motor + 11.6 / 3.882 ** 2                      # Table 6 propeller through the 3.882 gearbox
    assert C.J_design == pytest.approx(j, abs=0.005)
    assert C.kp_speed == pytest.approx(2 * 1.0 * C.speed_bw * C.J_design, rel=1e-3)
    assert C.ki_speed == pytest.approx(C.speed_bw ** 2 * C.J_design, rel=1e-3)


def test_lookup_interpolation_torque_and_vdc_scaling():
    c = DriveController(C)
    for n in (300.0, 975.0, 1525.0, 2010.0):
        lo, hi = c.envelope(n, 750.0)
        for t in (-2350.0, -450.0, 50.0, 650.0, 1250.0, 1750.0):
            if not lo < t < hi:
                continue
            iod, ioq = c.mtpa(t, n, 750.0)
            assert torque_of(iod, ioq) == pytest.approx(t, rel=0.01, abs=5.0)
    # lower DC voltage: the lookup enters at a scaled speed; the point respects the lower voltage limit
    for vdc in (700.0, 650.0):
        iod, ioq = c.mtpa(1000.0, 2000.0, vdc)
        w, k = D.pole_pairs * 2000.0 * RPM, 1 + D.Rs / D.Ri
        v = math.hypot(D.Rs * iod - k * w * D.Lq * ioq, D.Rs * ioq + k * w * (D.Ld * iod + D.psi_m))
        assert v <= vdc / math.sqrt(3.0) * 0.99
        assert torque_of(iod, ioq) == pytest.approx(1000.0, rel=0.01)
    # negative speed: machine symmetry
    a, b = c.mtpa(1200.0, 1500.0, 750.0), c.mtpa(-1200.0, -1500.0, 750.0)
    assert a[0] == pytest.approx(b[0]) and a[1] == pytest.approx(-b[1])


def test_modes_limits_and_bumpless_transfer():
    c = DriveController(C)
    assert c.step(1e-3, DriveCtrlIn(1000.0, 0.0, 750.0, False, MODE_SPEED)) == type(c.step(1e-3, DriveCtrlIn()))()
    o = c.step(1e-3, DriveCtrlIn(0.0, 0.0, 750.0, True, MODE_OFF))
    assert not o.enable and o.mode == MODE_OFF and o.iq_ref == 0.0
    # torque mode with the limits: power limit at 2000 rpm, envelope, peak torque at low speed
    o = c.step(1e-3, DriveCtrlIn(0.0, 2000.0, 750.0, True, MODE_TORQUE, 3000.0))
    assert o.mode == MODE_TORQUE and o.torque_ref == pytest.approx(D.P_max / (2000 * RPM))
    o = c.step(1e-3, DriveCtrlIn(0.0, 100.0, 750.0, True, MODE_TORQUE, -5000.0))
    assert o.torque_ref == -D.T_peak
    o = c.step(1e-3, DriveCtrlIn(0.0, 2400.0, 750.0, True, MODE_TORQUE, 500.0))    # above n_max: roll back
    assert o.torque_ref < 0.0
    # bumpless: torque mode at 800 N m, then speed mode with the reference at the current speed
    o1 = c.step(1e-3, DriveCtrlIn(1200.0, 1200.0, 750.0, True, MODE_TORQUE, 800.0))
    o2 = c.step(1e-3, DriveCtrlIn(1200.0, 1200.0, 750.0, True, MODE_SPEED))
    assert o2.mode == MODE_SPEED and o2.torque_ref == pytest.approx(o1.torque_ref, abs=1.0)
    # overload budget: above I_cont for t_peak - t_peak_margin -> limited to the continuous envelope
    c = DriveController(C)
    t, t_fall = 0.0, None
    while t < D.t_peak + 1.0:
        o = c.step(0.05, DriveCtrlIn(0.0, 300.0, 750.0, True, MODE_TORQUE, 3000.0))
        t += 0.05
        if t_fall is None and o.torque_ref < 2999.0:
            t_fall = t
    assert t_fall == pytest.approx(D.t_peak - C.t_peak_margin + 0.05, abs=0.051)
    assert o.torque_ref == pytest.approx(c.envelope(300.0, 750.0, continuous=True)[1])
    assert math.hypot(o.id_ref, o.iq_ref) <= D.I_cont * 1.001            # no overload for the drive


@pytest.mark.parametrize("n_rpm", [0.0, 425.0, 975.0, 1525.0, 1860.0, 2210.0])
def test_continuous_envelope_needs_at_most_I_cont(n_rpm):
    """At the continuous envelope (any speed, between grid points too, field weakening included) the
    stator-current reference stays within the drive's overload threshold, so the drive's budget does not
    run while the controller's recovers."""
    c = DriveController(C)
    for sign in (1.0, -1.0):
        lo, hi = c.envelope(n_rpm, 750.0, continuous=True)
        t = hi if sign > 0 else lo
        idr, iqr = c.stator_refs(*c.mtpa(t, n_rpm, 750.0), n_rpm * RPM)
        assert math.hypot(idr, iqr) <= D.I_cont * 1.001, (n_rpm, t, math.hypot(idr, iqr))


def test_controller_never_asks_what_the_drive_derates():
    """Speed loop held 100 rpm below its reference for 90 s (a load the drive cannot carry continuously,
    shaft held at 800 rpm): the controller overloads for t_peak - t_peak_margin, then holds the continuous
    envelope; the drive never clips a reference (WARN_CURRENT_LIMIT) nor derates (FAULT_PEAK_DERATE)."""
    from plant.pmsm import FAULT_PEAK_DERATE, WARN_CURRENT_LIMIT
    d, c = PMSMDrive(D, dt=0.01), DriveController(C)
    w = 800.0 * RPM
    overload = 0.0
    for _ in range(9000):
        co = c.step(0.01, DriveCtrlIn(900.0, 800.0, 750.0, True, MODE_SPEED))
        o = d.step(0.01, DriveIn(co.id_ref, co.iq_ref, co.enable, 750.0, w))
        assert not o.fault & (WARN_CURRENT_LIMIT | FAULT_PEAK_DERATE)
        overload += 0.01 * o.overload
    assert overload == pytest.approx(D.t_peak - C.t_peak_margin, abs=0.05)
    assert d.peak_used < D.t_peak
    assert co.torque_ref == pytest.approx(c.envelope(800.0, 750.0, continuous=True)[1], rel=1e-6)


def test_flying_start_from_the_measured_torque():
    """Enabled at speed with the measured torque given: the first reference equals it (bumpless), for any
    set-point weight b; without the measurement it starts from zero torque."""
    c = DriveController(C)
    o = c.step(0.01, DriveCtrlIn(650.0, 650.0, 750.0, True, MODE_SPEED, torque_nm=411.0))
    assert o.torque_ref == pytest.approx(411.0, abs=1e-9)
    c = DriveController(C)
    o = c.step(0.01, DriveCtrlIn(700.0, 650.0, 750.0, True, MODE_SPEED, torque_nm=411.0))
    assert o.torque_ref == pytest.approx(411.0, abs=1e-9)
    assert DriveController(C).step(0.01, DriveCtrlIn(650.0, 650.0, 750.0, True, MODE_SPEED)).torque_ref == 0.0


def _speed_step(dt=1e-3, t_end=3.0, p_load=150e3):
    """0 -> 2000 rpm: controller + drive model + inertia J_motor + J_prop/gear^2, load T = k w^2."""
    d, c = PMSMDrive(D, dt=dt), DriveController(C)
    j = D.J_motor + 11.6 / 3.882 ** 2
    w_ref = 2000.0 * RPM
    k = p_load / w_ref ** 3
    w, hist = 0.0, []
    for n in range(round(t_end / dt)):
        co = c.step(dt, DriveCtrlIn(2000.0, w / RPM, 750.0, True, MODE_SPEED))
        o = d.step(dt, DriveIn(co.id_ref, co.iq_ref, co.enable, 750.0, w))
        w += dt * (o.torque - k * w * w) / j
        hist.append(((n + 1) * dt, w / RPM, co.torque_ref, o))
    return hist


def test_speed_step_0_to_2000_rpm_no_overshoot():
    hist = _speed_step()
    speeds = [h[1] for h in hist]
    peak = max(speeds)
    t_settle = next(t for t, s, _, _ in reversed(hist) if abs(s - 2000.0) > 0.02 * 2000.0)
    print(f"\nspeed step: peak {peak:.1f} rpm ({(peak / 2000 - 1) * 100:+.2f} %), 2 % settling {t_settle:.2f} s, "
          f"final {speeds[-1]:.2f} rpm, max torque ref {max(h[2] for h in hist):.0f} N m")
    assert peak <= 1.05 * 2000.0                          # ch. 5.2.3.4: no overshoot beyond 5 %
    assert t_settle < 1.5
    assert speeds[-1] == pytest.approx(2000.0, abs=1.0)
    for t, s, tref, o in hist:
        w = s * RPM
        assert abs(tref) <= D.T_peak + 1e-9 and abs(tref * w) <= D.P_max * (1 + 1e-9)
        assert abs(o.p_dc - (o.p_mech + o.p_copper + o.p_iron + o.p_stored + o.p_inverter)) <= 0.005 * max(abs(o.p_dc), 1e3)
    late = [o for t, s, _, o in hist if t > 2.0]
    assert not any(o.fault & WARN_VOLTAGE_SAT for o in late)
    assert late[-1].torque == pytest.approx(150e3 / (2000 * RPM) * (speeds[-1] / 2000) ** 2, rel=0.01)


def test_small_speed_step_unloaded_no_overshoot():
    d, c = PMSMDrive(D, dt=1e-3), DriveController(C)
    j, w, peak = D.J_motor + 11.6 / 3.882 ** 2, 1500.0 * RPM, 0.0
    for n in range(5000):
        ref = 1500.0 if n < 2000 else 1600.0
        co = c.step(1e-3, DriveCtrlIn(ref, w / RPM, 750.0, True, MODE_SPEED))
        o = d.step(1e-3, DriveIn(co.id_ref, co.iq_ref, co.enable, 750.0, w))
        w += 1e-3 * o.torque / j
        if n >= 2000:
            peak = max(peak, w / RPM)
    assert peak - 1600.0 <= 0.05 * 100.0 and w / RPM == pytest.approx(1600.0, abs=0.5)


def test_speed_step_large_plant_steps():
    for dt in (5e-3, 10e-3):
        hist = _speed_step(dt=dt)
        assert max(h[1] for h in hist) <= 1.05 * 2000.0
        assert hist[-1][1] == pytest.approx(2000.0, abs=2.0)


@pytest.mark.parametrize("t_nm", [500.0, 1000.0, 1200.0, 1500.0])
def test_field_weakening_boundary_vs_closed_form(t_nm):
    """Where the MTPA point of a torque meets the voltage limit. Closed form (PARAMETERS.md s.4, no Rs):
    w_base = V / sqrt((Ld id + psi)^2 + (Lq iq)^2) on the closed-form MTPA currents, at V = 433 V (Table 27)
    and at the table's margin 0.95 x 433 V; with Rs and the (1 + Rs/Ri) factor of eq. 5-18 (bisection
    here) the onset moves a further ~4-5 % down. The table's onset (the first 50 rpm grid speed where its
    point has the voltage limit active) lies on the Rs boundary, i.e. below the margin-free closed form by
    the stated margin and the resistive drop."""
    dL = D.Lq - D.Ld
    lo, hi = 0.0, 2000.0
    for _ in range(100):
        iq = 0.5 * (lo + hi)
        idd = D.psi_m / (2 * dL) - math.sqrt(D.psi_m ** 2 / (4 * dL * dL) + iq * iq)
        lo, hi = (iq, hi) if torque_of(idd, iq) < t_nm else (lo, iq)
    v433 = D.v_dc_nom / math.sqrt(3.0)
    assert v433 == pytest.approx(433.0, abs=0.05)                                     # Table 27
    n_cf = v433 / math.hypot(D.Ld * idd + D.psi_m, D.Lq * iq) / D.pole_pairs / RPM
    n_margin = C.mtpa_v_margin * n_cf                                                 # w_base is linear in V
    lo, hi = 100.0, n_cf
    for _ in range(80):
        n = 0.5 * (lo + hi)
        lo, hi = (n, hi) if math.hypot(*volt(idd, iq, n)) < VMAX else (lo, n)
    n_rs = n
    i = T_GRID.index(t_nm)
    onset = next(n for j, n in enumerate(N_GRID)
                 if math.hypot(*volt(TABLE["iod_A"][j][i], TABLE["ioq_A"][j][i], n)) >= 0.999 * VMAX)
    print(f"\n{t_nm:.0f} N m: closed form {n_cf:.0f} rpm at 433 V, {n_margin:.0f} rpm with the margin, "
          f"{n_rs:.0f} rpm with Rs; table onset {onset:.0f} rpm")
    assert n_rs < n_margin < n_cf and 0.93 < n_rs / n_margin < 0.99
    assert n_rs - 1.0 <= onset <= n_rs + (N_GRID[1] - N_GRID[0]) + 1.0
