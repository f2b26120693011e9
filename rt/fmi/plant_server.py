"""The plant process behind the native plant FMU (`beips fmu serve`, started by the FMU's C code: tool
coupling): rt.fmi.plant_core.PlantCore on a pipe - requests on stdin, answers on stdout, binary,
little-endian. The variables are rt/fmi/plant_model.py's table, by position.

    hello (server -> FMU, once):  b"BKP1", u32 n_in, u32 n_out, f64 plant step, u32 status, u32 n, n bytes of text
    step  (FMU -> server):        b"S", f64 h, u8 flags (1: want Tx frames, 2: built-in controllers), n_in x f64 inputs, n_in x u8 set-by-the-host,
                                  u32 n, n bytes of FMI-LS-BUS operations for the plant (Rx_Data)
    answer (server -> FMU):       u32 status, u32 n, n bytes of text, f64 plant time, n_out x f64 outputs,
                                  u32 n, n bytes of FMI-LS-BUS operations from the plant (Tx_Data)
    quit  (FMU -> server):        b"Q"  (the server closes the plant and exits 0)

Status 0 is OK (the text, if any, a warning), 1 an error (the text says why, one line). With the
built-in controllers (the FMU's parameter builtin_controllers) the plant process steps the bench's own
four controller adapters at their DBC periods, fed from the plant's outputs, as `beips sim` and the
lockstep bench do; a command signal the host has set overrides the controller's, and a controller
whose command frames come in over the bus terminal is left to that sender. The host's steps
need not be multiples of the plant step: the plant takes the whole plant steps that fit in the time the
host has reached (the FMU declares fixedInternalStepSize = the plant step). Nothing but the protocol is
written on stdout: diagnostics go to stderr.
"""
from __future__ import annotations

import os
import struct
import sys
from pathlib import Path

MAGIC = b"BKP1"
OK, ERROR = 0, 1


def _read(f, n: int) -> bytes:
    b = f.read(n)
    if len(b) != n:
        raise EOFError
    return b


def _config(path: str) -> dict:
    from rt.base.files import load_json
    cfg = load_json(path, "plant FMU config")
    base = Path(path).parent
    for k in ("params", "profile"):
        v = cfg.get(k)
        if v and not Path(v).is_absolute() and (base / v).exists():
            cfg[k] = str(base / v)
    return cfg


class Server:
    def __init__(self, cfg: dict):
        from rt.fmi.plant_core import PlantCore
        from rt.fmi.plant_model import table_hash, variables
        table = variables()
        if cfg.get("table") and cfg["table"] != table_hash(table):
            raise RuntimeError("this FMU was exported from another DBC than the installed beips-hil's: "
                               "export it again (beips fmu export)")
        self.core = PlantCore(profile=cfg.get("profile", "LP1"), soc0=float(cfg.get("soc0", 1.0)),
                              params=cfg.get("params"), collect_tx=True)
        self.inputs = [v.name for v in table if v.causality == "input"]
        self.outputs = [v.name for v in table if v.causality == "output"]
        missing = [n for n in self.inputs if n.split(".")[1] not in self.core.commands.get(n.split(".")[0], {})]
        missing += [n for n in self.outputs if n not in self.core.outputs]
        if missing:
            raise RuntimeError(f"the plant has no variable(s) {', '.join(missing[:3])} of this FMU: export it again")
        self.t_host = 0.0
        self.dt = self.core.dt
        self.ignored_ops = 0
        self.adapters = None
        self.k = 0
        self.bus_ids: set[int] = set()         # frame ids that came over the bus terminal

    def _controllers(self, given_names: set) -> None:
        """One plant step's due controllers: their commands from the plant's outputs (rt.contract)."""
        from rt.contract.adapters import choice_value
        from rt.timing import lockstep
        if self.adapters is None:
            from rt.contract import registry
            self.adapters = [s.make_adapter() for s in registry.builtin()]
        core, db = self.core, self.core.node.codec.db
        latest: dict[str, dict[str, float]] = {}
        for name, v in core.outputs.items():
            msg, _, sig = name.partition(".")
            latest.setdefault(msg, {})[sig] = v
        for a in self.adapters:
            period = lockstep.controller_period_ms(a.node)
            if not lockstep.due(self.k, self.dt * 1000.0, period) or any(
                    db.get_message_by_name(m).frame_id in self.bus_ids for m in a.commands):
                continue                       # not due, or a controller on the bus terminal plays it
            for msg, sigs in a.compute(period / 1000.0, latest).items():
                for sig, v in sigs.items():
                    if f"{msg}.{sig}" not in given_names:
                        core.set(f"{msg}.{sig}", choice_value(db, msg, sig, v) if isinstance(v, str) else v)

    def step(self, h: float, want_tx: bool, values, given, rx: bytes, builtin: bool = False) -> tuple[str, bytes]:
        """One host step: the inputs set, the received frames handed over, the whole plant steps taken."""
        import can

        from rt.fmi import lsbus
        core = self.core
        for name, v, g in zip(self.inputs, values, given):
            if g:
                core.set(name, v)
        warn = ""
        if rx:
            try:
                ops = lsbus.parse(rx)
            except lsbus.FormatError as exc:
                ops, warn = exc.ops, f"Rx_Data: {exc} (the rest of this Rx_Data dropped)"
            frames = [can.Message(arbitration_id=o.id, data=o.data, is_extended_id=o.ide, check=False)
                      for o in ops if o.code == lsbus.OP_CAN_TRANSMIT]
            self.ignored_ops += len(ops) - len(frames)
            self.bus_ids.update(f.arbitration_id for f in frames)
            core.receive(frames)
        self.t_host += h
        n = int((self.t_host - core.t) / self.dt + 1e-6)
        if builtin:
            names = {nm for nm, g in zip(self.inputs, given) if g}
            for _ in range(n):
                self._controllers(names)
                core.advance(self.dt)
                self.k += 1
        elif n > 0:
            core.advance(n * self.dt)
            self.k += n
        sent = core.take_tx()                # kept from the start (the burst of step 0 too), given when wanted
        tx = b"".join(lsbus.transmit(m.arbitration_id, bytes(m.data), ide=m.is_extended_id) for m in sent) if want_tx else b""
        return warn, tx


def _answer(out, status: int, text: str, t: float, values, tx: bytes) -> None:
    msg = text.encode("utf-8", "replace")[:2000]
    out.write(struct.pack("<II", status, len(msg)) + msg + struct.pack(f"<d{len(values)}d", t, *values)
              + struct.pack("<I", len(tx)) + tx)
    out.flush()


def serve(config: str) -> int:
    """Serve the FMU on stdin/stdout until it says quit or closes the pipe."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)                       # a stray print must not corrupt the protocol
    sys.stdout = sys.stderr
    inp = sys.stdin.buffer
    try:
        srv = Server(_config(config))
    except Exception as exc:            # noqa: BLE001 - the FMU logs the reason and fails its instantiation
        msg = (str(exc).splitlines() or [type(exc).__name__])[0].encode()[:2000]
        out.write(MAGIC + struct.pack("<IIdII", 0, 0, 0.0, ERROR, len(msg)) + msg)
        out.flush()
        return 1
    n_in, n_out = len(srv.inputs), len(srv.outputs)
    out.write(MAGIC + struct.pack("<IIdII", n_in, n_out, srv.dt, OK, 0))
    out.flush()
    vals_fmt, given_fmt = struct.Struct(f"<{n_in}d"), struct.Struct(f"<{n_in}B")
    try:
        while True:
            try:
                op = _read(inp, 1)
            except EOFError:
                return 0
            if op == b"Q":
                return 0
            if op != b"S":
                _answer(out, ERROR, f"protocol: unknown request {op!r}", srv.core.t, [0.0] * n_out, b"")
                return 1
            h, want = struct.unpack("<dB", _read(inp, 9))
            values = vals_fmt.unpack(_read(inp, vals_fmt.size))
            given = given_fmt.unpack(_read(inp, given_fmt.size))
            rx = _read(inp, struct.unpack("<I", _read(inp, 4))[0])
            try:
                warn, tx = srv.step(h, bool(want & 1), values, given, rx, builtin=bool(want & 2))
                status, text = OK, warn
            except Exception as exc:    # noqa: BLE001 - one line to the FMU's log, the host decides
                status, text, tx = ERROR, f"{type(exc).__name__}: {exc}".splitlines()[0], b""
            core = srv.core
            _answer(out, status, text, core.t, [core.outputs[n] for n in srv.outputs], tx)
    except (EOFError, BrokenPipeError):
        return 0
    finally:
        srv.core.close()
