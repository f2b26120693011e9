"""PMSM electric drive: d-q average-value model with iron loss, inverter current regulator and loss model.

Thesis ch. 2.2.2 (eqs. 2-54..2-76) and ch. 5.2.3 (Tables 26-28, eq. 5-19). One `PMSMDrive` is one of the
two 250 kW propulsion drives (9-phase VSI + PMSM, modelled as its 3-phase d-q equivalent).

Machine (rotor frame, amplitude-invariant Park transform, electrical speed w = p * omega_m). The iron loss
is the resistance Ri in parallel with the magnetising branch (thesis Fig. 12; Morimoto/Chao model behind
eqs. 2-65/2-66, 5-13, 5-18). With magnetising currents i_od, i_oq (the torque-producing currents) and
magnetising voltages

    v_od = Ld di_od/dt - w Lq i_oq,      v_oq = Lq di_oq/dt + w (Ld i_od + psi)       (eqs. 2-57/2-58, 2-74/2-75)

the stator (terminal) currents are i_d = i_od + v_od/Ri, i_q = i_oq + v_oq/Ri and the terminal voltages
v_d = Rs i_d + v_od, v_q = Rs i_q + v_oq. In steady state this reduces to eqs. 2-65/2-66:
v_q = Rs i_oq + (1 + Rs/Ri) w (Ld i_od + psi), v_d = Rs i_od - (1 + Rs/Ri) w Lq i_oq.
Torque from the magnetising currents (eq. 2-64 / 2-76):  T = 1.5 p (psi i_oq + (Ld - Lq) i_od i_oq).

Inverter (thesis Fig. 76, eq. 2-67): d-q PI current regulators on the measured stator currents, IMC tuned
(Kp = wc L, Ki = wc Rs, wc = 2 pi cr_bandwidth_hz), with decoupling (-w Lq i_q, +w Ld i_d) and back-EMF
feed-forward (+w psi); the command is limited to the SVPWM circle |v| <= v_dc/sqrt(3) (Table 27) with
conditional-integration anti-windup, and applied through the first-order inverter lag tau = 1/f_sw (eq. 2-67).

Discretisation (why this is exact and cheap): with the speed frozen over a step (it is an input) and the
references held (ZOH), the closed current loop is LINEAR in the 6 states x = [i_od, i_oq, x_Id, x_Iq, v_d, v_q]:
x' = A(w) x + B(w) u, u = [id_ref, iq_ref, 1]. The step is the exact ZOH solution x+ = Phi x + Gamma u with
[Phi Gamma] = expm([[A, B], [0, 0]] dt). Phi/Gamma are precomputed (batched scaling-and-squaring expm,
numpy) on a 2 rad/s grid of omega_m (+-1.5 x over-speed) for each dt used, shared between instances, and
interpolated linearly in omega_m at run time (pure floats; interpolation error ~1e-5 A). When the voltage
command hits the SVPWM circle (large reference steps, infeasible references), the loop is nonlinear: the
step then falls back to RK4 sub-steps (h <= 50 us, integrators frozen while saturated) until the command
has been inside the circle for 4 sub-steps, and finishes the remaining sub-steps exactly with the tables
for h * 2^k (squarings of the h table). Call prepare(dt) (or pass dt=) before a real-time loop: building
the tables takes ~20 ms per dt. tests/unit/plant/test_pmsm.py shows the error against scipy solve_ivp (rtol 1e-10)
at 1, 5 and 10 ms: ~1e-5 A linear, < 0.5 A through saturating 500 A steps.

Losses (eq. 5-19): copper 1.5 Rs |i_s|^2; iron 1.5 |v_o|^2 / Ri; stored-magnetic-energy rate
1.5 (Ld i_od di_od/dt + Lq i_oq di_oq/dt); inverter (eqs. 2-68..2-71, Bierhoff & Fuchs, Table 28) per
switch pair with the phase current split over n_parallel devices (nine phases = three 3-phase bridges):
    P_sw = f_sw/pi (v_dc/V_ref)(I/I_ref)(E_on + E_off + E_rec)
    P_T  = V_ce0 I (1/(2 pi) + M cos(d)/8) + R_ce I^2 (1/8 + M cos(d)/(3 pi))
    P_D  = V_f0  I (1/(2 pi) - M cos(d)/8) + R_f  I^2 (1/8 - M cos(d)/(3 pi))
with I the device current amplitude, M = 2|v|/v_dc and d the angle between voltage and current vectors;
total = 6 n_parallel (P_sw + P_T + P_D). DC side by power balance (eq. 2-72 plus inverter losses):
p_dc = 1.5 (v_d i_d + v_q i_q) + p_inverter, i_dc = p_dc / v_dc. By construction
p_dc = p_mech + p_copper + p_iron + p_stored + p_inverter (instantaneous, end of step).

Signs: motoring torque and p_mech positive for positive omega_m; p_dc/i_dc positive = drawn from the DC
bus; outputs are the instantaneous values at the end of the step.

Current limits ([drive], shared with controllers/drive.py through the MTPA table header): the references are
limited (d-axis priority) to I_peak; time with the stator current above I_cont (the overload, `DriveOut.overload`)
uses up the t_peak budget, time at or below it gives it back at t_peak / t_cool per second; once t_peak is
used the limit drops to I_cont until the budget has fully recovered - fault bit FAULT_PEAK_DERATE. The
controller ends its overloads before that (t_peak_margin), so in a run with the built-in controller the
derating never acts; it protects the drive from a controller under test.

Operating point: `set_operating_point(torque, omega_m, v_dc)` puts the machine and its current regulator in
the steady state that produces `torque` at that speed on the closed-form MTPA curve (PARAMETERS.md s.4; plus
the steady-state iron-loss currents, eqs. 2-65/2-66), as if the drive had been running before t = 0.
Disabled: gates off, the currents and controller states are reset to zero (uncontrolled rectification of
the back-EMF through the free-wheel diodes above ~1900 rpm is not modelled).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# fault / status bit field of DriveOut.fault
# Command modes of the inverter (Drv1_Cmd/Drv2_Cmd.Mode, dbc/beips_hil.dbc VAL_): the current loops run on
# Enable with CURRENT; STANDBY and OFF leave it disabled (FAULT_RESET: reserved, acts as STANDBY)
CMD_OFF = 0
CMD_STANDBY = 1
CMD_CURRENT = 2
CMD_FAULT_RESET = 3

FAULT_OVERSPEED = 1        # |speed| above n_overspeed_rpm (flag only; also outside the Phi grid it is clamped)
FAULT_PEAK_DERATE = 2      # peak-current time budget used up: current limited to I_cont
WARN_CURRENT_LIMIT = 4     # the current reference was clipped this step
WARN_VOLTAGE_SAT = 8       # the regulator hit the SVPWM voltage circle during this step (sub-stepped)

_SQRT3 = math.sqrt(3.0)
_H_SUB = 50e-6             # max RK4 sub-step in the saturated fall-back
_N_CLEAR = 4              # unsaturated sub-steps before the exact remainder is used
_TABLE_CACHE: dict = {}   # (parameters, step) -> transition table, shared by all drives
_AUG_CACHE: dict = {}     # (parameters, step) -> augmented expm stack (numpy), for the squarings


def _expm_batch(M):
    """expm of a stack of matrices (n, m, m): scaling and squaring with a degree-14 Taylor polynomial.
    (numpy only; scipy.linalg.expm is ~10x slower here on small stacked matrices.)"""
    import numpy as np
    norm = float(np.abs(M).sum(axis=2).max())
    s = max(0, int(math.ceil(math.log2(norm / 0.25)))) if norm > 0.25 else 0
    X = M / (2.0 ** s)
    eye = np.broadcast_to(np.eye(M.shape[1]), M.shape)
    E = eye + X / 14.0
    for k in range(13, 0, -1):                 # Horner: I + X/1 (I + X/2 (I + ...))
        E = eye + (X @ E) / k
    for _ in range(s):
        E = E @ E
    return E
_GRID_DW = 2.0             # omega_m grid spacing of the precomputed Phi tables, rad/s


@dataclass(slots=True)
class DriveIn:
    id_ref: float = 0.0     # A, stator d-axis current reference (amplitude)
    iq_ref: float = 0.0     # A, stator q-axis current reference (amplitude)
    enable: bool = False    # inverter gates enabled
    v_dc: float = 750.0     # V, DC-link voltage
    omega_m: float = 0.0    # rad/s, motor shaft speed (input: the drivetrain integrates it)


@dataclass(slots=True)
class DriveOut:
    torque: float = 0.0       # N m, electromagnetic torque on the shaft (motoring positive)
    id: float = 0.0           # A, stator d-axis current
    iq: float = 0.0           # A, stator q-axis current
    vd: float = 0.0           # V, applied d-axis voltage (amplitude)
    vq: float = 0.0           # V
    i_dc: float = 0.0         # A, DC current drawn from the bus (positive = motoring draw)
    p_dc: float = 0.0         # W, DC power drawn
    p_mech: float = 0.0       # W, torque * omega_m
    p_copper: float = 0.0     # W
    p_iron: float = 0.0       # W
    p_stored: float = 0.0     # W, rate of change of stored magnetic energy
    p_inverter: float = 0.0   # W, semiconductor losses
    efficiency: float = 0.0   # p_mech/p_dc motoring, p_dc/p_mech generating, 0 otherwise
    fault: int = 0            # bit field: FAULT_* / WARN_*
    overload: bool = False    # stator current above I_cont this step (uses the overload time budget)


class PMSMDrive:
    """One PMSM drive (machine + inverter + current regulator). `step(dt, DriveIn) -> DriveOut`."""

    def __init__(self, p_drive, dt: float | None = None):
        d = p_drive
        self.Ld, self.Lq, self.Rs, self.Ri = float(d.Ld), float(d.Lq), float(d.Rs), float(d.Ri)
        self.p = int(d.pole_pairs)
        self.psi = float(d.psi_m)
        self.I_cont, self.I_peak = float(d.I_cont), float(d.I_peak)
        self.t_peak, self.t_cool = float(d.t_peak), float(d.t_cool)
        self.w_overspeed = float(d.n_overspeed_rpm) * math.pi / 30.0
        wc = 2.0 * math.pi * float(d.cr_bandwidth_hz)
        self.wc = wc
        self.Kpd, self.Kpq = wc * self.Ld, wc * self.Lq          # IMC PI: Kp = wc L
        self.Kid = self.Kiq = wc * self.Rs                       #          Ki = wc Rs
        self.tau = 1.0 / float(d.f_sw)                           # eq. 2-67
        self.a = self.Ri / (self.Ri + self.Rs)                   # i_s = a i_o + b v (stator from magnetising)
        self.b = 1.0 / (self.Ri + self.Rs)
        # inverter loss constants (eqs. 2-69..2-71, Table 28)
        self.n_par = int(d.n_parallel)
        self.k_sw = float(d.f_sw) / math.pi * (float(d.E_on) + float(d.E_off) + float(d.E_rec)) \
            / (float(d.V_ref) * float(d.I_ref))
        self.Vce0, self.Rce, self.Vf0, self.Rf = float(d.V_ce0), float(d.R_ce), float(d.V_f0), float(d.R_f)
        # omega_m grid of the precomputed transition matrices
        self.w_grid_max = 1.5 * self.w_overspeed
        self.n_grid = int(math.ceil(2.0 * self.w_grid_max / _GRID_DW)) + 1
        self.w_grid0 = -(self.n_grid - 1) * _GRID_DW / 2.0
        self._tab: dict[int, list] = {}          # dt key -> list of (row, slope) flat 54-tuples
        self._sub: dict[int, tuple] = {}         # dt key -> (N, h, [tables for h*2^k])
        self.reset()
        if dt is not None:
            self.prepare(dt)

    def prepare(self, dt: float) -> None:
        """Precompute the transition tables for step dt (otherwise done lazily on the first step with
        that dt / the first saturated step: ~10-100 ms, avoid inside a real-time loop)."""
        key = round(dt * 1e9)
        if key not in self._tab:
            self._tab[key] = self._build(dt)
        self._sub_tables(key, dt)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.x = [0.0] * 6          # i_od, i_oq, x_Id, x_Iq, v_d, v_q
        self.peak_used = 0.0        # s of peak-current budget used
        self.derated = False

    # ------------------------------------------------------- linear model (numpy, offline)
    def matrices(self, we: float):
        """Closed current loop x' = A x + B u, u = [id_ref, iq_ref, 1], at electrical speed we (numpy)."""
        import numpy as np
        Ld, Lq, Rs, a, b, psi, tau = self.Ld, self.Lq, self.Rs, self.a, self.b, self.psi, self.tau
        Kpd, Kpq, Kid, Kiq = self.Kpd, self.Kpq, self.Kid, self.Kiq
        A = np.zeros((6, 6))
        B = np.zeros((6, 3))
        A[0, 0], A[0, 1], A[0, 4] = -a * Rs / Ld, we * Lq / Ld, a / Ld
        A[1, 1], A[1, 0], A[1, 5], B[1, 2] = -a * Rs / Lq, -we * Ld / Lq, a / Lq, -we * psi / Lq
        A[2, 0], A[2, 4], B[2, 0] = -Kid * a, -Kid * b, Kid
        A[3, 1], A[3, 5], B[3, 1] = -Kiq * a, -Kiq * b, Kiq
        A[4, 0], A[4, 1], A[4, 2] = -Kpd * a / tau, -we * Lq * a / tau, 1.0 / tau
        A[4, 4], A[4, 5], B[4, 0] = (-Kpd * b - 1.0) / tau, -we * Lq * b / tau, Kpd / tau
        A[5, 1], A[5, 0], A[5, 3] = -Kpq * a / tau, we * Ld * a / tau, 1.0 / tau
        A[5, 5], A[5, 4], B[5, 1], B[5, 2] = (-Kpq * b - 1.0) / tau, we * Ld * b / tau, Kpq / tau, we * psi / tau
        return A, B

    def _pkey(self) -> tuple:
        return (self.Ld, self.Lq, self.Rs, self.Ri, self.p, self.psi, self.wc, self.tau, self.w_grid0, self.n_grid)

    def _aug(self, h: float):
        """Stack over the omega_m grid of expm([[A, B], [0, 0]] h) (numpy, (n, 9, 9)), module-cached."""
        import numpy as np
        ckey = self._pkey() + (round(h * 1e12),)
        E = _AUG_CACHE.get(ckey)
        if E is None:
            n = self.n_grid
            M = np.zeros((n, 9, 9))
            for k in range(n):
                A, B = self.matrices(self.p * (self.w_grid0 + k * _GRID_DW))
                M[k, :6, :6] = A
                M[k, :6, 6:] = B
            E = _AUG_CACHE[ckey] = _expm_batch(M * h)
        return E

    @staticmethod
    def _table(E) -> list:
        """Flat Phi|Gamma rows (6 x 9) per grid point, with slopes for linear interpolation in omega_m, and
        the same per row (each row's 9 values, then its 9 slopes) for `_advance`."""
        import numpy as np
        n = E.shape[0]
        flat = E[:, :6, :].reshape(n, 54)
        slope = np.vstack([np.diff(flat, axis=0), np.zeros((1, 54))])
        out = []
        for k in range(n):
            r, d = tuple(flat[k].tolist()), tuple(slope[k].tolist())
            out.append((r, d, tuple(r[j:j + 9] + d[j:j + 9] for j in range(0, 54, 9))))
        return out

    def _build(self, h: float) -> list:
        """Transition table for step h (shared between drives with the same parameters)."""
        ckey = self._pkey() + (round(h * 1e12),)
        tab = _TABLE_CACHE.get(ckey)
        if tab is None:
            tab = _TABLE_CACHE[ckey] = self._table(self._aug(h))
        return tab

    def _phi(self, tab: list, wm: float) -> list:
        """Interpolated flat Phi|Gamma at omega_m (clamped to the grid)."""
        s = (wm - self.w_grid0) / _GRID_DW
        if s <= 0.0:
            return list(tab[0][0])
        k = int(s)
        if k >= self.n_grid - 1:
            return list(tab[-1][0])
        f = s - k
        r, dr, _rows = tab[k]
        return [ri + f * di for ri, di in zip(r, dr)]

    def _advance(self, tab: list, wm: float, x: list, idr: float, iqr: float) -> list:
        """_apply(_phi(tab, wm), x, idr, iqr) without building the interpolated matrix: the same
        operations in the same order (bit for bit), one list less per step."""
        s = (wm - self.w_grid0) / _GRID_DW
        k = int(s)
        if s <= 0.0 or k >= self.n_grid - 1:
            return self._apply(self._phi(tab, wm), x, idr, iqr)
        f = s - k
        x0, x1, x2, x3, x4, x5 = x
        rows = tab[k][2]                   # row by row: its Phi|Gamma values a0..a8 and their slopes b0..b8
        return [(a0 + f * b0) * x0 + (a1 + f * b1) * x1 + (a2 + f * b2) * x2 + (a3 + f * b3) * x3
                + (a4 + f * b4) * x4 + (a5 + f * b5) * x5 + (a6 + f * b6) * idr + (a7 + f * b7) * iqr
                + (a8 + f * b8) for a0, a1, a2, a3, a4, a5, a6, a7, a8, b0, b1, b2, b3, b4, b5, b6, b7, b8 in rows]

    @staticmethod
    def _apply(m: list, x: list, idr: float, iqr: float) -> list:
        x0, x1, x2, x3, x4, x5 = x
        return [m[j] * x0 + m[j + 1] * x1 + m[j + 2] * x2 + m[j + 3] * x3 + m[j + 4] * x4 + m[j + 5] * x5
                + m[j + 6] * idr + m[j + 7] * iqr + m[j + 8] for j in (0, 9, 18, 27, 36, 45)]

    # ------------------------------------------------------- nonlinear (saturated) model
    def _vcmd(self, x, idr, iqr, we):
        """Unsaturated regulator output (PI + decoupling + back-EMF feed-forward)."""
        i_d = self.a * x[0] + self.b * x[4]
        i_q = self.a * x[1] + self.b * x[5]
        vd = self.Kpd * (idr - i_d) + x[2] - we * self.Lq * i_q
        vq = self.Kpq * (iqr - i_q) + x[3] + we * (self.Ld * i_d + self.psi)
        return vd, vq

    def _f(self, x, idr, iqr, we, vmax):
        """State derivative including the SVPWM voltage limit and conditional integration."""
        a, b, Rs, Ld, Lq = self.a, self.b, self.Rs, self.Ld, self.Lq
        iod, ioq, xd, xq, vd, vq = x
        i_d = a * iod + b * vd
        i_q = a * ioq + b * vq
        ed, eq = idr - i_d, iqr - i_q
        vdc = self.Kpd * ed + xd - we * Lq * i_q
        vqc = self.Kpq * eq + xq + we * (Ld * i_d + self.psi)
        mag = math.hypot(vdc, vqc)
        if mag > vmax:
            s = vmax / mag
            vdc *= s
            vqc *= s
            dxd = dxq = 0.0
        else:
            dxd, dxq = self.Kid * ed, self.Kiq * eq
        return [(a * (vd - Rs * iod) + we * Lq * ioq) / Ld,
                (a * (vq - Rs * ioq) - we * Ld * iod - we * self.psi) / Lq,
                dxd, dxq, (vdc - vd) / self.tau, (vqc - vq) / self.tau]

    def _rk4(self, x, h, idr, iqr, we, vmax):
        f = self._f
        k1 = f(x, idr, iqr, we, vmax)
        k2 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k1)], idr, iqr, we, vmax)
        k3 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k2)], idr, iqr, we, vmax)
        k4 = f([xi + h * ki for xi, ki in zip(x, k3)], idr, iqr, we, vmax)
        h6 = h / 6.0
        return [xi + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4) for xi, a1, a2, a3, a4 in zip(x, k1, k2, k3, k4)]

    def _sub_tables(self, key, dt):
        sub = self._sub.get(key)
        if sub is None:
            n = max(1, int(math.ceil(dt / _H_SUB - 1e-9)))
            h = dt / n
            E = self._aug(h)
            tabs = [self._build(h)]
            k = 2
            while k <= n:                       # E(2h) = E(h) E(h): exact, cheaper than another expm
                E = E @ E
                ckey = self._pkey() + (round(h * k * 1e12),)
                if ckey not in _TABLE_CACHE:
                    _TABLE_CACHE[ckey] = self._table(E)
                tabs.append(_TABLE_CACHE[ckey])
                k *= 2
            sub = self._sub[key] = (n, h, tabs)
        return sub

    def _saturated_step(self, key, dt, x, idr, iqr, wm, we, vmax):
        n, h, tabs = self._sub_tables(key, dt)
        vmax2 = vmax * vmax
        j = 0
        clear = 0
        while j < n:
            x = self._rk4(x, h, idr, iqr, we, vmax)
            j += 1
            vd, vq = self._vcmd(x, idr, iqr, we)
            clear = clear + 1 if vd * vd + vq * vq < vmax2 else 0
            if clear >= _N_CLEAR:
                break                           # out of saturation for _N_CLEAR sub-steps: finish exactly
        rem = n - j
        if rem:
            x0 = x
            k = 0
            while rem:
                if rem & 1:
                    x = self._apply(self._phi(tabs[k], wm), x, idr, iqr)
                rem >>= 1
                k += 1
            vd, vq = self._vcmd(x, idr, iqr, we)
            if vd * vd + vq * vq > vmax2:       # saturated again: redo the remainder with sub-steps
                x = x0
                for _ in range(n - j):
                    x = self._rk4(x, h, idr, iqr, we, vmax)
        return x

    # ------------------------------------------------------------------ step
    def step(self, dt: float, inp: DriveIn) -> DriveOut:
        wm = inp.omega_m
        fault = FAULT_OVERSPEED if abs(wm) > self.w_overspeed else 0
        if self.derated:
            fault |= FAULT_PEAK_DERATE
        if not inp.enable or dt <= 0.0:
            self.x = [0.0] * 6
            self._budget(dt, 0.0)
            return DriveOut(fault=fault)
        we = self.p * wm
        v_dc = inp.v_dc if inp.v_dc > 1.0 else 1.0
        vmax = v_dc / _SQRT3                                   # SVPWM circle (Table 27)

        # current limit, d-axis priority
        ilim = self.I_cont if self.derated else self.I_peak
        idr, iqr = inp.id_ref, inp.iq_ref
        if idr * idr + iqr * iqr > ilim * ilim:
            fault |= WARN_CURRENT_LIMIT
            idr = max(-ilim, min(ilim, idr))
            iqm = math.sqrt(max(ilim * ilim - idr * idr, 0.0))
            iqr = max(-iqm, min(iqm, iqr))

        key = round(dt * 1e9)
        tab = self._tab.get(key)
        if tab is None:
            tab = self._tab[key] = self._build(dt)
        x = self.x
        vmax2 = vmax * vmax
        vd, vq = self._vcmd(x, idr, iqr, we)
        sat = vd * vd + vq * vq > vmax2
        if not sat:
            xn = self._advance(tab, wm, x, idr, iqr)
            vd, vq = self._vcmd(xn, idr, iqr, we)
            sat = vd * vd + vq * vq > vmax2
        if sat:
            fault |= WARN_VOLTAGE_SAT
            xn = self._saturated_step(key, dt, x, idr, iqr, wm, we, vmax)
        self.x = xn
        out = self._outputs(xn, wm, we, v_dc)
        out.overload = self._budget(dt, math.hypot(out.id, out.iq))
        out.fault = fault
        return out

    def _budget(self, dt: float, i_mag: float) -> bool:
        """Overload time budget; True when this step is an overload (current above I_cont)."""
        if i_mag > self.I_cont * 1.001:
            self.peak_used += dt
            if self.peak_used >= self.t_peak:
                self.derated = True
            return True
        self.peak_used = max(0.0, self.peak_used - dt * self.t_peak / self.t_cool)
        if self.peak_used <= 0.0:
            self.derated = False
        return False

    def set_operating_point(self, torque: float, omega_m: float, v_dc: float = 750.0) -> DriveOut:
        """Steady state producing `torque` at `omega_m` (closed-form MTPA + iron-loss currents): the
        regulator states hold the voltages with zero current error. Returns the outputs; above base speed
        (the voltage outside the SVPWM circle v_dc/sqrt(3)) there is no such state: the drive is reset
        and the zero outputs are returned."""
        dL = self.Lq - self.Ld
        c = self.psi / (2.0 * dL)
        iq = torque / (1.5 * self.p * self.psi)
        for _ in range(60):                                # Newton on T(iq) along the MTPA curve
            r = math.sqrt(c * c + iq * iq)
            f = 1.5 * self.p * (self.psi * iq - dL * (c - r) * iq) - torque
            df = 1.5 * self.p * (self.psi - dL * (c - r) + dL * iq * iq / r)
            step = f / df
            iq -= step
            if abs(step) < 1e-12:
                break
        iod, ioq = c - math.sqrt(c * c + iq * iq), iq
        we = self.p * omega_m
        vod, voq = -we * self.Lq * ioq, we * (self.Ld * iod + self.psi)     # steady magnetising voltages
        i_d, i_q = iod + vod / self.Ri, ioq + voq / self.Ri
        vd, vq = self.Rs * i_d + vod, self.Rs * i_q + voq
        v_dc = v_dc if v_dc > 1.0 else 1.0
        if vd * vd + vq * vq > v_dc * v_dc / 3.0 or math.hypot(i_d, i_q) > self.I_peak:
            self.reset()
            return DriveOut()
        self.x = [iod, ioq, vd + we * self.Lq * i_q, vq - we * (self.Ld * i_d + self.psi), vd, vq]
        return self._outputs(self.x, omega_m, we, v_dc)

    def _outputs(self, x, wm, we, v_dc) -> DriveOut:
        a, b, Rs, Ld, Lq, psi = self.a, self.b, self.Rs, self.Ld, self.Lq, self.psi
        iod, ioq, _, _, vd, vq = x
        i_d = a * iod + b * vd
        i_q = a * ioq + b * vq
        vod = a * (vd - Rs * iod)
        voq = a * (vq - Rs * ioq)
        diod = (vod + we * Lq * ioq) / Ld
        dioq = (voq - we * Ld * iod - we * psi) / Lq
        torque = 1.5 * self.p * (psi * ioq + (Ld - Lq) * iod * ioq)          # eq. 2-64 / 2-76
        p_mech = torque * wm
        p_cu = 1.5 * Rs * (i_d * i_d + i_q * i_q)
        p_fe = 1.5 * (vod * vod + voq * voq) / self.Ri
        p_st = 1.5 * (Ld * iod * diod + Lq * ioq * dioq)
        p_ac = 1.5 * (vd * i_d + vq * i_q)                                   # eq. 2-60 / 2-72
        # inverter losses, eqs. 2-68..2-71 with the three-device split
        i_amp = math.hypot(i_d, i_q)
        p_inv = 0.0
        if i_amp > 1e-9:
            mcos = 2.0 * p_ac / (1.5 * i_amp * v_dc)                         # M cos(d) = 2|v|/v_dc * cos(d)
            idev = i_amp / self.n_par
            p_sw = self.k_sw * v_dc * idev
            i2 = idev * idev
            p_t = self.Vce0 * idev * (0.5 / math.pi + mcos / 8.0) + self.Rce * i2 * (0.125 + mcos / (3.0 * math.pi))
            p_d = self.Vf0 * idev * (0.5 / math.pi - mcos / 8.0) + self.Rf * i2 * (0.125 - mcos / (3.0 * math.pi))
            p_inv = 6.0 * self.n_par * (p_sw + p_t + p_d)
        p_dc = p_ac + p_inv
        if p_mech > 0.0 and p_dc > 0.0:
            eff = p_mech / p_dc
        elif p_mech < 0.0 and p_dc < 0.0:
            eff = p_dc / p_mech
        else:
            eff = 0.0
        return DriveOut(torque, i_d, i_q, vd, vq, p_dc / v_dc, p_dc, p_mech, p_cu, p_fe, p_st, p_inv, eff, 0)
