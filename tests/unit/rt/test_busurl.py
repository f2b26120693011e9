"""Bus URL parsing and opening (rt/bus/urls.py)."""
from __future__ import annotations

import errno
import socket
import uuid

import can
import pytest

from rt.bus import urls as busurl
from rt.bus.urls import BusOpenError, BusSpec, BusURLError, open_bus, parse_bus_url


@pytest.mark.parametrize("url, interface, channel, bitrate, options", [
    ("socketcan:vcan0", "socketcan", "vcan0", None, {}),
    ("socketcan://can1", "socketcan", "can1", None, {}),
    ("virtual:bench", "virtual", "bench", None, {}),
    ("virtual:bench?receive_own_messages=true", "virtual", "bench", None, {"receive_own_messages": True}),
    ("pcan:PCAN_USBBUS1@500000", "pcan", "PCAN_USBBUS1", 500_000, {}),
    ("PCAN:PCAN_USBBUS1@500k", "pcan", "PCAN_USBBUS1", 500_000, {}),
    ("slcan:/dev/ttyACM0@1M", "slcan", "/dev/ttyACM0", 1_000_000, {}),
    ("kvaser:0?bitrate=250000&fd=false&data_bitrate=2000000", "kvaser", "0", 250_000,
     {"fd": False, "data_bitrate": 2_000_000}),
    ("zenoh:bench", "zenoh", "bench", None, {}),
    ("zenoh:ship/daq?connect=tcp/127.0.0.1:7447&listen=tcp/127.0.0.1:7448&mode=peer",
     "zenoh", "ship/daq", None,
     {"connect": ["tcp/127.0.0.1:7447"], "listen": ["tcp/127.0.0.1:7448"], "mode": "peer"}),
    ("zenoh:x?connect=tcp/127.0.0.1:1,tcp/127.0.0.1:2&connect=tcp/127.0.0.1:3&mode=client",
     "zenoh", "x", None,
     {"connect": ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2", "tcp/127.0.0.1:3"], "mode": "client"}),
    ("zenoh:x?mode=router", "zenoh", "x", None, {"mode": "router"}),
    ("zenoh:x?tag=DRV1_CTRL&accept_from=PLANT,HELM&accept_from=GW", "zenoh", "x", None,
     {"tag": "DRV1_CTRL", "accept_from": ["PLANT", "HELM", "GW"]}),
])
def test_good_urls(url, interface, channel, bitrate, options):
    spec = parse_bus_url(url)
    assert (spec.interface, spec.channel, spec.bitrate, spec.options) == (interface, channel, bitrate, options)
    kw = spec.kwargs()
    assert kw["interface"] == interface and kw["channel"] == channel
    assert kw.get("bitrate") == bitrate


@pytest.mark.parametrize("url, says", [
    ("", "empty bus URL"),
    ("vcan0", "no '<interface>:' prefix"),
    (":vcan0", "empty interface"),
    ("socketcan:", "no channel"),
    ("pcan:PCAN_USBBUS1@fast", "bad bitrate"),
    ("pcan:PCAN_USBBUS1@0", "bad bitrate"),
    ("pcan:X@500000?bitrate=250000", "bitrate given twice"),
    ("nosuch:chan", "unknown CAN interface 'nosuch'"),
    ("zenoh:a*b", "bad zenoh channel"),
    ("zenoh:bench@500000", "no bitrate"),
    ("zenoh:bench?mode=tower", "bad zenoh mode"),
    ("zenoh:bench?connect=", "empty connect="),
    ("zenoh:bench?connect=127.0.0.1:7447", "bad zenoh endpoint"),
    ("virtual:x?channel=y", "conflicts"),
    ("udp_multicast:bench", "non-loopback"),
])
def test_bad_urls_name_the_accepted_forms(url, says):
    with pytest.raises(BusURLError) as ei:
        parse_bus_url(url)
    text = str(ei.value)
    assert says in text
    assert isinstance(ei.value, ValueError)
    assert text.count("accepted bus URLs") == 1
    assert "socketcan:vcan0" in text and "zenoh:CHANNEL" in text and "virtual:NAME" in text


def test_unknown_interface_lists_python_can_interfaces():
    text = str(pytest.raises(BusURLError, parse_bus_url, "nosuch:0").value)
    for name in ("socketcan", "pcan", "kvaser", "slcan", "vector", "virtual", "zenoh"):
        assert name in text
    assert "udp_multicast" not in text.split("python-can knows:")[1].split(";")[0]


def test_open_virtual_buses_talk():
    name = "u" + uuid.uuid4().hex[:8]
    a = open_bus(f"virtual:{name}")
    b = open_bus(parse_bus_url(f"virtual:{name}"), receive_own_messages=True)   # kw override
    try:
        a.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"\x01"))
        assert b.recv(1.0).arbitration_id == 0x42
        b.send(can.Message(arbitration_id=0x43, is_extended_id=False))
        assert a.recv(1.0).arbitration_id == 0x43 and b.recv(1.0).arbitration_id == 0x43  # own
    finally:
        a.shutdown()
        b.shutdown()


def test_open_bus_refuses_udp_multicast_even_from_a_spec():
    with pytest.raises(BusURLError, match="udp_multicast"):
        open_bus(BusSpec(url="x", interface="udp_multicast", channel="239.0.0.1"))


def test_open_bus_unknown_interface_in_handmade_spec():
    with pytest.raises(BusURLError, match="python-can knows"):
        open_bus(BusSpec(url="x", interface="nosuch", channel="0"))


def test_socketcan_without_af_can_gets_a_clear_error(monkeypatch):
    def fake_bus(**kw):
        raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")

    monkeypatch.setattr(can, "Bus", fake_bus)
    with pytest.raises(BusOpenError) as ei:
        open_bus("socketcan:vcan0")
    assert ei.value.errno == errno.EAFNOSUPPORT and isinstance(ei.value, OSError)
    assert "AF_CAN" in str(ei.value) and "tools/vcan-vm" in str(ei.value)


def test_socketcan_missing_interface_gets_a_clear_error(monkeypatch):
    def fake_bus(**kw):
        raise OSError(errno.ENODEV, "No such device")

    monkeypatch.setattr(can, "Bus", fake_bus)
    with pytest.raises(BusOpenError, match="ip link add dev vcan7 type vcan"):
        open_bus("socketcan:vcan7")


def test_socketcan_on_this_kernel():
    """Real check: on a kernel without AF_CAN the real python-can error is wrapped."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        if exc.errno != errno.EAFNOSUPPORT:
            pytest.skip(f"AF_CAN socket fails differently here: {exc}")
        with pytest.raises(BusOpenError, match="tools/vcan-vm"):
            open_bus("socketcan:vcan0")
    else:
        pytest.skip("this kernel has AF_CAN (tests/integration/test_socketcan.py covers it)")


def test_zenoh_url_opens_the_zenoh_interface():
    from helpers_proc import free_port

    bus = open_bus(f"zenoh:u{uuid.uuid4().hex[:8]}?listen=tcp/127.0.0.1:{free_port()}")
    try:
        assert type(bus).__name__ == "ZenohBus" and "listen=['tcp/127.0.0.1:" in bus.channel_info
    finally:
        bus.shutdown()


def test_accepted_text_mentions_every_form():
    for form in ("socketcan:vcan0", "virtual:NAME", "zenoh:CHANNEL", "connect=", "listen=", "mode=",
                 "<python-can interface>:<channel>[@bitrate]", "pcan:PCAN_USBBUS1@500000"):
        assert form in busurl.ACCEPTED


def test_launcher_tags_only_its_private_bus():
    from rt.bench.launcher import bus_urls, controller_url
    plant, node = bus_urls(None)
    assert parse_bus_url(plant).options["tag"] == "PLANT"
    c = parse_bus_url(controller_url(node, "DRV1_CTRL", private_bus=True))
    assert c.options["tag"] == "DRV1_CTRL" and c.options["accept_from"] == ["PLANT"]
    # an external helm sends on its own bus: the controllers must hear it, so they accept every source
    c = parse_bus_url(controller_url(node, "DRV1_CTRL", private_bus=True, external=("HELM",)))
    assert c.options["tag"] == "DRV1_CTRL" and "accept_from" not in c.options
    # a bus URL the user gave is left as it is
    assert controller_url("zenoh:mine", "DRV1_CTRL", private_bus=False) == "zenoh:mine"
    assert bus_urls("socketcan:vcan0") == ("socketcan:vcan0", "socketcan:vcan0")


def test_unknown_zenoh_option_is_refused_with_a_hint():
    with pytest.raises(BusURLError, match="did you mean 'accept_from'"):
        parse_bus_url("zenoh:x?accept_frm=PLANT")        # a typo must not silently turn filtering off
    with pytest.raises(BusURLError, match="unknown zenoh option 'bogus'"):
        parse_bus_url("zenoh:x?bogus=1")


def test_zenoh_options_are_the_interface_keywords():
    import inspect

    from rt.bus.urls import ZENOH_OPTIONS
    from rt.bus.zenoh.bus import ZenohBus
    params = set(inspect.signature(ZenohBus.__init__).parameters) - {"self", "channel", "can_filters", "kwargs"}
    assert set(ZENOH_OPTIONS) == params


def test_a_non_loopback_endpoint_is_refused_before_zenoh_opens():
    with pytest.raises(BusURLError, match="not on loopback.*allow_remote=1"):
        parse_bus_url("zenoh:x?listen=tcp/192.0.2.1:7450")
    with pytest.raises(BusURLError, match="not on loopback"):
        parse_bus_url("zenoh:x?connect=tcp/10.1.2.3:7447")
    assert parse_bus_url("zenoh:x?connect=tls/10.1.2.3:7447").options["connect"] == ["tls/10.1.2.3:7447"]
    assert parse_bus_url("zenoh:x?connect=tcp/[::1]:7447")
    assert "allow_remote" not in parse_bus_url("zenoh:x?listen=tcp/10.1.2.3:7450&allow_remote=1").options


def test_zenoh_endpoint_that_cannot_be_bound_is_one_clear_line():
    with pytest.raises(BusOpenError) as ei:                 # TEST-NET-1: no interface of this machine has it
        open_bus("zenoh:x?listen=tcp/192.0.2.1:7450&allow_remote=1")
    msg = str(ei.value)
    assert msg.startswith("cannot open bus 'zenoh:x?listen=tcp/192.0.2.1:7450&allow_remote=1'") and "\n" not in msg
    assert ".rs:" not in msg and "[Errno" not in msg
