"""`beips run`: start the plant, the built-in controllers and the telemetry node as separate processes,
supervise them, shut down cleanly on Ctrl-C/SIGTERM, and write the run record and summary.

    cfg = RunConfig.from_args(args)          # rt/config/processes.py: `beips run` options, validated
    run(cfg)                                 # the exit status

The plant's and each controller's command line is the `to_argv()` of its configuration
(`RunConfig.plant_config`, `RunConfig.ctrl_config`; rt/config/processes.py), the controllers those of
rt/contract/registry.py. Importing this module loads no DBC.
"""
from __future__ import annotations

import json
import signal
import socket
import time
from pathlib import Path

from rt.bench.supervisor import Supervisor, beips_argv, describe_exit
from rt.config.processes import RunConfig
from rt.contract import registry


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# the example ECUs shipped in examples/ (docs/ecu.md), printed for the node they play
EXAMPLE_ECUS = {"DRV1_CTRL": "examples/ecu_drive1.py", "CHG_CTRL": "examples/ecu_charger.py",
                "CONV_CTRL": "examples/ecu_converter.py"}

PLANT_TAG = "PLANT"


def bus_urls(bus: str | None, local: str | None = None) -> tuple[str, str]:
    """(plant URL, others URL). Default: Zenoh on a free loopback port, the plant listening and publishing
    under the source tag PLANT (see `controller_url`); with `local` (a Unix socket path, `local_dir()`) the
    plant is the hub of the local fast path there (rt/bus/zenoh/local.py), which `controller_url` joins."""
    if bus is None:
        port = free_port()
        hub = f"&local={local}" if local else ""
        return (f"zenoh:bench?listen=tcp/127.0.0.1:{port}&tag={PLANT_TAG}{hub}",
                f"zenoh:bench?connect=tcp/127.0.0.1:{port}")
    return bus, bus


def local_dir() -> Path:
    """A new private directory (mode 0700) for the local fast path's socket of one bench; the caller removes
    it. A short path: a Unix socket's name has at most 107 bytes."""
    import tempfile
    return Path(tempfile.mkdtemp(prefix="beips-bus-"))


def controller_url(node_url: str, node: str, *, private_bus: bool, external: tuple = (),
                   mode: str | None = None, plant_dt_ms: float | None = None, local: str | None = None) -> str:
    """The bus URL of a built-in controller. On the launcher's private Zenoh bus (`private_bus`) each
    controller publishes under its node name and receives only from the plant process (tag PLANT: status
    frames, SimClock and, unless HELM is external, the helm commands), so it never pays the receive cost
    of the other controllers' commands and acknowledges (rt/bus/zenoh/bus.py, source tags). In lockstep a
    controller that steps less often than the plant (the charger: 100 ms vs 10 ms) reads the plant's lane
    of its period instead: the same frames, one Zenoh sample per step it acts on instead of one per plant
    step (rt/bus/zenoh/bus.py, lanes; the plant opens them, rt/nodes/plant/node.py). With `local` (the
    socket of the plant's local fast path) its frames with the plant go over that socket instead of Zenoh.
    A bus URL the user gave is used as it is. `plant_dt_ms`: the plant step (default
    rt.timing.lockstep.DEFAULT_PLANT_DT_MS)."""
    from rt.timing import lockstep
    if not private_bus:
        return node_url
    url = f"{node_url}&tag={node}" + (f"&local={local}" if local else "")
    if "HELM" in external:
        return url
    plant_dt_ms = lockstep.DEFAULT_PLANT_DT_MS if plant_dt_ms is None else plant_dt_ms
    lane = lockstep.lane_period_ms(node, plant_dt_ms) if mode == "lockstep" else None
    return f"{url}&lane={lane}" if lane else f"{url}&accept_from={PLANT_TAG}"


def external_connections(cfg: RunConfig, node_url: str) -> dict[str, dict]:
    """Per --external node, how it connects: `bus` (a bus URL for `beips gateway`, `beips ctrl`), `can_bus`
    (the python-can keyword arguments), `tag` and `accept_from` (None on a bus the user gave: as given).
    On the private bus a node publishes under its DBC name and takes only the plant's frames (and the
    helm's, when HELM is external too), as the built-in controllers do."""
    from rt.bus.urls import parse_bus_url
    out = {}
    for node in cfg.external:
        if cfg.bus is not None:
            url, tag, accept = cfg.bus, None, None
        else:
            tag = node
            accept = [PLANT_TAG] + (["HELM"] if "HELM" in cfg.external and node != "HELM" else [])
            if node == "HELM":
                accept = None             # the helm reads the controllers' frames too (faults, acknowledges)
            url = f"{node_url}&tag={tag}" + (f"&accept_from={','.join(accept)}" if accept else "")
        spec = parse_bus_url(url)
        out[node] = {"node": node, "bus": url, "can_bus": spec.kwargs(), "tag": tag, "accept_from": accept}
    return out


def write_connect_file(path: Path, info: dict[str, dict], record: Path) -> None:
    """The --connect-file: {"version": 1, "record": DIR, "nodes": {NODE: {...}}}, written whole (a reader
    never sees half a file)."""
    doc = {"version": 1, "record": str(record), "nodes": info}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(path)


# The telemetry node is an observer. At normal priority it runs at nice +10: it yields the CPU to the plant
# and the controllers when they compete for it and catches up in their idle time. With the nodes at
# SCHED_FIFO (the default) it gets their priority too: below them it would get only what they leave, fall
# behind an LP1 run and lose frames when the plant closes; at their priority it records every frame
# (docs/benchmarks.md). It records from t = 0: the plant waits for it to subscribe.
TELEMETRY_NICE = 10
TELEMETRY_JOIN_S = 120.0    # how long the plant waits for it to subscribe to the log stream (Rerun import)
# Ctrl-C / SIGTERM to the launcher: every process gets SIGTERM (the telemetry node SIGINT too: it skips
# its compaction) and STOP_S to end before SIGKILL; reading a killed plant's CAN log for the summary gets
# what is left of STOP_TOTAL_S after the signal. The launcher is gone within 5 s in every state
# (tests/integration/test_stop.py, beside CPU hogs).
# The launcher runs at the nodes' SCHED_FIFO priority (where permitted) so that nodes keeping every core
# busy - its own, or another bench's - cannot starve it of the moment it needs to stop them.
STOP_S = 2.0
STOP_TOTAL_S = 3.0


INCOMPLETE = "incomplete"       # the `exit` of the summary written at the start (rt/cli/plant.py: the same)
SIZE_CHECK_S = 1.0              # how often the record's size is measured against --max-record-mb


class Launcher:
    def __init__(self, cfg: RunConfig, echo=print):
        self.cfg = cfg
        self.echo = echo
        self.sup = Supervisor(echo=echo, stop_timeout_s=60.0)
        self.record = Path(cfg.record or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-{cfg.profile}")
        self.summary_file = None        # summary.json, written at the start with its room (ReservedFile)
        self._stop = False
        self._stopping = False
        self._kills = None                 # the launcher's end of the plant's kill channel
        self._t_signal: float | None = None      # when the first Ctrl-C / SIGTERM came
        self.died: list[str] = []
        self.local: Path | None = None      # the private directory of the local fast path's socket
        self.stop_reason: str | None = None     # why the launcher ended the run (a dead node, the size cap)

    def prepare_record(self) -> None:
        """The record directory: refused if it holds a previous record (cleared with --overwrite), then
        summary.json written at once - saying the run has not finished, which stays true if the launcher is
        killed - with the room its final content needs on a full disk. ConfigError (exit 2) if it cannot."""
        import os

        from rt.base.check import ConfigError
        from rt.base.storage import ReservedFile, StorageError, prepare_record_dir
        cfg = self.cfg
        prepare_record_dir(self.record, overwrite=cfg.overwrite)
        placeholder = {"exit": INCOMPLETE, "exit_detail": (
            "the run has not finished writing its record: it is still running, or the launcher was killed (then "
            "plant_summary.json and the CAN log tell how far it got)"), "profile": cfg.profile,
            "launcher_pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "record": {"dir": str(self.record)}}
        try:
            self.summary_file = ReservedFile(self.record / "summary.json", placeholder)
            if cfg.config_file:          # the record says how the run was configured
                import shutil
                shutil.copyfile(cfg.config_file, self.record / "run_config.toml")
        except (StorageError, OSError) as exc:
            raise ConfigError(f"--record {self.record}: cannot write there: {StorageError.of(self.record, exc)}") \
                from None

    def _on_signal(self, signum, frame):
        if self._t_signal is None:
            self._t_signal = time.monotonic()
        if self._stopping:     # a second Ctrl-C / SIGTERM while the nodes finish: tell them to hurry
            self.sup.signal_all(signal.SIGTERM)   # (the telemetry node then keeps its unoptimized .rrd)
        self._stop = True

    def start(self) -> None:
        cfg = self.cfg
        if self.summary_file is None:
            self.prepare_record()
        if cfg.bus is None and cfg.fast_path:
            self.local = local_dir()           # the local fast path's socket (removed by `cleanup`)
        plant_url, node_url = bus_urls(cfg.bus, str(self.local / "bus.sock") if self.local else None)
        self.plant_url, self.node_url = plant_url, node_url
        logs = self.record
        telemetry = cfg.telemetry
        if telemetry:                # it needs rerun-sdk (looked for, not imported: the launcher stays light)
            import importlib.util
            telemetry = importlib.util.find_spec("rerun") is not None
        # on the private bus the telemetry node reads the plant's log stream, which carries only what is sent
        # after it subscribed: the plant waits for it (it starts at nice +10, importing Rerun). The plant, the
        # built-in controllers and the telemetry node run at one priority, `--rt-priority` (normal in
        # lockstep by default, SCHED_FIFO where permitted in real time): none of them then preempts another.
        # The plant alone at SCHED_FIFO is slower than none (it preempts the controllers it waits for).
        plant = cfg.plant_config(plant_url, self.record,
                                 wait_log_s=TELEMETRY_JOIN_S if telemetry and cfg.bus is None else 0.0)
        # the plant listens first (it owns the Zenoh endpoint); the others connect to it
        self._start_plant(plant)
        time.sleep(0.3)
        if telemetry:
            # on the private bus the telemetry node reads the plant's batched log stream (the same
            # frames in the same order, rt/bus/zenoh/bus.py `stream="log"`) instead of every Zenoh sample
            tel_url = f"{node_url}&stream=log" if cfg.bus is None else node_url
            from rt.telemetry.sinks import optimize_budget_s
            rrd = str(self.record / "telemetry.rrd")
            # it compacts the .rrd at exit (about a minute for an LP1 run): wait for that
            from rt.nodes.plant.live_params import EVENTS_FILE
            self.sup.start("TELEMETRY", beips_argv("telemetry", "--bus", tel_url, "--save", rrd,
                                                   "--events", str(self.record / EVENTS_FILE),
                                                   "--rt-priority", str(cfg.rt_priority), "--stats"),
                           essential=False, log_path=str(logs / "telemetry.log"),
                           stop_timeout_s=lambda: 60.0 + optimize_budget_s(rrd), nice=TELEMETRY_NICE)
        for spec in registry.builtin():
            if spec.node in cfg.external:
                continue
            url = controller_url(node_url, spec.node, private_bus=cfg.bus is None, external=tuple(cfg.external),
                                 mode=cfg.mode, plant_dt_ms=plant.dt * 1000.0,
                                 local=str(self.local / "bus.sock") if self.local else None)
            self.sup.start(spec.node, beips_argv(*cfg.ctrl_config(spec, url).to_argv()),
                           log_path=str(logs / f"{spec.node.lower()}.log"))
        self.write_pids()
        if cfg.external:
            self.say_external(node_url)
        if cfg.bus is None:
            from rt.control.token import TOKEN_FILE
            ep = plant_url.split("listen=", 1)[1].split("&", 1)[0]
            self.echo(f"[launcher] fault control: beips fault --bus-control {ep} --channel bench "
                      f"--token-file {self.record / TOKEN_FILE} inject KIND ...")

    def say_external(self, node_url: str) -> None:
        """Where an external ECU connects (docs/ecu.md), printed and, with --connect-file, written as JSON;
        the plant then prints whom it waits for."""
        nodes = ", ".join(self.cfg.external)
        if self.cfg.rt_priority > 0 and self.cfg.mode == "realtime":
            # the bench's nodes preempt everything at normal priority: an ECU process there gets only what
            # they leave, and on a busy machine its commands time out (docs/ecu.md)
            self.echo(f"[launcher] the bench runs at SCHED_FIFO priority {self.cfg.rt_priority}: run your ECU at "
                      f"the same priority (e.g. `chrt -f {self.cfg.rt_priority} python my_ecu.py`), or start "
                      f"the bench with --rt-priority 0, or its commands may time out on a busy machine")
        info = external_connections(self.cfg, node_url)
        if self.cfg.connect_file:
            write_connect_file(Path(self.cfg.connect_file), info, self.record)
        if self.cfg.bus is not None:
            self.echo(f"[launcher] {nodes} left to your ECU: connect it to the bus {self.cfg.bus}")
            return
        ep = info[self.cfg.external[0]]["can_bus"]["connect"][0]
        self.echo(f"[launcher] {nodes} left to your ECU: connect it to zenoh channel 'bench' at {ep}")
        for tag, c in info.items():       # this bus takes a node's frames only from its tag: its DBC name
            kw = ", ".join(f"{k}={json.dumps(v)}" for k, v in c["can_bus"].items())
            self.echo(f"[launcher]   {tag}: python-can can.Bus({kw})")
            self.echo(f"[launcher]   {tag} on a real CAN interface: beips gateway --a \"{c['bus']}\" --b socketcan:can0")
        for tag in self.cfg.external:
            ex = EXAMPLE_ECUS.get(tag)
            if ex:
                self.echo(f"[launcher]   the example ECU ({tag}): python {ex} --channel bench --connect {ep} --tag {tag}")

    def _start_plant(self, plant) -> None:
        """Start the plant process with the launcher's kill channel, and answer its kill requests (a `kill`
        fault) on a thread: only processes this launcher started, signalled through their Popen, never a
        PID read from a file (rt/faults/processes.py)."""
        import threading

        from rt.faults.processes import KILL_FD_ENV, kill_channel, serve_kills
        self._kills, theirs = kill_channel()
        try:
            self.sup.start("PLANT", beips_argv(*plant.to_argv(), *self.cfg.extra_plant_args),
                           env={KILL_FD_ENV: str(theirs.fileno())}, pass_fds=(theirs.fileno(),))
        finally:
            theirs.close()
        threading.Thread(target=serve_kills, args=(self._kills, lambda: dict(self.sup.procs)),
                         name="kill-channel", daemon=True).start()

    def write_pids(self) -> None:
        """pids.json in the record directory: the process ids of the run, for the user (and the tests) to
        look at. The bench never reads it: a `kill` fault goes through the launcher (`_start_plant`)."""
        from rt.base.storage import StorageError, write_json
        pids = {p.name: p.popen.pid for p in self.sup.procs.values() if p.popen is not None}
        try:
            write_json(self.record / "pids.json", pids)
        except StorageError as exc:         # the kill hook then finds no (new) pid: said, the run goes on
            self.echo(f"[launcher] {exc}")

    def catch_signals(self):
        """Ctrl-C / SIGTERM from now on stop the run (`supervise` acts on them; a signal during `start`
        stops it as soon as supervision begins). Returns the previous handlers (`restore_signals`)."""
        return signal.signal(signal.SIGINT, self._on_signal), signal.signal(signal.SIGTERM, self._on_signal)

    @staticmethod
    def restore_signals(old) -> None:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])

    def stop_started(self) -> None:
        """A start that failed half-way: stop what it started, as on Ctrl-C."""
        self._stopping = True
        self.sup.stop_all(order=["PLANT"], within_s=STOP_S, hurry=("TELEMETRY",))

    def supervise(self) -> int:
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
                            self._stop_plant(f"{p.name} died: {describe_exit(p.returncode)}")
                if plant_done:
                    break
                if self._over_size():
                    rc = 1
                time.sleep(0.2)
        finally:
            self._stopping = True
            if self._stop:
                self.sup.stop_all(order=["PLANT"], within_s=STOP_S, hurry=("TELEMETRY",))
            else:
                self._say_telemetry_compacts()
                self.sup.stop_all(order=["PLANT"])
            if self._kills is not None:
                self._kills.close()
        for p in self.sup.procs.values():
            if p.name != "PLANT" and p.essential and p.returncode not in (0, -signal.SIGTERM, None) \
                    and not self.cfg.restart and f"{p.name}: {describe_exit(p.returncode)}" not in self.died:
                self.echo(f"[launcher] {p.name} ended with {describe_exit(p.returncode)}")
                if not self._stop:          # (stopping on Ctrl-C, a process killed at the deadline is no failure)
                    rc = 1
        if self._stop:
            rc = rc or 130
        return rc

    def _stop_plant(self, reason: str) -> None:
        """End the run now: SIGTERM to the plant (it writes its summary, "stopped"); `reason` goes into the
        summary's exit_detail."""
        self.stop_reason = self.stop_reason or reason
        plant = self.sup.procs.get("PLANT")
        if plant is not None and plant.popen is not None and plant.popen.poll() is None:
            plant.popen.send_signal(signal.SIGTERM)

    def _over_size(self) -> bool:
        """--max-record-mb: measured every SIZE_CHECK_S; past it the run is stopped (once)."""
        cap = self.cfg.max_record_mb
        now = time.monotonic()
        if cap is None or self.stop_reason or now < getattr(self, "_size_at", 0.0):
            return False
        self._size_at = now + SIZE_CHECK_S
        mb = record_mb(self.record)
        if mb < cap:
            return False
        self.echo(f"[launcher] stopping the run: the record is {mb:.1f} MB, --max-record-mb {cap:g}")
        self._stop_plant(f"the record reached {mb:.1f} MB (--max-record-mb {cap:g})")
        return True

    def _say_telemetry_compacts(self) -> None:
        rrd = self.record / "telemetry.rrd"
        if "TELEMETRY" in self.sup.procs and self.sup.alive("TELEMETRY") and rrd.exists():
            from rt.telemetry.sinks import optimize_budget_s
            self.echo(f"[launcher] TELEMETRY compacts {rrd} ({rrd.stat().st_size / 1e6:.0f} MB) before it "
                      f"exits, allowing up to {optimize_budget_s(str(rrd)):.0f} s (Ctrl-C: skip, keeping the "
                      f"unoptimized file)")

    def cleanup(self) -> None:
        """Remove the local fast path's directory (its socket is the plant's, gone with it)."""
        if self.local is not None:
            import shutil
            shutil.rmtree(self.local, ignore_errors=True)

    def _time_use(self) -> dict:
        """node -> where its time went (rt/timing/meter.py), from the statistics line each controller and
        the telemetry node (`--stats`) print at exit into their logs."""
        out = {}
        for p in self.sup.procs.values():
            if p.name == "PLANT" or not p.log_path:
                continue
            try:
                lines = Path(p.log_path).read_text(errors="replace").splitlines()
            except OSError:
                continue
            for line in reversed(lines):
                if line.startswith("{"):
                    try:
                        use = json.loads(line).get("time_use")
                    except ValueError:
                        break
                    if isinstance(use, dict):
                        out[p.name] = use
                    break
        return out

    def _plant_summary(self) -> dict | None:
        """plant_summary.json, or None if the plant wrote none (its placeholder is still there, or nothing)."""
        try:
            s = json.loads((self.record / "plant_summary.json").read_text())
        except (OSError, ValueError):
            return None
        return s if isinstance(s, dict) and s.get("exit") != INCOMPLETE else None

    def _crash_summary(self, plant) -> dict:
        """The summary of a plant that wrote none (killed, crashed): what the CAN log shows."""
        from rt.bench.crashlog import crash_figures
        how = "never started" if plant is None else describe_exit(plant.returncode)
        s = {"profile": self.cfg.profile, "exit": f"plant died: {how}", "faults": {},
             "partial": "the plant wrote no summary: its accounting is lost"}
        budget = None
        if self._t_signal is not None:   # stopping on a signal: what is left of the launcher's time
            budget = STOP_TOTAL_S - (time.monotonic() - self._t_signal)
        log = crash_figures(self.record, budget_s=budget) if budget is None or budget > 0.2 else None
        if log is not None:
            s["from_can_log"] = log
            s["partial"] += (f"; from {log['log']}: sim time {log['sim_time_s']} s, battery "
                             f"{log['battery_energy_kwh']} kWh, SOC {log['soc_first']} -> {log['soc_last']}")
        return s

    def _mend_record(self, plant_clean: bool) -> None:
        """What a killed node left half-written: the CAN logs' torn tails (python-can then reads them to the
        end), a can.mf4 never written (made from can.log) and a telemetry.rrd without its footer (compacted
        here, so that `rerun rrd verify` passes)."""
        from rt.bus.recorder import rebuild_mf4, trim_torn_tail
        if not plant_clean:
            cut = trim_torn_tail(self.record)
            if cut:
                self.echo(f"[launcher] cut the half-written last record of {', '.join(cut)} (the plant was killed)")
        if "mf4" in self.cfg.formats:
            try:
                src = rebuild_mf4(self.record)
                if src:
                    self.echo(f"[launcher] can.mf4 was not written (the plant did not close it): made from {src}")
            except Exception as exc:  # noqa: BLE001 - the other logs are there; said in one line
                self.echo(f"[launcher] can.mf4 could not be made from the CAN log: {exc}")
        tel = self.sup.procs.get("TELEMETRY")
        rrd = self.record / "telemetry.rrd"
        if tel is not None and tel.returncode is not None and tel.returncode < 0 and rrd.exists():
            from rt.telemetry.sinks import optimize_rrd
            self.echo(f"[launcher] TELEMETRY ended with {describe_exit(tel.returncode)}: compacting {rrd}")
            try:
                optimize_rrd(str(rrd))
            except Exception as exc:  # noqa: BLE001 - the unoptimized file stays readable
                self.echo(f"[launcher] compaction failed ({exc}); {rrd} is kept as it is "
                          f"(`rerun rrd verify --check-footers false` reads it)")

    def write_summary(self, rc: int) -> dict:
        """summary.json: the plant's summary (or what the CAN log shows of a plant that wrote none) with the
        processes, the launcher's exit status and the record's files. Kept in memory and returned; written
        into the room reserved at the start (rt/base/storage.py), else said in one line."""
        plant = self.sup.procs.get("PLANT")
        ps = self._plant_summary()
        self._mend_record(plant_clean=ps is not None and plant is not None and plant.returncode is not None
                          and plant.returncode >= 0)
        s = ps if ps is not None else self._crash_summary(plant)
        if self.stop_reason and s.get("exit") == "stopped":
            s["exit_detail"] = self.stop_reason
        s.setdefault("timing", {}).setdefault("nodes", {}).update(self._time_use())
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
        s["record"] = {**(s.get("record") or {}), "dir": str(self.record), "files": record_files(self.record)}
        self._write(s)
        return s

    def _write(self, s: dict) -> None:
        from rt.base.storage import StorageError
        try:
            if self.summary_file is None:
                raise StorageError(self.record / "summary.json", None, "not reserved (the run did not start)")
            self.summary_file.write_json(s)
            if "summary.json" not in s["record"]["files"]:
                s["record"]["files"] = record_files(self.record)
        except StorageError as exc:
            self.echo(f"[launcher] the summary could not be written: {exc}; it follows as JSON")
            self.echo(json.dumps(s, default=str))


def record_files(record: Path) -> list[str]:
    """The files of a record directory, sorted."""
    try:
        return sorted(e.name for e in record.iterdir() if e.is_file())
    except OSError:
        return []


def record_mb(record: Path) -> float:
    """The size of the files in a record directory [MB]."""
    import os
    total = 0
    try:
        with os.scandir(record) as it:
            for e in it:
                try:
                    if e.is_file(follow_symlinks=False):
                        total += e.stat(follow_symlinks=False).st_size
                except OSError:
                    pass
    except OSError:
        return 0.0
    return total / 1e6


def run(cfg: RunConfig, echo=print) -> int:
    from rt.summary.render import format_summary
    if cfg.fmu:                 # every --fmu checked before any process starts (ConfigError: exit 2)
        from rt.fmi.importer import check_nodes
        for line in check_nodes(cfg.fmu_nodes()):
            echo(f"[launcher] {line}")
    la = Launcher(cfg, echo=echo)
    la.prepare_record()         # ConfigError before anything starts: a previous record, an unwritable directory
    echo(f"[launcher] profile {cfg.profile}, {cfg.mode}, bus {cfg.bus or 'zenoh (loopback, private port)'}, "
         f"record {la.record}")
    from rt.timing.realtime import process_priority
    old = la.catch_signals()
    try:
        with process_priority(cfg.rt_priority):
            try:
                la.start()
            except BaseException:
                la.stop_started()
                raise
            rc = la.supervise()
            s = la.write_summary(rc)
    finally:
        la.restore_signals(old)
        la.cleanup()
    if "energy_kwh" in s:
        echo(format_summary(s))
    if s.get("exit") != "completed":
        why = s.get("exit_detail") or s.get("partial")
        echo(f"[launcher] the run ended: {s.get('exit')}" + (f" ({why})" if why else ""))
        rc = rc or 1
    echo(f"[launcher] record {la.record}: {', '.join(s['record']['files'])}")
    return rc
