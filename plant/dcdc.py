"""Bi-directional DC/DC converter between the battery and the 750 V DC bus (thesis ch. 5.2.2).

Power-loss model (thesis ch. 2.2.3 Fig. 16, ch. 5.2.2 Figs. 68-69): the switching dynamics are orders of
magnitude faster than the ship's, so each converter is a power stage with an efficiency curve, as in the
thesis' Simscape model ("the amount of power transferred is computed using a lookup table that contains
the efficiency lookup data [98]").

Efficiency curve (stated assumption; the thesis' Fig. 68 of a commercial 200 kW unit is a figure only,
the text says > 97 % above a 15 % capacity factor).  The standard converter loss model

    P_loss(P) = P0 + k1 |P| + k2 P^2,        per unit:  l(x) = l0 + l1 x + l2 x^2,  x = |P_bus| / P_rated

(no-load/standby loss, conduction-like linear term, I^2 R term) is fitted exactly to three anchor points
eff_cf/eff_eta of the parameter file (boost efficiency 97.5 % at x = 0.15, 98.5 % at 0.5, 98.2 % at 1.0,
i.e. a plateau peaking near x* = sqrt(l0/l2) ~ 0.5 with a steep fall-off below 10 %).  The same loss curve,
as a function of the bus-side power, is used in both directions (thesis: "the efficiency map has been
assumed to be the same for both directions"), and the sign-uniform balance

    p_in (battery side) = p_out (bus side) + P_loss(|p_out|)

holds in both modes: BOOST (p_out > 0, battery -> bus) eta = p_out / p_in = x / (x + l(x));
BUCK (p_out < 0, bus -> battery) eta = |p_in| / |p_out| = 1 - l(x)/x.  At x >= 0.15 both are > 97 %.

Sharing between the two converters (design choice, thesis ch. 5.2.2 gives only the enables): the bus
voltage is regulated by ONE common PI (the outer voltage loop of the lead converter, `plant.dcbus.DCBus`),
and its power demand is split among the enabled converters in proportion to their available power in the
direction of flow (equal halves for equal converters, 217.5 kW each at 435 kW as in Table 24).  The
followers are power/current controlled (master-slave current sharing), so two integrators never fight
over one bus.  This module therefore receives the power reference `p_ref` and applies enable/fault,
rating and battery current limits (Table 20 control law: battery current is the manipulated variable in
both modes, within the C-rate limits) and the loss model.

Sign convention: converter power positive = boost (battery -> bus); battery current positive = discharge.
The average-value model of eqs. 5-1..5-11 (Appendix B) is not implemented (the thesis also reduces the
converter to a power-loss model, ch. 5.2.2); it would sit behind the same interface.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

OFF = 0
BOOST = 1
BUCK = 2
FAULT = 3
MODE_NAMES = {OFF: "OFF", BOOST: "BOOST", BUCK: "BUCK", FAULT: "FAULT"}


def fit_loss_curve(cf: list[float], eta: list[float]) -> tuple[float, float, float]:
    """Per-unit loss coefficients (l0, l1, l2) of l(x) = l0 + l1 x + l2 x^2 from boost efficiency points.

    Boost: eta = x / (x + l(x))  =>  l(x) = x (1/eta - 1).  Least squares (exact for three points).
    """
    if len(cf) != len(eta) or len(cf) < 3:
        raise ValueError("efficiency curve needs >= 3 (capacity factor, efficiency) points")
    import numpy as np  # init-time only

    x = np.asarray(cf, dtype=float)
    l = x * (1.0 / np.asarray(eta, dtype=float) - 1.0)
    a = np.vstack([np.ones_like(x), x, x * x]).T
    coef, *_ = np.linalg.lstsq(a, l, rcond=None)
    return float(coef[0]), float(coef[1]), float(coef[2])


@dataclass(slots=True)
class ConverterIn:
    enable: bool = False             # enable command from the load-sharing controller
    p_ref: float = 0.0               # bus-side power reference from the common bus-voltage PI [W], + = boost
    v_bus: float = 750.0             # bus voltage [V]
    v_batt: float = 552.0            # battery terminal voltage [V]
    i_batt_max_discharge: float = 3000.0  # this converter's share of the battery discharge limit [A] (>= 0)
    i_batt_max_charge: float = 7000.0     # this converter's share of the battery charge limit [A] (>= 0)
    fault: bool = False              # injected converter fault (forces FAULT, no power)


@dataclass(slots=True)
class ConverterOut:
    p_out: float = 0.0               # bus-side power [W], + = into the bus (boost)
    p_in: float = 0.0                # battery-side power [W], + = drawn from the battery
    i_out: float = 0.0               # bus-side current [A], + = into the bus
    i_in: float = 0.0                # battery-side current [A], + = discharge
    p_loss: float = 0.0              # converter loss [W] (>= 0)
    mode: int = OFF                  # OFF / BOOST / BUCK / FAULT
    capacity_factor: float = 0.0     # |p_out| / p_rated
    p_max: float = 0.0               # available bus-side power, boost direction [W] (>= 0)
    p_min: float = 0.0               # available bus-side power, buck direction [W] (<= 0)
    limited: bool = False            # p_ref was clipped by rating or battery limits


class DCDCConverter:
    """One 300 kW isolated bi-directional DC/DC converter as a power-loss model (thesis ch. 5.2.2)."""

    def __init__(self, p_converter, index: int = 1):
        self.index = index
        self.p_rated = float(p_converter.p_rated)
        self.mode_eps = float(p_converter.p_mode_eps)
        self.l0, self.l1, self.l2 = fit_loss_curve(list(p_converter.eff_cf), list(p_converter.eff_eta))
        # SI coefficients of P_loss = P0 + k1 |P| + k2 P^2
        self.P0 = self.l0 * self.p_rated
        self.k1 = self.l1
        self.k2 = self.l2 / self.p_rated
        self.out = ConverterOut()

    # -- loss curve ------------------------------------------------------------------------------------
    def loss(self, p_bus: float) -> float:
        """Loss [W] of an enabled converter passing p_bus on the bus side."""
        a = abs(p_bus)
        return self.P0 + self.k1 * a + self.k2 * a * a

    def efficiency(self, p_bus: float) -> float:
        """Efficiency (output / input) at bus-side power p_bus (+ boost, - buck)."""
        a = abs(p_bus)
        if a == 0.0:
            return 0.0
        l = self.loss(a)
        return a / (a + l) if p_bus > 0.0 else (a - l) / a

    def limits(self, v_batt: float, i_max_discharge: float, i_max_charge: float) -> tuple[float, float]:
        """Bus-side power window (p_min <= 0 <= p_max) from the rating and the battery current limits.

        Boost: p_out + P_loss(p_out) <= v_batt i_max_discharge (battery-side discharge limit).
        Buck:  |p_out| - P_loss(|p_out|) <= v_batt i_max_charge (power delivered into the battery).
        Roots of the quadratics in the cancellation-free form 2c / (b + sqrt(b^2 - 4ac)).
        """
        pr = self.p_rated
        k1, k2, P0 = self.k1, self.k2, self.P0
        vb = v_batt if v_batt > 0.0 else 0.0
        pin_max = vb * (i_max_discharge if i_max_discharge > 0.0 else 0.0)
        c = pin_max - P0
        if c <= 0.0:
            p_hi = 0.0               # cannot even cover standby loss: no boost power (idle loss still drawn)
        else:
            b = 1.0 + k1
            p_hi = 2.0 * c / (b + math.sqrt(b * b + 4.0 * k2 * c))
            if p_hi > pr:
                p_hi = pr
        pch_max = vb * (i_max_charge if i_max_charge > 0.0 else 0.0)
        b = 1.0 - k1
        d = b * b - 4.0 * k2 * (P0 + pch_max)
        if d < 0.0:
            q = pr                   # net power into the battery can never reach the limit
        else:
            q = 2.0 * (P0 + pch_max) / (b + math.sqrt(d))
            if q > pr:
                q = pr
        return -q, p_hi

    # -- step ------------------------------------------------------------------------------------------
    def step(self, dt: float, inp: ConverterIn) -> ConverterOut:
        out = self.out = ConverterOut()
        if inp.fault:
            out.mode = FAULT
            return out
        if not inp.enable or inp.v_batt <= 0.0:
            return out               # OFF (a converter cannot run from a dead/disconnected battery)
        p_lo, p_hi = self.limits(inp.v_batt, inp.i_batt_max_discharge, inp.i_batt_max_charge)
        p = inp.p_ref
        if p > p_hi:
            p = p_hi
            out.limited = True
        elif p < p_lo:
            p = p_lo
            out.limited = True
        a = abs(p)
        loss = self.P0 + self.k1 * a + self.k2 * a * a
        out.p_out = p
        out.p_loss = loss
        out.p_in = p + loss
        out.i_out = p / inp.v_bus if inp.v_bus > 0.0 else 0.0
        out.i_in = out.p_in / inp.v_batt if inp.v_batt > 0.0 else 0.0
        out.mode = BUCK if p < -self.mode_eps else BOOST
        out.capacity_factor = a / self.p_rated
        out.p_max = p_hi
        out.p_min = p_lo
        return out
