"""A synthetic logged day with known parameters: the input of a calibration whose answer is known.

    .venv/bin/python tools/synth_day.py --out runs/synth --crossings 3 --route 1500 \\
        --scale drivetrain.b_linear=1.2 --scale resistance_scale=1.15 --set hull.mass=350000 ...

The day: crossings of the thesis profiles' shapes (tools/make_profiles.py: push-back, ramp-up, transit,
ramp-down, braking and alignment pulses, berth), alternately LP1 (toward +x) and LP3 (back), on a route of
`--route` metres (the bundled 5400 m, or shorter for a quick test), each followed by a berth of
`--berth` seconds. The truth: the offline plant (rt.offline.runner) run with the vessel dynamics (1-DOF)
on that day with the parameter set changed by the `--set` values. What it writes is what the ship's DAQ
and GPS would have logged of that truth: the motor speeds as engine speeds, the electromagnetic torques as
engine torques, the thruster angles, the clutches and the AC load in dbc/klitsa_daq.dbc's layout (BLF,
10 Hz, quantised by the DBC), and the speed over ground as NMEA RMC at 2 Hz, with sensor noise and the
defects `beips replay` counts (dropouts, not-available torques, wrong lengths, out-of-order stamps, frames
of another network, bad checksums).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

FTLB_NM = 0.3048 * 4.4482216152605      # N m per ft-lbf
T0 = 1_797_000_000.0                    # epoch seconds of the first frame (December 2026)
NOISE = {"torque_ftlb": 8.0, "speed_rpm": 1.0, "gps_m_s": 0.03, "hotel_kw": 0.3}   # 1-sigma sensor noise


def day_profile(crossings: int = 2, route_m: float | None = None, berth_s: float = 120.0,
                names=("LP1", "LP3")):
    """A day of `crossings` crossings of the LP1 / LP3 recipes on a route of route_m metres."""
    import make_profiles as mp
    from plant.params import load
    from plant.profiles import COLUMNS, Profile
    p = load("klitsa")
    if route_m is not None:
        p = p.replace(**{"hull.route_length": float(route_m)})
    rows, t = [], 0.0
    for k in range(1, crossings + 1):
        name = names[(k - 1) % len(names)]
        rc = dict(mp.RECIPES[name])
        if route_m is not None:
            rc["s_rampdown"] = min(rc["s_rampdown"], 0.3 * route_m)
        seg = mp.build_crossing(p, name, rc, berth_s, 0, crossing=k)[:-1]
        for r in seg:
            r["t_s"] += t
        rows += seg
        t = rows[-1]["t_s"] + 1.0
    rows.append(dict(rows[-1], t_s=t))
    mp.attach_hotel(rows, 7)
    for key in ("azimuth_ref_deg_1", "azimuth_ref_deg_2"):     # continuous (unwrapped) across the joints
        prev = rows[0][key]
        for r in rows[1:]:
            r[key] = prev + ((r[key] - prev + 180.0) % 360.0 - 180.0)
            prev = r[key]
    cols = {c: [float(r[c]) for r in rows] for c in COLUMNS if c not in ("t_s", "phase")}
    return Profile(f"synth{crossings}", [float(r["t_s"]) for r in rows], [r["phase"] for r in rows], cols)


def truth(profile, changes: dict, *, dt: float = 0.05, damping: str = "revised"):
    """The truth run: the offline plant with the vessel dynamics and the changed parameters."""
    from plant.params import load
    from rt.offline.runner import OfflineSim
    p = load("klitsa").replace(**changes) if changes else load("klitsa")
    sim = OfflineSim(profile, dt=dt, dynamics="1dof", damping=damping, params=p, soc0=1.0, record_every_s=0.1,
                     charge="profile")
    res = sim.run(None, progress=False)
    return {k: np.asarray(v) for k, v in res.series.items() if k != "phase"}


def _frames(s, profile, rng, noise: dict, defects: bool):
    import can
    import cantools

    import dbc
    db = cantools.database.load_file(str(dbc.DAQ))
    msgs = {n: db.get_message_by_name(n) for n in ("Eng1_Signals", "Eng2_Signals", "Thrust1_Signals",
                                                   "Thrust2_Signals", "ElecPower_Signals")}
    out = []
    t = s["t_s"]
    drop = [(0.31 * t[-1], 0.31 * t[-1] + 2.0), (0.72 * t[-1], 0.72 * t[-1] + 1.5)] if defects else []
    for k in range(len(t)):
        tk = float(t[k])
        if any(a <= tk < b for a, b in drop):
            continue
        smp = profile.sample(tk)
        sig = {}
        for j in (1, 2):
            rpm = max(0.0, s[f"speed_rpm_{j}"][k] + rng.normal(0, noise["speed_rpm"]))
            trq = min(5080.0, max(0.0, s[f"torque_nm_{j}"][k] / FTLB_NM + rng.normal(0, noise["torque_ftlb"])))
            sig[f"Eng{j}_Signals"] = {f"Eng{j}_Speed": rpm, f"Eng{j}_Load": 40, f"Eng{j}_Trq": trq, f"Eng{j}_Throt": 50}
            az = s[f"azimuth_deg_{j}"][k] % 360.0
            sig[f"Thrust{j}_Signals"] = {"Thrst_Pos_Ref": az, "Thrst_Pos_Act": az, "Thrst_Per": 50, "Prop_Spd": 50,
                                         "Clutch_Ena": int(smp.clutch[j - 1])}
        sig["ElecPower_Signals"] = {"Elec_Pwr_Act": max(0.0, s["hotel_kw"][k] + rng.normal(0, noise["hotel_kw"]))}
        for name, vals in sig.items():
            m = msgs[name]
            if defects and name == "Eng1_Signals" and 0.5 * t[-1] <= tk < 0.5 * t[-1] + 1.0:
                data = bytearray(m.encode(vals, strict=False))
                data[3] = 0xFF                            # Eng1_Trq "not available" (J1939 all ones)
                data = bytes(data)
            else:
                data = m.encode(vals, strict=False)
            out.append(can.Message(timestamp=T0 + tk, arbitration_id=m.frame_id, is_extended_id=False, data=data))
    if defects:
        out += [can.Message(timestamp=T0 + 5.0 + i, arbitration_id=0x18FF0001, is_extended_id=True, data=bytes(8))
                for i in range(20)]                       # another network's frames
        out.append(can.Message(timestamp=T0 + 7.05, arbitration_id=msgs["Eng2_Signals"].frame_id,
                               is_extended_id=False, data=bytes(3)))            # a wrong length
        out.sort(key=lambda m: m.timestamp)
        i = next(i for i, m in enumerate(out) if m.timestamp > T0 + 100.0)
        out[i].timestamp -= 0.35                          # one frame stamped before its predecessors
    return out


def _track(s, path: Path, rng, noise: dict, defects: bool) -> Path:
    from rt.offline.replay.gps import EARTH_RADIUS_M, ORIGIN_LAT_LON, write_nmea
    t = s["t_s"]
    sel = np.flatnonzero(np.isclose(np.mod(t - t[0] + 1e-9, 0.5), 0.0, atol=1e-3))
    u = s["ship_speed_m_s"][sel]
    lat0, lon0 = ORIGIN_LAT_LON
    lat = lat0 + np.degrees(s["north_m"][sel] / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(s["east_m"][sel] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    sog = np.maximum(0.0, np.abs(u) + rng.normal(0, noise["gps_m_s"], len(u)))
    write_nmea(path, T0 + t[sel], lat, lon, sog, np.where(u >= 0, 135.0, 315.0))
    if defects:
        lines = path.read_bytes().splitlines(keepends=True)
        lines.insert(len(lines) // 3, lines[len(lines) // 3][:-4] + b"00\r\n")    # a bad checksum
        path.write_bytes(b"".join(lines))
    return path


def synthesize(out_dir, changes: dict, *, crossings: int = 2, route_m: float | None = None, berth_s: float = 120.0,
               seed: int = 1, noise: dict | None = None, defects: bool = True, dt: float = 0.05,
               damping: str = "revised", profile=None) -> dict:
    """Write day.blf and day.nmea of the truth with `changes` (module docstring); returns their paths,
    the profile and the truth series."""
    import can
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prof = profile if profile is not None else day_profile(crossings, route_m, berth_s)
    s = truth(prof, changes, dt=dt, damping=damping)
    rng = np.random.default_rng(seed)
    nz = dict(NOISE, **(noise or {}))
    with can.Logger(str(out / "day.blf")) as w:
        for m in _frames(s, prof, rng, nz, defects):
            w.on_message_received(m)
    gps = _track(s, out / "day.nmea", rng, nz, defects)
    return {"log": out / "day.blf", "gps": gps, "profile": prof, "series": s}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--crossings", type=int, default=4)
    ap.add_argument("--route", type=float, default=None, help="route length [m] (default the parameter set's)")
    ap.add_argument("--berth", type=float, default=120.0, help="berth time per crossing [s]")
    ap.add_argument("--damping", default="revised")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a true parameter value different from plant/params/klitsa.toml")
    ap.add_argument("--scale", action="append", default=[], metavar="KNOB=X",
                    help="a true multiplier of a calibration knob (docs/calibration.md), e.g. resistance_scale=1.15")
    args = ap.parse_args(argv)
    changes = {}
    for a in args.set:
        k, _, v = a.partition("=")
        changes[k] = float(v)
    if args.scale:
        from plant.params import load
        from rt.offline.calibrate.knobs import GROUPS, changes as knob_changes, knobs_for
        p = load("klitsa")
        known = {k.name: k for k in knobs_for(GROUPS, args.damping, p)}
        for a in args.scale:
            k, _, v = a.partition("=")
            if k not in known:
                ap.error(f"--scale: unknown knob {k!r}; known: {', '.join(known)}")
            changes.update(knob_changes(p, [known[k]], [float(v)]))
    r = synthesize(args.out, changes, crossings=args.crossings, route_m=args.route, berth_s=args.berth,
                   seed=args.seed, damping=args.damping)
    print(f"wrote {r['log']} and {r['gps']} ({r['profile'].duration:.0f} s, {args.crossings} crossings)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
