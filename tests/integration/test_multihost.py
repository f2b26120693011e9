"""The bench spread over two machines, for real: two network namespaces joined by a veth pair play the two
hosts; in each a `beips router` with the documented configuration (tools/multihost_lab.py: a CA and
certificates made with openssl, mutual TLS + user/password between the routers, access control); the
plant connects to its host's router as a client, the four controllers to theirs (`beips plant/ctrl
--mode lockstep` with the URLs of rt/bench/multihost.py node_url, built on the launcher's controller_url).

A lockstep LP1 segment gives a CAN log byte-identical to the same segment on one host (`beips run`,
the launcher's default bench). A node with a wrong password, one without a client certificate and one
whose user publishes under another node's tag are kept out, and named: by the plant's lockstep timeout,
and by the router's log (the refused password, the missing certificate, the access-control denial).

Skipped cleanly where namespaces cannot be made (not root) or openssl is missing."""
from __future__ import annotations

import importlib.util
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
UNTIL = "5"                              # sim seconds of LP1: 500 lockstep steps
LOG_EPOCH = "1766102400"                 # both runs date their logs alike (2025-12-19 00:00 UTC)
CONTROLLERS = ("CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL")
LOG_REFUSALS = "warn,zenoh_transport::unicast::establishment=debug,zenoh::net::routing::interceptor::access_control=trace"

def _sh(*cmd, check=True):
    return subprocess.run(cmd, capture_output=True, text=True, check=check)


@pytest.fixture(scope="module")
def hosts():
    """Two network namespaces A and B joined by a veth pair: {name: (namespace, address)}."""
    tag = uuid.uuid4().hex[:6]
    ns = {"hil-a": f"mha{tag}", "hil-b": f"mhb{tag}"}
    sub = 100 + int(tag[:2], 16) % 100
    addr = {"hil-a": f"10.{sub}.1.1", "hil-b": f"10.{sub}.1.2"}
    va, vb = f"ma{tag}", f"mb{tag}"
    made = []
    try:
        for n in ns.values():
            _sh("ip", "netns", "add", n)
            made.append(n)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        for n in made:
            _sh("ip", "netns", "del", n, check=False)
        pytest.skip(f"cannot create network namespaces here: {getattr(exc, 'stderr', exc)}")
    try:
        _sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        for host, dev in (("hil-a", va), ("hil-b", vb)):
            _sh("ip", "link", "set", dev, "netns", ns[host])
            _sh("ip", "-n", ns[host], "addr", "add", f"{addr[host]}/24", "dev", dev)
            _sh("ip", "-n", ns[host], "link", "set", dev, "up")
            _sh("ip", "-n", ns[host], "link", "set", "lo", "up")
    except subprocess.CalledProcessError as exc:
        for n in made:
            _sh("ip", "netns", "del", n, check=False)
        pytest.skip(f"cannot set up the veth pair: {exc.stderr}")
    yield {h: (ns[h], addr[h]) for h in ns}
    for n in ns.values():
        _sh("ip", "netns", "del", n, check=False)


@pytest.fixture(scope="module")
def lab(hosts, tmp_path_factory):
    """The documented setup of both machines: {machine: its directory}."""
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl CLI")
    spec = importlib.util.spec_from_file_location("multihost_lab", REPO / "tools" / "multihost_lab.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.make_lab(tmp_path_factory.mktemp("lab"), {"hil-a": (hosts["hil-a"][1], ["PLANT"]),
                                           "hil-b": (hosts["hil-b"][1], list(CONTROLLERS))})


class Procs:
    """Processes started in the namespaces, each logging to a file; stopped by pid at the end."""

    def __init__(self, hosts, tmp: Path):
        self.hosts, self.tmp, self.procs = hosts, tmp, {}

    def start(self, name: str, host: str | None, *args: str) -> subprocess.Popen:
        cmd = [sys.executable, "-m", "rt.cli", *args]
        if host is not None:
            cmd = ["ip", "netns", "exec", self.hosts[host][0], *cmd]
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, text=True)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return re.sub(r"\x1b\[[0-9;]*m", "", (self.tmp / f"{name}.log").read_text(errors="replace"))

    def wait_log(self, name: str, pattern: str, count: int = 1, timeout: float = 120.0) -> str:
        deadline = time.monotonic() + timeout
        while True:
            text = self.log(name)
            if len(re.findall(pattern, text)) >= count:
                return text
            p = self.procs[name]
            if p.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"{name}: no {count} x {pattern!r} (exit {p.returncode}):\n{text[-3000:]}")
            time.sleep(0.2)

    def stop(self, name: str, timeout: float = 30.0) -> int:
        p = self.procs[name]
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
        try:
            return p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            return p.wait(10)

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name)


@pytest.fixture
def procs(hosts, tmp_path):
    ps = Procs(hosts, tmp_path)
    yield ps
    ps.stop_all()


def _routers(procs, lab, log=None):
    extra = ["--log", log] if log else []
    procs.start("router-a", "hil-a", "router", "--config", str(lab["hil-a"] / "router.json5"), *extra)
    procs.start("router-b", "hil-b", "router", "--config", str(lab["hil-b"] / "router.json5"), "--user", "hil-b",
                "--password-file", str(lab["hil-b"] / "hil-b.pw"), *extra)
    # each sees the other, authenticated by its certificate
    procs.wait_log("router-a", r"\+ router \w+ tls/\S+ <- tls/\S+, certificate hil-b")
    procs.wait_log("router-b", r"\+ router \w+ tls/\S+ <- tls/\S+, certificate hil-a")


def _ctrl(procs, tag: str, url: str):
    from rt.config.processes import CtrlConfig
    from rt.contract import registry
    argv = CtrlConfig.for_spec(registry.BY_NODE[tag], bus=url, mode="lockstep", quiet=True).to_argv()
    return procs.start(tag, "hil-b", *argv)


def _plant(procs, url: str, *args: str):
    return procs.start("plant", "hil-a", "plant", "--bus", url, "--mode", "lockstep", "--until", UNTIL,
                       "--no-progress", "--no-summary", *args)


def test_spread_bench_gives_the_can_log_of_one_host(hosts, lab, procs, tmp_path):
    from rt.bench.multihost import node_url
    one_host = procs.start("one-host", None, "run", "--until", UNTIL, "--no-telemetry", "--no-progress",
                           "--record", str(tmp_path / "one"), "--log-epoch", LOG_EPOCH)
    _routers(procs, lab)
    for tag in CONTROLLERS:
        _ctrl(procs, tag, node_url(tag, directory=str(lab["hil-b"])))
    plant = _plant(procs, node_url("PLANT", directory=str(lab["hil-a"])), "--record", str(tmp_path / "spread"),
                   "--log-epoch", LOG_EPOCH)
    assert plant.wait(300) == 0, procs.log("plant")[-3000:]
    assert one_host.wait(300) == 0, procs.log("one-host")[-3000:]
    spread, one = (tmp_path / "spread" / "can.log").read_bytes(), (tmp_path / "one" / "can.log").read_bytes()
    assert len(spread.splitlines()) > 5000             # 500 steps of status, commands and acknowledges
    assert spread == one
    # every node came in through its own machine's router, on loopback
    assert len(re.findall(r"\+ client \w+ tcp/127\.0\.0\.1:7447 <- tcp/127\.0\.0\.1:\d+", procs.log("router-b"))) >= 4
    assert re.search(r"\+ client \w+ tcp/127\.0\.0\.1:7447 <- tcp/127\.0\.0\.1:\d+", procs.log("router-a"))
    for r in ("router-a", "router-b"):                   # clean stop on SIGTERM
        assert procs.stop(r) == 0
        assert procs.log(r).rstrip().endswith("[router] stopped")


def test_spread_bench_keeps_out_and_names_impostors(hosts, lab, procs, tmp_path):
    from rt.bench.multihost import node_url
    a, b = lab["hil-a"], lab["hil-b"]
    (tmp_path / "wrong.pw").write_text("guess\n")
    _routers(procs, lab, log=LOG_REFUSALS)
    _ctrl(procs, "CONV_CTRL", node_url("CONV_CTRL", directory=str(b)))                  # the good one
    # a wrong password
    _ctrl(procs, "DRV1_CTRL", node_url("DRV1_CTRL", directory=str(b)).replace(
        f"{b}/DRV1_CTRL.pw", str(tmp_path / "wrong.pw")))
    # the machine's credentials but no client certificate, straight to the other machine's TLS port
    _ctrl(procs, "DRV2_CTRL", f"zenoh:bench?connect=tls/{hosts['hil-a'][1]}:7448&mode=client&tls_root_ca={b}/ca.pem"
                              f"&auth_user=hil-b&auth_password_file={b}/hil-b.pw&tag=DRV2_CTRL&accept_from=PLANT")
    # the charger's user publishing under the plant's tag
    _ctrl(procs, "CHG_CTRL", node_url("CHG_CTRL", directory=str(b)).replace("tag=CHG_CTRL", "tag=PLANT"))
    # kept out at the door: both refusals are in the routers' logs; the other two came in
    procs.wait_log("router-b", r"UsrPwd extension - Recv OpenSyn\. Invalid password")
    procs.wait_log("router-a", r"peer sent no certificates")
    log_b = procs.wait_log("router-b", r"\[router\] \+ client \w+ tcp/127\.0\.0\.1:7447", count=2)

    plant = _plant(procs, node_url("PLANT", directory=str(a)), "--join-timeout", "10")
    assert plant.wait(120) == 3, procs.log("plant")[-3000:]
    line = next(s for s in procs.log("plant").splitlines()
                if "did not join within" in s or "no acknowledge of step 0" in s)
    named = set(re.findall(r"\b([A-Z0-9]+_CTRL)\b", line))
    assert named == {"DRV1_CTRL", "DRV2_CTRL", "CHG_CTRL"}, line

    # the charger's acknowledges under the plant's tag were denied by access control, the converter's own
    # not: the router names the session (its zid) with its authenticated user
    log_b = procs.log("router-b")
    zid = {u: re.search(rf"([0-9a-f]+) on \S*Username\({u}\)", log_b).group(1) for u in ("CHG_CTRL", "CONV_CTRL")}
    assert re.search(rf"{zid['CHG_CTRL']} is unauthorized to Put \(ingress\) on beips/can/bench/frames/PLANT", log_b)
    assert not re.search(rf"{zid['CONV_CTRL']} is unauthorized to Put \(ingress\) on beips/can/bench/frames/CONV_CTRL",
                         log_b)
    assert re.search(rf"{zid['CONV_CTRL']} is authorized to Put \(ingress\) on beips/can/bench/frames/CONV_CTRL", log_b)


# --------------------------------------------------------------------------------------------------- loopback
# (no namespaces, no TLS: the access control and the router command on this machine)

def _loopback_router(tmp_path, users: list[str]) -> tuple[Path, int]:
    from helpers_proc import free_port
    from rt.bus.zenoh.router import access_control
    from rt.bench.multihost import json5, sender_keys
    port = free_port()
    (tmp_path / "users.txt").write_text("".join(f"{u}:{u.lower()}-secret\n" for u in users))
    for u in users:
        (tmp_path / f"{u}.pw").write_text(f"{u.lower()}-secret\n")
    cfg = {"mode": "router", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
           "scouting": {"multicast": {"enabled": False}},
           "transport": {"auth": {"usrpwd": {"dictionary_file": str(tmp_path / "users.txt")}}},
           "access_control": access_control({u: {"user": u, "keys": sender_keys("acl", u)} for u in users},
                                            ["beips/can/acl/**"])}
    path = tmp_path / "router.json5"
    path.write_text(json5(cfg))
    return path, port


def test_access_control_makes_the_source_tag_the_identity(tmp_path):
    """User B publishing under A's tag is dropped by the router; A under its own tag, and B under its
    own, get through."""
    import can

    from rt.bus.urls import open_bus
    from rt.bus.zenoh.router import Router, load_config
    path, port = _loopback_router(tmp_path, ["A", "B", "R"])
    router = Router(load_config(str(path)))

    def bus(user, tag):
        return open_bus(f"zenoh:acl?connect=tcp/127.0.0.1:{port}&mode=client&tag={tag}&auth_user={user}"
                        f"&auth_password_file={tmp_path}/{user}.pw")
    rx, a, impostor, b = bus("R", "R"), bus("A", "A"), bus("B", "A"), bus("B", "B")
    got = {0x100: 0, 0x200: 0, 0x300: 0}
    try:
        deadline = time.monotonic() + 30
        while (got[0x100] < 20 or got[0x300] < 20) and time.monotonic() < deadline:
            for sender, fid in ((a, 0x100), (impostor, 0x200), (b, 0x300)):
                sender.send(can.Message(arbitration_id=fid, is_extended_id=False, data=b"x"))
            m = rx.recv(0.05)
            while m is not None:
                got[m.arbitration_id] += 1
                m = rx.recv(0.0)
    finally:
        for x in (rx, a, impostor, b):
            x.shutdown()
        router.close()
    assert got[0x100] >= 20 and got[0x300] >= 20, got
    assert got[0x200] == 0, got


def test_router_command_runs_and_stops_on_sigterm(tmp_path):
    path, port = _loopback_router(tmp_path, ["A"])
    p = subprocess.Popen([sys.executable, "-m", "rt.cli", "router", "--config", str(path)], cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = p.stdout.readline()
        assert re.match(rf"\[router\] \w+ listening on tcp/127\.0\.0\.1:{port}$", first.strip()), first
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert out.strip().endswith("[router] stopped")


def test_router_command_refuses_a_bad_config_in_one_line(tmp_path):
    bad = tmp_path / "r.json5"
    bad.write_text('{\n  mode: "router",\n  listen: { endpoints: ["tcp/127.0.0.1:7447"] },\n'
                   '  scouting: { multicast: { enabled: true } },\n}\n')
    p = subprocess.run([sys.executable, "-m", "rt.cli", "router", "--config", str(bad)], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and p.stdout == ""
    assert p.stderr.startswith("beips router: r.json5: scouting/multicast/enabled: multicast scouting must be off")
