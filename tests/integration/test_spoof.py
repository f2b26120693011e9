"""Sender identity (docs/zenoh.md "Source tags", docs/ecu.md): frames that cannot be from whom they claim are
dropped and counted, by the plant and by a controller. Frames are built with cantools from the DBC and the
CRC is computed here (CRC-8/SAE-J1850, as the DBC's network comment states), not with the bench's codec."""
from __future__ import annotations

import time

import can
import cantools

import dbc
from rt.bus.urls import open_bus
from rt.nodes.ctrl.node import ControllerNode
from rt.contract import registry
from rt.nodes.plant.node import PlantNode
from rt.config.processes import PlantNodeConfig

from helpers_frames import e2e_frame
from helpers_proc import free_port

DB = cantools.database.load_file(str(dbc.HIL))


def conv_cmd(vdc: float, counter: int) -> can.Message:
    return e2e_frame("Conv_Cmd", {"VdcRef": vdc, "IBattChgLim": 1000.0, "IBattDisLim": 1000.0,
                                  "Conv1Enable": 1, "Conv2Enable": 0}, counter)


def _drain_until(node: PlantNode, cond, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        m = node.bus.recv(0.1)
        if m is not None:
            node.handle(m)


def test_plant_takes_a_command_only_from_its_dbc_sender():
    port = free_port()
    node = PlantNode(open_bus(f"zenoh:spoof?listen=tcp/127.0.0.1:{port}&tag=PLANT"),
                     PlantNodeConfig(mode="realtime", progress=False, print_summary=False, control=False))
    url = f"zenoh:spoof?connect=tcp/127.0.0.1:{port}"
    genuine, impostor, untagged = (open_bus(f"{url}&tag=CONV_CTRL"), open_bus(f"{url}&tag=IMPOSTOR"), open_bus(url))
    try:
        for b in (genuine, impostor, untagged):
            b.wait_for_peers(1, timeout=20.0)
        impostor.send(conv_cmd(0.0, 3))        # a valid CRC and counter: only its tag gives it away
        untagged.send(conv_cmd(0.0, 9))
        _drain_until(node, lambda: node.faults["spoofed"] >= 2)
        assert node.faults["spoofed"] == 2
        assert node.commands.cmds["Conv_Cmd"].signals is None           # neither was used
        genuine.send(conv_cmd(745.0, 0))
        _drain_until(node, lambda: node.commands.cmds["Conv_Cmd"].signals is not None)
        assert node.commands.cmds["Conv_Cmd"].signals["VdcRef"] == 745.0
        assert node.fault_summary()["spoofed_frames"] == 2
        assert any("IMPOSTOR" in line for line in node.fault_log)
    finally:
        for b in (genuine, impostor, untagged):
            b.shutdown()
        node.close()
        node.bus.shutdown()


def test_plant_flags_a_frame_with_its_own_identifier_on_any_bus():
    """On SocketCAN (no sender identity) as on an untagged bus: someone else's SimClock is spoofed."""
    node = PlantNode(open_bus("virtual:spoof-own"),
                     PlantNodeConfig(mode="realtime", progress=False, print_summary=False, control=False))
    other = open_bus("virtual:spoof-own")
    clock = DB.get_message_by_name("SimClock")
    try:
        other.send(can.Message(arbitration_id=clock.frame_id, is_extended_id=False,
                               data=clock.encode({"StepIndex": 77, "SimTime": 0.77})))
        _drain_until(node, lambda: node.faults["spoofed"] >= 1, 5.0)
        assert node.faults["spoofed"] == 1
        sig = DB.get_message_by_name("Plant_Faults").decode(node.codec.encode(
            "Plant_Faults", node._signals("Plant_Faults")).data)
        assert sig["Spoofed"] == 1
    finally:
        other.shutdown()
        node.close()
        node.bus.shutdown()


def test_controller_takes_the_clock_only_from_the_plant():
    port = free_port()
    url = f"zenoh:spoofc?connect=tcp/127.0.0.1:{port}"
    plant = open_bus(f"zenoh:spoofc?listen=tcp/127.0.0.1:{port}&tag=PLANT")
    impostor = open_bus(f"{url}&tag=IMPOSTOR")
    cbus = open_bus(f"{url}&tag=CONV_CTRL")
    node = ControllerNode(registry.by_node("CONV_CTRL").make_adapter(), cbus, plausibility=False)
    clock = DB.get_message_by_name("SimClock")
    frame = can.Message(arbitration_id=clock.frame_id, is_extended_id=False,
                        data=clock.encode({"StepIndex": 0, "SimTime": 0.0}))
    try:
        for b in (plant, impostor, cbus):
            b.wait_for_peers(2, timeout=20.0)
        impostor.send(frame)
        end = time.monotonic() + 10.0
        while node.stats.spoofed == 0 and time.monotonic() < end:
            m = cbus.recv(0.1)
            if m is not None:
                node.handle(m)
        assert node.stats.spoofed == 1 and node.stats.clock_frames == 0
        plant.send(frame)
        while node.stats.clock_frames == 0 and time.monotonic() < end:
            m = cbus.recv(0.1)
            if m is not None:
                node.handle(m)
        assert node.stats.clock_frames == 1
    finally:
        for b in (plant, impostor, cbus):
            b.shutdown()
