"""A bench over several machines: the router configuration of one machine (`beips router --example-config`)
and the bus URLs of the bench nodes on it.

Every machine runs one Zenoh router (`beips router --config`). Its bench nodes connect to it as clients on
tcp/127.0.0.1 with user/password authentication, user name = the node's source tag; the routers join
each other over mutual TLS + user/password, user name and certificate common name = the machine's name.
The routers' access control lets each user publish only under its own tag (the plant also on its log
stream and lanes) and each machine only under the tags of its nodes: the source tag a bus reports is the
authenticated identity. User manual: docs/security.md.

Files of a machine NAME, in one directory (default /etc/beips): ca.pem (the CA), NAME.pem + NAME.key (its
certificate, CN = NAME, SAN = the address the other machines use), NAME.pw (its router's password),
TAG.pw for each node (the node's password) and users.txt (`user:password` lines of its nodes and of the
machines that connect to it).
"""
from __future__ import annotations

import json
import re

from rt.config.processes import CtrlConfig
from rt.bus.zenoh.keys import KEY_PREFIX
from rt.bus.zenoh.router import access_control
from rt.contract import registry
from rt.bench.launcher import PLANT_TAG, controller_url

DEFAULT_DIR = "/etc/beips"
DEFAULT_PORT = 7447
DEFAULT_CHANNEL = "bench"
TELEMETRY_USER = "TELEMETRY"              # a node user that reads the plant's log stream
CONTROL_PREFIX = "beips/control"          # the plant's fault control queryable (rt/faults.py)
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


def sender_keys(channel: str, tag: str) -> list[str]:
    """The keys a node with source tag `tag` publishes on: its frames; the plant also its log stream and
    lanes (rt/bus/zenoh/keys.py)."""
    keys = [f"{KEY_PREFIX}/{channel}/frames/{tag}"]
    if tag == PLANT_TAG:
        keys += [f"{KEY_PREFIX}/{channel}/log", f"{KEY_PREFIX}/{channel}/lane/*"]
    return keys


def _names(what: str, names) -> list[str]:
    out = [str(n) for n in names]
    for n in out:
        if not _NAME_RE.match(n):
            raise ValueError(f"bad {what} {n!r}: use letters, digits, '_', '-', '.'")
    return out


def router_config(host: str, nodes, peers: dict, listen=(), connect=(), *, port: int = DEFAULT_PORT,
                  directory: str = DEFAULT_DIR, channel: str = DEFAULT_CHANNEL) -> dict:
    """The zenoh 1.x configuration of machine `host`'s router: `nodes` (source tags) are its bench nodes,
    `peers` {machine name: its nodes' tags} the other machines; `listen`/`connect` its TLS endpoints
    towards them. (ValueError for a bad name or a tag on two machines.)"""
    (host,) = _names("machine name", [host])
    nodes = _names("source tag", nodes)
    if not nodes:
        raise ValueError("give the bench nodes of this machine (their source tags, e.g. PLANT)")
    peers = {_names("machine name", [p])[0]: _names("source tag", t) for p, t in peers.items()}
    seen: dict[str, str] = {}
    for m, tags in [(host, nodes), *peers.items()]:
        for t in tags:
            if t in seen:
                raise ValueError(f"source tag {t} is on two machines ({seen[t]}, {m}): one node, one place")
            seen[t] = m
    for ep in (*listen, *connect):
        if not str(ep).startswith("tls/"):
            raise ValueError(f"machines join over TLS: {ep!r} is not a tls/HOST:PORT endpoint")
    senders = {t: {"user": t, "keys": sender_keys(channel, t)} for t in nodes}
    for p, tags in peers.items():
        senders[f"machine {p}"] = {"cert": p, "keys": [k for t in tags for k in sender_keys(channel, t)]}
    d = directory.rstrip("/")
    return {
        "mode": "router",
        "listen": {"endpoints": [f"tcp/127.0.0.1:{int(port)}", *listen]},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate": f"{d}/ca.pem",
                             "listen_certificate": f"{d}/{host}.pem", "listen_private_key": f"{d}/{host}.key",
                             "connect_certificate": f"{d}/{host}.pem", "connect_private_key": f"{d}/{host}.key",
                             "enable_mtls": True, "verify_name_on_connect": True}},
            "auth": {"usrpwd": {"dictionary_file": f"{d}/users.txt"}},     # own user: `beips router --user`
        },
        "access_control": access_control(senders, [f"{KEY_PREFIX}/{channel}/**", f"{CONTROL_PREFIX}/{channel}/**"]),
    }


def node_url(tag: str, *, port: int = DEFAULT_PORT, directory: str = DEFAULT_DIR, channel: str = DEFAULT_CHANNEL,
             mode: str = "lockstep") -> str:
    """The bus URL of bench node `tag` on a machine of the spread bench: a client of the local router,
    authenticated as `tag`, with the launcher's tags/lanes (rt/bench/launcher.py controller_url); the user
    TELEMETRY reads the plant's log stream, as `beips run`'s telemetry node does."""
    base = (f"zenoh:{channel}?connect=tcp/127.0.0.1:{int(port)}&mode=client&auth_user={tag}"
            f"&auth_password_file={directory.rstrip('/')}/{tag}.pw")
    if tag in registry.BY_NODE:
        return controller_url(base, tag, private_bus=True, mode=mode)
    return f"{base}&stream=log" if tag == TELEMETRY_USER else f"{base}&tag={tag}"


def render(cfg: dict, host: str, nodes, *, port: int = DEFAULT_PORT, directory: str = DEFAULT_DIR,
           channel: str = DEFAULT_CHANNEL) -> str:
    """The configuration as JSON5 with a header: the files it needs and the command of each node."""
    d = directory.rstrip("/")
    own = f" --user {host} --password-file {d}/{host}.pw" if cfg["connect"]["endpoints"] else ""
    head = [f"// Zenoh router of machine {host!r} for the spread bench (docs/security.md).",
            f"// Run:  beips router --config router.json5{own}",
            f"// Files in {d}: ca.pem, {host}.pem + {host}.key (CN {host}),{f' {host}.pw,' if own else ''} users.txt"
            f" (user:password of {', '.join(nodes)} and of the machines connecting here), "
            + ", ".join(f"{n}.pw" for n in nodes),
            "// The bench nodes of this machine:"]
    for n in nodes:
        url = node_url(n, port=port, directory=d, channel=channel)
        if n == PLANT_TAG:
            cmd = "beips plant --mode lockstep"
        elif n in registry.BY_NODE:
            cmd = "beips " + " ".join(CtrlConfig.for_spec(registry.BY_NODE[n], mode="lockstep").to_argv())
        elif n == TELEMETRY_USER:
            cmd = "beips telemetry --save telemetry.rrd"
        else:
            cmd = "beips ..."
        head.append(f'//   {cmd} --bus "{url}"')
    return "\n".join(head) + "\n" + json5(cfg) + "\n"


def _key(k: str) -> str:
    return k if re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", k) else json.dumps(k)


def json5(value, indent: str = "", width: int = 110) -> str:
    """`value` as JSON5: unquoted keys, trailing commas; a list of scalars, or an object without nested
    objects, on one line when it fits in `width`."""
    inner = indent + "  "
    if isinstance(value, dict):
        flat = "{ " + ", ".join(f"{_key(k)}: {json5(v, inner)}" for k, v in value.items()) + " }"
        if not value or (not any(isinstance(v, dict) for v in value.values()) and "\n" not in flat
                         and len(indent) + len(flat) <= width):
            return flat if value else "{}"
        return "{\n" + "\n".join(f"{inner}{_key(k)}: {json5(v, inner)}," for k, v in value.items()) + f"\n{indent}}}"
    if isinstance(value, list):
        if all(not isinstance(v, (dict, list)) for v in value):
            return "[" + ", ".join(json.dumps(v) for v in value) + "]"
        return "[\n" + "\n".join(f"{inner}{json5(v, inner)}," for v in value) + f"\n{indent}]"
    return json.dumps(value)
