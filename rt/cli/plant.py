"""`beips plant`: the plant process behind the bus."""
from __future__ import annotations

import os
import signal
import sys
from pathlib import Path


HELP = "run the plant process (fixed-step loop, rest-bus, command supervision) on a bus"
DESCRIPTION = """\
Run the Klitsa plant as a node on a bus. Every step it decodes the commands (counter/CRC/timeout checked),
advances the physics and sends every plant message of both DBC files at its DBC cycle time (the thesis DAQ
messages too), plus the helm commands from the profile unless HELM is external.

modes:
  lockstep  deterministic SIL: sends SimClock after each step's status frames and advances only when
            every controller due at that step has acknowledged it (default step 10 ms)
  realtime  fixed-step loop with absolute deadlines at --rate Hz, paced at --speed x real time

examples:
  beips plant --bus zenoh:bench --profile LP1 --mode lockstep
  beips plant --bus socketcan:vcan0 --rate 1000 --mode realtime --external DRV1_CTRL
"""


def add_arguments(p) -> None:
    from rt.config.processes import PlantNodeConfig
    PlantNodeConfig.add_arguments(p)


def run(args) -> int:
    from rt.config.processes import PlantNodeConfig
    from rt.timing.realtime import run_at_priority

    cfg = PlantNodeConfig.from_args(args)     # ConfigError: `beips plant: ...`, exit status 2 (rt/cli/__init__.py)
    return run_at_priority("beips plant", cfg.rt_priority, lambda rt: _run(cfg, rt))


# the files the plant writes into a record directory: one of them there is a previous record
PLANT_FILES = ("can.log", "can.blf", "can.asc", "can.mf4", "can.events.jsonl", "plant_summary.json")
INCOMPLETE = "incomplete"       # the `exit` of a summary written at the start, kept if nothing ends the run


def _reserve(cfg):
    """The record directory checked (a previous record refused unless --overwrite) and plant_summary.json
    written with its room for the end (rt/base/storage.py ReservedFile); None without --record."""
    from rt.base.check import ConfigError
    from rt.base.storage import ReservedFile, StorageError, prepare_record_dir
    if not cfg.record_dir:
        return None
    prepare_record_dir(cfg.record_dir, overwrite=cfg.overwrite, names=PLANT_FILES)
    try:
        return ReservedFile(Path(cfg.record_dir) / "plant_summary.json",
                            {"exit": INCOMPLETE, "exit_detail": "the plant is running, or was killed before it "
                             "could write its summary (the CAN log shows how far it got)"})
    except StorageError as exc:
        raise ConfigError(f"--record: cannot write there: {exc}") from None


def _run(cfg, rt) -> int:
    """Length: one sequence - record directory, bus, node, signals, the run and how it ended, the summary
    (kept in memory, written where possible: rt/base/storage.py)."""
    from rt.bus.urls import BusURLError, open_bus
    from rt.base.storage import StorageError
    from rt.nodes.plant.node import PlantNode
    from rt.summary.render import format_summary
    reserved = _reserve(cfg)
    try:
        bus = open_bus(cfg.bus)
    except (BusURLError, OSError, ValueError) as exc:
        return _not_started(reserved, str(exc))
    try:
        node = PlantNode(bus, cfg)
    except StorageError as exc:
        bus.shutdown()
        return _not_started(reserved, f"cannot record: {exc}")
    except Exception as exc:  # noqa: BLE001 - bad profile/parameters: report clearly
        bus.shutdown()
        return _not_started(reserved, str(exc))
    signals = []

    def on_signal(signum, frame):
        signals.append(signal.Signals(signum).name)
        node.stop()
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    ppid = os.getppid()
    ended = _Ending()
    try:
        node.run()
    except BaseException as exc:  # noqa: BLE001 - every way a run ends is recorded (KeyboardInterrupt too)
        ended.exception(exc)
    finally:
        summary = node.summary()
        summary["timing"]["sched"] = rt.sched_label()
        node.close()
        bus.shutdown()
        ended.settle(node, signals)
        summary.update(ended.fields())
        summary["record"] = _record_fields(node)
        if ended.line:
            print(f"beips plant: {ended.line}", file=sys.stderr)
        if reserved is not None:
            _write_summary(reserved, summary, cfg, ppid)
    if cfg.print_summary:
        print(format_summary(summary))
    return ended.rc


def _not_started(reserved, text: str) -> int:
    """The run could not start: one line, and the reserved summary says why. Exit status 2."""
    print(f"beips plant: {text}", file=sys.stderr)
    if reserved is not None:
        try:
            reserved.write_json({"exit": "not started", "exit_detail": text})
        except Exception:  # noqa: BLE001 - the line above said it
            pass
        reserved.close()
    return 2


class _Ending:
    """How the run ended, from what happened: `exit` (completed, stopped, lockstep timeout, join refused,
    overrun halt, storage error, crashed, ended early), its detail, the exit status and the one line to say."""

    def __init__(self):
        self.rc, self.exit, self.detail, self.line, self.trace = 0, None, None, None, None

    def exception(self, exc: BaseException) -> None:
        import traceback

        from rt.base.storage import EXIT_STORAGE, StorageError
        from rt.timing.lockstep import LockstepTimeout
        from rt.timing.loop import OverrunError
        if isinstance(exc, OverrunError):       # --overrun halt: the real-time budget was spent
            self.rc, self.exit, self.detail, self.line = 3, "overrun halt", str(exc), str(exc)
        elif isinstance(exc, LockstepTimeout):
            self.rc, self.detail, self.line = 3, str(exc), str(exc)
            self.exit = "join refused" if getattr(exc, "refused", None) else "lockstep timeout"
        elif isinstance(exc, StorageError):
            self.rc, self.exit, self.detail = EXIT_STORAGE, "storage error", str(exc)
            self.line = f"storage error, the run ends: {exc}"
        elif isinstance(exc, KeyboardInterrupt):
            self.rc, self.exit, self.detail = 130, "stopped", "SIGINT"
        else:
            self.rc, self.exit = 1, "crashed"
            self.detail = f"{type(exc).__name__}: {exc}"
            self.trace = traceback.format_exception(exc)[-12:]
            self.line = f"crashed: {self.detail}"

    def settle(self, node, signals: list) -> None:
        """After the node closed: a storage error of the recorder's last write, or stopped/completed."""
        from rt.base.storage import EXIT_STORAGE
        rec = node.recorder
        if self.exit is None and rec is not None and rec.error is not None:
            self.rc, self.exit, self.detail = EXIT_STORAGE, "storage error", str(rec.error)
            self.line = f"storage error at the end of the run: {rec.error}"
        if self.exit is None:
            t_end = node.cfg.until if node.cfg.until is not None else node.profile.duration
            if node.t >= t_end - 0.5 * node.dt:
                self.exit = "completed"
            elif node.stopped:
                self.exit, self.detail = "stopped", signals[0] if signals else None
            else:                      # the loop returned short of its end without being told to stop
                self.rc, self.exit, self.detail = 1, "ended early", f"at sim time {node.t:g} s of {t_end:g} s"

    def fields(self) -> dict:
        out = {"exit": self.exit}
        if self.detail:
            out["exit_detail"] = self.detail         # who did not acknowledge / join, the error, the signal
        if self.trace:
            out["exit_traceback"] = "".join(self.trace)
        return out


def _record_fields(node) -> dict:
    """What the summary says about the CAN log: its time base and the time of its first frame."""
    rec = node.recorder
    if rec is None:
        return {}
    base = "epoch + sim time" if rec.canonical else "wall clock (sim time: SimClock frames, can.events.jsonl)"
    return {"can_time_base": base, "can_log_start": rec.start, "can_frames": rec.frames,
            "can_files": [f.path.name for f in rec.files] + (["can.mf4"] if "mf4" in rec.formats else [])}


def _write_summary(reserved, summary: dict, cfg, ppid: int) -> None:
    """plant_summary.json into its reserved room; and summary.json if the launcher that started this run died
    before it (its placeholder is still there and this process has another parent now)."""
    from rt.base.storage import StorageError
    try:
        reserved.write_json(summary)
    except StorageError as exc:
        print(f"beips plant: the summary could not be written: {exc}", file=sys.stderr)
    finally:
        reserved.close()
    if os.getppid() != ppid:
        _stand_in_for_launcher(Path(cfg.record_dir) / "summary.json", summary, ppid)


def _stand_in_for_launcher(path: Path, summary: dict, ppid: int) -> None:
    """The launcher (pid `ppid`) is gone: if it left its placeholder summary.json, put this run's summary in it,
    saying so."""
    import json

    from rt.base.storage import ReservedFile, StorageError
    try:
        if json.loads(path.read_text()).get("exit") != INCOMPLETE:
            return
    except (OSError, ValueError, AttributeError):
        return
    s = dict(summary)
    s["exit"] = "launcher died"
    s["exit_detail"] = (f"the launcher (pid {ppid}) ended before the run did; the plant then ended "
                        f"({summary.get('exit')}{', ' + summary['exit_detail'] if summary.get('exit_detail') else ''}) "
                        f"at sim time {summary.get('sim_time_s')} s and wrote this summary")
    s["plant_exit"] = summary.get("exit")
    try:
        ReservedFile.take(path).write_json(s)
    except StorageError as exc:
        print(f"beips plant: {exc}", file=sys.stderr)
