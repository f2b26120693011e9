"""Optional OS real-time knobs for the fixed-step loop (Linux), each applied when permitted, never required.

``realtime_context(priority=..., cpus=..., lock_memory=..., gc="freeze", timer_slack_ns=...)`` applies:

* ``priority``       SCHED_FIFO at that priority (1..99) for the *calling thread* (``os.sched_setscheduler``
                     with pid 0 acts on the calling thread on Linux) - enter the context from the thread
                     that runs the loop. Restored to the previous policy/priority on exit.
* ``cpus``           CPU affinity of the calling thread (``os.sched_setaffinity``); restored on exit.
* ``lock_memory``    ``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes libc (no page faults on the hot
                     path); ``munlockall()`` on exit. Off by default: with MCL_FUTURE every later mapping of
                     the process (thread stacks, allocator arenas of native libraries) is locked and
                     populated too.
* ``gc``             None/"off": untouched.
                     "freeze": ``gc.collect(); gc.freeze(); gc.disable()`` - the start-up heap moves to the
                     permanent generation and no automatic collection can interrupt a step; collections run
                     only through ``report.idle`` (pass it as ``FixedStepLoop(idle_fn=...)``): a gen-0
                     collection every ``gc_every`` idle calls, gen-1 every 10th, gen-2 every 100th of those.
                     "gen0": freeze, keep automatic collection but for generation 0 only (thresholds
                     ``(700, 2**30, 2**30)``); ``report.idle`` does the older generations in idle time.
                     "disable": ``gc.disable()`` only (no idle collection; for short runs).
                     On exit: thresholds restored, ``gc.unfreeze()``, gc re-enabled if it was.
* ``timer_slack_ns`` ``prctl(PR_SET_TIMERSLACK)`` for the calling thread (default timer slack is 50 us, which
                     adds to every sleep of a SCHED_OTHER thread); restored on exit.

``process_priority(priority)`` is the process-wide SCHED_FIFO: every thread of the process (the caller's,
and the ones already running, e.g. a Zenoh session's runtime threads) and, by inheritance, every thread
they start later. The lockstep plant uses it (`beips plant --rt-priority`): its critical path runs through
Zenoh's receive and transmit threads as much as through the Python thread.

The context yields an :class:`RTReport`: ``applied`` (knob -> what was done), ``refused`` (knob -> reason,
with the errno name for OS refusals), ``idle`` (callable or None). Nothing raises for a refused knob.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import gc as _gc
import os
import threading
from dataclasses import dataclass, field
from typing import Callable, Iterable

__all__ = ["RTReport", "realtime_context", "process_priority", "run_at_priority", "fifo_permitted",
           "GcIdleCollector"]

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30
_GC_MODES = (None, "off", "freeze", "gen0", "disable")


@dataclass
class RTReport:
    applied: dict[str, str] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)
    restored: dict[str, str] = field(default_factory=dict)
    idle: Callable[[], None] | None = None

    def as_dict(self) -> dict:
        return {"applied": dict(self.applied), "refused": dict(self.refused),
                "restored": dict(self.restored)}

    def sched_label(self) -> str:
        """One line for a summary: the SCHED_FIFO applied, or normal priority (and why)."""
        if "sched" in self.applied:
            return self.applied["sched"]
        return f"normal (SCHED_FIFO refused: {self.refused['sched']})" if "sched" in self.refused else "normal"

    def __str__(self) -> str:
        parts = [f"{k}: {v}" for k, v in self.applied.items()]
        parts += [f"{k}: REFUSED ({v})" for k, v in self.refused.items()]
        return "; ".join(parts) if parts else "no real-time knobs requested"


# One thread for the numerical libraries in every bench process (numpy's OpenBLAS, OpenMP, MKL): the plant's
# few small matrix exponentials gain nothing from a thread pool, and pool threads that busy-wait for work can
# starve the other nodes - at real-time priority, for ever. Set before numpy is first imported (rt/cli/__init__.py
# for a `beips` process; rt/bench/supervisor.py for every node it starts).
SINGLE_THREAD_MATH = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _oserr(e: OSError) -> str:
    name = errno.errorcode.get(e.errno, str(e.errno)) if e.errno is not None else "?"
    return f"{name}: {e.strerror or e}"


_libc = None


def _get_libc():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    return _libc


class GcIdleCollector:
    """Manual, incremental garbage collection for idle time: each call counts; every ``every`` calls a
    gen-0 collection, every 10th of those gen-1, every 100th gen-2 (the frozen heap is never scanned).
    ``collections`` counts what ran per generation."""

    def __init__(self, every: int = 1, min_generation: int = 0):
        self.every = max(1, int(every))
        self.min_generation = min_generation
        self._calls = 0
        self._n = 0
        self.collections = [0, 0, 0]

    def __call__(self) -> None:
        self._calls += 1
        if self._calls % self.every:
            return
        self._n += 1
        gen = 2 if self._n % 100 == 0 else 1 if self._n % 10 == 0 else self.min_generation
        gen = max(gen, self.min_generation)
        _gc.collect(gen)
        self.collections[gen] += 1


def _thread_ids() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:           # no /proc: the calling thread only
        return [0]


def fifo_permitted() -> bool:
    """Can this process use SCHED_FIFO? (Tried on the calling thread at priority 1 and undone.)"""
    try:
        pol, par = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        return False
    os.sched_setscheduler(0, pol, par)
    return True


@contextlib.contextmanager
def process_priority(priority: int | None):
    """SCHED_FIFO at ``priority`` (clamped to 1..99) for every thread of this process; yields an
    :class:`RTReport` (``applied["sched"]`` or ``refused["sched"]`` with the errno name, e.g. EPERM for a
    user without CAP_SYS_NICE or an RLIMIT_RTPRIO). ``None`` or 0: nothing is changed. On exit every thread
    gets its previous policy back, and threads started meanwhile (which inherited SCHED_FIFO) the policy
    the calling thread had."""
    rep = RTReport()
    if not priority:
        yield rep
        return
    old: dict[int, tuple[int, os.sched_param]] = {}
    try:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        prio = min(max(int(priority), lo), hi)
        base = (os.sched_getscheduler(0), os.sched_getparam(0))
        # the calling thread first: if that is refused, nothing was changed
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        old[0] = base
        me = threading.get_native_id()
        for tid in _thread_ids():
            if tid in (0, me):
                continue
            try:
                prev = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
                old[tid] = prev
            except OSError:   # the thread ended meanwhile (ESRCH)
                continue
        rep.applied["sched"] = (f"SCHED_FIFO priority {prio} (every thread of the process: {len(old)} now, "
                                "later ones inherit it)")
    except (OSError, AttributeError) as e:
        rep.refused["sched"] = _oserr(e) if isinstance(e, OSError) else f"unsupported: {e}"
    try:
        yield rep
    finally:
        if old:
            base = old.pop(0)
            me = threading.get_native_id()
            for tid in _thread_ids():
                if tid == me:
                    continue
                pol, par = old.get(tid, base)
                try:
                    os.sched_setscheduler(tid, pol, par)
                except OSError:
                    pass
            try:
                os.sched_setscheduler(0, *base)
            except OSError:
                pass
            rep.restored["sched"] = f"policy {base[0]} priority {base[1].sched_priority}"


def run_at_priority(cmd: str, priority: int, fn: Callable[[RTReport], int],
                    say: Callable[[str], object] | None = None) -> int:
    """For a node's command line: ``fn(report)`` inside ``process_priority(priority)`` - call it before the
    node opens its bus, so that the transport's threads start at that priority too. Returns 2 (and says why)
    for a priority outside 0..99; a refusal is said once (to stderr unless `say` is given) and the node runs
    at normal priority."""
    import sys
    say = say or (lambda text: print(text, file=sys.stderr, flush=True))
    if not 0 <= priority <= 99:
        print(f"{cmd}: --rt-priority {priority} outside 0..99", file=sys.stderr)
        return 2
    with process_priority(priority) as rep:
        if rep.refused:
            say(f"{cmd}: SCHED_FIFO priority {priority} refused ({rep.refused['sched']}): running at normal priority")
        return fn(rep)


@contextlib.contextmanager
def realtime_context(priority: int | None = None, cpus: Iterable[int] | None = None,
                     lock_memory: bool = False, gc: str | None = "freeze",
                     timer_slack_ns: int | None = None, gc_every: int = 1):
    """Apply the requested knobs (see the module docstring), yield an :class:`RTReport`, restore."""
    if gc not in _GC_MODES:
        raise ValueError(f"gc must be one of {_GC_MODES}, got {gc!r}")
    rep = RTReport()
    undo: list[tuple[str, Callable[[], str]]] = []
    if priority is not None:
        _knob_sched(priority, rep, undo)
    if cpus is not None:
        _knob_affinity(cpus, rep, undo)
    if timer_slack_ns is not None:
        _knob_timer_slack(timer_slack_ns, rep, undo)
    if lock_memory:
        _knob_mlock(lock_memory, rep, undo)
    if gc not in (None, "off"):
        _knob_gc(gc, rep, undo, gc_every)

    try:
        yield rep
    finally:
        for name, fn in reversed(undo):
            try:
                rep.restored[name] = fn()
            except OSError as e:
                rep.restored[name] = f"restore failed: {_oserr(e)}"


def _knob_sched(priority, rep: RTReport, undo: list) -> None:
    """The SCHED_FIFO knob of realtime_context: applied into `rep`, its undo appended to `undo`."""
    try:
        old_pol = os.sched_getscheduler(0)
        old_par = os.sched_getparam(0)
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        prio = min(max(int(priority), lo), hi)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        rep.applied["sched"] = f"SCHED_FIFO priority {prio} (calling thread)"

        def _undo_sched(old_pol=old_pol, old_par=old_par):
            os.sched_setscheduler(0, old_pol, old_par)
            return f"policy {old_pol} priority {old_par.sched_priority}"
        undo.append(("sched", _undo_sched))
    except (OSError, AttributeError) as e:
        rep.refused["sched"] = _oserr(e) if isinstance(e, OSError) else f"unsupported: {e}"


def _knob_affinity(cpus, rep: RTReport, undo: list) -> None:
    """The CPU affinity knob of realtime_context: applied into `rep`, its undo appended to `undo`."""
    want = set(int(c) for c in cpus)
    try:
        old = os.sched_getaffinity(0)
        os.sched_setaffinity(0, want)
        rep.applied["affinity"] = f"cpus {sorted(want)}"

        def _undo_aff(old=old):
            os.sched_setaffinity(0, old)
            return f"cpus {sorted(old)}"
        undo.append(("affinity", _undo_aff))
    except (OSError, AttributeError) as e:
        rep.refused["affinity"] = _oserr(e) if isinstance(e, OSError) else f"unsupported: {e}"


def _knob_timer_slack(timer_slack_ns, rep: RTReport, undo: list) -> None:
    """The timer slack knob of realtime_context: applied into `rep`, its undo appended to `undo`."""
    try:
        libc = _get_libc()
        old = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(max(1, int(timer_slack_ns))), 0, 0, 0) != 0:
            e = ctypes.get_errno()
            raise OSError(e, os.strerror(e))
        rep.applied["timer_slack"] = f"{max(1, int(timer_slack_ns))} ns (was {old} ns)"

        def _undo_slack(old=old):
            _get_libc().prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(old), 0, 0, 0)
            return f"{old} ns"
        undo.append(("timer_slack", _undo_slack))
    except (OSError, AttributeError) as e:
        rep.refused["timer_slack"] = _oserr(e) if isinstance(e, OSError) else f"unsupported: {e}"


def _knob_mlock(lock_memory, rep: RTReport, undo: list) -> None:
    """The mlockall knob of realtime_context: applied into `rep`, its undo appended to `undo`."""
    try:
        libc = _get_libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            e = ctypes.get_errno()
            raise OSError(e, os.strerror(e))
        rep.applied["mlockall"] = "MCL_CURRENT|MCL_FUTURE"

        def _undo_lock():
            _get_libc().munlockall()
            return "munlockall"
        undo.append(("mlockall", _undo_lock))
    except (OSError, AttributeError) as e:
        rep.refused["mlockall"] = _oserr(e) if isinstance(e, OSError) else f"unsupported: {e}"


def _knob_gc(gc, rep: RTReport, undo: list, gc_every: int = 1) -> None:
    """The garbage collector knob of realtime_context: applied into `rep`, its undo appended to `undo`."""
    was_enabled = _gc.isenabled()
    old_thr = _gc.get_threshold()
    if gc in ("freeze", "gen0"):
        _gc.collect()
        _gc.freeze()
    if gc in ("freeze", "disable"):
        _gc.disable()
    if gc == "gen0":
        _gc.set_threshold(old_thr[0] or 700, 1 << 30, 1 << 30)
        _gc.enable()
    if gc == "freeze":
        rep.idle = GcIdleCollector(every=gc_every)
        rep.applied["gc"] = (f"frozen ({_gc.get_freeze_count()} objects), automatic gc disabled, "
                             f"gen-0 collection in idle time every {gc_every} step(s)")
    elif gc == "gen0":
        rep.idle = GcIdleCollector(every=max(10, gc_every), min_generation=1)
        rep.applied["gc"] = (f"frozen ({_gc.get_freeze_count()} objects), automatic gc gen-0 only, "
                             "older generations in idle time")
    else:
        rep.applied["gc"] = "automatic gc disabled"

    def _undo_gc(was_enabled=was_enabled, old_thr=old_thr, mode=gc):
        _gc.set_threshold(*old_thr)
        if mode in ("freeze", "gen0"):
            _gc.unfreeze()
        if was_enabled:
            _gc.enable()
        else:
            _gc.disable()
        return f"thresholds {old_thr}, {'enabled' if was_enabled else 'disabled'}"
    undo.append(("gc", _undo_gc))


