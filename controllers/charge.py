"""CC/CV rapid-charge controller (thesis ch. 2.2.4 and ch. 5.2.4, Figures 88-89, Table 29).

A state machine on the battery voltage selects one of two PI controllers that compute the charger's
battery charge-current reference ``i_ref`` (thesis: "two PI controllers ... using the appropriate
feedback variable depending on the charge mode"), and sequences the charger contactors::

    IDLE --request & shore--> CLOSING --contactors closed--> CC --v_batt >= v_limit-->
        rapid mode: OPENING (i_ref -> 0, then open) --> DONE          (mode OFF, done)
        full mode:  CV --|I| < i_cutoff for t_complete_hold--> OPENING --> DONE (mode COMPLETE)
    any charging state --shore lost / contactor lost / closing timeout / v > v_limit + margin--> FAULT
    request withdrawn: CC/CV -> OPENING -> IDLE; DONE/FAULT -> IDLE.  DONE latches until the request
    is withdrawn (a rapid charge does not restart when the voltage relaxes below the limit).

* CC: current PI on the measured charge current ``-i_batt`` tracking ``i_set``.  The CC level follows
  the pack: ``i_set = min(c_rate_cc, c_rate_max_charge) x pack capacity`` (pack capacity =
  ``module_capacity_Ah x n_parallel``; thesis Table 29: 5C, which is 5000 A for the 1000 Ah pack of
  Table 19; the cap is the pack's charge rating, battery.c_rate_max_charge, ch. 5.2.4: 7C), so a pack of
  fewer strings is charged at the same C-rate, not at the 20-string pack's current.  The charger already
  feeds the load current forward (plant/charger.py), so the integrator only trims lag and mismatch.
* CV: voltage PI holding ``v_batt`` at ``v_limit``, which follows the pack too: ``v_limit =
  min(ctrl_charge.v_limit, n_series x module_v_max)`` (Table 29: 630 V at cut-off = Table 19 pack
  maximum = 3 x the 210 V module maximum of Table 18; ``ctrl_charge.v_limit`` is the charger side's
  630 V, the most it is asked for).  ``pack_setpoints(battery, ctrl_charge)`` computes both.
* PI reset on mode change (thesis: "external PI reset logic ... to eliminate integrator wind-up"):
  entering CC the current integrator starts at 0; entering CV the voltage integrator is set to
  ``u_prev - kp_v * e_v`` so the reference is continuous (bumpless transfer).
* Anti-windup: the output is clamped to [0, min(i_set, i_avail)] (``i_avail`` = the charger's reported
  available current; +inf if unknown) and the integrator is frozen while the output is clamped and the
  error pushes further into the clamp (conditional integration); the integrator itself is clamped.
Discrete PI with forward-Euler integration, designed for controller steps dt <= 0.2 s (gains in
[ctrl_charge]; closed-loop time constants about 1 s with the 0.5 s charger lag).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ChargeController", "ChargeIn", "ChargeOut", "pack_setpoints",
           "MODE_OFF", "MODE_CC", "MODE_CV", "MODE_COMPLETE", "MODE_FAULT", "MODE_NAMES",
           "CHARGE_NONE", "CHARGE_RAPID", "CHARGE_FULL",
           "ST_IDLE", "ST_CLOSING", "ST_CC", "ST_CV", "ST_OPENING", "ST_DONE", "ST_FAULT",
           "STATE_NAMES"]

# Charge mode reported on CAN (must match the DBC value table used by dbc/)
MODE_OFF = 0
MODE_CC = 1
MODE_CV = 2
MODE_COMPLETE = 3
MODE_FAULT = 4
MODE_NAMES = {MODE_OFF: "OFF", MODE_CC: "CC", MODE_CV: "CV", MODE_COMPLETE: "COMPLETE", MODE_FAULT: "FAULT"}

# Requested charge type (ChargeIn.charge_mode); values as Helm_ShoreCmd.ChargeModeReq in dbc/beips_hil.dbc
# (0 NONE, 1 RAPID, 2 FULL): on the bus, request = ChargeModeReq != NONE, charge_mode = ChargeModeReq.
CHARGE_NONE = 0    # no charge type requested (treated as rapid if `request` is set anyway)
CHARGE_RAPID = 1   # CC until v_limit, then open the contactors (ch. 5.2.4)
CHARGE_FULL = 2    # CC, then CV until |I| < i_cutoff, then "charge complete"

# Internal state machine states (ChargeOut.state)
ST_IDLE, ST_CLOSING, ST_CC, ST_CV, ST_OPENING, ST_DONE, ST_FAULT = range(7)
STATE_NAMES = ("IDLE", "CLOSING", "CC", "CV", "OPENING", "DONE", "FAULT")


@dataclass(slots=True)
class ChargeIn:
    shore_connected: bool = False
    request: bool = False            # charge enable / request
    charge_mode: int = CHARGE_RAPID  # CHARGE_RAPID or CHARGE_FULL (latched when the charge starts)
    v_batt: float = 0.0              # V, battery terminal voltage
    i_batt: float = 0.0              # A, battery current, + = discharge (charge current = -i_batt)
    contactor_closed: bool = False   # charger contactor feedback
    i_avail: float = math.inf        # A, charger-reported available charge current (anti-windup)
    i_set: float | None = None       # A, CC setpoint override (None = the pack's CC level, pack_setpoints)


@dataclass(slots=True)
class ChargeOut:
    contactor_req: bool
    i_ref: float            # A, battery charge-current reference to the charger, 0..i_set
    v_limit: float          # V, voltage limit to the charger
    mode: int               # MODE_* (CAN)
    state: int              # ST_* (internal)
    charge_complete: bool   # full mode finished (|I| < i_cutoff in CV); Chg_Cmd.ChargeComplete in the
                            # DBC is also set at a rapid cut-off: send `done or charge_complete` there
    done: bool              # charge finished (either mode: rapid cut-off or full complete), contactors open
    fault: bool


def pack_setpoints(p_battery, p_ctrl_charge) -> tuple[float, float]:
    """(CC level i_set [A], CV limit v_limit [V]) of the pack `p_battery` (module docstring):
    i_set = min(c_rate_cc, c_rate_max_charge) x module_capacity_Ah x n_parallel,
    v_limit = min(ctrl_charge.v_limit, n_series x module_v_max)."""
    b, c = p_battery, p_ctrl_charge
    cap_ah = float(b.module_capacity_Ah) * int(b.n_parallel)
    i_set = min(float(c.c_rate_cc), float(b.c_rate_max_charge)) * cap_ah
    v_limit = min(float(c.v_limit), float(b.module_v_max) * int(b.n_series))
    return i_set, v_limit


class ChargeController:
    """``ChargeController(p.ctrl_charge, p.battery)``; ``step(dt, ChargeIn) -> ChargeOut``. The CC level
    and the CV limit follow the pack `p_battery` (``pack_setpoints``)."""

    def __init__(self, p_ctrl_charge, p_battery):
        p = p_ctrl_charge
        self.i_set, self.v_limit = pack_setpoints(p_battery, p)
        self.i_cutoff = float(p.i_cutoff)
        self.t_complete_hold = float(p.t_complete_hold)
        self.kp_i, self.ki_i = float(p.kp_i), float(p.ki_i)
        self.kp_v, self.ki_v = float(p.kp_v), float(p.ki_v)
        self.t_close_timeout = float(p.t_close_timeout)
        self.i_open = float(p.i_open)
        self.t_open_timeout = float(p.t_open_timeout)
        self.v_trip = self.v_limit + float(p.v_trip_margin)
        self.reset()

    def reset(self) -> None:
        self.state = ST_IDLE
        self.xi = 0.0            # PI integrator (the active loop's)
        self.u = 0.0             # last current reference
        self.timer = 0.0
        self.complete = False
        self.full = False
        self.after_open = ST_DONE
        self.contactor_req = False

    # ---- helpers -------------------------------------------------------------------------------
    def _pi(self, dt: float, e: float, kp: float, ki: float, hi: float) -> float:
        u = kp * e + self.xi
        if u >= hi:
            if e < 0.0:
                self.xi += ki * e * dt
            u = hi
        elif u <= 0.0:
            if e > 0.0:
                self.xi += ki * e * dt
            u = 0.0
        else:
            self.xi += ki * e * dt
        if self.xi > hi:
            self.xi = hi
        elif self.xi < -hi:
            self.xi = -hi
        return u

    def _to_opening(self, after: int) -> None:
        self.state = ST_OPENING
        self.after_open = after
        self.timer = 0.0
        self.u = 0.0

    def _to_fault(self) -> None:
        self.state = ST_FAULT
        self.u = 0.0
        self.xi = 0.0
        self.contactor_req = False

    # ---- step ----------------------------------------------------------------------------------
    def step(self, dt: float, inp: ChargeIn) -> ChargeOut:
        """One controller step: the state machine of the module docstring, then the active PI loop."""
        i_set = self.i_set if inp.i_set is None else float(inp.i_set)
        hi = i_set if inp.i_avail > i_set else (inp.i_avail if inp.i_avail > 0.0 else 0.0)
        st = self._enter(inp)
        if st == ST_CLOSING:
            st = self._closing(dt, inp)
        if st in (ST_CC, ST_CV):
            st = self._charging(dt, inp, i_set, hi)
        if st == ST_OPENING:
            st = self._opening(dt, inp)
        if st == ST_CC:
            mode = MODE_CC
        elif st == ST_CV:
            mode = MODE_CV
        elif st == ST_FAULT:
            mode = MODE_FAULT
        elif self.complete:
            mode = MODE_COMPLETE
        else:
            mode = MODE_OFF
        return ChargeOut(self.contactor_req, self.u, self.v_limit, mode, st, self.complete,
                         st == ST_DONE, st == ST_FAULT)

    def _enter(self, inp: ChargeIn) -> int:
        """IDLE -> CLOSING on a request with shore; DONE / FAULT -> IDLE when the request is withdrawn."""
        st = self.state
        if st == ST_IDLE:
            self.u = 0.0
            self.contactor_req = False
            self.complete = False
            if inp.request and inp.shore_connected:
                self.full = inp.charge_mode == CHARGE_FULL
                self.state = st = ST_CLOSING
                self.timer = 0.0
                self.contactor_req = True
        elif st in (ST_DONE, ST_FAULT):
            self.u = 0.0
            self.contactor_req = False
            if not inp.request:
                self.state = st = ST_IDLE
                self.complete = False
        return st

    def _closing(self, dt: float, inp: ChargeIn) -> int:
        """Wait for the contactors; a withdrawn request or a fault shows in the output from the next step."""
        self.timer += dt
        st = ST_CLOSING
        if not inp.request:
            self.state = ST_IDLE
            self.contactor_req = False
        elif not inp.shore_connected or self.timer > self.t_close_timeout:
            self._to_fault()
        elif inp.contactor_closed:
            self.state = st = ST_CC          # PI reset: integrator starts from zero
            self.xi = 0.0
            self.u = 0.0
        return st

    def _charging(self, dt: float, inp: ChargeIn, i_set: float, hi: float) -> int:
        """CC / CV: the transitions, then the active PI loop (bumpless into CV)."""
        st = self.state
        v = inp.v_batt
        i_ch = -inp.i_batt
        if not inp.shore_connected or not inp.contactor_closed or v > self.v_trip:
            self._to_fault()
            return ST_FAULT
        if not inp.request:
            self._to_opening(ST_IDLE)
            return ST_OPENING
        if st == ST_CC and v >= self.v_limit:
            if not self.full:
                self._to_opening(ST_DONE)    # rapid mode: cut off at the voltage limit
                return ST_OPENING
            # bumpless transfer: the voltage PI starts where the current PI left the output
            self.state = st = ST_CV
            self.xi = self.u - self.kp_v * (self.v_limit - v)
            self.timer = 0.0
        if st == ST_CC:
            self.u = self._pi(dt, i_set - i_ch, self.kp_i, self.ki_i, hi)
            return st
        self.u = self._pi(dt, self.v_limit - v, self.kp_v, self.ki_v, hi)
        if abs(i_ch) < self.i_cutoff:
            self.timer += dt
            if self.timer >= self.t_complete_hold:
                self.complete = True
                self._to_opening(ST_DONE)
                return ST_OPENING
        else:
            self.timer = 0.0
        return st

    def _opening(self, dt: float, inp: ChargeIn) -> int:
        """Ramp the reference to zero; open once the current is low (or after the timeout)."""
        st = ST_OPENING
        self.u = 0.0
        if self.contactor_req:
            self.timer += dt
            if abs(-inp.i_batt) < self.i_open or self.timer >= self.t_open_timeout or not inp.shore_connected:
                self.contactor_req = False
        if not self.contactor_req and not inp.contactor_closed:
            self.state = st = self.after_open
            if st == ST_IDLE:
                self.complete = False
        return st
