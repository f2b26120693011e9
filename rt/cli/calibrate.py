"""`beips calibrate LOG... [--gps TRACK...]`: fit the uncertain sub-models (thesis Table 33) to logged days."""
from __future__ import annotations

import sys
from pathlib import Path

HELP = "fit the uncertain sub-models (damping, thrust deduction, resistance, mass, hotel) to logged days"
DESCRIPTION = """\
Calibrate the sub-models the thesis ranks least certain (Table 33: the gearbox/PTO damping, the thrust
deduction t(u), the hull resistance and the surge inertia) - and optionally the hotel load - to one or more
logged days in the thesis DAQ layout (the logs `beips replay` reads, with their GPS tracks). Each log is
cut into crossings; the crossings are split into K folds (--folds) and one is held out (--fold). The fit
is scipy's least_squares with bounds and a robust (soft-L1) loss on the difference between the predicted
motor power and the logged engine power and, with a GPS track and the vessel dynamics, between the
predicted and the logged speed; the simulations of each objective evaluation run in parallel on the local
Dask cluster of `beips sweep` (or --scheduler, or --serial in this process).

Writes into --out: report.md (eq. 7-1 and eq. 7-2 errors before and after, per phase and crossing, on the
fit and the hold-out crossings; the estimates with 95 % intervals from the Jacobian, their correlations, and
a warning for each parameter the data cannot determine), calibration.json, and calibration.toml: a
parameter overlay (`--params` of run, sim, replay, sweep), every value with its source. Ctrl-C stops the fit
and keeps the best point so far. docs/calibration.md says which manoeuvres inform which parameter.

examples:
  beips calibrate day1.blf day2.blf --gps day1.nmea day2.nmea --fit damping,thrust_deduction,resistance
  beips calibrate day.blf --gps day.nmea --fit damping --damping coulomb --folds 3 --fold 2
  beips replay day.blf --gps day.nmea --params runs/calibrate/calibration.toml --vessel-dynamics --fast
"""


def add_arguments(p) -> None:
    from plant.drivetrain import DAMPING_MODELS
    from rt.offline.calibrate.knobs import GROUPS
    p.add_argument("logs", nargs="+", metavar="LOG", help="CAN logs in the DAQ layout (.blf, .asc, .log, ...)")
    p.add_argument("--gps", nargs="+", default=None, metavar="TRACK",
                   help="the GPS track of each log, in the same order (NMEA 0183 or CSV, as beips replay)")
    p.add_argument("--gps-offset", type=float, default=None, metavar="S",
                   help="shift every GPS track by S seconds onto its log (as beips replay)")
    p.add_argument("--fit", default="damping", metavar="GROUPS",
                   help=f"comma-separated groups to fit: {', '.join(GROUPS)} (default damping)")
    p.add_argument("--damping", choices=DAMPING_MODELS, default="revised",
                   help="damping model to fit: linear (b), revised (b and the 28 kW floor), coulomb "
                        "(b and a Coulomb torque, thesis ch. 7.4.2.1); default revised")
    p.add_argument("--folds", type=int, default=2, help="K: crossing i is in fold (i - 1) %% K + 1 (default 2; "
                                                        "1 = no hold-out)")
    p.add_argument("--fold", type=int, default=1, help="the fold held out (default 1)")
    p.add_argument("--dt", type=float, default=0.05, help="plant step [s] (default 0.05)")
    p.add_argument("--no-fast", action="store_true", help="fixed steps instead of the fast step policy")
    p.add_argument("--vessel-dynamics", action="store_true",
                   help="simulate the speed (1-DOF hull) even when only damping is fitted")
    p.add_argument("--params", default=None, metavar="FILE.toml", help="the parameter overlay to start from")
    p.add_argument("--max-evals", type=int, default=200,
                   help="objective evaluations at most (each one simulation per fit crossing; default 200)")
    p.add_argument("--record", "--out", dest="record", default=None, metavar="DIR",
                   help="output directory (default runs/calibrate-<first log>)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="an existing Dask scheduler")
    p.add_argument("--workers", type=int, default=None, help="worker processes of the local cluster")
    p.add_argument("--serial", action="store_true", help="run the simulations in this process, no cluster")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check(args):
    from rt.base.check import ConfigError, check_number, check_record_dir, suggest
    from rt.base.params import check_params
    from rt.offline.calibrate.knobs import GROUPS
    groups = [g.strip() for g in args.fit.split(",") if g.strip()]
    for g in groups:
        if g not in GROUPS:
            raise ConfigError(f"--fit: unknown group '{g}'{suggest(g, GROUPS)}; choose from {', '.join(GROUPS)}")
    if not groups:
        raise ConfigError("--fit: name at least one group")
    check_number(args.folds, "--folds", 1, 100, integer=True)
    check_number(args.fold, "--fold", 1, args.folds, integer=True)
    check_number(args.dt, "--dt", 1e-3, 0.1, unit="s")
    check_number(args.max_evals, "--max-evals", 2, 100000, integer=True)
    check_number(args.gps_offset, "--gps-offset", unit="s")
    if args.workers is not None:
        check_number(args.workers, "--workers", 1, 256, integer=True)
    if args.serial and (args.workers or args.scheduler):
        raise ConfigError("--serial runs in this process: no --workers or --scheduler with it")
    for f in args.logs + (args.gps or []):
        if not Path(f).is_file():
            raise ConfigError(f"{f}: no such file")
    if args.gps and len(args.gps) != len(args.logs):
        raise ConfigError(f"--gps: {len(args.gps)} tracks for {len(args.logs)} logs (one per log, same order)")
    if args.gps_offset is not None and not args.gps:
        raise ConfigError("--gps-offset needs --gps")
    check_record_dir(args.record)
    check_params(args.params)
    if args.scheduler:
        from rt.cli.sweep import _check_scheduler
        args.scheduler = _check_scheduler(args.scheduler)
    return groups


def run(args) -> int:
    from rt.base.check import ConfigError
    try:
        groups = _check(args)
    except ConfigError as exc:
        print(f"beips calibrate: {exc}", file=sys.stderr)
        return 2
    from plant.params import ParameterError
    from plant.profiles import ProfileError
    from rt.offline.calibrate import CalibrationError, run_calibration
    from rt.offline.replay import DaqLogError, GpsError
    out = Path(args.record or f"runs/calibrate-{Path(args.logs[0]).stem}")
    print(f"beips calibrate: {len(args.logs)} log(s), fitting {', '.join(groups)} -> {out}", file=sys.stderr)
    try:
        rec = run_calibration(args.logs, args.gps, groups=groups, damping=args.damping, folds=args.folds,
                              fold=args.fold, dt=args.dt, fast=not args.no_fast, params=args.params,
                              dynamics="1dof" if args.vessel_dynamics else None, out_dir=out,
                              executor="serial" if args.serial else "dask", workers=args.workers,
                              scheduler=args.scheduler, max_evals=args.max_evals, gps_offset_s=args.gps_offset,
                              progress=not args.no_progress)
    except (CalibrationError, DaqLogError, GpsError, ParameterError, ProfileError, ValueError) as exc:
        print(f"beips calibrate: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"beips calibrate: cannot reach the Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("beips calibrate: interrupted", file=sys.stderr)
        return 130
    print(_terminal(rec))
    print(f"\nwritten to {out}/report.md, calibration.json, calibration.toml")
    return 0 if rec.get("fit", {}).get("status") != "interrupted" else 130


def _terminal(rec: dict) -> str:
    lines = []
    for e in rec["estimates"]:
        ci = "" if e.get("tolerance") is None else f" +- {100 * e['tolerance'] / e['multiplier']:.1f} %"
        tag = "" if e["identifiable"] else f"  NOT IDENTIFIABLE: {e['why']}"
        lines.append(f"{e['knob']:<26} x {e['multiplier']:.4f}{ci}{tag}")
    lines += [f"warning: {w}" for w in rec["warnings"]]
    if rec.get("errors"):
        for s in ("fit", "hold-out"):
            b, a = rec["errors"]["before"]["sets"][s], rec["errors"]["after"]["sets"][s]
            if "all" in b and b["all"]["eq7_2"] is not None and a["all"]["eq7_2"] is not None:
                lines.append(f"{s:<9} eq. 7-2 (all phases) {100 * b['all']['eq7_2']:.2f} % -> "
                             f"{100 * a['all']['eq7_2']:.2f} %")
    if rec.get("fit"):
        lines.append(f"fit: {rec['fit']['status']}, {rec['fit']['evaluations']} evaluations")
    return "\n".join(lines)
