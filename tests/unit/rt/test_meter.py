"""rt/timing/meter.py: the kinds add up to the measured thread's own time, whichever thread asks."""
from __future__ import annotations

import threading
import time

from rt.timing.meter import KINDS, Meter


def _burn(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_a_report_asked_from_another_thread_counts_only_the_measured_thread():
    """A node run in a thread of its own (the telemetry node) and reported from the main thread: each kind's
    CPU is that thread's, against its own clock (time.thread_time read in the thread itself), never the
    asking thread's - and no kind is negative."""
    meter, own = Meter(every=1), {}
    _burn(0.3)                                   # the asking thread's CPU, which must not leak in

    def node():
        meter.restart()
        c0 = time.thread_time()
        for _ in range(5):
            meter.to("compute")
            _burn(0.02)
            meter.to("wait")
            time.sleep(0.01)
            meter.step()
        meter.to("other")
        own["cpu"] = time.thread_time() - c0

    t = threading.Thread(target=node)
    t.start()
    t.join()
    r = meter.report(sim_s=60.0)
    kinds = r["kinds"]
    assert all(kinds[k]["cpu_s"] >= 0 and kinds[k]["wall_s"] >= 0 for k in KINDS), kinds
    assert abs(sum(kinds[k]["cpu_s"] for k in KINDS) - own["cpu"]) < 0.02, (kinds, own)
    assert kinds["compute"]["cpu_s"] >= 0.09 and kinds["wait"]["wall_s"] >= 0.045
