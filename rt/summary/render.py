"""Run summaries on the terminal and on disk, shared by the offline runner (`beips sim`) and the bench
launcher (`beips run`); the summary itself is built by rt.summary.accounting.
"""
from __future__ import annotations

import json
from pathlib import Path

from rt.summary.accounting import PHASES


def format_summary(s: dict) -> str:
    """The summary as the terminal shows it: the energies next to Table 34, the battery, bus and drives,
    the efficiencies, the faults and the timing."""
    lines = [f"profile {s['profile']}  dt {s['dt_s']*1000:g} ms  damping {s['damping']}  dynamics {s['dynamics']}"]
    lines += format_energies(s) + format_run(s) + format_efficiency(s)
    if "faults" in s:
        lines += [""] + format_faults(s["faults"])
    if "timing" in s:
        lines += [""] + format_timing(s["timing"])
    return "\n".join(lines)


def format_energies(s: dict) -> list[str]:
    """Propulsive energy per phase, next to the columns of Table 34 (their relative errors)."""
    lines = ["", "propulsive motor energy, both drives [kWh]"]
    hdr = f"  {'phase':<12}{'model':>9}"
    t34 = s.get("table34") or {}
    cols = [c for c in ("model_revised", "model_linear", "experiment") if c in t34]
    for c in cols:
        hdr += f"{c:>16}{'err':>8}"
    lines.append(hdr)
    if t34:
        lines.append("  (transit and manoeuvring: the load profiles were tuned to model_revised - calibration; "
                     "berth: not tuned; docs/validation.md)")
    complete = s.get("phase_complete") or {}
    for ph in PHASES:
        row = f"  {ph:<12}{s['energy_kwh'][ph]:>9.2f}"
        for c in cols:
            d = t34[c].get(ph)
            if d and d.get("rel_error") is not None:
                row += f"{d['thesis_kwh']:>16.1f}{100*d['rel_error']:>7.1f}%"
            elif d:
                row += f"{d['thesis_kwh']:>16.1f}{'partial' if s['phase_time_s'][ph] > 0 else '-':>8}"
            else:
                row += f"{'-':>16}{'':>8}"
        if not complete.get(ph, True):
            row += "   (run ended before this phase did)" if s["phase_time_s"][ph] > 0 else "   (not reached)"
        lines.append(row)
    return lines


def format_run(s: dict) -> list[str]:
    """The battery, the DC bus, the converters, the charges, the drives' limits and the protections."""
    lines = [""]
    soc = s["soc"]
    lines.append(f"SOC [%] start {100 * soc['start']:.1f}  end {100 * soc['end']:.1f}  min {100 * soc['min']:.1f}  "
                 f"depth of discharge {100 * soc['depth_of_discharge']:.1f}")
    bv = s["bus_voltage"]
    lines.append(f"DC bus {bv['min']:.1f} .. {bv['max']:.1f} V (p0.5 {bv['p0.5']:.1f}, p99.5 {bv['p99.5']:.1f})")
    lines.append(f"converter switches {s['converter_switches']}   charge energy {s['charge_energy_kwh']:.2f} kWh")
    if s.get("charge_mode_transitions"):
        lines.append("charge modes: " + ", ".join(f"{m}@{t:.0f}s" for t, m in s["charge_mode_transitions"]))
    for e in s.get("charge_ends") or ():
        lines.append(f"charge ended at {e['t_s']:.0f} s in {e['from']}: {e['end']} "
                     f"({e['charge_current_A']:.0f} A, SOC {e['soc']:.4f})")
    cap = s.get("charger_power_cap")
    if cap:
        lo, hi = cap["battery_charge_current_A"]
        lines.append(f"charger power cap bound for {cap['time_s']:.0f} s: battery charge current {lo}..{hi} A "
                     "(2.76 MW rating, Table 29; 5C = 5000 A only below 552 V)")
    ov = s.get("drive_overload_s")
    if ov and any(v > 0 for ph in PHASES for v in ov[ph]):
        lines.append("drive overload (current above I_cont, short-term budget): " + "  ".join(
            f"{ph} {ov[ph][0]:.1f} / {ov[ph][1]:.1f} s" for ph in PHASES))
    der = s.get("drive_derated_s")
    if der and any(v > 0 for ph in PHASES for v in der[ph]):
        lines.append("drive DERATED to I_cont (overload budget used up): " + "  ".join(
            f"{ph} {der[ph][0]:.1f} / {der[ph][1]:.1f} s" for ph in PHASES))
    prot = s.get("protection")
    if prot and (sum(prot["trips"].values()) or prot.get("battery_soc_clamps")):
        lines.append(f"protection trips {prot['trips']}, battery SOC clamps {prot.get('battery_soc_clamps', 0)}")
    return lines


def format_efficiency(s: dict) -> list[str]:
    lines = ["", "efficiency per phase     motors  converters  battery charge  battery discharge   DC-AC"]
    for ph in PHASES:
        e = s["efficiency"][ph]
        cells = ["-" if e.get(k) is None else f"{e[k]:.3f}" for k in EFFICIENCIES]
        lines.append(f"  {ph:<20}" + "".join(f"{c:>{w}}" for c, w in zip(cells, (8, 12, 16, 19, 8))))
    return lines


EFFICIENCIES = ("motors", "converters", "battery_charge", "battery_discharge", "dcac")


def _nonzero(d: dict) -> dict:
    return {k: v for k, v in d.items() if v}


def format_faults(f: dict) -> list[str]:
    """The faults section as lines: what went wrong, counted; `summary.json` has every field."""
    counts = {k: v for k, v in f.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    bad = _nonzero(counts)
    out = ["faults: none counted" if not bad else "faults:"]
    out += [f"  {k.replace('_', ' '):<28}{v:>8}" for k, v in bad.items()]
    ls = f.get("lockstep") or {}
    if ls:
        out.append(f"  lockstep: {ls.get('steps', 0)} steps, {ls.get('acks', 0)} acknowledges"
                   + "".join(f", {k} {v}" for k, v in _nonzero(ls).items() if k not in ("steps", "acks")))
    prot = f.get("protection") or {}
    trips = _nonzero(prot.get("trips") or {})
    if trips:
        out.append("  protection trips: " + ", ".join(f"{k} {v}" for k, v in trips.items()))
    if f.get("controller_fault_acks"):
        out.append("  acknowledges with Fault set: " + ", ".join(f"{k} {v}" for k, v in
                                                               f["controller_fault_acks"].items()))
    inj = (f.get("injection") or {}).get("injected") or []
    if inj:
        out.append(f"  faults injected: {len(inj)}")
    if f.get("external_starved"):
        out.append(f"  note: {f['external_starved']}")
    for line in (f.get("log") or [])[-5:]:
        out.append(f"  | {line}")
    return out


def format_timing(t: dict) -> list[str]:
    """The timing section as lines."""
    out = [f"timing: {t.get('mode', '?')}, {t.get('steps', 0)} steps of {1000 * t.get('dt_s', 0):g} ms, "
           f"step execution last {t.get('exec_last_us', 0):.0f} us, max {t.get('exec_max_us', 0):.0f} us, "
           f"overruns {t.get('overruns', 0)}"]
    loop = t.get("loop")
    if loop:
        out.append("  loop: " + ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                                          for k, v in loop.items() if isinstance(v, (int, float))
                                          and not isinstance(v, bool))[:400])
    if t.get("sched"):
        out.append(f"  scheduling: {t['sched']}")
    nodes = t.get("nodes")
    if nodes:
        from rt.timing.meter import table
        out.append("  where each node's time goes (share of its wall time; CPU s per simulated minute, all threads):")
        out += table(nodes)
    return out


def write_summary(s: dict, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    path.write_text(json.dumps(s, indent=2) + "\n")
    return path
