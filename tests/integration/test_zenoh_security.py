"""Zenoh exposure: the default bench (`beips run` / Bench: the plant listens on tcp/127.0.0.1:<free port>,
multicast scouting off) must not accept a connection from another host. A network namespace created by
the test plays the other host (veth pair 10.213.x.1 <-> .2); skipped cleanly when namespaces cannot be
created (not root). A positive control (a session listening on the veth address) shows the probe would
see an exposed bench."""
from __future__ import annotations

import re
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import pytest

REPO = Path(__file__).resolve().parents[2]

PROBE = r"""
import json, socket, sys, time, zenoh
host, port, key = sys.argv[1], int(sys.argv[2]), sys.argv[3]
s = socket.socket(); s.settimeout(2.0)
try:
    s.connect((host, port)); tcp = "connected"
except OSError as exc:
    tcp = type(exc).__name__
finally:
    s.close()
cfg = zenoh.Config()
cfg.insert_json5("mode", '"peer"')
cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/{host}:{port}"]))
cfg.insert_json5("listen/endpoints", "[]")
cfg.insert_json5("scouting/multicast/enabled", "false")
n = [0]
sess = zenoh.open(cfg)
sub = sess.declare_subscriber(key, lambda sample: n.__setitem__(0, n[0] + 1))
time.sleep(4.0)
print(json.dumps({"tcp": tcp, "samples": n[0]}))
sess.close()
"""


def _sh(*cmd, check=True):
    return subprocess.run(cmd, capture_output=True, text=True, check=check)


@pytest.fixture
def netns():
    tag = uuid.uuid4().hex[:6]
    ns, vh, vn = f"beips{tag}", f"bh{tag}", f"bn{tag}"
    sub = 200 + int(tag[:2], 16) % 50
    host_ip, ns_ip = f"10.{sub}.0.1", f"10.{sub}.0.2"
    try:
        _sh("ip", "netns", "add", ns)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        pytest.skip(f"cannot create a network namespace here: {getattr(exc, 'stderr', exc)}")
    try:
        _sh("ip", "link", "add", vh, "type", "veth", "peer", "name", vn)
        _sh("ip", "link", "set", vn, "netns", ns)
        _sh("ip", "addr", "add", f"{host_ip}/24", "dev", vh)
        _sh("ip", "link", "set", vh, "up")
        _sh("ip", "netns", "exec", ns, "ip", "addr", "add", f"{ns_ip}/24", "dev", vn)
        _sh("ip", "netns", "exec", ns, "ip", "link", "set", vn, "up")
        _sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
    except subprocess.CalledProcessError as exc:
        _sh("ip", "netns", "del", ns, check=False)
        _sh("ip", "link", "del", vh, check=False)
        pytest.skip(f"cannot set up the veth pair: {exc.stderr}")
    yield ns, host_ip
    _sh("ip", "netns", "del", ns, check=False)
    _sh("ip", "link", "del", vh, check=False)


def _probe(ns, host, port, channel):
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-c", PROBE, host, str(port),
                             f"beips/can/{channel}/frames"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _serve(bus, seconds):
    m = can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        bus.send(m)
        time.sleep(0.02)


def test_default_bench_refuses_other_hosts(netns):
    import json

    from rt.bus.urls import open_bus
    from rt.bench.launcher import bus_urls, free_port
    ns, host_ip = netns
    plant_url, _ = bus_urls(None)
    assert "listen=tcp/127.0.0.1:" in plant_url
    port = int(re.search(r"listen=tcp/127\.0\.0\.1:(\d+)", plant_url).group(1))
    bus = open_bus(plant_url)
    try:
        probe = _probe(ns, host_ip, port, "bench")
        _serve(bus, 6.0)
        out, err = probe.communicate(timeout=60)
    finally:
        bus.shutdown()
    res = json.loads(out.strip().splitlines()[-1]) if out.strip() else pytest.fail(err)
    assert res["tcp"] == "ConnectionRefusedError", res
    assert res["samples"] == 0, res

    # positive control: a bench deliberately listening on the veth address is reachable from the namespace
    port2 = free_port()
    bus = open_bus(f"zenoh:exposed?listen=tcp/{host_ip}:{port2}&allow_remote=1")
    try:
        probe = _probe(ns, host_ip, port2, "exposed")
        _serve(bus, 6.0)
        out, err = probe.communicate(timeout=60)
    finally:
        bus.shutdown()
    res = json.loads(out.strip().splitlines()[-1])
    assert res["tcp"] == "connected" and res["samples"] > 0, (res, err)
