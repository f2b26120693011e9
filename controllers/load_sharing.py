"""Rule-based load sharing between the parallel DC/DC converters (thesis ch. 5.2.2, Figs. 69-71; the ship
has two of 300 kW, Table 24).

Thesis: "A rule-based controller using Simulink 'State Machine' was developed to load share between the two
converters when the demand is above 270 kW, or 90 % output, otherwise, only a single converter is used.
Once a second converter is brought online, a 20 kW hysteresis loop prevents the second converter from
switching on-and-off around the cut-in threshold ... A negative power output reverses the power flow to
charge the batteries ... The number of controllers is coordinated by the same state machine, and based
on the same threshold values as in the case of positive power flow."

States: the number of converters the demand calls for, OFF = 0 (run = False), ONE = 1 (lead converter
only), TWO = 2 (both), ... up to n_converters:
    ONE -> TWO when |P| >  p_cut_in                    (270 kW)
    TWO -> ONE when |P| <  p_cut_in - p_hysteresis     (250 kW)
with P the measured power through the converters (the bus load p_drive1 + p_drive2 + p_hotel_dc may be
fed instead: it leads the converter power by one step and avoids a one-step overload at cut-in).
For a design with n_converters != 2 (design studies; the ship has two) the same rule applies per unit:
k -> k + 1 when |P| > k p_cut_in (every active converter at 90 % output) and k -> k - 1 when
|P| < (k - 1) p_cut_in - p_hysteresis; with two converters these are exactly the thesis' thresholds.
Faults (limp-home, thesis ch. 5.2.2 "redundancy ... limp home mode"): a faulted converter is never
enabled; if the lead faults the next healthy one becomes lead; the k converters enabled are the first k
healthy ones from the lead on, so with one healthy converter it carries the load alone up to its rating
whatever the state.  Optional lead rotation (alternate_lead): at each cut-out the old lead drops out and
the next converter continues as lead.

Also commanded: the bus setpoint v_set (750 V) and the current limits for the converters' battery side,
from the battery status (C-rate limits, already voltage-derated by plant/battery.py) corrected for the
shore charger feeding the same node (battery current = i_conv - i_charger, so
i_conv <= i_max_discharge + i_charger and -i_conv <= i_max_charge - i_charger).  Optionally (v_taper > 0)
the limits are tapered to zero over the last v_taper volts before the pack limits (630 V max for
buck/charging, 480 V min for boost, Table 19).  The taper factor is first-order filtered (tau_taper)
because it closes a loop through the battery resistance: with R_pack ~ 7.5 mOhm a 5 V taper on a 7000 A
limit is a loop gain K ~ 10; the exact filter factor a = 1 - exp(-dt/tau) keeps a (1 + K) < 2 for
dt <= 10 ms.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

OFF = 0
ONE = 1
TWO = 2
STATE_NAMES = {OFF: "OFF", ONE: "ONE", TWO: "TWO"}


@dataclass(slots=True)
class LoadSharingIn:
    p_meas: float = 0.0                 # measured converter (or bus-load) power [W], sign = flow direction
    v_batt: float = 552.0               # battery terminal voltage [V]
    i_batt_max_discharge: float = 3000.0  # battery status: allowed discharge current [A] (>= 0)
    i_batt_max_charge: float = 7000.0     # battery status: allowed charge current [A] (>= 0)
    i_charger: float = 0.0              # shore charger current into the battery node [A] (>= 0)
    faults: tuple = ()                  # converter status: faulted / unavailable, converter 1 first
    #                                     (converters past the end of the tuple are healthy)
    run: bool = True                    # system enable (False: all converters off)


@dataclass(slots=True)
class LoadSharingOut:
    enables: tuple = (False, False)     # converter enables, converter 1 first
    v_set: float = 750.0                # bus voltage setpoint [V]
    i_lim_discharge: float = 0.0        # battery current limits for all converters together [A]
    i_lim_charge: float = 0.0
    n_active: int = 0                   # converters enabled
    switch_count: int = 0               # cumulative cut-ins + cut-outs (changes between ONE, TWO, ...)
    state: int = OFF                    # converters the demand calls for (OFF / ONE / TWO ..., before faults)
    lead: int = 1                       # lead converter index (1 .. n_converters)

    @property
    def enable1(self) -> bool:
        return self.enables[0]

    @property
    def enable2(self) -> bool:
        return len(self.enables) > 1 and self.enables[1]


class LoadSharingController:
    def __init__(self, p_ctrl_converter, n_converters: int = 2):
        p = p_ctrl_converter
        self.n = int(n_converters)
        if self.n < 1:
            raise ValueError(f"n_converters = {n_converters}: at least one converter")
        self.p_cut_in = float(p.p_cut_in)
        self.p_hysteresis = float(p.p_hysteresis)
        self.p_cut_out = float(p.p_cut_in) - float(p.p_hysteresis)
        self.v_set = float(p.v_set)
        self.v_batt_max = float(p.v_batt_max)
        self.v_batt_min = float(p.v_batt_min)
        self.v_taper = float(p.v_taper)
        self.tau_taper = float(p.tau_taper)
        self.alternate_lead = bool(p.alternate_lead)
        self.reset()

    def reset(self) -> None:
        self.state = OFF
        self.lead = 1
        self.switch_count = 0
        self._f_ch = 1.0
        self._f_dis = 1.0
        self._alpha_dt = -1.0
        self._alpha = 1.0
        self.out = LoadSharingOut(enables=(False,) * self.n)

    def _demand(self, a: float) -> int:
        """The next state for |P| = a: one converter more when every active one is above 90 % output,
        one fewer below the hysteresis band (module docstring)."""
        st, n = self.state, self.n
        if st == OFF:
            st = 1
            while st < n and a > st * self.p_cut_in:
                st += 1
            return st
        if st < n and a > st * self.p_cut_in:
            return st + 1
        if st > 1 and a < (st - 1) * self.p_cut_in - self.p_hysteresis:
            if self.alternate_lead:
                self.lead = self.lead % n + 1
            return st - 1
        return st

    def step(self, dt: float, inp: LoadSharingIn) -> LoadSharingOut:
        n = self.n
        f = inp.faults
        ok = [not (i < len(f) and f[i]) for i in range(n)]
        st = self._demand(abs(inp.p_meas)) if inp.run else OFF
        # the lead must be healthy (limp-home hand-over to the next healthy converter)
        if not ok[self.lead - 1]:
            for j in range(1, n):
                i = (self.lead - 1 + j) % n
                if ok[i]:
                    self.lead = i + 1
                    break
        if st != self.state and st != OFF and self.state != OFF:
            self.switch_count += 1      # a cut-in or cut-out of a converter
        self.state = st
        en = [False] * n
        k = st
        for j in range(n):              # the first `st` healthy converters from the lead on
            if k == 0:
                break
            i = (self.lead - 1 + j) % n
            if ok[i]:
                en[i] = True
                k -= 1

        # battery current limits with the filtered voltage taper
        if dt != self._alpha_dt:
            self._alpha_dt = dt
            self._alpha = 1.0 - math.exp(-dt / self.tau_taper) if self.tau_taper > 0.0 else 1.0
        al = self._alpha
        vb = inp.v_batt
        if self.v_taper > 0.0:
            t_ch = (self.v_batt_max - vb) / self.v_taper
            t_ch = 0.0 if t_ch < 0.0 else (1.0 if t_ch > 1.0 else t_ch)
            t_dis = (vb - self.v_batt_min) / self.v_taper
            t_dis = 0.0 if t_dis < 0.0 else (1.0 if t_dis > 1.0 else t_dis)
            self._f_ch += al * (t_ch - self._f_ch)
            self._f_dis += al * (t_dis - self._f_dis)
        i_dis = inp.i_batt_max_discharge if inp.i_batt_max_discharge > 0.0 else 0.0
        i_ch = inp.i_batt_max_charge if inp.i_batt_max_charge > 0.0 else 0.0
        i_dis *= self._f_dis
        i_ch *= self._f_ch
        ic = inp.i_charger if inp.i_charger > 0.0 else 0.0
        i_dis += ic
        i_ch -= ic
        if i_ch < 0.0:
            i_ch = 0.0

        out = self.out = LoadSharingOut(tuple(en), self.v_set, i_dis, i_ch, sum(en), self.switch_count, st,
                                        self.lead)
        return out
