"""A Zenoh router as a Python session (`beips router`; no `zenohd` needed), and the access-control block
that makes a source tag an authenticated identity.

`load_config` reads a zenoh 1.x JSON5 configuration file - bounded: a regular UTF-8 file of at most 1 MiB,
nested at most 32 deep, counted before zenoh's parser sees it - and refuses, with one line naming the
file and the key, what zenoh refuses (unknown keys, bad values, syntax) and what the bench refuses: a
mode other than "router", multicast scouting not switched off, a missing certificate/dictionary file, a
plain (unencrypted) endpoint off loopback, and a listener off loopback without authentication (mutual
TLS or user/password) and default-deny access control. `Router` opens it and reports the sessions that come and go.

`access_control` builds zenoh's `access_control` section (default deny) from who may publish what:
subjects are user names (user/password authentication) on the loopback interface and certificate common
names on TLS links; each may put only on its own keys, everyone listed may receive and declare. How the
bench uses it: docs/security.md.
"""
from __future__ import annotations

import json
import os
import queue
import re
from dataclasses import dataclass, field
from typing import Any

import zenoh

from rt.base.files import read_text
from rt.bus.urls import SECURE_PROTOCOLS, is_loopback   # noqa: E402 - tls/quic may listen/connect off loopback
# config keys naming files that must exist before the router opens
FILE_KEYS = ("transport/link/tls/root_ca_certificate", "transport/link/tls/listen_certificate",
             "transport/link/tls/listen_private_key", "transport/link/tls/connect_certificate",
             "transport/link/tls/connect_private_key", "transport/auth/usrpwd/dictionary_file")
# what every subject of the bench may do besides putting on its own keys
DECLARE_MESSAGES = ("declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
                    "declare_liveliness_subscriber", "liveliness_query")


MAX_BYTES = 1024 * 1024         # a router configuration file
MAX_DEPTH = 32                  # objects/arrays nested in it


class RouterConfigError(ValueError):
    """A router configuration that cannot be used; the message is one line: `FILE: KEY: what`."""


# --------------------------------------------------------------------------------------------------- loading

@dataclass(slots=True)
class RouterConfig:
    path: str
    config: "zenoh.Config"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)


def _clean(text: str) -> str:
    """A zenoh error as one line: without the Rust source locations and the serde wrapper."""
    text = re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", str(text))
    m = re.search(r'msg: "(.*?)", location: Some\(Location \{ line: (\d+), column: (\d+) \}\)', text)
    if m:
        return f"{m.group(1)} (line {m.group(2)}, column {m.group(3)})"
    m = re.search(r"-->\s*(\d+):(\d+).*=\s*(.+)$", text, re.S)
    if m:
        return f"{m.group(3).strip()} (line {m.group(1)}, column {m.group(2)})"
    return " ".join(text.split())


def key_at(text: str, line: int, column: int) -> str:
    """The key path (`a/b/0/c`) of the JSON5 value or key at `line`:`column` (1-based) of `text`: what a
    zenoh parse error points at. A small scanner: strings, comments, brackets, `key:`; '' at top level."""
    lines = text.splitlines(keepends=True)
    offset = sum(len(s) for s in lines[:max(line - 1, 0)]) + max(column - 1, 0)
    stack: list[list] = []          # [kind, key or index]
    i, n, last_key = 0, len(text), None
    while i < n and i < offset:
        c = text[i]
        skipped = _skip(text, i)
        if skipped is not None:
            i, string = skipped
            last_key = string if string is not None else last_key
            continue
        if c.isalnum() or c in "_$":
            j = i
            while j < n and (text[j].isalnum() or text[j] in "_$"):
                j += 1
            last_key, i = text[i:j], j
            continue
        if c == ":" and stack and stack[-1][0] == "{":
            stack[-1][1] = last_key
        elif c in "{[":
            stack.append([c, None if c == "{" else 0])
        elif c in "}]" and stack:
            stack.pop()
        elif c == "," and stack:
            if stack[-1][0] == "[":
                stack[-1][1] += 1
            else:
                stack[-1][1] = None
        i += 1
    path = [str(k) for _, k in stack if k is not None]
    # the error points at a key itself (an unknown field): name it too
    m = re.match(r"[\"']?([A-Za-z0-9_$]+)[\"']?\s*:", text[offset:offset + 200])
    if m and stack and stack[-1][0] == "{" and stack[-1][1] is None:
        path.append(m.group(1))
    return "/".join(path)


def _get(cfg: "zenoh.Config", key: str) -> Any:
    try:
        return json.loads(cfg.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def _endpoints(value: Any) -> list[str]:
    """Endpoints of a `listen`/`connect` section: a list, or lists per mode (the router's)."""
    if isinstance(value, dict):
        value = value.get("router", [])
    return [str(e) for e in (value or [])]


def _check_endpoint(endpoint: str) -> str | None:
    proto = endpoint.partition("/")[0]
    if proto in SECURE_PROTOCOLS or is_loopback(endpoint):
        return None
    return (f"{endpoint} is not loopback: off this machine use {' or '.join(p + '/' for p in SECURE_PROTOCOLS)} "
            f"(encrypted, authenticated); plain {proto}/ only on 127.0.0.1")


def _skip(text: str, i: int) -> tuple[int, str | None] | None:
    """A JSON5 comment or string starting at `i`: the index after it and the string (None for a comment);
    None when neither starts there."""
    n = len(text)
    if text.startswith("//", i):
        j = text.find("\n", i)
        return (n if j < 0 else j), None
    if text.startswith("/*", i):
        j = text.find("*/", i + 2)
        return (n if j < 0 else j + 2), None
    if text[i] in "\"'":
        j = i + 1
        while j < n and text[j] != text[i]:
            j += 2 if text[j] == "\\" else 1
        return j + 1, text[i + 1:j]
    return None


def json5_depth(text: str, limit: int) -> int | None:
    """The line at which the JSON5 `text` nests deeper than `limit` objects or arrays, or None: counted
    before zenoh parses it (its parser recurses - a 50,000-deep file overflows the stack)."""
    depth, i, n = 0, 0, len(text)
    while i < n:
        c = text[i]
        skipped = _skip(text, i)
        if skipped is not None:
            i = skipped[0]
            continue
        if c in "{[":
            depth += 1
            if depth > limit:
                return text.count("\n", 0, i) + 1
        elif c in "}]":
            depth -= 1
        i += 1
    return None


def _read(path: str) -> str:
    """The configuration's text, bounded (a regular UTF-8 file of at most MAX_BYTES, nesting at most
    MAX_DEPTH): RouterConfigError naming the file."""
    text = read_text(path, path, max_bytes=MAX_BYTES, error=RouterConfigError)
    line = json5_depth(text, MAX_DEPTH)
    if line is not None:
        raise RouterConfigError(f"{os.path.basename(path)}: line {line}: nested deeper than {MAX_DEPTH} "
                                "objects or arrays")
    return text


def _check_exposed(cfg: "zenoh.Config", listen: list[str], bad) -> None:
    """A listener off loopback admits only authenticated sessions under default-deny access control."""
    exposed = [ep for ep in listen if not is_loopback(ep)]
    if not exposed:
        return
    mtls = _get(cfg, "transport/link/tls/enable_mtls") is True
    usrpwd = bool(_get(cfg, "transport/auth/usrpwd/dictionary_file"))
    if not (mtls or usrpwd):
        raise bad("listen/endpoints", f"{exposed[0]} is not loopback: it admits anyone unless sessions "
                  "authenticate - set transport/link/tls/enable_mtls: true (mutual TLS) or "
                  "transport/auth/usrpwd/dictionary_file (user/password), or listen on 127.0.0.1")
    if _get(cfg, "access_control/enabled") is not True or _get(cfg, "access_control/default_permission") != "deny":
        raise bad("access_control", f"{exposed[0]} is not loopback: give access control (enabled: true, "
                  "default_permission: \"deny\") so that an admitted session publishes only its own keys "
                  "(`beips router --example-config` writes it)")


def load_config(path: str, user: str | None = None, password_file: str | None = None) -> RouterConfig:
    """Read and check a router configuration (RouterConfigError: one line, file and key); `user` and the
    password in `password_file`: the router's own credentials towards the routers it connects to."""
    name = os.path.basename(path)
    text = _read(path)
    try:
        cfg = zenoh.Config.from_file(path)       # (its errors give line and column; from_json5's do not)
    except zenoh.ZError as exc:
        msg = _clean(exc)
        m = re.search(r"\(line (\d+), column (\d+)\)$", msg)
        key = key_at(text, int(m.group(1)), int(m.group(2))) if m else ""
        raise RouterConfigError(f"{name}: {key + ': ' if key else ''}{msg}") from None

    def bad(key: str, what: str) -> RouterConfigError:
        return RouterConfigError(f"{name}: {key}: {what}")

    if _get(cfg, "mode") != "router":
        raise bad("mode", f"{_get(cfg, 'mode')!r}: `beips router` runs a router; set mode: \"router\"")
    if _get(cfg, "scouting/multicast/enabled") is not False:
        raise bad("scouting/multicast/enabled", "multicast scouting must be off (it announces the bench on "
                  "every network interface); set scouting: { multicast: { enabled: false } }")
    listen, connect = _endpoints(_get(cfg, "listen/endpoints")), _endpoints(_get(cfg, "connect/endpoints"))
    if not listen:
        raise bad("listen/endpoints", "empty: give at least the loopback endpoint the bench nodes connect to, "
                  "e.g. tcp/127.0.0.1:7447")
    for key, eps in (("listen/endpoints", listen), ("connect/endpoints", connect)):
        for ep in eps:
            why = _check_endpoint(ep)
            if why:
                raise bad(key, why)
    _check_exposed(cfg, listen, bad)
    for key in FILE_KEYS:
        v = _get(cfg, key)
        if v is not None and not os.path.isfile(str(v)):
            raise bad(key, f"no such file {v!r}")
    if (user is None) != (password_file is None):
        raise RouterConfigError("give the router's user and its password file together (--user, --password-file)")
    if user is not None:
        password = read_text(password_file, f"{password_file}: the password", max_bytes=4096,
                             error=RouterConfigError).strip()
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
    return RouterConfig(path=path, config=cfg, listen=listen, connect=connect)


# --------------------------------------------------------------------------------------------------- running

class Router:
    """An open router session. `events()` gives one line per link that came or went since the last call
    (zenoh's callbacks only queue them; the caller's thread formats them)."""

    def __init__(self, rc: RouterConfig):
        self._events: "queue.SimpleQueue[tuple]" = queue.SimpleQueue()
        self._kind: dict[str, str] = {}
        try:
            self.session = zenoh.open(rc.config)
        except zenoh.ZError as exc:
            raise RouterConfigError(f"{os.path.basename(rc.path)}: cannot open the router: {_clean(exc)}") from None
        self.zid = str(self.session.zid())
        info = self.session.info
        self._listeners = [
            info.declare_transport_events_listener(
                lambda ev: self._kind.__setitem__(str(ev.transport.zid), _whatami(ev.transport)), history=True),
            info.declare_link_events_listener(
                lambda ev: self._events.put((ev.kind == zenoh.SampleKind.PUT, str(ev.link.zid), ev.link.src,
                                             ev.link.dst, ev.link.auth_identifier)), history=True)]

    def events(self) -> list[str]:
        out = []
        while not self._events.empty():
            up, zid, src, dst, cert = self._events.get()
            kind = self._kind.get(zid) or next((_whatami(t) for t in self.session.info.transports()
                                                if str(t.zid) == zid), "node")
            cert = f", certificate {cert}" if cert else ""
            out.append(f"{'+' if up else '-'} {kind} {zid[:8]} {src} <- {dst}{cert}{'' if up else ' left'}")
        return out

    def close(self) -> None:
        for lst in self._listeners:
            try:
                lst.undeclare()
            except Exception:  # pragma: no cover - closing at exit
                pass
        self.session.close()


def _whatami(transport) -> str:
    return str(transport.whatami).rsplit(".", 1)[-1].lower()


# --------------------------------------------------------------------------------------------------- ACL

def access_control(senders: dict[str, dict[str, Any]], scope: list[str]) -> dict:
    """zenoh 1.x `access_control` (default deny). `senders`: subject id -> {"keys": [key exprs it may put
    on], and one of "user": a user name (user/password, loopback interface) or "cert": a certificate
    common name (TLS)}. Every subject may receive (egress put) and declare/query within `scope` (key
    exprs); only its own "keys" may it publish on (ingress put)."""
    rules = [{"id": "receive", "messages": ["put"], "flows": ["egress"], "permission": "allow",
              "key_exprs": list(scope)},
             {"id": "declare", "messages": list(DECLARE_MESSAGES), "flows": ["ingress", "egress"],
              "permission": "allow", "key_exprs": list(scope)}]
    subjects, policies = [], [{"id": "bench", "rules": ["receive", "declare"], "subjects": list(senders)}]
    for sid, s in senders.items():
        if ("user" in s) == ("cert" in s):
            raise ValueError(f"subject {sid!r}: give a user or a cert, not both")
        subjects.append({"id": sid, **({"usernames": [s["user"]], "interfaces": ["lo"]} if "user" in s
                                       else {"cert_common_names": [s["cert"]], "link_protocols": ["tls"]})})
        rules.append({"id": f"put-{sid}", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": list(s["keys"])})
        policies.append({"id": f"put-{sid}", "rules": [f"put-{sid}"], "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
