"""A node whose bus is opened before the listening side exists must still connect (background retry):
controllers started at the same time as the plant depend on it."""
import time

import can

from rt.busurl import open_bus
from rt.launcher import free_port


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
