"""Generate the load profiles LP1, LP2, LP3 and the 18-crossing day (plant/profiles/*.csv).

    .venv/bin/python tools/make_profiles.py            # write the CSVs + recipe.json, print the calibration
    .venv/bin/python tools/make_profiles.py --check    # only re-compute the calibration table from the files

The thesis' drive cycles are figures only (ch. 6.2, Figs. 94-100; ch. 7, Figs. 111-113). This recipe follows
the facts in the text:
  * each crossing starts at push-back (thrusters rotate from the berth configuration to the transit
    azimuth at idle, the ship is released from the dock), ramp-up, steady transit, ramp-down, dynamic
    braking with the fore thruster turned 180 deg, thrust pulses near the berth, then in-berth at idle
    (650 rpm motor = engine idle, clutch engaged) with the fore thruster powering into the dock and the
    aft thruster turned 90 deg to hold against the structure (ch. 6.2, Fig. 98);
  * LP1, LP2 run Mill Bay -> Brentwood Bay (+x, thrusters 180 deg), LP3 the reverse (-x, 0 deg) (ch. 6.3);
  * in-berth durations from Table 31 (894, 647, 246 s);
  * LP1 transit near 7.5 kn, LP2 the fastest (ch. 6.2), LP3 in between (ch. 7.2.1 'higher output than LP1');
  * hotel load: base plus short equipment peaks, mean 11.6 kW (ch. 6.2), peaks below 25 kW (50 % of the
    genset, ch. 6.2).
The motor speed references come from a simple driver simulated here on the 1-DOF plant (plant.ship.Ship with
an ideal speed-tracking drive): constant transit rpm, then braking/alignment pulses chosen by a rule on the
approach-speed plan v(s) = min(sqrt(v_touch^2 + 2 a s), v_touch + s / t_final) until the ship touches the berth. The ship speed column is
the resulting 1-DOF speed, so prescribed-speed and vessel-dynamics runs see the same crossing.

CALIBRATION, NOT VALIDATION: the route length, the transit rpm of each profile and the ramp-down distance /
pulse levels were chosen so that the propulsive motor energy per phase (motor shaft power integral with an
ideal speed-tracking drive, prescribed ship speed, revised damping) lands near the thesis' own model results
(Table 34, revised damping, no vessel dynamics). Agreement with Table 34 therefore says nothing about the
model's validity; the thesis' experimental column is the only measurement and is not reproduced here.

Day (Table 1 / Table 17): 18 crossings starting and ending at Brentwood Bay; odd crossings Brentwood -> Mill Bay
with the LP3 recipe, even crossings the LP1 recipe; 10-minute berths with a rapid charge request; the 1.15 h
mid-day layover at Brentwood Bay after crossing 8 (propellers stopped, clutches open, full charge request);
a final 10-minute berth after crossing 18 with a full (overnight) charge request.
"""
from __future__ import annotations

import argparse
import json
import math
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from plant import reference                                     # noqa: E402
from plant.params import load                                  # noqa: E402
from plant.profiles import COLUMNS, PROFILE_DIR, load_profile  # noqa: E402
from plant.ship import Ship, ShipIn                            # noqa: E402

RPM = 60.0 / (2.0 * math.pi)
KN = 0.5144

# ---- recipe ------------------------------------------------------------------------------------------
COMMON = dict(
    t_rotate=12.0,        # s, push-back: thrusters rotate to the transit azimuth (15 deg/s slew)
    t_release=12.0,       # s, berth restraint released once the thrust points away from the dock
    t_rampup_start=15.0,  # s
    t_rampup=60.0,        # s, idle -> transit rpm
    t_rampdown=40.0,      # s, transit rpm -> idle
    v_touch=0.25,         # m/s, approach speed at contact
    t_final=80.0,         # s, final approach plan v = v_touch + s_rem / t_final (whichever plan is lower)
    dv_brake=0.10,        # m/s above plan -> braking pulse on the fore thruster
    dv_full=0.15,         # m/s above plan for a full-height braking pulse
    dv_push=0.15,         # m/s below plan -> forward pulse on the aft thruster ...
    v_push_max=0.8,       # m/s ... only when creeping toward the berth (alignment pulses)
    t_pulse_ramp=3.0,     # s
    t_pulse_gap=4.0,      # s, minimum idle time between pulses of one thruster
    shore_delay=30.0,     # s after contact before the shore connection is made
    shore_release=20.0,   # s before push-back the connection is broken
)
RECIPES = {
    # direction +1: Mill Bay -> Brentwood Bay (+x, thrusters 180 deg); -1 the reverse (0 deg).
    # n_transit_rpm and s_rampdown calibrated (see module doc); the braking/pulse levels shape the approach.
    # charge: the berth charge request (the profile's charge_request column, Helm_ShoreCmd.ChargeModeReq):
    # 1 = rapid (CC at 5C until 630 V, then the contactors open: ch. 5.2.4), 2 = full (CC at 5C, then CV at
    # 630 V until the current falls below 0.5 A or the shore connection ends). The LP crossings use 2, as
    # the thesis ran them (ch. 7.2.2, Fig. 114: 5C until the maximum voltage, 'the charge then exponentially
    # tapers'); the day's 10-minute berths use rapid charges (ch. 5.2.4), its layover and last berth full ones.
    "LP1": dict(direction=+1, n_transit_rpm=1359.0, s_rampdown=418.0, a_plan=0.015, n_brake_rpm=1400.0,
                t_brake=8.0, n_push_rpm=850.0, t_push=8.0, t_berth=894.0, charge=2, seed=1),
    "LP2": dict(direction=+1, n_transit_rpm=1619.0, s_rampdown=320.0, a_plan=0.040, n_brake_rpm=1650.0,
                t_brake=10.0, n_push_rpm=850.0, t_push=6.0, t_rampdown=30.0, t_berth=647.0, charge=2, seed=2),
    "LP3": dict(direction=-1, n_transit_rpm=1608.0, s_rampdown=631.0, a_plan=0.012, n_brake_rpm=1400.0,
                t_brake=10.0, n_push_rpm=1000.0, t_push=10.0, t_berth=246.0, charge=2, seed=3),
}
HOTEL = dict(mean_kw=11.6, base_jitter_kw=0.8, t_level=300.0, peak_every=(150.0, 420.0),
             peak_kw=(5.0, 13.0), peak_len=(15.0, 60.0), peak_ramp=2.0, max_kw=25.0)
DAY = dict(n_crossings=18, t_berth=600.0, layover_after=8, t_layover=1.15 * 3600.0, t_final_berth=600.0)
# thesis Table 34 (kWh, transit / manoeuvring / berth) and Table 31 (berth times): plant/reference/thesis.toml
TABLE34 = {col: {lp: c[col] for lp, c in reference.table34().items()}
           for col in ("experiment", "model_linear", "model_revised")}
TABLE31_BERTH_S = reference.table31_berth_s()


class IdealSpeedDrive:
    """Stiff PI speed controller on motor torque (stands in for the PMSM drive + its speed loop)."""

    def __init__(self, kp: float = 60.0, ki: float = 600.0):
        self.kp, self.ki = kp, ki
        self.i = [0.0, 0.0]

    def reset(self, torques=(0.0, 0.0)):
        self.i = list(torques)

    def torque(self, dt, ref_rad_s, meas_rad_s):
        out = []
        for k in (0, 1):
            e = ref_rad_s[k] - meas_rad_s[k]
            self.i[k] += self.ki * e * dt
            out.append(self.kp * e + self.i[k])
        return out


def _ramp(t, t0, t1, a, b):
    if t <= t0:
        return a
    if t >= t1:
        return b
    return a + (b - a) * (t - t0) / (t1 - t0)


class _Pulse:
    """One trapezoidal rpm pulse: ramp up, hold, ramp down (all inside `len`)."""

    def __init__(self):
        self.t0 = -1e9
        self.len = 0.0
        self.level = 0.0

    def active(self, t):
        return self.t0 <= t < self.t0 + self.len

    def start(self, t, length, level):
        self.t0, self.len, self.level = t, length, level

    def rpm(self, t, idle, ramp):
        if not self.active(t):
            return idle
        x = min((t - self.t0) / ramp, (self.t0 + self.len - t) / ramp, 1.0)
        return idle + (self.level - idle) * x


def simulate_crossing(p, rc: dict, dt: float = 0.05, t_out: float = 1.0):
    """Simulate push-back -> contact with the 1-DOF plant; returns 1-s rows (dicts) and the contact time."""
    c = COMMON
    d = rc["direction"]
    idle = float(p.drivetrain.idle_motor_rpm)
    L = float(p.hull.route_length)
    a_tr = 180.0 if d > 0 else 0.0
    fore = 0 if d > 0 else 1                  # thruster 1 sits at the +x end
    aft = 1 - fore
    # berth configuration left by the previous (opposite) arrival: dock-end thruster (= new aft) at the
    # previous transit azimuth powering into the dock, the other (= new fore) turned 90 deg
    az0 = [0.0, 0.0]
    az0[aft] = a_tr - 180.0
    az0[fore] = a_tr - 90.0
    ship = Ship(p, dynamics="1dof", damping="revised")
    ship.reset(motor_speed_rpm=(idle, idle), azimuth_deg=az0)
    drive = IdealSpeedDrive()
    drive.reset([ship.drives[k].damping_torque(idle / RPM)[0] + 0.0 for k in (0, 1)])
    pulses = [_Pulse(), _Pulse()]
    rows = []
    t = 0.0
    s = 0.0                                    # distance travelled from the departure berth
    mode = "transit"
    t_rd = None                                # ramp-down start
    t_next_out = 0.0
    inp = ShipIn()
    n_tr = rc["n_transit_rpm"]
    energy: dict[str, float] = {}
    while True:
        # ---- the driver --------------------------------------------------------------------------
        u = ship.hull.u * d
        az = list(az0)
        for k in (0, 1):
            az[k] = _ramp(t, 0.0, c["t_rotate"], az0[k], a_tr)
        ref = [idle, idle]
        if mode == "transit":
            n = _ramp(t, c["t_rampup_start"], c["t_rampup_start"] + c["t_rampup"], idle, n_tr)
            ref = [n, n]
            if t > c["t_rampup_start"] + c["t_rampup"] and L - s <= rc["s_rampdown"]:
                mode, t_rd = "manoeuvring", t
        if mode == "manoeuvring":
            tm = t - t_rd
            t_rdn = rc.get("t_rampdown", c["t_rampdown"])
            n = _ramp(tm, 0.0, t_rdn, n_tr, idle)
            ref = [n, n]
            # fore thruster turned 180 deg (into the flow) once at idle
            az[fore] = _ramp(tm, t_rdn, t_rdn + c["t_rotate"], a_tr, a_tr + 180.0)
            if tm > t_rdn + c["t_rotate"]:
                s_rem = max(L - s, 0.0)
                v_plan = min(math.sqrt(c["v_touch"] ** 2 + 2.0 * rc["a_plan"] * s_rem),
                             c["v_touch"] + s_rem / c["t_final"])
                pf, pa = pulses[fore], pulses[aft]
                gap_ok_f = t > pf.t0 + pf.len + c["t_pulse_gap"]
                gap_ok_a = t > pa.t0 + pa.len + c["t_pulse_gap"]
                if u > v_plan + c["dv_brake"] and gap_ok_f and not pa.active(t):
                    x = min(1.0, (u - v_plan) / c["dv_full"])     # pulse height grows with the excess
                    pf.start(t, rc["t_brake"], idle + x * (rc["n_brake_rpm"] - idle))
                elif (u < v_plan - c["dv_push"] and u < c["v_push_max"] and gap_ok_a
                      and not pf.active(t)):
                    pa.start(t, rc["t_push"], rc["n_push_rpm"])
                ref[fore] = pf.rpm(t, idle, c["t_pulse_ramp"])
                ref[aft] = pa.rpm(t, idle, c["t_pulse_ramp"])
            if s >= L:
                break
            if tm > 1800.0:
                raise RuntimeError(f"approach did not reach the berth (s_rem {L - s:.1f} m, u {u:.2f})")
        berth = t < c["t_release"]
        # ---- output row at 1 s -----------------------------------------------------------------
        if t >= t_next_out - 1e-9:
            rows.append(dict(t_s=round(t, 3), phase=mode, speed_ref_rpm_1=ref[0], speed_ref_rpm_2=ref[1],
                             azimuth_ref_deg_1=az[0], azimuth_ref_deg_2=az[1], clutch_1=1, clutch_2=1,
                             ship_speed_m_s=abs(ship.hull.u), surge_u_m_s=ship.hull.u,
                             route_s_m=s if d > 0 else L - s, berth_restraint=1 if berth else 0))
            t_next_out += t_out
        # ---- plant step ------------------------------------------------------------------------
        w = [ship.drives[k].omega_m for k in (0, 1)]
        tq = drive.torque(dt, [ref[0] / RPM, ref[1] / RPM], w)
        inp.motor_torque = (tq[0], tq[1])
        inp.azimuth_ref_deg = (az[0] % 360.0, az[1] % 360.0)
        inp.berth = berth
        o = ship.step(dt, inp)
        energy[mode] = energy.get(mode, 0.0) + (o.p_motor[0] + o.p_motor[1]) * dt / 3.6e6
        s += ship.hull.u * d * dt
        t += dt
    simulate_crossing.energy = energy
    return rows, t, ship, az


def berth_rows(t0, t_len, direction, az_end, charge, idle, L, crossing, stop=False):
    """In-berth segment after an arrival in `direction` (ship at rest, restrained)."""
    c = COMMON
    a_tr = 180.0 if direction > 0 else 0.0
    fore = 0 if direction > 0 else 1
    aft = 1 - fore
    rows = []
    n = int(round(t_len))
    s = L if direction > 0 else 0.0
    for i in range(n):
        tt = float(i)
        az = [0.0, 0.0]
        # fore (dock end) back to the transit azimuth, powering into the dock; aft turned 90 deg to hold
        az[fore] = _ramp(tt, 0.0, c["t_rotate"], az_end[fore], az_end[fore] + 180.0)
        az[aft] = _ramp(tt, 0.0, c["t_rotate"] / 2.0, az_end[aft], az_end[aft] + 90.0)
        shore = c["shore_delay"] <= tt < t_len - c["shore_release"]
        rpm = 0.0 if stop else idle
        rows.append(dict(t_s=t0 + tt, phase="layover" if stop else "berth", speed_ref_rpm_1=rpm,
                         speed_ref_rpm_2=rpm, azimuth_ref_deg_1=az[0], azimuth_ref_deg_2=az[1],
                         clutch_1=0 if stop else 1, clutch_2=0 if stop else 1, ship_speed_m_s=0.0,
                         surge_u_m_s=0.0, route_s_m=s, berth_restraint=1,
                         shore_connected=1 if shore else 0, charge_request=charge if shore else 0,
                         crossing=crossing))
    return rows


def hotel_series(n_s: int, seed: int) -> list[float]:
    """Hotel demand at 1 s: piecewise-constant base + short equipment peaks, rescaled to the mean."""
    h = HOTEL
    rng = random.Random(seed)
    base = []
    level = 0.0
    for i in range(n_s):
        if i % int(h["t_level"]) == 0:
            level = rng.uniform(-h["base_jitter_kw"], h["base_jitter_kw"])
        base.append(level)
    peaks = [0.0] * n_s
    t = rng.uniform(*h["peak_every"]) / 2.0
    while t < n_s:
        amp = rng.uniform(*h["peak_kw"])
        ln = rng.uniform(*h["peak_len"])
        for i in range(int(t), min(n_s, int(t + ln) + 1)):
            x = i - t
            peaks[i] = max(peaks[i], amp * min(1.0, x / h["peak_ramp"], (t + ln - i) / h["peak_ramp"]) if x >= 0 else 0.0)
        t += ln + rng.uniform(*h["peak_every"])
    raw = [b + pk for b, pk in zip(base, peaks)]
    shift = h["mean_kw"] - sum(raw) / n_s
    return [min(h["max_kw"], max(0.0, x + shift)) for x in raw]


def build_crossing(p, name: str, rc: dict, t_berth: float, charge: int, crossing: int = 1, stop=False):
    rows, t_contact, ship, az = simulate_crossing(p, rc)
    t0 = rows[-1]["t_s"] + 1.0
    for r in rows:
        r.update(shore_connected=0, charge_request=0, crossing=crossing)
    rows += berth_rows(t0, t_berth, rc["direction"], az, charge, float(p.drivetrain.idle_motor_rpm),
                       float(p.hull.route_length), crossing, stop=stop)
    rows.append(dict(rows[-1], t_s=rows[-1]["t_s"] + 1.0))   # end marker: the berth lasts t_berth
    return rows


def attach_hotel(rows, seed):
    hk = hotel_series(len(rows), seed)
    for r, h in zip(rows, hk):
        r["hotel_kw"] = h


DISCRETE_KEYS = ("phase", "clutch_1", "clutch_2", "berth_restraint", "shore_connected", "charge_request",
                 "crossing")


def simplify(rows, tol):
    """Drop rows that linear interpolation between kept rows reproduces within tol; rows on both sides of
    a flag change are kept, so step-held columns stay exact."""
    if len(rows) < 3:
        return rows
    keep = [0]
    a = 0
    j = 1
    n = len(rows)
    while j < n:
        ra, rj = rows[a], rows[j]
        ok = all(rj[k] == ra[k] for k in DISCRETE_KEYS) and j - a <= 600
        if ok:
            t0, t1 = ra["t_s"], rj["t_s"]
            for m in range(a + 1, j):
                rm = rows[m]
                f = (rm["t_s"] - t0) / (t1 - t0)
                if any(abs(ra[k] + f * (rj[k] - ra[k]) - rm[k]) > tol[k] for k in tol):
                    ok = False
                    break
        if ok:
            j += 1
            continue
        if j - 1 > a:
            a = j - 1                    # keep the last row that still fitted, retry j from there
        else:
            a = j                        # flag change right after the anchor
            j += 1
        keep.append(a)
    if keep[-1] != n - 1:
        keep.append(n - 1)
    return [rows[i] for i in keep]


TOL = dict(speed_ref_rpm_1=0.5, speed_ref_rpm_2=0.5, azimuth_ref_deg_1=0.1, azimuth_ref_deg_2=0.1,
           ship_speed_m_s=0.003, surge_u_m_s=0.003, route_s_m=1.0, hotel_kw=0.05)


def write_csv(path: Path, rows, comment: str):
    fmt = {"t_s": "{:.1f}", "speed_ref_rpm_1": "{:.2f}", "speed_ref_rpm_2": "{:.2f}",
           "azimuth_ref_deg_1": "{:.2f}", "azimuth_ref_deg_2": "{:.2f}", "ship_speed_m_s": "{:.4f}",
           "surge_u_m_s": "{:.4f}", "route_s_m": "{:.1f}", "hotel_kw": "{:.3f}"}
    with path.open("w") as fh:
        for line in comment.strip().splitlines():
            fh.write(f"# {line}\n")
        fh.write(",".join(COLUMNS) + "\n")
        for r in rows:
            fh.write(",".join(fmt.get(k, "{}").format(r[k]) for k in COLUMNS) + "\n")


# ---- calibration: energy per phase with an ideal drive, prescribed speed --------------------------------
def phase_energies(p, prof, dt=0.01, damping="revised", dynamics="prescribed"):
    """Motor shaft energy per phase [kWh] (both drives), ideal speed-tracking drive."""
    ship = Ship(p, dynamics=dynamics, damping=damping)
    s0 = prof.sample(prof.t[0])
    ship.reset(motor_speed_rpm=s0.speed_ref_rpm, azimuth_deg=s0.azimuth_ref_deg, clutch=s0.clutch,
               u=s0.surge_u_m_s)
    drive = IdealSpeedDrive()
    drive.reset([ship.drives[k].damping_torque(s0.speed_ref_rpm[k] / RPM)[0] for k in (0, 1)])
    e = {}
    inp = ShipIn()
    t = prof.t[0]
    n = int(round(prof.duration / dt))
    for _ in range(n):
        sm = prof.sample(t)
        w = (ship.drives[0].omega_m, ship.drives[1].omega_m)
        tq = drive.torque(dt, (sm.speed_ref_rpm[0] / RPM, sm.speed_ref_rpm[1] / RPM), w)
        inp.motor_torque = (tq[0], tq[1])
        inp.azimuth_ref_deg = sm.azimuth_ref_deg
        inp.clutch = sm.clutch
        inp.prescribed_speed = sm.surge_u_m_s
        inp.berth = sm.berth
        o = ship.step(dt, inp)
        ph = sm.phase
        e[ph] = e.get(ph, 0.0) + (o.p_motor[0] + o.p_motor[1]) * dt
        t += dt
    return {k: v / 3.6e6 for k, v in e.items()}


def calibration_table(p, names=("LP1", "LP2", "LP3"), dt=0.01):
    lines = ["profile  phase        model kWh  Table34-revised  rel.err   (linear-damping model / Table34-linear)"]
    res = {}
    for name in names:
        prof = load_profile(name)
        er = phase_energies(p, prof, dt)
        el = phase_energies(p, prof, dt, damping="linear")
        res[name] = {"revised": er, "linear": el, "durations_s": prof.phase_durations()}
        for i, ph in enumerate(("transit", "manoeuvring", "berth")):
            ref = TABLE34["model_revised"][name][i]
            refl = TABLE34["model_linear"][name][i]
            lines.append(f"{name:7s}  {ph:11s}  {er.get(ph, 0):9.2f}  {ref:15.1f}  {100 * (er.get(ph, 0) / ref - 1):+6.1f} %"
                         f"   ({el.get(ph, 0):6.2f} / {refl:5.1f})")
    return "\n".join(lines), res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compute the calibration table from the files")
    ap.add_argument("--out", type=Path, default=PROFILE_DIR)
    ap.add_argument("--no-day", action="store_true")
    args = ap.parse_args(argv)
    p = load("klitsa")
    if not args.check:
        header = ("generated by tools/make_profiles.py (recipe in that file and recipe.json); synthetic, "
                  "calibrated to thesis Table 34 (revised damping) - calibration, not validation")
        segs = {}
        for name, rc in RECIPES.items():
            rows = build_crossing(p, name, rc, rc["t_berth"], rc["charge"])
            attach_hotel(rows, rc["seed"])
            write_csv(args.out / f"{name}.csv", simplify(rows, TOL), f"{name}: {header}")
            print(f"{name}: {len(rows)} s, crossing {sum(1 for r in rows if r['phase'] != 'berth')} s")
        if not args.no_day:
            rows = []
            t = 0.0
            for k in range(1, DAY["n_crossings"] + 1):
                name = "LP3" if k % 2 == 1 else "LP1"       # odd: Brentwood -> Mill Bay
                rc = RECIPES[name]
                if name not in segs:
                    segs[name] = simulate_crossing(p, rc)
                cr, _, _, az = segs[name]
                if k == DAY["layover_after"]:
                    tb, charge, stop = DAY["t_layover"], 2, True
                elif k == DAY["n_crossings"]:
                    tb, charge, stop = DAY["t_final_berth"], 2, False
                else:
                    tb, charge, stop = DAY["t_berth"], 1, False
                seg = [dict(r, shore_connected=0, charge_request=0, crossing=k) for r in cr]
                t0 = seg[-1]["t_s"] + 1.0
                seg += berth_rows(t0, tb, rc["direction"], az, charge, float(p.drivetrain.idle_motor_rpm),
                                  float(p.hull.route_length), k, stop=stop)
                for r in seg:
                    r["t_s"] += t
                    rows.append(r)
                t = rows[-1]["t_s"] + 1.0
            for key in ("azimuth_ref_deg_1", "azimuth_ref_deg_2"):
                prev = rows[0][key] % 360.0
                rows[0][key] = prev
                for r in rows[1:]:
                    x = r[key]
                    x = prev + ((x - prev + 180.0) % 360.0 - 180.0)
                    r[key] = x
                    prev = x
            rows.append(dict(rows[-1], t_s=rows[-1]["t_s"] + 1.0))
            attach_hotel(rows, 18)
            write_csv(args.out / "day.csv", simplify(rows, TOL),
                      f"day (18 crossings, Table 1/17): {header}")
            print(f"day: {len(rows)} s = {len(rows) / 3600:.2f} h")
        (args.out / "recipe.json").write_text(json.dumps(
            {"common": COMMON, "recipes": RECIPES, "hotel": HOTEL, "day": DAY,
             "route_length_m": float(p.hull.route_length),
             "targets": "thesis Tables 34 and 31: plant/reference/thesis.toml"},
            indent=1))
    table, res = calibration_table(p)
    print(table)
    (args.out / "calibration.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
