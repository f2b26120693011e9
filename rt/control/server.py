"""The plant's side of the control plane: a Zenoh queryable on `beips/control/<channel>` that answers
control requests with the handler registered for their `op`.

    server = ControlServer(bus)                          # on the session of a ZenohBus (same endpoints)
    server.register("inject", injector.submit)           # the fault ops (rt/faults), the helm and the live
    server.register("helm", helm_handler)                #   parameters (rt/nodes/plant) register theirs
    server.close()

A request is one JSON object `{"op": NAME, ...}`; the reply is the handler's JSON object. Every request
gets a reply: a payload that is not bounded JSON (more than MAX_REQUEST_BYTES, nested deeper than
MAX_DEPTH, not UTF-8), not an object, names no known op, or makes its handler raise, is answered
`{"ok": false, "error": "..."}` with one line saying why. Handlers run on Zenoh's callback thread: each
checks its request and queues the change for the plant's next step (never blocks).
"""
from __future__ import annotations

import json
import logging
from collections.abc import Callable

from rt.base.check import shown, unknown
from rt.base.files import parse_json

CONTROL_KEY = "beips/control/{channel}"
MAX_REQUEST_BYTES = 64 * 1024
MAX_DEPTH = 8

log = logging.getLogger("rt.control")


def control_key(channel: str) -> str:
    return CONTROL_KEY.format(channel=channel)


class ControlServer:
    def __init__(self, bus, handlers: dict[str, Callable[[dict], dict]] | None = None):
        self.handlers: dict[str, Callable[[dict], dict]] = dict(handlers or {})
        self.key = control_key(bus.channel)
        sess = bus._shared.session      # noqa: SLF001 - same session as the bus
        self._q = sess.declare_queryable(self.key, self._on_query)
        self.requests = 0
        self.refused = 0

    def register(self, op: str, handler: Callable[[dict], dict]) -> None:
        """Answer requests of `op` with `handler(request) -> reply`."""
        self.handlers[op] = handler

    def answer(self, raw: bytes) -> dict:
        """The reply to one request payload (module docstring)."""
        if len(raw) > MAX_REQUEST_BYTES:
            return {"ok": False, "error": f"control request of {len(raw):,} bytes: at most {MAX_REQUEST_BYTES:,}"}
        try:
            cmd = parse_json(raw or b"{}", "control request", max_depth=MAX_DEPTH)
        except ValueError as exc:
            return {"ok": False, "error": str(exc)}
        if not isinstance(cmd, dict):
            return {"ok": False, "error": f"control request {shown(cmd)}: give a JSON object {{\"op\": ...}}"}
        handler = self.handlers.get(cmd.get("op"))
        if handler is None:
            return {"ok": False, "error": unknown("control op", cmd.get("op"), sorted(self.handlers))}
        try:
            res = handler(cmd)
        except Exception as exc:  # noqa: BLE001 - a bad request must get its answer, never kill the plant
            log.warning("control op %s raised %s: %s", shown(cmd.get("op")), type(exc).__name__, exc)
            return {"ok": False, "error": f"{cmd.get('op')}: {type(exc).__name__}: {shown(str(exc), 200)}"}
        return res if isinstance(res, dict) else {"ok": False, "error": f"{cmd.get('op')}: no reply"}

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
        except (TypeError, ValueError) as exc:
            text = json.dumps({"ok": False, "error": f"reply not JSON: {exc}"})
        try:
            query.reply(query.key_expr, text.encode())
        except Exception:  # noqa: BLE001 - the requester went away
            pass

    def close(self) -> None:
        try:
            self._q.undeclare()
        except Exception:  # noqa: BLE001
            pass
