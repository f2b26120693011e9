"""Shore DC rapid charger power stage (thesis ch. 5.2.4, Table 29, Figure 88).

Electrical tie-in.  The charger output is connected, through its contactors, to the battery terminals
on the low-voltage side of the DC/DC converters, i.e. in parallel with the battery at the node that
feeds the converters (and through them the 750 V bus with the drives and the islanding converter).
With ``i_load`` the current the converters draw from that node (+ = drawn) and ``i_out`` the charger
output current (+ = into the node, the charger cannot sink current), Kirchhoff's current law at the
node gives the battery current (+ = discharge)::

    i_batt = i_load - i_out

So while connected the shore supply carries the hotel and propulsion demand as well as the charge
current (ch. 5.2.4): the charger regulates ``i_out = i_ref + i_load`` where ``i_ref`` is the battery
charge-current reference from the charge controller (controllers/charge.py), so that the battery sees
``-i_ref`` in steady state.  The node voltage is the battery terminal voltage (``v_batt``), which is
therefore the charger output voltage.

Model (average value, no switching):
* shore connection from the helm command (``shore_connected``; the plug / shore breaker);
* contactors close ``t_close`` after the request (precharge + closing, assumption), open at once
  when the request drops, the shore is lost or a fault trips;
* output current follows the command with a first-order lag ``tau_i`` (exact exponential update,
  stable for any dt), command limited to the ratings of Table 29:
  0 <= i_cmd <= min(i_max, p_max / v_batt)  (5000 A, 2.76 MW; note 2.76 MW / 630 V = 4381 A, so above
  552 V the power rating, not the 5000 A rating, limits the current);
* output voltage limit: the power stage never drives the node above min(v_limit, v_max) (v_limit from
  the charge controller, v_max = 630 V, Table 29; as a DC charger's inner voltage loop, much faster than
  the current lag, modelled as instantaneous): with the battery's Thevenin equivalent at the start of
  the step (``v_th`` = OCV - v1 - v2, ``r_th`` = R0, given by the plant) the output current is held to
  ``i_load + (v_lim - v_th) / r_th``, so the voltage passes the limit at most by its rise within one
  step (the OCV and RC voltages grow while charging: about 3 mV in a 10 ms step at 4 kA), whatever
  current the controller commands. That rise is kept on purpose: a charge controller sees the limit
  reached (v >= v_limit) and switches to CV or cuts off, as in the thesis' state machine (ch. 5.2.4);
* over-voltage trip (latched ``fault`` until the contactor request is withdrawn) when the terminal
  voltage exceeds min(v_limit, v_max) + v_trip_margin, the backup of both.
``power_limited`` says the output is at the power rating (the binding rating above 552 V), whether the
command asked for more or the charge controller's reference already respected ``i_avail``.
``i_avail`` reports the battery charge current the charger can deliver now (rating minus the load
share), which a charge controller uses for anti-windup (as a real DC charger reports its available
current to the vehicle).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ShoreCharger", "ChargerIn", "ChargerOut",
           "MODE_OFF", "MODE_STANDBY", "MODE_CLOSING", "MODE_ACTIVE", "MODE_FAULT"]

# Charger power-stage mode (ChargerOut.mode)
MODE_OFF = 0       # shore not connected
MODE_STANDBY = 1   # shore connected, contactors open
MODE_CLOSING = 2   # contactors requested, precharging/closing
MODE_ACTIVE = 3    # contactors closed, current regulated
MODE_FAULT = 4     # tripped (latched until contactor_req drops)


@dataclass(slots=True)
class ChargerIn:
    shore_connected: bool = False   # helm command: shore connection made
    contactor_req: bool = False     # from the charge controller
    i_ref: float = 0.0              # A, battery charge-current reference (>= 0)
    v_limit: float = 630.0          # V, output voltage limit from the charge controller
    i_load: float = 0.0             # A, current drawn from the battery node by the converters (+ = drawn)
    v_batt: float = 0.0             # V, battery terminal (node) voltage
    v_th: float = 0.0               # V, battery Thevenin voltage (OCV - v1 - v2) for the voltage limit
    r_th: float = 0.0               # Ohm, battery Thevenin resistance (R0); 0 = no voltage limit applied


@dataclass(slots=True)
class ChargerOut:
    i_out: float             # A, output current into the battery node (>= 0)
    v_out: float             # V, output voltage (= v_batt when the contactors are closed, else 0)
    p_out: float             # W, v_out * i_out
    i_avail: float           # A, battery charge current available now (rating limit - i_load, >= 0)
    contactor_closed: bool
    connected: bool
    fault: bool
    limited: bool            # the command is clipped by a rating (current or power) or the voltage limit
    mode: int                # MODE_* above
    energy_out_J: float      # J, cumulative energy delivered
    power_limited: bool = False   # delivering at the power rating p_max (the binding rating: p_max / v < i_max)


class ShoreCharger:
    """``ShoreCharger(p.charger)``; ``step(dt, ChargerIn) -> ChargerOut``."""

    def __init__(self, p_charger):
        p = p_charger
        self.i_max = float(p.i_max)
        self.p_max = float(p.p_max)
        self.v_max = float(p.v_max)
        self.tau_i = float(p.tau_i)
        self.t_close = float(p.t_close)
        self.v_trip_margin = float(p.v_trip_margin)
        self.i_out = 0.0
        self.closed = False
        self.fault = False
        self.t_req = 0.0          # time since the contactor request (while not closed)
        self.energy = 0.0
        self._dt = -1.0
        self._a = 0.0

    def current_limit(self, v: float) -> float:
        """Output current rating at voltage v: min(i_max, p_max / v) (Table 29)."""
        if v > 1.0:
            lim = self.p_max / v
            return lim if lim < self.i_max else self.i_max
        return self.i_max

    def step(self, dt: float, inp: ChargerIn) -> ChargerOut:
        """The contactors (closing after t_close, opening on a withdrawn request, a lost shore or a fault),
        then the output current: the reference plus the load, within the rating and the voltage limit,
        through the first-order lag."""
        connected = bool(inp.shore_connected)
        req = bool(inp.contactor_req)
        v = float(inp.v_batt)
        self._contactors(dt, connected, req)
        i_lim = self.current_limit(v)
        v_lim = inp.v_limit if inp.v_limit < self.v_max else self.v_max
        if self.closed and v > v_lim + self.v_trip_margin:
            self.fault = True
            self.closed = False
        limited = False
        if self.closed:
            limited = self._output(dt, inp, i_lim, v_lim, v)
            v_out = v
        else:
            self.i_out = 0.0
            v_out = 0.0
        p_out = v_out * self.i_out
        self.energy += p_out * dt
        power_limited = self.closed and self.i_out >= 0.999 * i_lim and i_lim < self.i_max
        i_avail = i_lim - inp.i_load if connected and not self.fault else 0.0
        if i_avail < 0.0:
            i_avail = 0.0
        return ChargerOut(self.i_out, v_out, p_out, i_avail, self.closed, connected, self.fault,
                          limited, self._mode(connected, req), self.energy, power_limited)

    def _contactors(self, dt: float, connected: bool, req: bool) -> None:
        if not req:
            self.fault = False                     # a fault is cleared by withdrawing the request
        if not connected or not req or self.fault:
            self.closed = False
            self.t_req = 0.0
        elif not self.closed:
            self.t_req += dt
            if self.t_req >= self.t_close - 1e-12:
                self.closed = True

    def _output(self, dt: float, inp: ChargerIn, i_lim: float, v_lim: float, v: float) -> bool:
        """The output current with the contactors closed; True if a limit bound it."""
        limited = False
        i_cmd = inp.i_ref + inp.i_load
        if i_cmd > i_lim:
            i_cmd = i_lim
            limited = True
        elif i_cmd < 0.0:
            i_cmd = 0.0
        if dt != self._dt:
            self._dt = dt
            self._a = math.exp(-dt / self.tau_i)
        self.i_out = i_cmd + (self.i_out - i_cmd) * self._a
        if self.i_out > i_lim:                 # the rating is a hard limit on the output too
            self.i_out = i_lim
        if inp.r_th > 0.0:                     # output voltage limit (inner loop, see the docstring)
            i_v = inp.i_load + (v_lim - inp.v_th) / inp.r_th
            if self.i_out > i_v:
                self.i_out = i_v if i_v > 0.0 else 0.0
                limited = True
        return limited

    def _mode(self, connected: bool, req: bool) -> int:
        if self.fault:
            return MODE_FAULT
        if not connected:
            return MODE_OFF
        if self.closed:
            return MODE_ACTIVE
        return MODE_CLOSING if req else MODE_STANDBY
