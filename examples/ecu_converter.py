#!/usr/bin/env python3
"""An external CONV_CTRL: the DC/DC converter load sharing as an ECU of your own.

Written from the ECU author's guide (docs/ecu.md) and the DBC alone, with python-can and cantools only - no
import of the bench. It plays the node `beips run --external CONV_CTRL` leaves open:

    beips run --external CONV_CTRL --connect-file connect.json &
    python examples/ecu_converter.py --connect-file connect.json

What it does, in the order of docs/ecu.md:

- Join (section 3.1): ConvCtrl_Hello (Protocol 2, DbcHash = CRC-32 of beips_hil.dbc with LF line endings)
  at start and every 0.5 s until Plant_Sync lists CONV_CTRL (bit 2) in Joined or the first SimClock
  arrives. A Plant_Sync with another DbcHash or Protocol: the Hello once more, then exit 3; bit 2 in
  Refused: exit 3.
- Inputs (sections 3.2 and 5): DcBus_Status, Batt_Status, Batt_Limits, Chg_Status, Conv1_Status,
  Conv2_Status, decoded with the DBC; a frame counts when its length is right and every value lies within
  its DBC range. Each is stamped with the SimTime of the SimClock that follows it, and is missing once
  older than three of its own cycle times.
- Clock guard (section 3.3): follow a SimClock only with the last followed StepIndex + 1; the same index
  again is a repeat; any other index only once the plant confirms it (it comes again after a Plant_Sync
  naming CONV_CTRL in AckMissing). The first SimClock heard is followed as it is.
- Each followed SimClock (every one is due: Conv_Cmd's cycle is 10 ms): the load sharing of section 8, or
  the safe command of section 6 when an input is missing; Conv_Cmd, then ConvCtrl_Ack with Fault.
- AckMissing with bit 2 after this step was acknowledged: the same acknowledge frame again, byte for byte.
- Every Conv_Cmd / ConvCtrl_Ack carries a 4-bit alive counter (from 0, +1 per frame) and CRC-8/SAE-J1850.

Real time (`beips run --mode realtime`): --realtime steps on the wall clock every 10 ms instead, and
acknowledges each step with its own step count.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path

import can
import cantools

NODE = "CONV_CTRL"
NODE_BIT = 1 << 2       # Plant_Sync masks: bit n = the controller with the n-th lowest acknowledge id (2)
PROTOCOL = 2
SW_VERSION = (1, 0)

# The load-sharing law (docs/ecu.md section 8; thesis ch. 5.2.2, Table 24)
P_CUT_IN = 270.0        # kW: one converter -> two above this |LoadPower| (90 % of 300 kW)
P_CUT_OUT = 250.0       # kW: two -> one below this (the 20 kW hysteresis)
V_SET = 750.0           # V: the DC bus set-point
FAULT = 3               # ConvN_Status.Mode FAULT
N_CONV = 2

INPUTS = ("DcBus_Status", "Batt_Status", "Batt_Limits", "Chg_Status", "Conv1_Status", "Conv2_Status")
SAFE_CMD = {"VdcRef": V_SET, "IBattChgLim": 0.0, "IBattDisLim": 0.0, "Conv1Enable": 0, "Conv2Enable": 0}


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
    return zlib.crc32(path.read_bytes().replace(b"\r\n", b"\n"))


class E2ESender:
    """Encodes a message with its alive counter (from 0, +1 mod 16 per frame) and CRC in place."""

    def __init__(self, db: cantools.database.Database, name: str):
        self.msg = db.get_message_by_name(name)
        self.crc_byte = self.msg.get_signal_by_name("CRC").start // 8
        self.counter = 0

    def frame(self, signals: dict) -> can.Message:
        data = bytearray(self.msg.encode({**signals, "Counter": self.counter, "CRC": 0}))
        data[self.crc_byte] = crc8_sae_j1850(bytes(b for i, b in enumerate(data) if i != self.crc_byte))
        self.counter = (self.counter + 1) % 16
        return can.Message(arbitration_id=self.msg.frame_id, is_extended_id=False, data=bytes(data))


class LoadSharing:
    """Section 8: the number of converters from |LoadPower|, the lead, the enables, the current limits."""

    def __init__(self):
        self.n = 0          # converters the power calls for: 0 before the first step
        self.lead = 0       # index of the lead converter (converter 1)

    def step(self, x: dict) -> dict:
        p = abs(x["DcBus_Status"]["LoadPower"])
        if self.n == 0:
            self.n = 2 if p > P_CUT_IN else 1
        elif self.n == 1 and p > P_CUT_IN:
            self.n = 2
        elif self.n == 2 and p < P_CUT_OUT:
            self.n = 1
        healthy = [x[f"Conv{j + 1}_Status"]["Mode"] != FAULT for j in range(N_CONV)]
        if not healthy[self.lead]:                  # limp home: the next healthy one leads
            for j in range(1, N_CONV):
                if healthy[(self.lead + j) % N_CONV]:
                    self.lead = (self.lead + j) % N_CONV
                    break
        enable = [0] * N_CONV
        k = self.n
        for j in range(N_CONV):                     # the first n healthy ones from the lead on
            i = (self.lead + j) % N_CONV
            if k and healthy[i]:
                enable[i], k = 1, k - 1
        lim, chg = x["Batt_Limits"], x["Chg_Status"]
        i_chg = max(chg["IOut"], 0.0)
        return {"VdcRef": V_SET,
                "IBattChgLim": max(0.0, max(lim["IChgMax"], 0.0) - i_chg),
                "IBattDisLim": max(lim["IDisMax"], 0.0) + i_chg,
                "Conv1Enable": enable[0], "Conv2Enable": enable[1]}


class Refused(Exception):
    """The plant has another DBC or protocol, or refused this node: stop, exit status 3."""


class ConverterEcu:
    def __init__(self, bus: can.BusABC, db: cantools.database.Database, dbc_file: Path, verbose: bool = False):
        self.bus, self.verbose = bus, verbose
        self.hash = dbc_hash(dbc_file)
        self.cmd = E2ESender(db, "Conv_Cmd")
        self.ack = E2ESender(db, "ConvCtrl_Ack")
        self.hello = db.get_message_by_name("ConvCtrl_Hello")
        self.sync = db.get_message_by_name("Plant_Sync")
        self.clock = db.get_message_by_name("SimClock")
        self.period = self.cmd.msg.cycle_time / 1000.0            # 10 ms, from the DBC
        self.inputs = {db.get_message_by_name(n).frame_id: db.get_message_by_name(n) for n in INPUTS}
        self.latest: dict[str, dict] = {}       # name -> decoded signals of the last frame that counted
        self.stamp: dict[str, float] = {}       # name -> its time (sim time, or own clock in real time)
        self.unstamped: set[str] = set()        # counted since the last SimClock
        self.law = LoadSharing()
        self.last_valid: dict | None = None     # the last valid Conv_Cmd (the safe command once there is one)
        self.joined = False
        self.last_clock: int | None = None      # StepIndex of the last SimClock followed
        self.candidate: int | None = None       # an index off the sequence, waiting for the plant's word
        self.confirmed = False                  # a Plant_Sync named this node in AckMissing since then
        self.last_ack: can.Message | None = None
        self.last_acked: int | None = None
        self.steps = self.faults = 0

    # -- join ---------------------------------------------------------------------------------------
    def send_hello(self) -> None:
        data = self.hello.encode({"Protocol": PROTOCOL, "SwMajor": SW_VERSION[0], "SwMinor": SW_VERSION[1],
                                  "DbcHash": self.hash})
        self.bus.send(can.Message(arbitration_id=self.hello.frame_id, is_extended_id=False, data=data))

    def on_sync(self, data: bytes) -> None:
        s = self.sync.decode(data, decode_choices=False)
        if s["DbcHash"] != self.hash or s["Protocol"] != PROTOCOL:
            self.send_hello()                   # the plant may have missed our first: now it names both
            raise Refused(f"{NODE}: the plant's DbcHash is 0x{s['DbcHash']:08X} (protocol {s['Protocol']}), "
                          f"mine 0x{self.hash:08X} ({PROTOCOL}): give both the same DBC files")
        if s["Refused"] & NODE_BIT:
            raise Refused(f"{NODE}: refused by the plant (its output says why)")
        if s["Joined"] & NODE_BIT and not self.joined:
            self.joined = True
            self.log("joined")
        if s["AckMissing"] & NODE_BIT:
            if self.candidate is not None:
                self.confirmed = True           # the index off the sequence will come again: follow it
            if self.last_ack is not None and self.last_acked == self.last_clock:
                self.bus.send(self.last_ack)    # the plant lost our acknowledge: the same frame again

    # -- inputs -------------------------------------------------------------------------------------
    def on_input(self, msg_def, data: bytes) -> None:
        if len(data) != msg_def.length:
            return
        try:
            values = msg_def.decode(data, decode_choices=False)
        except (cantools.database.DecodeError, ValueError):
            return
        for sig in msg_def.signals:             # a value outside its DBC range: the frame does not count
            v = values[sig.name]
            if (sig.minimum is not None and v < sig.minimum) or (sig.maximum is not None and v > sig.maximum):
                return
        self.latest[msg_def.name] = values
        self.unstamped.add(msg_def.name)

    def stamp_inputs(self, t: float) -> None:
        for name in self.unstamped:
            self.stamp[name] = t
        self.unstamped.clear()

    def fresh_inputs(self, t: float) -> dict | None:
        """Every input, or None when one is missing (never counted, or older than three of its cycles)."""
        for m in self.inputs.values():
            if m.name not in self.latest or t - self.stamp[m.name] > 3 * m.cycle_time / 1000.0 + 1e-6:
                return None
        return self.latest

    # -- one step -----------------------------------------------------------------------------------
    def on_clock(self, data: bytes) -> None:
        c = self.clock.decode(data, decode_choices=False)
        k, t = c["StepIndex"], round(c["SimTime"], 4)
        if self.last_clock is not None and k != self.last_clock + 1:
            if k == self.last_clock:
                return                          # a repeat: this step is done
            if not (k == self.candidate and self.confirmed):
                self.candidate, self.confirmed = k, False
                return                          # a gap: not stepped
        self.candidate, self.confirmed = None, False
        self.last_clock = k
        self.stamp_inputs(t)                    # frames received before this SimClock belong to its step
        if round(t * 10000) % round(self.period * 10000):
            return                              # not due (never for a 10 ms node)
        self.bus.send(self.command(t))          # the command first, ...
        self.last_ack = self.ack.frame({"StepIndex": k, "Fault": int(self.fault), "Overrun": 0})
        self.last_acked = k
        self.bus.send(self.last_ack)            # ... then the acknowledge of this step

    def command(self, t: float) -> can.Message:
        """The Conv_Cmd of a step at time t: the law's, or the safe command (then `fault`)."""
        x = self.fresh_inputs(t)
        self.fault = x is None
        if x is None:
            cmd = self.last_valid if self.last_valid is not None else SAFE_CMD
        else:
            cmd = self.last_valid = self.law.step(x)
        self.steps += 1
        self.faults += self.fault
        if self.verbose and self.steps % 1000 == 0:
            self.log(f"t={t:8.1f} s: {cmd}, fault {int(self.fault)}")
        return self.cmd.frame(cmd)

    # -- main loops ---------------------------------------------------------------------------------
    def run_lockstep(self, idle_timeout: float) -> int:
        next_hello = 0.0
        last_clock = time.monotonic()
        while True:
            now = time.monotonic()
            if not self.joined and self.last_clock is None and now >= next_hello:
                self.send_hello()
                next_hello = now + 0.5
            msg = self.bus.recv(timeout=0.1)
            if msg is None:
                if self.last_clock is not None and time.monotonic() - last_clock > idle_timeout:
                    self.log(f"no SimClock for {idle_timeout:.0f} s: the plant has gone")
                    return 0
                continue
            if msg.is_extended_id:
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
        """No SimClock: step on our own clock every 10 ms (the plant times a command out after 30 ms)."""
        next_hello = 0.0
        t0 = last_rx = time.monotonic()
        k = 0
        while True:
            if not self.joined and time.monotonic() >= next_hello:
                self.send_hello()
                next_hello = time.monotonic() + 0.5
            deadline = t0 + (k + 1) * self.period
            while (remaining := deadline - time.monotonic()) > 0:
                msg = self.bus.recv(timeout=remaining)
                if msg is None or msg.is_extended_id:
                    continue
                last_rx = time.monotonic()
                if msg.arbitration_id == self.sync.frame_id:
                    self.on_sync(bytes(msg.data))
                elif msg.arbitration_id in self.inputs:
                    self.on_input(self.inputs[msg.arbitration_id], bytes(msg.data))
                    self.stamp_inputs(time.monotonic() - t0)
            if time.monotonic() - last_rx > idle_timeout:
                self.log(f"no frame for {idle_timeout:.0f} s: the plant has gone")
                return 0
            k += 1
            self.bus.send(self.command(time.monotonic() - t0))
            self.bus.send(self.ack.frame({"StepIndex": k, "Fault": int(self.fault), "Overrun": 0}))

    def log(self, text: str) -> None:
        print(f"{NODE}: {text}", flush=True)


def bus_arguments(a) -> dict:
    """python-can arguments: from the bench's --connect-file, or from the options."""
    if a.connect_file:
        return dict(json.loads(Path(a.connect_file).read_text())["nodes"][NODE]["can_bus"])
    kwargs = {"interface": a.interface, "channel": a.channel}
    if a.interface == "zenoh":
        kwargs.update(tag=a.tag, accept_from=["PLANT"], **({"connect": a.connect} if a.connect else {}))
    return kwargs


def main(argv: list[str] | None = None) -> int:
    here = Path(__file__).resolve().parent
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dbc", type=Path, default=here.parent / "dbc", help="folder with beips_hil.dbc")
    p.add_argument("--connect-file", default=None, help="the JSON of `beips run --connect-file` (overrides the "
                                                        "bus options)")
    p.add_argument("--interface", default="zenoh", help="python-can interface (default zenoh)")
    p.add_argument("--channel", default="bench", help="bus channel (default bench)")
    p.add_argument("--connect", action="append", default=[], help="Zenoh endpoint, e.g. tcp/127.0.0.1:PORT")
    p.add_argument("--tag", default=NODE, help="Zenoh source tag: the node's DBC name (default CONV_CTRL)")
    p.add_argument("--realtime", action="store_true", help="step on the wall clock (beips run --mode realtime)")
    p.add_argument("--idle-timeout", type=float, default=120.0,
                   help="exit after this many seconds without a SimClock (real time: without any frame)")
    p.add_argument("--verbose", action="store_true", help="print every 1000th command")
    a = p.parse_args(argv)
    dbc_file = a.dbc / "beips_hil.dbc"
    if not dbc_file.is_file():
        print(f"ecu_converter: no {dbc_file}", file=sys.stderr)
        return 2
    db = cantools.database.load_file(dbc_file)
    bus = can.Bus(**bus_arguments(a))
    ecu = ConverterEcu(bus, db, dbc_file, a.verbose)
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
