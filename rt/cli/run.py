"""`beips run`: the bench - plant, controllers and telemetry as separate processes."""
from __future__ import annotations

HELP = "run the bench: plant + controllers (+ telemetry) as separate processes on one bus"
DESCRIPTION = """\
Start the plant, the built-in controllers and (when available) the telemetry node as separate OS
processes on one bus, supervise them, forward Ctrl-C/SIGTERM for a clean shutdown, and write the record:
can.blf and can.log (the CAN log, readable by python-can, cantools and can-utils), telemetry.rrd,
per-process logs, and summary.json (energies per phase vs thesis Table 34, SOC, bus voltage band,
converter switches, charge mode transitions, faults, timing). Exits non-zero if any process failed.

The default bus is a private Zenoh bench on loopback (the plant listens on a free 127.0.0.1 port, the
others connect): nothing to install, no vcan, no router.

examples:
  beips run                                   # LP1 crossing + its berth rapid charge, lockstep
  beips run --profile LP2 --record runs/lp2
  beips run --mode realtime --speed 10 --until 120
  beips run --bus socketcan:vcan0 --external DRV1_CTRL   # your ECU plays drive 1
  beips run --config bench.toml --until 600   # the options kept in a file, one changed
"""


def add_arguments(p) -> None:
    from rt.config.processes import RunConfig
    p.add_argument("--config", default=None, metavar="FILE.toml",
                   help="take the options from this TOML file (keys = option names, e.g. profile = \"LP2\", "
                        "external = [\"DRV1_CTRL\"]; paths relative to the file); options given here win. A "
                        "copy lands in the record as run_config.toml (docs/running.md)")
    p.set_defaults(_options_file=True)           # rt/cli/__init__.py reads --config as options (rt/cli/runfile.py)
    RunConfig.add_arguments(p)


def run(args) -> int:
    from rt.bench.launcher import run as launch
    from rt.config.processes import RunConfig
    return launch(RunConfig.from_args(args))  # ConfigError: `beips run: ...`, exit status 2 (rt/cli/__init__.py)
