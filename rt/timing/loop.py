"""Fixed-step real-time loop: absolute deadlines, hybrid sleep-then-spin wake-up, overrun policies.

The loop calls ``step_fn(k, t_sim)`` once per fixed step of ``period_s`` *simulated* seconds and paces
the calls against a monotonic clock (``time.perf_counter_ns`` by default) at ``speed`` times real time.

Timing model
------------
Wall period ``P = period_s / speed`` (ns, kept as a float so that speeds like 3 do not round).
Deadlines are absolute and are never computed from the previous wake-up::

    d(slot) = t0 + int(slot * P)            # slot = k for policies "continue" and "halt"

so a late wake-up or a slow step never shifts later deadlines (no drift, unlike ``sleep(dt)`` loops).
Wake-up is hybrid: ``sleep`` until ``d - spin_s`` (in chunks of at most ``sleep_chunk_s`` so that
``stop()`` is honoured quickly), then busy-spin on the clock until ``d``.

For every step the loop records, in preallocated ``array('q')`` ring buffers (``record_len`` entries):
step index ``k``, slot, deadline ``d``, start time ``s`` (clock read right before ``step_fn``) and end
time ``e`` (right after). Derived quantities:

* wake-up lateness ``s - d`` (>= 0; the spin makes it a few us unless the OS woke us late),
* execution time ``e - s``,
* overrun: the step finished after the next slot's deadline, ``e > d(slot + 1)``, i.e. its completion
  lateness ``e - d`` exceeds one wall period. This is Simulink Real-Time's "overload": the next timer
  tick arrives while the step is still running.

Overrun policies (after Simulink Real-Time's overload options)
--------------------------------------------------------------
``"continue"``  The late steps run back to back, without waiting, until the loop has caught up with the
                absolute grid; deadlines are unchanged, so sim time catches up with wall time.
``"skip"``      Missed deadlines are dropped: after an overrun, the next step waits for the first grid
                slot still in the future (SLRT "wait for next sample"). The step index stays
                consecutive and ``t_sim = k * period_s`` stays exact, so **sim time stretches**: it falls
                behind wall time by ``skipped * period_s`` (``stats().skipped`` counts the dropped
                slots). The deadlines stay on the original absolute grid ``t0 + slot * P`` with
                ``slot = k + skipped``; no step is ever given a larger dt.
``"halt"``      Like ``continue`` until the overrun budget is spent: overruns in the first
                ``halt_grace_steps`` steps (start-up: imports, page faults, caches) are counted but
                tolerated; after that, the loop raises :class:`OverrunError` on the
                ``halt_max_overruns + 1``-th overrun (0 = halt on the first), right after the
                offending step, so the state is consistent at step ``k``.

``speed`` <= 0 is rejected; ``speed = 0`` or ``inf`` means as fast as possible (lockstep / offline):
no sleeping, no spinning, no overruns; the records hold ``deadline = start`` (lateness 0) and the
execution times.

Allocation: the per-step path writes into the preallocated arrays and a few attributes; it creates no
containers (no GC-tracked objects), only the transient ints/floats that CPython boxes and frees at
once. Whatever ``step_fn`` allocates is its own business.

Threads and signals: ``stop()`` only sets a flag, so it is safe from another thread or from a signal
handler; the loop finishes the current step (or its current sleep chunk) and returns.
"""
from __future__ import annotations

import math
import os
import time
from array import array
from dataclasses import asdict, dataclass
from typing import Callable

__all__ = ["FixedStepLoop", "LoopStats", "OverrunError", "POLICIES"]

POLICIES = ("continue", "skip", "halt")


class OverrunError(RuntimeError):
    """Raised by :meth:`FixedStepLoop.run` under ``overrun_policy="halt"`` when the overrun budget is
    exhausted. Attributes: ``k`` (step that overran), ``lateness_ns`` (its completion lateness
    ``end - deadline``), ``exec_ns``, ``overruns`` (counted after the grace period), ``stats``."""

    def __init__(self, msg: str, *, k: int, lateness_ns: int, exec_ns: int, overruns: int,
                 stats: "LoopStats"):
        super().__init__(msg)
        self.k = k
        self.lateness_ns = lateness_ns
        self.exec_ns = exec_ns
        self.overruns = overruns
        self.stats = stats


@dataclass(slots=True)
class LoopStats:
    """Timing statistics. Totals are over the whole life of the loop; the ``*_us`` percentiles and
    maxima are over the last ``window`` recorded steps (``*_max_all_us``: over all steps)."""
    count: int                 # steps executed
    overruns: int              # steps whose completion lateness exceeded one wall period
    overrun_pct: float         # 100 * overruns / count
    skipped: int               # grid slots dropped by policy "skip"
    window: int                # number of steps the percentiles below are computed over
    exec_median_us: float
    exec_p99_us: float
    exec_max_us: float
    late_median_us: float      # wake-up lateness (start - deadline)
    late_p99_us: float
    late_max_us: float
    window_overruns: int       # overruns within the window
    exec_max_all_us: float
    late_max_all_us: float
    period_s: float            # sim step
    speed: float               # requested pacing (inf = as fast as possible)
    sim_time_s: float          # sim time reached (= count * period_s for a single run)
    wall_time_s: float         # wall time spent inside run() so far

    def as_dict(self) -> dict:
        return asdict(self)


def _rank(n: int, q: float) -> int:
    """Index of the nearest-rank q-th percentile (q in 0..100) in a sorted array of n values."""
    return min(n - 1, max(0, int(math.ceil(q / 100.0 * n)) - 1))


def _med_p99_max(x):
    """(median, p99, max) of a numpy array, nearest-rank, with one partial sort (np.partition)."""
    import numpy as np
    n = x.shape[0]
    i50, i99 = _rank(n, 50), _rank(n, 99)
    y = np.partition(x, (i50, i99, n - 1))
    return float(y[i50]), float(y[i99]), float(y[n - 1])


def default_spin_s() -> float:
    """The busy-spin margin before a deadline: 0.2 ms at normal priority, 0 at real-time priority."""
    try:
        rt = os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except (AttributeError, OSError):
        rt = False
    return 0.0 if rt else 0.0002


class FixedStepLoop:
    """Fixed-step loop with absolute deadlines; see the module docstring for the timing model.

    Parameters
    ----------
    period_s        sim step in seconds (e.g. 0.001 for 1 kHz).
    step_fn         ``step_fn(k: int, t_sim: float) -> None``; ``t_sim = k * period_s``.
    speed           pacing factor (wall period = period_s / speed); 0 or inf = as fast as possible.
    overrun_policy  "continue" | "skip" | "halt".
    halt_grace_steps, halt_max_overruns   see policy "halt".
    spin_s          busy-spin margin before each deadline (the sleep ends this early); None (default):
                    0.2 ms at normal priority, none when the thread runs at real-time priority (SCHED_FIFO
                    or SCHED_RR: its sleeps end on time, and a spin there would hold its core from
                    everything else - nothing busy-waits at real-time priority).
    sleep_chunk_s   longest single sleep (bounds the reaction time to ``stop()``).
    record_len      ring-buffer length for per-step records.
    stats_window    default number of most recent steps ``stats()`` computes percentiles over.
    idle_fn         optional ``idle_fn() -> None`` called at most once per step, before the sleep, when
                    the slack to the deadline exceeds ``spin_s + idle_min_s`` (e.g. a gen-0 GC from
                    :func:`rt.timing.realtime.realtime_context`). Its time is not part of the step's records.
    clock, sleep    injectable time sources (integer-ns monotonic clock; sleep in seconds).
    """

    def __init__(self, period_s: float, step_fn: Callable[[int, float], object], *,
                 speed: float = 1.0, overrun_policy: str = "continue",
                 halt_grace_steps: int = 1000, halt_max_overruns: int = 10,
                 spin_s: float | None = None, sleep_chunk_s: float = 0.02,
                 record_len: int = 65536, stats_window: int = 1000,
                 idle_fn: Callable[[], object] | None = None, idle_min_s: float = 0.0003,
                 clock: Callable[[], int] = time.perf_counter_ns,
                 sleep: Callable[[float], object] = time.sleep):
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be positive and finite, got {period_s!r}")
        if speed is None or math.isnan(speed) or speed < 0:
            raise ValueError(f"speed must be >= 0 (0 or inf = as fast as possible), got {speed!r}")
        if overrun_policy not in POLICIES:
            raise ValueError(f"overrun_policy must be one of {POLICIES}, got {overrun_policy!r}")
        if record_len < 1 or stats_window < 1:
            raise ValueError("record_len and stats_window must be >= 1")
        if halt_grace_steps < 0 or halt_max_overruns < 0:
            raise ValueError("halt_grace_steps and halt_max_overruns must be >= 0")
        self.period_s = float(period_s)
        self.step_fn = step_fn
        self.speed = float(speed)
        self.afap = speed == 0 or math.isinf(speed)          # as fast as possible
        self.wall_period_ns = 0.0 if self.afap else self.period_s * 1e9 / self.speed
        self.overrun_policy = overrun_policy
        self.halt_grace_steps = int(halt_grace_steps)
        self.halt_max_overruns = int(halt_max_overruns)
        self.spin_ns = int((default_spin_s() if spin_s is None else spin_s) * 1e9)
        self.sleep_chunk_ns = max(1, int(sleep_chunk_s * 1e9))
        self.idle_fn = idle_fn
        self.idle_min_ns = int(idle_min_s * 1e9)
        self.stats_window = int(stats_window)
        self._clock = clock
        self._sleep = sleep
        # per-step records (ring buffers, preallocated)
        self.record_len = n = int(record_len)
        self._r_k = array("q", bytes(8 * n))
        self._r_slot = array("q", bytes(8 * n))
        self._r_deadline = array("q", bytes(8 * n))
        self._r_start = array("q", bytes(8 * n))
        self._r_end = array("q", bytes(8 * n))
        self._r_over = array("b", bytes(n))
        # state
        self.k = 0                 # next step index
        self.slot = 0              # next grid slot (k + skipped)
        self.t0_ns = 0             # grid origin of the current run() (deadline of slot 0)
        self.count = 0             # steps executed (= records written)
        self.overruns = 0
        self.skipped = 0
        self.halt_overruns = 0     # overruns counted towards the halt budget (after the grace period)
        self._max_late = 0
        self._max_exec = 0
        self._wall_ns = 0          # accumulated wall time of finished runs
        self._run_start = None     # clock at start of the current run
        self._stop = False
        self.running = False
        self.stop_reason: str | None = None

    # ------------------------------------------------------------------ control
    def stop(self) -> None:
        """Ask the loop to return after the current step. Thread- and signal-handler-safe."""
        self._stop = True

    @property
    def t_sim(self) -> float:
        """Sim time of the next step (= k * period_s)."""
        return self.k * self.period_s

    def deadline_ns(self, slot: int) -> int:
        """Absolute deadline of grid slot ``slot`` in the current run (clock units, ns)."""
        return self.t0_ns + int(slot * self.wall_period_ns)

    def run(self, n_steps: int | None = None, until: Callable[[], object] | None = None) -> LoopStats:
        """Run ``n_steps`` more steps (None = unbounded), or until ``until()`` returns true (checked
        after every step), or until :meth:`stop`. Returns :meth:`stats`; ``stop_reason`` says why it
        ended ("n_steps", "until", "stop"). Raises :class:`OverrunError` under policy "halt".

        Calling ``run()`` again continues the step index; the grid is re-anchored so that the next
        step is due immediately (the pause is not counted as lateness)."""
        if self.running:
            raise RuntimeError("FixedStepLoop.run() is already running")
        self._stop = False
        self.stop_reason = None
        self.running = True
        k_end = None if n_steps is None else self.k + int(n_steps)
        clock = self._clock
        now = clock()
        self._run_start = now
        self.t0_ns = now - int(self.slot * self.wall_period_ns)
        try:
            if self.afap:
                self._run_afap(k_end, until)
            else:
                self._run_paced(k_end, until)
        finally:
            self._wall_ns += clock() - self._run_start
            self._run_start = None
            self.running = False
        return self.stats()

    # ------------------------------------------------------------------ hot loops
    def _should_stop(self, k, k_end) -> bool:
        """At the top of a step: stop() was called or the step budget is spent (sets stop_reason)."""
        if self._stop:
            self.stop_reason = "stop"
            return True
        if k_end is not None and k >= k_end:
            self.stop_reason = "n_steps"
            return True
        return False

    def _record(self, k, slot, deadline, start, end) -> int:
        """Write step k into the ring record; track the longest execution. Returns its ring index."""
        i = self.count % self.record_len
        self._r_k[i] = k
        self._r_slot[i] = slot
        self._r_deadline[i] = deadline
        self._r_start[i] = start
        self._r_end[i] = end
        self._r_over[i] = 0
        ex = end - start
        if ex > self._max_exec:
            self._max_exec = ex
        self.count += 1
        return i

    def _run_afap(self, k_end, until) -> None:
        clock = self._clock
        step_fn = self.step_fn
        period_s = self.period_s
        k = self.k
        while not self._should_stop(k, k_end):
            start = clock()
            step_fn(k, k * period_s)
            self._record(k, k, start, start, clock())
            k += 1
            self.k = k
            self.slot = k
            if until is not None and until():
                self.stop_reason = "until"
                return

    def _run_paced(self, k_end, until) -> None:
        step_fn = self.step_fn
        period_s = self.period_s
        P = self.wall_period_ns
        t0 = self.t0_ns
        clock = self._clock
        r_ov = self._r_over
        k = self.k
        slot = self.slot
        while not self._should_stop(k, k_end):
            d = t0 + int(slot * P)
            start = self._wait_until(d)
            if start is None:
                self.stop_reason = "stop"
                return
            step_fn(k, k * period_s)
            end = clock()
            i = self._record(k, slot, d, start, end)
            late = start - d
            if late > self._max_late:
                self._max_late = late
            k += 1
            self.k = k
            if end > t0 + int((slot + 1) * P):
                r_ov[i] = 1
                slot = self._overrun(k, slot, d, end, end - start)
            else:
                slot += 1
            self.slot = slot
            if until is not None and until():
                self.stop_reason = "until"
                return

    def _wait_until(self, d: int) -> int | None:
        """The hybrid wake-up for deadline d (ns): the idle function if the slack allows, a coarse sleep until
        d - spin in chunks (stop() is seen between them), then a spin on the clock to d. The clock at the
        wake-up, or None if stop() came first."""
        clock = self._clock
        spin = self.spin_ns
        now = clock()
        rem = d - now
        if self.idle_fn is not None and rem > spin + self.idle_min_ns:
            self.idle_fn()
            now = clock()
            rem = d - now
        chunk = self.sleep_chunk_ns
        while rem > spin:
            s = rem - spin
            self._sleep((s if s < chunk else chunk) * 1e-9)
            if self._stop:
                return None
            now = clock()
            rem = d - now
        while now < d:
            now = clock()
        return now

    def _overrun(self, k: int, slot: int, d: int, end: int, ex: int) -> int:
        """Count an overrun of step k - 1 (slot `slot`, deadline d, finished at `end` after `ex` ns) and
        return the next slot: the one after, or with policy "skip" the first still ahead. Policy "halt":
        OverrunError past the grace window and the allowed count."""
        P, t0 = self.wall_period_ns, self.t0_ns
        self.overruns += 1
        if self.overrun_policy == "skip":
            nxt = int((end - t0) // P) + 1           # first grid slot whose deadline is still ahead of `end`
            if t0 + int(nxt * P) < end:              # float rounding guard
                nxt += 1
            self.skipped += nxt - (slot + 1)
        else:
            nxt = slot + 1
        grace, max_over = self.halt_grace_steps, self.halt_max_overruns
        if self.overrun_policy == "halt" and k > grace:       # step k-1 was outside the grace window
            self.halt_overruns += 1
            if self.halt_overruns > max_over:
                self.slot = nxt
                self.stop_reason = "halt"
                raise OverrunError(
                    f"FixedStepLoop halted: step {k - 1} (t_sim={(k - 1) * self.period_s:.6f} s) "
                    f"finished {(end - d) / 1e3:.1f} us after its deadline "
                    f"(period {P / 1e3:.1f} us, exec {ex / 1e3:.1f} us); "
                    f"{self.halt_overruns} overruns after the {grace}-step grace period "
                    f"exceed halt_max_overruns={max_over}",
                    k=k - 1, lateness_ns=end - d, exec_ns=ex, overruns=self.halt_overruns, stats=self.stats())
        return nxt

    # ------------------------------------------------------------------ records and statistics
    def records(self, last: int | None = None) -> dict:
        """Copy of the most recent ``last`` records (default: all kept), oldest first, as numpy arrays:
        ``k, slot, deadline_ns, start_ns, end_ns, lateness_ns (start-deadline), exec_ns, overrun``."""
        import numpy as np
        n = min(self.count, self.record_len)
        if last is not None:
            n = min(n, int(last))
        idx = np.arange(self.count - n, self.count, dtype=np.int64) % self.record_len
        out = {
            "k": np.frombuffer(self._r_k, dtype=np.int64)[idx],
            "slot": np.frombuffer(self._r_slot, dtype=np.int64)[idx],
            "deadline_ns": np.frombuffer(self._r_deadline, dtype=np.int64)[idx],
            "start_ns": np.frombuffer(self._r_start, dtype=np.int64)[idx],
            "end_ns": np.frombuffer(self._r_end, dtype=np.int64)[idx],
            "overrun": np.frombuffer(self._r_over, dtype=np.int8)[idx].astype(bool),
        }
        out["lateness_ns"] = out["start_ns"] - out["deadline_ns"]
        out["exec_ns"] = out["end_ns"] - out["start_ns"]
        return out

    def _window_arrays(self, window: int):
        import numpy as np
        N = self.record_len
        n = min(self.count, N, window)
        st = np.frombuffer(self._r_start, dtype=np.int64)
        en = np.frombuffer(self._r_end, dtype=np.int64)
        dl = np.frombuffer(self._r_deadline, dtype=np.int64)
        ov = np.frombuffer(self._r_over, dtype=np.int8)
        j = self.count % N
        if n <= j:                                     # contiguous
            sl = slice(j - n, j)
            return en[sl] - st[sl], st[sl] - dl[sl], int(ov[sl].sum())
        a, b = slice(N - (n - j), N), slice(0, j)     # wrapped around
        ex = np.concatenate((en[a] - st[a], en[b] - st[b]))
        la = np.concatenate((st[a] - dl[a], st[b] - dl[b]))
        return ex, la, int(ov[a].sum()) + int(ov[b].sum())

    def stats(self, window: int | None = None) -> LoopStats:
        """Running statistics (see :class:`LoopStats`). Cheap (tens of us for a 1000-step window);
        exact when called from ``step_fn`` (same thread), possibly off by the step in progress when
        called from another thread."""
        w = self.stats_window if window is None else int(window)
        count = self.count
        if count:
            ex, la, wov = self._window_arrays(w)
            n = ex.shape[0]
            ex_med, ex_p99, ex_max = _med_p99_max(ex)
            la_med, la_p99, la_max = _med_p99_max(la)
        else:
            n = wov = 0
            ex_med = ex_p99 = la_med = la_p99 = ex_max = la_max = 0.0
        wall = self._wall_ns
        if self._run_start is not None:
            wall += self._clock() - self._run_start
        return LoopStats(
            count=count, overruns=self.overruns,
            overrun_pct=100.0 * self.overruns / count if count else 0.0,
            skipped=self.skipped, window=n,
            exec_median_us=ex_med / 1e3, exec_p99_us=ex_p99 / 1e3, exec_max_us=ex_max / 1e3,
            late_median_us=la_med / 1e3, late_p99_us=la_p99 / 1e3, late_max_us=la_max / 1e3,
            window_overruns=wov,
            exec_max_all_us=self._max_exec / 1e3, late_max_all_us=self._max_late / 1e3,
            period_s=self.period_s, speed=self.speed,
            sim_time_s=self.k * self.period_s, wall_time_s=wall / 1e9)
