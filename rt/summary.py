"""Run summaries shared by the offline runner (`beips sim`) and the bench launcher (`beips run`):
energy per phase per drive next to the thesis' Table 34, SOC, bus voltage band, converter switches,
charge energy and component efficiencies per phase (thesis ch. 7.2.2).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

PHASES = ("transit", "manoeuvring", "berth")

# Thesis Table 34 (p. ~6169 of the text): total propulsive motor energy [kWh], both drives together,
# as (transit, manoeuvring, berth). "model_revised" is the thesis model with revised damping and no
# vessel dynamics; "model_linear" with linear damping; "experiment" the measured data.
TABLE34 = {
    "LP1": {"experiment": (72.5, 7.1, 20.6), "model_linear": (71.8, 4.8, 8.3), "model_revised": (78.1, 6.6, 19.4),
            "model_revised_vessel_dyn": (78.3, 6.7, None)},
    "LP2": {"experiment": (108.4, 4.6, 15.6), "model_linear": (100.5, 2.6, 6.2), "model_revised": (100.8, 3.9, 14.5),
            "model_revised_vessel_dyn": (101.5, 3.9, None)},
    "LP3": {"experiment": (100.8, 10.1, 5.1), "model_linear": (93.5, 8.1, 2.4), "model_revised": (93.9, 10.6, 5.5),
            "model_revised_vessel_dyn": (92.5, 10.5, None)},
}

J_PER_KWH = 3.6e6


@dataclass
class PhaseAccumulator:
    """Integrates energies per phase [J] for one run. Fed once per plant step."""
    motor_shaft: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})
    drive_dc: dict = field(default_factory=lambda: {p: [0.0, 0.0] for p in PHASES})
    battery_out: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
    battery_ocv: dict = field(default_factory=lambda: {p: 0.0 for p in PHASES})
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

    def add(self, phase: str, dt: float, *, p_shaft, p_dc, p_batt, p_ocv, p_conv_in, p_conv_out, p_hotel,
            p_charge, soc, v_bus):
        ph = phase if phase in self.time else ("berth" if phase == "layover" else "transit")
        ms, dc = self.motor_shaft[ph], self.drive_dc[ph]
        ms[0] += p_shaft[0] * dt
        ms[1] += p_shaft[1] * dt
        dc[0] += p_dc[0] * dt
        dc[1] += p_dc[1] * dt
        self.battery_out[ph] += p_batt * dt
        self.battery_ocv[ph] += p_ocv * dt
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


def build_summary(acc: PhaseAccumulator, *, profile: str, dt: float, damping: str, dynamics: str,
                  extra: dict | None = None) -> dict:
    kwh = {ph: sum(acc.motor_shaft[ph]) / J_PER_KWH for ph in PHASES}
    per_drive = {ph: [round(v / J_PER_KWH, 3) for v in acc.motor_shaft[ph]] for ph in PHASES}
    dc_kwh = {ph: round(sum(acc.drive_dc[ph]) / J_PER_KWH, 3) for ph in PHASES}
    ref = TABLE34.get(profile.upper())
    table34 = None
    if ref:
        table34 = {}
        for col, vals in ref.items():
            table34[col] = {}
            for ph, v in zip(PHASES, vals):
                if v is None:
                    continue
                err = (kwh[ph] - v) / v if v else None
                table34[col][ph] = {"thesis_kwh": v, "model_kwh": round(kwh[ph], 3),
                                    "rel_error": None if err is None else round(err, 4)}
    eff = {}
    for ph in PHASES:
        shaft, dcin = sum(acc.motor_shaft[ph]), sum(acc.drive_dc[ph])
        eff[ph] = {
            "motors": _eff(shaft, dcin),
            # net boost: bus-side out / battery-side in; net buck: battery-side / bus-side magnitudes
            "converters": _eff(acc.conv_out[ph], acc.conv_in[ph]) if acc.conv_in[ph] > 0
            else _eff(-acc.conv_in[ph], -acc.conv_out[ph]),
            "battery": _eff(acc.battery_out[ph], acc.battery_ocv[ph]) if acc.battery_ocv[ph] > 0
            else _eff(-acc.battery_ocv[ph], -acc.battery_out[ph]),
            "dcac": 0.93 if acc.hotel_ac[ph] > 0 else None,
        }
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
        "phase_time_s": {ph: round(acc.time[ph], 2) for ph in PHASES},
        "soc": {"start": round(acc.soc_start, 5), "end": round(acc.soc_end, 5), "min": round(acc.soc_min, 5),
                "depth_of_discharge": round(acc.soc_start - acc.soc_min, 5)},
        "bus_voltage": {"min": round(acc.v_bus_min, 2), "max": round(acc.v_bus_max, 2),
                        "p0.5": round(_percentile(vb, 0.5), 2), "p99.5": round(_percentile(vb, 99.5), 2)},
        "converter_switches": acc.switches,
        "charge_energy_kwh": round(acc.charge_in / J_PER_KWH, 3),
        "charge_mode_transitions": acc.charge_modes,
        "efficiency": eff,
    }
    if extra:
        summary.update(extra)
    return summary


def format_summary(s: dict) -> str:
    lines = [f"profile {s['profile']}  dt {s['dt_s']*1000:g} ms  damping {s['damping']}  dynamics {s['dynamics']}"]
    lines.append("")
    lines.append("propulsive motor energy, both drives [kWh]")
    hdr = f"  {'phase':<12}{'model':>9}"
    t34 = s.get("table34") or {}
    cols = [c for c in ("model_revised", "model_linear", "experiment") if c in t34]
    for c in cols:
        hdr += f"{c:>16}{'err':>8}"
    lines.append(hdr)
    for ph in PHASES:
        row = f"  {ph:<12}{s['energy_kwh'][ph]:>9.2f}"
        for c in cols:
            d = t34[c].get(ph)
            if d:
                row += f"{d['thesis_kwh']:>16.1f}{100*d['rel_error']:>7.1f}%"
            else:
                row += f"{'-':>16}{'':>8}"
        lines.append(row)
    soc = s["soc"]
    lines.append("")
    lines.append(f"SOC start {soc['start']:.3f}  end {soc['end']:.3f}  min {soc['min']:.3f}  "
                 f"DoD {soc['depth_of_discharge']:.3f}")
    bv = s["bus_voltage"]
    lines.append(f"DC bus {bv['min']:.1f} .. {bv['max']:.1f} V (p0.5 {bv['p0.5']:.1f}, p99.5 {bv['p99.5']:.1f})")
    lines.append(f"converter switches {s['converter_switches']}   charge energy {s['charge_energy_kwh']:.2f} kWh")
    if s.get("charge_mode_transitions"):
        lines.append("charge modes: " + ", ".join(f"{m}@{t:.0f}s" for t, m in s["charge_mode_transitions"]))
    lines.append("efficiency per phase (motors / converters / battery / DC-AC):")
    for ph in PHASES:
        e = s["efficiency"][ph]
        lines.append("  " + f"{ph:<12}" + "  ".join("-" if e[k] is None else f"{e[k]:.3f}"
                                                    for k in ("motors", "converters", "battery", "dcac")))
    for key in ("faults", "timing"):
        if key in s:
            lines.append(f"{key}: {json.dumps(s[key])}")
    return "\n".join(lines)


def write_summary(s: dict, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    path.write_text(json.dumps(s, indent=2) + "\n")
    return path
