"""What a record's CAN log says about a run whose plant wrote no summary (killed, crashed): how far the
simulation got, SOC and the energies integrated from the status frames the plant had sent. The launcher
puts it in `summary.json` under `from_can_log`, so a record directory always says what happened.

    crash_figures(Path("runs/x"))   # -> {"sim_time_s": 41.3, "soc_first": 0.9, ...} or None

The figures come from the bus, not from the plant's own accounting: battery energy = sum of Vbatt x Ibatt
over the Batt_Status frames, motor shaft energy = sum of Torque x Speed over the DrvN_Status frames, each
frame held until the next of its message (frame timestamps: epoch + sim time in lockstep logs, wall time in real
time). The recorder flushes every 0.5 s, so a killed plant's log may end up to that much early.
"""
from __future__ import annotations

import math
from pathlib import Path

J_PER_KWH = 3.6e6
LOG_FILES = ("can.log", "can.blf", "can.asc")


def _reader(run_dir: Path):
    import can
    for name in LOG_FILES:
        p = run_dir / name
        if p.exists() and p.stat().st_size > 0:
            return p, can.LogReader(str(p))
    return None, None


class _Integral:
    """Sum of value x (t_next - t) over a message's frames (each value held until the next frame)."""
    __slots__ = ("t", "v", "total")

    def __init__(self):
        self.t, self.v, self.total = None, 0.0, 0.0

    def add(self, t: float, v: float) -> None:
        if self.t is not None and t > self.t:
            self.total += self.v * (t - self.t)
        self.t, self.v = t, v


def crash_figures(run_dir: str | Path, budget_s: float | None = None) -> dict | None:
    """The figures of the run in `run_dir` read from its CAN log, or None without a readable log.
    `budget_s`: stop reading after that many seconds (a long run's log takes minutes; the launcher
    stopping on Ctrl-C has seconds) - the figures then cover the log up to where reading stopped, and
    `note` says so."""
    import time
    from rt.frames.database import default_database
    end = None if budget_s is None else time.monotonic() + budget_s
    run_dir = Path(run_dir)
    path, reader = _reader(run_dir)
    if reader is None:
        return None
    db = default_database()
    ids = {db.get_message_by_name(n).frame_id: db.get_message_by_name(n)
           for n in ("SimClock", "Batt_Status", "Drv1_Status", "Drv2_Status")}
    batt, shaft = _Integral(), (_Integral(), _Integral())
    frames, bad, t_sim, soc = 0, 0, None, []
    note = None
    try:
        for msg in reader:
            frames += 1
            if end is not None and not frames % 4096 and time.monotonic() > end:
                note = f"read for {budget_s:g} s only: the figures cover the log up to sim time {t_sim} s"
                break
            m = ids.get(msg.arbitration_id)
            if m is None or msg.is_extended_id:
                continue
            try:
                s = m.decode(bytes(msg.data))
            except Exception:          # a torn last line of a killed writer, a corrupt frame: counted
                bad += 1
                continue
            t = float(msg.timestamp)
            if m.name == "SimClock":
                t_sim = float(s["SimTime"])
            elif m.name == "Batt_Status":
                batt.add(t, float(s["Vbatt"]) * float(s["Ibatt"]))
                soc.append(float(s["SOC"]))
            else:
                shaft[int(m.name[3]) - 1].add(t, float(s["Torque"]) * float(s["Speed"]) * 2.0 * math.pi / 60.0)
    except Exception as exc:           # the reader gave up on the file (a truncated BLF container)
        bad += 1
        note = f"reading stopped early: {exc}"
    out = {"log": path.name, "frames": frames, "undecodable": bad, "sim_time_s": t_sim,
           "soc_first": soc[0] if soc else None, "soc_last": soc[-1] if soc else None,
           "battery_energy_kwh": round(batt.total / J_PER_KWH, 3),
           "motor_energy_kwh": [round(x.total / J_PER_KWH, 3) for x in shaft]}
    if note:
        out["note"] = note
    return out
