"""An external ECU playing DRV1_CTRL, built only from python-can, cantools and the DBC files (no project
imports): what a controller developer would write against the bench. Lockstep: on each SimClock it reads
the latest Drv1_Status / Helm_Cmd, runs a speed PI with a q-axis-only current reference, and sends
Drv1_Cmd (alive counter + CRC-8/SAE-J1850 as documented in beips_hil.dbc) and then Drv1Ctrl_Ack.

usage: external_drv1.py DBC_DIR ZENOH_CONNECT_ENDPOINT CHANNEL
"""
import math
import sys
import time

import can
import cantools

dbc_dir, endpoint, channel = sys.argv[1], sys.argv[2], sys.argv[3]
db = cantools.database.Database()
for f in ("klitsa_daq.dbc", "beips_hil.dbc"):
    db.add_dbc_file(f"{dbc_dir}/{f}")
clock, status, helm = (db.get_message_by_name(n) for n in ("SimClock", "Drv1_Status", "Helm_Cmd"))
cmd, ack = db.get_message_by_name("Drv1_Cmd"), db.get_message_by_name("Drv1Ctrl_Ack")


def crc8(data: bytes) -> int:          # CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def frame(msg, signals, counter):
    signals = dict(signals, Counter=counter, CRC=0)
    data = bytearray(msg.encode(signals))
    crc_byte = msg.get_signal_by_name("CRC").start // 8
    data[crc_byte] = crc8(bytes(b for i, b in enumerate(data) if i != crc_byte))
    return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False)


bus = can.Bus(interface="zenoh", channel=channel, connect=[endpoint])
speed, ref, integ, n = 0.0, 0.0, 0.0, 0
kp, ki, kt = 40.0, 150.0, 1.5 * 12 * 0.18      # N m/(rad/s), N m/rad, N m/A (1.5 p psi)
last = time.monotonic()
started = False
while time.monotonic() - last < (15.0 if started else 120.0):
    m = bus.recv(0.5)
    if m is None:
        continue
    last = time.monotonic()
    started = True
    if m.arbitration_id == status.frame_id:
        speed = status.decode(m.data)["Speed"]
    elif m.arbitration_id == helm.frame_id:
        ref = helm.decode(m.data)["Drv1SpeedRef"]
    elif m.arbitration_id == clock.frame_id:
        k = clock.decode(m.data)["StepIndex"]
        e = (ref - speed) * math.pi / 30.0
        integ = max(-3000.0, min(3000.0, integ + ki * e * 0.01))
        torque = max(-3000.0, min(3000.0, kp * e + integ))
        bus.send(frame(cmd, {"IdRef": 0.0, "IqRef": torque / kt, "Enable": 1, "Mode": 2}, n % 16))
        bus.send(frame(ack, {"StepIndex": k, "Fault": 0, "Overrun": 0}, n % 16))
        n += 1
bus.shutdown()
