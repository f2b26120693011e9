"""What the plant node reports about its run: the step's execution time (`StepTiming`, also carried by
Plant_Timing in real time), the timing section (`timing`), the faults section (`fault_summary`) and the
run summary (`summary`: energies per phase and the rest, rt/summary/accounting.py)."""
from __future__ import annotations

from dataclasses import dataclass

from rt.summary.accounting import build_summary
from rt.nodes.plant.monitors import protection_summary
from rt.timing.realtime import GcIdleCollector


@dataclass(slots=True)
class StepTiming:
    """Execution time of the step [us]: the last, the run maximum, the maximum since the last
    Plant_Timing frame (`take_window`); and the real-time loop's overruns."""
    last_us: float = 0.0
    max_us: float = 0.0
    window_us: float = 0.0
    overruns: int = 0

    def record(self, us: float) -> None:
        self.last_us = us
        if us > self.max_us:
            self.max_us = us
        if us > self.window_us:
            self.window_us = us

    def take_window(self) -> float:
        w, self.window_us = self.window_us, 0.0
        return w


def timing(n) -> dict:
    """The timing section of plant node `n`: steps, execution times, the real-time loop's statistics and
    the OS knobs it applied."""
    ex = n.exec_time
    d = {"steps": n.k, "exec_last_us": round(ex.last_us, 1), "exec_max_us": round(ex.max_us, 1),
         "overruns": ex.overruns, "mode": n.cfg.mode, "dt_s": n.dt}
    if n.loop is not None:
        d["loop"] = n.loop.stats().as_dict()
    d["nodes"] = {"PLANT": n.meter.report(n.t)}
    rep = n.rt_report
    if rep is not None and (rep.applied or rep.refused):
        d["loop_knobs"] = rep.as_dict()
        if isinstance(rep.idle, GcIdleCollector):
            d["loop_knobs"]["idle_gc_collections"] = list(rep.idle.collections)
    return d


def fault_summary(n) -> dict:
    """The faults section of plant node `n`: command supervision, codec counters, lockstep, controller
    fault acknowledges, protection, monitors, injection and the last 50 fault-log lines."""
    st, f, cmds = n.codec.stats, n.faults, n.commands.cmds
    return {"command_timeouts": f["timeouts"], "rejected_commands": f["rejected_commands"],
            "converter_trips": f["conv_trips"], "spoofed_frames": f["spoofed"],
            "send_failed": f["send_failed"], "crc_errors": st.bad_crc,
            "counter_errors": st.counter_errors, "dlc_errors": st.wrong_dlc, "unknown_ids": st.unknown_id,
            "out_of_range": st.out_of_range, "clamped_on_send": st.clamped,
            "drive_cmd_timeout_flags": [cmds["Drv1_Cmd"].timeouts, cmds["Drv2_Cmd"].timeouts],
            "lockstep": dict(n.tracker.stats), "controller_fault_acks": dict(n.ctrl_fault_acks),
            "protection": protection_summary(n.plant.out.protection), "azimuth_stuck": f["azimuth_stuck"],
            "injection": n.injector.summary() if n.injector is not None else None,
            "log": n.fault_log[-50:]}


def params_report(p) -> dict:
    """The parameter set a run used: its name, the overlay file and every value it changed (with sources)."""
    return {"set": p.name, "overlay": None if p.overlay_path is None else str(p.overlay_path),
            "changed": dict(p.changes)}


def summary(n) -> dict:
    return build_summary(n.acc, profile=n.profile.name, dt=n.dt, damping=n.cfg.damping, dynamics=n.cfg.dynamics,
                         profile_phase_s=n.profile.phase_durations(),
                         extra={"faults": fault_summary(n), "timing": timing(n), "sim_time_s": round(n.t, 3),
                                "join": n.join.report(), "params": params_report(n.params)})
