"""`beips sim`: the offline runner (plant + built-in controllers in one process, as fast as possible)."""
from __future__ import annotations

import sys
from pathlib import Path

HELP = "offline run of a load profile (plant + controllers in-process), summary vs thesis Table 34"
DESCRIPTION = """\
Run a load profile offline: the plant and the built-in controllers step in one process as fast as the
CPU allows (no bus). Prints a summary - propulsive motor energy per phase next to the thesis' Table 34,
SOC, DC bus voltage band, converter switches, charge energy, component efficiencies per phase - and
writes it with the time series into the output directory.

By default the measured speed profile drives the hull (prescribed speed: the thesis' "no vessel
dynamics" validation set); --vessel-dynamics integrates the hull instead.

--fast takes macro steps of --fast-dt (default 0.15 s) through the steady stretches and --dt steps around
every event of the profile (phase, clutch, berth, shore, charge request, crossing) - the same model, a
multirate step policy: the 18-crossing day in well under a minute, its per-crossing phase energies and
minimum SOC within 0.1 % of the 10 ms run (docs/fast-day.md).

examples:
  beips sim --profile LP1
  beips sim --profile LP2 --damping linear --record runs/lp2-linear
  beips sim --profile LP1 --charge rapid
  beips sim --profile day --dt 0.01 --record runs/day --plot
  beips sim --profile day --fast --record runs/day-fast
"""


def add_arguments(p) -> None:
    from plant.drivetrain import DAMPING_MODELS
    p.add_argument("--profile", default="LP1",
                   help="LP1, LP2, LP3, day, or a path to a profile CSV (default LP1)")
    p.add_argument("--vessel-dynamics", action="store_true",
                   help="integrate the hull (1-DOF surge; see --dof) instead of prescribing the speed")
    p.add_argument("--dof", type=int, choices=(1, 3), default=None,
                   help="hull model with --vessel-dynamics: 1 = surge (default, as validated), 3 = surge-sway-yaw")
    p.add_argument("--damping", choices=DAMPING_MODELS, default="revised",
                   help="gearbox/PTO damping: 'revised' (linear, saturated below at 28 kW; default), "
                        "'linear' (the original 16.6 Nm/(rad/s)) or 'coulomb' (linear + Coulomb friction, "
                        "drivetrain.t_coulomb; docs/calibration.md)")
    p.add_argument("--dt", type=float, default=0.01, help="plant step [s] (default 0.01; 0.001 available)")
    p.add_argument("--fast", action="store_true",
                   help="multirate step policy: --fast-dt macro steps in steady stretches, --dt around events")
    p.add_argument("--fast-dt", type=float, default=None,
                   help="macro step of --fast [s] (default 0.15; rounded to a multiple of --dt, at most 0.2)")
    p.add_argument("--until", type=float, default=None, help="stop at this sim time [s] (default: profile end)")
    p.add_argument("--soc0", type=float, default=1.0, help="initial state of charge, 0..1 (default 1.0)")
    p.add_argument("--params", default=None, metavar="FILE.toml",
                   help="parameter overlay on the Klitsa set: only the values to change (docs/parameters.md)")
    p.add_argument("--charge", choices=("profile", "rapid", "full"), default="profile",
                   help="berth charges: as the profile's charge_request column says (default; LP1-LP3: full "
                        "CC/CV as the thesis ran them), 'rapid' (CC at 5C until 630 V, then open) or 'full' "
                        "(CC, then CV at 630 V until 0.5 A or the end of the berth)")
    p.add_argument("--record", "--out", dest="record", default=None, metavar="DIR",
                   help="the run\'s output directory (default runs/sim-<profile>; --out is the same)")
    p.add_argument("--plot", action="store_true", help="also write PNG figures (needs matplotlib)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from rt.offline.runner import OfflineSim, write_series
    from rt.summary.render import format_summary, write_summary
    from plant.params import ParameterError
    from plant.profiles import ProfileError

    from rt.base.check import ConfigError, check_number, check_record_dir
    from rt.base.files import check_profile
    from rt.base.params import check_params
    from rt.offline.runner import FAST_DT
    try:
        if args.dof is not None and not args.vessel_dynamics:
            raise ConfigError(f"--dof {args.dof} is the hull model of --vessel-dynamics: give both, or neither")
        if args.fast_dt is not None and not args.fast:
            raise ConfigError(f"--fast-dt {args.fast_dt:g} is the macro step of --fast: give both, or neither")
        fast_dt = FAST_DT if args.fast_dt is None else args.fast_dt
        check_number(args.dt, "--dt", 1e-4, 0.1, unit="s")
        check_number(args.soc0, "--soc0", 0.0, 1.0, lo_open=True)
        check_number(fast_dt, "--fast-dt", args.dt, 0.2, unit="s")
        check_number(args.until, "--until", 0.0, lo_open=True, unit="s")
        check_record_dir(args.record, "--record/--out")
        check_params(args.params)
        check_profile(args.profile)
    except ConfigError as exc:
        print(f"beips sim: {exc}", file=sys.stderr)
        return 2
    dynamics = ("3dof" if args.dof == 3 else "1dof") if args.vessel_dynamics else "prescribed"
    try:
        sim = OfflineSim(args.profile, dt=args.dt, dynamics=dynamics, damping=args.damping, soc0=args.soc0,
                         params=args.params, charge=args.charge, fast=args.fast, fast_dt=fast_dt)
    except (ProfileError, ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"beips sim: {exc}", file=sys.stderr)
        return 2
    res = sim.run(args.until, progress=not args.no_progress)
    out = Path(args.record or f"runs/sim-{sim.profile_name}")
    out.mkdir(parents=True, exist_ok=True)
    write_series(res.series, out / "series.csv")
    write_summary(res.summary, out)
    print(format_summary(res.summary))
    print(f"\nwall time {res.wall_s:.1f} s for {res.steps} steps "
          f"({res.summary['real_time_factor']}x real time); written to {out}/summary.json and series.csv")
    if args.plot:
        try:
            from rt.offline.plots import plot_run
        except ImportError as exc:
            print(f"beips sim: --plot needs matplotlib ({exc})", file=sys.stderr)
            return 2
        for f in plot_run(res.series, res.summary, out):
            print(f"figure {f}")
    return 0
