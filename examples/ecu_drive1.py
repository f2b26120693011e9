#!/usr/bin/env python3
"""An ECU of your own playing DRV1_CTRL in lockstep, from python-can, cantools and the DBC files only (no
beips import) - the controller developer's starting point, described in docs/ecu.md.

    python examples/ecu_drive1.py --dbc dbc --interface zenoh --channel bench --connect tcp/127.0.0.1:7447 \
        --tag DRV1_CTRL
    python examples/ecu_drive1.py --dbc dbc --interface socketcan --channel vcan0

What it does (docs/lockstep.md):
  * announces itself with Drv1Ctrl_Hello (protocol 2, the CRC-32 of beips_hil.dbc) every 0.5 s until the
    plant's Plant_Sync lists it as joined; stops if the plant refuses it;
  * keeps the latest Drv1_Status.Speed and Helm_Cmd.Drv1SpeedRef;
  * on each SimClock: a speed PI with a q-axis-only current reference (Id = 0: below base speed MTPA of
    this motor is close to it), then Drv1_Cmd (alive counter + CRC-8/SAE-J1850) and Drv1Ctrl_Ack;
  * sends its last acknowledge frame again, byte for byte, when a Plant_Sync names it in AckMissing;
  * exits when no frame has come for --idle seconds (default 120: a plant on a loaded machine, or in an
    emulated VM while the other nodes start, can be silent for tens of seconds) - the plant has finished.
"""
import argparse
import math
import sys
import time
import zlib
from pathlib import Path

import can
import cantools

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--dbc", default="dbc", help="directory of klitsa_daq.dbc and beips_hil.dbc")
ap.add_argument("--interface", default="zenoh", help="python-can interface (zenoh, socketcan, pcan, ...)")
ap.add_argument("--channel", default="bench")
ap.add_argument("--idle", type=float, default=120.0, help="exit after this many seconds without a frame")
ap.add_argument("--connect", action="append", default=None, help="zenoh: endpoint to connect to")
ap.add_argument("--tag", default=None,
                help="zenoh: publish under this source tag - DRV1_CTRL on `beips run`'s bus, which takes a "
                     "node's frames only from its tag")
args = ap.parse_args()

db = cantools.database.Database()
for f in ("klitsa_daq.dbc", "beips_hil.dbc"):
    db.add_dbc_file(str(Path(args.dbc) / f))
M = {n: db.get_message_by_name(n) for n in ("SimClock", "Plant_Sync", "Drv1_Status", "Helm_Cmd", "Drv1_Cmd",
                                            "Drv1Ctrl_Ack", "Drv1Ctrl_Hello")}
DBC_HASH = zlib.crc32((Path(args.dbc) / "beips_hil.dbc").read_bytes().replace(b"\r\n", b"\n"))
MY_BIT = 1 << 0            # Plant_Sync masks: bit 0 = DRV1_CTRL (the lowest acknowledge identifier)


def crc8(data: bytes) -> int:          # CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, check 0x4B
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


counters = {}


def frame(name, signals):
    """The frame of `name`; with its alive counter (+1 per frame) and CRC where the DBC has them."""
    msg = M[name]
    sig = dict(signals)
    names = {s.name for s in msg.signals}
    if "Counter" in names:
        counters[name] = (counters.get(name, -1) + 1) % 16
        sig.update(Counter=counters[name], CRC=0)
    data = bytearray(msg.encode(sig))
    if "CRC" in names:
        at = msg.get_signal_by_name("CRC").start // 8
        data[at] = crc8(bytes(b for i, b in enumerate(data) if i != at))
    return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False)


kw = {k: v for k, v in (("connect", args.connect), ("tag", args.tag)) if v}
bus = can.Bus(interface=args.interface, channel=args.channel, **kw)
speed = ref = integ = 0.0
kp, ki = 40.0, 150.0                   # N m/(rad/s), N m/rad: the speed PI of this example
kt = 1.5 * 12 * 0.18                   # N m/A = 1.5 x pole pairs x flux linkage (docs/ecu.md)
joined, last_ack, last_step = False, None, None
start = last = time.monotonic()
next_hello = start
while time.monotonic() - last < (args.idle if last_step is not None else max(args.idle, 300.0)):
    if not joined and last_step is None and time.monotonic() >= next_hello:
        bus.send(frame("Drv1Ctrl_Hello", {"Protocol": 2, "SwMajor": 1, "SwMinor": 0, "DbcHash": DBC_HASH}))
        next_hello = time.monotonic() + 0.5
    m = bus.recv(0.1)
    if m is None or m.is_extended_id:
        continue
    last = time.monotonic()
    fid = m.arbitration_id
    if fid == M["Drv1_Status"].frame_id:
        speed = M["Drv1_Status"].decode(m.data)["Speed"]
    elif fid == M["Helm_Cmd"].frame_id:
        ref = M["Helm_Cmd"].decode(m.data)["Drv1SpeedRef"]
    elif fid == M["Plant_Sync"].frame_id:
        s = M["Plant_Sync"].decode(m.data)
        if s["Refused"] & MY_BIT or s["DbcHash"] != DBC_HASH:    # our Hello once more: the plant names both
            bus.send(frame("Drv1Ctrl_Hello", {"Protocol": 2, "SwMajor": 1, "SwMinor": 0, "DbcHash": DBC_HASH}))
            raise SystemExit(f"the plant refused this ECU (its DBC hash 0x{s['DbcHash']:08X}, ours 0x{DBC_HASH:08X})")
        joined = joined or bool(s["Joined"] & MY_BIT)
        if s["AckMissing"] & MY_BIT and last_ack is not None:
            bus.send(last_ack)                                  # the plant did not get it: the same frame
    elif fid == M["SimClock"].frame_id:
        k = M["SimClock"].decode(m.data)["StepIndex"]
        if k == last_step:
            continue                                            # a repeated step: answered already
        e = (ref - speed) * math.pi / 30.0
        integ = max(-3000.0, min(3000.0, integ + ki * e * 0.01))
        torque = max(-3000.0, min(3000.0, kp * e + integ))
        bus.send(frame("Drv1_Cmd", {"IdRef": 0.0, "IqRef": torque / kt, "Enable": 1, "Mode": 2}))
        last_ack, last_step = frame("Drv1Ctrl_Ack", {"StepIndex": k, "Fault": 0, "Overrun": 0}), k
        bus.send(last_ack)
print(f"ecu_drive1: no frame for {time.monotonic() - last:.0f} s after step {last_step}: the plant has finished",
      file=sys.stderr)
bus.shutdown()
