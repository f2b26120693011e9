"""The `zenoh` python-can interface (rt/bus/zenoh/), in-process and across real OS processes."""
from __future__ import annotations

import json
import statistics
import threading
import time
import uuid

import can
import pytest

from rt.bus.urls import BusOpenError, open_bus
from rt.bus.zenoh.bus import ZenohBus
from rt.bus.zenoh.session import RENDEZVOUS_ENV
from rt.bus.zenoh.wire import HEADER, MalformedFrame, decode_frame, encode_frame

from helpers_proc import Child, free_port, port_is_free

PEER = "zenoh_peer.py"


def chan() -> str:
    return "t" + uuid.uuid4().hex[:10]


def listen_opts(port: int) -> dict:
    return {"listen": f"tcp/127.0.0.1:{port}"}


def connect_opts(port: int) -> dict:
    return {"connect": f"tcp/127.0.0.1:{port}"}


# ----------------------------------------------------------------------------- wire format

@pytest.mark.parametrize("kw", [
    dict(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01\x02\x03"),
    dict(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=bytes(range(8))),
    dict(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=4, data=b""),
    dict(arbitration_id=0x0, is_extended_id=False, is_error_frame=True, data=b"\xff"),
    dict(arbitration_id=0x18DAF110, is_extended_id=True, is_fd=True, bitrate_switch=True,
         error_state_indicator=True, data=bytes(range(64))),
])
def test_wire_roundtrip_keeps_every_field(kw):
    msg = can.Message(**kw)
    payload = encode_frame(msg, sender=0xDEADBEEF12345678, seq=0xFFFFFFFF, timestamp=1234.5)
    assert payload[0] == 1 and len(payload) == 28 + len(msg.data)  # version byte, fixed header
    sender, seq, ts, back = decode_frame(payload)
    assert (sender, seq, ts) == (0xDEADBEEF12345678, 0xFFFFFFFF, 1234.5)
    for f in ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd",
              "bitrate_switch", "error_state_indicator", "dlc"):
        assert getattr(back, f) == getattr(msg, f), f
    assert bytes(back.data) == bytes(msg.data)


@pytest.mark.parametrize("payload", [
    b"", b"\x01", b"\x02" + bytes(27),                        # short, wrong version
    HEADER.pack(1, 0x80, 0, 0, 1, 0, 0x10, 0.0),              # unknown flag
    HEADER.pack(1, 0, 8, 8, 1, 0, 0x10, 0.0) + b"\x00" * 7,   # truncated data
    HEADER.pack(1, 0, 0, 0, 1, 0, 0x800, 0.0),                # 12-bit id in a standard frame
])
def test_decode_rejects_malformed(payload):
    with pytest.raises(MalformedFrame):
        decode_frame(payload)


# ----------------------------------------------------------------------------- in-process

def test_entry_point_and_local_semantics():
    port, ch = free_port(), chan()
    assert "zenoh" in can.interfaces.VALID_INTERFACES
    a = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))
    b = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))            # shares a's session
    own = can.Bus(interface="zenoh", channel=ch, receive_own_messages=True, **listen_opts(port))
    other = open_bus(f"zenoh:{ch}x?listen=tcp/127.0.0.1:{port}")                # another channel
    filt = can.Bus(interface="zenoh", channel=ch, can_filters=[{"can_id": 0x200, "can_mask": 0x7FF}],
                   **listen_opts(port))
    try:
        assert isinstance(a, ZenohBus) and isinstance(other, ZenohBus)
        assert a._shared is b._shared  # one zenoh session for identical configs
        assert a.wait_for_peers(3, timeout=5) and a.peers == 3
        assert a.state == can.BusState.ACTIVE
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x11"))
        a.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=b"\x22"))
        got_b = [b.recv(2.0), b.recv(2.0)]
        assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in got_b] == \
            [(0x100, b"\x11", True), (0x200, b"\x22", True)]
        assert a.recv(0.2) is None                      # own frames not received back by default
        assert other.recv(0.2) is None                  # channels are isolated
        fm = filt.recv(2.0)
        assert fm.arbitration_id == 0x200 and filt.recv(0.2) is None   # BusABC software filter
        # receive_own_messages: own frames come back with is_rx False, others' with is_rx True
        own.send(can.Message(arbitration_id=0x300, is_extended_id=False, data=b"\x33"))
        seen = sorted((m.arbitration_id, m.is_rx) for m in (own.recv(2.0), own.recv(2.0), own.recv(2.0)))
        assert seen == [(0x100, True), (0x200, True), (0x300, False)]
        assert b.recv(2.0).arbitration_id == 0x300
    finally:
        for bus in (a, b, own, other, filt):
            bus.shutdown()
    assert a._shared.session.is_closed()  # last user closed the shared session


def test_send_and_recv_after_shutdown_raise():
    bus = can.Bus(interface="zenoh", channel=chan(), **listen_opts(free_port()))
    bus.shutdown()
    bus.shutdown()  # idempotent
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=1, is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        bus.recv(0.1)
    assert bus.state == can.BusState.ERROR


@pytest.mark.parametrize("rx_mode", ["channel", "callback"])
def test_shutdown_wakes_a_blocked_recv(rx_mode):
    bus = can.Bus(interface="zenoh", channel=chan(), rx_mode=rx_mode, **listen_opts(free_port()))
    errors = []

    def reader():
        try:
            bus.recv(None)
        except can.CanOperationError as exc:
            errors.append(exc)

    t = threading.Thread(target=reader)
    t.start()
    time.sleep(0.1)
    bus.shutdown()
    t.join(2.0)
    assert not t.is_alive() and len(errors) == 1


def test_bad_arguments():
    with pytest.raises(ValueError):
        ZenohBus(channel="a*b")
    with pytest.raises(ValueError):
        ZenohBus(channel="ok", mode="tower")
    bus = can.Bus(interface="zenoh", channel=chan(), **listen_opts(free_port()))
    try:
        with pytest.raises(can.CanOperationError):
            bus.send(can.Message(arbitration_id=0x800, is_extended_id=False))  # 12 bits in 11-bit ID
    finally:
        bus.shutdown()


# ----------------------------------------------------------------------------- across processes

def test_malformed_payload_from_raw_zenoh_is_counted_not_raised():
    port, ch = free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))
    try:
        with Child.script(PEER, "raw", f"tcp/127.0.0.1:{port}", f"beips/can/{ch}/frames") as raw:
            assert raw.json(key="done")
        assert bus.recv(0.3) is None
        assert bus.stats["malformed"] == 4 and bus.stats["received"] == 0
        # the bus still works afterwards
        with can.Bus(interface="zenoh", channel=ch, **listen_opts(port)) as other:
            other.send(can.Message(arbitration_id=0x55, is_extended_id=False, data=b"ok"))
            assert bytes(bus.recv(2.0).data) == b"ok"
    finally:
        bus.shutdown()


@pytest.mark.parametrize("rx_mode", ["channel", "callback"])
def test_two_processes_exchange_10000_frames_in_order(rx_mode):
    n, port, ch = 10_000, free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, rx_mode=rx_mode, **listen_opts(port))
    assert bus.rx_mode == rx_mode
    try:
        with Child.script(PEER, "flood", ch, json.dumps({**connect_opts(port), "rx_mode": rx_mode}), n) as child:
            assert child.json(key="ready")
            assert bus.wait_for_peers(1, timeout=15)
            sender = threading.Thread(target=lambda: [
                bus.send(can.Message(arbitration_id=0x124, is_extended_id=False,
                                     data=i.to_bytes(4, "little") + b"\xaa\xaa\xaa\xaa"))
                for i in range(n)])
            sender.start()
            seqs = []
            deadline = time.monotonic() + 30
            while len(seqs) < n and time.monotonic() < deadline:
                msg = bus.recv(1.0)
                if msg is not None:
                    assert msg.arbitration_id == 0x123
                    seqs.append(int.from_bytes(msg.data[:4], "little"))
            sender.join()
            report = child.json(timeout=30, key="received")
            assert child.wait(10) == 0
        assert seqs == list(range(n)), "frames lost or reordered child -> parent"
        assert report["received"] == n and report["first_bad"] is None, report
        assert bus.stats["lost"] == 0 and bus.stats["malformed"] == 0
        assert bus.recv(0.2) is None  # nothing extra
    finally:
        bus.shutdown()


def test_notifier_and_send_periodic_across_processes():
    period, duration = 0.02, 1.5
    port, ch = free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))
    stamps: list[float] = []
    done = threading.Event()

    class Rec(can.Listener):
        def on_message_received(self, msg):
            if msg.arbitration_id == 0x321:
                stamps.append(msg.timestamp)

        def stop(self):
            done.set()

    notifier = can.Notifier(bus, [Rec()], timeout=0.1)
    try:
        with Child.script(PEER, "periodic", ch, json.dumps(connect_opts(port)), period, duration) as c:
            assert c.json(key="ready")
            rep = c.json(timeout=20, key="done")
            time.sleep(0.1)
            assert c.wait(10) == 0
    finally:
        notifier.stop()
        bus.shutdown()
    assert done.is_set()
    n = len(stamps)
    assert n == rep["sent"], "every periodic frame arrives through the Notifier"
    assert abs(n - duration / period) <= 0.3 * duration / period, n
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    mean = statistics.fmean(gaps)
    assert abs(mean - period) <= 0.3 * period, f"mean period {mean * 1e3:.1f} ms vs {period * 1e3} ms"


def _rendezvous_env(monkeypatch) -> dict:
    """Use the real well-known port if it is free, else a private one (the code path is the same)."""
    if port_is_free(7447):
        monkeypatch.delenv(RENDEZVOUS_ENV, raising=False)
        return {}
    ep = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv(RENDEZVOUS_ENV, ep)
    return {RENDEZVOUS_ENV: ep}


def test_zero_config_rendezvous_of_two_processes(monkeypatch):
    env, ch = _rendezvous_env(monkeypatch), chan()
    with Child.script(PEER, "echo", ch, "{}", "c1", env=env) as child:
        first = child.json(key="ready")
        assert first["role"] == "hub"      # the first process took the well-known port
        bus = can.Bus(interface="zenoh", channel=ch)   # no settings at all
        try:
            assert bus._shared.role == "peer"
            assert bus.wait_for_peers(1, timeout=10)
            assert can.detect_available_configs("zenoh") and \
                {"interface": "zenoh", "channel": ch} in can.detect_available_configs("zenoh")
            bus.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=b"hi"))
            reply = bus.recv(5.0)
            assert reply is not None and reply.arbitration_id == 0x11 and bytes(reply.data) == b"hic1"
            bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"c1"))
            assert child.json(key="bye") and child.wait(10) == 0
        finally:
            bus.shutdown()


def test_rendezvous_survives_the_hub_exiting(monkeypatch):
    """Hub exits: meshed peers keep talking; the next process becomes hub and the peers find it."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv(RENDEZVOUS_ENV, ep)
    env, ch = {RENDEZVOUS_ENV: ep}, chan()

    def ping(bus, name, i):
        bus.send(can.Message(arbitration_id=0x20, is_extended_id=False, data=bytes([i])))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            m = bus.recv(0.5)
            if m is not None and m.arbitration_id == 0x21 and bytes(m.data) == bytes([i]) + name:
                return True
        return False

    hub = Child.script(PEER, "echo", ch, "{}", "hub", env=env)
    peer = None
    bus = None
    try:
        assert hub.json(key="ready")["role"] == "hub"
        bus = can.Bus(interface="zenoh", channel=ch)
        peer = Child.script(PEER, "echo", ch, "{}", "p2", env=env)
        assert peer.json(key="ready")["role"] == "peer"
        assert bus.wait_for_peers(2, timeout=10)
        bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"hub"))
        assert hub.json(key="bye") and hub.wait(10) == 0
        assert ping(bus, b"p2", 1), "peers stay meshed after the hub exits"
        with Child.script(PEER, "echo", ch, "{}", "new", env=env) as new:
            assert new.json(key="ready")["role"] == "hub", "the next process takes the free port"
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and bus.peers < 2:
                time.sleep(0.1)
            assert bus.peers == 2, "surviving peer reconnects to the new hub"
            assert ping(bus, b"new", 2)
            bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"new"))
            assert new.json(key="bye")
        bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"p2"))
        assert peer.json(key="bye")
    finally:
        if bus is not None:
            bus.shutdown()
        for c in (hub, peer):
            if c is not None:
                c.kill()


def test_router_and_client_modes():
    port, ch = free_port(), chan()
    ep = f"tcp/127.0.0.1:{port}"
    router = open_bus(f"zenoh:{ch}?mode=router&listen={ep}")
    client = open_bus(f"zenoh:{ch}?mode=client&connect={ep}")
    try:
        assert router._shared.role == "router" and client._shared.role == "client"
        assert client._shared.listen == []
        assert client.wait_for_peers(1, timeout=5) and router.wait_for_peers(1, timeout=5)
        client.send(can.Message(arbitration_id=0x1, is_extended_id=False, data=b"c"))
        router.send(can.Message(arbitration_id=0x2, is_extended_id=False, data=b"r"))
        assert bytes(router.recv(2.0).data) == b"c" and bytes(client.recv(2.0).data) == b"r"
        # an explicit listen endpoint that is taken is an error, not a silent fallback
        with pytest.raises(BusOpenError, match="cannot open zenoh session"):     # open_bus: one line, no Rust paths
            open_bus(f"zenoh:{ch}?mode=peer&listen={ep}")
        with pytest.raises(can.CanInitializationError, match="cannot open zenoh session"):   # the interface itself
            can.Bus(interface="zenoh", channel=ch, mode="peer", listen=[ep])
    finally:
        client.shutdown()
        router.shutdown()


def test_process_exits_promptly_without_explicit_shutdown():
    code = ("import can; b = can.Bus(interface='zenoh', channel='x', listen='tcp/127.0.0.1:%d'); "
            "b.send(can.Message(arbitration_id=1, is_extended_id=False)); print('{\"ok\": 1}', flush=True)"
            % free_port())
    with Child(["-c", code]) as c:
        assert c.json(key="ok")
        assert c.wait(8) == 0, "an open zenoh session must not hang interpreter exit"


def test_sequence_gaps_are_counted_and_sender_timestamps_kept():
    ch = chan()
    bus = can.Bus(interface="zenoh", channel=ch, timestamp="sender", **listen_opts(free_port()))
    try:
        sess, key = bus._shared.session, f"beips/can/{ch}/frames"
        m = can.Message(arbitration_id=0x10, is_extended_id=False, data=b"x")
        for seq in (7, 8, 12):                         # 9, 10, 11 missing
            sess.put(key, encode_frame(m, sender=0xABC, seq=seq, timestamp=100.0 + seq))
        got = [bus.recv(2.0) for _ in range(3)]
        assert [g.timestamp for g in got] == [107.0, 108.0, 112.0]
        assert bus.stats["lost"] == 3 and bus.stats["received"] == 3
    finally:
        bus.shutdown()


def test_source_tags_route_on_the_sending_side_across_processes():
    """A bus with accept_from=["PLANT"] receives the PLANT-tagged bus's frames and nothing from other
    sources; an untagged bus still receives everything (tagged and untagged)."""
    port, ch = free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, tag="PLANT", **listen_opts(port))
    a_opts = json.dumps({**connect_opts(port), "tag": "A", "accept_from": "PLANT"})
    try:
        with Child.script(PEER, "echo", ch, a_opts, "A") as a, \
                Child.script(PEER, "echo", ch, json.dumps(connect_opts(port)), "B") as b:
            assert a.json(key="ready") and b.json(key="ready")
            assert bus.wait_for_peers(2, timeout=15)
            time.sleep(0.5)
            bus.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"P"))
            got = set()
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and len(got) < 3:
                m = bus.recv(0.2)
                if m is not None:
                    got.add((m.arbitration_id, bytes(m.data)))
            assert bus.recv(0.5) is None
            # A echoes the plant's frame; B (accepts all) echoes the plant's and A's; A never sees B's
            assert got == {(0x101, b"PA"), (0x101, b"PB"), (0x102, b"PAB")}, got
            for name in (b"A", b"B"):
                bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=name))
            assert a.json(key="bye", timeout=10) and b.json(key="bye", timeout=10)
    finally:
        bus.shutdown()


def test_bad_source_tags_are_refused():
    with pytest.raises(ValueError, match="source tag"):
        ZenohBus(chan(), tag="a/b", listen=f"tcp/127.0.0.1:{free_port()}")
    with pytest.raises(ValueError, match="source tag"):
        ZenohBus(chan(), accept_from="PLANT,*", listen=f"tcp/127.0.0.1:{free_port()}")


def test_log_stream_across_processes():
    """publish_log republishes (frame, wall time) pairs in order; a stream='log' bus in another process
    reads exactly those, with the publisher's timestamps, and refuses to send; the segment itself does not
    carry them; nothing is encoded while nobody subscribes."""
    port, ch = free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))
    seg = can.Bus(interface="zenoh", channel=ch, **connect_opts(port))     # an ordinary bus on the segment
    frames = [(can.Message(arbitration_id=0x40 + i % 7, is_extended_id=False, data=bytes([i % 256, 7])),
               1.7e9 + 0.001 * i) for i in range(300)]
    try:
        assert bus.publish_log(frames[:5]) == 0          # no log subscriber yet: nothing published
        t0 = time.monotonic()
        assert not bus.wait_log_subscriber(0.3)          # ... and waiting for one times out
        assert time.monotonic() - t0 >= 0.3
        with Child.script(PEER, "logread", ch, json.dumps(connect_opts(port)), len(frames)) as c:
            assert c.json(key="ready")
            assert bus.wait_log_subscriber(10)           # what the plant does before its first step
            for i in range(0, len(frames), 100):
                assert bus.publish_log(frames[i:i + 100]) == 100
            rep = c.json(key="frames", timeout=30)
        want = [[m.arbitration_id, m.data.hex(), ts] for m, ts in frames]
        assert rep["frames"] == want
        assert rep["send_refused"] and rep["stats"]["lost"] == 0
        assert seg.recv(0.3) is None                      # the log is not on the segment
    finally:
        seg.shutdown()
        bus.shutdown()


def test_log_stream_holds_up_the_publisher_instead_of_losing_frames():
    """The log stream is lossless: a reader in another process that does not read for 3 s while the
    publisher publishes far more than its queue (LOG_FIFO_SAMPLES samples) and the transport buffers hold
    makes publish_log wait; afterwards it has every frame, in order."""
    from rt.bus.zenoh.bus import LOG_FIFO_SAMPLES
    port, ch = free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))
    per, samples = 100, 12 * LOG_FIFO_SAMPLES           # ~30 MB of log samples (64-byte CAN FD frames)
    n = per * samples
    try:
        with Child.script(PEER, "logslow", ch, json.dumps(connect_opts(port)), 3.0, n) as c:
            assert c.json(key="ready")
            assert bus.wait_log_subscriber(10)
            t0 = time.monotonic()
            for s in range(samples):
                batch = [(can.Message(arbitration_id=0x40, is_extended_id=False, is_fd=True,
                                      data=(s * per + i).to_bytes(4, "little") + b"\0" * 60), 1.7e9)
                         for i in range(per)]
                assert bus.publish_log(batch) == per
            held_up = time.monotonic() - t0
            rep = c.json(key="count", timeout=120)
        assert rep["count"] == n and rep["in_order"] and not rep["extra"], rep
        assert rep["stats"]["lost"] == 0
        assert held_up > 1.5, f"publish_log never waited for the reader ({held_up:.2f} s)"
    finally:
        bus.shutdown()


def test_lane_carries_the_same_frames_batched_at_each_flush_across_processes():
    """A lane (lockstep, slow nodes): a bus with lane=30 in another process receives exactly the frames
    the sender sent on the segment - same order, no loss, no duplicates - but only when the sender
    flushes the lane (every 3rd 'step' here), while a segment subscriber receives each burst at once
    and never sees the lane's copy."""
    port, ch = free_port(), chan()
    bus = can.Bus(interface="zenoh", channel=ch, tag="PLANT", **listen_opts(port))
    bus.open_lane(30)
    steps, per_step = 9, 4
    n = steps * per_step
    try:
        with Child.script(PEER, "read", ch, json.dumps({**connect_opts(port), "lane": 30}), n) as lane, \
                Child.script(PEER, "read", ch, json.dumps({**connect_opts(port), "accept_from": "PLANT"}), n) as seg:
            assert lane.json(key="ready") and seg.json(key="ready")
            assert bus.wait_for_peers(2, timeout=15)
            deadline = time.monotonic() + 10
            while not bus._lane_pubs[30].matching_status.matching and time.monotonic() < deadline:  # noqa: SLF001
                time.sleep(0.05)
            sent_at = []
            for k in range(steps):
                burst = [can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes([k, i]))
                         for i in range(per_step)]
                bus.send_many(burst)
                sent_at.append(time.time())
                if k % 3 == 2:
                    assert bus.flush_lane(30) == 3          # three bursts (three samples) since the last flush
                time.sleep(0.25)
            rl, rs = lane.json(key="frames", timeout=30), seg.json(key="frames", timeout=30)
        want = [[0x100 + i, bytes([k, i]).hex()] for k in range(steps) for i in range(per_step)]
        assert [f[:2] for f in rl["frames"]] == want and [f[:2] for f in rs["frames"]] == want
        assert rl["extra"] is None and rs["extra"] is None
        assert rl["stats"]["lost"] == 0 and rs["stats"]["lost"] == 0
        arr_lane = [rl["frames"][k * per_step][2] for k in range(steps)]
        arr_seg = [rs["frames"][k * per_step][2] for k in range(steps)]
        for k in range(steps):
            flush_k = k - k % 3 + 2                        # the step whose flush carried burst k
            assert arr_lane[k] >= sent_at[flush_k] - 0.05, (k, arr_lane[k] - sent_at[k])
            assert arr_seg[k] < sent_at[k] + 0.2             # the segment: at once
        assert bus.flush_lane(30) == 0                      # nothing sent since the last flush
    finally:
        bus.shutdown()


def test_bad_lanes_are_refused():
    port = free_port()
    for bad in (0, -10, "fast", True):
        with pytest.raises(ValueError, match="lane"):
            ZenohBus(chan(), lane=bad, listen=f"tcp/127.0.0.1:{port}")
    with pytest.raises(ValueError, match="lane"):
        ZenohBus(chan(), lane=100, accept_from="PLANT", listen=f"tcp/127.0.0.1:{port}")
    bus = ZenohBus(chan(), listen=f"tcp/127.0.0.1:{port}")
    try:
        with pytest.raises(ValueError, match="not opened"):
            bus.flush_lane(100)
    finally:
        bus.shutdown()



def test_channel_mode_receive_timeouts():
    """Channel mode (the default): recv(timeout) with nothing to read returns None after about the timeout
    - also a short timeout right after a long one (the waker thread must wake earlier than it planned) -
    and a wake-up of one bus never ends another bus's wait in the same session."""
    port, ch = free_port(), chan()
    a = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))
    b = can.Bus(interface="zenoh", channel=ch, **listen_opts(port))       # same config: shares a's session
    try:
        assert a.rx_mode == "channel" and a._shared is b._shared      # noqa: SLF001
        for timeout in (0.3, 0.05, 0.2, 0.01):
            t0 = time.monotonic()
            assert a.recv(timeout) is None
            took = time.monotonic() - t0
            assert timeout <= took < timeout + 0.5, (timeout, took)
        got = {}

        def wait_b():
            t0 = time.monotonic()
            got["b"] = (b.recv(1.0), time.monotonic() - t0)
        th = threading.Thread(target=wait_b)
        th.start()
        for _ in range(5):
            assert a.recv(0.05) is None                                  # five wake-ups of a
        th.join(3.0)
        msg, took = got["b"]
        assert msg is None and took >= 1.0, took                         # b waited its own full second
        # a frame arriving during the wait ends it at once
        th = threading.Thread(target=lambda: (time.sleep(0.2), b.send(
            can.Message(arbitration_id=0x55, is_extended_id=False, data=b"x"))))
        th.start()
        t0 = time.monotonic()
        m = a.recv(5.0)
        assert m is not None and m.arbitration_id == 0x55 and time.monotonic() - t0 < 2.0
        th.join()
        assert a.stats["malformed"] == 0 and b.stats["malformed"] == 0
    finally:
        b.shutdown()
        a.shutdown()


def test_channel_mode_slow_reader_loses_oldest_and_never_stalls_the_sender():
    """A reader that does not read while more samples arrive than its ring holds keeps the newest ones,
    counts the rest as lost (sequence numbers), and the sender is never blocked by it."""
    port, ch = free_port(), chan()
    rx = can.Bus(interface="zenoh", channel=ch, rx_queue_size=16, **listen_opts(port))
    tx = can.Bus(interface="zenoh", channel=ch, **connect_opts(port))
    try:
        assert tx.wait_for_peers(1, timeout=15)
        time.sleep(0.5)
        def frame(i):
            return can.Message(arbitration_id=0x10, is_extended_id=False, data=i.to_bytes(2, "little"))
        tx.send(frame(0))
        assert rx.recv(5.0).data == frame(0).data          # the sender's sequence is known from here on
        t0 = time.monotonic()
        for i in range(1, 201):
            tx.send(frame(i))
        assert time.monotonic() - t0 < 5.0
        time.sleep(1.0)
        got = []
        while (m := rx.recv(0.3)) is not None:
            got.append(int.from_bytes(m.data, "little"))
        assert got == list(range(185, 201)), got
        assert rx.stats["lost"] == 184
    finally:
        tx.shutdown()
        rx.shutdown()


def test_several_accept_from_tags_fall_back_to_callback_mode():
    bus = ZenohBus(chan(), accept_from="PLANT,HELM", listen=f"tcp/127.0.0.1:{free_port()}")
    own = ZenohBus(chan(), receive_own_messages=True, listen=f"tcp/127.0.0.1:{free_port()}")
    try:
        assert bus.rx_mode == "callback" and own.rx_mode == "callback"
        with pytest.raises(ValueError, match="rx_mode"):
            ZenohBus(chan(), rx_mode="poll", listen=f"tcp/127.0.0.1:{free_port()}")
    finally:
        own.shutdown()
        bus.shutdown()


def test_channel_mode_endless_recv_still_runs_signal_handlers():
    """Zenoh's channel recv() cannot be interrupted; recv(None) waits in 1 s slices so that Ctrl-C (here
    SIGALRM) still gets through within about a second."""
    import signal
    bus = can.Bus(interface="zenoh", channel=chan(), **listen_opts(free_port()))

    def handler(signum, frame):
        raise TimeoutError("alarm")
    old = signal.signal(signal.SIGALRM, handler)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        t0 = time.monotonic()
        with pytest.raises(TimeoutError):
            bus.recv(None)
        assert time.monotonic() - t0 < 3.0
        assert bus.recv(0.05) is None                     # the bus still works afterwards
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        bus.shutdown()
