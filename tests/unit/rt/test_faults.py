"""Fault injection (rt/faults/): each kind on the in-process bench of rt/bench/inprocess.py (plant node +
the four built-in controllers on a virtual bus, stepped synchronously): detection (the counter or flag),
the safe state, and recovery. Plus the three ways in: scenario files, the Zenoh control key / CLI."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rt.bench.inprocess import InProcessBench as Rig
from rt.faults import FaultInjector, FaultSpecError, load_scenario, make_fault

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def warm(r, t=1.5):
    r.run_to(t)
    n = r.node
    assert all(not st.timed_out for st in n.cmds.values()), "bench not healthy before the fault"
    return dict(n.codec.stats.__dict__) if hasattr(n.codec.stats, "__dict__") else None


def stats(r):
    s = r.node.codec.stats
    return {k: getattr(s, k) for k in ("bad_crc", "counter_errors", "frames_lost", "counter_repeated",
                                       "counter_stale", "counter_skipped") if hasattr(s, k)}


# ------------------------------------------------------------------------------------------- bus faults
def test_stop_command_timeout_safe_state_recovery(rig):
    warm(rig)
    n = rig.node
    t0 = n.faults["timeouts"]
    rig.inj.add("stop", message="Drv1_Cmd", duration=1.0)
    rig.run(0.5)
    assert n.cmds["Drv1_Cmd"].timed_out
    assert rig.status("Drv1_Status")["CmdTimeout"] == 1 and rig.status("Drv2_Status")["CmdTimeout"] == 0
    assert n.faults["timeouts"] == t0 + 1
    assert rig.status("Plant_Faults")["Timeouts"] == t0 + 1
    # safe state: the current references ramp to zero and the inverter is disabled
    assert n.inp.iq_ref[0] == 0.0 and not n.inp.drive_enable[0]
    assert abs(rig.out.drives[0].torque) < 1.0
    rig.run(0.7)                      # fault over at 2.5 s
    assert not n.cmds["Drv1_Cmd"].timed_out and rig.status("Drv1_Status")["CmdTimeout"] == 0
    assert n.inp.drive_enable[0]


def test_bus_off_of_a_controller(rig):
    warm(rig)
    rig.inj.add("bus_off", node="DRV2_CTRL", duration=0.5)
    rig.run(0.3)
    n = rig.node
    assert n.cmds["Drv2_Cmd"].timed_out and not n.cmds["Drv1_Cmd"].timed_out
    f = rig.inj.faults[0]
    assert f.hits >= 2 * 25          # Drv2_Cmd and Drv2Ctrl_Ack every step
    rig.run(0.4)
    assert not n.cmds["Drv2_Cmd"].timed_out


def test_drop_with_probability_counts_lost_frames(rig):
    warm(rig)
    before = rig.node.codec.stats.frames_lost
    f = rig.inj.add("drop", message="Conv_Cmd", prob=0.3, seed=7, duration=2.0)
    rig.run(2.1)
    lost = rig.node.codec.stats.frames_lost - before
    assert f.hits > 20
    # every dropped frame is seen as a counter gap by the receiver (except runs longer than max_delta)
    assert lost == f.hits


def test_duplicate_is_rejected(rig):
    warm(rig)
    n = rig.node
    r0, c0 = n.faults["rejected_commands"], n.codec.stats.counter_repeated
    rig.inj.add("duplicate", message="Drv2_Cmd", duration=0.5)
    rig.run(0.6)
    assert n.codec.stats.counter_repeated - c0 == 50
    assert n.faults["rejected_commands"] - r0 == 50
    assert not n.cmds["Drv2_Cmd"].timed_out           # the originals are still valid


@pytest.mark.parametrize("kind", ["corrupt", "bad_crc"])
def test_corrupt_counts_crc_errors_converters_hold_then_trip(rig, kind):
    warm(rig)
    n = rig.node
    c0 = n.codec.stats.bad_crc
    rig.inj.add(kind, message="Conv_Cmd", seed=3, duration=1.6)
    rig.run(0.5)
    assert rig.status("Plant_Faults")["CrcErrors"] - c0 == 50
    assert n.cmds["Conv_Cmd"].timed_out and not n.commands.conv_tripped       # holds the bus first
    assert abs(rig.out.grid.v_bus - 750.0) < 15.0
    rig.run(1.0)                                                      # > conv_trip_s: tripped
    assert n.commands.conv_tripped and rig.status("DcBus_Status")["Conv1Mode"] == 3
    rig.run(1.5)                                                      # valid again: recovers
    assert not n.commands.conv_tripped and not n.cmds["Conv_Cmd"].timed_out
    rig.run(2.0)
    assert abs(rig.out.grid.v_bus - 750.0) < 15.0


def test_delay_detected_at_onset_and_end(rig):
    warm(rig)
    n = rig.node
    t0, s0 = n.faults["timeouts"], n.codec.stats.counter_stale
    rig.inj.add("delay", message="Drv1_Cmd", value=0.1, duration=1.0)
    rig.run(0.3)
    assert n.faults["timeouts"] == t0 + 1            # the 100 ms gap at the onset
    assert not n.cmds["Drv1_Cmd"].timed_out          # then late frames flow again
    rig.run(1.0)
    assert n.codec.stats.counter_stale > s0 or n.codec.stats.counter_repeated > 0


def test_status_frame_stop_detected_by_controllers(rig):
    """Bus faults on plant-sent frames: the controllers' input supervision flags them (Fault in the
    acknowledge, safe output) and recovers."""
    warm(rig)
    cn = rig.ctrls["CONV_CTRL"][0]
    f0 = cn.stats.fault_steps
    rig.inj.add("stop", message="DcBus_Status", duration=0.5)
    rig.run(0.4)
    assert cn.stats.fault_steps > f0 and cn.last_fault and "DcBus_Status" in cn.last_invalid
    rig.run(0.5)
    assert not cn.last_fault


# ------------------------------------------------------------------------------------------- signal faults
def test_frozen_counter_detected_by_receiver(rig):
    warm(rig)
    cn = rig.ctrls["DRV1_CTRL"][0]
    rep0 = cn.codec.stats.counter_repeated
    rig.inj.add("frozen_counter", message="Helm_Cmd", duration=1.0)
    rig.run(0.6)
    assert cn.codec.stats.counter_repeated - rep0 >= 5
    assert cn.last_fault and "Helm_Cmd" in cn.last_invalid          # stale helm -> safe output
    rig.run(1.0)
    assert not cn.last_fault


@pytest.mark.parametrize("kind,value", [("stuck", 900.0), ("offset", 150.0), ("noise", 50.0)])
def test_signal_faults_reach_the_bus(rig, kind, value):
    """stuck/offset/noise on Helm_Cmd.Drv1SpeedRef, applied at encode time: the value the controllers
    decode differs from the profile's as specified; drive 1 follows it while drive 2 does not. (No receiver
    has a plausibility check for these; the effect is the detection here.)"""
    warm(rig)
    got, want = [], []
    dec = rig.ctrls["DRV1_CTRL"][0]
    rig.inj.add(kind, message="Helm_Cmd", signal="Drv1SpeedRef", value=value, seed=5, duration=2.0)
    for _ in range(20):
        rig.run(0.1)
        got.append(dec.latest["Helm_Cmd"]["Drv1SpeedRef"])
        want.append(dec.latest["Helm_Cmd"]["Drv2SpeedRef"])      # drives 1 and 2 share the profile reference
    got, want = np.array(got), np.array(want)
    if kind == "stuck":
        assert np.all(got == 900.0)
    elif kind == "offset":
        assert np.allclose(got - want, 150.0, atol=1.0)
    else:
        d = got - want
        assert 20.0 < d.std() < 100.0 and abs(d.mean()) < 40.0
    rig.run(0.5)
    h = dec.latest["Helm_Cmd"]
    assert abs(h["Drv1SpeedRef"] - h["Drv2SpeedRef"]) <= 1.0


# ------------------------------------------------------------------------------------------- plant faults
def test_converter_failure_limp_home(rig):
    """Converter 1 fails: FAULT in DcBus_Status; the load-sharing controller hands the lead to
    converter 2 and the bus stays at 750 V (ch. 5.2.2 limp home); cleared: converter 1 healthy again."""
    warm(rig)
    rig.inj.add("conv_fail", index=1, duration=3.0)
    v = []
    rig.run(3.0, record=lambda r: r.out.grid.v_bus)
    v = np.array(rig.history[-250:])
    s = rig.status("DcBus_Status")
    assert s["Conv1Mode"] == 3 and s["Conv2Mode"] in (1, 2) and s["ConvActive"] == 1
    assert np.abs(v - 750.0).max() < 0.02 * 750.0
    assert rig.out.protection.trips["dcbus"] == 0      # the hand-over dip rides through the UV delay
    rig.run(0.5)
    assert rig.status("DcBus_Status")["Conv1Mode"] != 3


def test_string_lost_derates_battery(rig):
    warm(rig)
    b0 = rig.status("Batt_Limits")
    cap0 = rig.node.plant.battery.capacity_Ah
    rig.inj.add("string_lost", value=1, duration=1.0)
    rig.run(0.5)
    b1 = rig.status("Batt_Limits")
    assert rig.node.plant.battery.capacity_Ah == pytest.approx(cap0 * 19 / 20)
    assert b1["IDisMax"] == pytest.approx(b0["IDisMax"] * 19 / 20, abs=0.2)      # 3C of 950 Ah
    rig.run(1.0)
    assert rig.node.plant.battery.capacity_Ah == pytest.approx(cap0)
    assert rig.status("Batt_Limits")["IDisMax"] == pytest.approx(b0["IDisMax"], abs=0.2)


def test_drive_phase_fault(rig):
    warm(rig, 3.0)
    rig.inj.add("drive_phase", index=2, duration=1.0)
    rig.run(0.3)
    assert rig.status("Drv2_Status")["Fault"] == 1 and rig.status("Drv1_Status")["Fault"] == 0
    assert rig.out.drives[1].torque == 0.0 and abs(rig.out.drives[0].torque) > 0.0
    rig.run(1.5)
    assert rig.status("Drv2_Status")["Fault"] == 0 and abs(rig.out.drives[1].torque) > 0.0


def test_azimuth_stuck_detected(rig):
    """LP1 starts with the thrusters turning to 180 deg: thruster 1 stuck from 1.5 s is flagged by the
    plant monitor after az_stuck_s and follows again once cleared."""
    warm(rig)
    n = rig.node
    rig.inj.add("azimuth_stuck", index=1, duration=3.0)
    rig.run(0.2)
    a = rig.out.ship.azimuth_deg[0]
    rig.run(2.5)
    assert rig.out.ship.azimuth_deg[0] == pytest.approx(a, abs=1e-9)
    assert n.azimuth_stuck_flags() == (True, False) and n.faults["azimuth_stuck"] == 1
    rig.run(0.5)
    assert rig.out.ship.azimuth_deg[0] != pytest.approx(a, abs=0.5)


def test_shore_lost_mid_charge():
    r = Rig(soc0=0.8)
    try:
        r.node.helm_override.update(ShoreConnReq=1, ChargeModeReq=1)
        r.run(4.0)
        assert r.status("Chg_Status")["ContactorClosed"] == 1 and r.out.charger.i_out > 500.0
        r.inj.add("shore_lost", duration=1.0)
        r.run(0.5)
        s = r.status("Chg_Status")
        assert s["ShoreConnected"] == 0 and s["ContactorClosed"] == 0 and r.out.charger.i_out == 0.0
        assert r.out.battery.current >= 0.0                  # no longer charging
        r.run(1.0)                                            # shore back; the charge controller latched FAULT
        r.node.helm_override.update(ShoreConnReq=0)           # the operator re-arms the charge
        r.run(1.0)
        r.node.helm_override.update(ShoreConnReq=1)
        r.run(4.0)
        assert r.status("Chg_Status")["ContactorClosed"] == 1 and r.out.charger.i_out > 500.0
    finally:
        r.close()


# ------------------------------------------------------------------------------------------- ways in
def test_scenario_file_timed_events(tmp_path):
    sc = tmp_path / "sc.toml"
    sc.write_text('name = "x"\n[[event]]\nt = 1.8\nkind = "stop"\nmessage = "Drv1_Cmd"\nduration = 0.4\n'
                  '[[event]]\nt = 2.0\nkind = "conv_fail"\nindex = 2\n')
    r = Rig(faults=str(sc))
    try:
        r.run_to(1.7)
        assert not r.node.cmds["Drv1_Cmd"].timed_out
        r.run_to(2.1)
        assert r.node.cmds["Drv1_Cmd"].timed_out and r.node.inp.conv_fault[1]
        r.run_to(2.5)
        assert not r.node.cmds["Drv1_Cmd"].timed_out
        kinds = [e["kind"] for e in r.node.fault_summary()["injection"]["injected"]]
        assert kinds == ["stop", "conv_fail"]
    finally:
        r.close()


@pytest.mark.parametrize("text,suffix,expect", [
    ('{"events": [\n  {"t": 1, "kind": "stop", "message": "Drv1_Cmd"},\n  {"t": 2, "kind": "warp"}\n]}',
     ".json", ["line 3", "'kind'", "warp"]),
    ('{"events": [\n  {"t": 1, "kind": "stuck", "message": "Helm_Cmd", "signal": "Nope", "value": 1}]}',
     ".json", ["line 2", "'signal'", "Nope"]),
    ('{"events": [\n  {"t": 1, "kind": "stop" "message": "x"}]}', ".json", ["line 2", "JSON syntax"]),
    ('[[event]]\nt = 1\nkind = "stop"\nmessage = "Drv1_Cmd"\n\n[[event]]\nkind = "conv_fail"\nindex = 3\nt = 2\n',
     ".toml", ["line 6", "'index'"]),
    ('[[event]]\nkind = "drop"\nmessage = "Drv1_Cmd"\n', ".toml", ["line 1", "'t'"]),
    ('[[event]]\nt = 1\nkind = "drop"\nmessage = "Drv1_Cmd"\nprobability = 0.5\n', ".toml", ["line 1", "'probability'"]),
    ('[[event]\nt = 1\n', ".toml", ["TOML syntax", "line 1"]),
])
def test_malformed_scenarios_name_file_line_field(tmp_path, text, suffix, expect):
    p = tmp_path / f"bad{suffix}"
    p.write_text(text)
    with pytest.raises(FaultSpecError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert str(p) in msg
    for e in expect:
        assert e in msg, msg


@pytest.mark.subprocess
def test_control_key_and_cli(tmp_path):
    """`beips fault --bus-control tcp/127.0.0.1:PORT inject ...` reaches a plant node on a Zenoh bus."""
    from rt.bus.urls import open_bus
    from rt.bench.launcher import free_port
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    port = free_port()
    bus = open_bus(f"zenoh:ctl?listen=tcp/127.0.0.1:{port}")
    try:
        node = PlantNode(bus, PlantNodeConfig(mode="realtime", progress=False))
        assert node.control is not None          # on by default on zenoh buses
        cli = [sys.executable, "-m", "rt.cli", "fault", "--bus-control", f"tcp/127.0.0.1:{port}", "--channel", "ctl",
               "--token-file", str(node.control_token_path)]
        r = subprocess.run(cli[:-2] + ["list"], capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 1 and "without this run's token" in r.stderr, r.stderr     # no token: refused
        r = subprocess.run(cli + ["inject", "stop", "--message", "Drv1_Cmd", "--duration", "2"],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 0, r.stderr
        assert "injected #1" in r.stdout
        node.drain()
        assert [f.kind for f in node.injector.active] == ["stop"]
        r = subprocess.run(cli + ["inject", "stuck", "--message", "Helm_Cmd", "--signal", "Bogus", "--value", "1"],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 1 and "'signal'" in r.stderr and "Bogus" in r.stderr
        r = subprocess.run(cli + ["list"], capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 0 and "stop" in r.stdout
        r = subprocess.run(cli + ["clear", "--all"], capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 0
        node.drain()
        assert node.injector.active == []
        node.close()
    finally:
        bus.shutdown()


@pytest.mark.subprocess
def test_helm_set_points_over_the_control_key():
    """`beips helm set/clear/get` changes what the built-in HELM sends (Helm_Cmd as encoded for the bus),
    each value checked against its DBC range, each change in the fault log."""
    from rt.bus.urls import open_bus
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    from rt.bench.launcher import free_port
    from helpers_frames import HIL
    port = free_port()
    bus = open_bus(f"zenoh:helm?listen=tcp/127.0.0.1:{port}")
    cli = [sys.executable, "-m", "rt.cli", "helm", "--bus-control", f"tcp/127.0.0.1:{port}", "--channel", "helm"]

    def helm(*args):
        return subprocess.run(cli + ["--token-file", str(node.control_token_path), *args], capture_output=True,
                              text=True, timeout=60, cwd=REPO)

    def sent(signal):     # the Helm_Cmd frame the plant would send now, decoded with cantools
        return HIL.get_message_by_name("Helm_Cmd").decode(node.codec.encode("Helm_Cmd", node._signals("Helm_Cmd"),
                                                                             clamp=True).data)[signal]
    try:
        node = PlantNode(bus, PlantNodeConfig(mode="realtime", progress=False))
        profile_ref = sent("Drv1SpeedRef")
        r = helm("set", "Drv1SpeedRef=900", "Az1Ref=-30")
        assert r.returncode == 0 and "Drv1SpeedRef = 900" in r.stdout, r.stderr
        assert sent("Drv1SpeedRef") == 900 and sent("Az1Ref") == -30
        lo, hi = HIL.get_message_by_name("Helm_Cmd").get_signal_by_name("Drv1SpeedRef").minimum, \
            HIL.get_message_by_name("Helm_Cmd").get_signal_by_name("Drv1SpeedRef").maximum
        r = helm("set", f"Drv1SpeedRef={hi + 1:g}")
        assert r.returncode == 1 and f"[{lo:g}, {hi:g}]" in r.stderr and sent("Drv1SpeedRef") == 900, r.stderr
        r = helm("set", "Drv1SpeedRf=10")
        assert r.returncode == 1 and "did you mean 'Drv1SpeedRef'" in r.stderr
        r = helm("clear")
        assert r.returncode == 0 and "profile" in r.stdout and sent("Drv1SpeedRef") == profile_ref
        assert sum("helm set Drv1SpeedRef=900 Az1Ref=-30" in line for line in node.fault_log) == 1
        assert sum("back to the profile" in line for line in node.fault_log) == 1
        node.close()
    finally:
        bus.shutdown()


@pytest.mark.subprocess
def test_cli_bad_arguments():
    base = [sys.executable, "-m", "rt.cli", "fault"]
    r = subprocess.run(base + ["inject", "warp"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "warp" in r.stderr
    r = subprocess.run(base + ["--bus-control", "tcp/10.0.0.1:7447", "inject", "stop", "--message", "Drv1_Cmd"],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "--bus-control" in r.stderr and "loopback" in r.stderr
    r = subprocess.run(base + ["--bus-control", "tcp/127.0.0.1:1", "--timeout", "1", "inject", "stop",
                               "--message", "Drv1_Cmd"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 1 and "tcp/127.0.0.1:1" in r.stderr


def test_make_fault_validation():
    with pytest.raises(FaultSpecError, match="'message'"):
        make_fault({"kind": "drop"})
    with pytest.raises(FaultSpecError, match="'prob'"):
        make_fault({"kind": "drop", "message": "Drv1_Cmd", "prob": 1.5})
    with pytest.raises(FaultSpecError, match="no CRC"):
        make_fault({"kind": "bad_crc", "message": "DcBus_Status"})
    with pytest.raises(FaultSpecError, match="'value'"):
        make_fault({"kind": "stuck", "message": "Helm_Cmd", "signal": "Az1Ref", "value": float("nan")})
    # SOC is 0..1 on CAN (beips_hil.dbc): 50 (a percentage) would be clamped on every frame, not injected
    with pytest.raises(FaultSpecError, match=r"outside Batt_Status.SOC's DBC range 0..1"):
        make_fault({"kind": "stuck", "message": "Batt_Status", "signal": "SOC", "value": 50})
    assert make_fault({"kind": "stuck", "message": "Batt_Status", "signal": "SOC", "value": 0.5}).value == 0.5
    assert FaultInjector().submit({"op": "warp"})["ok"] is False


@pytest.mark.slow
def test_daq_rest_bus_percentages_use_the_drive_ratings():
    """The thesis DAQ messages on the rest bus (engines = the two motors, thrusters = azimuth units): load in %
    of the 250 kW rating (Table 25/27), throttle/thrust in % of the 0-2250 rpm range (Table 25), propeller
    speed in % of its 464 rpm maximum (ch. 3.3.1.1), as decoded from the frames the plant sends."""
    r = Rig(profile="LP1", soc0=0.9)
    try:
        r.run(30.0)
        o, s = r.out, r.node.sample
        eng = r.status("Eng1_Signals")
        thr = r.status("Thrust2_Signals")
        assert eng["Eng1_Load"] == pytest.approx(max(o.drives[0].p_mech, 0.0) / 250e3 * 100.0, abs=0.5)
        assert eng["Eng1_Throt"] == pytest.approx(s.speed_ref_rpm[0] / 2250.0 * 100.0, abs=0.4)
        assert thr["Thrst_Per"] == pytest.approx(s.speed_ref_rpm[1] / 2250.0 * 100.0, abs=1.0)
        assert thr["Prop_Spd"] == pytest.approx(abs(o.ship.prop_speed_rpm[1]) / 464.0 * 100.0, abs=1.0)
        assert eng["Eng1_Load"] > 10.0          # transit: a real load, not a zero that matches anything
    finally:
        r.close()


@pytest.mark.slow
def test_summary_counts_converter_switches():
    """The run summary's converter_switches counts the cut-ins and cut-outs of the second converter (the
    offline runner's definition), here seen independently in the grid outputs step by step."""
    r = Rig(profile="LP1", soc0=1.0)
    try:
        seen, prev = 0, None
        for _ in range(int(150.0 / r.node.dt)):
            r.step()
            n = r.out.grid.n_active
            seen += prev is not None and {n, prev} == {1, 2}
            prev = n
        assert seen >= 2                    # LP1's ramp-up cuts the second converter in and out
        assert r.node.summary()["converter_switches"] == seen
    finally:
        r.close()


@pytest.mark.slow
def test_converter_trip_under_load_recovers_when_commands_return():
    """Conv_Cmd lost for 3 s at full transit load (both converters on): the converters hold the bus, trip
    after the 1 s converter timeout (the bus collapses), and when the same controller's commands come
    back the converters restart and the bus is at 750 V again within a second."""
    r = Rig(profile="LP1", soc0=0.9)
    try:
        r.run_to(100.0)
        assert r.out.grid.n_active == 2 and abs(r.out.grid.v_bus - 750.0) < 5.0
        r.inj.add("stop", message="Conv_Cmd", duration=3.0)
        r.run_to(102.0)
        assert r.node.commands.conv_tripped and r.out.grid.v_bus < 600.0          # safe state reached
        r.run_to(104.0)                                                   # commands back at 103 s
        assert not r.node.commands.conv_tripped and abs(r.out.grid.v_bus - 750.0) < 5.0
    finally:
        r.close()
