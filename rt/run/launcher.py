"""`beips run`: start the plant, the built-in controllers and the telemetry node as separate processes,
supervise them, shut down cleanly on Ctrl-C/SIGTERM, and write the run record and summary.

    cfg = RunConfig.from_args(args)          # `beips run` options (RunConfig.add_arguments), validated
    run(cfg)                                 # the exit status

The plant's and each controller's command line is the `to_argv()` of its configuration
(`RunConfig.plant_config`, `RunConfig.ctrl_config`; rt/nodes/plant_config.py, rt/nodes/ctrl_config.py), the
controllers those of rt/nodes/registry.py. Importing this module loads no DBC (`beips --help` reads
RunConfig.add_arguments).
"""
from __future__ import annotations

import json
import signal
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

from rt.nodes import registry
from plant.hull import DEFAULT_DYNAMICS
from rt.nodes.config import (ConfigError, check_choices, check_number, check_record_dir, command_parser,
                             fields_from_args)
from rt.run.supervisor import Supervisor, beips_argv, describe_exit


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# SCHED_FIFO priority of the plant, the built-in controllers and the telemetry node (`--rt-priority`; 0:
# normal). Measured side by side: tools/bench.py lockstep_zenoh vs lockstep_zenoh_normal_prio.
NODE_RT_PRIORITY = 10


# the example ECUs shipped in examples/ (docs/ecu.md), printed for the node they play
EXAMPLE_ECUS = {"DRV1_CTRL": "examples/ecu_drive1.py", "CHG_CTRL": "examples/ecu_charger.py"}

@dataclass
class RunConfig:
    profile: str = "LP1"
    bus: str | None = None            # None: a private Zenoh bench on loopback
    mode: str = "lockstep"
    speed: float = 1.0
    rate: float | None = None
    external: tuple = ()
    record: str | None = None
    until: float | None = None
    telemetry: bool = True
    restart: bool = False
    ack_timeout: float = 30.0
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
    rt_priority: int = NODE_RT_PRIORITY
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
                       help="record directory (default runs/<time>-<profile>)")
        p.add_argument("--no-telemetry", action="store_true", help="do not start the telemetry node")
        p.add_argument("--restart", action="store_true", help="restart a controller process that dies")
        p.add_argument("--ack-timeout", type=float, default=30.0,
                       help="lockstep: seconds to wait for an acknowledge once every controller has joined (default "
                            "30; a controller process that dies ends the run at once)")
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
        from rt.timing.realtime import add_priority_argument
        add_priority_argument(p, "`beips run` gives it to the plant, the built-in controllers and the telemetry "
                                 "node; the summary's timing.sched says whether it was applied. 0: normal "
                                 "priority. Default 10 (docs/benchmarks.md: lockstep runs faster with every node "
                                 "at SCHED_FIFO)", default=None)
        p.add_argument("--no-progress", action="store_true")

    _OPTIONS = (("profile", "--profile"), ("bus", "--bus"), ("mode", "--mode"), ("speed", "--speed"),
                ("rate", "--rate"), ("until", "--until"), ("record", "--record"), ("ack_timeout", "--ack-timeout"),
                ("soc0", "--soc0"), ("params", "--params"), ("formats", "--formats"), ("faults", "--faults"),
                ("log_epoch", "--log-epoch"))
    _FLAGS = (("telemetry", "--no-telemetry", False), ("restart", "--restart", True),
              ("progress", "--no-progress", False), ("vessel_dynamics", "--vessel-dynamics", True))

    @classmethod
    def from_args(cls, args) -> "RunConfig":
        """The configuration of parsed `beips run` options, validated (ConfigError)."""
        cfg = cls(**fields_from_args(args, cls._OPTIONS, cls._FLAGS), external=tuple(args.external),
                  fmu=tuple(args.fmu), fmu_map=tuple(args.fmu_map),
                  rt_priority=NODE_RT_PRIORITY if args.rt_priority is None else args.rt_priority,
                  config_file=getattr(args, "config", None))
        cfg.validate()
        check_record_dir(cfg.record)
        return cfg

    def validate(self) -> None:
        """Every check of the values, the plant's included; ConfigError (one line) on the first that fails."""
        check_choices(self, self._OPTIONS, command_parser(self.add_arguments))
        check_number(self.rate, "--rate", 1.0, 10000.0, unit="Hz")
        self.fmu_nodes()
        if not 0 <= self.rt_priority <= 99:
            raise ConfigError(f"--rt-priority {self.rt_priority} outside 0..99")
        self.plant_config(self.bus or "zenoh:bench", Path(self.record or ".")).validate()

    def plant_config(self, bus: str, record: Path, wait_log_s: float = 0.0):
        """The plant process of this run: `beips plant` with the run's options (rt/nodes/plant_config.py)."""
        from rt.nodes.plant_config import PlantNodeConfig
        from rt.timing.lockstep import plant_rate_hz
        return PlantNodeConfig.for_command(
            bus=bus, profile=self.profile, mode=self.mode, speed=self.speed,
            dt=1.0 / plant_rate_hz(self.mode, self.rate), record_dir=str(record), ack_timeout_s=self.ack_timeout,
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
                out[node] = str(Path(path).resolve())
            return out
        fmus, maps = pairs(self.fmu, "--fmu"), pairs(self.fmu_map, "--fmu-map")
        if set(maps) - set(fmus):
            raise ConfigError(f"--fmu-map for {', '.join(sorted(set(maps) - set(fmus)))} without --fmu")
        if set(fmus) & set(self.external):
            raise ConfigError(f"{', '.join(sorted(set(fmus) & set(self.external)))}: --fmu or --external, not both")
        return {n: (f, maps.get(n)) for n, f in fmus.items()}

    def ctrl_config(self, spec: registry.ControllerSpec, bus: str):
        """The process of a controller of this run (rt/nodes/ctrl_config.py): built-in, or an --fmu."""
        opts = dict(bus=bus, mode=self.mode, speed=self.speed, quiet=True, rt_priority=self.rt_priority)
        fmu = self.fmu_nodes().get(spec.node)
        if fmu is not None:
            from rt.nodes.ctrl_config import CtrlConfig
            return CtrlConfig(kind="fmu", fmu=fmu[0], node=spec.node, map=fmu[1], **opts)
        return spec.ctrl_config(**opts, **({"params": self.params} if self.params else {}))


PLANT_TAG = "PLANT"


def bus_urls(bus: str | None) -> tuple[str, str]:
    """(plant URL, others URL). Default: Zenoh on a free loopback port, the plant listening and publishing
    under the source tag PLANT (see `controller_url`)."""
    if bus is None:
        port = free_port()
        return (f"zenoh:bench?listen=tcp/127.0.0.1:{port}&tag={PLANT_TAG}",
                f"zenoh:bench?connect=tcp/127.0.0.1:{port}")
    return bus, bus


def controller_url(node_url: str, node: str, *, private_bus: bool, external: tuple = (),
                   mode: str | None = None, plant_dt_ms: float | None = None) -> str:
    """The bus URL of a built-in controller. On the launcher's private Zenoh bus (`private_bus`) each
    controller publishes under its node name and receives only from the plant process (tag PLANT: status
    frames, SimClock and, unless HELM is external, the helm commands), so it never pays the receive cost
    of the other controllers' commands and acknowledges (rt/bus/zenoh/bus.py, source tags). In lockstep a
    controller that steps less often than the plant (the charger: 100 ms vs 10 ms) reads the plant's lane
    of its period instead: the same frames, one Zenoh sample per step it acts on instead of one per plant
    step (rt/bus/zenoh/bus.py, lanes; the plant opens them, rt/nodes/plant.py). A bus URL the user gave is used
    as it is. `plant_dt_ms`: the plant step (default rt.timing.lockstep.DEFAULT_PLANT_DT_MS)."""
    from rt.timing import lockstep
    if not private_bus:
        return node_url
    url = f"{node_url}&tag={node}"
    if "HELM" in external:
        return url
    plant_dt_ms = lockstep.DEFAULT_PLANT_DT_MS if plant_dt_ms is None else plant_dt_ms
    lane = lockstep.lane_period_ms(node, plant_dt_ms) if mode == "lockstep" else None
    return f"{url}&lane={lane}" if lane else f"{url}&accept_from={PLANT_TAG}"


# The telemetry node is an observer. At normal priority it runs at nice +10: it yields the CPU to the plant
# and the controllers when they compete for it and catches up in their idle time. With the nodes at
# SCHED_FIFO (the default) it gets their priority too: below them it would get only what they leave, fall
# behind an LP1 run and lose frames when the plant closes; at their priority it records every frame
# (docs/benchmarks.md). It records from t = 0: the plant waits for it to subscribe.
TELEMETRY_NICE = 10
TELEMETRY_JOIN_S = 120.0    # how long the plant waits for it to subscribe to the log stream (Rerun import)


class Launcher:
    def __init__(self, cfg: RunConfig, echo=print):
        self.cfg = cfg
        self.echo = echo
        self.sup = Supervisor(echo=echo, stop_timeout_s=60.0)
        self.record = Path(cfg.record or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-{cfg.profile}")
        self.record.mkdir(parents=True, exist_ok=True)
        self._stop = False
        self._stopping = False
        self.died: list[str] = []

    def _on_signal(self, signum, frame):
        if self._stopping:     # a second Ctrl-C / SIGTERM while the nodes finish: tell them to hurry
            self.sup.signal_all(signal.SIGTERM)   # (the telemetry node then keeps its unoptimized .rrd)
        self._stop = True

    def start(self) -> None:
        cfg = self.cfg
        if cfg.config_file:          # the record says how the run was configured
            import shutil
            shutil.copyfile(cfg.config_file, self.record / "run_config.toml")
        plant_url, node_url = bus_urls(cfg.bus)
        self.plant_url, self.node_url = plant_url, node_url
        logs = self.record
        telemetry = cfg.telemetry
        if telemetry:
            try:
                import rt.telemetry.node  # noqa: F401 - needs rerun-sdk
            except ModuleNotFoundError:
                telemetry = False
        # on the private bus the telemetry node reads the plant's log stream, which carries only what is sent
        # after it subscribed: the plant waits for it (it starts at nice +10, importing Rerun). The plant, the
        # built-in controllers and the telemetry node run at one SCHED_FIFO priority (where permitted): none
        # of them then preempts another, and together they preempt everything else on the machine. The plant
        # alone at SCHED_FIFO is slower than none (it preempts the controllers it waits for); a telemetry node
        # below them falls behind (see TELEMETRY_NICE).
        plant = cfg.plant_config(plant_url, self.record,
                                 wait_log_s=TELEMETRY_JOIN_S if telemetry and cfg.bus is None else 0.0)
        # the plant listens first (it owns the Zenoh endpoint); the others connect to it
        self.sup.start("PLANT", beips_argv(*plant.to_argv(), *cfg.extra_plant_args))
        time.sleep(0.3)
        if telemetry:
            # on the private bus the telemetry node reads the plant's batched log stream (the same
            # frames in the same order, rt/bus/zenoh/bus.py `stream="log"`) instead of every Zenoh sample
            tel_url = f"{node_url}&stream=log" if cfg.bus is None else node_url
            from rt.telemetry.sinks import optimize_budget_s
            rrd = str(self.record / "telemetry.rrd")
            # it compacts the .rrd at exit (about a minute for an LP1 run): wait for that
            from rt.nodes.live_params import EVENTS_FILE
            self.sup.start("TELEMETRY", beips_argv("telemetry", "--bus", tel_url, "--save", rrd,
                                                   "--events", str(self.record / EVENTS_FILE),
                                                   "--rt-priority", str(cfg.rt_priority)),
                           essential=False, log_path=str(logs / "telemetry.log"),
                           stop_timeout_s=lambda: 60.0 + optimize_budget_s(rrd), nice=TELEMETRY_NICE)
        for spec in registry.builtin():
            if spec.node in cfg.external:
                continue
            url = controller_url(node_url, spec.node, private_bus=cfg.bus is None, external=tuple(cfg.external),
                                 mode=cfg.mode, plant_dt_ms=plant.dt * 1000.0)
            self.sup.start(spec.node, beips_argv(*cfg.ctrl_config(spec, url).to_argv()),
                           log_path=str(logs / f"{spec.node.lower()}.log"))
        self.write_pids()
        if cfg.external:
            self.say_external(node_url)
        if cfg.bus is None:
            ep = plant_url.split("listen=", 1)[1].split("&", 1)[0]
            self.echo(f"[launcher] fault control: beips fault --bus-control {ep} --channel bench inject KIND ...")

    def say_external(self, node_url: str) -> None:
        """Where an external ECU connects (docs/ecu.md); the plant then prints whom it waits for."""
        nodes = ", ".join(self.cfg.external)
        if self.cfg.rt_priority > 0 and self.cfg.mode == "realtime":
            # the bench's nodes preempt everything at normal priority: an ECU process there gets only what
            # they leave, and on a busy machine its commands time out (docs/ecu.md)
            self.echo(f"[launcher] the bench runs at SCHED_FIFO priority {self.cfg.rt_priority}: run your ECU at "
                      f"the same priority (e.g. `chrt -f {self.cfg.rt_priority} python my_ecu.py`), or start "
                      f"the bench with --rt-priority 0, or its commands may time out on a busy machine")
        if self.cfg.bus is not None:
            self.echo(f"[launcher] {nodes} left to your ECU: connect it to the bus {self.cfg.bus}")
            return
        ep = node_url.split("connect=", 1)[1].split("&", 1)[0]
        self.echo(f"[launcher] {nodes} left to your ECU: connect it to zenoh channel 'bench' at {ep}")
        for tag in self.cfg.external:     # this bus takes a node's frames only from its tag: its DBC name
            self.echo(f"[launcher]   {tag}: python-can can.Bus(interface=\"zenoh\", channel=\"bench\", "
                      f"connect=[\"{ep}\"], tag=\"{tag}\")")
            self.echo(f"[launcher]   {tag} on a real CAN interface: beips gateway --a \"{node_url}&tag={tag}\" "
                      f"--b socketcan:can0")
        for tag in self.cfg.external:
            ex = EXAMPLE_ECUS.get(tag)
            if ex:
                self.echo(f"[launcher]   the example ECU ({tag}): python {ex} --channel bench --connect {ep} --tag {tag}")

    def write_pids(self) -> None:
        """pids.json in the record directory: the plant's process-fault hook (`beips fault inject kill`)
        reads it to kill a controller (rt/nodes/faults/control.py)."""
        pids = {p.name: p.popen.pid for p in self.sup.procs.values() if p.popen is not None}
        tmp = self.record / "pids.json.tmp"
        tmp.write_text(json.dumps(pids))
        tmp.replace(self.record / "pids.json")

    def supervise(self) -> int:
        old_int = signal.signal(signal.SIGINT, self._on_signal)
        old_term = signal.signal(signal.SIGTERM, self._on_signal)
        rc = 0
        try:
            while True:
                if self._stop:
                    self.echo("[launcher] stopping (signal)")
                    break
                ended = self.sup.poll()
                plant_done = False
                for p in ended:
                    if p.name == "PLANT":
                        plant_done = True
                        if p.returncode != 0:
                            self.echo(f"[launcher] PLANT failed: {describe_exit(p.returncode)}")
                            rc = 1
                    else:
                        self.echo(f"[launcher] {p.name} died: {describe_exit(p.returncode)}")
                        self.died.append(f"{p.name}: {describe_exit(p.returncode)}")
                        if self.cfg.restart and p.essential:
                            self.echo(f"[launcher] restarting {p.name}")
                            self.sup.restart(p.name)
                            self.write_pids()
                        elif p.essential:
                            # the run cannot go on without it: stop the plant now instead of letting it
                            # wait out its acknowledge timeout (its summary then says "stopped")
                            rc = 1
                            self.echo(f"[launcher] stopping the run: {p.name} is gone (--restart restarts it)")
                            plant = self.sup.procs.get("PLANT")
                            if plant is not None and plant.popen is not None and plant.popen.poll() is None:
                                plant.popen.send_signal(signal.SIGTERM)
                if plant_done:
                    break
                time.sleep(0.2)
        finally:
            self._stopping = True
            self._say_telemetry_compacts()
            self.sup.stop_all(order=["PLANT"])
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
        for p in self.sup.procs.values():
            if p.name != "PLANT" and p.essential and p.returncode not in (0, -signal.SIGTERM, None) \
                    and not self.cfg.restart and f"{p.name}: {describe_exit(p.returncode)}" not in self.died:
                self.echo(f"[launcher] {p.name} ended with {describe_exit(p.returncode)}")
                rc = 1
        if self._stop:
            rc = rc or 130
        return rc

    def _say_telemetry_compacts(self) -> None:
        rrd = self.record / "telemetry.rrd"
        if "TELEMETRY" in self.sup.procs and self.sup.alive("TELEMETRY") and rrd.exists():
            from rt.telemetry.sinks import optimize_budget_s
            self.echo(f"[launcher] TELEMETRY compacts {rrd} ({rrd.stat().st_size / 1e6:.0f} MB) before it "
                      f"exits, allowing up to {optimize_budget_s(str(rrd)):.0f} s (Ctrl-C: skip, keeping the "
                      f"unoptimized file)")

    def write_summary(self, rc: int) -> dict | None:
        from rt.run.summary import write_summary
        ps = self.record / "plant_summary.json"
        plant = self.sup.procs.get("PLANT")
        if ps.exists():
            s = json.loads(ps.read_text())
        else:
            # the plant wrote nothing (killed, crashed): the record still says what happened
            if plant is None or plant.returncode in (0, None):
                return None
            from rt.run.crashlog import crash_figures
            s = {"profile": self.cfg.profile, "exit": f"plant died: {describe_exit(plant.returncode)}",
                 "faults": {}, "partial": "the plant wrote no summary: its accounting is lost"}
            log = crash_figures(self.record)
            if log is not None:
                s["from_can_log"] = log
                s["partial"] += (f"; from {log['log']}: sim time {log['sim_time_s']} s, battery "
                                 f"{log['battery_energy_kwh']} kWh, SOC {log['soc_first']} -> {log['soc_last']}")
        s["processes"] = {p.name: {"exit": None if p.returncode is None else describe_exit(p.returncode),
                                   "restarts": p.restarts} for p in self.sup.procs.values()}
        s["launcher_exit_status"] = rc
        if self.died:
            s.setdefault("faults", {})["processes_died"] = self.died
        f = s.get("faults") or {}
        if self.cfg.external and self.cfg.mode == "realtime" and self.cfg.rt_priority > 0 and \
                f.get("command_timeouts"):
            f["external_starved"] = (f"{f['command_timeouts']} command timeout(s) with {', '.join(self.cfg.external)} "
                                     f"left to an external ECU while the bench ran at SCHED_FIFO priority "
                                     f"{self.cfg.rt_priority}: an ECU at normal priority gets only the CPU the "
                                     f"bench leaves - run it with `chrt -f {self.cfg.rt_priority}` (docs/ecu.md)")
        s["record"] = {"dir": str(self.record), "can_blf": "can.blf", "can_log": "can.log"}
        if self.cfg.config_file:
            s["record"]["run_config"] = "run_config.toml"
        if "TELEMETRY" in self.sup.procs and (self.record / "telemetry.rrd").exists():
            s["record"]["telemetry_rrd"] = "telemetry.rrd"
        write_summary(s, self.record)
        return s


def run(cfg: RunConfig, echo=print) -> int:
    from rt.run.summary import format_summary
    la = Launcher(cfg, echo=echo)
    echo(f"[launcher] profile {cfg.profile}, {cfg.mode}, bus {cfg.bus or 'zenoh (loopback, private port)'}, "
         f"record {la.record}")
    la.start()
    rc = la.supervise()
    s = la.write_summary(rc)
    if s is not None and "energy_kwh" not in s:
        echo(f"[launcher] {s['exit']}; record: {la.record}/summary.json ({s['partial']})")
        rc = rc or 1
    elif s is not None:
        echo(format_summary(s))
        files = ", ".join(v for k, v in s["record"].items() if k != "dir")
        echo(f"[launcher] record: {la.record}/summary.json, {files}")
    else:
        echo("[launcher] no plant summary was written")
        rc = rc or 1
    return rc
