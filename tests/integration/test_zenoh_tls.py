"""TLS and user/password authentication of the zenoh interface (rt/bus/zenoh/session.py security options),
across real processes on loopback: a private CA made with openssl, a listening bus on tls/127.0.0.1."""
from __future__ import annotations

import json
import shutil
import subprocess
import time
import uuid

import can
import pytest

from rt.bus.urls import open_bus

from helpers_proc import Child, free_port

PEER = "zenoh_peer.py"
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


def _run(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """CA + a server certificate for IP 127.0.0.1 + a client certificate, all signed by the CA."""
    d = tmp_path_factory.mktemp("pki")
    _run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
         "-subj", "/CN=beips test CA", cwd=d)
    for name in ("server", "client"):
        _run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
             "-subj", f"/CN={name}", cwd=d)
        (d / f"{name}.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
        _run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext", cwd=d)
    (d / "server.pw").write_text("server-secret\n")
    (d / "client.pw").write_text("client-secret\n")
    (d / "wrong.pw").write_text("guess\n")
    (d / "users.txt").write_text("client:client-secret\n")
    return d


def _exchange(bus, child, timeout=8.0) -> bool:
    """Send a frame; True if the child echoed it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        bus.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=b"T"))
        m = bus.recv(0.3)
        while m is not None:
            if m.arbitration_id == 0x201:
                return True
            m = bus.recv(0.05)
    return False


def test_tls_with_user_password_across_processes(pki):
    port, ch = free_port(), "tls" + uuid.uuid4().hex[:8]
    url = (f"zenoh:{ch}?listen=tls/127.0.0.1:{port}&tls_root_ca={pki}/ca.pem&tls_cert={pki}/server.pem"
           f"&tls_key={pki}/server.key&auth_user=server&auth_password_file={pki}/server.pw"
           f"&auth_dictionary_file={pki}/users.txt")
    assert "secret" not in url                  # the password itself is never in the URL
    bus = open_bus(url)
    good = {"connect": f"tls/127.0.0.1:{port}", "tls_root_ca": f"{pki}/ca.pem", "auth_user": "client",
            "auth_password_file": f"{pki}/client.pw"}
    try:
        with Child.script(PEER, "echo", ch, json.dumps(good), "G") as c:
            assert c.json(key="ready")
            assert _exchange(bus, c), "an authenticated TLS peer exchanges frames"
            bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"G"))
            assert c.json(key="bye", timeout=10)
        # negative controls, each must stay cut off
        bad_cases = {
            "wrong password": {**good, "auth_password_file": f"{pki}/wrong.pw"},
            "no credentials": {k: v for k, v in good.items() if not k.startswith("auth_")},
            "plain tcp to the TLS port": {"connect": f"tcp/127.0.0.1:{port}"},
        }
        for what, opts in bad_cases.items():
            with Child.script(PEER, "echo", ch, json.dumps(opts), "B") as c:
                assert c.json(key="ready")
                assert not _exchange(bus, c, timeout=3.0), f"{what}: frames got through"
                assert bus.peers == 0, what
                c.proc.kill()
    finally:
        bus.shutdown()


def test_mutual_tls_refuses_a_peer_without_certificate(pki):
    port, ch = free_port(), "mtls" + uuid.uuid4().hex[:8]
    bus = open_bus(f"zenoh:{ch}?listen=tls/127.0.0.1:{port}&tls_root_ca={pki}/ca.pem&tls_cert={pki}/server.pem"
                   f"&tls_key={pki}/server.key&tls_mtls=true")
    with_cert = {"connect": f"tls/127.0.0.1:{port}", "tls_root_ca": f"{pki}/ca.pem",
                 "tls_cert": f"{pki}/client.pem", "tls_key": f"{pki}/client.key", "tls_mtls": True}
    without = {"connect": f"tls/127.0.0.1:{port}", "tls_root_ca": f"{pki}/ca.pem"}
    try:
        with Child.script(PEER, "echo", ch, json.dumps(with_cert), "M") as c:
            assert c.json(key="ready")
            assert _exchange(bus, c)
            bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"M"))
            assert c.json(key="bye", timeout=10)
        with Child.script(PEER, "echo", ch, json.dumps(without), "N") as c:
            assert c.json(key="ready")
            assert not _exchange(bus, c, timeout=3.0)
            c.proc.kill()
    finally:
        bus.shutdown()


def test_security_options_are_checked_before_opening(pki, tmp_path):
    from rt.bus.zenoh.bus import ZenohBus
    ep = f"tls/127.0.0.1:{free_port()}"
    with pytest.raises(ValueError, match="tls_cert: no such file"):
        ZenohBus("x", listen=ep, tls_cert=str(tmp_path / "nope.pem"), tls_key=f"{pki}/server.key")
    with pytest.raises(ValueError, match="both auth_user and auth_password_file"):
        ZenohBus("x", listen=ep, auth_user="me")
    with pytest.raises(ValueError, match="both tls_cert and tls_key"):
        ZenohBus("x", listen=ep, tls_cert=f"{pki}/server.pem")
    with pytest.raises(ValueError, match="explicit connect=/listen="):
        ZenohBus("x", tls_root_ca=f"{pki}/ca.pem")
