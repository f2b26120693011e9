"""Rule-based load sharing between the two 300 kW DC/DC converters (thesis ch. 5.2.2, Figs. 69-71).

Thesis: "A rule-based controller using Simulink 'State Machine' was developed to load share between the two
converters when the demand is above 270 kW, or 90 % output, otherwise, only a single converter is used.
Once a second converter is brought online, a 20 kW hysteresis loop prevents the second converter from
switching on-and-off around the cut-in threshold ... A negative power output reverses the power flow to
charge the batteries ... The number of controllers is coordinated by the same state machine, and based
on the same threshold values as in the case of positive power flow."

States: OFF (run = False) -> ONE (lead converter only) <-> TWO (both):
    ONE -> TWO when |P| >  p_cut_in                    (270 kW)
    TWO -> ONE when |P| <  p_cut_in - p_hysteresis     (250 kW)
with P the measured power through the converters (the bus load p_drive1 + p_drive2 + p_hotel_dc may be
fed instead: it leads the converter power by one step and avoids a one-step overload at cut-in).
Faults (limp-home, thesis ch. 5.2.2 "redundancy ... limp home mode"): a faulted converter is never
enabled; if the lead faults the other becomes lead; with one healthy converter it carries the load alone
up to its rating whatever the state.  Optional lead rotation (alternate_lead): at each TWO -> ONE
transition the old lead drops out and the other continues as lead.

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
    fault1: bool = False                # converter status: faulted / unavailable
    fault2: bool = False
    run: bool = True                    # system enable (False: both converters off)


@dataclass(slots=True)
class LoadSharingOut:
    enable1: bool = False
    enable2: bool = False
    v_set: float = 750.0                # bus voltage setpoint [V]
    i_lim_discharge: float = 0.0        # battery current limits for all converters together [A]
    i_lim_charge: float = 0.0
    n_active: int = 0                   # converters enabled
    switch_count: int = 0               # cumulative cut-ins + cut-outs (ONE <-> TWO transitions)
    state: int = OFF                    # OFF / ONE / TWO (demand state, before faults)
    lead: int = 1                       # lead converter index (1 or 2)


class LoadSharingController:
    def __init__(self, p_ctrl_converter):
        p = p_ctrl_converter
        self.p_cut_in = float(p.p_cut_in)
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
        self.out = LoadSharingOut()

    def step(self, dt: float, inp: LoadSharingIn) -> LoadSharingOut:
        ok1 = not inp.fault1
        ok2 = not inp.fault2
        a = abs(inp.p_meas)
        st = self.state
        if not inp.run:
            st = OFF
        elif st == OFF:
            st = TWO if a > self.p_cut_in else ONE
        elif st == ONE:
            if a > self.p_cut_in:
                st = TWO
        elif a < self.p_cut_out:        # st == TWO
            st = ONE
            if self.alternate_lead:
                self.lead = 2 if self.lead == 1 else 1
        # the lead must be healthy (limp-home hand-over)
        if self.lead == 1 and not ok1 and ok2:
            self.lead = 2
        elif self.lead == 2 and not ok2 and ok1:
            self.lead = 1
        if st != self.state and st != OFF and self.state != OFF:
            self.switch_count += 1      # a cut-in or cut-out of the second converter
        self.state = st
        if st == OFF:
            e1 = e2 = False
        elif st == ONE:
            e1 = self.lead == 1 and ok1
            e2 = self.lead == 2 and ok2
        else:
            e1, e2 = ok1, ok2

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

        out = self.out = LoadSharingOut(e1, e2, self.v_set, i_dis, i_ch,
                                        int(e1) + int(e2), self.switch_count, st, self.lead)
        return out
