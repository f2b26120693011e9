"""`beips run`: start the plant, the built-in controllers and the telemetry node as separate processes,
supervise them, shut down cleanly on Ctrl-C/SIGTERM, and write the run record and summary."""
from __future__ import annotations

import json
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rt import lockstep
from rt.procs import Supervisor, beips_argv, describe_exit

CONTROLLER_ARGS = {
    "CONV_CTRL": ["converter"],
    "CHG_CTRL": ["charger"],
    "DRV1_CTRL": ["drive", "--drive", "1"],
    "DRV2_CTRL": ["drive", "--drive", "2"],
}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# SCHED_FIFO priority of the plant, the built-in controllers and the telemetry node (`--rt-priority`; 0:
# normal). Measured side by side: tools/bench.py lockstep_zenoh vs lockstep_zenoh_normal_prio.
NODE_RT_PRIORITY = 10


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
    ack_timeout: float = 5.0
    progress: bool = True
    rt_priority: int = NODE_RT_PRIORITY
    extra_plant_args: list = field(default_factory=list)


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
                   mode: str | None = None, plant_dt_ms: float = lockstep.DEFAULT_PLANT_DT_MS) -> str:
    """The bus URL of a built-in controller. On the launcher's private Zenoh bus (`private_bus`) each
    controller publishes under its node name and receives only from the plant process (tag PLANT: status
    frames, SimClock and, unless HELM is external, the helm commands), so it never pays the receive cost
    of the other controllers' commands and acknowledges (rt/zenoh_can.py, source tags). In lockstep a
    controller that steps less often than the plant (the charger: 100 ms vs 10 ms) reads the plant's lane
    of its period instead: the same frames, one Zenoh sample per step it acts on instead of one per plant
    step (rt/zenoh_can.py, lanes; the plant opens them, rt/plant_node.py). A bus URL the user gave is used
    as it is."""
    if not private_bus:
        return node_url
    url = f"{node_url}&tag={node}"
    if "HELM" in external:
        return url
    lane = lockstep.lane_period_ms(node, plant_dt_ms) if mode == "lockstep" else None
    return f"{url}&lane={lane}" if lane else f"{url}&accept_from={PLANT_TAG}"


# The telemetry node is an observer. At normal priority it runs at nice +10: it yields the CPU to the plant
# and the controllers when they compete for it (median 8.0x vs 7.6x real time at nice 0, four pairs, session
# 4) and catches up in their idle time. With the nodes at SCHED_FIFO (the default) it gets their priority
# too: below them it would get only what they leave, fall ~40 % of the frames behind an LP1 run and lose
# them when the plant closes; at their priority it records every frame (`beips run --until 600`: 84 s vs
# 103 s with everything at normal priority). It records from t = 0: the plant waits for it to subscribe.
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
        plant_url, node_url = bus_urls(cfg.bus)
        self.plant_url, self.node_url = plant_url, node_url
        logs = self.record
        plant_args = ["plant", "--bus", plant_url, "--profile", cfg.profile, "--mode", cfg.mode,
                      "--speed", str(cfg.speed), "--record", str(self.record), "--ack-timeout", str(cfg.ack_timeout),
                      "--no-summary"]
        if cfg.rate:
            plant_args += ["--rate", str(cfg.rate)]
        if cfg.until is not None:
            plant_args += ["--until", str(cfg.until)]
        if cfg.external:
            plant_args += ["--external", *cfg.external]
        if not cfg.progress:
            plant_args.append("--no-progress")
        # the plant, the built-in controllers and the telemetry node at one SCHED_FIFO priority (where
        # permitted): none of them then preempts another, and together they preempt everything else on the
        # machine. The plant alone at SCHED_FIFO is slower than none (it preempts the controllers it waits
        # for); a telemetry node below them falls behind (see TELEMETRY_NICE).
        plant_args += ["--rt-priority", str(cfg.rt_priority)]
        telemetry = cfg.telemetry
        if telemetry:
            try:
                import rt.commands.telemetry  # noqa: F401
            except ModuleNotFoundError:
                telemetry = False
        if telemetry and cfg.bus is None:
            # on the private bus the telemetry node reads the plant's log stream, which carries only what is
            # sent after it subscribed: the plant waits for it (it starts at nice +10, importing Rerun)
            plant_args += ["--wait-log-reader", f"{TELEMETRY_JOIN_S:g}"]
        plant_args += list(cfg.extra_plant_args)
        # the plant listens first (it owns the Zenoh endpoint); the others connect to it
        self.sup.start("PLANT", beips_argv(*plant_args))
        time.sleep(0.3)
        if telemetry:
            # on the private bus the telemetry node reads the plant's batched log stream (the same
            # frames in the same order, rt/zenoh_can.py `stream="log"`) instead of every Zenoh sample
            tel_url = f"{node_url}&stream=log" if cfg.bus is None else node_url
            from rt.telemetry import optimize_budget_s
            rrd = str(self.record / "telemetry.rrd")
            # it compacts the .rrd at exit (about a minute for an LP1 run): wait for that
            self.sup.start("TELEMETRY", beips_argv("telemetry", "--bus", tel_url, "--save", rrd,
                                                   "--rt-priority", str(cfg.rt_priority)),
                           essential=False, log_path=str(logs / "telemetry.log"),
                           stop_timeout_s=lambda: 60.0 + optimize_budget_s(rrd), nice=TELEMETRY_NICE)
        for node, a in CONTROLLER_ARGS.items():
            if node in cfg.external:
                continue
            url = controller_url(node_url, node, private_bus=cfg.bus is None, external=tuple(cfg.external),
                                 mode=cfg.mode, plant_dt_ms=1000.0 / lockstep.plant_rate_hz(cfg.mode, cfg.rate))
            self.sup.start(node, beips_argv("ctrl", *a, "--bus", url, "--mode", cfg.mode,
                                            "--speed", str(cfg.speed), "--quiet",
                                            "--rt-priority", str(cfg.rt_priority)),
                           log_path=str(logs / f"{node.lower()}.log"))
        self.write_pids()
        if cfg.bus is None:
            ep = plant_url.split("listen=", 1)[1].split("&", 1)[0]
            self.echo(f"[launcher] fault control: beips fault --bus-control {ep} --channel bench inject KIND ...")

    def write_pids(self) -> None:
        """pids.json in the record directory: the plant's process-fault hook (`beips fault inject kill`)
        reads it to kill a controller (rt/faults.py)."""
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
                            rc = 1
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
            from rt.telemetry import optimize_budget_s
            self.echo(f"[launcher] TELEMETRY compacts {rrd} ({rrd.stat().st_size / 1e6:.0f} MB) before it "
                      f"exits, allowing up to {optimize_budget_s(str(rrd)):.0f} s (Ctrl-C: skip, keeping the "
                      f"unoptimized file)")

    def write_summary(self, rc: int) -> dict | None:
        from rt.summary import write_summary
        ps = self.record / "plant_summary.json"
        if not ps.exists():
            return None
        s = json.loads(ps.read_text())
        s["processes"] = {p.name: {"exit": None if p.returncode is None else describe_exit(p.returncode),
                                   "restarts": p.restarts} for p in self.sup.procs.values()}
        s["launcher_exit_status"] = rc
        if self.died:
            s.setdefault("faults", {})["processes_died"] = self.died
        s["record"] = {"dir": str(self.record), "can_blf": "can.blf", "can_log": "can.log"}
        if "TELEMETRY" in self.sup.procs and (self.record / "telemetry.rrd").exists():
            s["record"]["telemetry_rrd"] = "telemetry.rrd"
        write_summary(s, self.record)
        return s


def run(cfg: RunConfig, echo=print) -> int:
    from rt.summary import format_summary
    la = Launcher(cfg, echo=echo)
    echo(f"[launcher] profile {cfg.profile}, {cfg.mode}, bus {cfg.bus or 'zenoh (loopback, private port)'}, "
         f"record {la.record}")
    la.start()
    rc = la.supervise()
    s = la.write_summary(rc)
    if s is not None:
        echo(format_summary(s))
        files = ", ".join(v for k, v in s["record"].items() if k != "dir")
        echo(f"[launcher] record: {la.record}/summary.json, {files}")
    else:
        echo("[launcher] no plant summary was written")
        rc = rc or 1
    return rc
