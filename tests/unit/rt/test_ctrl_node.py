"""Controller nodes (rt/nodes/ctrl/node.py) in lockstep against a fake plant written here from the Codec.

The fake plant follows the protocol of rt/timing/lockstep.py: at step k it sends every PLANT/HELM frame due at
k, then SimClock(k), then waits for the acknowledges of the controller nodes due at k and collects the
command frames. The nodes run in a thread on a python-can `virtual:` bus (one test: a real
`beips ctrl` subprocess on a loopback Zenoh channel).
"""
from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from rt.frames import database
from rt.timing import lockstep
from rt.bus.urls import open_bus
from rt.frames.codec import Codec
from rt.contract import registry
from rt.contract.adapters import choice_value
from rt.nodes.ctrl.node import ControllerNode

ROOT = Path(__file__).resolve().parents[3]
DT_MS = 10.0
DB = database.default_database()
_chan = itertools.count()


def _label(msg: str, sig: str, label: str) -> int:
    return choice_value(DB, msg, sig, label)


class FakePlant:
    """Sends the PLANT and HELM frames due at each step + SimClock, waits for the due acks."""

    def __init__(self, bus: can.BusABC, nodes: list[str], dt_ms: float = DT_MS):
        self.bus = bus
        self.codec = Codec()
        self.nodes = nodes
        self.dt_ms = dt_ms
        self.k = 0
        self.values: dict[str, dict] = {}
        for m in DB.messages:
            if lockstep.CLOCK_SENDER in m.senders or "HELM" in m.senders:
                sig = {}
                for s in m.signals:
                    if database.is_counter_signal(s.name) or database.is_crc_signal(s.name):
                        continue
                    lo, hi = self.codec.signal_range(m.name, s.name)
                    sig[s.name] = min(max(0.0, lo), hi)
                self.values[m.name] = sig
        self.skip: set[str] = set()       # messages not sent
        self.corrupt: set[str] = set()    # messages sent with a wrong CRC byte
        self.bad_dlc: set[str] = set()    # messages sent one byte short
        self.frozen: set[str] = set()     # messages sent with a frozen alive counter (stuck sender)
        self.sent_corrupt = 0
        self.received: list[tuple[int, object]] = []   # (plant step, Decoded) of everything received
        self.tracker = lockstep.AckTracker(timeout_s=5.0)

    def set(self, msg: str, **signals) -> None:
        self.values[msg].update(signals)

    def _frame(self, name: str) -> can.Message:
        sig = dict(self.values[name], Counter=7) if name in self.frozen else self.values[name]
        f = self.codec.encode(name, sig)
        if name in self.corrupt:
            crc = database.crc_signal(DB.get_message_by_name(name))
            data = bytearray(f.data)
            data[crc.start // 8] ^= 0x5A
            f.data = data
            self.sent_corrupt += 1
        if name in self.bad_dlc:
            f.data = bytearray(f.data[:-1])
            f.dlc -= 1
        return f

    def step(self) -> dict[str, object]:
        """One plant step; returns {message name: Decoded} received for this step (commands, acks)."""
        k = self.k
        expected = lockstep.nodes_due(k, self.dt_ms, self.nodes)
        self.tracker.expect(k, expected)
        for name in lockstep.messages_due(k, self.dt_ms, ("PLANT", "HELM")):
            if name not in self.skip:
                self.bus.send(self._frame(name))
        self.bus.send(self.codec.encode(lockstep.CLOCK_MESSAGE, lockstep.clock_signals(k, self.dt_ms)))
        got: dict[str, object] = {}
        while not self.tracker.complete:
            msg = self.bus.recv(timeout=max(0.01, self.tracker.remaining()))
            if msg is not None:
                d = self.codec.decode(msg)
                if d is not None:
                    self.received.append((k, d))
                    self.tracker.on_decoded(d)
                    got[d.name] = d
            self.tracker.raise_if_expired()
        self.k += 1
        return got

    def drain(self, t: float = 0.2) -> None:
        end = time.monotonic() + t
        while time.monotonic() < end:
            msg = self.bus.recv(timeout=0.02)
            if msg is not None:
                d = self.codec.decode(msg)
                if d is not None:
                    self.received.append((self.k, d))


@contextlib.contextmanager
def bench(kind: str, drive: int = 1):
    """A node of `kind` in a thread + a FakePlant, on a fresh virtual bus."""
    ch = f"ctrl_test_{os.getpid()}_{next(_chan)}"
    nbus = open_bus(f"virtual:{ch}")
    pbus = open_bus(f"virtual:{ch}")
    node = ControllerNode(registry.lookup(kind, drive).make_adapter(), nbus, plausibility=False)   # the toy plant is not physical
    th = threading.Thread(target=node.run_lockstep, kwargs={"idle_timeout": 10.0}, daemon=True)
    th.start()
    plant = FakePlant(pbus, [node.node])
    try:
        yield node, plant
    finally:
        node.stop()
        th.join(timeout=5.0)
        nbus.shutdown()
        pbus.shutdown()
        assert not th.is_alive()


def _converter_defaults(plant: FakePlant) -> None:
    plant.set("Batt_Status", Vbatt=560.0, Ibatt=100.0, SOC=0.8, Temp=25.0)
    plant.set("Batt_Limits", IChgMax=5000.0, IDisMax=3000.0, VMax=630.0, VMin=480.0)
    plant.set("DcBus_Status", Vdc=750.0)
    plant.set("Chg_Status", IOut=0.0)


# ---------------------------------------------------------------------------------------------------
def test_lockstep_tables_from_dbc():
    # every *_Ack sender is a controller; periods are the command cycle times of the DBC
    assert lockstep.ACK_MESSAGE == {"DRV1_CTRL": "Drv1Ctrl_Ack", "DRV2_CTRL": "Drv2Ctrl_Ack",
                                    "CONV_CTRL": "ConvCtrl_Ack", "CHG_CTRL": "ChgCtrl_Ack"}
    assert lockstep.COMMAND_MESSAGES["CONV_CTRL"] == ("Conv_Cmd",)
    assert lockstep.COMMAND_MESSAGES["DRV2_CTRL"] == ("Drv2_Cmd",)
    for node, cmds in lockstep.COMMAND_MESSAGES.items():
        assert lockstep.controller_period_ms(node) == DB.get_message_by_name(cmds[0]).cycle_time
    assert lockstep.controller_period_ms("CHG_CTRL") == 100
    assert [k for k in range(30) if lockstep.due(k, 10, 100)] == [0, 10, 20]
    assert lockstep.due_at(0.2, 100) and not lockstep.due_at(0.21, 100) and lockstep.due_at(0.21, 10)
    # plant-side schedule: cycle c is due when k*dt % c == 0, frame-ID order, SimClock excluded
    for k in (0, 1, 2, 5, 10, 20, 37):
        names = lockstep.messages_due(k, DT_MS)
        want = [m.name for m in sorted(DB.messages, key=lambda m: m.frame_id)
                if "PLANT" in m.senders and m.cycle_time and m.name != "SimClock" and (k * 10) % m.cycle_time == 0]
        assert names == want
    assert "Batt_Status" in lockstep.messages_due(2, DT_MS) and "Batt_Status" not in lockstep.messages_due(1, DT_MS)
    assert lockstep.nodes_due(10, DT_MS) == list(lockstep.CONTROLLER_NODES)
    assert "CHG_CTRL" not in lockstep.nodes_due(11, DT_MS)


def test_ack_tracker():
    t = [0.0]
    tr = lockstep.AckTracker(timeout_s=5.0, clock=lambda: t[0])
    tr.expect(3, ["CONV_CTRL", "DRV1_CTRL"])
    assert not tr.on_ack("CONV_CTRL", 2) and tr.stats["late"] == 1
    assert tr.on_ack("CONV_CTRL", 3, fault=True)
    assert not tr.on_ack("CONV_CTRL", 3) and tr.stats["duplicate"] == 1
    assert not tr.on_ack("CHG_CTRL", 3) and tr.stats["unexpected"] == 1
    assert tr.missing() == ["DRV1_CTRL"] and not tr.complete and tr.faults == {"CONV_CTRL": True}
    t[0] = 4.9
    tr.raise_if_expired()
    t[0] = 5.1
    with pytest.raises(lockstep.LockstepTimeout, match="DRV1_CTRL") as ei:
        tr.raise_if_expired()
    assert ei.value.step == 3 and ei.value.missing == ["DRV1_CTRL"]
    tr.on_ack("DRV1_CTRL", 4)        # early: kept for the next step
    tr.expect(4, ["DRV1_CTRL"])
    assert tr.complete


def test_ack_tracker_bounds_acks_of_future_steps():
    """A flood of acknowledges for future steps (a broken node, corrupted StepIndex) keeps at most
    MAX_EARLY of them; the most recent survive and are still applied when their step comes."""
    tr = lockstep.AckTracker(timeout_s=5.0, clock=lambda: 0.0)
    tr.expect(0, ["DRV1_CTRL"])
    n = 10 * tr.MAX_EARLY
    for k in range(1, n + 1):
        tr.on_ack("DRV1_CTRL", k)
    assert len(tr._early) == tr.MAX_EARLY            # noqa: SLF001
    assert tr.stats["early"] == n and tr.stats["early_dropped"] == n - tr.MAX_EARLY
    tr.expect(1, ["DRV1_CTRL"])                      # an old one was dropped
    assert not tr.complete
    tr.expect(n, ["DRV1_CTRL"])                      # the newest one was kept
    assert tr.complete


def test_converter_cut_in_and_out_with_hysteresis():
    # thesis ch. 5.2.2: second converter above 270 kW, back to one below 270 - 20 = 250 kW
    loads = [200.0] * 10 + [265.0] * 10 + [275.0] * 10 + [255.0] * 10 + [245.0] * 10 + [280.0] * 5
    expect, two = [], False
    for p in loads:
        two = p > 270.0 if not two else p >= 250.0
        expect.append(two)
    with bench("converter") as (node, plant):
        _converter_defaults(plant)
        plant.set("Chg_Status", IOut=400.0)
        got = []
        for p in loads:
            plant.set("DcBus_Status", LoadPower=p)
            r = plant.step()
            ack = r["ConvCtrl_Ack"]
            assert ack["StepIndex"] == plant.k - 1 and ack["Fault"] == 0
            got.append(r["Conv_Cmd"])
    assert [bool(c["Conv2Enable"]) for c in got] == expect
    assert all(c["Conv1Enable"] == 1 for c in got)
    c = got[-1]
    assert c["VdcRef"] == pytest.approx(750.0, abs=0.02)
    # converter discharge limit = battery limit + charger current (both feed the battery node)
    assert c["IBattDisLim"] == pytest.approx(3000.0 + 400.0, abs=0.1)
    assert c["IBattChgLim"] == pytest.approx(5000.0 - 400.0, abs=0.1)


def test_converter_fault_and_missing_input():
    with bench("converter") as (node, plant):
        _converter_defaults(plant)
        plant.set("DcBus_Status", LoadPower=290.0)
        plant.skip.add("Batt_Limits")
        r = plant.step()                       # never received: safe (both off before any valid step)
        assert r["ConvCtrl_Ack"]["Fault"] == 1
        assert (r["Conv_Cmd"]["Conv1Enable"], r["Conv_Cmd"]["Conv2Enable"]) == (0, 0)
        plant.skip.clear()
        while plant.k < 10:
            plant.step()
        r = plant.step()                       # k = 10: Batt_Limits arrives (100 ms message)
        assert r["ConvCtrl_Ack"]["Fault"] == 0 and r["Conv_Cmd"]["Conv2Enable"] == 1
        # converter 1 reports FAULT: limp home on converter 2 alone
        plant.set("Conv1_Status", Mode=_label("Conv1_Status", "Mode", "FAULT"))
        while plant.k < 20:
            plant.step()
        r = plant.step()
        assert (r["Conv_Cmd"]["Conv1Enable"], r["Conv_Cmd"]["Conv2Enable"]) == (0, 1)
        plant.set("Conv1_Status", Mode=_label("Conv1_Status", "Mode", "BOOST"))
        plant.skip.add("DcBus_Status")         # 10 ms input lost: > 3 cycles later -> hold last valid
        last_valid = None
        faults = []
        for _ in range(8):
            r = plant.step()
            faults.append(r["ConvCtrl_Ack"]["Fault"])
            if not faults[-1]:
                last_valid = r["Conv_Cmd"]
            else:
                assert r["Conv_Cmd"]["Conv1Enable"] == last_valid["Conv1Enable"]
                assert r["Conv_Cmd"]["Conv2Enable"] == last_valid["Conv2Enable"]
        # last DcBus_Status at step 20; steps 21..23 are within 3 x 10 ms, 24.. are not
        assert faults == [0, 0, 0, 1, 1, 1, 1, 1]
    assert node.stats.invalid_inputs["DcBus_Status"] == 5
    assert node.codec.stats.by_message["DcBus_Status"]["timeout"] == 1


def test_charger_contactor_cc_then_cv_at_630V():
    full = _label("Helm_ShoreCmd", "ChargeModeReq", "FULL")
    mode = {n: _label("Chg_Cmd", "Mode", n) for n in ("OFF", "CC", "CV")}
    with bench("charger") as (node, plant):
        plant.set("Batt_Status", Vbatt=600.0, Ibatt=0.0, SOC=0.5, Temp=25.0)
        plant.set("Chg_Status", ShoreConnected=1, ContactorClosed=0)
        plant.set("Helm_ShoreCmd", ShoreConnReq=0, ChargeModeReq=0)
        plant.set("DcBus_Status", Vdc=750.0)
        cmds, acks = [], []
        a = 1.0 - math.exp(-0.1 / 0.5)     # toy charger: first-order current lag, tau 0.5 s
        iout = 0.0
        for k in range(120):
            if k == 20:
                plant.set("Helm_ShoreCmd", ShoreConnReq=1, ChargeModeReq=full)
            if k == 90:
                plant.set("Batt_Status", Vbatt=630.5)
            r = plant.step()
            if "Chg_Cmd" in r:
                c = r["Chg_Cmd"]
                cmds.append((k, c))
                # toy charger: contactor follows the request, current lags the reference
                iout += a * (c["IRef"] - iout)
                plant.set("Chg_Status", ContactorClosed=c["ContactorReq"], IOut=iout)
                plant.set("Batt_Status", Ibatt=-iout)
            if "ChgCtrl_Ack" in r:
                acks.append(r["ChgCtrl_Ack"])
        plant.drain()
    # due every 10th 10-ms step only (Chg_Cmd 100 ms), with the step index of the SimClock
    ack_steps = [d["StepIndex"] for _, d in plant.received if d.name == "ChgCtrl_Ack"]
    assert ack_steps == list(range(0, 120, 10))
    assert [k for k, _ in cmds] == list(range(0, 120, 10))
    assert all(a["Fault"] == 0 for a in acks)
    by_k = dict(cmds)
    assert by_k[10]["ContactorReq"] == 0 and by_k[10]["Mode"] == mode["OFF"]
    assert by_k[20]["ContactorReq"] == 1 and by_k[20]["IRef"] == 0          # closing
    cc = [by_k[k] for k in range(30, 90, 10)]
    assert all(c["Mode"] == mode["CC"] and c["ContactorReq"] == 1 for c in cc)
    iref = [c["IRef"] for c in cc]
    # CC: the reference rises towards the 5C setpoint (5000 A, Table 29) as the lagging current follows
    assert iref[0] > 0 and all(b > a for a, b in zip(iref, iref[1:])) and iref[-1] <= 5000.0
    assert by_k[90]["Mode"] == mode["CV"] and by_k[90]["ContactorReq"] == 1
    assert by_k[90]["VLim"] == pytest.approx(630.0, abs=0.02)
    # CV: the voltage PI lowers the current while the battery is above 630 V
    assert by_k[110]["IRef"] < by_k[90]["IRef"]


def test_charger_missing_input_opens_contactor():
    rapid = _label("Helm_ShoreCmd", "ChargeModeReq", "RAPID")
    with bench("charger") as (node, plant):
        plant.set("Batt_Status", Vbatt=600.0, Ibatt=0.0)
        plant.set("Chg_Status", ShoreConnected=1, ContactorClosed=1)
        plant.set("Helm_ShoreCmd", ShoreConnReq=1, ChargeModeReq=rapid)
        res = []
        for k in range(100):
            if k == 30:
                plant.skip.add("Helm_ShoreCmd")
            r = plant.step()
            if "Chg_Cmd" in r:
                res.append((k, r["Chg_Cmd"]["ContactorReq"], r["ChgCtrl_Ack"]["Fault"]))
    # last Helm_ShoreCmd at step 20 (0.2 s): valid up to 0.5 s (3 x 100 ms), missing from 0.6 s on
    assert [(k, req) for k, req, _ in res if k <= 50] == [(k, 1) for k in range(0, 60, 10)]
    assert [(req, f) for k, req, f in res if k >= 60] == [(0, 1)] * 4


@pytest.mark.parametrize("drive", [1, 2])
def test_drive_enables_and_positive_iq_for_positive_speed_error(drive):
    other = 3 - drive
    current = _label(f"Drv{drive}_Cmd", "Mode", "CURRENT")
    with bench("drive", drive) as (node, plant):
        plant.set("Helm_Cmd", **{f"Drv{drive}SpeedRef": 1000, f"Drv{other}SpeedRef": -400})
        plant.set(f"Drv{drive}_Status", Speed=200.0)
        plant.set(f"Drv{other}_Status", Speed=1500.0)
        plant.set("DcBus_Status", Vdc=750.0)
        cmds = []
        for _ in range(25):
            r = plant.step()
            assert r[f"Drv{drive}Ctrl_Ack"]["StepIndex"] == plant.k - 1
            assert r[f"Drv{drive}Ctrl_Ack"]["Fault"] == 0
            cmds.append(r[f"Drv{drive}_Cmd"])
    assert all(c["Enable"] == 1 and c["Mode"] == current for c in cmds)
    iq = [c["IqRef"] for c in cmds]
    # speed error +800 rpm held constant: the integral action raises the torque (and iq) every step
    # until the torque limit (3500 N m peak, Table 27) is reached, then iq stays there
    assert iq[1] > 0
    assert all(b > a for a, b in zip(iq[1:12], iq[2:12]))
    assert all(b >= a - 0.1 for a, b in zip(iq, iq[1:])) and iq[-1] > iq[1]
    assert not any(name.startswith(f"Drv{other}") for _, d in plant.received for name in [d.name])


def test_drive_missing_input_gives_safe_output_and_fault():
    with bench("drive", 1) as (node, plant):
        plant.set("Helm_Cmd", Drv1SpeedRef=1000)
        plant.set("DcBus_Status", Vdc=750.0)
        plant.skip.add("Helm_Cmd")
        res = []
        for k in range(50):
            if k == 10:
                plant.skip.discard("Helm_Cmd")
            if k == 20:
                plant.skip.add("Helm_Cmd")
            r = plant.step()
            c, a = r["Drv1_Cmd"], r["Drv1Ctrl_Ack"]
            res.append((c["Enable"], c["IqRef"], a["Fault"]))
            if a["Fault"]:
                assert c["IdRef"] == 0 and c["IqRef"] == 0 and c["Enable"] == 0
    faults = [f for _, _, f in res]
    # never received before step 10; Helm_Cmd (100 ms) last at step 10 -> valid until 10 + 30 steps
    want = [1] * 10 + [0] * 31 + [1] * 9
    assert faults == want
    assert all(en == 1 for en, _, f in res if not f)


def test_corrupted_and_wrong_dlc_frames_are_counted_and_ignored():
    with bench("drive", 1) as (node, plant):
        plant.set("Helm_Cmd", Drv1SpeedRef=1000)
        plant.set("DcBus_Status", Vdc=750.0)
        res = []
        for k in range(45):
            if k == 1:   # later Helm_Cmd frames ask for reverse, but with a bad CRC
                plant.set("Helm_Cmd", Drv1SpeedRef=-400)
                plant.corrupt.add("Helm_Cmd")
            if k == 5:
                plant.bad_dlc.add("Drv1_Status")
            if k == 8:
                plant.bad_dlc.discard("Drv1_Status")
            r = plant.step()
            res.append((r["Drv1_Cmd"]["IqRef"], r["Drv1Ctrl_Ack"]["Fault"]))
    assert plant.sent_corrupt == 4                       # steps 10, 20, 30, 40
    assert node.codec.stats.bad_crc == plant.sent_corrupt
    assert node.codec.stats.wrong_dlc == 3
    # the corrupted frames never reach the controller: it follows the +1000 rpm of step 0 until the
    # valid Helm_Cmd times out (> 3 x 100 ms after step 0)
    assert all(f == 0 for _, f in res[:31]) and all(f == 1 for _, f in res[31:])
    assert all(iq >= 0 for iq, _ in res) and res[30][0] > 0


def test_frozen_alive_counter_counts_as_missing_input():
    with bench("drive", 1) as (node, plant):
        plant.set("Helm_Cmd", Drv1SpeedRef=1000)
        plant.set("DcBus_Status", Vdc=750.0)
        plant.frozen.add("Helm_Cmd")          # frames keep coming, but the counter never moves
        faults = [plant.step()["Drv1Ctrl_Ack"]["Fault"] for _ in range(45)]
    # the first frame (step 0) synchronises the counter and is used; repeats at 10, 20, 30, 40 are stale
    assert faults == [0] * 31 + [1] * 14
    assert node.codec.stats.counter_repeated == 4 and node.stats.rejected == 4


def _clock(codec: Codec, k: int) -> can.Message:
    return codec.encode(lockstep.CLOCK_MESSAGE, lockstep.clock_signals(k, 10.0))


def test_a_foreign_clock_frame_never_makes_a_controller_step():
    """Protocol 2 clock guard (docs/lockstep.md): a controller steps on SimClock k+1 only (or follows a new
    index the plant confirms with Plant_Sync); spoofed SimClocks, at any index, give no phantom step."""
    from rt.timing import join
    node = ControllerNode(registry.by_node("CONV_CTRL").make_adapter(), plausibility=False)   # due every step
    plant = Codec()
    for k in range(3):
        assert node.handle(_clock(plant, k))                   # steps 0, 1, 2: commands + ack
    for spoofed in (500, 2, 0, 7):                              # ahead, repeated, back, ahead
        assert node.handle(_clock(plant, spoofed)) == []
    assert node.stats.steps == 3 and node.stats.clock_gaps == 3 and node.stats.clock_repeats == 1
    assert node.handle(_clock(plant, 3)) and node.stats.steps == 4     # the plant's next step
    # the plant restarted: its step 0 again and again (the join), then Plant_Sync naming this node missing
    assert node.handle(_clock(plant, 0)) == [] and node.handle(_clock(plant, 0)) == []
    node.handle(plant.encode(join.SYNC_MESSAGE, join.sync_signals(["CONV_CTRL"], (), ["CONV_CTRL"])))
    out = node.handle(_clock(plant, 0))
    assert out and node.last_step == 0 and node.stats.clock_resyncs == 1 and node.stats.steps == 5
    # a replayed run of clock frames is not a new sequence
    assert all(node.handle(_clock(plant, k)) == [] for k in range(40, 50))
    assert node.stats.steps == 5 and node.last_clock == 0


def test_a_controller_flags_frames_with_its_own_identifier():
    node = ControllerNode(registry.by_node("DRV1_CTRL").make_adapter(), plausibility=False)
    other = Codec()
    frame = other.encode("Drv1_Cmd", {"IdRef": 0.0, "IqRef": 0.0, "Enable": 0, "Mode": "CURRENT"})
    assert node.handle(frame) == []
    assert node.stats.own_id_frames == 1 and node.stats.spoofed == 1 and not node.pending


def test_lockstep_is_deterministic():
    def once():
        with bench("converter") as (node, plant):
            _converter_defaults(plant)
            out = []
            for k in range(60):
                plant.set("DcBus_Status", LoadPower=200.0 + 2.0 * k)
                plant.set("Batt_Status", Vbatt=560.0 - 0.1 * k)
                r = plant.step()
                out.append(bytes(plant.codec.encode("Conv_Cmd", {
                    s: r["Conv_Cmd"][s] for s in ("VdcRef", "IBattChgLim", "IBattDisLim", "Conv1Enable",
                                                  "Conv2Enable")}, clamp=True).data[:6]))
            return out
    assert once() == once()


def test_realtime_node_steps_on_its_own_clock():
    ch = f"ctrl_rt_{os.getpid()}"
    nbus, pbus = open_bus(f"virtual:{ch}"), open_bus(f"virtual:{ch}")
    node = ControllerNode(registry.by_node("DRV1_CTRL").make_adapter(), nbus, plausibility=False)
    th = threading.Thread(target=node.run_realtime, kwargs={"speed": 1.0, "duration": 0.8}, daemon=True)
    codec = Codec()
    th.start()
    got = []
    t0 = time.monotonic()
    k = 0
    try:
        while th.is_alive() and time.monotonic() - t0 < 5.0:
            if time.monotonic() - t0 < 0.4:                 # inputs for 0.4 s, then silence
                pbus.send(codec.encode("DcBus_Status", {"Vdc": 750.0, "ConvPower": 0.0, "ConvActive": 1,
                                                        "Conv1Mode": 1, "Conv2Mode": 0, "LoadPower": 0.0}))
                pbus.send(codec.encode("Drv1_Status", {"Speed": 0.0, "Torque": 0.0, "Id": 0.0, "Iq": 0.0,
                                                       "Idc": 0.0, "Fault": 0, "CmdTimeout": 0}))
                if k % 10 == 0:
                    pbus.send(codec.encode("Helm_Cmd", {"Drv1SpeedRef": 500, "Drv2SpeedRef": 0, "Az1Ref": 0,
                                                        "Az2Ref": 0, "Clutch1": 1, "Clutch2": 1}))
                k += 1
            end = time.monotonic() + 0.01
            while (left := end - time.monotonic()) > 0:
                msg = pbus.recv(timeout=left)
                if msg is not None and (d := codec.decode(msg)) is not None:
                    got.append(d)
        th.join(timeout=5.0)
        while (msg := pbus.recv(timeout=0.2)) is not None:   # what a loaded machine left unread meanwhile
            if (d := codec.decode(msg)) is not None:
                got.append(d)
    finally:
        node.stop()
        nbus.shutdown()
        pbus.shutdown()
    assert not th.is_alive()
    cmds = [d for d in got if d.name == "Drv1_Cmd"]
    acks = [d["StepIndex"] for d in got if d.name == "Drv1Ctrl_Ack"]
    assert node.stats.steps == 80                          # 0.8 s at the 10 ms Drv1_Cmd cycle
    assert len(cmds) == node.stats.steps and acks == list(range(node.stats.steps))
    assert any(c["Enable"] == 1 for c in cmds)             # inputs arrived: the drive ran
    assert cmds[-1]["Enable"] == 0 and cmds[-1]["IqRef"] == 0   # inputs gone for 0.4 s: safe output
    assert node.stats.fault_steps > 0 and node.codec.stats.timeout >= 1


# ---------------------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.subprocess
def test_ctrl_subprocess_lockstep_over_zenoh():
    port = _free_port()
    ch = f"ctrltest{os.getpid()}"
    pbus = open_bus(f"zenoh:{ch}?listen=tcp/127.0.0.1:{port}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "rt.cli", "ctrl", "converter", "--bus",
         f"zenoh:{ch}?connect=tcp/127.0.0.1:{port}", "--mode", "lockstep", "--timeout", "1.5",
         "--start-timeout", "20"],
        cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert pbus.wait_for_peers(1, timeout=20.0), "controller process never joined the channel"
        time.sleep(0.3)
        plant = FakePlant(pbus, ["CONV_CTRL"])
        _converter_defaults(plant)
        acks = []
        for k in range(30):
            plant.set("DcBus_Status", LoadPower=200.0 if k < 15 else 290.0)
            r = plant.step()
            acks.append(r["ConvCtrl_Ack"]["StepIndex"])
            assert r["Conv_Cmd"]["Conv2Enable"] == (k >= 15)
        assert acks == list(range(30))
        out, err = proc.communicate(timeout=15)    # exits by itself after 1.5 s without SimClock
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        pbus.shutdown()
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["reason"] == "idle" and summary["node"] == "CONV_CTRL"
    assert summary["node_stats"]["acks"] == 30 and summary["node_stats"]["fault_steps"] == 0


@pytest.mark.subprocess
def test_ctrl_subprocess_sigterm_exits_cleanly():
    proc = subprocess.Popen(
        [sys.executable, "-m", "rt.cli", "ctrl", "drive", "--drive", "2", "--bus", "virtual:alone",
         "--mode", "lockstep", "--timeout", "60"],
        cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()           # the start line: the node is serving
        assert "DRV2_CTRL" in line
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["reason"] == "stop" and summary["node"] == "DRV2_CTRL"
