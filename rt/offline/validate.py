"""`beips validate`: every model check against its thesis source, written up as `report.md` + figures.

    from rt.offline.validate import run_validation
    report = run_validation("runs/validate", quick=False)

The component checks live in rt.offline.checks (battery, drive, load sharing, hull, thruster, protection);
this module adds the closed-loop checks on the load profiles - energy balance, step-size independence,
the bumpless start, overload and charging, and the LP1-LP3 per-phase energies against both Table 34
columns (the thesis' revised-damping model and the experiment) with the thesis' own error beside ours -
and writes the report. `quick` runs the profiles at a 50 ms plant step (within 1 % of 10 ms) and a
shorter step-size excerpt, for CI; the full report runs them at 10 ms and adds the rapid-charge and
low-J variants.

Calibrated or validated: the load profiles' transit rpm and ramp-down were tuned so that the transit
and manoeuvring energies land on the thesis' revised-damping model (tools/make_profiles.py). Those rows
are calibration, whatever column they are compared with; the berth rows are not tuned here.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from plant import reference
from rt.offline.checks import Row, Section, battery, drive, hull, load_sharing, protection, thevenin_rise_rate, thruster

PHASES = ("transit", "manoeuvring", "berth")
# thesis Table 34 (kWh; transit, manoeuvring, berth), no vessel dynamics, and Table 32's error bars
# (plant/reference/thesis.toml)
T34_EXPERIMENT = {lp: c["experiment"] for lp, c in reference.table34().items()}
T34_REVISED = {lp: c["model_revised"] for lp, c in reference.table34().items()}
T34_REVISED_ERR = {lp: c["model_revised_rel_error"] for lp, c in reference.table34().items()}   # as printed
T32_BAR = reference.table32_bar()
CALIBRATED_PHASES = ("transit", "manoeuvring")     # tools/make_profiles.py tuned these to T34_REVISED


@dataclass
class Report:
    out_dir: Path
    quick: bool
    sections: list = field(default_factory=list)
    table34: list = field(default_factory=list)     # per (LP, phase) dicts for the dedicated table
    figures: list = field(default_factory=list)
    figure_error: str = ""
    wall_s: float = 0.0

    @property
    def rows(self) -> list[Row]:
        return [r for s in self.sections for r in s.rows]

    @property
    def failed(self) -> list[Row]:
        return [r for r in self.rows if r.ok is False]


def _lp_run(p, name, dt, **kw):
    """One profile offline with the observations the summary does not keep."""
    from rt.offline.runner import OfflineSim
    sim = OfflineSim(name, dt=dt, dynamics="prescribed", params=p, record_every_s=1.0, **kw)
    n = int(math.floor(sim.profile.duration / dt + 1e-9))
    v_max, n_min, n_start = 0.0, math.inf, sim.profile.sample(0.0).speed_ref_rpm
    for k in range(n):
        sim.step()
        o = sim.plant.out
        if o.battery.v_term > v_max:
            v_max = o.battery.v_term
        if k * dt < 3.0:
            n_min = min(n_min, o.ship.motor_speed_rpm[0] - n_start[0], o.ship.motor_speed_rpm[1] - n_start[1])
    s = sim.summary()
    s["v_batt_max"], s["start_speed_drop_rpm"] = v_max, -n_min
    return s


def _excerpt(name="LP1", segments=((0.0, 100.0), (1600.0, 1700.0))):
    """A short profile stitched from `name`: ramp-up into transit, then the start of the berth charge."""
    from plant.profiles import CONTINUOUS, DISCRETE, Profile, load_profile
    prof = load_profile(name)
    t, ph, cols = [], [], {k: [] for k in CONTINUOUS + DISCRETE}
    tn = 0.0
    for a, b in segments:
        x = a
        while x <= b + 1e-9:
            s = prof.sample(x)
            t.append(tn)
            ph.append(s.phase)
            vals = dict(zip(CONTINUOUS, (*s.speed_ref_rpm, *s.azimuth_ref_deg, s.ship_speed_m_s, s.surge_u_m_s,
                                         s.route_s_m, s.hotel_kw)))
            vals.update(zip(DISCRETE, (*map(int, s.clutch), int(s.berth), int(s.shore_connected), s.charge_request,
                                       s.crossing)))
            for k in cols:
                cols[k].append(float(vals[k]))
            x += 1.0
            tn += 1.0
    return Profile(f"{name}-excerpt", t, ph, cols)


def profiles(p, quick: bool) -> tuple[list[Section], list[dict]]:
    """The closed-loop checks on LP1-LP3: Table 34, the loop's physics, the step size, the variants."""
    dt = 0.05 if quick else 0.01
    runs = {lp: _lp_run(p, lp, dt) for lp in ("LP1", "LP2", "LP3")}
    t34, rows34 = _table34_rows(runs)
    loop = _loop_rows(p, runs, dt)
    _step_rows(p, loop, quick)
    if not quick:
        _variant_rows(p, loop, runs, dt)
    return [t34, loop], rows34


def _table34_rows(runs) -> tuple[Section, list[dict]]:
    t34 = Section("Table 34 (LP1-LP3)")
    rows34 = []
    for lp, s in runs.items():
        for i, ph in enumerate(PHASES):
            e, rev, exp = s["energy_kwh"][ph], T34_REVISED[lp][i], T34_EXPERIMENT[lp][i]
            er, ex, th = (e - rev) / rev, (e - exp) / exp, T34_REVISED_ERR[lp][i]
            cal = ph in CALIBRATED_PHASES
            status = "calibrated" if cal else "validated"
            rows34.append(dict(lp=lp, phase=ph, model=e, revised=rev, err_rev=er, experiment=exp, err_exp=ex,
                               thesis_err=th, bar=T32_BAR[i], status=status))
            t34.add(f"{lp} {ph}: propulsive motor energy vs the thesis' revised-damping model", f"{e:.2f} kWh",
                    f"{rev} kWh ({100 * er:+.1f} %)", "thesis Table 34 (model, revised damping, no vessel dynamics)",
                    status, None if cal else abs(er) <= T32_BAR[i],
                    "the profile was tuned to this column (tools/make_profiles.py)" if cal else
                    "not tuned: Table 31 berth time, idle 650 rpm, 28 kW damping floor (ch. 7.2.1), thruster map",
                    tol="" if cal else f"{100 * T32_BAR[i]:.0f} %: the thesis' own error bar (Table 32 / ch. 7.4.1)")
            t34.add(f"{lp} {ph}: ... vs the experiment", f"{e:.2f} kWh", f"{exp} kWh ({100 * ex:+.1f} %); thesis "
                    f"model {100 * th:.1f} %", "thesis Table 34 (experimental data, relative error); Table 32 bars",
                    status, None if cal else abs(ex) <= T32_BAR[i],
                    "tuned to the thesis model: the error vs the experiment is the thesis model's own" if cal else
                    "the 28 kW floor was identified by the thesis from the same berth data (ch. 7.2.1)",
                    tol="" if cal else f"{100 * T32_BAR[i]:.0f} %: the thesis' own error bar (Table 32 / ch. 7.4.1)")
    return t34, rows34


def _loop_rows(p, runs, dt) -> Section:
    loop = Section("closed loop (profiles)")
    for lp, s in runs.items():
        loop.add(f"{lp}: energy balance of the whole plant (sources - sinks) / throughput",
                 f"{s['energy_balance_rel_error']:.1e}", "0 (< 1e-4)", "physics: energy conservation, plant bookkeeping",
                 "identity", abs(s["energy_balance_rel_error"]) < 1e-4,
                 "O(dt): the battery node couples converters, charger and battery through the previous step's "
                 "voltage (plant/klitsa.py); ~1e-6 at 10 ms",
                 tol="1e-4: the O(dt) coupling error at 50 ms (~1e-5) with a margin of ten")
    s1 = runs["LP1"]
    loop.add("LP1 start (push-back at idle): largest speed drop in the first 3 s", f"{s1['start_speed_drop_rpm']:.1f} rpm",
             "< 5 rpm (before the flying start: 650 -> 559 rpm in 0.1 s)", "thesis ch. 6.2 (idle 650 rpm); "
             "controllers/drive.py flying start from the measured torque", "plausibility", s1["start_speed_drop_rpm"] < 5.0,
             tol="plausibility: 5 rpm (under 1 % of idle) is a judgement; without the flying start it drops 91 rpm")
    v_bound = 630.0 + dt * thevenin_rise_rate(p, 5000.0)
    for lp, s in runs.items():
        ov, dr = s["drive_overload_s"], s["drive_derated_s"]
        loop.add(f"{lp}: time in the drive overload region (current > I_cont) per phase, drives 1/2",
                 "  ".join(f"{ph} {ov[ph][0]:.1f}/{ov[ph][1]:.1f} s" for ph in PHASES),
                 f"<= {p.drive.t_peak:g} s per episode; derated 0 s", "[drive] I_cont, t_peak (Table 27 resolution)",
                 "identity", all(v == 0.0 for ph in PHASES for v in dr[ph]),
                 "short-term overload as ch. 7 permits; the summary reports it (drive_overload_s)",
                 tol="exact: no time derated")
        ends = "; ".join(f"{e['from']} -> {e['end']} at {e['charge_current_A']:.0f} A" for e in s["charge_ends"]) or "-"
        cap = s["charger_power_cap"]
        loop.add(f"{lp}: berth charge (full CC/CV, as ch. 7.2.2 ran the LP scenarios)",
                 f"SOC end {s['soc']['end']:.3f}, {s['charge_energy_kwh']:.1f} kWh; {ends}",
                 "5C until 630 V, then CV taper until 0.5 A or the end of the berth", "thesis ch. 5.2.4, ch. 7.2.2 / Fig. 114",
                 "validated", bool(s["charge_ends"]) and s["soc"]["end"] > s["soc"]["min"],
                 "charger power cap bound " + (f"{cap['time_s']:.0f} s at {cap['battery_charge_current_A'][0]}.."
                                               f"{cap['battery_charge_current_A'][1]} A" if cap else "never"),
                 tol="qualitative: the charge ran and ended (no number to compare)")
        loop.add(f"{lp}: highest battery voltage / protection trips / SOC clamps",
                 f"{s['v_batt_max']:.4f} V / {sum(s['protection']['trips'].values())} / "
                 f"{s['protection']['battery_soc_clamps']}", f"<= {v_bound:.3f} V (630 V + one step's rise) / 0 / 0",
                 "thesis Table 19/29 (630 V); plant/charger.py output voltage limit", "identity",
                 s["v_batt_max"] <= v_bound and sum(s["protection"]["trips"].values()) == 0
                 and s["protection"]["battery_soc_clamps"] == 0,
                 tol="derived: 630 V plus the Thevenin rise within one plant step (thevenin_rise_rate); 0 and 0")
    return loop


def _step_rows(p, loop: Section, quick: bool) -> None:
    exc = _excerpt()
    dts = (0.01, 0.002) if quick else (0.01, 0.001)
    ss = []
    for d in dts:
        from rt.offline.runner import OfflineSim
        sim = OfflineSim(exc, dt=d, dynamics="prescribed", params=p, record_every_s=1.0)
        ss.append(sim.run(progress=False).summary)
    worst = max(abs(ss[0]["energy_kwh"][ph] / ss[1]["energy_kwh"][ph] - 1.0) for ph in ("transit", "berth"))
    loop.add(f"step size: 200 s LP1 excerpt (ramp-up, berth charge) at {dts[0] * 1e3:g} ms vs {dts[1] * 1e3:g} ms",
             f"max per-phase energy difference {100 * worst:.3f} %", "< 1 %", "numerics: step-size independence",
             "identity", worst < 0.01,
             tol="1 %: a numerical criterion well under the thesis' 7-20 % model errors (Table 32)")


def _variant_rows(p, loop: Section, runs, dt) -> None:
    s1 = runs["LP1"]
    alt = {}
    for lp in ("LP1", "LP2", "LP3"):
        alt[lp] = _lp_run(p.replace(**{"thruster.low_j_source": "table5"}), lp, dt)
        b0, b5 = runs[lp]["energy_kwh"]["berth"], alt[lp]["energy_kwh"]["berth"]
        i = PHASES.index("berth")
        loop.add(f"{lp} berth energy with low_j_source = table5 (Table 5 CFD at low J)",
                 f"{b5:.2f} kWh ({100 * (b5 / b0 - 1):+.1f} % vs polynomial)",
                 f"revised {T34_REVISED[lp][i]} / experiment {T34_EXPERIMENT[lp][i]} kWh", "thesis Table 34; Table 5",
                 "choice", None, "the low-J source moves the berth energy through the bollard KQ")
    r = _lp_run(p, "LP1", dt, charge="rapid")
    loop.add("LP1 with a rapid charge instead (CC until 630 V, then open)",
             f"SOC end {r['soc']['end']:.3f}, {r['charge_energy_kwh']:.1f} kWh",
             f"full CC/CV: SOC end {s1['soc']['end']:.3f}, {s1['charge_energy_kwh']:.1f} kWh",
             "thesis ch. 5.2.4 (rapid mode)", "choice", None, "beips sim --charge rapid")


def run_validation(out_dir, quick: bool = False, params=None) -> Report:
    from plant.params import load
    p = params or load("klitsa")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rep = Report(out, quick)
    rep.sections = [battery(p), drive(p), load_sharing(p), hull(p), thruster(p), protection(p)]
    secs, rep.table34 = profiles(p, quick)
    rep.sections += secs
    from rt.offline.validate_report import figures, write_markdown
    try:
        rep.figures = figures(rep)
    except ImportError as exc:                       # matplotlib (the [plot] extra) missing
        rep.figure_error = str(exc)
    rep.wall_s = time.perf_counter() - t0
    write_markdown(rep)
    return rep
