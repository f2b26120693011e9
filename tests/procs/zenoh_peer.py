"""Child process for the cross-process zenoh tests (run with sys.executable; JSON lines on stdout).

    zenoh_peer.py flood    CHANNEL OPTS_JSON N          send N sequenced frames while receiving N
    zenoh_peer.py periodic CHANNEL OPTS_JSON PERIOD DURATION   python-can send_periodic
    zenoh_peer.py echo     CHANNEL OPTS_JSON NAME       answer every frame with ID+1; 0x7FE+NAME exits
    zenoh_peer.py raw      ENDPOINT KEY                 publish malformed payloads with raw zenoh
    zenoh_peer.py logread  CHANNEL OPTS_JSON N          read N frames from the log stream (stream="log")
    zenoh_peer.py read     CHANNEL OPTS_JSON N          read N frames (with their arrival times) and report
    zenoh_peer.py logslow  CHANNEL OPTS_JSON DELAY N    subscribe to the log stream, sleep DELAY s, then read N
                                                        frames; report their count and whether data[0:4] counted 0..N-1
OPTS_JSON are the can.Bus keyword arguments ({} = zero-config).
"""
import json
import sys
import time

import can


def out(**kw):
    print(json.dumps(kw), flush=True)


def open_bus(channel, opts):
    return can.Bus(interface="zenoh", channel=channel, **json.loads(opts))


def flood(channel, opts, n):
    n = int(n)
    bus = open_bus(channel, opts)
    out(ready=True, role=bus._shared.role)
    if not bus.wait_for_peers(1, timeout=15):
        out(error="no peer")
        return 1
    for i in range(n):
        bus.send(can.Message(arbitration_id=0x123, is_extended_id=False,
                             data=i.to_bytes(4, "little") + b"\xc1\xc1\xc1\xc1"))
    got, bad, expect = 0, None, 0
    deadline = time.monotonic() + 30
    while got < n and time.monotonic() < deadline:
        msg = bus.recv(1.0)
        if msg is None:
            continue
        seq = int.from_bytes(msg.data[:4], "little")
        if seq != expect and bad is None:
            bad = [expect, seq]
        expect = seq + 1
        got += 1
    out(received=got, first_bad=bad, stats=bus.stats)
    time.sleep(0.3)  # let our last frames drain to the peer before closing the session
    bus.shutdown()
    return 0


def periodic(channel, opts, period, duration):
    bus = open_bus(channel, opts)
    out(ready=True)
    if not bus.wait_for_peers(1, timeout=15):
        out(error="no peer")
        return 1
    msg = can.Message(arbitration_id=0x321, is_extended_id=False, data=b"\x00" * 8)
    task = bus.send_periodic(msg, float(period))
    time.sleep(float(duration))
    task.stop()
    time.sleep(0.2)  # stop() does not wait for a send already in progress in the task thread
    out(done=True, sent=bus.stats["sent"])
    bus.shutdown()
    return 0


def echo(channel, opts, name):
    bus = open_bus(channel, opts)
    out(ready=True, role=bus._shared.role, name=name)
    while True:
        msg = bus.recv(0.5)
        if msg is None:
            continue
        if msg.arbitration_id == 0x7FE:
            if bytes(msg.data) == name.encode():
                break
            continue
        bus.send(can.Message(arbitration_id=msg.arbitration_id + 1, is_extended_id=False,
                             data=bytes(msg.data) + name.encode()[:8 - len(msg.data)]))
    out(bye=True)
    bus.shutdown()
    return 0


def raw(endpoint, key):
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    with zenoh.open(cfg) as s:
        time.sleep(0.3)
        for p in (b"", b"\x01garbage", b"\x02" + bytes(40), b"hello world, not a CAN frame at all"):
            s.put(key, p)
        time.sleep(0.3)
    out(done=True)
    return 0


def _read_n(bus, n, arrival=False):
    """Up to n frames as [id, data hex, timestamp] (arrival: this process's wall time instead)."""
    got = []
    deadline = time.monotonic() + 30
    while len(got) < int(n) and time.monotonic() < deadline:
        m = bus.recv(0.5)
        if m is not None:
            got.append([m.arbitration_id, m.data.hex(), time.time() if arrival else m.timestamp])
    return got


def logread(channel, opts, n):
    bus = open_bus(channel, json.dumps(dict(json.loads(opts), stream="log")))
    out(ready=True)
    got = _read_n(bus, n)
    try:
        bus.send(can.Message(arbitration_id=1, is_extended_id=False))
        send_refused = False
    except can.CanError:
        send_refused = True
    out(frames=got, send_refused=send_refused, stats=bus.stats)
    bus.shutdown()
    return 0


def logslow(channel, opts, delay, n):
    bus = open_bus(channel, json.dumps(dict(json.loads(opts), stream="log")))
    out(ready=True)
    time.sleep(float(delay))                  # a reader that has no CPU for a while
    n, got, in_order = int(n), 0, True
    deadline = time.monotonic() + 120
    while got < n and time.monotonic() < deadline:
        m = bus.recv(1.0)
        if m is not None:
            in_order &= int.from_bytes(m.data[:4], "little") == got
            got += 1
    extra = bus.recv(0.5)
    out(count=got, in_order=in_order, extra=extra is not None, stats=bus.stats)
    bus.shutdown()
    return 0


def read(channel, opts, n):
    bus = open_bus(channel, opts)
    out(ready=True)
    got = _read_n(bus, n, arrival=True)
    extra = bus.recv(1.0)
    out(frames=got, extra=None if extra is None else extra.arbitration_id, stats=bus.stats)
    bus.shutdown()
    return 0


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:]
    sys.exit({"flood": flood, "periodic": periodic, "echo": echo, "raw": raw, "logread": logread,
              "read": read, "logslow": logslow}[cmd](*rest))
