"""The client side of the control plane, for `beips fault`, `beips helm`, `beips param` and scripts: send
one request to the plant listening on an endpoint and return its reply.

    reply = send_control("tcp/127.0.0.1:7447", "bench", {"op": "helm", "set": {"Drv1SpeedRef": 900}},
                         token=read_token("runs/x/control.token"))
    add_arguments(parser); why = endpoint_error(args)   # the options every control command shares

The plant answers only requests carrying its run's token (rt/control/token.py): `--token-file` names the
file it wrote, RECORD_DIR/control.token (`beips run` prints the whole command line).
"""
from __future__ import annotations

import json
import os
import time

from rt.control.server import control_key


def add_arguments(p) -> None:
    """The options every control-plane command shares (`beips fault`, `beips helm`, `beips param`)."""
    p.add_argument("--bus-control", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                   help="the plant's Zenoh endpoint (tcp/127.0.0.1:PORT; `beips run` prints it)")
    p.add_argument("--channel", default="bench", help="bus channel name (default bench)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the plant's answer")
    p.add_argument("--wait", type=float, default=30.0, metavar="S",
                   help="keep trying an endpoint that is not reachable yet, or a plant that does not answer yet, "
                        "for up to S seconds (a bench prints its endpoint while it starts; default 30, 0: once)")
    p.add_argument("--token-file", metavar="FILE",
                   help="the run's control token: RECORD_DIR/control.token, which the plant writes readable by "
                        "its user only (`beips run` prints the command with it; docs/security.md)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback endpoint (a bench spread over machines; see the README on TLS)")


def endpoint_error(args) -> str | None:
    """Why the control options cannot be used (one line), or None."""
    ep = args.bus_control
    if "/" not in ep or ":" not in ep:
        return f"--bus-control {ep!r}: expected an endpoint like tcp/127.0.0.1:7447"
    from rt.bus.urls import is_loopback
    if not is_loopback(ep) and not args.allow_remote:
        return (f"--bus-control {ep}: not a loopback endpoint (the bench listens on loopback only; pass "
                "--allow-remote for a TLS bench spread over machines)")
    if not (args.timeout > 0 and args.wait >= 0):
        return "--timeout must be > 0 and --wait >= 0 seconds"
    return None


def request(args, command: dict) -> dict:
    """send_control with the shared options of `args`: the token of `--token-file` (a plant still starting
    writes it a moment after printing its endpoint: waited for up to --wait seconds; ConfigError if it
    cannot be read)."""
    token = None
    if args.token_file:
        from rt.base.check import ConfigError
        from rt.control.token import read_token
        deadline = time.monotonic() + max(0.0, args.wait)
        while True:
            try:
                token = read_token(args.token_file)
                break
            except ConfigError:
                if time.monotonic() >= deadline or os.path.lexists(args.token_file):
                    raise
                time.sleep(0.5)
    return send_control(args.bus_control, args.channel, command, timeout_s=args.timeout, wait_s=args.wait,
                        token=token)


def zenoh_client_config(endpoint: str):
    """Zenoh config of a control client: connect to one explicit endpoint, no scouting, no listening."""
    import zenoh
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("client"))
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def send_control(endpoint: str, channel: str, command: dict, timeout_s: float = 5.0, wait_s: float = 0.0,
                 token: str | None = None) -> dict:
    """Send one control command to the plant listening on `endpoint` (e.g. tcp/127.0.0.1:7447), with the
    run's `token`; returns its reply, or {"ok": False, "error": ...} if nobody answered. Until `wait_s`
    has passed, an endpoint that is not reachable yet, or a plant that does not answer yet, is tried
    again every half second (a bench prints its endpoint while it is still starting)."""
    import zenoh
    if token is not None:
        command = {**command, "token": token}
    deadline = time.monotonic() + max(0.0, wait_s)
    waited = f" (tried for {wait_s:g} s)" if wait_s > 0 else ""
    while True:
        try:
            sess = zenoh.open(zenoh_client_config(endpoint))
        except Exception as exc:  # noqa: BLE001 - zenoh's message names Rust sources: give the reason
            if time.monotonic() < deadline:
                time.sleep(0.5)
                continue
            why = str(exc).splitlines()[0].split(" at ")[0] if str(exc) else type(exc).__name__
            return {"ok": False, "error": f"cannot connect to {endpoint}{waited}: nothing answers there - is the "
                                          f"bench running, and is this the endpoint it printed? ({why})"}
        try:
            replies = sess.get(control_key(channel), payload=json.dumps(command).encode(), timeout=timeout_s)
            for r in replies:
                if r.ok is not None:
                    return json.loads(r.ok.payload.to_bytes().decode())
                return {"ok": False, "error": f"error reply: {r.err.payload.to_bytes().decode(errors='replace')}"}
        finally:
            sess.close()
        if time.monotonic() >= deadline:
            return {"ok": False, "error": f"no plant answered on {control_key(channel)} via {endpoint} within "
                                          f"{timeout_s:g} s{waited}"}
        time.sleep(0.5)
