"""`beips replay`: a logged day (thesis DAQ layout) through the model, compared with what was logged."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "replay a DAQ log (+ GPS track): predicted vs logged motor power per phase, and the day battery-electric"
DESCRIPTION = """\
Replay a ship's logged operation through the model. LOG is a CAN log in the thesis DAQ layout
(dbc/klitsa_daq.dbc: Eng1/Eng2_Signals, Thrust1/Thrust2_Signals, ElecPower_Signals) in any format
python-can reads (candump .log, .blf, .asc, ...). The logged engine speeds drive the motors, the logged
thruster positions and clutches the thrusters, the logged AC power the hotel load. With --gps (the track
logged beside the DAQ: NMEA 0183 RMC sentences, or CSV) the logged speed over ground is prescribed (the
thesis' "no vessel dynamics" runs); without it the hull model computes the speed.

Writes into --out: report.md (log health, phases detected, logged vs predicted motor energy per phase with
the thesis' energy error (Table 34), the instantaneous relative error of eq. 7-1 (Table 32), and the same
day battery-electric: SOC, energy from shore, peak powers), replay_power.png and summary.json. A damaged
log is reported with counts (frames of other layouts, wrong lengths, invalid values, gaps, out-of-order
timestamps) and replayed as far as it can be; a log without the DAQ messages is refused. docs/replay.md
describes the layout a real ship's log must have.

examples:
  beips replay day.blf --gps day.nmea
  beips replay runs/bench/can.log --gps track.csv --record runs/replay --damping linear
  beips replay crossing.asc --params bigger_battery.toml --soc0 0.9
"""


def add_arguments(p) -> None:
    from plant.drivetrain import DAMPING_MODELS
    p.add_argument("log", metavar="LOG", help="CAN log in the DAQ layout (.log, .blf, .asc, ...)")
    p.add_argument("--gps", metavar="TRACK", default=None,
                   help="GPS track: NMEA 0183 (.nmea/.nme/.gps/.txt, RMC sentences) or CSV (t_s or unix_time_s, "
                        "speed_m_s or sog_knots[, surge_u_m_s])")
    p.add_argument("--gps-offset", type=float, default=None, metavar="S",
                   help="shift the GPS track by S seconds onto the log (needed for a track that does not overlap "
                        "the log's time, e.g. a log with relative timestamps)")
    p.add_argument("--record", "--out", dest="record", default=None, metavar="DIR",
                   help="the run\'s output directory (default runs/replay-<log name>; --out is the same)")
    p.add_argument("--dt", type=float, default=0.05, help="plant step [s] (default 0.05; 0.01 as the validation)")
    p.add_argument("--fast", action="store_true",
                   help="the multirate step policy of `beips sim --fast` (macro steps through steady stretches)")
    p.add_argument("--damping", choices=DAMPING_MODELS, default="revised",
                   help="gearbox/PTO damping model (thesis ch. 7.2.1, ch. 7.4.2.1; default revised)")
    p.add_argument("--vessel-dynamics", action="store_true",
                   help="compute the speed with the hull model even with a GPS track")
    p.add_argument("--params", default=None, metavar="FILE.toml",
                   help="parameter overlay for the battery-electric design (docs/parameters.md)")
    p.add_argument("--soc0", type=float, default=1.0, help="SOC at the log's start, 0..1 (default 1.0)")
    p.add_argument("--charge", choices=("full", "rapid", "none"), default="full",
                   help="shore charge at each berth: full CC/CV (default), rapid (CC to the cut-off), none")
    p.add_argument("--skip-start", type=float, default=10.0, metavar="S",
                   help="leave the first S seconds out of the eq. 7-1 error (model start-up; default 10)")
    p.add_argument("--min-power", type=float, default=5.0, metavar="KW",
                   help="leave samples with logged power under KW out of the eq. 7-1 error (default 5)")
    p.add_argument("--no-plot", action="store_true", help="no figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar of the model run")
    p.add_argument("--progress", action="store_true", help=argparse.SUPPRESS)   # the default; once opt-in


def run(args) -> int:
    from plant.params import ParameterError
    from plant.profiles import ProfileError
    from rt.base.check import ConfigError, check_number, check_record_dir
    from rt.base.files import regular_file
    from rt.base.params import check_params
    from rt.offline.replay import DaqLogError, GpsError, run_replay
    try:
        check_number(args.dt, "--dt", 1e-3, 0.1, unit="s")
        check_number(args.soc0, "--soc0", 0.0, 1.0, lo_open=True)
        check_number(args.skip_start, "--skip-start", 0.0, unit="s")
        check_number(args.min_power, "--min-power", 0.0, lo_open=True, unit="kW")
        check_record_dir(args.record, "--record/--out")
        check_params(args.params)
        for where, path in ((f"LOG {args.log}", args.log), (f"--gps {args.gps}", args.gps)):
            if path and not Path(path).exists():
                raise ConfigError(f"{where}: no such file")
            if path:
                regular_file(path, where)              # not a FIFO or device a reader would block on
        if args.gps_offset is not None:
            if not args.gps:
                raise ConfigError("--gps-offset needs --gps")
            check_number(args.gps_offset, "--gps-offset", unit="s")
    except ConfigError as exc:
        print(f"beips replay: {exc}", file=sys.stderr)
        return 2
    out = Path(args.record or f"runs/replay-{Path(args.log).stem}")
    print(f"beips replay: reading {args.log}" + (f" and {args.gps}" if args.gps else ""), file=sys.stderr)
    try:
        res = run_replay(args.log, args.gps, out_dir=out, dt=args.dt, damping=args.damping, params=args.params,
                         soc0=args.soc0, charge=args.charge, skip_start_s=args.skip_start,
                         min_power_kw=args.min_power, dynamics="1dof" if args.vessel_dynamics else None,
                         progress=not args.no_progress, figures=not args.no_plot, gps_offset_s=args.gps_offset,
                         fast=args.fast)
    except (DaqLogError, GpsError, ParameterError, ProfileError, ValueError) as exc:
        print(f"beips replay: {exc}", file=sys.stderr)
        return 2
    print(_terminal(res.summary))
    print(f"\nwritten to {out}/report.md, summary.json" + (", replay_power.png" if res.summary.get("figures") else ""))
    return 0


def _terminal(s: dict) -> str:
    from rt.offline.replay.analysis import PHASES
    log = s["log"]
    bad = {k: sum(h.get(k, 0) for h in log["messages"].values()) for k in ("wrong_dlc", "out_of_order", "gaps", "stray")}
    inv = sum(sum(h["invalid_values"].values()) for h in log["messages"].values())
    rng = sum(sum(h["out_of_range"].values()) for h in log["messages"].values())
    lines = [f"log: {log['duration_s']:.0f} s, {sum(h['frames'] for h in log['messages'].values())} DAQ frames, "
             f"{log['other_layout_frames']} of other layouts; wrong length {bad['wrong_dlc']}, out of order "
             f"{bad['out_of_order']}, gaps {bad['gaps']}, invalid values {inv}, out of range {rng}, "
             f"stray timestamps {bad['stray']}, segments {len(s['replay'].get('segments') or [1])}"]
    for n in log["notes"] + s["replay"]["notes"]:
        lines.append(f"  note: {n}")
    lines.append(f"{'phase':<12} {'logged kWh':>10} {'model kWh':>10} {'error':>7}   eq. 7-1 mean/max motor 1, motor 2")
    for ph in PHASES:
        e, r = s["comparison"]["energy"].get(ph), s["comparison"]["instantaneous"].get(ph)
        if not e:
            continue
        err = "-" if e["rel_error"] is None else f"{100 * e['rel_error']:.1f}%"
        inst = ", ".join("-" if x["mean"] is None else f"{100 * x['mean']:.1f}/{100 * x['max']:.1f}%" for x in r)
        lines.append(f"{ph:<12} {e['logged_kwh']:>10.2f} {e['predicted_kwh']:>10.2f} {err:>7}   {inst}")
    be = s["battery_electric"]
    lines.append(f"battery-electric: SOC {be['soc']['start']:.3f} -> {be['soc']['end']:.3f} (min {be['soc']['min']:.3f}), "
                 f"{be['charge_energy_kwh']:.1f} kWh from shore, peak battery {be['peak_kw']['battery_discharge']:.0f} kW, "
                 f"charger {be['peak_kw']['charger']:.0f} kW")
    return "\n".join(lines)
