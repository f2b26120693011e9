"""Lockstep acknowledges are protected as docs/lockstep.md and docs/security.md say: an acknowledge is used
only with its alive counter in sequence (the node's previous acknowledge + 1); a replayed or counter-jumped
one is counted and never completes a step, and the genuine node's next acknowledge is used as if it had not
been there; a re-sent acknowledge is the same frame byte for byte - used if its first copy was lost, else
dropped without being recorded; a Hello (a new process of the node) starts a new counter sequence.

The frames are built here with an independent encoder (cantools on the DBC, CRC-8/SAE-J1850 computed
bit by bit), not with the bench's codec."""
from __future__ import annotations

import can
import cantools
import pytest

import dbc
from helpers_frames import crc8_j1850
from rt.timing import lockstep

DB = cantools.database.load_file(str(dbc.HIL))
ACK = DB.get_message_by_name("ConvCtrl_Ack")
NODE = "CONV_CTRL"


def ack_frame(step: int, counter: int, fault: int = 0) -> can.Message:
    data = bytearray(ACK.encode({"StepIndex": step, "Fault": fault, "Overrun": 0, "Counter": counter, "CRC": 0}))
    b = ACK.get_signal_by_name("CRC").start // 8
    data[b] = crc8_j1850(bytes(data[:b] + data[b + 1:]))
    return can.Message(arbitration_id=ACK.frame_id, is_extended_id=False, data=bytes(data))


def hello_frame() -> can.Message:
    from rt.timing import join
    m = DB.get_message_by_name(join.HELLO_MESSAGE[NODE])
    return can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                       data=m.encode(join.hello_signals((1, 0))))


@pytest.fixture
def plant():
    """A lockstep plant on a virtual bus of its own, waiting for CONV_CTRL only; `recorded` collects the
    frames it records (its tap)."""
    from rt.config.processes import PlantNodeConfig
    from rt.nodes.plant.node import PlantNode
    bus = can.Bus(interface="virtual", channel="acks-plant", receive_own_messages=False)
    node = PlantNode(bus, PlantNodeConfig(mode="lockstep", progress=False, control=False))
    node.recorded = []
    node.tap = lambda t, m: node.recorded.append(bytes(m.data)) if m.arbitration_id == ACK.frame_id else None
    yield node
    node.close()
    bus.shutdown()


def expect(plant, k: int) -> None:
    plant.tracker.expect(k, [NODE])


def test_in_sequence_acknowledges_complete_their_steps(plant):
    for k in range(20):                             # the counter wraps at 16
        expect(plant, k)
        plant.handle(ack_frame(k, k % 16))
        assert plant.tracker.complete, k
    assert plant.tracker.stats["bad_counter"] == 0 and plant.tracker.stats["acks"] == 20


def test_replayed_acknowledges_are_never_used(plant):
    frames = [ack_frame(k, k) for k in range(5)]
    for k, f in enumerate(frames[:4]):
        expect(plant, k)
        plant.handle(f)
    expect(plant, 4)
    for old in frames[:3]:                          # replays of older acknowledges (older counters)
        plant.handle(old)
    forged = ack_frame(4, 2)                        # this step's index under an old counter
    plant.handle(forged)
    assert not plant.tracker.complete
    assert plant.tracker.stats["bad_counter"] == 4
    plant.handle(frames[4])                         # the genuine one: used as if nothing had happened
    assert plant.tracker.complete and plant.tracker.stats["bad_counter"] == 4


def test_counter_jumped_acknowledges_are_never_used(plant):
    expect(plant, 0)
    plant.handle(ack_frame(0, 7))                   # the first one starts the sequence
    assert plant.tracker.complete
    expect(plant, 1)
    for c in (9, 10, 15, 0, 6):                     # jumps forward, a wrap, backwards
        plant.handle(ack_frame(1, c))
        assert not plant.tracker.complete, c
    plant.handle(ack_frame(2, 9))                   # an early step with a jumped counter: not kept either
    assert plant.tracker.stats["bad_counter"] == 6
    plant.handle(ack_frame(1, 8))
    assert plant.tracker.complete
    expect(plant, 2)
    plant.handle(ack_frame(2, 9))                   # now in sequence
    assert plant.tracker.complete


def test_a_resent_acknowledge_is_the_same_frame(plant):
    """The built-in controller and the docs' rule: the same bytes again. Used if the first copy was lost;
    dropped, and not recorded, if it had arrived (the log stays canonical)."""
    expect(plant, 0)
    a0 = ack_frame(0, 0)
    plant.handle(a0)
    plant.handle(a0)                                # re-sent after it had arrived
    assert plant.faults["acks_resent"] == 1 and plant.tracker.stats["duplicate"] == 0
    expect(plant, 1)
    a1 = ack_frame(1, 1)                            # "lost": only its re-sent copy arrives
    plant.handle(a1)
    assert plant.tracker.complete and plant.faults["acks_resent"] == 1
    assert plant.recorded == [a0.data, a1.data]


def test_a_resend_with_another_counter_is_not_used(plant):
    """A controller that re-sends with the next counter (what the docs never say) is caught: its re-send of a
    step the plant already has is a duplicate at best, and never completes another step."""
    expect(plant, 0)
    plant.handle(ack_frame(0, 0))
    expect(plant, 1)
    plant.handle(ack_frame(0, 1))                   # step 0 again under the next counter: late, not step 1
    assert not plant.tracker.complete and plant.tracker.stats["late"] == 1


def test_a_hello_starts_a_new_counter_sequence(plant):
    """A restarted node (a new process: counter from 0) announces itself; without the Hello its first
    acknowledge is out of sequence."""
    for k in range(5):
        expect(plant, k)
        plant.handle(ack_frame(k, k))
    expect(plant, 5)
    plant.handle(ack_frame(5, 0))                   # a new process, no Hello
    assert not plant.tracker.complete and plant.tracker.stats["bad_counter"] == 1
    plant.handle(hello_frame())
    plant.handle(ack_frame(5, 0))
    assert plant.tracker.complete
    assert plant.join.joined[NODE] == "hello"


def test_a_spoofed_acknowledge_does_not_block_the_genuine_one():
    """On a tagged bus a frame under another tag is dropped as spoofed before anything else: even when its
    bytes are those the genuine node sends next, the genuine frame is still used."""
    from rt.bus.zenoh.wire import SourcedMessage
    from rt.config.processes import PlantNodeConfig
    from rt.nodes.plant.node import PlantNode

    class Tagged(can.interfaces.virtual.VirtualBus):
        tag = "PLANT"
    bus = Tagged(channel="acks-tagged", receive_own_messages=False)
    node = PlantNode(bus, PlantNodeConfig(mode="lockstep", progress=False, control=False))
    try:
        node.tracker.expect(0, [NODE])
        f = ack_frame(0, 0)
        impostor, genuine = (SourcedMessage(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False,
                                           source=tag) for tag in ("CHG_CTRL", NODE))   # zenoh source tags
        node.handle(impostor)
        assert not node.tracker.complete and node.faults["spoofed"] == 1
        node.handle(genuine)
        assert node.tracker.complete and node.faults["acks_resent"] == 0
    finally:
        node.close()
        bus.shutdown()


def test_tracker_counter_rule_alone():
    from rt.frames.results import Decoded
    tr = lockstep.AckTracker(timeout_s=5.0, clock=lambda: 0.0)

    def d(step, counter):
        return Decoded("ConvCtrl_Ack", ACK.frame_id, {"StepIndex": step, "Fault": 0, "Overrun": 0}, 0.0,
                       counter=counter)
    tr.expect(0, [NODE])
    assert tr.on_decoded(d(0, 14)) and tr.complete
    tr.expect(1, [NODE])
    assert tr.on_decoded(d(1, 14)) and not tr.complete          # repeated counter
    assert tr.on_decoded(d(1, 15)) and tr.complete              # in sequence
    tr.expect(2, [NODE])
    tr.restart(NODE)
    assert tr.on_decoded(d(2, 3)) and tr.complete               # a new sequence
    assert tr.stats["bad_counter"] == 1
    assert lockstep.ACK_COUNTER_MOD == {a: 16 for a in lockstep.ACK_NODE}
