"""SocketCAN on vcan0 (skipped, not failed, where the kernel has no AF_CAN or there is no vcan0;
run them inside tools/vcan-vm, or after `ip link add dev vcan0 type vcan && ip link set up vcan0`)."""
from __future__ import annotations

import os

import signal
import uuid

import can
import pytest

from rt.bus.urls import open_bus

from helpers_proc import Child, free_port

pytestmark = pytest.mark.socketcan
# a Python process starts in a few seconds here, in tens of seconds in the emulated VM beside other work
START_S = 300.0 if os.environ.get("VCAN_VM") == "1" else 30.0   # a bound: TCG beside other work is slow


def _vcan0_or_skip():
    try:
        bus = open_bus("socketcan:vcan0")
    except (OSError, can.CanError) as exc:  # errno 97: no AF_CAN; errno 19: no vcan0
        pytest.skip(f"no usable vcan0 here: {exc}")
    return bus


@pytest.fixture
def vcan0():
    bus = _vcan0_or_skip()
    yield bus
    bus.shutdown()


def test_send_recv_on_vcan0(vcan0):
    other = open_bus("socketcan:vcan0")
    try:
        frames = [can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes([i] * (i % 9)))
                  for i in range(100)]
        frames.append(can.Message(arbitration_id=0x1ABCDE00, is_extended_id=True, data=b"ext"))
        for f in frames:
            vcan0.send(f)
        got = [other.recv(1.0) for _ in frames]
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == \
            [(f.arbitration_id, f.is_extended_id, bytes(f.data)) for f in frames]
        assert vcan0.recv(0.1) is None  # own frames not received back
    finally:
        other.shutdown()


def test_gateway_between_vcan0_and_zenoh(vcan0):
    ep = f"tcp/127.0.0.1:{free_port()}"
    ch = "sc" + uuid.uuid4().hex[:8]
    gwp = Child.beips("gateway", "--a", "socketcan:vcan0", "--b", f"zenoh:{ch}?listen={ep}",
                      "--filter", "0x100-0x1FF", "--stats-interval", "0", "--json")
    zb = None
    try:
        assert gwp.json(key="up", timeout=START_S)
        zb = can.Bus(interface="zenoh", channel=ch, connect=ep)
        assert zb.wait_for_peers(1, timeout=10)
        for i in range(50):
            vcan0.send(can.Message(arbitration_id=0x150, is_extended_id=False, data=i.to_bytes(2, "little")))
        vcan0.send(can.Message(arbitration_id=0x250, is_extended_id=False, data=b"out"))
        for i in range(20):
            zb.send(can.Message(arbitration_id=0x160, is_extended_id=False, data=i.to_bytes(2, "little")))
        got_z = []
        while (m := zb.recv(1.0)) is not None:
            got_z.append(m)
        got_v = []
        while (m := vcan0.recv(0.5)) is not None:
            got_v.append(m)
        gwp.proc.send_signal(signal.SIGTERM)
        assert gwp.wait(10) == 0
        final = gwp.json(key="final", timeout=START_S / 4)
    finally:
        if zb is not None:
            zb.shutdown()
        gwp.kill()
    assert [int.from_bytes(m.data, "little") for m in got_z] == list(range(50)), (final, got_v, gwp.stderr)
    assert [(m.arbitration_id, int.from_bytes(m.data, "little")) for m in got_v] == \
        [(0x160, i) for i in range(20)]
    assert final["a->b"]["forwarded"] == 50 and final["a->b"]["filtered"] == 1
    assert final["b->a"]["forwarded"] == 20
