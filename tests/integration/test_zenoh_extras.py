"""A node whose bus is opened before the listening side exists must still connect (background retry):
controllers started at the same time as the plant depend on it."""
import time

import can

from rt.bus.urls import open_bus
from rt.bench.launcher import free_port


def test_connect_before_listener_exists():
    port = free_port()
    late_client = open_bus(f"zenoh:order?connect=tcp/127.0.0.1:{port}")
    try:
        time.sleep(2.0)                       # the listener appears only now
        listener = open_bus(f"zenoh:order?listen=tcp/127.0.0.1:{port}")
        try:
            got = None
            t0 = time.monotonic()
            while got is None and time.monotonic() - t0 < 15.0:
                listener.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
                got = late_client.recv(0.2)
            assert got is not None, "the early client never connected to the late listener"
            assert got.arbitration_id == 0x123
        finally:
            listener.shutdown()
    finally:
        late_client.shutdown()


def test_exact_id_filters_drop_in_callback_without_losing_sequence():
    port = free_port()
    tx = open_bus(f"zenoh:filt?listen=tcp/127.0.0.1:{port}")
    rx = open_bus(f"zenoh:filt?connect=tcp/127.0.0.1:{port}",
                  can_filters=[{"can_id": 0x010, "can_mask": 0x7FF, "extended": False}])
    try:
        assert rx.wait_for_peers(1, timeout=15)
        time.sleep(0.5)
        for i in range(200):
            tx.send(can.Message(arbitration_id=0x010 if i % 4 == 0 else 0x042, data=bytes([i % 256]),
                                is_extended_id=False))
        got = []
        t0 = time.monotonic()
        while len(got) < 50 and time.monotonic() - t0 < 15:
            m = rx.recv(0.2)
            if m is not None:
                got.append(m)
        assert [m.data[0] for m in got] == [i for i in range(200) if i % 4 == 0]
        assert all(m.arbitration_id == 0x010 for m in got)
        assert rx.stats["filtered"] > 100          # dropped in the zenoh callback (counter is not locked)
        assert rx.stats["lost"] == 0
    finally:
        rx.shutdown()
        tx.shutdown()


def test_send_many_arrives_as_single_frames_in_order():
    import zenoh

    from rt.bus.zenoh.wire import HEADER, encode_frame, split_frames
    port = free_port()
    tx = open_bus(f"zenoh:many?listen=tcp/127.0.0.1:{port}")
    rx = open_bus(f"zenoh:many?connect=tcp/127.0.0.1:{port}")
    try:
        assert rx.wait_for_peers(1, timeout=15)
        time.sleep(0.5)
        batch = [can.Message(arbitration_id=0x100 + i, data=bytes(range(i % 9)), is_extended_id=False)
                 for i in range(30)]
        tx.send_many(batch[:10])
        tx.send(batch[10])
        tx.send_many(batch[11:])
        got = []
        t0 = time.monotonic()
        while len(got) < 30 and time.monotonic() - t0 < 15:
            m = rx.recv(0.2)
            if m is not None:
                got.append(m)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in batch]
        assert rx.stats["lost"] == 0 and rx.stats["malformed"] == 0
        # a truncated concatenation is rejected by the splitter (counted as malformed by the bus)
        two = encode_frame(batch[3], 1, 0) + encode_frame(batch[4], 1, 1)
        assert len(split_frames(two)) == 2
        try:
            split_frames(two[:-2])
        except ValueError:
            pass
        else:
            raise AssertionError("truncated payload accepted")
        cfg = zenoh.Config()
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
        raw = zenoh.open(cfg)
        try:
            time.sleep(1.0)
            raw.put("beips/can/many/frames", two[:HEADER.size + 3 + 5])   # second header truncated
            t0 = time.monotonic()
            while rx.stats["malformed"] == 0 and time.monotonic() - t0 < 10:
                assert rx.recv(0.1) is None                 # frames are decoded (and counted) when read
            assert rx.stats["malformed"] == 1
        finally:
            raw.close()
    finally:
        rx.shutdown()
        tx.shutdown()
