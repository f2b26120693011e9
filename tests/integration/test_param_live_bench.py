"""`beips param get|set` against a running `beips run` (lockstep, the built-in controllers): a change is
applied by the plant process (the bench stopped with Ctrl-C once done), refused when out of range (exit status 2, the plant's reason), and lands
in summary.json (params, faults.log) and the CAN log's side file with the CAN log's timestamp."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest

from helpers_proc import control_endpoint, wait_for_log

REPO = Path(__file__).resolve().parents[2]


def _param(ep, *args):
    """`beips param` with the endpoint and the run's token file ("EP TOKEN_FILE")."""
    ep, token = ep
    return subprocess.run([sys.executable, "-m", "rt.cli", "param", "--bus-control", ep, "--token-file", token, *args],
                          capture_output=True, text=True, timeout=60, cwd=REPO)


def test_param_set_on_a_running_bench(tmp_path, short_profile):
    rec = tmp_path / "rec"
    p = subprocess.Popen([sys.executable, "-m", "rt.cli", "run", "--profile", str(short_profile), "--record", str(rec),
                          "--until", "600", "--no-telemetry", "--no-progress", "--ack-timeout", "20", "--rt-priority", "0"],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env={**os.environ, "CI": "true"})
    lines = []
    try:
        ep = control_endpoint(p, lines)
        assert ep, "".join(lines)
        ep = (ep, str(rec / "control.token"))
        assert wait_for_log(rec / "can.log", p), "".join(lines)      # the bench is stepping: its CAN log grows
        r = _param(ep, "set", "charger.p_max=1.5e6", "hotel.load_scale=2")      # waits for the plant to answer
        assert r.returncode == 0 and "charger.p_max" in r.stdout, r.stdout + r.stderr
        r = _param(ep, "set", "drive.I_cont=1000")            # in its range, but above I_peak: the plant refuses
        assert r.returncode == 2 and "at most drive.I_peak = 900" in r.stderr, r.stderr
        r = _param(ep, "get", "charger.p_max")
        assert r.returncode == 0 and "1.5e+06" in r.stdout and "live: beips param set at t = " in r.stdout, r.stdout
        p.send_signal(signal.SIGINT)              # Ctrl-C: the bench stops and writes its record
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    s = json.loads((rec / "summary.json").read_text())
    ch = s["params"]["changed"]
    assert ch["charger.p_max"]["value"] == 1.5e6 and ch["charger.p_max"]["base"] == 2.76e6
    assert ch["hotel.load_scale"]["value"] == 2 and "drive.I_cont" not in ch
    assert any("param set charger.p_max=1.5e+06" in line for line in s["faults"]["log"])
    ev = [json.loads(x) for x in (rec / "can.events.jsonl").read_text().splitlines()]
    assert {e["key"] for e in ev} == {"charger.p_max", "hotel.load_scale"} and ev[0]["t"] > 0
    # the side file's timestamp is the CAN log's clock (epoch + sim time): inside the log's span
    log = list(can.LogReader(str(rec / "can.log")))
    assert log[0].timestamp <= ev[0]["timestamp"] <= log[-1].timestamp
    assert ev[0]["timestamp"] - log[0].timestamp == pytest.approx(ev[0]["t"], abs=0.02)
