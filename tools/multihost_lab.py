#!/usr/bin/env python3
"""A throw-away setup of the bench spread over machines, for a lab or a test: a private CA and every
machine's certificate (openssl), random passwords, the user files and each machine's router configuration
(`beips router --example-config`, rt/bench/multihost.py), one directory per machine.

    .venv/bin/python tools/multihost_lab.py DIR --machine hil-a=192.168.10.1:PLANT \\
        --machine hil-b=192.168.10.2:CONV_CTRL,CHG_CTRL,DRV1_CTRL,DRV2_CTRL

writes DIR/hil-a/ and DIR/hil-b/ (copy each to /etc/beips on its machine, or give --dir DIR/NAME to
the commands). The first machine listens on tls/ADDRESS:7448, the others connect to it. The CA key stays
in DIR/ca.key: keep it off the machines. Keys, passwords and user files are written readable by their
owner only (0600, the directories 0700). Needs the openssl command.
"""
from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TLS_PORT = 7448


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def write_secret(path: Path, text: str) -> None:
    """`text` into `path`, readable by its owner only (0600) from the moment it exists: passwords and
    user files (created with that mode, so never readable by others in between; an old file is replaced)."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def _private(*paths: Path) -> None:
    """The private keys openssl wrote: owner only."""
    for p in paths:
        os.chmod(p, 0o600)


KEY = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1")     # ECDSA P-256


def make_ca(d: Path) -> None:
    _openssl("req", "-x509", *KEY, "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "30",
             "-subj", "/CN=beips bench CA", cwd=d)


def make_cert(d: Path, name: str, address: str, out: Path, cert_name: str | None = None) -> None:
    """A key and a certificate for `name` (CN; SAN its address and name) signed by d/ca.pem, into `out`."""
    cert_name = cert_name or name
    san = f"IP:{address}" if address.replace(".", "").isdigit() else f"DNS:{address}"
    (d / f"{cert_name}.ext").write_text(f"subjectAltName={san},DNS:{name}\n")
    _openssl("req", *KEY, "-nodes", "-keyout", str(out / f"{cert_name}.key"), "-out",
             f"{cert_name}.csr", "-subj", f"/CN={name}", cwd=d)
    _openssl("x509", "-req", "-in", f"{cert_name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", str(out / f"{cert_name}.pem"), "-days", "30", "-extfile", f"{cert_name}.ext", cwd=d)
    _private(out / f"{cert_name}.key")


def make_lab(root: Path, machines: dict[str, tuple[str, list[str]]], *, port: int | dict = 7447,
             tls_port: int = TLS_PORT, channel: str = "bench") -> dict[str, Path]:
    """`machines`: name -> (address, its nodes' source tags), the first one listening on tls/ADDRESS:tls_port;
    `port`: the routers' loopback port (or name -> port, for machines sharing one loopback). Returns name ->
    its directory (ca.pem, NAME.pem/.key, NAME.pw, TAG.pw, users.txt, router.json5)."""
    from rt.bench.multihost import render, router_config
    root.mkdir(parents=True, exist_ok=True)
    os.chmod(root, 0o700)                         # the CA key lives here
    make_ca(root)
    _private(root / "ca.key")
    names = list(machines)
    first_addr = machines[names[0]][0]
    pw = {n: secrets.token_hex(16) for n in names}
    pw.update({t: secrets.token_hex(16) for _, tags in machines.values() for t in tags})
    dirs = {}
    for i, (name, (address, tags)) in enumerate(machines.items()):
        d = root / name
        d.mkdir(mode=0o700, exist_ok=True)
        (d / "ca.pem").write_bytes((root / "ca.pem").read_bytes())
        make_cert(root, name, address, d)
        peers = {p: machines[p][1] for p in names if p != name}
        users = list(tags) + ([p for p in names if p != name] if i == 0 else [])
        write_secret(d / "users.txt", "".join(f"{u}:{pw[u]}\n" for u in users))
        for u in [name, *tags]:
            write_secret(d / f"{u}.pw", pw[u] + "\n")
        listen = [f"tls/{address}:{tls_port}"] if i == 0 else []
        connect = [] if i == 0 else [f"tls/{first_addr}:{tls_port}"]
        p = port[name] if isinstance(port, dict) else port
        cfg = router_config(name, tags, peers, listen, connect, port=p, directory=str(d), channel=channel)
        (d / "router.json5").write_text(render(cfg, name, tags, port=p, directory=str(d), channel=channel))
        dirs[name] = d
    return dirs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir", type=Path)
    ap.add_argument("--machine", action="append", required=True, metavar="NAME=ADDRESS:TAGS")
    ap.add_argument("--port", type=int, default=7447, help="loopback port of each router (default 7447)")
    ap.add_argument("--channel", default="bench")
    args = ap.parse_args(argv)
    machines = {}
    for spec in args.machine:
        name, _, rest = spec.partition("=")
        address, _, tags = rest.rpartition(":")
        if not name or not address or not tags:
            ap.error(f"--machine {spec!r}: use NAME=ADDRESS:TAG,TAG")
        machines[name] = (address, tags.split(","))
    for name, d in make_lab(args.dir, machines, port=args.port, channel=args.channel).items():
        print(f"{name}: {d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
