"""The configuration of every process of the bench, one dataclass per command: everything `beips plant`
(`PlantNodeConfig`), `beips ctrl` (`CtrlConfig`) and `beips run` (`RunConfig`) take.

    cfg = PlantNodeConfig.from_args(args)            # `beips plant` options (add_arguments), validated
    cfg = PlantNodeConfig.for_command(until=60.0)    # as `beips plant --until 60` would run
    cfg.to_argv()                                    # ["plant", "--until", "60.0"]: reproduces it
    PlantNode(bus, cfg)                              # rt/nodes/plant/node.py; `bus` opened from cfg.bus
    CtrlConfig.for_spec(registry.by_node("DRV2_CTRL"), bus=url, mode="lockstep").to_argv()
    RunConfig.from_args(args).plant_config(bus, record)     # the plant process of a `beips run`

Each is one dataclass with, next to each other: `add_arguments(parser)` (the options of its command, help
texts, defaults), `from_args(args)` (the configuration those parsed options give, validated), `validate()`
(every check of the values, in one place: ConfigError, one line naming the option) and, for the plant and
the controllers, `to_argv()` (the `beips ...` argv that reproduces it; the launcher starts them so). The
one-to-one options are declared once as tables (rt/config/options.py). `beips` turns a ConfigError into
`beips COMMAND: message` and exit status 2 (rt/cli/__init__.py).

The PlantNodeConfig defaults are those of a plant built in-process (tests, benches); `for_command` starts
from the command line's defaults instead (they differ in `join_timeout_s` and `gc`). Fields without an
option (`timeout_cycles`, `conv_trip_s`, ...) can be set in-process only: `to_argv` refuses them. Importing
this module loads no DBC (`beips --help` reads the add_arguments).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from plant.drivetrain import DAMPING_MODELS
from plant.hull import DEFAULT_DYNAMICS
from rt.base.check import ConfigError, check_number, check_record_dir
from rt.base.files import check_profile, load_toml
from rt.base.params import check_params
from rt.config.options import (add_priority_argument, check_choices, command_parser, fields_from_args,
                               options_argv, without_option)
from rt.contract import registry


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
    overwrite: bool = False                # `beips plant --record`: clear a previous record there first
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
        p.add_argument("--damping", choices=DAMPING_MODELS, default="revised",
                       help="gearbox/PTO damping: revised (default), linear or coulomb (docs/calibration.md)")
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
                       help="write can.blf, can.log and plant_summary.json into DIR (refused if DIR holds a "
                            "previous record, unless --overwrite)")
        p.add_argument("--overwrite", action="store_true",
                       help="with --record: remove a previous record's files from DIR first")
        p.add_argument("--formats", default="blf,log", metavar="LIST",
                       help="CAN log formats with --record, comma-separated: blf, log (candump), asc, mf4 (ASAM "
                            "MDF4, needs the mdf extra); default blf,log")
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
              ("print_summary", "--no-summary", False), ("overwrite", "--overwrite", True))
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
        check_params_on_can(self.params)
        if self.faults:
            from rt.faults.spec import FaultSpecError, check_scenario_strings, load_scenario
            try:
                events = load_scenario(self.faults)
                check_scenario_strings(events, int(check_params(self.params).battery.n_parallel), self.faults)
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


@dataclass
class CtrlConfig:
    kind: str                              # converter | charger | drive (rt.contract.registry.KINDS) | fmu
    drive: int = 1                         # drive number (kind drive)
    bus: str = "zenoh:bench"               # bus URL
    mode: str = "realtime"                 # realtime | lockstep
    speed: float = 1.0                     # real-time pacing factor
    timeout: float | None = None           # lockstep: exit after this long without SimClock (None: 10 s)
    start_timeout: float = 120.0           # lockstep: wait this long for the first SimClock
    duration: float | None = None          # realtime: stop after this many sim seconds (None: until SIGTERM)
    params: str = "klitsa"                 # parameter set (plant/params/NAME.toml)
    ack: bool = True                       # realtime: send *_Ack frames
    wait_peers: float = 0.0                # zenoh: wait up to this long for another bus on the channel
    quiet: bool = False                    # no start/stop lines on stderr
    rt_priority: int = 0                   # SCHED_FIFO priority of every thread (0: normal)
    plausibility: bool = True              # check inputs against rt/nodes/ctrl/plausibility.toml
    fmu: str | None = None                 # kind fmu: the co-simulation FMU (rt/fmi/importer.py)
    node: str | None = None                # kind fmu: the controller node it plays (DRV1_CTRL, ...)
    map: str | None = None                 # kind fmu: signal <-> FMU variable map (TOML)
    faults: str | None = None              # kind fmu, an LS-BUS FMU: the run's fault scenario (bus notifications)

    # ------------------------------------------------------------------ the command line
    @staticmethod
    def add_arguments(parser) -> None:
        """The options of `beips ctrl`."""
        parser.add_argument("kind", choices=(*registry.KINDS, "fmu"),
                            help="controller to run: a built-in one, or fmu (a co-simulation FMU, --fmu --node)")
        parser.add_argument("--drive", type=int, choices=registry.DRIVES, default=1,
                            help="drive number (kind drive)")
        parser.add_argument("--bus", default="zenoh:bench",
                            help="bus URL (default zenoh:bench; see `beips --help` for the forms)")
        parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
        parser.add_argument("--speed", type=float, default=1.0, help="real-time pacing factor (realtime mode)")
        parser.add_argument("--timeout", type=float, default=None,
                            help="lockstep: exit after this many seconds without SimClock (default 120: a plant "
                                 "that is slow on a loaded machine is not gone; `beips run` stops its "
                                 "controllers when the run ends)")
        parser.add_argument("--start-timeout", type=float, default=120.0,
                            help="lockstep: wait this long for the first SimClock (default 120 s: the plant may "
                                 "start slowly on a loaded machine)")
        parser.add_argument("--duration", type=float, default=None,
                            help="realtime: stop after this many sim seconds (default: run until SIGTERM)")
        parser.add_argument("--params", default="klitsa", metavar="NAME|FILE.toml",
                            help="parameter set: a vessel (plant/params/NAME.toml, default klitsa) or an overlay "
                                 "file on it (docs/parameters.md); give the controllers the plant's")
        parser.add_argument("--no-ack", action="store_true", help="realtime: do not send *_Ack frames")
        parser.add_argument("--wait-peers", type=float, default=0.0,
                            help="zenoh: wait up to this many seconds for another bus on the channel first")
        parser.add_argument("--quiet", action="store_true", help="no start/stop lines on stderr")
        add_priority_argument(parser, "`beips run` gives the plant, each built-in controller and the telemetry node "
                                      "the same priority. Default 0: normal priority")
        parser.add_argument("--fmu", default=None, metavar="FILE.fmu",
                            help="kind fmu: the co-simulation FMU (FMI 2.0/3.0) that computes the commands; `beips "
                                 "fmu info FILE` lists its variables (needs the fmi extra)")
        parser.add_argument("--node", default=None, metavar="NODE",
                            help="kind fmu: the controller node it plays: CONV_CTRL, CHG_CTRL, DRV1_CTRL, DRV2_CTRL")
        parser.add_argument("--map", default=None, metavar="MAP.toml",
                            help="kind fmu: [inputs] FMU input = \"Message.Signal\", [outputs] \"Message.Signal\" = "
                                 "FMU output or a constant, [parameters] and [constants] NAME = value (default: by "
                                 "name; docs/fmi.md)")
        parser.add_argument("--faults", default=None, metavar="FILE",
                            help="kind fmu with an FMI-LS-BUS CAN terminal: the run's fault scenario; the bus faults on "
                                 "the frames the FMU sends become its Bus Error operations (docs/fmi.md)")
        parser.add_argument("--no-plausibility", action="store_true",
                            help="do not check inputs against the physical plausibility rules of "
                                 "rt/nodes/ctrl/plausibility.toml (rate limits, redundant signals, stuck values)")

    _OPTIONS = (("drive", "--drive"), ("bus", "--bus"), ("mode", "--mode"), ("speed", "--speed"),
                ("timeout", "--timeout"), ("start_timeout", "--start-timeout"), ("duration", "--duration"),
                ("params", "--params"), ("wait_peers", "--wait-peers"), ("rt_priority", "--rt-priority"),
                ("fmu", "--fmu"), ("node", "--node"), ("map", "--map"), ("faults", "--faults"))
    _FLAGS = (("ack", "--no-ack", False), ("quiet", "--quiet", True), ("plausibility", "--no-plausibility", False))

    @classmethod
    def from_args(cls, args) -> "CtrlConfig":
        """The configuration of parsed `beips ctrl` options, validated (ConfigError)."""
        cfg = cls(kind=args.kind, **fields_from_args(args, cls._OPTIONS, cls._FLAGS))
        cfg.validate()
        return cfg

    def to_argv(self) -> list[str]:
        """The `beips ctrl` argv (after `beips`) that reproduces this configuration: the kind, `--drive N`
        for a drive, then the options whose values differ from their defaults."""
        parser = command_parser(self.add_arguments)
        said = self.kind == "drive" or self.drive != parser.get_default("drive")
        argv = ["ctrl", self.kind] + (["--drive", str(self.drive)] if said else [])
        return argv + options_argv(self, self._OPTIONS[1:], self._FLAGS, parser)

    @classmethod
    def for_spec(cls, spec: registry.ControllerSpec, **options) -> "CtrlConfig":
        """The configuration that runs the built-in controller `spec` (rt/contract/registry.py), with `options`."""
        return cls(kind=spec.kind, **({} if spec.drive is None else {"drive": spec.drive}), **options)

    @property
    def spec(self) -> registry.ControllerSpec:
        """Its entry of rt/contract/registry.py (ConfigError if none)."""
        try:
            return registry.lookup(self.kind, self.drive)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def validate(self) -> None:
        """Every check of the values; ConfigError (one line, naming the option) on the first that fails."""
        if self.kind == "fmu":
            from rt.timing.lockstep import CONTROLLER_NODES
            if not self.fmu or self.node not in CONTROLLER_NODES:
                raise ConfigError(f"ctrl fmu needs --fmu FILE.fmu and --node, one of {', '.join(CONTROLLER_NODES)}")
        else:
            _ = self.spec                               # a known kind and drive
            if self.fmu or self.node or self.map or self.faults:
                raise ConfigError("--fmu, --node, --map and --faults are for `beips ctrl fmu`")
        check_choices(self, self._OPTIONS, command_parser(self.add_arguments))
        check_number(self.speed, "--speed", 0.0, 1000.0, lo_open=True)
        check_number(self.timeout, "--timeout", 0.0, lo_open=True, unit="s")
        check_number(self.start_timeout, "--start-timeout", 0.0, lo_open=True, unit="s")
        check_number(self.duration, "--duration", 0.0, lo_open=True, unit="s")
        check_number(self.wait_peers, "--wait-peers", 0.0, unit="s")
        check_params(self.params)
        if not 0 <= self.rt_priority <= 99:
            raise ConfigError(f"--rt-priority {self.rt_priority} outside 0..99")


# SCHED_FIFO priority of the plant, the built-in controllers and the telemetry node in real-time mode, where
# permitted (`--rt-priority`; 0: normal). Lockstep is deterministic at any speed and runs at normal priority
# unless asked: a CI runner or a shared machine stays usable beside it (tools/bench.py measures both).
NODE_RT_PRIORITY = 10


def default_rt_priority(mode: str) -> int:
    """The `--rt-priority` of a run that does not give one: NODE_RT_PRIORITY in real time, 0 in lockstep."""
    return NODE_RT_PRIORITY if mode == "realtime" else 0


@dataclass
class RunConfig:
    profile: str = "LP1"
    bus: str | None = None            # None: a private Zenoh bench on loopback
    mode: str = "lockstep"
    speed: float = 1.0
    rate: float | None = None
    external: tuple = ()
    record: str | None = None
    overwrite: bool = False           # clear a previous record in `record` first (else it is refused)
    max_record_mb: float | None = None  # stop the run when the record directory reaches this size
    until: float | None = None
    telemetry: bool = True
    fast_path: bool = True            # the private bus's local fast path (rt/bus/zenoh/local.py)
    restart: bool = False
    ack_timeout: float = 30.0
    join_timeout: float = 300.0       # lockstep: how long the plant waits for every controller to join
    connect_file: str | None = None   # where to write how an external ECU connects (JSON, docs/ecu.md)
    soc0: float = 1.0                 # initial state of charge, 0..1
    params: str | None = None         # parameter overlay (or vessel) for the plant and the controllers
    formats: str = "blf,log"          # CAN log formats of the record (rt/bus/recorder.py)
    vessel_dynamics: bool = False     # integrate the hull (1 DOF) instead of prescribing the profile's speed
    faults: str | None = None         # fault scenario file for the plant (docs/faults.md)
    log_epoch: float | None = None    # lockstep CAN log time of sim time 0 (None: the wall-clock start)
    fmu: tuple = ()                   # "NODE=FILE.fmu": that controller node is the FMU (beips ctrl fmu)
    fmu_map: tuple = ()               # "NODE=MAP.toml": its signal <-> FMU variable map
    config_file: str | None = None    # the --config file the options came from (copied into the record)
    progress: bool = True
    rt_priority: int | None = None      # None: default_rt_priority(mode)
    extra_plant_args: list = field(default_factory=list)

    @staticmethod
    def add_arguments(p) -> None:
        """The options of `beips run`."""
        p.add_argument("--profile", default="LP1", help="LP1, LP2, LP3, day or a profile CSV (default LP1)")
        p.add_argument("--bus", default=None, help="bus URL for every node (default: private Zenoh on loopback)")
        p.add_argument("--mode", choices=("realtime", "lockstep"), default="lockstep")
        p.add_argument("--speed", type=float, default=1.0, help="real-time pacing factor (realtime mode)")
        p.add_argument("--rate", type=float, default=None, help="plant step rate [Hz]")
        p.add_argument("--external", nargs="*", default=[], metavar="NODE",
                       help="leave these nodes to external ECUs: CONV_CTRL CHG_CTRL DRV1_CTRL DRV2_CTRL HELM")
        p.add_argument("--until", type=float, default=None, help="stop at this sim time [s]")
        p.add_argument("--record", default=None, metavar="DIR",
                       help="record directory (default runs/<time>-<profile>); one that holds a previous "
                            "record is refused unless --overwrite")
        p.add_argument("--overwrite", action="store_true",
                       help="clear the --record directory of a previous record first")
        p.add_argument("--max-record-mb", type=float, default=None, metavar="MB",
                       help="stop the run when the record directory reaches MB megabytes (the telemetry .rrd "
                            "grows about 0.2 MB per sim second); the summary says so")
        p.add_argument("--no-telemetry", action="store_true", help="do not start the telemetry node")
        p.add_argument("--no-fast-path", action="store_true",
                       help="on the private bus, the built-in controllers exchange their frames with the plant "
                            "over Zenoh instead of the local socket (the same frames, slower; docs/zenoh.md)")
        p.add_argument("--restart", action="store_true", help="restart a controller process that dies")
        p.add_argument("--ack-timeout", type=float, default=30.0,
                       help="lockstep: seconds to wait for an acknowledge once every controller has joined (default "
                            "30; a controller process that dies ends the run at once)")
        p.add_argument("--join-timeout", type=float, default=300.0, metavar="S",
                       help="lockstep: seconds the plant waits before the first step for every controller (an "
                            "--external ECU too) to join, naming whom it waits for (default 300)")
        p.add_argument("--connect-file", default=None, metavar="FILE.json",
                       help="with --external: write how your ECU connects to this JSON file once the bench waits "
                            "for it (per node: the bus URL, the python-can arguments, tag, accept_from; "
                            "docs/ecu.md), so that a script need not read the launcher's output")
        p.add_argument("--soc0", type=float, default=1.0, help="initial state of charge, 0..1 (default 1.0)")
        p.add_argument("--params", default=None, metavar="FILE.toml",
                       help="parameter overlay on the Klitsa set, for the plant and the built-in controllers "
                            "(docs/parameters.md)")
        p.add_argument("--formats", default="blf,log", metavar="LIST",
                       help="CAN log formats of the record, comma-separated: blf, log (candump), asc, mf4 (ASAM "
                            "MDF4, needs the mdf extra); default blf,log")
        p.add_argument("--faults", default=None, metavar="FILE",
                       help="fault scenario for the plant (JSON or TOML, timed events; docs/faults.md)")
        p.add_argument("--fmu", nargs="*", default=[], metavar="NODE=FILE.fmu",
                       help="run these controller nodes as co-simulation FMUs (`beips ctrl fmu`, needs the fmi "
                            "extra), e.g. DRV1_CTRL=drive.fmu")
        p.add_argument("--fmu-map", nargs="*", default=[], metavar="NODE=MAP.toml",
                       help="the signal <-> FMU variable map of an --fmu node (default: by name)")
        p.add_argument("--log-epoch", type=float, default=None, metavar="UNIX_S",
                       help="lockstep: the CAN log's time of sim time 0 (default: the run's wall-clock start, whole "
                            "seconds); the same value gives byte-identical logs of two runs; 0: sim time")
        p.add_argument("--vessel-dynamics", action="store_true",
                       help="integrate the hull (1 DOF, thesis eq. 4-2) instead of prescribing the profile's speed: "
                            "an ECU's thrust then shows in the vessel's motion")
        add_priority_argument(p, "`beips run` gives it to the plant, the built-in controllers and the telemetry "
                                 "node; the summary's timing.sched says whether it was applied. 0: normal "
                                 "priority. Default: 10 in real time, 0 in lockstep (deterministic at any speed: "
                                 "it needs no real-time priority, and the machine stays usable)", default=None)
        p.add_argument("--no-progress", action="store_true")

    _OPTIONS = (("profile", "--profile"), ("bus", "--bus"), ("mode", "--mode"), ("speed", "--speed"),
                ("rate", "--rate"), ("until", "--until"), ("record", "--record"), ("ack_timeout", "--ack-timeout"),
                ("join_timeout", "--join-timeout"), ("connect_file", "--connect-file"), ("soc0", "--soc0"),
                ("params", "--params"), ("formats", "--formats"), ("faults", "--faults"),
                ("log_epoch", "--log-epoch"), ("max_record_mb", "--max-record-mb"))
    _FLAGS = (("telemetry", "--no-telemetry", False), ("fast_path", "--no-fast-path", False),
              ("restart", "--restart", True),
              ("progress", "--no-progress", False), ("vessel_dynamics", "--vessel-dynamics", True),
              ("overwrite", "--overwrite", True))

    @classmethod
    def from_args(cls, args) -> "RunConfig":
        """The configuration of parsed `beips run` options, validated (ConfigError)."""
        cfg = cls(**fields_from_args(args, cls._OPTIONS, cls._FLAGS), external=tuple(args.external),
                  fmu=tuple(args.fmu), fmu_map=tuple(args.fmu_map),
                  rt_priority=args.rt_priority,
                  config_file=getattr(args, "config", None))
        cfg.validate()
        check_record_dir(cfg.record)
        return cfg

    def __post_init__(self):
        if self.rt_priority is None:
            self.rt_priority = default_rt_priority(self.mode)

    def validate(self) -> None:
        """Every check of the values, each child process's included (the plant's and every controller's
        configuration, the bus URL they open): ConfigError (one line) on the first that fails, before the
        launcher starts anything."""
        check_choices(self, self._OPTIONS, command_parser(self.add_arguments))
        check_number(self.rate, "--rate", 1.0, 10000.0, unit="Hz")
        check_number(self.max_record_mb, "--max-record-mb", 0.0, lo_open=True, unit="MB")
        if self.bus is not None:
            from rt.bus.urls import BusURLError, parse_bus_url
            try:
                parse_bus_url(self.bus)
            except BusURLError as exc:
                raise ConfigError(f"--bus: {exc}") from None
        if self.connect_file is not None and not self.external:
            raise ConfigError("--connect-file says how an --external ECU connects: give --external NODE too")
        if self.connect_file is not None and not Path(self.connect_file).resolve().parent.is_dir():
            raise ConfigError(f"--connect-file {self.connect_file}: no such directory "
                              f"{str(Path(self.connect_file).resolve().parent)!r}")
        self.fmu_nodes()
        if not 0 <= self.rt_priority <= 99:
            raise ConfigError(f"--rt-priority {self.rt_priority} outside 0..99")
        self.plant_config(self.bus or "zenoh:bench", Path(self.record or ".")).validate()
        for spec in registry.builtin():
            if spec.node not in self.external:
                self.ctrl_config(spec, self.bus or "zenoh:bench").validate()

    def plant_config(self, bus: str, record: Path, wait_log_s: float = 0.0):
        """The plant process of this run: `beips plant` with the run's options (rt/config/processes.py)."""
        from rt.timing.lockstep import plant_rate_hz
        return PlantNodeConfig.for_command(
            bus=bus, profile=self.profile, mode=self.mode, speed=self.speed,
            dt=1.0 / plant_rate_hz(self.mode, self.rate), record_dir=str(record), ack_timeout_s=self.ack_timeout,
            join_timeout_s=self.join_timeout,
            until=self.until, external=tuple(self.external), progress=self.progress, soc0=self.soc0,
            params=self.params, faults=self.faults, log_epoch=self.log_epoch, record_formats=tuple(f.strip() for f in self.formats.split(",") if f.strip()),
            dynamics="1dof" if self.vessel_dynamics else DEFAULT_DYNAMICS,
            rt_priority=self.rt_priority, wait_log_s=wait_log_s, print_summary=False)

    def fmu_nodes(self) -> dict[str, tuple[str, str | None]]:
        """node -> (FMU file, map file or None) of `--fmu` / `--fmu-map` (absolute paths); ConfigError."""
        from rt.timing.lockstep import CONTROLLER_NODES

        def pairs(items, opt):
            out = {}
            for item in items:
                node, eq, path = str(item).partition("=")
                if not eq or node not in CONTROLLER_NODES or not path:
                    raise ConfigError(f"{opt} {item!r}: expected NODE=FILE with NODE one of {', '.join(CONTROLLER_NODES)}")
                if not Path(path).is_file():
                    raise ConfigError(f"{opt} {item!r}: no such file {path!r}")
                if opt == "--fmu-map":                    # read bounded now, not by the node after the start
                    load_toml(path, f"--fmu-map {node}={path}")
                out[node] = str(Path(path).resolve())
            return out
        fmus, maps = pairs(self.fmu, "--fmu"), pairs(self.fmu_map, "--fmu-map")
        if set(maps) - set(fmus):
            raise ConfigError(f"--fmu-map for {', '.join(sorted(set(maps) - set(fmus)))} without --fmu")
        if set(fmus) & set(self.external):
            raise ConfigError(f"{', '.join(sorted(set(fmus) & set(self.external)))}: --fmu or --external, not both")
        return {n: (f, maps.get(n)) for n, f in fmus.items()}

    def ctrl_config(self, spec: registry.ControllerSpec, bus: str):
        """The process of a controller of this run (rt/config/processes.py): built-in, or an --fmu."""
        opts = dict(bus=bus, mode=self.mode, speed=self.speed, quiet=True, rt_priority=self.rt_priority)
        fmu = self.fmu_nodes().get(spec.node)
        if fmu is not None:
            faults = str(Path(self.faults).resolve()) if self.faults else None
            return CtrlConfig(kind="fmu", fmu=fmu[0], node=spec.node, map=fmu[1], faults=faults, **opts)
        return CtrlConfig.for_spec(spec, **opts, **({"params": self.params} if self.params else {}))


def check_params_on_can(spec, option: str = "--params") -> None:
    """ConfigError unless `spec` names a parameter set that loads and whose design fits the CAN database's
    frames (rt/contract/wiring.py `fits_can`): a bench behind the bus, or the plant FMU."""
    from rt.contract.wiring import fits_can
    p = check_params(spec, option)
    try:
        fits_can(p)
    except ValueError as exc:
        raise ConfigError(f"{option}: {exc}") from None
