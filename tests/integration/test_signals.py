"""A node sent SIGTERM twice in quick succession (the launcher's SIGTERM plus PR_SET_PDEATHSIG when the
launcher dies) exits cleanly instead of deadlocking in a re-entrant signal handler."""
import signal
import subprocess
import sys
import time
from pathlib import Path

from rt.bench.launcher import free_port

REPO = Path(__file__).resolve().parents[2]


def test_ctrl_survives_a_burst_of_sigterms():
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "rt.cli", "ctrl", "drive", "--drive", "1", "--bus",
                          f"zenoh:sig?connect=tcp/127.0.0.1:{port}", "--mode", "lockstep", "--quiet"],
                         cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(4.0)
        for _ in range(20):
            p.send_signal(signal.SIGTERM)
        assert p.wait(30) == 0
    finally:
        if p.poll() is None:
            p.kill()
