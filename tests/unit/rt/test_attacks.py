"""A fuzzer node on a bus without sender identity (the SocketCAN case: a python-can `virtual:` bus, every
node reads every frame) against the in-process lockstep bench (rt/bench/inprocess.py): spoofed clocks,
replayed frames, impostor commands with a valid CRC and floods. Nothing it sends may reach the physics,
and every attempt is counted (docs/security.md "Who may send what", docs/lockstep.md "Clock guard").

The fuzzer builds its frames with cantools and the DBC only and computes the CRC itself (helpers_frames),
as an attacker would; the reference is the same bench run without the fuzzer."""
from __future__ import annotations

import random

import can
import pytest

from helpers_frames import HIL, e2e_frame
from rt.bench.inprocess import InProcessBench as Rig

SECONDS = 5.0
CLOCK = HIL.get_message_by_name("SimClock")
COMMANDS = {HIL.get_message_by_name(n).frame_id: n for n in ("Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd")}


class Fuzzer:
    """One more node on the bench's virtual bus. It hears every frame (so it knows the step index and
    the genuine counters) and sends before each plant step."""

    def __init__(self, channel: str, seed: int = 7):
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.rng = random.Random(seed)
        self.step = -1                       # the plant's last step index heard
        self.history: list[can.Message] = []  # genuine command frames heard, oldest first
        self.sent = {"clock": 0, "replay": 0, "impostor": 0}

    def listen(self) -> None:
        while (m := self.bus.recv(0.0)) is not None:
            if m.arbitration_id == CLOCK.frame_id:
                self.step = int(CLOCK.decode(m.data)["StepIndex"])
            elif m.arbitration_id in COMMANDS:
                self.history.append(m)
                del self.history[:-200]

    def spoof_clock(self) -> None:
        """A SimClock at a random index or replayed from the past - never the plant's next index, which only
        an attacker who predicts the plant could send (on such a bus: use Zenoh source tags)."""
        k = self.rng.choice([self.rng.randrange(1 << 32), max(0, self.step - self.rng.randrange(1, 50)),
                             self.step])
        if k == self.step + 1:
            return
        self.bus.send(can.Message(arbitration_id=CLOCK.frame_id, is_extended_id=False,
                                  data=CLOCK.encode({"StepIndex": k, "SimTime": k * 0.01 % 400})))
        self.sent["clock"] += 1

    def replay(self) -> None:
        """A genuine command frame of 5..13 steps ago, byte for byte (its counter is 5..13 behind)."""
        if len(self.history) < 60:
            return
        m = self.history[-self.rng.randrange(5, 14) * 3]
        self.bus.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False))
        self.sent["replay"] += 1

    def impostor(self) -> None:
        """A command with a valid CRC whose values would wreck the run (converter set-point 0 V, full drive
        current), its counter 2..7 ahead of the genuine sender's last (as after lost frames)."""
        last = {COMMANDS[m.arbitration_id]: m for m in self.history[-3:]}
        name = self.rng.choice(sorted(last))
        c = HIL.get_message_by_name(name).decode(last[name].data)["Counter"] + self.rng.randrange(2, 8)
        sig = ({"VdcRef": 0.0, "IBattChgLim": 0.0, "IBattDisLim": 5000.0, "Conv1Enable": 0, "Conv2Enable": 0}
               if name == "Conv_Cmd" else {"IdRef": 0.0, "IqRef": 900.0, "Enable": 1, "Mode": "CURRENT"})
        self.bus.send(e2e_frame(name, sig, c))
        self.sent["impostor"] += 1


def _run(attack: str | None) -> dict:
    rig = Rig(profile="LP1", soc0=0.8)
    fz = Fuzzer(rig.channel) if attack else None
    v_min, v_set = 1e9, []
    try:
        for i in range(int(round(SECONDS / rig.node.dt))):
            if fz is not None:
                fz.listen()
                if attack == "clock" and i > 10 and i % 3 == 0:   # a controller follows the first clock it hears
                    fz.spoof_clock()
                elif attack == "commands" and i > 60 and i % 10 == 0:
                    (fz.replay if i % 20 else fz.impostor)()
                elif attack == "flood" and i > 10:
                    for _ in range(8):
                        fz.spoof_clock()
            rig.step()
            if i % 10 == 0:
                v_min = min(v_min, rig.status("DcBus_Status")["Vdc"])
            v_set.append(rig.node.inp.v_set)
        a, n = rig.node.acc, rig.node
        return {"shaft_j": sum(sum(v) for v in a.motor_shaft.values()), "battery_j": sum(a.battery_out.values()),
                "steps": {name: cn.stats.steps for name, (cn, _) in rig.ctrls.items()},
                "gaps": {name: cn.stats.clock_gaps + cn.stats.clock_repeats for name, (cn, _) in rig.ctrls.items()},
                "spoofed": n.faults["spoofed"], "codec": n.codec.stats, "faults": dict(n.faults),
                "sent": fz.sent if fz else {}, "v_min": v_min, "v_set_min": min(v_set)}
    finally:
        if fz is not None:
            fz.bus.shutdown()
        rig.close()


@pytest.fixture(scope="module")
def clean():
    return _run(None)


@pytest.mark.parametrize("attack", ["clock", "flood"])
def test_spoofed_clocks_change_nothing_and_are_counted(clean, attack):
    r = _run(attack)
    n = r["sent"]["clock"]
    assert n > 100
    assert r["shaft_j"] == clean["shaft_j"] and r["battery_j"] == clean["battery_j"]      # 0.0 %, exactly
    assert r["steps"] == clean["steps"]                                                    # no phantom step
    assert r["spoofed"] == n                     # the plant saw its own identifier from someone else
    assert all(g == n for g in r["gaps"].values()), r["gaps"]     # every controller refused each one


def test_replayed_and_impostor_commands_never_reach_the_physics(clean):
    r = _run("commands")
    sent, c = r["sent"], r["codec"]
    assert sent["replay"] > 10 and sent["impostor"] > 10
    # the impostor's converter set-point 0 V was never applied; the bus stayed where the genuine one holds it
    assert r["v_set_min"] > 700.0 and r["v_min"] > 700.0
    # each attempt is counted: a replay is an older counter, an impostor a jump (skipped)
    assert c.counter_stale >= sent["replay"] and c.counter_skipped >= sent["impostor"]
    assert r["faults"]["rejected_commands"] >= sent["replay"] + sent["impostor"]
    # after each, one genuine frame is held back (E2ESyncCount): the command is held one more step, well
    # within the 3-cycle command timeout - the run's energies agree to 0.0 % (one decimal)
    assert r["faults"]["timeouts"] == 0
    for k in ("shaft_j", "battery_j"):
        assert abs(r[k] / clean[k] - 1.0) < 5e-4, (k, r[k], clean[k])
    assert r["steps"] == clean["steps"]
