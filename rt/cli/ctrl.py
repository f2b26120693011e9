"""`beips ctrl converter|charger|drive`: one controller ECU process on a bus."""
from __future__ import annotations

HELP = "run one controller node (converter, charger or drive 1|2) on a bus, real-time or lockstep"
DESCRIPTION = """\
Run one controller as its own process, the way an ECU would: decode the status frames it needs, step
the pure controller at the DBC cycle time of its command message (Conv_Cmd 10 ms, Chg_Cmd 100 ms,
Drv1_Cmd/Drv2_Cmd 10 ms), send the command with alive counter and CRC.

  converter      CONV_CTRL  load sharing of the two DC/DC converters (thesis ch. 5.2.2)   -> Conv_Cmd
  charger        CHG_CTRL   shore charger CC/CV (ch. 5.2.4)                               -> Chg_Cmd
  drive --drive N DRVN_CTRL  speed PI + MTPA (ch. 5.2.3)                                  -> DrvN_Cmd
  fmu --fmu F --node N       a co-simulation FMU as node N (a virtual ECU; rt/fmi/importer.py)  -> N's command

--mode realtime  steps on its own clock (FixedStepLoop at --speed x real time) until SIGTERM/Ctrl-C or
                 --duration; sends its *_Ack every step too (StepIndex = own step count, Overrun flag).
--mode lockstep  steps on the plant's SimClock (rt/timing/lockstep.py): applies the frames received before
                 SimClock(k), and on due steps sends its command then its *_Ack(StepIndex = k). Exits
                 cleanly when no SimClock came for --timeout seconds, or on SIGTERM.
A missing or timed-out input (3 cycle times) gives the safe output and Fault = 1 in the acknowledge.
At exit the node prints its statistics as one JSON line on stdout.
"""


def add_arguments(parser) -> None:
    from rt.config.processes import CtrlConfig
    CtrlConfig.add_arguments(parser)


def run(args) -> int:
    import sys

    from rt.config.processes import CtrlConfig
    from rt.timing.realtime import run_at_priority

    cfg = CtrlConfig.from_args(args)          # ConfigError: `beips ctrl: ...`, exit status 2 (rt/cli/__init__.py)

    def say(text: str) -> None:
        if not cfg.quiet:
            print(text, file=sys.stderr, flush=True)

    make_node = None
    try:
        if cfg.kind == "fmu":
            adapter, make_node = _fmu_node(cfg)
        else:
            adapter = cfg.spec.make_adapter(cfg.params)
    except (ValueError, FileNotFoundError) as exc:
        print(f"beips ctrl: {exc}", file=sys.stderr)
        return 2
    rc = run_at_priority("beips ctrl", cfg.rt_priority, lambda rt: _run(cfg, adapter, say, rt, make_node), say=say)
    if cfg.kind == "fmu":
        _leave_without_library_destructors(rc)
    return rc


def _fmu_node(cfg):
    """(adapter, node factory or None) of `beips ctrl fmu`: a signal-level FMU behind an FmuAdapter, or an
    FMU with an FMI-LS-BUS CAN terminal behind an LsBusNode (rt/fmi/lsbus_node.py). FmuError: exit 2."""
    from rt.fmi.importer import FmuAdapter, check
    plan = check(cfg.fmu, cfg.node, cfg.map)
    if not plan.lsbus:
        return FmuAdapter(cfg.fmu, cfg.node, mapping=cfg.map, plan=plan), None
    import logging

    from rt.fmi.lsbus_node import LsBusFmu, LsBusNode
    for w in plan.warnings:
        logging.getLogger("rt.fmi.importer").warning(w)
    fmu = LsBusFmu(plan, faults=cfg.faults)
    return fmu, lambda _adapter, bus, **kw: LsBusNode(fmu, bus, **kw)


def _leave_without_library_destructors(rc: int) -> None:
    """End an FMU node's process without running the FMU library's exit-time destructors.

    An FMU's shared library stays loaded until the process exits, and its destructors then run after the
    interpreter has finalized. FMUs built with pythonfmu 0.7 free their interpreter state twice there
    (NTNU-IHB/PythonFMU#229: `finalizePythonInterpreter` reads freed memory), and glibc may abort the
    process with "corrupted double-linked list" after a run that went well. The node has closed its bus,
    freed the instance and printed its statistics by now, so it flushes its streams and leaves."""
    import os
    import sys
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


def _run(cfg, adapter, say, rt, make_node=None) -> int:
    import json
    import os
    import signal
    import sys

    from rt.bus.urls import BusOpenError, BusURLError, open_bus
    from rt.nodes.ctrl.node import ControllerNode
    try:
        bus = open_bus(cfg.bus)
    except (BusURLError, BusOpenError, OSError) as exc:
        print(f"beips ctrl: {exc}", file=sys.stderr)
        return 2
    node = (make_node or ControllerNode)(adapter, bus, ack_in_realtime=cfg.ack, plausibility=cfg.plausibility)
    old = _stop_on_signals(node)
    try:
        rc, reason = _serve(cfg, node, bus, say)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        closed = _shutdown_within(bus, 10.0)
        if hasattr(adapter, "close"):      # an FMU: terminate and free its instance
            adapter.close()
    summary = node.summary()
    if hasattr(adapter, "summary") and "lsbus" not in summary:      # an FMU: its steps, terminate, inputs left
        summary["fmu"] = adapter.summary()
    summary["reason"] = reason
    summary["sched"] = rt.sched_label()
    print(json.dumps(summary), flush=True)
    if not closed:
        # the transport did not close (seen once under heavy load: the launcher then SIGKILLs after 60 s
        # and the run fails): everything is reported, so leave without waiting for its threads
        print(f"beips ctrl: {node.node}: bus did not shut down within 10 s; exiting anyway", file=sys.stderr,
              flush=True)
        os._exit(rc)
    return rc


def _serve(cfg, node, bus, say) -> tuple[int, str]:
    """Run the node in its mode until it ends; (exit status, why it stopped)."""
    import sys

    from rt.timing import lockstep
    try:
        if cfg.wait_peers > 0 and hasattr(bus, "wait_for_peers"):
            bus.wait_for_peers(1, timeout=cfg.wait_peers)
        say(f"beips ctrl: {node.node} on {cfg.bus}, {cfg.mode}, period {node.period_ms} ms")
        if cfg.mode == "lockstep":
            idle = lockstep.DEFAULT_IDLE_TIMEOUT_S if cfg.timeout is None else cfg.timeout
            reason = node.run_lockstep(idle_timeout=idle, start_timeout=cfg.start_timeout)
        else:
            reason = node.run_realtime(speed=cfg.speed, duration=cfg.duration)
        say(f"beips ctrl: {node.node} stopped ({reason}) after {node.stats.steps} steps, "
            f"{node.stats.fault_steps} with a missing input")
        if reason == "refused":
            print(f"beips ctrl: {node.node}: not run with this plant: {node.refused}", file=sys.stderr)
            return 3, reason
        return 0, reason
    except Exception as exc:  # noqa: BLE001 - report and fail
        print(f"beips ctrl: {node.node}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1, "error"


def _stop_on_signals(node) -> dict:
    """SIGTERM/SIGINT stop the node; the handlers they replace (to put back)."""
    import signal
    signalled = []

    def _on_signal(signum, frame):  # noqa: ARG001
        # a second signal (e.g. SIGTERM from the launcher and PR_SET_PDEATHSIG) arriving while the first
        # handler holds the Event's lock would deadlock the process in Event.set: handle only the first
        if signalled:
            return
        signalled.append(signum)
        node.stop()
    return {s: signal.signal(s, _on_signal) for s in (signal.SIGTERM, signal.SIGINT)}


def _shutdown_within(bus, timeout_s: float) -> bool:
    """bus.shutdown() in a helper thread; False if it has not returned within `timeout_s`."""
    import threading

    def close():
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
    t = threading.Thread(target=close, name="bus-shutdown", daemon=True)
    t.start()
    t.join(timeout_s)
    return not t.is_alive()
