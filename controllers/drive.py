"""Speed / MTPA drive controller for one PMSM propulsion drive (thesis ch. 5.2.3.2, Fig. 76).

    speed PI (I-P form, anti-windup) -> torque reference -> torque limits -> MTPA lookup (i_od, i_oq)
    -> + iron-loss currents -> stator current references (id_ref, iq_ref) for the inverter's current loops
    (plant/pmsm.py).

Speed loop: T* = kp (b w_ref - w) + x_I, x_I' = ki (w_ref - w) (conditional integration: frozen while the
torque is limited in the direction of the error, and clamped to the limits). kp, ki from [ctrl_drive]
(pole placement on J_design = J_motor + J_prop/gear^2: J s^2 + kp s + ki with zeta = 1). b = 0 gives the
I-P form, whose speed-step response has no PI-zero overshoot (ch. 5.2.3.4).

Torque limits - one set with the drive model (plant/pmsm.py), read from the MTPA table header, which
tools/mtpa_tables.py copies from [drive] (I_cont, I_peak, t_peak, t_cool, T_cont, T_peak, P_max, n_max_rpm):
  overload allowed:   |T| <= min(T_peak, peak envelope of the table at this speed and DC voltage (I_peak))
  after the budget:   |T| <= min(T_cont, continuous envelope (I_cont))
  always:             |T w| <= P_max (constant-power region, Table 25/27, Fig. 73).
The overload budget mirrors the drive's: time with the stator-current reference above I_cont accumulates,
time at or below it recovers at t_peak / t_cool per second; the controller falls back to the continuous
envelope once t_peak - t_peak_margin is used (the drive derates only at t_peak) and returns to the peak
envelope when the budget has fully recovered, as the drive does. So the drive never has to clip a
reference: the controller never asks for a torque the plant will derate.

MTPA lookup (tools/mtpa_tables.py, eqs. 5-13..5-18): bilinear in torque x speed. DC-voltage scaling: the
voltage limit (Ld i_d + psi)^2 + (Lq i_q)^2 <= (Vmax/w)^2 depends on Vdc/w only (neglecting Rs), so the
table built at v_dc_nom is entered at the speed |n| v_dc_nom / v_dc. Negative speed uses the machine
symmetry (w, i_q, T) -> (-w, -i_q, -T). The table holds magnetising currents; the stator references add the
steady-state iron-loss currents i_cd = -w Lq i_oq / Ri, i_cq = w (Ld i_od + psi) / Ri (eqs. 2-65/2-66).

Modes (DBC enumeration): MODE_OFF = 0, MODE_SPEED = 1, MODE_TORQUE = 2 (torque_ref_nm is used directly,
with the same limits and a proportional over-speed roll-back above n_max_rpm; the speed integrator tracks
for a bumpless return to speed mode).

Flying start: on the first enabled step in speed mode (start of a run, or after a disable) the integrator
is set so that the first torque reference equals the measured drive torque `torque_nm` (DrvN_Status.Torque)
- at a steady operating point that is the load torque of the shaft, so a drive caught at speed neither
brakes nor jerks. Without a measurement (NaN) the start is from zero torque.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

MODE_OFF = 0
MODE_SPEED = 1
MODE_TORQUE = 2

TABLE_DIR = Path(__file__).resolve().parent / "tables"
_RPM = math.pi / 30.0


@dataclass(slots=True)
class DriveCtrlIn:
    speed_ref_rpm: float = 0.0     # rpm, motor-shaft speed reference
    speed_rpm: float = 0.0         # rpm, measured motor-shaft speed
    v_dc: float = 750.0            # V, DC-link voltage (for the voltage limit of the lookup)
    enable: bool = False
    mode: int = MODE_SPEED         # MODE_OFF / MODE_SPEED / MODE_TORQUE
    torque_ref_nm: float = 0.0     # N m, torque command in MODE_TORQUE
    torque_nm: float = math.nan    # N m, measured drive torque (DrvN_Status.Torque), used at a flying start


@dataclass(slots=True)
class DriveCtrlOut:
    id_ref: float = 0.0            # A, stator d-axis current reference (amplitude)
    iq_ref: float = 0.0            # A, stator q-axis current reference
    torque_ref: float = 0.0        # N m, limited torque reference (motoring positive)
    enable: bool = False           # inverter enable
    mode: int = MODE_OFF           # active mode


def load_table(name_or_path) -> dict:
    path = Path(name_or_path)
    if not path.is_absolute() and not path.exists():
        path = TABLE_DIR / path
    table = json.loads(path.read_text())
    if table.get("format") != "beips-mtpa-table":
        raise ValueError(f"{path}: not an MTPA table (format {table.get('format')!r})")
    return table


class DriveController:
    """Speed PI + MTPA reference generator. `step(dt, DriveCtrlIn) -> DriveCtrlOut`."""

    def __init__(self, p_ctrl_drive, table=None):
        c = p_ctrl_drive
        if table is None:
            table = c.mtpa_table
        if not isinstance(table, dict):
            table = load_table(table)
        self.table = table
        tp = table["params"]
        self.Ld, self.Lq = tp["drive.Ld"], tp["drive.Lq"]
        self.psi, self.Ri, self.p = tp["drive.psi_m"], tp["drive.Ri"], int(tp["drive.pole_pairs"])
        self.v_dc_nom = tp["drive.v_dc_nom"]
        tg, ng = table["grid"]["torque_Nm"], table["grid"]["speed_rpm"]
        self.T0, self.dT, self.nT = tg[0], tg[1] - tg[0], len(tg)
        self.n0, self.dn, self.nn = ng[0], ng[1] - ng[0], len(ng)
        self.iod, self.ioq = table["iod_A"], table["ioq_A"]
        self.tmax, self.tmin = table["T_max_Nm"], table["T_min_Nm"]
        if "T_max_cont_Nm" not in table or "drive.I_cont" not in tp:
            raise ValueError("MTPA table without the continuous envelope / drive limits: regenerate it with "
                             "tools/mtpa_tables.py")
        self.tmax_c, self.tmin_c = table["T_max_cont_Nm"], table["T_min_cont_Nm"]
        self.kp, self.ki, self.b = float(c.kp_speed), float(c.ki_speed), float(c.b_speed)
        # drive limits: the same [drive] values the plant uses (copied into the table header)
        self.I_cont, self.I_peak = float(tp["drive.I_cont"]), float(tp["drive.I_peak"])
        self.T_peak, self.T_cont, self.P_max = float(tp["drive.T_peak"]), float(tp["drive.T_cont"]), float(tp["drive.P_max"])
        self.t_peak, self.t_cool = float(tp["drive.t_peak"]), float(tp["drive.t_cool"])
        self.t_budget = self.t_peak - float(c.t_peak_margin)
        self.i_over2 = (self.I_cont * 1.001) ** 2          # the drive's overload threshold (plant/pmsm.py)
        self.w_max = float(tp["drive.n_max_rpm"]) * _RPM
        self.reset()

    def reset(self) -> None:
        self.x_i = 0.0           # speed-PI integrator, N m
        self.active = False      # enabled on the previous step
        self.peak_used = 0.0     # s
        self.derated = False

    # ---------------------------------------------------------------- lookups
    def _cell(self, n_eff: float):
        s = (n_eff - self.n0) / self.dn
        if s <= 0.0:
            return 0, 0.0
        j = int(s)
        if j >= self.nn - 1:
            return self.nn - 2, 1.0
        return j, s - j

    def envelope(self, n_rpm: float, v_dc: float, continuous: bool = False) -> tuple[float, float]:
        """(T_min, T_max) the drive can produce at this speed and DC voltage (from the table): the peak
        envelope (I_peak), or the continuous one (I_cont)."""
        n_eff = abs(n_rpm) * self.v_dc_nom / max(v_dc, 1.0)
        j, f = self._cell(n_eff)
        tmax, tmin = (self.tmax_c, self.tmin_c) if continuous else (self.tmax, self.tmin)
        hi = tmax[j] + f * (tmax[j + 1] - tmax[j])
        lo = tmin[j] + f * (tmin[j + 1] - tmin[j])
        return (lo, hi) if n_rpm >= 0.0 else (-hi, -lo)

    def mtpa(self, torque: float, n_rpm: float, v_dc: float) -> tuple[float, float]:
        """Magnetising currents (i_od, i_oq) for a torque at a speed (bilinear lookup)."""
        neg = n_rpm < 0.0
        T = -torque if neg else torque
        n_eff = abs(n_rpm) * self.v_dc_nom / max(v_dc, 1.0)
        j, fn = self._cell(n_eff)
        s = (T - self.T0) / self.dT
        if s <= 0.0:
            i, ft = 0, 0.0
        else:
            i = int(s)
            if i >= self.nT - 1:
                i, ft = self.nT - 2, 1.0
            else:
                ft = s - i
        r0, r1 = self.iod[j], self.iod[j + 1]
        a = r0[i] + ft * (r0[i + 1] - r0[i])
        b = r1[i] + ft * (r1[i + 1] - r1[i])
        iod = a + fn * (b - a)
        r0, r1 = self.ioq[j], self.ioq[j + 1]
        a = r0[i] + ft * (r0[i + 1] - r0[i])
        b = r1[i] + ft * (r1[i + 1] - r1[i])
        ioq = a + fn * (b - a)
        return (iod, -ioq) if neg else (iod, ioq)

    def stator_refs(self, iod: float, ioq: float, w_m: float) -> tuple[float, float]:
        """Stator currents = magnetising + steady-state iron-loss currents (eqs. 2-65/2-66)."""
        we = self.p * w_m
        return iod - we * self.Lq * ioq / self.Ri, ioq + we * (self.Ld * iod + self.psi) / self.Ri

    # ------------------------------------------------------------------- step
    def step(self, dt: float, inp: DriveCtrlIn) -> DriveCtrlOut:
        mode = inp.mode if inp.enable else MODE_OFF
        if mode not in (MODE_SPEED, MODE_TORQUE):
            self.x_i = 0.0
            self.active = False
            self._budget(dt, 0.0)
            return DriveCtrlOut()
        w = inp.speed_rpm * _RPM
        if not self.active and mode == MODE_SPEED:
            # flying start (enabled at speed): the first reference is the measured torque (the load torque
            # at a steady operating point), or zero without a measurement - not -kp(b w_ref - w), which with
            # the set-point weight b < 1 would brake the shaft hard on the first step
            w_ref0 = max(-self.w_max, min(self.w_max, inp.speed_ref_rpm * _RPM))
            t0 = inp.torque_nm if inp.torque_nm == inp.torque_nm else 0.0
            self.x_i = t0 - self.kp * (self.b * w_ref0 - w)
        self.active = True
        # torque limits: peak or continuous envelope (overload budget), power
        cont = self.derated
        tl = self.T_cont if cont else self.T_peak
        hi, lo = tl, -tl
        aw = abs(w)
        if aw * tl > self.P_max:
            hi, lo = self.P_max / aw, -self.P_max / aw
        elo, ehi = self.envelope(inp.speed_rpm, inp.v_dc, cont)
        hi = min(hi, ehi)
        lo = max(lo, elo)
        kp = self.kp
        if mode == MODE_SPEED:
            w_ref = max(-self.w_max, min(self.w_max, inp.speed_ref_rpm * _RPM))
            e = w_ref - w
            pterm = kp * (self.b * w_ref - w)
            t_un = pterm + self.x_i
            t_ref = max(lo, min(hi, t_un))
            if not ((t_un >= hi and e > 0.0) or (t_un <= lo and e < 0.0)):
                self.x_i += self.ki * e * dt                        # conditional integration
            self.x_i = max(lo - pterm, min(hi - pterm, self.x_i))   # keep kp(b w_ref - w) + x_I within limits
        else:
            if w > self.w_max:
                hi = max(lo, min(hi, kp * (self.w_max - w)))
            elif w < -self.w_max:
                lo = min(hi, max(lo, kp * (-self.w_max - w)))
            t_ref = max(lo, min(hi, inp.torque_ref_nm))
            w_ref = max(-self.w_max, min(self.w_max, inp.speed_ref_rpm * _RPM))
            self.x_i = t_ref - kp * (self.b * w_ref - w)           # bumpless transfer to speed mode
        iod, ioq = self.mtpa(t_ref, inp.speed_rpm, inp.v_dc)
        id_ref, iq_ref = self.stator_refs(iod, ioq, w)
        self._budget(dt, id_ref * id_ref + iq_ref * iq_ref)
        return DriveCtrlOut(id_ref, iq_ref, t_ref, True, mode)

    def _budget(self, dt: float, i2: float) -> None:
        """The drive's overload budget (plant/pmsm.py), counted on the current reference (squared magnitude
        i2), ending the overload t_peak_margin early."""
        if i2 > self.i_over2:
            self.peak_used += dt
            if self.peak_used >= self.t_budget:
                self.derated = True
        else:
            self.peak_used = max(0.0, self.peak_used - dt * self.t_peak / self.t_cool)
            if self.peak_used <= 0.0:
                self.derated = False
