"""The plant's side of the control plane: a Zenoh queryable on `beips/control/<channel>` that answers
control requests with the handler registered for their `op`.

    server = ControlServer(bus, token=token)             # on the session of a ZenohBus (same endpoints)
    server.register("inject", injector.submit)           # the fault ops (rt/faults), the helm and the live
    server.register("helm", helm_handler, {"set": dict, "clear": bool})   # parameters (rt/nodes/plant)
    server.close()

A request is one JSON object `{"op": NAME, "token": TOKEN, ...}`; the reply is the handler's JSON object.
Every request gets a reply: a payload that is not bounded JSON (more than MAX_REQUEST_BYTES, nested
deeper than MAX_DEPTH - counted before parsing -, not UTF-8), not an object, without the run's token
(when the server has one: rt/control/token.py), naming no known op, with a field its op does not take or
of another type, or that makes its handler raise, is answered `{"ok": false, "error": "..."}` with one
line saying why. Handlers run on Zenoh's callback thread: each checks its request and queues the change
for the plant's next step (never blocks).
"""
from __future__ import annotations

import hmac
import json
import logging
from collections.abc import Callable

from rt.base.check import shown, unknown
from rt.base.files import parse_json
from rt.control.token import TOKEN_FILE

CONTROL_KEY = "beips/control/{channel}"
MAX_REQUEST_BYTES = 64 * 1024
MAX_DEPTH = 8
MAX_STRING = 1024          # characters of a string in a request (names, keys)
_JSON = {dict: "an object", list: "a list", str: "a string", bool: "true or false", int: "an integer",
         float: "a number"}

log = logging.getLogger("rt.control")


def control_key(channel: str) -> str:
    return CONTROL_KEY.format(channel=channel)


class ControlServer:
    def __init__(self, bus=None, handlers: dict[str, Callable[[dict], dict]] | None = None, *,
                 token: str | None = None, private_dir=None):
        """On the session of `bus` (a ZenohBus; None: no queryable, `answer` only - in-process use and
        tests). With `token`, every request must carry it (rt/control/token.py); `private_dir`: the
        temporary directory holding its file, removed at `close`."""
        self.handlers: dict[str, Callable[[dict], dict]] = dict(handlers or {})
        self.fields: dict[str, dict[str, tuple[type, ...]] | None] = {}
        self.token = token
        self.private_dir = private_dir
        self.requests = 0
        self.refused = 0
        self._q = None
        if bus is not None:
            self.key = control_key(bus.channel)
            sess = bus._shared.session      # noqa: SLF001 - same session as the bus
            self._q = sess.declare_queryable(self.key, self._on_query)

    def register(self, op: str, handler: Callable[[dict], dict], fields: dict | None = None) -> None:
        """Answer requests of `op` with `handler(request) -> reply`. `fields` {name: type or types}: the
        fields the op takes besides `op` (None: the handler checks them all itself)."""
        self.handlers[op] = handler
        self.fields[op] = None if fields is None else {k: v if isinstance(v, tuple) else (v,)
                                                       for k, v in fields.items()}

    def answer(self, raw: bytes) -> dict:
        """The reply to one request payload (module docstring); never raises."""
        try:
            cmd = self._request(raw)
            if "error" in cmd:
                return cmd
            op = cmd["op"]
            res = self.handlers[op]({k: v for k, v in cmd.items() if k != "token"})
        except Exception as exc:  # noqa: BLE001 - a bad request must get its answer, never kill the plant
            log.warning("control request raised %s: %s", type(exc).__name__, shown(str(exc), 200))
            return {"ok": False, "error": f"control request: {type(exc).__name__}: {shown(str(exc), 200)}"}
        return res if isinstance(res, dict) else {"ok": False, "error": f"{op}: no reply"}

    def _request(self, raw: bytes) -> dict:
        """The checked request, or {"ok": False, "error": why}."""
        def refuse(text: str) -> dict:
            return {"ok": False, "error": text}
        if len(raw) > MAX_REQUEST_BYTES:
            return refuse(f"control request of {len(raw):,} bytes: at most {MAX_REQUEST_BYTES:,}")
        try:
            cmd = parse_json(raw or b"{}", "control request", max_depth=MAX_DEPTH, max_string=MAX_STRING)
        except ValueError as exc:
            return refuse(str(exc))
        if not isinstance(cmd, dict):
            return refuse(f"control request {shown(cmd)}: give a JSON object {{\"op\": ...}}")
        if self.token is not None and not (isinstance(cmd.get("token"), str) and
                                           hmac.compare_digest(cmd["token"].encode(), self.token.encode())):
            return refuse("control request without this run's token: give the plant's token file "
                          f"(--token-file RECORD_DIR/{TOKEN_FILE}; docs/security.md)")
        op = cmd.get("op")
        if not isinstance(op, str) or op not in self.handlers:
            return refuse(unknown("control op", op, sorted(self.handlers)))
        fields = self.fields.get(op)
        if fields is not None:
            for k, v in cmd.items():
                if k in ("op", "token"):
                    continue
                if k not in fields:
                    return refuse(f"{op}: {unknown('field', k, sorted(fields))}")
                if not isinstance(v, fields[k]) or (isinstance(v, bool) and bool not in fields[k]):
                    want = " or ".join("null" if t is type(None) else _JSON.get(t, t.__name__) for t in fields[k])
                    return refuse(f"{op}: field {k!r} = {shown(v)}: give {want}")
        return cmd

    def _on_query(self, query) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b"{}"
        except Exception:  # noqa: BLE001
            raw = b"{}"
        res = self.answer(raw)
        self.requests += 1
        self.refused += not res.get("ok", False)
        try:
            text = json.dumps(res, default=str)
        except (TypeError, ValueError, RecursionError) as exc:
            text = json.dumps({"ok": False, "error": f"reply not JSON: {type(exc).__name__}"})
        try:
            query.reply(query.key_expr, text.encode())
        except Exception:  # noqa: BLE001 - the requester went away
            pass

    def close(self) -> None:
        if self.private_dir is not None:
            import shutil
            shutil.rmtree(self.private_dir, ignore_errors=True)
            self.private_dir = None
        if self._q is None:
            return
        try:
            self._q.undeclare()
        except Exception:  # noqa: BLE001
            pass
