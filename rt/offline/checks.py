"""The model checks of `beips validate` (rt/offline/validate.py writes them up): each check runs a plant or
controller model against its thesis source and returns report rows plus the data of its figure.

A row states what was compared, the model's value, the reference and where the reference comes from,
and its status:
    validated   the reference is data the model was not fitted to (thesis tables, text, the experiment)
    calibrated  the model (or the load profile) was tuned to this reference: agreement is by construction
    identity    physics the model must satisfy exactly (closed forms, Coulomb counting, energy balance)
    choice      a documented modelling decision where the thesis is silent or inconsistent
    plausibility  compared with a thesis figure under a tolerance that is a judgement, not a source (the
                thesis' own model behind the figure is not published): a sanity check, not a validation
References are computed here from the thesis numbers and the parameter file, never from model output.
Every row with a tolerance says where the tolerance comes from (`tol`): the precision the thesis states a
figure with, a derived bound, the fit residual of a calibration, or a numerical criterion with its reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from plant import reference

RPM = math.pi / 30.0


@dataclass(slots=True)
class Row:
    group: str
    check: str
    model: str
    reference: str
    source: str
    status: str                  # validated | calibrated | identity | choice | plausibility
    ok: bool | None = None       # against the stated tolerance (None: reported, no tolerance)
    note: str = ""
    tol: str = ""                # the tolerance and where it comes from (every row with an `ok` has one)


@dataclass
class Section:
    name: str
    rows: list = field(default_factory=list)
    figure: dict = field(default_factory=dict)    # data for rt.offline.validate's plots

    def add(self, *a, **kw) -> Row:
        r = Row(self.name, *a, **kw)
        self.rows.append(r)
        return r


def thevenin_rise_rate(p, i_charge: float) -> float:
    """Upper bound [V/s] of the rise of the pack's Thevenin voltage OCV - v1 - v2 while charging at i_charge:
    i (dOCV/dSOC / Q + 1/C1 + 1/C2) with the Table 15 values at the top of the table (pack scaling x 3S20P,
    the OCV slope up to OCV(1) = 630 V). The shore charger's voltage limit acts at the start of each step,
    so the node may pass 630 V by this rate times one plant step."""
    b = p.battery
    ns, np_ = int(b.n_series), int(b.n_parallel)
    slope = (b.module_v_max - b.ocv_table[-1]) * ns / (1.0 - b.soc_table[-1])
    q_as = b.module_capacity_Ah * np_ * 3600.0
    return i_charge * (slope / q_as + ns / (np_ * b.c1_table[-1]) + ns / (np_ * b.c2_table[-1]))


# ------------------------------------------------------------------------------------------- battery
def battery(p) -> Section:
    """Table 15 pack model, ch. 5.2.4 cycles (Figs. 90-91), the SOC clamp."""
    sec = Section("battery")
    soc_1c, hist = _battery_cycle(p, sec)
    _battery_charger(p, sec, soc_1c)
    _battery_clamp(p, sec)
    sec.figure = hist
    return sec


def _pack(p):
    import numpy as np
    b = p.battery
    ns, np_ = int(b.n_series), int(b.n_parallel)
    soc_t = np.array(b.soc_table)
    xs = np.r_[0.0, soc_t, 1.0]
    ocv = lambda s: float(np.interp(s, xs, np.r_[b.module_v_min, b.ocv_table, b.module_v_max] * ns))
    res = lambda s, name: float(np.interp(s, soc_t, getattr(b, name))) * ns / np_
    return b.module_capacity_Ah * np_ * 3600.0, ocv, res


def _battery_cycle(p, sec: Section):
    """Fig. 90: 1C for 3000 s from 100 %, rest, then an ideal 5C charge to the 630 V cut-off."""
    from scipy.optimize import brentq

    from plant.battery import Battery, BatteryIn
    q_as, ocv, res = _pack(p)
    bat = Battery(p.battery, soc0=1.0)
    t_hist, soc_hist, v_hist = [0.0], [1.0], [bat.ocv(1.0)]
    for k in range(3000):                                   # Fig. 90: 1C for 3000 s from 100 %
        o = bat.step(1.0, BatteryIn(1000.0, True))
        if k % 10 == 9:
            t_hist.append(k + 1.0), soc_hist.append(o.soc), v_hist.append(o.v_term)
    soc_1c = o.soc
    cc = 1 - 3000.0 * 1000.0 / q_as
    sec.add("1C (1000 A) discharge for 3000 s from SOC 1.0: end SOC", f"{soc_1c:.4f}", f"{cc:.4f} (Coulomb count)",
            "thesis Table 19 (1000 Ah)", "identity", abs(soc_1c - cc) < 1e-9, tol="1e-9: floating point")
    sec.add("... against the thesis' figure", f"{soc_1c:.3f}", "0.17", "thesis ch. 5.2.4 / Fig. 90 ('sits at 17% SOC')",
            "validated", abs(soc_1c - 0.17) <= 0.005,
            tol="+-0.005: the precision of the thesis' '17%' (whole percent)")
    for _ in range(200):                                    # rest until the charger engages at 3200 s
        o = bat.step(1.0, BatteryIn(0.0, True))
    soc0, t = o.soc, 0.0
    while o.v_term < 630.0 and t < 1200.0:                  # ideal 5C = 5000 A (Table 29) to the 630 V cut-off
        o = bat.step(0.5, BatteryIn(-5000.0, True))
        t += 0.5
        if int(t * 2) % 20 == 0:
            t_hist.append(3200.0 + t), soc_hist.append(o.soc), v_hist.append(o.v_term)
    s_qs = brentq(lambda s: ocv(s) + 5000.0 * (res(s, "r0_table") + res(s, "r1_table") + res(s, "r2_table")) - 630.0,
                  0.5, 1.0)
    sec.add("5C (5000 A, ideal source) charge from there to 630 V: cut-off SOC", f"{o.soc:.3f}",
            f"{s_qs:.3f} (Table 15 quasi-static: OCV + I (R0+R1+R2) = 630 V)", "thesis Table 15 x 3S20P (eqs. 2-46..2-53)",
            "identity", abs(o.soc - s_qs) < 0.01,
            "the RC time constants (<= 25 s above SOC 0.6) are short against the ~70 s per 10 % SOC at 5C",
            tol="+-0.01: the RC branches lag the quasi-static reference by at most their time constant (<= 25 s, "
                "0.035 SOC at 5C) and are nearly charged at the cut-off")
    sec.add("... against the thesis' claim", f"{o.soc:.3f}", "0.92", "thesis ch. 5.2.4 / Fig. 90 ('reached 92% SOC')",
            "plausibility", abs(o.soc - 0.92) < 0.10,
            "the thesis' own fitted pack model is not published; Table 15 is not tuned to hit 92 % (PARAMETERS.md s.5)",
            tol="plausibility: +-0.10 is a judgement, no source")
    sec.add("... SOC restored", f"{o.soc - soc0:.3f}", "0.75",
            "thesis ch. 5.2.4 ('75% of the pack's energy ... approximately 8 minutes')", "plausibility",
            abs(o.soc - soc0 - 0.75) < 0.10, "follows the cut-off SOC above",
            tol="plausibility: +-0.10 is a judgement, no source")
    sec.add("... time to the cut-off", f"{t / 60:.1f} min", "~8 min",
            "thesis ch. 5.2.4 ('75% of the pack's energy ... approximately 8 minutes')", "validated",
            abs(t / 60 - 8) <= 0.5, tol="+-0.5 min: 'approximately 8 minutes' is a whole number of minutes")
    return soc_1c, {"t": t_hist, "soc": soc_hist, "v": v_hist}


def _charge_run(p, mode, i_set, dt, soc0):
    """The CC/CV controller through the shore charger on the pack from soc0; (battery out, controller out,
    CC currents, time, highest voltage)."""
    from controllers.charge import ChargeController, ChargeIn
    from plant.battery import Battery, BatteryIn
    from plant.charger import ChargerIn, ShoreCharger
    bt = Battery(p.battery, soc0=soc0)
    ch, ctl = ShoreCharger(p.charger), ChargeController(p.ctrl_charge, p.battery)
    bo = bt.step(0.0, BatteryIn(0.0, True))
    co = ch.step(dt, ChargerIn(True, False, 0.0, 630.0, 0.0, bo.v_term))
    i_cc, t, v_max = [], 0.0, 0.0
    while t < 8000.0:
        c = ctl.step(dt, ChargeIn(True, True, mode, bo.v_term, bo.current, co.contactor_closed, co.i_avail, i_set))
        co = ch.step(dt, ChargerIn(True, c.contactor_req, c.i_ref, c.v_limit, 0.0, bo.v_term,
                                   bo.v_oc - bo.v1 - bo.v2, bo.r0))
        bo = bt.step(dt, BatteryIn(-co.i_out, True))
        t += dt
        v_max = max(v_max, bo.v_term)
        if c.mode == 1 and t > 5.0:
            i_cc.append(-bo.current)
        if c.done or c.fault:
            break
    return bo, c, i_cc, t, v_max


def _battery_charger(p, sec: Section, soc_1c: float) -> None:
    """The same with the shore charger's 2.76 MW rating and the CC/CV controller (rapid, then full at 1C)."""
    from controllers.charge import CHARGE_FULL, CHARGE_RAPID
    bo, c, i_cc, _, v_max = _charge_run(p, CHARGE_RAPID, None, 0.1, soc_1c)
    lo_cap = p.charger.p_max / 630.0
    sec.add("rapid 5C charge through the shore charger: CC current range above 552 V",
            f"{min(i_cc[len(i_cc) // 2:]):.0f}..{max(i_cc):.0f} A",
            f"{lo_cap:.0f} A at 630 V .. 5000 A (2.76 MW / v)", "thesis Table 29 (5000 A, 2.76 MW = 5000 A x 552 V)",
            "identity", min(i_cc) >= lo_cap * 0.99 and max(i_cc) <= 5000.0 * 1.001,
            "the power rating, not the 5C current, limits the CC phase above 552 V; the summary names it",
            tol="-1 % / +0.1 %: the charger's 0.5 s current lag behind the 100 ms controller steps")
    bound = 630.0 + 0.1 * thevenin_rise_rate(p, 5000.0)
    sec.add("rapid cut-off: highest battery voltage", f"{v_max:.4f} V",
            f"<= {bound:.3f} V (630 V + the rise within one 100 ms step)",
            "thesis Table 29 (630 V cut-off); plant/charger.py output voltage limit", "identity", v_max <= bound,
            "the charger holds the node at its 630 V limit as of the start of each step; the pack's OCV and RC "
            "voltages rise within the step (the protection acts at 640 V)",
            tol="derived: the Thevenin voltage's rise within one step (thevenin_rise_rate)")
    bo, c, _, t_full, _ = _charge_run(p, CHARGE_FULL, 1000.0, 0.2, soc_1c)
    sec.add("full CC/CV at 1C from 17 %: end", f"SOC {bo.soc:.4f}, complete={c.charge_complete}",
            "complete (|I| < 0.5 A) near 100 %", "thesis ch. 5.2.4 / Fig. 91 (CV cut-off 0.5 A)", "validated",
            bool(c.charge_complete) and bo.soc > 0.995, f"{t_full / 60:.0f} min",
            tol="SOC > 0.995, derived: at 0.5 A the pack's IR and RC drops are ~15 mV, the OCV within 15 mV of "
                "630 V is SOC > 0.9999; the margin is the 1 s hold")


def _battery_clamp(p, sec: Section) -> None:
    """The battery model alone driven past full: the SOC clamp."""
    from plant.battery import Battery, BatteryIn
    q_as = p.battery.module_capacity_Ah * p.battery.n_parallel * 3600.0
    bt = Battery(p.battery, soc0=0.905)
    for _ in range(600):
        o = bt.step(1.0, BatteryIn(-5000.0, True))
    q_exp = -5000.0 * 600.0 - (0.905 - 1.0) * q_as
    sec.add("battery model alone, 5C for 600 s from SOC 0.905: SOC / charge past full",
            f"{o.soc:.4f} / {o.charge_clamp_C / 3600:.1f} Ah in {o.soc_clamps} clamped steps",
            f"1.0 / {q_exp / 3600:.1f} Ah (Coulomb count)", "thesis Table 19 (1000 Ah); plant/battery.py SOC clamp",
            "identity", o.soc == 1.0 and abs(o.charge_clamp_C - q_exp) < 1e-3 * abs(q_exp),
            "unclamped, the same charge took the SOC to 1.69 (679.6 V)", tol="1e-3 relative: floating point over 600 steps")


# --------------------------------------------------------------------------------------------- drive
def _mtpa_cf(T: float, d) -> tuple[float, float]:
    """Closed-form MTPA (PARAMETERS.md s.4): id = psi/(2 dL) - sqrt(psi^2/(4 dL^2) + iq^2), T by bisection."""
    dL = d.Lq - d.Ld
    c = d.psi_m / (2 * dL)
    lo, hi = 0.0, 3000.0
    for _ in range(100):
        iq = 0.5 * (lo + hi)
        idd = c - math.sqrt(c * c + iq * iq)
        t = 1.5 * d.pole_pairs * (d.psi_m * iq + (d.Ld - d.Lq) * idd * iq)
        lo, hi = (iq, hi) if t < T else (lo, iq)
    return c - math.sqrt(c * c + iq * iq), iq


def _torque_at(i_mag: float, d) -> float:
    lo, hi = 0.0, 5000.0
    for _ in range(100):
        t = 0.5 * (lo + hi)
        lo, hi = (t, hi) if math.hypot(*_mtpa_cf(t, d)) < i_mag else (lo, t)
    return t


def drive(p) -> Section:
    """Table 27 limits and their resolution, the MTPA table vs the closed form, the field-weakening boundary,
    the overload budget of plant and controller."""
    from controllers.drive import load_table
    sec = Section("drive")
    d, c = p.drive, p.ctrl_drive
    _drive_limits(sec, d)
    tab = load_table(c.mtpa_table)
    _drive_mtpa(sec, d, c, tab)
    fw = _drive_fw(sec, d, c, tab)
    _drive_overload(sec, d, c)
    sec.figure = {"speed": tab["grid"]["speed_rpm"], "tmax": tab["T_max_Nm"], "tmax_c": tab["T_max_cont_Nm"],
                  "fw": fw, "T_peak": d.T_peak, "T_cont": d.T_cont}
    return sec


def _drive_limits(sec: Section, d) -> None:
    t_4277 = _torque_at(427.7, d)
    i_1500 = math.hypot(*_mtpa_cf(1500.0, d))
    i_3500 = math.hypot(*_mtpa_cf(3500.0, d))
    sec.add("Table 27 maximum line current 427.7 A on MTPA: torque", f"{t_4277:.0f} N m", "1500 N m continuous",
            "thesis Tables 26-27 (closed-form MTPA, PARAMETERS.md s.4)", "choice", None,
            "inconsistent by 1.3 %: 427.7 A is the thesis' estimate at an assumed PF 0.9")
    sec.add("current for 1500 N m / for the 3500 N m peak on MTPA", f"{i_1500:.1f} A / {i_3500:.0f} A",
            "Table 27: 427.7 A (no peak current stated)", "thesis Tables 26-27", "choice", None,
            "ch. 7: 'short-term overload conditions at high torque are permissible'")
    sec.add("chosen limits ([drive], shared by plant and controller)",
            f"I_cont {d.I_cont:g} A, I_peak {d.I_peak:g} A for {d.t_peak:g} s (recovers over {d.t_cool:g} s)",
            "torques of Table 27 (manufacturer map, Fig. 73) kept; currents follow them",
            "plant/params/klitsa.toml [drive]", "choice", abs(d.I_cont - i_1500) < 0.1 and d.I_peak >= i_3500,
            tol="0.1 A: the parameter's printed precision")


def _drive_mtpa(sec: Section, d, c, tab) -> None:
    """The MTPA table against the closed form, the lookup at the sheet's example, the envelopes."""
    from controllers.drive import DriveController
    g = tab["grid"]
    worst = 0.0
    n_pts = 0
    vmax = c.mtpa_v_margin * d.v_dc_nom / math.sqrt(3.0)
    dL = d.Lq - d.Ld
    kri = 1 + d.Rs / d.Ri
    for j, n in enumerate(g["speed_rpm"]):
        if n > 1000.0:
            break
        w = d.pole_pairs * n * RPM
        for i, tq in enumerate(g["torque_Nm"]):
            if not tab["feasible"][j][i] or tq == 0.0:
                continue
            iod, ioq = tab["iod_A"][j][i], tab["ioq_A"][j][i]
            v = math.hypot(d.Rs * iod - kri * w * d.Lq * ioq, d.Rs * ioq + kri * w * (d.Ld * iod + d.psi_m))
            if v > 0.999 * vmax:
                continue                              # voltage limit active: field weakening, not MTPA
            idc = d.psi_m / (2 * dL) - math.sqrt(d.psi_m ** 2 / (4 * dL * dL) + ioq * ioq)
            worst = max(worst, abs(iod - idc) / math.hypot(iod, ioq))
            n_pts += 1
    sec.add(f"MTPA table vs closed form at <= 1000 rpm ({n_pts} points): max |i_d - i_d,cf| / |i|", f"{100 * worst:.2f} %",
            "< 1 % (iron loss Ri shifts the optimum a little)", "PARAMETERS.md s.4 closed form; eqs. 5-13..5-18",
            "identity", worst < 0.01,
            tol="1 %: the iron-loss current (Rs/Ri ~ 5e-4 of the voltage, the Ri branch) moves the optimum by less")
    id_ex = d.psi_m / (2 * dL) - math.sqrt(d.psi_m ** 2 / (4 * dL * dL) + 300.0 ** 2)
    t_ex = 1.5 * d.pole_pairs * (d.psi_m * 300.0 + (d.Ld - d.Lq) * id_ex * 300.0)
    iod, ioq = DriveController(c).mtpa(t_ex, 0.0, 750.0)
    sec.add("MTPA lookup at iq 300 A (the parameter sheet's example)", f"id {iod:.1f} A, iq {ioq:.1f} A, T {t_ex:.0f} N m",
            "id about -78 A, T about 1043 N m", "PARAMETERS.md s.4", "validated",
            abs(iod - id_ex) < 0.01 * abs(id_ex) + 0.5 and abs(t_ex - 1043) < 2,
            tol="1 % + 0.5 A of i_d (the table's 100 N m grid, interpolated); 2 N m: the sheet rounds to whole N m")
    i0 = g["speed_rpm"].index(0.0)
    sec.add("torque envelopes at standstill: continuous (I_cont) / peak (I_peak)",
            f"{tab['T_max_cont_Nm'][i0]:.0f} / {tab['T_max_Nm'][i0]:.0f} N m",
            f"{_torque_at(d.I_cont, d):.0f} / {_torque_at(d.I_peak, d):.0f} N m (closed form)", "thesis Tables 26-27",
            "identity", abs(tab["T_max_cont_Nm"][i0] - _torque_at(d.I_cont, d)) < 2.0,
            tol="2 N m: the table's envelope is bisected to 1 N m (tools/mtpa_tables.py)")



def _drive_fw(sec: Section, d, c, tab) -> list:
    """Where the MTPA point of a torque meets the voltage limit: the table against eq. 5-18."""
    g = tab["grid"]
    vmax = c.mtpa_v_margin * d.v_dc_nom / math.sqrt(3.0)
    # field-weakening boundary: where the MTPA point of a torque meets the voltage limit
    def n_base(T, v, rs=False):
        idd, iq = _mtpa_cf(T, d)
        if not rs:
            return v / math.hypot(d.Ld * idd + d.psi_m, d.Lq * iq) / d.pole_pairs / RPM
        lo, hi = 100.0, 4000.0                        # with Rs (and the (1 + Rs/Ri) factor), eq. 5-18
        for _ in range(80):
            n = 0.5 * (lo + hi)
            w, k = d.pole_pairs * n * RPM, 1 + d.Rs / d.Ri
            vv = math.hypot(d.Rs * idd - k * w * d.Lq * iq, d.Rs * iq + k * w * (d.Ld * idd + d.psi_m))
            lo, hi = (n, hi) if vv < v else (lo, n)
        return n

    def onset(T):
        """Lowest grid speed at which the table point for T has the voltage limit (eq. 5-18) active."""
        i = g["torque_Nm"].index(T)
        for j, n in enumerate(g["speed_rpm"]):
            w, k = d.pole_pairs * n * RPM, 1 + d.Rs / d.Ri
            iod, ioq = tab["iod_A"][j][i], tab["ioq_A"][j][i]
            v = math.hypot(d.Rs * iod - k * w * d.Lq * ioq, d.Rs * ioq + k * w * (d.Ld * iod + d.psi_m))
            if v >= 0.999 * vmax or not tab["feasible"][j][i]:
                return n
        return math.nan
    v433 = d.v_dc_nom / math.sqrt(3.0)
    fw = []
    for T in (500.0, 1000.0, 1200.0, 1500.0, 2500.0):
        a, b_, r_, o_ = n_base(T, v433), n_base(T, c.mtpa_v_margin * v433), n_base(T, c.mtpa_v_margin * v433, True), onset(T)
        fw.append((T, a, b_, r_, o_))
        sec.add(f"field-weakening onset at {T:.0f} N m", f"table: {o_:.0f} rpm",
                f"closed form {a:.0f} rpm at 433 V; {b_:.0f} rpm with the {c.mtpa_v_margin:g} margin; "
                f"{r_:.0f} rpm with Rs", "thesis Table 27 (433 V), eq. 5-18; [ctrl_drive] mtpa_v_margin",
                "identity", r_ - 1.0 <= o_ <= r_ + g["speed_rpm"][1] + 1.0 if T <= 1500.0 else abs(o_ - r_) <= 60.0,
                "the table grid is 50 rpm; the margin is the current regulator's voltage headroom, the plant's "
                "inverter has the full circle",
                tol="one 50 rpm grid step of the table (above 1500 N m: 60 rpm, the grid's interpolation)")

    return fw


def _drive_overload(sec: Section, d, c) -> None:
    """The controller against a load it cannot hold continuously (1800 N m at 800 rpm)."""
    from controllers.drive import MODE_SPEED, DriveController, DriveCtrlIn
    from plant.pmsm import FAULT_PEAK_DERATE, WARN_CURRENT_LIMIT, DriveIn, PMSMDrive
    # overload budget: the controller against a load it cannot hold continuously (1800 N m at 800 rpm)
    dr, ctl = PMSMDrive(d, dt=0.01), DriveController(c)
    w = 800.0 * RPM
    t_fall, clipped, derated, overload = None, 0, 0, 0.0
    for k in range(int(90.0 / 0.01)):
        co = ctl.step(0.01, DriveCtrlIn(900.0, w / RPM, 750.0, True, MODE_SPEED))
        o = dr.step(0.01, DriveIn(co.id_ref, co.iq_ref, co.enable, 750.0, w))
        clipped += bool(o.fault & WARN_CURRENT_LIMIT)
        derated += bool(o.fault & FAULT_PEAK_DERATE)
        overload += 0.01 * o.overload
        if t_fall is None and ctl.derated:
            t_fall = (k + 1) * 0.01
    sec.add("speed loop held 100 rpm below its reference for 90 s (torque at the envelope)",
            f"overload {overload:.1f} s, continuous envelope from {t_fall:.2f} s; drive clipped {clipped}, derated {derated} steps",
            f"overload <= t_peak - t_peak_margin = {d.t_peak - c.t_peak_margin:g} s; 0 clipped, 0 derated",
            "[drive] t_peak, [ctrl_drive] t_peak_margin (one set of limits)", "identity",
            overload <= d.t_peak - c.t_peak_margin + 0.05 and clipped == 0 and derated == 0,
            "the controller never asks for a torque the drive would derate",
            tol="0.05 s: five 10 ms steps of the controller's overload counter")


# ---------------------------------------------------------------------------------------- converters
def load_sharing(p) -> Section:
    """Tables 23-24: the capacity factors of the 270/250 kW load-sharing rule."""
    from controllers.load_sharing import LoadSharingController, LoadSharingIn
    from plant.dcbus import DCGrid, DCGridIn

    sec = Section("load sharing")
    cases = {"transit low (2 x 100 kW + 10 kW)": (100e3, 10e3, (0.70, 0.0)),
             "transit high (2 x 200 kW + 35 kW)": (200e3, 35e3, (0.73, 0.73)),
             "berth low (2 x 25 kW + 10 kW)": (25e3, 10e3, (0.20, 0.0)),
             "berth high (2 x 37.5 kW + 35 kW)": (37.5e3, 35e3, (0.367, 0.0))}
    for name, (p_eng, hotel, ref) in cases.items():
        g = DCGrid(p.converter, p.dcbus, n_converters=2)
        ctl = LoadSharingController(p.ctrl_converter, n_converters=2)
        for _ in range(300):
            cc = ctl.step(1e-3, LoadSharingIn(p_meas=2 * p_eng + hotel, v_batt=552.0))
            o = g.step(1e-3, DCGridIn(cc.enables, cc.v_set, p_eng, p_eng, hotel, 552.0,
                                      cc.i_lim_discharge, cc.i_lim_charge))
        cf = (o.conv1.capacity_factor, o.conv2.capacity_factor)
        sec.add(f"{name}: capacity factor conv 1 / conv 2", f"{cf[0]:.3f} / {cf[1]:.3f}", f"{ref[0]} / {ref[1]}",
                "thesis Table 24 (two 300 kW converters, second one in above 270 kW)", "validated",
                abs(cf[0] - ref[0]) < 0.006 and abs(cf[1] - ref[1]) < 0.006,
                tol="+-0.006: Table 24 prints two decimals (+-0.005) and the converter losses differ from its "
                    "loss-free arithmetic by < 0.001")
    return sec


# ----------------------------------------------------------------------------------------------- hull
CFD_U, CFD_R_KN = reference.table13()            # ch. 4.1.5 table (Table 13), "Hull Res." (plant/reference)


def hull(p) -> Section:
    from plant.hull import Hull

    sec = Section("hull")
    h = Hull(p)
    errs = [(h.resistance(u) / 1e3 - r) / r for u, r in zip(CFD_U, CFD_R_KN)]
    sec.add("bare-hull resistance at the 7 CFD speeds (3.69..4.80 m/s): max |error|",
            f"{100 * max(abs(e) for e in errs):.1f} %", "< 5 %", "thesis ch. 4.1.5 table (Table 13, 'Hull Res.'); eq. 4-2",
            "calibrated", max(abs(e) for e in errs) < 0.05,
            "CT_max was fitted to these 7 points (tools/fit_hull.py) with Xu, alpha of Table 10: agreement by construction",
            tol="5 %: the fit's own largest residual (3.9 %, tools/fit_hull.py) rounded up")
    sec.figure = {"u": [0.1 * k for k in range(1, 56)], "r": [h.resistance(0.1 * k) / 1e3 for k in range(1, 56)]}
    return sec


# ------------------------------------------------------------------------------------------ thruster
TABLE13_JKT = ((0.65, 0.17), (0.63, 0.18), (0.65, 0.17), (0.63, 0.18), (0.60, 0.20), (0.58, 0.21), (0.64, 0.18),
               (0.62, 0.19), (0.65, 0.17), (0.63, 0.19), (0.64, 0.18), (0.61, 0.19), (0.65, 0.17), (0.62, 0.17))
KTN_POLY = ((0.076594, 0, 0), (0.075223, 0, 1), (-0.061881, 0, 2), (-0.138094, 0, 3), (-0.37062, 0, 5),
            (0.323447, 0, 6), (-0.271337, 1, 0), (-0.687921, 1, 1), (0.225189, 1, 2), (-0.081101, 1, 6),
            (0.666028, 2, 0), (0.734285, 2, 2), (-0.202467, 3, 0), (-0.54249, 3, 2), (-0.016149, 3, 6),
            (0.099819, 4, 3), (0.030084, 5, 1), (-0.001876, 6, 2))
# Ka4-70 / 19A nozzle-thrust polynomial (KTn, same source as [thruster] kt_poly: see its provenance note);
# used here only to split the total thrust into propeller and duct shares for the Table 5 comparison.


def thruster(p) -> Section:
    from plant.thruster import ThrusterMap

    sec = Section("thruster")
    t = p.thruster
    mp = ThrusterMap(t)
    err = max(abs(mp.kt_kq(j, 0.0)[0] - kt) for j, kt in TABLE13_JKT)
    sec.add("KT at the 14 first-quadrant data points (J 0.58..0.65)", f"max |error| {err:.3f}", "<= 0.02",
            "thesis ch. 4.1.5 table (Table 13)", "calibrated", err <= 0.02,
            f"P/D = {t.pitch_ratio} fitted to these points (tools/fit_thruster.py)",
            tol="0.02: the fit's own largest residual (0.018, tools/fit_thruster.py) rounded up")
    worst = 0.0
    for i, j in enumerate(t.table5_J):
        for k, a in enumerate(t.table5_alpha_deg):
            v = t.table5_KT[i][k]
            if v == v:
                worst = max(worst, abs(mp.kt_kq(j, a)[0] - v), abs(mp.kt_kq(j, a)[1] - t.table5_KQ[i][k]))
    sec.add("KT, KQ at the 34 oblique-flow CFD points", f"max |error| {worst:.1e}", "0 (table nodes)",
            "thesis Table 5", "identity", worst < 1e-9, "the lookup is built on the Table 5 grid", tol="1e-9: floating point")
    pd = t.pitch_ratio
    poly = lambda cs, j: sum(cc * pd ** x * j ** y for cc, x, y in cs)
    j0 = t.table5_J[0]
    kt_tot, kt_n, kq = poly(t.kt_poly, j0), poly(KTN_POLY, j0), poly(t.kq_poly, j0)
    sec.add(f"low J: KT at J = {j0} (alpha 0) - polynomial total / propeller only (total - KTn)",
            f"{kt_tot:.3f} / {kt_tot - kt_n:.3f}", f"{t.table5_KT[0][0]} (30 deg; 0.24 from 30 to 90 deg)",
            "thesis Table 5; Ka4-70/19A polynomials (Oosterveld 1970, see [thruster] kt_poly)", "validated", None,
            f"total 1.9x the CFD; the propeller-only share within {100 * abs(kt_tot - kt_n - 0.24) / 0.24:.0f} %: "
            "Table 5 most likely omits the duct thrust")
    sec.add(f"low J: KQ at J = {j0} - polynomial", f"{kq:.4f}", f"{t.table5_KQ[0][0]}", "thesis Table 5", "validated",
            None, "10 % apart: this sets the berth power at idle (J = 0)")
    m5 = ThrusterMap(p.replace(**{"thruster.low_j_source": "table5"}).thruster)
    sec.add("bollard KT, KQ with low_j_source = polynomial / table5",
            f"{mp.kt0:.3f}, {mp.kq0:.4f} / {m5.kt0:.3f}, {m5.kq0:.4f}", "choice between the two sources",
            "[thruster] low_j_source (default polynomial)", "choice", None,
            f"in use: {mp.low_j_source}")
    js = [0.02 * k for k in range(0, 50)]
    sec.figure = {"J": js, "kt_poly": [mp.kt_kq(j, 0.0)[0] for j in js], "kt_t5": [m5.kt_kq(j, 0.0)[0] for j in js],
                  "kt_prop": [max(poly(t.kt_poly, j) - poly(KTN_POLY, j), 0.0) for j in js],
                  "kq_poly": [mp.kt_kq(j, 0.0)[1] for j in js], "kq_t5": [m5.kt_kq(j, 0.0)[1] for j in js],
                  "J5": list(t.table5_J), "kt5_30": [r[0] for r in t.table5_KT], "kq5_30": [r[0] for r in t.table5_KQ],
                  "data": TABLE13_JKT}
    return sec


# --------------------------------------------------------------------------------- protection window
def protection(p) -> Section:
    """A misbehaving controller commanding the plant directly, in each direction (plant/protection.py)."""
    from plant.klitsa import KlitsaPlant, PlantIn
    from plant.protection import BATT_FAULT_NAMES

    sec = Section("protection")
    q_as = p.battery.module_capacity_Ah * p.battery.n_parallel * 3600.0
    chg = dict(shore_connected=True, charger_contactor_req=True, charger_i_ref=500.0, charger_v_limit=700.0,
               berth=True, prescribed_speed=0.0, hotel_ac_w=0.0)
    p700 = p.replace(**{"charger.v_max": 700.0, "charger.v_trip_margin": 100.0})
    cases = (("500 A shore charge asking 700 V from SOC 0.99 (charger limit 630 V)", p, 0.99, PlantIn(**chg), 120.0,
              None, None),
             ("... with a charger whose own limit is 700 V", p700, 0.99, PlantIn(**chg), 120.0, "SOC_HIGH",
              (1.0 - 0.99) * q_as / 500.0),
             ("60 kW hotel load from SOC 0.01", p, 0.01, PlantIn(hotel_ac_w=60e3, berth=True, prescribed_speed=0.0),
              330.0, "SOC_LOW", None))
    for name, pp, soc0, inp, t_end, code, t_exp in cases:
        pl = KlitsaPlant(pp, dynamics="prescribed", soc0=soc0)
        s_lo, s_hi, v_hi, t_trip, cause = 1.0, 0.0, 0.0, None, None
        for _ in range(int(t_end / 0.01)):
            o = pl.step(0.01, inp)
            s_lo, s_hi, v_hi = min(s_lo, o.battery.soc), max(s_hi, o.battery.soc), max(v_hi, o.battery.v_term)
            if t_trip is None and o.protection.battery_trip:
                t_trip, cause = o.t, BATT_FAULT_NAMES[o.protection.battery_fault]
        if code is None:
            sec.add(f"misbehaving controller: {name}", f"no trip; SOC {s_hi:.4f} max, {v_hi:.3f} V max",
                    "held at the charger's 630 V limit, SOC < 1", "thesis Table 29 (630 V); plant/charger.py",
                    "identity", t_trip is None and s_hi < 1.0 and v_hi <= 630.0 + 0.01 * thevenin_rise_rate(pp, 500.0),
                    "the shore charger's own output limit protects the pack",
                    tol="derived: 630 V plus the Thevenin rise within one 10 ms step (thevenin_rise_rate)")
            continue
        ref = f"{code}; SOC within 0..1"
        if t_exp is not None:
            ref += f"; full after {t_exp:.0f} s (Coulomb count)"
        sec.add(f"misbehaving controller: {name}", f"trip {cause} at {t_trip:.1f} s; SOC {s_lo:.4f}..{s_hi:.4f}",
                ref, "thesis Tables 18/19 window; [protection] batt_soc_min/max", "identity",
                cause == code and 0.0 <= s_lo and s_hi <= 1.0 and (t_exp is None or t_exp < t_trip < t_exp + 2.5),
                "the audit's runs reached SOC 1.115 at 635 V and -0.024 at 477 V inside the voltage trips",
                tol="the trip within 2.5 s after the Coulomb-count time: the 0.1 s debounce ([protection] "
                    "batt_delay_s) and the charger's 0.5 s current lag, with margin (a numerical allowance)")
    return sec
