"""Physical protections of the Klitsa plant: the relays, BMS and inverter trips that act behind the
controllers. Pure computation: `Protection.step(dt, ProtectionIn) -> ProtectionOut`; the settings come
from the [protection] section of the parameter file (assumptions just outside the windows of thesis
Tables 19, 25 and 29 - the thesis gives the windows, not the trip settings).

    protection            trips when (for longer than the debounce)              action (latched)              recovery
    battery window        v_term < v_min - margin or > v_max + margin,          battery main contactor opens  after batt_reclose_s, once the
                          or I > batt_i_dis_trip (discharge) or                 (Batt_Limits.ContactorState   pack voltage is inside
                          -I > batt_i_chg_trip (charge), or                     = FAULT; the cause in         [v_min + ..., v_max - ...] by
                          SOC >= batt_soc_max while charging or                 ProtectionOut.battery_fault)  batt_v_hyst relative to the trip
                          SOC <= batt_soc_min while discharging
    DC-bus voltage        v_bus > bus_v_ov_trip (bus_delay_s) or v_bus <        both converters FAULT          restart after bus_retry_s with
                          bus_v_uv_trip (bus_uv_delay_s; only while the battery (ConvNMode = FAULT)           v_bus < ov_trip - bus_v_hyst
                          is connected, not within bus_softstart_s of a restart)
    motor over-speed      |n| > n_overspeed_trip_rpm                            drive inverter disabled        |n| < n_overspeed_reset_rpm and
                                                                                (DrvN_Status.Fault)           drive_reset_s elapsed
    charger over-current  i_out > chg_i_trip                                    charger contactors open        when the contactor request is
                                                                                (Chg_Status.Fault)            withdrawn (as the charger's own
                                                                                                              over-voltage trip)

Each trip is counted (`ProtectionOut.trips`) and carries a cause string for the fault log; the battery
trip also a fault code (BATT_FAULT_*, `ProtectionOut.battery_fault`, 0 while the contactor may close; the
code of the last trip stays in `battery_fault_last`). The SOC window acts only in the direction that
leaves it: a full pack may still be discharged after the reclose, an empty one charged.
"""
from __future__ import annotations

from dataclasses import dataclass, field

# Battery trip causes (ProtectionOut.battery_fault), in the order they are checked
BATT_FAULT_NONE = 0
BATT_FAULT_UNDERVOLTAGE = 1       # v_term < v_min - batt_v_margin
BATT_FAULT_OVERVOLTAGE = 2        # v_term > v_max + batt_v_margin
BATT_FAULT_OVERCURRENT_DIS = 3    # I > batt_i_dis_trip
BATT_FAULT_OVERCURRENT_CHG = 4    # -I > batt_i_chg_trip
BATT_FAULT_SOC_LOW = 5            # SOC <= batt_soc_min while discharging
BATT_FAULT_SOC_HIGH = 6           # SOC >= batt_soc_max while charging
BATT_FAULT_NAMES = ("NONE", "UNDERVOLTAGE", "OVERVOLTAGE", "OVERCURRENT_DISCHARGE", "OVERCURRENT_CHARGE",
                    "SOC_LOW", "SOC_HIGH")


@dataclass(slots=True)
class ProtectionIn:
    v_batt: float = 552.0               # V, battery terminal voltage
    i_batt: float = 0.0                 # A, battery current, + = discharge
    soc: float = 0.5                    # 1, battery state of charge
    batt_closed: bool = True            # battery contactor closed (as measured)
    v_bus: float = 750.0                # V, DC-bus voltage
    speed_rpm: tuple = (0.0, 0.0)       # motor speeds
    i_charger: float = 0.0              # A, charger output current
    charger_req: bool = False           # charger contactor request (from the charge controller)


@dataclass(slots=True)
class ProtectionOut:
    battery_trip: bool = False
    conv_trip: bool = False
    drive_trip: tuple = (False, False)
    charger_trip: bool = False
    battery_fault: int = BATT_FAULT_NONE        # cause of the active battery trip (BATT_FAULT_*), 0 = none
    battery_fault_last: int = BATT_FAULT_NONE   # cause of the most recent battery trip (kept after recovery)
    trips: dict = field(default_factory=lambda: {"battery": 0, "dcbus": 0, "overspeed": 0, "charger_oc": 0})
    causes: list = field(default_factory=list)   # (t, text) of every trip and recovery, newest last (bounded)
    n_causes: int = 0                            # how many were ever logged


class _Debounce:
    __slots__ = ("t",)

    def __init__(self):
        self.t = 0.0

    def update(self, cond: bool, dt: float, delay: float) -> bool:
        self.t = self.t + dt if cond else 0.0
        return cond and self.t >= delay - 1e-12


class Protection:
    def __init__(self, p_protection, p_battery):
        q = p_protection
        self.q = q
        ns = int(p_battery.n_series)
        self.v_min = float(p_battery.module_v_min) * ns
        self.v_max = float(p_battery.module_v_max) * ns
        self.v_lo_trip = self.v_min - float(q.batt_v_margin)
        self.v_hi_trip = self.v_max + float(q.batt_v_margin)
        self.v_lo_ok = self.v_lo_trip + float(q.batt_v_hyst)
        self.v_hi_ok = self.v_hi_trip - float(q.batt_v_hyst)
        self.soc_min = float(q.batt_soc_min)
        self.soc_max = float(q.batt_soc_max)
        self.i_soc_eps = float(q.batt_soc_i_eps)
        self.out = ProtectionOut()
        self.t = 0.0
        self._db_batt = _Debounce()
        self._db_bus = _Debounce()
        self._db_uv = _Debounce()
        self._db_chg = _Debounce()
        self._t_batt = 0.0
        self._t_bus = 1e9               # no restart yet: no soft-start blanking
        self._t_drv = [0.0, 0.0]

    def _log(self, text: str) -> None:
        c = self.out.causes
        self.out.n_causes += 1
        c.append((round(self.t, 3), text))
        if len(c) > 200:
            del c[:100]

    def step(self, dt: float, inp: ProtectionIn) -> ProtectionOut:
        q, o = self.q, self.out
        self.t += dt
        # battery window (evaluated while connected; when open the terminal voltage is the open-circuit one)
        if not o.battery_trip:
            v, i = inp.v_batt, inp.i_batt
            cause = self._battery_cause(v, i, inp.soc) if inp.batt_closed else BATT_FAULT_NONE
            if self._db_batt.update(cause != BATT_FAULT_NONE, dt, q.batt_delay_s):
                o.battery_trip = True
                o.battery_fault = o.battery_fault_last = cause
                o.trips["battery"] += 1
                self._t_batt = 0.0
                self._log(f"battery {BATT_FAULT_NAMES[cause]}: {v:.1f} V, {i:.0f} A, SOC {inp.soc:.4f} "
                          "-> contactor open")
        else:
            self._t_batt += dt
            if self._t_batt >= q.batt_reclose_s and self.v_lo_ok <= inp.v_batt <= self.v_hi_ok:
                o.battery_trip = False
                o.battery_fault = BATT_FAULT_NONE
                self._db_batt.t = 0.0
                self._log(f"battery back in window ({inp.v_batt:.1f} V): contactor may reclose")
        # DC-bus over/under-voltage
        if not o.conv_trip:
            vb = inp.v_bus
            self._t_bus += dt          # time since the last restart: under-voltage blanked during the soft start
            ov = vb > q.bus_v_ov_trip
            uv = vb < q.bus_v_uv_trip and inp.batt_closed and self._t_bus >= q.bus_softstart_s
            if self._db_bus.update(ov, dt, q.bus_delay_s) | self._db_uv.update(uv, dt, q.bus_uv_delay_s):
                o.conv_trip = True
                o.trips["dcbus"] += 1
                self._t_bus = 0.0
                self._log(f"DC bus {'over' if vb > q.bus_v_ov_trip else 'under'}-voltage {vb:.1f} V -> converters tripped")
        else:
            self._t_bus += dt
            if self._t_bus >= q.bus_retry_s and inp.v_bus < q.bus_v_ov_trip - q.bus_v_hyst:
                o.conv_trip = False
                self._t_bus = 0.0
                self._db_bus.t = 0.0
                self._log(f"DC bus {inp.v_bus:.1f} V: converters restart")
        # motor over-speed (the common case - no trip latched, both speeds inside - allocates nothing)
        sp = inp.speed_rpm
        t_os = q.n_overspeed_trip_rpm
        if o.drive_trip[0] or o.drive_trip[1] or abs(sp[0]) > t_os or abs(sp[1]) > t_os:
            self._overspeed(dt, inp)
        # charger over-current
        if not o.charger_trip:
            if self._db_chg.update(inp.i_charger > q.chg_i_trip, dt, q.chg_delay_s):
                o.charger_trip = True
                o.trips["charger_oc"] += 1
                self._log(f"charger over-current {inp.i_charger:.0f} A -> contactors open")
        elif not inp.charger_req:
            o.charger_trip = False
            self._db_chg.t = 0.0
            self._log("charger request withdrawn: over-current trip cleared")
        return o

    def _overspeed(self, dt: float, inp: ProtectionIn) -> None:
        q, o = self.q, self.out
        dtr = list(o.drive_trip)
        for k in (0, 1):
            n = abs(inp.speed_rpm[k])
            if not dtr[k]:
                if n > q.n_overspeed_trip_rpm:
                    dtr[k] = True
                    o.trips["overspeed"] += 1
                    self._t_drv[k] = 0.0
                    self._log(f"drive {k + 1} over-speed {n:.0f} rpm -> inverter disabled")
            else:
                self._t_drv[k] += dt
                if self._t_drv[k] >= q.drive_reset_s and n < q.n_overspeed_reset_rpm:
                    dtr[k] = False
                    self._log(f"drive {k + 1} at {n:.0f} rpm: may restart")
        o.drive_trip = (dtr[0], dtr[1])

    def _battery_cause(self, v: float, i: float, soc: float) -> int:
        """The first battery window the present state violates (BATT_FAULT_*), 0 if none."""
        q = self.q
        if v < self.v_lo_trip:
            return BATT_FAULT_UNDERVOLTAGE
        if v > self.v_hi_trip:
            return BATT_FAULT_OVERVOLTAGE
        if i > q.batt_i_dis_trip:
            return BATT_FAULT_OVERCURRENT_DIS
        if -i > q.batt_i_chg_trip:
            return BATT_FAULT_OVERCURRENT_CHG
        if soc <= self.soc_min and i > self.i_soc_eps:
            return BATT_FAULT_SOC_LOW
        if soc >= self.soc_max and -i > self.i_soc_eps:
            return BATT_FAULT_SOC_HIGH
        return BATT_FAULT_NONE
