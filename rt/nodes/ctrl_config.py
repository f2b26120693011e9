"""A controller process' configuration: one object holding everything `beips ctrl` takes.

    cfg = CtrlConfig.from_args(args)                          # `beips ctrl` options (add_arguments), validated
    cfg = registry.by_node("DRV2_CTRL").ctrl_config(bus=url, mode="lockstep", quiet=True)
    cfg.to_argv()       # ["ctrl", "drive", "--drive", "2", "--bus", url, "--mode", "lockstep", "--quiet"]
    cfg.spec            # its rt.nodes.registry entry: cfg.spec.make_adapter(cfg.params)

The dataclass defaults are the command line's.
"""
from __future__ import annotations

from dataclasses import dataclass

from rt.nodes import registry
from rt.nodes.config import (ConfigError, check_choices, check_number, check_params, command_parser, fields_from_args,
                             options_argv)


@dataclass
class CtrlConfig:
    kind: str                              # converter | charger | drive (rt.nodes.registry.KINDS) | fmu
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
    plausibility: bool = True              # check inputs against rt/nodes/plausibility.toml
    fmu: str | None = None                 # kind fmu: the co-simulation FMU (rt/nodes/fmu.py)
    node: str | None = None                # kind fmu: the controller node it plays (DRV1_CTRL, ...)
    map: str | None = None                 # kind fmu: signal <-> FMU variable map (TOML)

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
        from rt.timing.realtime import add_priority_argument
        add_priority_argument(parser, "`beips run` gives the plant, each built-in controller and the telemetry node "
                                      "the same priority. Default 0: normal priority")
        parser.add_argument("--fmu", default=None, metavar="FILE.fmu",
                            help="kind fmu: the co-simulation FMU (FMI 2.0/3.0) that computes the commands; `beips "
                                 "fmu info FILE` lists its variables (needs the fmi extra)")
        parser.add_argument("--node", default=None, metavar="NODE",
                            help="kind fmu: the controller node it plays: CONV_CTRL, CHG_CTRL, DRV1_CTRL, DRV2_CTRL")
        parser.add_argument("--map", default=None, metavar="MAP.toml",
                            help="kind fmu: [inputs] FMU input = \"Message.Signal\", [outputs] \"Message.Signal\" = "
                                 "FMU output or a constant (default: by name)")
        parser.add_argument("--no-plausibility", action="store_true",
                            help="do not check inputs against the physical plausibility rules of "
                                 "rt/nodes/plausibility.toml (rate limits, redundant signals, stuck values)")

    _OPTIONS = (("drive", "--drive"), ("bus", "--bus"), ("mode", "--mode"), ("speed", "--speed"),
                ("timeout", "--timeout"), ("start_timeout", "--start-timeout"), ("duration", "--duration"),
                ("params", "--params"), ("wait_peers", "--wait-peers"), ("rt_priority", "--rt-priority"),
                ("fmu", "--fmu"), ("node", "--node"), ("map", "--map"))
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

    @property
    def spec(self) -> registry.ControllerSpec:
        """Its entry of rt/nodes/registry.py (ConfigError if none)."""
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
            if self.fmu or self.node or self.map:
                raise ConfigError("--fmu, --node and --map are for `beips ctrl fmu`")
        check_choices(self, self._OPTIONS, command_parser(self.add_arguments))
        check_number(self.speed, "--speed", 0.0, 1000.0, lo_open=True)
        check_number(self.timeout, "--timeout", 0.0, lo_open=True, unit="s")
        check_number(self.start_timeout, "--start-timeout", 0.0, lo_open=True, unit="s")
        check_number(self.duration, "--duration", 0.0, lo_open=True, unit="s")
        check_number(self.wait_peers, "--wait-peers", 0.0, unit="s")
        check_params(self.params)
        if not 0 <= self.rt_priority <= 99:
            raise ConfigError(f"--rt-priority {self.rt_priority} outside 0..99")
