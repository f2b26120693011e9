"""The 750 V DC bus (DC-link capacitance + common bus-voltage regulator) and the DC grid composition.

Thesis ch. 5.2 / 5.2.2: the battery is boosted to a fixed 750 V DC distribution bus by the bi-directional
DC/DC converters, which must regulate the bus voltage in both boost and buck modes (no generator).  On the
bus: the two PMSM drives (p_dc, negative when regenerating), the islanding DC/AC converter (hotel load) and
the DC-link capacitance C, which makes v_bus a state.

Formulation (stable and exact at any step).  The capacitor energy W = C v^2 / 2 obeys

    dW/dt = p_conv - p_load                                     (power balance on the bus)

which is LINEAR in W when the loads are powers (p = v i, each drive draws i_dc = p_dc / v_bus).  The
common bus-voltage PI (outer loop of the lead converter, see plant/dcdc.py for the sharing) acts on the
error in the same coordinates, e = W* - W = (C/2)(v*^2 - v^2) ~ C v* (v* - v) for small errors:

    p_conv = Kp e + Ki z,   dz/dt = e           (Kp = 2 zeta w [1/s], Ki = w^2 [1/s^2])

so the closed loop is s^2 + 2 zeta w s + w^2 (w = 2 pi f_bw).  In voltage terms the gains are
Kp_v = Kp C v* [W/V] (= 2 zeta w C [A/V] as a current gain) and Ki_v = Ki C v* [W/(V s)].
With the [dcbus] values (C = 12 mF, f_bw = 150 Hz, zeta = 1): Kp = 1885 1/s, Ki = 8.88e5 1/s^2, i.e.
Kp_v = 17.0 kW/V (22.6 A/V), Ki_v = 7.99 MW/(V s).  A load step dP dips the bus by
e_max = dP / (e w) at t = 1/w, ~ dP / (e w C v*) in volts: 10.9 V (1.45 %) for 250 kW.  With the loads
held over the step (zero-order hold), x = [e, z] is propagated exactly, x1 = Phi x0 + Gamma p_load, with
Phi, Gamma from the matrix exponential of the augmented system (cached per dt), so the regulator + stiff
capacitor stay stable and exact at dt = 1 ms and 10 ms alike, and the step-average converter power
p_conv = (e0 - e1)/dt + p_load closes the energy balance to rounding.

Limits and anti-windup: if the unconstrained step would need a converter power outside the enabled
converters' window [p_min, p_max], the step is taken saturated (p_conv = limit, W integrates the
deficit) and the integrator is back-calculated so the PI output equals the limit (tracking anti-windup,
bumpless exit).  A sustained overload therefore collapses the bus (under-voltage flag) and a regen
surplus with a full battery raises it (over-voltage flag).  At v_floor the remaining shortfall is reported
as unserved load; at v_ceiling the surplus is reported as chopper power (thesis ch. 5.2.2 notes a DC
chopper may be needed).

Balance (every step): sum p_out(converters) + p_unserved = p_load + p_chopper + dW/dt.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from plant.dcdc import ConverterIn, ConverterOut, DCDCConverter


@dataclass(slots=True)
class DCBusIn:
    v_set: float = 750.0     # bus voltage setpoint [V]
    p_load: float = 0.0      # total power drawn from the bus by the loads [W] (drives + islanding conv.)
    p_min: float = 0.0       # converters' available bus-side power, buck direction [W] (<= 0)
    p_max: float = 0.0       # converters' available bus-side power, boost direction [W] (>= 0)


@dataclass(slots=True)
class DCBusOut:
    v_bus: float = 750.0     # bus voltage at the end of the step [V]
    p_conv: float = 0.0      # step-average converter power demanded into the bus [W]
    dW: float = 0.0          # capacitor energy change over the step [J]
    p_unserved: float = 0.0  # load power not served because the bus hit v_floor [W] (>= 0)
    p_chopper: float = 0.0   # surplus power dumped at v_ceiling [W] (>= 0)
    saturated: bool = False  # converter power window limited the regulator this step
    overvoltage: bool = False
    undervoltage: bool = False


class DCBus:
    """DC-link capacitance + common bus-voltage PI in energy coordinates, exact per step."""

    def __init__(self, p_dcbus):
        self.C = float(p_dcbus.C)
        self.v_nom = float(p_dcbus.v_nom)
        w = 2.0 * math.pi * float(p_dcbus.f_bw)
        self.Kp = 2.0 * float(p_dcbus.zeta) * w      # [1/s]
        self.Ki = w * w                              # [1/s^2]
        self.v_ov = float(p_dcbus.v_ov_flag)
        self.v_uv = float(p_dcbus.v_uv_flag)
        self.W_floor = 0.5 * self.C * float(p_dcbus.v_floor) ** 2
        self.W_ceil = 0.5 * self.C * float(p_dcbus.v_ceiling) ** 2
        self._v_init = float(p_dcbus.v_init)
        self._cache: dict[float, tuple[float, ...]] = {}
        self.reset()

    # gains in voltage terms (for reports / docs)
    @property
    def Kp_v(self) -> float:
        """Proportional gain as W per V of bus-voltage error at the nominal voltage."""
        return self.Kp * self.C * self.v_nom

    @property
    def Ki_v(self) -> float:
        """Integral gain as W per (V s) of bus-voltage error at the nominal voltage."""
        return self.Ki * self.C * self.v_nom

    def reset(self, v: float | None = None, p_conv: float = 0.0) -> None:
        """Set the bus voltage; the integrator is preset so that the PI output equals p_conv (bumpless)."""
        v = self._v_init if v is None else float(v)
        self.W = 0.5 * self.C * v * v
        self.v = v
        self.z = p_conv / self.Ki
        self.out = DCBusOut(v_bus=v)

    def prepare(self, dt: float) -> None:
        """Compute the exact step matrices for dt now (else on the first step with dt: a matrix
        exponential, not for a step of a real-time or lockstep loop)."""
        self._discretise(dt)

    def _discretise(self, dt: float) -> tuple[float, ...]:
        m = self._cache.get(dt)
        if m is None:
            import numpy as np
            from scipy.linalg import expm  # cache miss only (once per distinct dt)

            a = np.array([[-self.Kp, -self.Ki, 1.0],
                          [1.0, 0.0, 0.0],
                          [0.0, 0.0, 0.0]]) * dt
            e = expm(a)
            m = (float(e[0, 0]), float(e[0, 1]), float(e[1, 0]), float(e[1, 1]),
                 float(e[0, 2]), float(e[1, 2]))
            self._cache[dt] = m
        return m

    def step(self, dt: float, inp: DCBusIn) -> DCBusOut:
        f00, f01, f10, f11, g0, g1 = self._discretise(dt)
        C = self.C
        W0 = self.W
        Ws = 0.5 * C * inp.v_set * inp.v_set
        pl = inp.p_load
        e0 = Ws - W0
        z0 = self.z
        e1 = f00 * e0 + f01 * z0 + g0 * pl
        z1 = f10 * e0 + f11 * z0 + g1 * pl
        p_avg = (e0 - e1) / dt + pl
        p_end = self.Kp * e1 + self.Ki * z1
        lo, hi = inp.p_min, inp.p_max
        saturated = False
        if p_avg > hi or p_end > hi or p_avg < lo or p_end < lo:
            saturated = True
            p_avg = hi if (p_avg > hi or p_end > hi) else lo
        W1 = W0 + (p_avg - pl) * dt
        p_uns = 0.0
        p_chop = 0.0
        if W1 < self.W_floor:
            p_uns = (self.W_floor - W1) / dt
            W1 = self.W_floor
        elif W1 > self.W_ceil:
            p_chop = (W1 - self.W_ceil) / dt
            W1 = self.W_ceil
        if saturated or p_uns or p_chop:
            e1 = Ws - W1
            z1 = (p_avg - self.Kp * e1) / self.Ki   # tracking anti-windup: PI output = applied power
        self.W = W1
        self.z = z1
        v = math.sqrt(2.0 * W1 / C)
        self.v = v
        out = self.out = DCBusOut(v, p_avg, W1 - W0, p_uns, p_chop, saturated, v > self.v_ov, v < self.v_uv)
        return out


# ------------------------------------------------------------------------------------------------------
@dataclass(slots=True)
class DCGridIn:
    enable: tuple = (True, False)  # converter enables, converter 1 first (controllers/load_sharing.py)
    v_set: float = 750.0          # bus setpoint [V]
    p_drive1: float = 0.0         # drive DC-side power [W], + = motoring, - = regenerating
    p_drive2: float = 0.0
    p_hotel_dc: float = 0.0       # islanding converter DC input power [W] (>= 0)
    v_batt: float = 552.0         # battery terminal voltage [V]
    i_lim_discharge: float = 3000.0  # battery current limits for all converters together [A] (>= 0)
    i_lim_charge: float = 7000.0
    fault: tuple = (False, False)  # injected converter faults, converter 1 first


_IDLE = ConverterOut()
_NO_POWER = (0.0, 0.0)              # the (p_min, p_max) window of a converter that is not active


@dataclass(slots=True)
class DCGridOut:
    v_bus: float = 750.0
    convs: tuple = (_IDLE, _IDLE)  # per converter, converter 1 first
    p_conv: float = 0.0           # total converter bus-side power [W]
    p_batt_side: float = 0.0      # total converter battery-side power [W] (+ = from battery)
    i_batt_side: float = 0.0      # battery-side current demand p_batt_side / v_batt [A] (+ = discharge)
    p_loss: float = 0.0           # total converter losses [W]
    p_load: float = 0.0           # total bus load [W]
    i_drive1: float = 0.0         # drive DC currents p_drive / v_bus [A]
    i_drive2: float = 0.0
    i_hotel_dc: float = 0.0
    dW: float = 0.0               # capacitor energy change [J]
    p_unserved: float = 0.0
    p_chopper: float = 0.0
    n_active: int = 0
    saturated: bool = False
    overvoltage: bool = False
    undervoltage: bool = False

    @property
    def conv1(self) -> ConverterOut:
        return self.convs[0]

    @property
    def conv2(self) -> ConverterOut:
        """Converter 2 (the ship's second unit, Conv2_Status on CAN); idle in a one-converter design."""
        return self.convs[1] if len(self.convs) > 1 else _IDLE


class DCGrid:
    """The parallel DC/DC converters + the DC bus, stepped together given the loads and the battery limits.

    The ship has two (thesis Table 24); a design study may set another count (parameter
    converter.n_converters). The common PI demand is split between the enabled, healthy converters in
    proportion to their available power in the flow direction (equal shares for identical converters,
    Table 24: halves of the demand); the battery current limits are split equally between them.
    """

    def __init__(self, p_converter, p_dcbus, n_converters: int | None = None):
        n = int(getattr(p_converter, "n_converters", 2) if n_converters is None else n_converters)
        if n < 1:
            raise ValueError(f"n_converters = {n}: at least one converter")
        self.n = n
        self.convs = tuple(DCDCConverter(p_converter, i + 1) for i in range(n))
        self.bus = DCBus(p_dcbus)
        self._bin = DCBusIn()
        self._cins = tuple(ConverterIn() for _ in range(n))
        self.out = DCGridOut(convs=(_IDLE,) * n)

    @property
    def conv1(self) -> DCDCConverter:
        return self.convs[0]

    @property
    def conv2(self) -> DCDCConverter | None:
        return self.convs[1] if self.n > 1 else None

    @property
    def v_bus(self) -> float:
        return self.bus.v

    def prepare(self, dt: float) -> None:
        """The bus's exact step for dt, computed now (DCBus.prepare)."""
        self.bus.prepare(dt)

    def step(self, dt: float, inp: DCGridIn) -> DCGridOut:
        vb = inp.v_batt
        nc = self.n
        en, fl = inp.enable, inp.fault
        if len(en) != nc:                   # missing entries: disabled; extra ones: no such converter
            en = (tuple(en) + (False,) * nc)[:nc]
        if len(fl) != nc:                   # missing entries: healthy
            fl = (tuple(fl) + (False,) * nc)[:nc]
        live = vb > 0.0
        act = [bool(e) and not f and live for e, f in zip(en, fl)]
        n = act.count(True)
        idis = inp.i_lim_discharge / n if n else 0.0
        ich = inp.i_lim_charge / n if n else 0.0
        lims = [c.limits(vb, idis, ich) if a else _NO_POWER for c, a in zip(self.convs, act)]
        p_min = p_max = 0.0
        for lo, hi in lims:
            p_min += lo
            p_max += hi
        p_load = inp.p_drive1 + inp.p_drive2 + inp.p_hotel_dc
        b = self._bin
        b.v_set = inp.v_set
        b.p_load = p_load
        b.p_min = p_min
        b.p_max = p_max
        bo = self.bus.step(dt, b)
        p = bo.p_conv
        # split in proportion to the power available in the flow direction; the last converter takes the
        # rest, so the shares sum to p exactly
        j, s = (1, p_max) if p >= 0.0 else (0, p_min)
        f = p / s if (s > 0.0 if p >= 0.0 else s < 0.0) else 0.0
        v = bo.v_bus
        outs = []
        given = 0.0
        last = nc - 1
        for i, c in enumerate(self.convs):
            ci = self._cins[i]
            if i < last:
                pr = p * (lims[i][j] / s) if f else 0.0
                given += pr
            else:
                pr = p - given
            ci.enable, ci.fault, ci.p_ref, ci.v_bus, ci.v_batt = bool(en[i]), bool(fl[i]), pr, v, vb
            ci.i_batt_max_discharge, ci.i_batt_max_charge = idis, ich
            outs.append(c.step(dt, ci))
        o0 = outs[0]
        p_in, p_out, p_loss = o0.p_in, o0.p_out, o0.p_loss
        for o in outs[1:]:
            p_in += o.p_in
            p_out += o.p_out
            p_loss += o.p_loss
        inv_v = 1.0 / v
        out = self.out = DCGridOut(
            v, tuple(outs), p_out, p_in, p_in / vb if vb > 0.0 else 0.0,
            p_loss, p_load, inp.p_drive1 * inv_v, inp.p_drive2 * inv_v,
            inp.p_hotel_dc * inv_v, bo.dW, bo.p_unserved, bo.p_chopper, n, bo.saturated,
            bo.overvoltage, bo.undervoltage)
        return out
