"""The two-way gateway (rt/bus/gateway.py, `beips gateway`): in-process on virtual buses, and as a real
`beips gateway` process between two zenoh channels."""
from __future__ import annotations

import queue
import signal
import time
import uuid

import can
import pytest

from rt.bus.gateway import Gateway, IdFilter, parse_id_filter

from helpers_proc import Child, free_port


def msg(i, data=b"", ext=False):
    return can.Message(arbitration_id=i, is_extended_id=ext, data=data)


def drain(bus, quiet=0.3):
    out = []
    while (m := bus.recv(quiet)) is not None:
        out.append(m)
    return out


# ----------------------------------------------------------------------------- ID filter

def test_id_filter_parsing():
    f = IdFilter.parse("0x100-0x1FF, 0x300,768 ,5")
    assert f.ranges == [(5, 5), (0x100, 0x1FF), (0x300, 0x300)]   # 768 == 0x300
    assert 0x100 in f and 0x1FF in f and 0x180 in f and 5 in f
    assert 0x0FF not in f and 0x200 not in f and 0x301 not in f
    assert str(IdFilter.parse("0x10-0x1f,0x7")) == "0x7,0x10-0x1F"
    assert IdFilter.parse("0x10-0x20,0x18-0x30,0x31").ranges == [(0x10, 0x31)]  # merged
    assert parse_id_filter(None) is None and parse_id_filter(" ") is None
    for bad in ("0x200-0x100", "zz", "0x100-", "-5", "1-2-3", "0x20000000", ","):
        with pytest.raises(ValueError):
            IdFilter.parse(bad)


# ----------------------------------------------------------------------------- in-process

class EchoingBus(can.BusABC):
    """A bus that hands every frame it sends straight back as received (an echoing adapter)."""

    def __init__(self, channel="echo", **kw):
        self.q = queue.SimpleQueue()
        self.channel_info = "echoing"
        super().__init__(channel, **kw)

    def send(self, m, timeout=None):
        back = can.Message(arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                           data=m.data, dlc=m.dlc, is_rx=True)
        self.q.put(back)

    def _recv_internal(self, timeout):
        try:
            return self.q.get(timeout=timeout), False
        except queue.Empty:
            return None, False


def test_gateway_forwards_both_ways_with_filter_and_counts():
    x, y = "x" + uuid.uuid4().hex[:6], "y" + uuid.uuid4().hex[:6]
    gx, gy = can.Bus(interface="virtual", channel=x), can.Bus(interface="virtual", channel=y)
    nx, ny = can.Bus(interface="virtual", channel=x), can.Bus(interface="virtual", channel=y)
    gw = Gateway(gx, gy, id_filter=IdFilter.parse("0x100-0x1FF,0x300"))
    try:
        with gw:
            for i in range(50):
                nx.send(msg(0x100 + i, bytes([i])))     # in filter
            nx.send(msg(0x200, b"no"))                  # out of filter
            ny.send(msg(0x300, b"yes"))
            ny.send(msg(0x301, b"no"))
            got_y, got_x = drain(ny), drain(nx)
    finally:
        for b in (gx, gy, nx, ny):
            b.shutdown()
    assert [(m.arbitration_id, bytes(m.data)) for m in got_y] == [(0x100 + i, bytes([i])) for i in range(50)]
    assert [(m.arbitration_id, bytes(m.data)) for m in got_x] == [(0x300, b"yes")]  # no echo of x's frames
    s = gw.stats()
    assert s["a->b"]["forwarded"] == 50 and s["a->b"]["filtered"] == 1
    assert s["b->a"]["forwarded"] == 1 and s["b->a"]["filtered"] == 1
    assert "a->b 50" in gw.format_stats() and "b->a 1" in gw.format_stats()


def test_gateway_skips_own_frames_and_suppresses_echoes():
    x = "x" + uuid.uuid4().hex[:6]
    y = "y" + uuid.uuid4().hex[:6]
    # bus A hands our own transmissions back (receive_own_messages); bus B is an echoing adapter
    ga = can.Bus(interface="virtual", channel=x, receive_own_messages=True)
    gb = EchoingBus()
    na = can.Bus(interface="virtual", channel=x)
    gw = Gateway(ga, gb)
    try:
        with gw:
            for i in range(20):
                na.send(msg(0x10, bytes([i])))
            time.sleep(0.3)
            gb.q.put(can.Message(arbitration_id=0x99, is_extended_id=False, data=b"B", is_rx=True))
            got_a = drain(na)
    finally:
        for b in (ga, gb, na):
            b.shutdown()
    s = gw.stats()
    assert s["a->b"]["forwarded"] == 20
    assert s["b->a"]["echo_suppressed"] == 20, s   # the adapter's echoes are not sent back to A
    assert s["b->a"]["forwarded"] == 1
    assert s["a->b"]["echo_suppressed"] == 1       # A's copy of the 0x99 frame we wrote to it
    assert [(m.arbitration_id, bytes(m.data)) for m in got_a] == [(0x99, b"B")]


# ----------------------------------------------------------------------------- across processes

def test_beips_gateway_process_between_two_zenoh_channels():
    port = free_port()
    ca, cb = "ga" + uuid.uuid4().hex[:6], "gb" + uuid.uuid4().hex[:6]
    ep = f"tcp/127.0.0.1:{port}"
    gwp = Child.beips("gateway", "--a", f"zenoh:{ca}?listen={ep}", "--b", f"zenoh:{cb}?listen={ep}",
                      "--filter", "0x100-0x1FF,0x300", "--stats-interval", "0.5", "--json")
    bus_a = bus_b = None
    try:
        up = gwp.json(key="up")
        assert up["filter"] == "0x100-0x1FF,0x300"
        bus_a = can.Bus(interface="zenoh", channel=ca, connect=ep)
        bus_b = can.Bus(interface="zenoh", channel=cb, connect=ep)
        assert bus_a.wait_for_peers(1, timeout=10) and bus_b.wait_for_peers(1, timeout=10)
        n = 300
        for i in range(n):
            bus_a.send(msg(0x100 + (i % 256), i.to_bytes(2, "little")))   # all inside the filter
            if i % 10 == 0:
                bus_a.send(msg(0x400, b"out"))                             # 30 filtered
        for i in range(40):
            bus_b.send(msg(0x300, i.to_bytes(2, "little")))                # inside
            bus_b.send(msg(0x1F0 + 0x200, b"out"))                         # 0x3F0 outside
        got_b, got_a = drain(bus_b, 1.0), drain(bus_a, 0.5)
        periodic = gwp.json(key="final", timeout=5)
        assert periodic["final"] is False          # --stats-interval prints while running
        gwp.proc.send_signal(signal.SIGTERM)
        assert gwp.wait(10) == 0
        final = None
        while True:
            try:
                obj = gwp.json(timeout=2, key="final")
            except AssertionError:
                break
            final = obj
    finally:
        for b in (bus_a, bus_b):
            if b is not None:
                b.shutdown()
        gwp.kill()
    assert [int.from_bytes(m.data, "little") for m in got_b] == list(range(n))   # all, in order
    assert {m.arbitration_id for m in got_b} == {0x100 + i for i in range(256)}
    assert [int.from_bytes(m.data, "little") for m in got_a] == list(range(40))  # no echo of A's own
    assert {m.arbitration_id for m in got_a} == {0x300}
    assert final is not None and final["final"] is True, "clean SIGTERM shutdown prints final counts"
    assert final["a->b"]["forwarded"] == n and final["a->b"]["filtered"] == 30
    assert final["b->a"]["forwarded"] == 40 and final["b->a"]["filtered"] == 40
    assert final["a->b"]["echo_suppressed"] == final["b->a"]["echo_suppressed"] == 0


def test_beips_gateway_rejects_bad_arguments(capsys):
    from rt.cli import main

    assert main(["gateway", "--a", "udp_multicast:239.0.0.1", "--b", "virtual:x"]) == 2
    assert "udp_multicast" in capsys.readouterr().err
    assert main(["gateway", "--a", "virtual:x", "--b", "virtual:y", "--filter", "0x300-0x100"]) == 2
    assert "start above end" in capsys.readouterr().err
    assert main(["gateway", "--a", "nosuch:x", "--b", "virtual:y"]) == 2
    assert "python-can knows" in capsys.readouterr().err
