"""Energy accounting of a run, shared by the plant node and the offline runner: energies per phase and
drive, integrated every plant step, and the run summary built from them - next to the thesis' Table 34,
SOC, bus voltage band, converter switches, charge energy and component efficiencies per phase (thesis
ch. 7.2.2). Rendering and writing the summary is rt.summary.render's business.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

PHASES = ("transit", "manoeuvring", "berth")

# Thesis Table 34 (plant/reference/thesis.toml): total propulsive motor energy [kWh], both drives together,
# as (transit, manoeuvring, berth), per load profile: the columns the summary compares with
TABLE34_COLUMNS = ("experiment", "model_linear", "model_revised", "model_revised_vessel_dyn")


def reference_table34() -> dict[str, dict[str, tuple]]:
    from plant import reference
    return {lp: {c: cols[c] for c in TABLE34_COLUMNS} for lp, cols in reference.table34().items()}


J_PER_KWH = 3.6e6


class CrossingAccumulator:
    """Energies [J], times [s] and SOC of one crossing of the day (the profile's `crossing` column)."""
    __slots__ = ("crossing", "motor", "time", "shore", "battery_out", "soc_start", "soc_end", "soc_min")

    def __init__(self, crossing: int):
        self.crossing = crossing
        self.motor = {p: 0.0 for p in PHASES}     # propulsive motor energy, both drives
        self.time = {p: 0.0 for p in PHASES}
        self.shore = 0.0                          # energy from the shore charger
        self.battery_out = 0.0                    # battery terminal energy (+ out)
        self.soc_start = math.nan
        self.soc_end = math.nan
        self.soc_min = math.inf

    def as_dict(self) -> dict:
        kwh = {p: round(v / J_PER_KWH, 4) for p, v in self.motor.items()}
        return {"crossing": self.crossing, "energy_kwh": kwh,
                "energy_kwh_total": round(sum(self.motor.values()) / J_PER_KWH, 4),
                "phase_time_s": {p: round(v, 2) for p, v in self.time.items()},
                "soc_start": round(self.soc_start, 6), "soc_end": round(self.soc_end, 6),
                "soc_min": round(self.soc_min, 6),
                "shore_energy_kwh": round(self.shore / J_PER_KWH, 4),
                "battery_out_kwh": round(self.battery_out / J_PER_KWH, 4)}


@dataclass
class PhaseAccumulator:
    """Integrates energies per phase [J] for one run. Fed once per plant step."""
    motor_shaft: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})
    drive_dc: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})
    battery_out: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    battery_ocv: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    # the same split by the sign of the battery power: [terminal, OCV] while discharging / while charging
    battery_dis: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})
    battery_chg: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})
    conv_in: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    conv_out: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    hotel_ac: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    time: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    charge_in: float = 0.0            # energy from shore [J]
    soc_start: float = math.nan
    soc_end: float = math.nan
    soc_min: float = math.inf
    v_bus: list = field(default_factory=list)   # sampled bus voltage (decimated)
    v_bus_min: float = math.inf
    v_bus_max: float = -math.inf
    switches: int = 0
    charge_modes: list = field(default_factory=list)   # (t, mode name) transitions
    overload_s: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})  # drive current > I_cont
    derated_s: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})   # drive derated to I_cont
    chg_cap_s: float = 0.0            # charger at its power rating (Table 29: 2.76 MW)
    chg_cap_i: list = field(default_factory=lambda: [math.inf, -math.inf])   # battery charge current then [A]
    crossings: dict = field(default_factory=dict)   # crossing number -> CrossingAccumulator (add(crossing=))
    _cx: CrossingAccumulator | None = None          # the crossing fed last

    def add(self, phase: str, dt: float, *, p_shaft, p_dc, p_batt, p_ocv, p_conv_in, p_conv_out, p_hotel,
            p_charge, soc, v_bus, crossing: int | None = None):
        ph = phase if phase in self.time else ("berth" if phase == "layover" else "transit")
        if crossing is not None:
            cx = self._cx
            if cx is None or cx.crossing != crossing:
                cx = self.crossings.get(crossing)
                if cx is None:
                    cx = self.crossings[crossing] = CrossingAccumulator(crossing)
                self._cx = cx
            cx.motor[ph] += (p_shaft[0] + p_shaft[1]) * dt
            cx.time[ph] += dt
            cx.shore += p_charge * dt
            cx.battery_out += p_batt * dt
            if cx.soc_start != cx.soc_start:
                cx.soc_start = soc
            cx.soc_end = soc
            if soc < cx.soc_min:
                cx.soc_min = soc
        ms, dc = self.motor_shaft[ph], self.drive_dc[ph]
        ms[0] += p_shaft[0] * dt
        ms[1] += p_shaft[1] * dt
        dc[0] += p_dc[0] * dt
        dc[1] += p_dc[1] * dt
        self.battery_out[ph] += p_batt * dt
        self.battery_ocv[ph] += p_ocv * dt
        split = self.battery_dis[ph] if p_ocv > 0.0 else self.battery_chg[ph]
        split[0] += p_batt * dt
        split[1] += p_ocv * dt
        self.conv_in[ph] += p_conv_in * dt
        self.conv_out[ph] += p_conv_out * dt
        self.hotel_ac[ph] += p_hotel * dt
        self.time[ph] += dt
        self.charge_in += p_charge * dt
        if self.soc_start != self.soc_start:
            self.soc_start = soc
        self.soc_end = soc
        if soc < self.soc_min:
            self.soc_min = soc
        if v_bus < self.v_bus_min:
            self.v_bus_min = v_bus
        if v_bus > self.v_bus_max:
            self.v_bus_max = v_bus

    def add_limits(self, phase: str, dt: float, drives, charger, i_batt: float) -> None:
        """Time in the drives' overload region / derated, and at the charger's power rating."""
        ph = phase if phase in self.time else ("berth" if phase == "layover" else "transit")
        for k in (0, 1):
            d = drives[k]
            if d.overload:
                self.overload_s[ph][k] += dt
            if d.fault & 2:                                # plant.pmsm.FAULT_PEAK_DERATE
                self.derated_s[ph][k] += dt
        if charger.power_limited:
            self.chg_cap_s += dt
            r = self.chg_cap_i
            if -i_batt < r[0]:
                r[0] = -i_batt
            if -i_batt > r[1]:
                r[1] = -i_batt


def _eff(num: float, den: float) -> float | None:
    if den <= 0.0 or num <= 0.0:
        return None
    return round(num / den, 4)


def _percentile(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    i = min(len(s) - 1, max(0, int(round(q / 100.0 * (len(s) - 1)))))
    return s[i]


def phase_complete(acc: PhaseAccumulator, profile_phase_s: dict | None, dt: float) -> dict[str, bool]:
    """Did the run go through each phase as long as the whole profile has it (layover counts as berth)?
    Without the profile's phase durations every phase counts as complete."""
    if profile_phase_s is None:
        return {ph: True for ph in PHASES}
    total = {ph: 0.0 for ph in PHASES}
    for label, s in profile_phase_s.items():
        ph = label if label in total else ("berth" if label == "layover" else "transit")
        total[ph] += s
    return {ph: acc.time[ph] >= total[ph] - 0.5 - 2.0 * dt for ph in PHASES}   # 0.5 s: phase edges vs steps


def build_summary(acc: PhaseAccumulator, *, profile: str, dt: float, damping: str, dynamics: str,
                  extra: dict | None = None, profile_phase_s: dict | None = None) -> dict:
    """The run summary. `profile_phase_s` (Profile.phase_durations()): the Table 34 comparison is made only
    for the phases the run went through completely; a partial phase is marked so, with no error.

    `crossings` (when the steps were fed with their crossing number, as the offline runner does): a list,
    one dict per crossing of the profile's `crossing` column in order, with the keys
      crossing            int, the crossing number (1..18 in the day, 1 in LP1-LP3)
      energy_kwh          {transit, manoeuvring, berth}: propulsive motor energy of both drives [kWh]
                          (the definition of `energy_kwh`; layover counts as berth)
      energy_kwh_total    their sum [kWh]
      phase_time_s        {transit, manoeuvring, berth}: time in each phase [s]
      soc_start, soc_end, soc_min   battery SOC at the first / last step of the crossing and its minimum
      shore_energy_kwh    energy delivered by the shore charger during the crossing's berth [kWh]
      battery_out_kwh     battery terminal energy, + delivered [kWh]
    (empty when the crossing was not fed, e.g. by the real-time plant node)."""
    kwh = {ph: sum(acc.motor_shaft[ph]) / J_PER_KWH for ph in PHASES}
    per_drive = {ph: [round(v / J_PER_KWH, 3) for v in acc.motor_shaft[ph]] for ph in PHASES}
    dc_kwh = {ph: round(sum(acc.drive_dc[ph]) / J_PER_KWH, 3) for ph in PHASES}
    complete = phase_complete(acc, profile_phase_s, dt)
    table34 = compare_table34(kwh, profile, complete)
    eff = efficiencies(acc)
    vb = acc.v_bus
    summary = {
        "profile": profile,
        "dt_s": dt,
        "damping": damping,
        "dynamics": dynamics,
        "energy_kwh": {ph: round(kwh[ph], 3) for ph in PHASES},
        "energy_kwh_per_drive": per_drive,
        "drive_dc_energy_kwh": dc_kwh,
        "energy_definition": "propulsive motor energy = integral of electromagnetic torque x motor speed, "
                             "both drives (Table 34 'total propulsive motor energy')",
        "table34": table34,
        "table34_calibration": None if table34 is None else
        "calibrated: the profiles' transit rpm and ramp-down were tuned (tools/make_profiles.py) so that transit "
        "and manoeuvring land on model_revised; berth is not tuned (docs/validation.md)",
        "phase_time_s": {ph: round(acc.time[ph], 2) for ph in PHASES},
        "phase_complete": complete,
        "soc": {"start": round(acc.soc_start, 5), "end": round(acc.soc_end, 5), "min": round(acc.soc_min, 5),
                "depth_of_discharge": round(acc.soc_start - acc.soc_min, 5)},
        "bus_voltage": {"min": round(acc.v_bus_min, 2), "max": round(acc.v_bus_max, 2),
                        "p0.5": round(_percentile(vb, 0.5), 2), "p99.5": round(_percentile(vb, 99.5), 2)},
        "converter_switches": acc.switches,
        "charge_energy_kwh": round(acc.charge_in / J_PER_KWH, 3),
        "charge_mode_transitions": acc.charge_modes,
        "charger_power_cap": None if acc.chg_cap_s <= 0.0 else {
            "time_s": round(acc.chg_cap_s, 2),
            "battery_charge_current_A": [round(acc.chg_cap_i[0]), round(acc.chg_cap_i[1])],
            "note": "the charger ran at its 2.76 MW rating (Table 29): above 552 V it caps the 5C = 5000 A "
                    "CC current at 2.76 MW / v_batt minus the load it carries"},
        "drive_overload_s": {ph: [round(v, 2) for v in acc.overload_s[ph]] for ph in PHASES},
        "drive_derated_s": {ph: [round(v, 2) for v in acc.derated_s[ph]] for ph in PHASES},
        "efficiency": eff,
        "crossings": [acc.crossings[c].as_dict() for c in sorted(acc.crossings)],
    }
    if extra:
        summary.update(extra)
    return summary


def compare_table34(kwh: dict, profile: str, complete: dict) -> dict | None:
    """The run's energy per phase next to each column of thesis Table 34 for its profile (None for a
    profile the table does not have): the relative error where the run went through the whole phase."""
    ref = reference_table34().get(profile.upper())
    if not ref:
        return None
    table34 = {}
    for col, vals in ref.items():
        table34[col] = {}
        for ph, v in zip(PHASES, vals):
            if v is None:
                continue
            err = (kwh[ph] - v) / v if v and complete[ph] else None
            table34[col][ph] = {"thesis_kwh": v, "model_kwh": round(kwh[ph], 3),
                                "rel_error": None if err is None else round(err, 4), "complete": complete[ph]}
    return table34


def efficiencies(acc: PhaseAccumulator) -> dict:
    """Component efficiencies per phase from the integrated energies (None where nothing flowed)."""
    eff = {}
    for ph in PHASES:
        shaft, dcin = sum(acc.motor_shaft[ph]), sum(acc.drive_dc[ph])
        eff[ph] = {
            "motors": _eff(shaft, dcin),
            # net boost: bus-side out / battery-side in; net buck: battery-side / bus-side magnitudes
            "converters": _eff(acc.conv_out[ph], acc.conv_in[ph]) if acc.conv_in[ph] > 0
            else _eff(-acc.conv_in[ph], -acc.conv_out[ph]),
            # charge: energy stored (OCV side) / energy put in at the terminals; discharge: the reverse
            "battery_charge": _eff(-acc.battery_chg[ph][1], -acc.battery_chg[ph][0]),
            "battery_discharge": _eff(acc.battery_dis[ph][0], acc.battery_dis[ph][1]),
            "dcac": 0.93 if acc.hotel_ac[ph] > 0 else None,      # thesis ch. 5.2.5: the islanding converter
        }
    return eff


def accumulate(acc: PhaseAccumulator, phase: str, dt: float, o, ocv0: float, crossing: int | None = None) -> None:
    """Feed one plant step's outputs to the per-phase energy accumulator (and to the per-crossing one when
    `crossing` is given)."""
    d0, d1 = o.drives
    acc.add(phase, dt, p_shaft=(d0.p_mech, d1.p_mech), p_dc=(d0.p_dc, d1.p_dc),
            p_batt=o.battery.p_terminal, p_ocv=(o.battery.energy_ocv_J - ocv0) / dt if dt > 0 else 0.0,
            p_conv_in=o.grid.p_batt_side, p_conv_out=o.grid.p_conv, p_hotel=o.hotel_ac_w,
            p_charge=o.charger.p_out, soc=o.battery.soc, v_bus=o.grid.v_bus, crossing=crossing)
    acc.add_limits(phase, dt, o.drives, o.charger, o.battery.current)
