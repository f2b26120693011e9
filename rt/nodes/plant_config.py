"""The plant process' configuration: one object holding everything `beips plant` takes.

    cfg = PlantNodeConfig.from_args(args)            # `beips plant` options (add_arguments), validated
    cfg = PlantNodeConfig.for_command(until=60.0)    # as `beips plant --until 60` would run
    cfg.to_argv()                                    # ["plant", "--until", "60.0"]: reproduces it
    PlantNode(bus, cfg)                              # rt/nodes/plant.py; `bus` opened from cfg.bus

The dataclass defaults are those of a plant built in-process (tests, benches); `for_command` starts from
the command line's defaults instead (they differ in `join_timeout_s` and `gc`). Fields without an
option (`timeout_cycles`, `conv_trip_s`, ...) can be set in-process only: `to_argv` refuses them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from plant.hull import DEFAULT_DYNAMICS
from rt.nodes.config import (ConfigError, check_choices, check_number, check_params, check_profile, check_record_dir,
                             command_parser, fields_from_args, options_argv, without_option)


def _lockstep():
    from rt.timing import lockstep       # loads the DBC: not at import (`beips --help` reads add_arguments)
    return lockstep


@dataclass
class PlantNodeConfig:
    profile: str = "LP1"
    dt: float = 0.01
    mode: str = "lockstep"                 # lockstep | realtime
    speed: float = 1.0                     # real-time pacing factor
    external: tuple = ()                   # nodes left to external ECUs (e.g. DRV1_CTRL, HELM)
    dynamics: str = DEFAULT_DYNAMICS       # plant/hull.py
    damping: str = "revised"
    soc0: float = 1.0
    until: float | None = None             # sim time to stop (default: profile end)
    ack_timeout_s: float = field(default_factory=lambda: _lockstep().DEFAULT_ACK_TIMEOUT_S)
    timeout_cycles: float = 3.0            # command timeout in DBC cycle times
    startup_grace_s: float = 1.0           # commands are not missed before this sim time
    conv_trip_s: float = 1.0               # converter command timeout that trips the converters
    drive_ramp_a_per_s: float = 2000.0     # current-reference ramp to zero in the drive safe state
    record_dir: str | None = None
    record_formats: tuple = ("blf", "log")  # rt/bus/recorder.py FORMATS: blf, log, asc, mf4
    overrun_policy: str = "continue"
    progress: bool = True
    join_timeout_s: float = 60.0           # lockstep: time for the controllers to join before the first step
    resend_s: float = 1.0                  # lockstep: re-send the first step's burst this often
    log_epoch: float | None = 0.0          # lockstep CAN logs: the Unix time of sim time 0 (None: the wall
                                           # clock at the start, whole seconds; 0: timestamps are sim time)
    wait_log_s: float = 0.0                # before the first step, wait up to this long for a reader of the
                                           # zenoh log stream (the launcher's telemetry node), so that it
                                           # records from t = 0
    # real-time mode: OS knobs for the loop thread (rt/timing/realtime.py realtime_context; each applied when
    # permitted, never required; the process-wide SCHED_FIFO is `rt_priority`)
    gc: str | None = None                  # None/"off", "freeze" (collections in idle time), "gen0", "disable"
    lock_memory: bool = False              # mlockall(MCL_CURRENT | MCL_FUTURE)
    cpus: tuple | None = None              # CPU affinity of the loop thread
    faults: str | None = None              # fault scenario file (docs/faults.md), timed events
    params: str | None = None              # parameter overlay file on klitsa, or a vessel name (plant.params)
    control: bool | None = None            # answer `beips fault` on the Zenoh control key (None: on zenoh buses)
    az_stuck_s: float = 2.0                # azimuth monitor: servo not moving with an error > az_stuck_deg
    az_stuck_deg: float = 5.0
    # the process (`beips plant`), not the PlantNode
    bus: str = "zenoh:bench"               # bus URL
    rt_priority: int = 0                   # SCHED_FIFO priority of every thread of the process (0: normal)
    print_summary: bool = True             # print the summary at the end

    # ------------------------------------------------------------------ the command line
    @staticmethod
    def add_arguments(p) -> None:
        """The options of `beips plant`."""
        p.add_argument("--bus", default="zenoh:bench", help="bus URL (default zenoh:bench)")
        p.add_argument("--profile", default="LP1", help="LP1, LP2, LP3, day or a profile CSV (default LP1)")
        p.add_argument("--mode", choices=("realtime", "lockstep"), default="lockstep")
        p.add_argument("--rate", type=float, default=None,
                       help="plant step rate [Hz] (default 100 in lockstep = 10 ms, 1000 in realtime)")
        p.add_argument("--speed", type=float, default=1.0, help="real-time pacing factor (realtime mode)")
        p.add_argument("--external", nargs="*", default=[], metavar="NODE",
                       help="nodes left to external ECUs: CONV_CTRL CHG_CTRL DRV1_CTRL DRV2_CTRL HELM")
        p.add_argument("--until", type=float, default=None, help="stop at this sim time [s] (default profile end)")
        p.add_argument("--vessel-dynamics", action="store_true",
                       help="integrate the hull instead of prescribing speed")
        p.add_argument("--damping", choices=("revised", "linear"), default="revised")
        p.add_argument("--soc0", type=float, default=1.0, help="initial state of charge, 0..1 (default 1.0)")
        p.add_argument("--ack-timeout", type=float, default=30.0,
                       help="lockstep: seconds to wait for a controller's acknowledge once every controller has "
                            "joined, before failing (default 30)")
        p.add_argument("--join-timeout", type=float, default=300.0, metavar="S",
                       help="lockstep: seconds to wait before the first step for every controller to join (its "
                            "Hello or its first acknowledge), naming whom it waits for (default 300: five Python "
                            "processes in an emulated VM start slowly)")
        p.add_argument("--log-epoch", type=float, default=None, metavar="UNIX_S",
                       help="lockstep: the CAN log's time of sim time 0, in seconds since 1970 (default: the run's "
                            "wall-clock start, whole seconds; frames keep sim-time spacing). Give the same value "
                            "for byte-identical logs of two runs; 0: timestamps are sim time")
        p.add_argument("--wait-log-reader", type=float, default=0.0, metavar="S",
                       help="zenoh: before the first step wait up to S s for a reader of the plant's log stream "
                            "(`beips telemetry --bus zenoh:...&stream=log`), so that it records from t = 0 "
                            "(the launcher sets this when it starts the telemetry node; default 0: do not wait)")
        p.add_argument("--params", default=None, metavar="FILE.toml",
                       help="parameter overlay on the Klitsa set: only the values to change, checked against "
                            "it (docs/parameters.md); give `beips ctrl` the same")
        p.add_argument("--faults", default=None, metavar="FILE",
                       help="fault scenario (JSON or TOML, timed events; see docs/faults.md)")
        p.add_argument("--overrun", choices=("continue", "skip", "halt"), default="continue",
                       help="realtime overrun policy (default continue)")
        p.add_argument("--record", default=None, metavar="DIR",
                       help="write can.blf, can.log and plant_summary.json into DIR")
        p.add_argument("--formats", default="blf,log", metavar="LIST",
                       help="CAN log formats with --record, comma-separated: blf, log (candump), asc, mf4 (ASAM "
                            "MDF4, needs the mdf extra); default blf,log")
        from rt.timing.realtime import add_priority_argument
        add_priority_argument(p, "Give the controllers the same (`beips ctrl/telemetry --rt-priority N`; `beips "
                                 "run` does): the plant alone at SCHED_FIFO slows lockstep down. Default 0: "
                                 "normal priority")
        p.add_argument("--gc", choices=("off", "freeze", "gen0", "disable"), default="off",
                       help="realtime: garbage collector of the loop (freeze: start-up heap frozen, automatic "
                            "collection off, collections in each step's idle time; gen0: automatic gen-0 only; "
                            "default off: Python's own)")
        p.add_argument("--mlock", action="store_true", help="realtime: mlockall the process (when permitted)")
        p.add_argument("--cpus", default=None, metavar="LIST",
                       help="realtime: pin the loop thread to these CPUs, e.g. 1 or 0,1 (when permitted)")
        p.add_argument("--no-progress", action="store_true")
        p.add_argument("--no-summary", action="store_true", help="do not print the summary at the end")

    # options one to one with a field; the others (--rate, --external, --vessel-dynamics, --cpus) below
    _OPTIONS = (("bus", "--bus"), ("profile", "--profile"), ("mode", "--mode"), ("speed", "--speed"),
                ("until", "--until"), ("damping", "--damping"), ("soc0", "--soc0"),
                ("ack_timeout_s", "--ack-timeout"), ("join_timeout_s", "--join-timeout"),
                ("wait_log_s", "--wait-log-reader"), ("log_epoch", "--log-epoch"), ("faults", "--faults"), ("params", "--params"),
                ("overrun_policy", "--overrun"),
                ("record_dir", "--record"), ("rt_priority", "--rt-priority"), ("gc", "--gc"))
    _FLAGS = (("lock_memory", "--mlock", True), ("progress", "--no-progress", False),
              ("print_summary", "--no-summary", False))
    _IN_PROCESS_ONLY = ("timeout_cycles", "startup_grace_s", "conv_trip_s", "drive_ramp_a_per_s", "resend_s",
                        "control", "az_stuck_s", "az_stuck_deg")
    _DYNAMICS = {"prescribed": False, "1dof": True}      # dynamics -> --vessel-dynamics

    @classmethod
    def from_args(cls, args) -> "PlantNodeConfig":
        """The configuration of parsed `beips plant` options, validated (ConfigError)."""
        try:
            cpus = tuple(int(c) for c in args.cpus.split(",")) if args.cpus else None
        except ValueError:
            raise ConfigError(f"--cpus {args.cpus!r}: give CPU numbers separated by commas, e.g. 0,1") from None
        check_number(args.rate, "--rate", 1.0, 10000.0, unit="Hz")
        cfg = cls(**fields_from_args(args, cls._OPTIONS, cls._FLAGS),
                  dt=1.0 / _lockstep().plant_rate_hz(args.mode, args.rate), external=tuple(args.external),
                  dynamics="1dof" if args.vessel_dynamics else "prescribed", cpus=cpus,
                  record_formats=tuple(f.strip() for f in args.formats.split(",") if f.strip()))
        cfg.validate()
        check_record_dir(cfg.record_dir)
        return cfg

    @classmethod
    def for_command(cls, **fields) -> "PlantNodeConfig":
        """The configuration `beips plant` runs with when given only the options of these fields (the step
        `dt`, unless given, that of the mode: 10 ms in lockstep, 1 ms in realtime)."""
        if "mode" in fields:
            fields.setdefault("dt", 1.0 / _lockstep().plant_rate_hz(fields["mode"]))
        return dataclasses.replace(cls.from_args(command_parser(cls.add_arguments).parse_args([])), **fields)

    def to_argv(self) -> list[str]:
        """The `beips plant` argv (after `beips`) that reproduces this configuration: the options whose values
        differ from their defaults. ConfigError for a value no option carries."""
        unsaid = without_option(self, self._IN_PROCESS_ONLY)
        if self.dynamics not in self._DYNAMICS:
            unsaid.append(f"dynamics={self.dynamics!r}")
        if unsaid:
            raise ConfigError(f"no `beips plant` option for {', '.join(unsaid)} (set in-process only)")
        argv = ["plant"]
        if self.dt != 1.0 / _lockstep().plant_rate_hz(self.mode):
            argv += ["--rate", str(1.0 / self.dt)]
        if self.external:
            argv += ["--external", *self.external]
        if self._DYNAMICS[self.dynamics]:
            argv.append("--vessel-dynamics")
        if self.cpus:
            argv += ["--cpus", ",".join(str(c) for c in self.cpus)]
        if tuple(self.record_formats) != ("blf", "log"):
            argv += ["--formats", ",".join(self.record_formats)]
        return argv + options_argv(self, self._OPTIONS, self._FLAGS, command_parser(self.add_arguments))

    def validate(self) -> None:
        """Every check of the values; ConfigError (one line, naming the option) on the first that fails."""
        check_choices(self, self._OPTIONS, command_parser(self.add_arguments))
        check_number(self.speed, "--speed", 0.0, 1000.0, lo_open=True)
        check_number(self.until, "--until", 0.0, lo_open=True, unit="s")
        check_number(self.soc0, "--soc0", 0.0, 1.0, lo_open=True)
        check_number(self.ack_timeout_s, "--ack-timeout", 0.0, lo_open=True, unit="s")
        check_number(self.join_timeout_s, "--join-timeout", 0.0, lo_open=True, unit="s")
        check_number(self.wait_log_s, "--wait-log-reader", 0.0, unit="s")
        check_profile(self.profile)
        check_params(self.params, on_can=True)
        if self.faults:
            from rt.nodes.faults.spec import FaultSpecError, load_scenario
            try:
                load_scenario(self.faults)
            except FaultSpecError as exc:
                raise ConfigError(f"--faults {exc}") from None
        from rt.bus.recorder import check_formats
        try:
            check_formats(self.record_formats)
        except ValueError as exc:
            raise ConfigError(f"--formats: {exc}") from None
        known = set(_lockstep().CONTROLLER_NODES) | {"HELM"}
        bad = [n for n in self.external if n not in known]
        if bad:
            raise ConfigError(f"unknown --external node(s) {bad}; known: {' '.join(sorted(known))}")
        rate = 1.0 / self.dt if self.dt else float("inf")
        if not (1.0 <= rate <= 10000.0):
            raise ConfigError(f"--rate {rate} outside 1..10000 Hz")
        if self.mode == "lockstep" and (self.gc not in (None, "off") or self.lock_memory or self.cpus):
            raise ConfigError("--gc, --mlock and --cpus apply to the real-time loop (--mode realtime)")
        if not 0 <= self.rt_priority <= 99:
            raise ConfigError(f"--rt-priority {self.rt_priority} outside 0..99")

