"""LTO battery pack: dual-polarisation (R0 + two RC) equivalent circuit (thesis ch. 2.2.1, ch. 5.2.1).

Circuit (Figure 10, eqs. 2-41..2-43), current ``i`` positive = discharge::

    v_term = OCV(soc) - i R0(soc) - v1 - v2
    C1 dv1/dt = i - v1 / R1          C2 dv2/dt = i - v2 / R2
    d soc/dt  = -i / Q               (Coulomb counting, Q = pack capacity in A s)

Module data: thesis Table 15 (9.2 kWh module, 40 degC, ESR averaged over charge/discharge) and
Table 18 (module voltage window). The 3S20P pack of Table 19 follows from the series/parallel
relations of eqs. 2-44..2-53 (identical modules, no balancing error)::

    R_pack = R_module * ns / np        (eqs. 2-46, 2-47, 2-51, 2-52)
    C_pack = C_module * np / ns        (eqs. 2-48, 2-53)
    OCV_pack = ns * OCV_module,  Q_pack = np * Q_module
    tau_k = R_k C_k is unchanged by the scaling.

Lookups (linear interpolation in SOC on the Table 15 grid 0.132..0.937) and their extrapolation:

* OCV: the table is extended with two end points, OCV(0) = module_v_min (160 V) and
  OCV(1) = module_v_max (210 V) from Table 18, i.e. linear from the last table point to the voltage
  window.  Why: Table 18's window is the rest voltage of an empty / full module, and with OCV(1) =
  630 V (pack) a CV charge at the 630 V limit drives the current to zero exactly as SOC -> 1, which is
  the full-charge behaviour the thesis reports (ch. 5.2.4).  The slopes this gives (151 V/SOC above
  0.937, 70 V/SOC below 0.132) are steeper than the neighbouring table segments, as an LTO OCV curve is
  at its ends.  Outside 0..1 the OCV is held.
* R0, R1, C1, R2, C2: held at the end values.  Why: no data there; a linear trend of the resistances
  would soon go negative or grow without bound, the nearest measured value is the least-biased guess.

Numerics: the two RC states are advanced with the exact solution for a current held over the step
(zero-order hold) and parameters frozen at the mid-step SOC (exact for constant current when the
parameters do not vary, second order in the parameter variation otherwise), so any dt is stable.
Energies are integrated exactly over each step (closed-form integrals of the exponentials):
``energy_out_J`` (terminal, positive out) = ``energy_ocv_J`` (chemical, integral OCV dQ) - ``energy_loss_J``
(I^2 R0 + v1^2/R1 + v2^2/R2) - ``energy_rc_J`` (absorbed by the RC capacitances), to rounding.

SOC window: the Coulomb count refuses to leave [0, 1].  A current that would carry the SOC past full
(or past empty) within a step moves the SOC only to the limit; the charge beyond it (`charge_clamp_C`,
+ = discharge) does not change the state of charge, and its OCV energy is reported as `energy_clamp_J`
(part of `energy_ocv_J`, so every identity below still holds: past full it is the heat of the side
reactions of an overcharged cell, past empty it has no physical source - a flag that the model was driven
outside its domain).  Every step that clamps is counted (`soc_clamps`).  The plant's protection
(plant/protection.py) opens the contactor at the SOC window first; the clamp is the model's own guard
when it is driven directly.

Contactor: open -> current forced to zero, terminals read the relaxing voltage OCV - v1 - v2.
Temperature: constant (Table 15 is at 40 degC).  Instantaneous outputs (v_term, p_loss, p_terminal,
limits) are evaluated at the end of the step with the step's current.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

__all__ = ["Battery", "BatteryIn", "BatteryOut", "scale_to_pack"]


def scale_to_pack(r0: float, r1: float, c1: float, r2: float, c2: float, ocv: float,
                  ns: int, np_: int) -> tuple[float, float, float, float, float, float]:
    """Module -> pack parameters for ns in series x np in parallel (eqs. 2-46..2-53)."""
    k_r = ns / np_
    k_c = np_ / ns
    return r0 * k_r, r1 * k_r, c1 * k_c, r2 * k_r, c2 * k_c, ocv * ns


@dataclass(slots=True)
class BatteryIn:
    current: float = 0.0          # A, requested pack current, positive = discharge
    contactor_cmd: bool = True    # main contactor command (True = closed)


@dataclass(slots=True)
class BatteryOut:
    v_term: float            # V, terminal voltage (inside the contactor when it is open)
    v_oc: float              # V, open-circuit voltage OCV(soc)
    current: float           # A, actual current (0 when the contactor is open), + = discharge
    soc: float               # 1, state of charge (Coulomb counting)
    p_loss: float            # W, I^2 R0 + v1^2/R1 + v2^2/R2
    p_terminal: float        # W, v_term * current (+ = delivered)
    i_max_discharge: float   # A, >= 0: min(3C, current keeping v_term >= v_min now)
    i_max_charge: float      # A, >= 0 (magnitude): min(7C, current keeping v_term <= v_max now)
    v_min: float             # V, pack minimum voltage
    v_max: float             # V, pack maximum voltage
    contactor_closed: bool
    temp_c: float            # degC, constant
    v1: float                # V, RC1 polarisation voltage (+ in discharge)
    v2: float                # V, RC2 polarisation voltage
    energy_out_J: float      # J, cumulative terminal energy delivered (+ out)
    energy_ocv_J: float      # J, cumulative chemical energy taken, integral OCV dQ (+ out)
    energy_loss_J: float     # J, cumulative losses
    energy_rc_J: float       # J, cumulative energy absorbed by the RC capacitances
    charge_out_C: float      # C (A s), cumulative charge delivered
    soc_clamps: int = 0      # steps in which the SOC was held at 0 or 1 (driven past empty / full)
    charge_clamp_C: float = 0.0    # C, cumulative charge that passed while the SOC was held (+ = discharge)
    energy_clamp_J: float = 0.0    # J, OCV energy of that charge (included in energy_ocv_J)
    r0: float = 0.0          # Ohm, series resistance R0 now (with v_oc - v1 - v2: the Thevenin equivalent)


def _slopes(xs: list[float], ys: list[float]) -> list[float]:
    return [(ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k]) for k in range(len(xs) - 1)]


@dataclass(frozen=True, slots=True)
class PackRatings:
    """The pack's ratings from its module ratings and its strings (Table 18 module values scaled; Table 19
    lists the results for 3S20P)."""
    n_series: int
    n_parallel: int
    capacity_Ah: float
    v_nom: float
    v_max: float
    v_min: float
    energy_nom_Wh: float
    i_max_discharge: float         # A, the C-rate limit (Table 19: 3C)
    i_max_charge: float            # A, the C-rate limit (ch. 5.2.4: 7C)

    @property
    def capacity_As(self) -> float:
        return self.capacity_Ah * 3600.0

    @property
    def i_1c(self) -> float:
        return self.capacity_Ah


def pack_ratings(p_battery, n_parallel: int | None = None) -> PackRatings:
    """The ratings of the pack of [battery] `p_battery` (with `n_parallel` strings instead, e.g. one lost)."""
    p = p_battery
    ns, np_ = int(p.n_series), int(p.n_parallel if n_parallel is None else n_parallel)
    cap = p.module_capacity_Ah * np_
    return PackRatings(ns, np_, cap, p.module_v_nom * ns, p.module_v_max * ns, p.module_v_min * ns,
                       p.module_energy_kWh * 1e3 * ns * np_, p.c_rate_max_discharge * cap,
                       p.c_rate_max_charge * cap)


class Battery:
    """3S20P LTO pack from the Table 15 module model. ``Battery(p.battery, soc0=1.0)``."""

    def __init__(self, p_battery, soc0: float = 1.0):
        p = p_battery
        self.ns = int(p.n_series)
        self.np = int(p.n_parallel)
        ns, np_ = self.ns, self.np
        r = self.ratings = pack_ratings(p)     # Table 18 module values scaled (Table 19: the results)
        self.capacity_Ah = r.capacity_Ah
        self.capacity_As = r.capacity_As
        self.i_1c = r.i_1c                     # A, 1C current (1 h)
        self.v_nom, self.v_max, self.v_min = r.v_nom, r.v_max, r.v_min
        self.energy_nom_Wh = r.energy_nom_Wh
        self.i_max_dis_c = r.i_max_discharge
        self.i_max_chg_c = r.i_max_charge
        self.temp_c = float(p.temp_c)

        soc = [float(x) for x in p.soc_table]
        n = len(soc)
        for name in ("ocv_table", "r0_table", "r1_table", "c1_table", "r2_table", "c2_table"):
            if len(getattr(p, name)) != n:
                raise ValueError(f"battery.{name} must have {n} entries like soc_table")
        kr, kc = ns / np_, np_ / ns
        self._s = soc
        self._r0 = [x * kr for x in p.r0_table]
        self._r1 = [x * kr for x in p.r1_table]
        self._c1 = [x * kc for x in p.c1_table]
        self._r2 = [x * kr for x in p.r2_table]
        self._c2 = [x * kc for x in p.c2_table]
        self._tabs = (self._r0, self._r1, self._c1, self._r2, self._c2)
        self._slps = tuple(_slopes(soc, t) for t in self._tabs)
        # OCV grid with the extrapolation end points (see module docstring)
        s_ocv = list(soc)
        v_ocv = [x * ns for x in p.ocv_table]
        if s_ocv[0] > 0.0:
            s_ocv.insert(0, 0.0)
            v_ocv.insert(0, p.module_v_min * ns)
        if s_ocv[-1] < 1.0:
            s_ocv.append(1.0)
            v_ocv.append(p.module_v_max * ns)
        self._s_ocv, self._v_ocv = s_ocv, v_ocv
        self._ocv_slp = _slopes(s_ocv, v_ocv)

        # State
        self.soc = float(soc0)
        self.v1 = 0.0
        self.v2 = 0.0
        self.contactor_closed = True
        self.current = 0.0
        self.e_out = 0.0
        self.e_ocv = 0.0
        self.e_loss = 0.0
        self.e_rc = 0.0
        self.q_out = 0.0
        self.soc_clamps = 0
        self.q_clamp = 0.0
        self.e_clamp = 0.0
        self._ocv_now = self.ocv(self.soc)

    def set_parallel_strings(self, n: int) -> None:
        """Fault hook (rt/faults/ 'string_lost'): `n` of the parallel strings remain. Capacity, the
        C-rate current limits and the RC capacitances scale with n, the resistances with 1/n (same scaling
        as __init__); the SOC (fraction of the remaining capacity) and the RC voltages are kept."""
        n = int(n)
        if not 1 <= n:
            raise ValueError(f"battery: need at least one parallel string, got {n}")
        k = self.np / n                                    # > 1 when strings are lost
        self.np = n
        self.capacity_Ah /= k
        self.capacity_As /= k
        self.i_1c /= k
        self.energy_nom_Wh /= k
        self.i_max_dis_c /= k
        self.i_max_chg_c /= k
        self._r0, self._r1, self._r2 = ([x * k for x in t] for t in (self._r0, self._r1, self._r2))
        self._c1, self._c2 = ([x / k for x in t] for t in (self._c1, self._c2))
        self._tabs = (self._r0, self._r1, self._c1, self._r2, self._c2)
        self._slps = tuple(_slopes(self._s, t) for t in self._tabs)

    # ---- pure helpers (pack level) -------------------------------------------------------------
    def ocv(self, soc: float) -> float:
        """Pack OCV in V (Table 15 x ns, extrapolated to the Table 18 window)."""
        xs = self._s_ocv
        if soc <= xs[0]:
            return self._v_ocv[0]
        if soc >= xs[-1]:
            return self._v_ocv[-1]
        k = bisect_right(xs, soc) - 1
        return self._v_ocv[k] + self._ocv_slp[k] * (soc - xs[k])

    def rc_params(self, soc: float) -> tuple[float, float, float, float, float]:
        """Pack (R0, R1, C1, R2, C2) at soc (Table 15 scaled, eqs. 2-46..2-53; held outside)."""
        xs = self._s
        r0, r1, c1, r2, c2 = self._tabs
        if soc <= xs[0]:
            return r0[0], r1[0], c1[0], r2[0], c2[0]
        if soc >= xs[-1]:
            return r0[-1], r1[-1], c1[-1], r2[-1], c2[-1]
        k = bisect_right(xs, soc) - 1
        d = soc - xs[k]
        s0, s1, s2, s3, s4 = self._slps
        return (r0[k] + s0[k] * d, r1[k] + s1[k] * d, c1[k] + s2[k] * d,
                r2[k] + s3[k] * d, c2[k] + s4[k] * d)

    def r0(self, soc: float) -> float:
        return self.rc_params(soc)[0]

    def r1(self, soc: float) -> float:
        return self.rc_params(soc)[1]

    def c1(self, soc: float) -> float:
        return self.rc_params(soc)[2]

    def r2(self, soc: float) -> float:
        return self.rc_params(soc)[3]

    def c2(self, soc: float) -> float:
        return self.rc_params(soc)[4]

    def tau(self, soc: float) -> tuple[float, float]:
        """(tau1, tau2) = (R1 C1, R2 C2) in s; equal for module and pack."""
        _, r1, c1, r2, c2 = self.rc_params(soc)
        return r1 * c1, r2 * c2

    def limits(self, soc: float, v1: float, v2: float) -> tuple[float, float]:
        """(i_max_discharge, i_max_charge) >= 0 at a given state: C-rate limits (Table 19, ch. 5.2.4)
        derated so that v_term = OCV - i R0 - v1 - v2 stays within [v_min, v_max] at once."""
        r0 = self.rc_params(soc)[0]
        return self._limits(soc, self.ocv(soc) - v1 - v2, r0)

    def _limits(self, soc: float, e_rel: float, r0: float) -> tuple[float, float]:
        i_dis = (e_rel - self.v_min) / r0
        if i_dis > self.i_max_dis_c:
            i_dis = self.i_max_dis_c
        if i_dis < 0.0 or soc <= 0.0:
            i_dis = 0.0
        i_chg = (self.v_max - e_rel) / r0
        if i_chg > self.i_max_chg_c:
            i_chg = self.i_max_chg_c
        if i_chg < 0.0 or soc >= 1.0:
            i_chg = 0.0
        return i_dis, i_chg

    # ---- dynamics ------------------------------------------------------------------------------
    def step(self, dt: float, inp: BatteryIn) -> BatteryOut:
        """One step with the current held over it: Coulomb counting of the SOC (kept in [0, 1]), the RC
        branches advanced exactly, the energies integrated exactly, the outputs at the end of the step."""
        closed = bool(inp.contactor_cmd)
        i = float(inp.current) if closed else 0.0
        soc0, soc1, dsoc, clamp = self._coulomb(dt, i)
        r0, r1, c1, r2, c2 = self.rc_params(soc0 + 0.5 * dsoc)   # frozen at mid-step
        v1n, v2n, ocv1 = self._advance(dt, i, soc1, r0, r1, c1, r2, c2)
        if clamp:
            self.q_clamp += clamp
            self.e_clamp += clamp * ocv1                   # held OCV at the limit
        self.soc = soc1
        self.v1 = v1n
        self.v2 = v2n
        self._ocv_now = ocv1
        self.current = i
        self.contactor_closed = closed
        # End-of-step outputs
        r0e, r1e, _, r2e, _ = self.rc_params(soc1)
        e_rel = ocv1 - v1n - v2n
        v_term = e_rel - i * r0e
        i_dis, i_chg = self._limits(soc1, e_rel, r0e)
        return BatteryOut(
            v_term, ocv1, i, soc1,
            i * i * r0e + v1n * v1n / r1e + v2n * v2n / r2e,
            v_term * i, i_dis, i_chg, self.v_min, self.v_max, closed, self.temp_c,
            v1n, v2n, self.e_out, self.e_ocv, self.e_loss, self.e_rc, self.q_out,
            self.soc_clamps, self.q_clamp, self.e_clamp, r0e,
        )

    def _coulomb(self, dt: float, i: float) -> tuple[float, float, float, float]:
        """(soc0, soc1, dsoc, clamp): Coulomb counting, refusing to leave [0, 1] (module docstring); clamp
        is the charge [C] that does not move the SOC (+ = discharge)."""
        soc0 = self.soc
        dsoc = -i * dt / self.capacity_As
        soc1 = soc0 + dsoc
        clamp = 0.0
        if soc1 > 1.0 or soc1 < 0.0:
            lim = 1.0 if soc1 > 1.0 else 0.0
            clamp = (lim - soc1) * self.capacity_As
            soc1 = lim
            dsoc = soc1 - soc0
            self.soc_clamps += 1
        return soc0, soc1, dsoc, clamp

    def _advance(self, dt: float, i: float, soc1: float, r0, r1, c1, r2, c2) -> tuple[float, float, float]:
        """The RC branch voltages after dt for constant i (exact: v(t) = v_inf + (v0 - v_inf) exp(-t/tau)),
        the energies over the step from the exact step integrals of v_k and v_k^2; (v1, v2, OCV at soc1)."""
        v1, v2 = self.v1, self.v2
        tau1 = r1 * c1
        tau2 = r2 * c2
        a1 = math.exp(-dt / tau1)
        a2 = math.exp(-dt / tau2)
        vi1 = r1 * i
        vi2 = r2 * i
        d1 = v1 - vi1
        d2 = v2 - vi2
        v1n = vi1 + d1 * a1
        v2n = vi2 + d2 * a2
        b1 = tau1 * (1.0 - a1)
        b2 = tau2 * (1.0 - a2)
        int_v1 = vi1 * dt + d1 * b1
        int_v2 = vi2 * dt + d2 * b2
        int_v1sq = vi1 * vi1 * dt + 2.0 * vi1 * d1 * b1 + d1 * d1 * 0.5 * tau1 * (1.0 - a1 * a1)
        int_v2sq = vi2 * vi2 * dt + 2.0 * vi2 * d2 * b2 + d2 * d2 * 0.5 * tau2 * (1.0 - a2 * a2)
        ocv0 = self._ocv_now
        ocv1 = self.ocv(soc1)
        int_ocv = 0.5 * (ocv0 + ocv1) * dt                 # exact within one linear OCV segment
        self.e_ocv += i * int_ocv
        self.e_loss += i * i * r0 * dt + int_v1sq / r1 + int_v2sq / r2
        self.e_out += i * (int_ocv - i * r0 * dt - int_v1 - int_v2)
        self.e_rc += 0.5 * (c1 * (v1n * v1n - v1 * v1) + c2 * (v2n * v2n - v2 * v2))
        self.q_out += i * dt
        return v1n, v2n, ocv1
