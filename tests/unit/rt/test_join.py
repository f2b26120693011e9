"""The join and recovery of the lockstep protocol, revision 2 (rt/timing/join.py, docs/lockstep.md).

The DBC hash is computed here independently (CRC-32 of the file's bytes, as docs/lockstep.md tells an
ECU author), and the frames are built from the DBC with cantools, not with the bench's codec.
"""
from __future__ import annotations

import threading
import time
import zlib

import cantools
import pytest

import dbc
from rt.bus.urls import open_bus
from rt.nodes.plant.node import PlantNode
from rt.config.processes import PlantNodeConfig
from rt.nodes.plant.lockstep import JoinRefused
from rt.timing.lockstep import LockstepTimeout

from test_ctrl_node import bench

DB = cantools.database.load_file(str(dbc.HIL))
HASH = zlib.crc32(dbc.HIL.read_bytes().replace(b"\r\n", b"\n"))
BIT = {"DRV1_CTRL": 1, "DRV2_CTRL": 2, "CONV_CTRL": 4, "CHG_CTRL": 8}     # the Plant_Sync comment's order


def _sync(bus, joined=0, refused=0, missing=0, dbc_hash=HASH, protocol=2):
    m = DB.get_message_by_name("Plant_Sync")
    bus.send(__import__("can").Message(arbitration_id=m.frame_id, is_extended_id=False, data=m.encode(
        {"Protocol": protocol, "Joined": joined, "Refused": refused, "AckMissing": missing, "DbcHash": dbc_hash})))


def _frames(plant, seconds: float) -> list:
    """(name, signals) of everything the fake plant receives for `seconds`."""
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = plant.bus.recv(timeout=0.05)
        if m is not None:
            msg = DB.get_message_by_frame_id(m.arbitration_id)
            out.append((msg.name, msg.decode(m.data, decode_choices=False)))
    return out


def test_controller_announces_until_joined_and_acknowledges_again_on_request():
    with bench("converter") as (node, plant):
        hellos = [s for n, s in _frames(plant, 1.3) if n == "ConvCtrl_Hello"]
        assert len(hellos) >= 2                                   # every 0.5 s until joined
        assert hellos[0]["DbcHash"] == HASH and hellos[0]["Protocol"] == 2
        _sync(plant.bus, joined=BIT["CONV_CTRL"])
        time.sleep(0.3)
        assert node.joined
        assert not [n for n, _ in _frames(plant, 1.2) if n == "ConvCtrl_Hello"]   # silent once listed
        plant.step()                                              # step 0: command + acknowledge
        _sync(plant.bus, joined=BIT["CONV_CTRL"], missing=BIT["CONV_CTRL"])     # "your ack of 0 is missing"
        again = [s for n, s in _frames(plant, 1.0) if n == "ConvCtrl_Ack"]
        assert [s["StepIndex"] for s in again] == [0]
        _sync(plant.bus, joined=BIT["CONV_CTRL"], missing=BIT["DRV1_CTRL"])     # someone else's: no answer
        assert not [n for n, _ in _frames(plant, 0.6) if n == "ConvCtrl_Ack"]


def test_controller_stops_when_the_plant_has_another_dbc():
    with bench("charger") as (node, plant):
        _sync(plant.bus, dbc_hash=HASH ^ 0x1)
        for _ in range(50):
            if node.refused:
                break
            time.sleep(0.05)
        assert node.refused and f"0x{HASH ^ 1:08X}" in node.refused and f"0x{HASH:08X}" in node.refused


def _plant(channel: str, **cfg) -> PlantNode:
    cfg = {"mode": "lockstep", "progress": False, "print_summary": False, "control": False, **cfg}
    return PlantNode(open_bus(f"virtual:{channel}"), PlantNodeConfig(**cfg))


def test_plant_refuses_a_node_with_another_dbc_naming_both_hashes():
    node = _plant("join-refuse", join_timeout_s=30.0)
    ecu = open_bus("virtual:join-refuse")
    hello = DB.get_message_by_name("Drv2Ctrl_Hello")

    def announce():
        for _ in range(20):
            ecu.send(__import__("can").Message(arbitration_id=hello.frame_id, is_extended_id=False, data=hello.encode(
                {"Protocol": 2, "SwMajor": 1, "SwMinor": 0, "DbcHash": 0x12345678})))
            time.sleep(0.05)
    th = threading.Thread(target=announce, daemon=True)
    th.start()
    t0 = time.monotonic()
    with pytest.raises(JoinRefused) as ei:
        node.run(until=0.05)
    assert time.monotonic() - t0 < 20.0                            # refused at once, not after the join timeout
    assert "DRV2_CTRL" in str(ei.value) and "0x12345678" in str(ei.value) and f"0x{HASH:08X}" in str(ei.value)
    assert node.summary()["join"]["refused"].keys() == {"DRV2_CTRL"}
    th.join()
    node.close()
    node.bus.shutdown()
    ecu.shutdown()


def test_plant_join_timeout_names_every_node_that_never_joined():
    node = _plant("join-timeout", join_timeout_s=1.0)
    with pytest.raises(LockstepTimeout) as ei:
        node.run(until=0.05)
    msg = str(ei.value)
    assert "did not join within 1 s" in msg
    assert all(n in msg for n in BIT)
    node.close()
    node.bus.shutdown()


def test_controller_with_another_dbc_says_hello_once_more_before_it_stops():
    """A plant that missed the node's Hellos (sent before it listened) learns the node's hash from the Hello
    the node sends when it sees the plant's other hash: the plant can then name both (docs/ecu.md)."""
    with bench("converter") as (node, plant):
        _sync(plant.bus, joined=BIT["CONV_CTRL"])
        time.sleep(0.3)
        assert node.joined
        _frames(plant, 0.6)                                       # silent now
        _sync(plant.bus, joined=BIT["CONV_CTRL"], dbc_hash=HASH ^ 0x1)
        hellos = [s for n, s in _frames(plant, 1.0) if n == "ConvCtrl_Hello"]
        assert [h["DbcHash"] for h in hellos] == [HASH]
        assert node.refused
