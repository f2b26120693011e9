#!/usr/bin/env python3
"""An external CHG_CTRL: the shore-charger CC/CV controller as an ECU of your own.

Written from the ECU author's guide (docs/ecu.md, docs/lockstep.md) and the DBC alone, with python-can
and cantools only - no import of the bench. It plays the node `beips run --external CHG_CTRL` leaves
open:

    beips run --external CHG_CTRL --soc0 0.8 &        # prints the endpoint
    python examples/ecu_charger.py --channel bench --connect tcp/127.0.0.1:PORT --tag CHG_CTRL

What it does, in the order of docs/ecu.md section 3:

1. Join: ChgCtrl_Hello (Protocol 2, DbcHash = CRC-32 of beips_hil.dbc with LF line endings) at start and
   every 0.5 s until Plant_Sync lists CHG_CTRL (bit 3) in Joined or the first SimClock arrives. Bit 3 in
   Refused: exit 3; a Plant_Sync with another DbcHash/Protocol: the Hello once more (the plant then names
   both hashes), exit 3.
2. Keep the latest inputs: DcBus_Status, Batt_Status, Helm_ShoreCmd, Batt_Limits, Chg_Status, decoded
   with the DBC; each stamped with the sim time of the SimClock it came before.
3. On each SimClock whose SimTime is a multiple of Chg_Cmd's cycle time (100 ms): step the CC/CV state
   machine, send Chg_Cmd, then ChgCtrl_Ack(StepIndex, Fault, Overrun = 0). Not due: nothing. The same
   StepIndex again: a repeat, not stepped.
4. Plant_Sync with bit 3 in AckMissing after this step was acknowledged: the same acknowledge frame again,
   byte for byte (same counter and CRC).
5. Every Chg_Cmd / ChgCtrl_Ack carries a 4-bit alive counter and CRC-8/SAE-J1850.

Safe command (before the inputs arrive, or when one is older than three of its cycle times):
ContactorReq = OPEN, IRef = 0, Mode = OFF, with Fault = 1 in the acknowledge.

The charge (thesis ch. 5.2.4, docs/ecu.md section 10): on a shore
connection request with ChargeModeReq RAPID or FULL and the shore connected, close the contactor and
charge at constant current (5C = 5000 A, the charger's rating, never above Batt_Limits.IChgMax) with the
output voltage limited to the 630 V cut-off. RAPID: at the cut-off the charge is complete, contactor
open. FULL: at the cut-off switch to CV (the charger holds VLim), complete when the current falls below
0.5 A. A withdrawn request opens the contactor and re-arms the state machine.

Real time (`beips run --mode realtime`): no SimClock; use --realtime to step on the wall clock at
100 ms instead.
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path

import can
import cantools

NODE = "CHG_CTRL"
NODE_BIT = 1 << 3  # bit n = the controller with the n-th lowest acknowledge identifier (CHG_CTRL: 3)
PROTOCOL = 2
SW_VERSION = (1, 0)

# The charge law's constants (thesis ch. 5.2.4 / Table 29, as quoted in docs/validation.md and the DBC).
I_CC = 5000.0  # A: 5C of the 1000 Ah pack, the charger's rating (Chg_Cmd comment, Table 29)
V_CUTOFF = 630.0  # V: top of the 480..630 V pack window (Table 19)
I_CV_END = 0.5  # A: a full charge ends when the CV current falls below this (ch. 5.2.4)
V_MARGIN = 0.5  # V: "reached the cut-off" once the output voltage is this close to it

INPUTS = ("DcBus_Status", "Batt_Status", "Helm_ShoreCmd", "Batt_Limits", "Chg_Status")

# Chg_Cmd / Chg_Status Mode values (VAL_ 35 Mode)
OFF, CC, CV, COMPLETE, FAULT = 0, 1, 2, 3, 4
RAPID, FULL = 1, 2  # Helm_ShoreCmd.ChargeModeReq


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, not reflected, final XOR 0xFF (check("123456789") = 0x4B)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


assert crc8_sae_j1850(b"123456789") == 0x4B


def dbc_hash(path: Path) -> int:
    """CRC-32 of the DBC file's bytes with line endings normalised to LF (Hello.DbcHash)."""
    return zlib.crc32(path.read_bytes().replace(b"\r\n", b"\n").replace(b"\r", b"\n"))


class E2ESender:
    """Encodes a message with its alive counter (from 0, +1 mod 16 per frame) and CRC in place."""

    def __init__(self, db: cantools.database.Database, name: str):
        self.msg = db.get_message_by_name(name)
        self.crc_byte = self.msg.get_signal_by_name("CRC").start // 8  # always 8 bits, byte aligned
        self.counter = 0

    def frame(self, signals: dict) -> can.Message:
        data = bytearray(self.msg.encode({**signals, "Counter": self.counter, "CRC": 0}))
        data[self.crc_byte] = crc8_sae_j1850(bytes(b for i, b in enumerate(data) if i != self.crc_byte))
        self.counter = (self.counter + 1) % 16
        return can.Message(arbitration_id=self.msg.frame_id, is_extended_id=False, data=bytes(data))


def e2e_ok(msg_def, data: bytes, last_counter: int | None) -> bool:
    """A received Counter/CRC message is used only with a right CRC and a new counter."""
    crc_byte = msg_def.get_signal_by_name("CRC").start // 8
    if len(data) != msg_def.length:
        return False
    if crc8_sae_j1850(bytes(b for i, b in enumerate(data) if i != crc_byte)) != data[crc_byte]:
        return False
    counter = msg_def.decode(data, decode_choices=False)["Counter"]
    return counter != last_counter


class ChargeController:
    """The CC/CV state machine: pure, stepped every 100 ms with the latest inputs."""

    def __init__(self):
        self.mode = OFF
        self.complete = False

    def step(self, x: dict) -> dict:
        shore, batt, lim, chg = x["Helm_ShoreCmd"], x["Batt_Status"], x["Batt_Limits"], x["Chg_Status"]
        request = shore["ShoreConnReq"] == 1 and shore["ChargeModeReq"] in (RAPID, FULL)
        if not request or not chg["ShoreConnected"] or chg["Fault"]:
            # no request, no shore or a charger fault: open, and start again on the next request
            self.mode = FAULT if (request and chg["Fault"]) else OFF
            self.complete = False
            return self._cmd(contactor=0, i_ref=0.0)
        v_lim = min(V_CUTOFF, lim["VMax"]) if lim["VMax"] > 0 else V_CUTOFF
        v_now = max(batt["Vbatt"], chg["VOut"])
        if self.mode in (OFF, FAULT):
            self.mode = CC
        if self.mode == CC and v_now >= v_lim - V_MARGIN:
            if shore["ChargeModeReq"] == RAPID:
                self.mode, self.complete = COMPLETE, True
            else:
                self.mode = CV
        elif self.mode == CV and chg["ContactorClosed"] and chg["IOut"] < I_CV_END:
            self.mode, self.complete = COMPLETE, True
        if self.mode == COMPLETE:
            return self._cmd(contactor=0, i_ref=0.0, v_lim=v_lim)
        i_ref = max(0.0, min(I_CC, lim["IChgMax"]))
        return self._cmd(contactor=1, i_ref=i_ref, v_lim=v_lim)

    def _cmd(self, contactor: int, i_ref: float, v_lim: float = V_CUTOFF) -> dict:
        return {"IRef": i_ref, "VLim": v_lim, "ContactorReq": contactor,
                "ChargeComplete": int(self.complete), "Mode": self.mode}


class Refused(Exception):
    """The plant refused this node (another DBC or protocol): stop, exit status 3."""


SAFE_CMD = {"IRef": 0.0, "VLim": V_CUTOFF, "ContactorReq": 0, "ChargeComplete": 0, "Mode": OFF}


class ChargerEcu:
    def __init__(self, bus: can.BusABC, db: cantools.database.Database, dbc_file: Path, verbose: bool):
        self.bus, self.db, self.verbose = bus, db, verbose
        self.hash = dbc_hash(dbc_file)
        self.cmd = E2ESender(db, "Chg_Cmd")
        self.ack = E2ESender(db, "ChgCtrl_Ack")
        self.hello = db.get_message_by_name("ChgCtrl_Hello")
        self.sync = db.get_message_by_name("Plant_Sync")
        self.clock = db.get_message_by_name("SimClock")
        self.period = self.cmd.msg.cycle_time / 1000.0  # 100 ms, from the DBC
        self.inputs = {db.get_message_by_name(n).frame_id: db.get_message_by_name(n) for n in INPUTS}
        self.latest: dict[str, dict] = {}   # name -> decoded signals
        self.stamp: dict[str, float] = {}   # name -> sim time of the SimClock it came before
        self.unstamped: set[str] = set()    # received since the last SimClock
        self.in_counter: dict[str, int] = {}
        self.ctrl = ChargeController()
        self.joined = False
        self.clock_seen = False
        self.last_step: int | None = None   # StepIndex of the last acknowledge
        self.last_ack: can.Message | None = None   # sent again as it is when the plant missed it
        self.steps = self.faults = 0
        self.last_mode: int | None = None

    # -- join ---------------------------------------------------------------------------------------
    def send_hello(self) -> None:
        data = self.hello.encode({"Protocol": PROTOCOL, "SwMajor": SW_VERSION[0], "SwMinor": SW_VERSION[1],
                                  "DbcHash": self.hash})
        self.bus.send(can.Message(arbitration_id=self.hello.frame_id, is_extended_id=False, data=data))

    def on_sync(self, data: bytes) -> None:
        s = self.sync.decode(data, decode_choices=False)
        if s["Refused"] & NODE_BIT or s["DbcHash"] != self.hash or s["Protocol"] != PROTOCOL:
            if not s["Refused"] & NODE_BIT:
                self.send_hello()  # the plant may have missed our first Hello: now it names both hashes
            raise Refused(f"{NODE}: refused by the plant (its DbcHash 0x{s['DbcHash']:08X}, protocol "
                     f"{s['Protocol']}; mine 0x{self.hash:08X}, {PROTOCOL}): give both the same DBC files")
        if s["Joined"] & NODE_BIT and not self.joined:
            self.joined = True
            self.log("joined")
        if s["AckMissing"] & NODE_BIT and self.last_ack is not None:
            self.bus.send(self.last_ack)  # the plant lost our acknowledge: the same frame, byte for byte

    # -- inputs -------------------------------------------------------------------------------------
    def on_input(self, msg_def, data: bytes) -> None:
        name = msg_def.name
        try:
            if "CRC" in msg_def.signal_tree:  # Helm_ShoreCmd carries counter and CRC
                if not e2e_ok(msg_def, data, self.in_counter.get(name)):
                    return
            values = msg_def.decode(data, decode_choices=False)
        except (cantools.database.DecodeError, ValueError):
            return
        if "Counter" in values:
            self.in_counter[name] = values["Counter"]
        self.latest[name] = values
        self.unstamped.add(name)

    def fresh_inputs(self, t: float) -> dict | None:
        """All inputs, or None when one is missing or older than three of its cycle times."""
        for m in self.inputs.values():
            if m.name not in self.latest or t - self.stamp[m.name] > 3 * m.cycle_time / 1000.0 + 1e-6:
                return None
        return self.latest

    # -- one step -----------------------------------------------------------------------------------
    def on_clock(self, data: bytes) -> None:
        c = self.clock.decode(data, decode_choices=False)
        k, t = c["StepIndex"], c["SimTime"]
        for name in self.unstamped:  # frames received before this SimClock belong to its step
            self.stamp[name] = t
        self.unstamped.clear()
        self.clock_seen = True
        if k == self.last_step:
            return  # a repeat of a step we acknowledged: do not step again
        ticks = round(t * 10000)  # SimTime has 0.1 ms resolution: compare in integer ticks
        if ticks % round(self.period * 10000):
            return  # not due: send nothing
        self.step(k, t)

    def step(self, k: int, t: float) -> None:
        x = self.fresh_inputs(t)
        if x is None:
            cmd, fault = SAFE_CMD, 1
            self.ctrl = ChargeController()  # start again once the inputs are back
        else:
            cmd, fault = self.ctrl.step(x), 0
        self.bus.send(self.cmd.frame(cmd))  # the command first, ...
        self.last_step = k
        self.last_ack = self.ack.frame({"StepIndex": k, "Fault": fault, "Overrun": 0})
        self.bus.send(self.last_ack)        # ... then the acknowledge of this step
        self.steps += 1
        self.faults += fault
        if self.verbose and (self.steps % 100 == 0 or cmd["Mode"] != self.last_mode):
            self.log(f"t={t:8.1f} s step {k}: mode {cmd['Mode']} IRef {cmd['IRef']:.0f} A "
                     f"contactor {cmd['ContactorReq']} fault {fault}")
        self.last_mode = cmd["Mode"]

    # -- main loops ---------------------------------------------------------------------------------
    def run_lockstep(self, idle_timeout: float) -> int:
        next_hello = 0.0
        last_clock = time.monotonic()
        while True:
            now = time.monotonic()
            if not self.joined and not self.clock_seen and now >= next_hello:
                self.send_hello()
                next_hello = now + 0.5
            msg = self.bus.recv(timeout=0.1)
            if msg is None:
                if self.clock_seen and time.monotonic() - last_clock > idle_timeout:
                    self.log(f"no SimClock for {idle_timeout:.0f} s: the plant has gone")
                    return 0
                continue
            fid = msg.arbitration_id
            if fid == self.clock.frame_id:
                last_clock = time.monotonic()
                self.on_clock(bytes(msg.data))
            elif fid == self.sync.frame_id:
                self.on_sync(bytes(msg.data))
            elif fid in self.inputs:
                self.on_input(self.inputs[fid], bytes(msg.data))

    def run_realtime(self, idle_timeout: float) -> int:
        """No SimClock: step on our own clock every 100 ms (the plant times out after 300 ms)."""
        next_hello = 0.0
        t0 = last_rx = time.monotonic()
        k = 0
        while True:
            now = time.monotonic()
            if not self.joined and now >= next_hello:
                self.send_hello()
                next_hello = now + 0.5
            deadline = t0 + (k + 1) * self.period
            while (remaining := deadline - time.monotonic()) > 0:
                msg = self.bus.recv(timeout=remaining)
                if msg is None:
                    continue
                last_rx = time.monotonic()
                if msg.arbitration_id == self.sync.frame_id:
                    self.on_sync(bytes(msg.data))
                elif msg.arbitration_id in self.inputs:
                    self.on_input(self.inputs[msg.arbitration_id], bytes(msg.data))
            if time.monotonic() - last_rx > idle_timeout:
                self.log(f"no frame for {idle_timeout:.0f} s: the plant has gone")
                return 0
            k += 1
            t = k * self.period
            for name in self.unstamped:
                self.stamp[name] = t
            self.unstamped.clear()
            x = self.fresh_inputs(t)
            cmd = SAFE_CMD if x is None else self.ctrl.step(x)
            self.bus.send(self.cmd.frame(cmd))

    def log(self, text: str) -> None:
        print(f"{NODE}: {text}", flush=True)


def main(argv: list[str] | None = None) -> int:
    here = Path(__file__).resolve().parent
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dbc", type=Path, default=here.parent / "dbc", help="folder with beips_hil.dbc")
    p.add_argument("--interface", default="zenoh", help="python-can interface (default zenoh)")
    p.add_argument("--channel", default="bench", help="bus channel (default bench)")
    p.add_argument("--connect", action="append", default=[], help="Zenoh endpoint, e.g. tcp/127.0.0.1:PORT")
    p.add_argument("--tag", default=NODE, help="Zenoh source tag: the node's DBC name (default CHG_CTRL)")
    p.add_argument("--lane", action="store_true",
                   help="zenoh, lockstep: read the plant's 100 ms lane instead of every frame")
    p.add_argument("--realtime", action="store_true", help="step on the wall clock (beips run --mode realtime)")
    p.add_argument("--idle-timeout", type=float, default=120.0, help="exit after this many seconds without a SimClock (real time: without any frame)")
    p.add_argument("--verbose", action="store_true", help="print the mode changes and every 100th step")
    a = p.parse_args(argv)
    dbc_file = a.dbc / "beips_hil.dbc"
    if not dbc_file.is_file():
        print(f"ecu_charger: no {dbc_file}", file=sys.stderr)
        return 2
    db = cantools.database.load_file(dbc_file)
    kwargs = {"interface": a.interface, "channel": a.channel}
    if a.interface == "zenoh":
        kwargs.update(tag=a.tag, **({"connect": a.connect} if a.connect else {}))
        if a.lane and not a.realtime:
            kwargs["lane"] = db.get_message_by_name("Chg_Cmd").cycle_time  # the plant's 100 ms lane
    bus = can.Bus(**kwargs)
    ecu = ChargerEcu(bus, db, dbc_file, a.verbose)
    ecu.log(f"on {a.interface}:{a.channel}, DbcHash 0x{ecu.hash:08X}")
    try:
        return ecu.run_realtime(a.idle_timeout) if a.realtime else ecu.run_lockstep(a.idle_timeout)
    except KeyboardInterrupt:
        return 0
    except Refused as e:
        print(e, file=sys.stderr)
        return 3
    finally:
        ecu.log(f"{ecu.steps} steps, {ecu.faults} with Fault = 1")
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
