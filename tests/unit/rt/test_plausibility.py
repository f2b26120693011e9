"""Receive-side plausibility supervision (rt/nodes/ctrl/plausibility.py, rules rt/nodes/ctrl/plausibility.toml, wired into
rt/nodes/ctrl/node.py): unit tests per rule kind with limits derived here from physics and the parameter file,
then end-to-end on the in-process rig (rt/bench/inprocess.py): stuck / offset / noise injected on a status
signal are detected (the right counter), the controller goes to its safe state (Fault in the ack), and
recovers once the fault is cleared; clean runs give no detection."""
from __future__ import annotations

import math
import timeit
import tomllib
from pathlib import Path

import pytest

from rt.bench.inprocess import InProcessBench as Rig
from plant.params import load
from rt.nodes.ctrl.node import ControllerNode
from rt.nodes.ctrl.plausibility import (DEFAULT_RULES, PlausibilityMonitor, RuleError, load_rules)

P = load("klitsa")
RPM = 30.0 / math.pi
DRIVE_IN = ("Helm_Cmd", "Drv1_Status", "DcBus_Status")
CHG_IN = ("Batt_Status", "Chg_Status", "Helm_ShoreCmd")


def rules_by_id(message):
    rules, _ = load_rules()
    return {r.id: r for r in rules if r.message == message}


# ------------------------------------------------------------------------------------------ rule file
def test_every_limit_has_a_source_and_unit():
    data = tomllib.loads(DEFAULT_RULES.read_text())
    assert "source" in data["recover_s"]
    n = 0
    for r in data["rule"]:
        for k, v in r.items():
            if isinstance(v, dict):
                assert v.get("source") and "unit" in v, (r["signal"], k)
                n += 1
    assert n >= 20


def test_malformed_rule_file_names_the_rule(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('recover_s = { value = 0.5, unit = "s", source = "x" }\n[[rule]]\nkind = "rate"\n'
                 'signal = "Drv1_Status.Speed"\nmax_rate = 3.0\nquant = { value = 1, unit = "rpm", source = "x" }\n')
    with pytest.raises(RuleError, match=r"bad.toml: rule 1 .*max_rate"):
        load_rules(f)


def test_derived_limits_from_the_parameter_file():
    """Recompute the derived limits independently from the physics."""
    r = rules_by_id("Drv1_Status")["rate:Speed"]
    jm, jp, n = P.drive.J_motor, P.drivetrain.J_prop, P.drivetrain.gear_ratio
    jeq = jm + jp / n ** 2                                     # 2.0 + 11.6 / 3.882^2 = 2.77 kg m2
    assert jeq == pytest.approx(P.ctrl_drive.J_design, abs=0.01)
    # clutch open: peak torque (3500 Nm) + damping over the rotor alone is the fastest the motor can turn
    # (propeller torque is loaded onto the larger engaged inertia, which gives less): rpm/s
    w_knee = 167.4 * n * math.pi / 30.0
    t_damp = 28e3 / w_knee + 16.6 / n ** 2 * 2250 * math.pi / 30.0
    a_open = (3500.0 + t_damp) / jm * RPM
    a_eng = (3500.0 + t_damp + 250e3 / (464 * math.pi / 30) / n) / jeq * RPM
    assert a_open > a_eng
    assert r.max_rate == pytest.approx(1.25 * a_open, rel=1e-9)
    assert r.relax_extra == pytest.approx((jeq - jm) / jeq * 2250.0, rel=1e-9)       # ~625 rpm
    b = rules_by_id("Batt_Status")
    # Table 15 Resr 0.04779..0.05714 ohm per module, pack 3 series / 20 (or 19) parallel
    lo, hi = 0.04779 * 3 / 20, 0.05714 * 3 / 19
    assert b["rate:Vbatt+Ibatt"].gain == pytest.approx((lo + hi) / 2, rel=1e-6)
    assert b["rate:Vbatt+Ibatt"].gain_tol == pytest.approx(1.5 * (hi - lo) / 2, rel=1e-6)
    assert b["rate:SOC"].max_rate == pytest.approx(1.5 * 7.0 / 3600.0)              # 7C for 1 h = 7 SOC/h


# ------------------------------------------------------------------------------------------ rate
def _feed(mon, samples):
    return sum(mon.observe(m, s, t) for t, m, s in samples)


def test_rate_rule_speed_physical_ramp_passes_spike_fails():
    mon = PlausibilityMonitor.for_inputs(DRIVE_IN)
    a = 3500.0 / P.drive.J_motor * RPM          # peak torque on the bare rotor, rpm/s (no damping)
    ok = [(k * 0.01, "Drv1_Status", {"Speed": 600.0 + a * k * 0.01}) for k in range(20)]
    assert _feed(mon, ok) == 0
    # a 350 rpm jump in 10 ms needs 3.7x the peak acceleration
    assert mon.observe("Drv1_Status", {"Speed": ok[-1][2]["Speed"] + a * 0.01 + 350.0}, 0.20) == 1
    assert mon.counts == {"Drv1_Status": {"rate:Speed": 1}}
    assert mon.implausible(0.2) == ["Drv1_Status"]


def test_rate_rule_clutch_lock_relaxation():
    """A clutch lock (momentum conserved) steps the motor speed; allowed only right after DISENGAGE."""
    jm, jeq = P.drive.J_motor, P.drive.J_motor + P.drivetrain.J_prop / P.drivetrain.gear_ratio ** 2
    step = (jeq - jm) / jeq * 1500.0              # motor at 1500 rpm locks onto a propeller at rest
    for clutch, fired in ((0, 0), (1, 1)):
        mon = PlausibilityMonitor.for_inputs(DRIVE_IN)
        mon.observe("Drv1_Status", {"Speed": 1500.0}, 1.00)
        mon.observe("Helm_Cmd", {"Clutch1": clutch}, 1.00)
        assert mon.observe("Drv1_Status", {"Speed": 1500.0 - step}, 1.01) == fired
        mon.observe("Drv1_Status", {"Speed": 1500.0 - step}, 1.30)
        assert mon.observe("Drv1_Status", {"Speed": 1500.0 - 2 * step}, 1.31) == 1    # window over


def test_rate_rule_battery_voltage_follows_r0_current_steps():
    """v = OCV - R0 i: a 5C charge-current step moves v by R0 x 5000 A (~40 V) - plausible; the same
    voltage step without the current, or a current step without the voltage, is not."""
    r0 = 0.05297 * 3 / 20                 # Table 15 Resr at SOC 0.534, pack
    ocv = 183.4 * 3
    mon = PlausibilityMonitor.for_inputs(CHG_IN)
    t, i = 0.0, 200.0
    seq = []
    for k in range(30):
        i = 200.0 if k < 10 else max(-5000.0, i - 1500.0)      # 200 A discharge -> 5C charge in 4 steps
        seq.append((t, "Batt_Status", {"Vbatt": ocv - r0 * i, "Ibatt": i, "SOC": 0.534}))
        t += 0.02
    assert _feed(mon, seq) == 0
    assert mon.observe("Batt_Status", {"Vbatt": ocv - r0 * i + 3.0, "Ibatt": i, "SOC": 0.534}, t) == 1   # offset
    mon2 = PlausibilityMonitor.for_inputs(CHG_IN)
    _feed(mon2, seq)
    assert mon2.observe("Batt_Status", {"Vbatt": ocv - r0 * i, "Ibatt": i + 400.0, "SOC": 0.534}, t) >= 1
    assert "rate:Vbatt+Ibatt" in mon2.counts["Batt_Status"]


# ------------------------------------------------------------------------------------------ pair / stuck
def test_pair_rule_order_independent_and_optional():
    mon = PlausibilityMonitor.for_inputs(DRIVE_IN)
    assert mon.extra_messages == ("Eng1_Signals",)
    # engine message first, drive status of the same instant second (and vice versa): agree -> nothing
    for k in range(10):
        t = 0.1 * k
        first = k % 2
        a = ("Eng1_Signals", {"Eng1_Speed": 700.0 + k}, t)
        b = ("Drv1_Status", {"Speed": 700.0 + k}, t)
        for m, s, tt in ((a, b) if first else (b, a)):
            assert mon.observe(m, s, tt) == 0
    # the unsigned engine speed is the clamped motor speed
    mon.observe("Drv1_Status", {"Speed": -0.5}, 1.0)
    assert mon.observe("Eng1_Signals", {"Eng1_Speed": 0.0}, 1.0) == 0
    # 5 rpm apart: offset
    mon.observe("Drv1_Status", {"Speed": 805.0}, 1.1)
    assert mon.observe("Eng1_Signals", {"Eng1_Speed": 800.0}, 1.1) == 1
    assert mon.counts["Drv1_Status"] == {"pair:Speed~Eng1_Signals.Eng1_Speed": 1}
    # no engine message at all: the rule never runs
    mon3 = PlausibilityMonitor.for_inputs(DRIVE_IN)
    assert _feed(mon3, [(0.01 * k, "Drv1_Status", {"Speed": 700.0 + 5 * k}) for k in range(50)]) == 0


def test_pair_rule_condition_contactor():
    mon = PlausibilityMonitor.for_inputs(CHG_IN)
    mon.observe("Batt_Status", {"Vbatt": 590.0, "Ibatt": 0.0, "SOC": 0.6}, 0.0)
    assert mon.observe("Chg_Status", {"VOut": 0.0, "ContactorClosed": 0}, 0.0) == 0     # open: no comparison
    assert mon.observe("Chg_Status", {"VOut": 585.0, "ContactorClosed": 1}, 0.0) == 1   # 5 V apart


def test_stuck_rule():
    mon = PlausibilityMonitor.for_inputs(DRIVE_IN)
    fired = 0
    for k in range(40):                       # speed frozen at 700 while the engine message ramps
        t = 0.01 * k
        fired += mon.observe("Drv1_Status", {"Speed": 700.0}, t)
        if k % 10 == 0:
            mon.observe("Eng1_Signals", {"Eng1_Speed": 700.0 + 0.8 * k}, t)
    c = mon.counts["Drv1_Status"]
    assert c.get("stuck:Speed~Eng1_Speed", 0) >= 1
    # legitimately constant speed with a constant partner: nothing
    mon2 = PlausibilityMonitor.for_inputs(DRIVE_IN)
    for k in range(100):
        mon2.observe("Drv1_Status", {"Speed": 650.0}, 0.01 * k)
        if k % 10 == 0:
            mon2.observe("Eng1_Signals", {"Eng1_Speed": 650.0}, 0.01 * k)
    assert mon2.detections == 0


def test_recovery_hysteresis():
    mon = PlausibilityMonitor.for_inputs(DRIVE_IN)
    rec = mon.recover_s
    mon.observe("Drv1_Status", {"Speed": 0.0}, 0.0)
    mon.observe("Drv1_Status", {"Speed": 2000.0}, 0.01)        # impossible step at t = 0.01
    assert mon.implausible(0.01) == ["Drv1_Status"]
    assert mon.implausible(0.01 + rec - 0.01) == ["Drv1_Status"]
    assert mon.implausible(0.01 + rec + 1e-6) == []


def test_cost_per_apply():
    """Added cost per frame (decode excluded) - the lockstep budget is ~1 ms per 10 ms step for all."""
    mon = PlausibilityMonitor.for_inputs(DRIVE_IN)
    s = {"Speed": 700.0, "Torque": 0.0, "Id": 0.0, "Iq": 0.0, "Idc": 0.0, "Fault": 0, "CmdTimeout": 0}
    t = [0.0]

    def one():
        t[0] += 0.01
        s["Speed"] = 700.0 + (t[0] % 1.0)
        mon.observe("Drv1_Status", s, t[0])
    n = 20000
    us = min(timeit.repeat(one, number=n, repeat=3)) / n * 1e6
    print(f"plausibility observe(Drv1_Status): {us:.2f} us")
    assert us < 30.0


# ------------------------------------------------------------------------------------------ node
def test_node_optional_partner_never_times_out():
    from rt.contract import registry
    node = ControllerNode(registry.by_node("DRV1_CTRL").make_adapter(), plausibility=True)
    assert "Eng1_Signals" not in node.inputs and node.codec.frame_id("Eng1_Signals") in node._id_input  # noqa: SLF001
    c = node.codec

    def frame(name, **sig):
        full = {x.name: 0 for x in c.db.get_message_by_name(name).signals if x.name not in ("Counter", "CRC")}
        return c.encode(name, {**full, **sig}, clamp=True)
    for k in range(5):
        t = 0.01 * k
        node.apply([frame("Drv1_Status", Speed=650.0), frame("DcBus_Status", Vdc=750.0),
                    frame("Helm_Cmd", Drv1SpeedRef=650, Clutch1=1)], t)
    assert node.invalid_inputs(0.04) == []           # no Eng1_Signals ever: still valid
    assert node.stats.redundant_frames == 0


# ------------------------------------------------------------------------------------------ rig (end to end)
def prig(**kw):
    r = Rig(**kw)
    for name, (cn, b) in list(r.ctrls.items()):
        r.ctrls[name] = (ControllerNode(cn.adapter, b, plausibility=True), b)
        b.set_filters(None)
    return r


@pytest.fixture
def rig():
    r = prig()
    yield r
    r.close()


def detections(r):
    return {n: cn.plausibility.detections for n, (cn, _) in r.ctrls.items()}


@pytest.mark.slow
def test_clean_lp1_ramp_up_and_converter_cut_in(rig):
    """LP1 from push-back through the ramp-up and the second converter's cut-in (~71 s): no detection."""
    act = set()
    rig.run_to(75.0, record=lambda r: act.add(r.status("DcBus_Status")["ConvActive"]) if r.node.k % 50 == 0 else None)
    assert act == {1, 2}                     # the cut-in happened in the window
    assert rig.ctrls["DRV1_CTRL"][0].stats.redundant_frames > 700
    assert detections(rig) == {n: 0 for n in rig.ctrls}
    assert all(cn.stats.fault_steps == 0 for cn, _ in rig.ctrls.values())


def _berth_clip(tmp_path) -> str:
    """LP1 from 1630 s (in berth, the rapid-charge request at 1637 s) shifted to t = 0."""
    src = Path(__file__).resolve().parents[3] / "plant" / "profiles" / "LP1.csv"
    lines = src.read_text().splitlines()
    hdr = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if not ln.startswith("#")]
    out, prev = [rows[0]], None
    for ln in rows[1:]:
        t = float(ln.split(",")[0])
        if t <= 1630.0:
            prev = ln
        elif t <= 1700.0:
            if prev is not None:
                out.append(",".join(["0.0"] + prev.split(",")[1:]))
                prev = None
            out.append(",".join([f"{t - 1630.0:.1f}"] + ln.split(",")[1:]))
    p = tmp_path / "berth_clip.csv"
    p.write_text("\n".join(hdr + out) + "\n")
    return str(p)


def test_clean_berth_rapid_charge_start_then_vbatt_offset(tmp_path):
    r = prig(profile=_berth_clip(tmp_path), soc0=0.6)
    try:
        r.run_to(12.0)                       # request at 7 s: contactor closes, current ramps to ~5C
        assert r.status("Batt_Status")["Ibatt"] < -4000.0
        assert detections(r) == {n: 0 for n in r.ctrls}
        chg = r.ctrls["CHG_CTRL"][0]
        assert not chg.last_fault and chg.last_commands["Chg_Cmd"]["ContactorReq"] == 1
        # offset on the battery voltage the charger switches CC -> CV on
        r.inj.add("offset", message="Batt_Status", signal="Vbatt", value=8.0, duration=1.0)
        r.run(0.5)
        c = chg.stats.implausible["Batt_Status"]
        assert c["rate:Vbatt+Ibatt"] >= 1                 # the onset step (the pair rule stops with the contactor)
        assert r.ctrls["CONV_CTRL"][0].stats.implausible["Batt_Status"]["rate:Vbatt+Ibatt"] >= 1
        assert chg.last_fault and "Batt_Status" in chg.last_invalid
        assert chg.last_commands["Chg_Cmd"]["ContactorReq"] == 0          # charger safe state
        assert r.node.ctrl_fault_acks.get("CHG_CTRL", 0) >= 3                   # Fault bit in the ack
        r.run(1.5)                                                               # cleared at 13 s
        assert not chg.last_fault
    finally:
        r.close()


def _drive_fault(rig, kind, value, t0):
    rig.run_to(t0)
    cn = rig.ctrls["DRV1_CTRL"][0]
    assert cn.plausibility.detections == 0 and not cn.last_fault
    if kind == "stuck":
        value = cn.latest["Drv1_Status"]["Speed"]          # frozen at the present value: only motion shows it
    rig.inj.add(kind, message="Drv1_Status", signal="Speed", value=value, seed=3, duration=1.5)
    safe, plant_off = [], []
    for _ in range(150):
        rig.step()
        safe.append(cn.last_commands["Drv1_Cmd"]["Enable"] == 0 and cn.last_fault)
        plant_off.append(not rig.node.inp.drive_enable[0])
    assert any(plant_off)                                     # the plant's inverter 1 was disabled
    return cn, safe


@pytest.mark.parametrize("kind,value,t0,rule", [
    ("stuck", None, 16.0, "stuck:Speed~Eng1_Speed"),        # during the LP1 ramp-up
    ("offset", 30.0, 2.0, "pair:Speed~Eng1_Signals.Eng1_Speed"),
    ("noise", 10.0, 2.0, "pair:Speed~Eng1_Signals.Eng1_Speed"),
])
def test_drive_speed_fault_detected_safe_and_recovered(rig, kind, value, t0, rule):
    cn, safe = _drive_fault(rig, kind, value, t0)
    assert cn.stats.implausible["Drv1_Status"][rule] >= 1
    first = safe.index(True)
    assert first <= 30                                        # detected within 0.3 s
    assert sum(safe[first:]) / len(safe[first:]) > 0.6        # mostly in the safe state while faulty
    assert rig.node.ctrl_fault_acks["DRV1_CTRL"] >= 10        # the plant/telemetry saw the Fault bit
    other = rig.ctrls["DRV2_CTRL"][0]
    assert other.plausibility.detections == 0 and other.stats.fault_steps == 0
    rig.run(2.0)                                              # cleared at t0 + 1.5 s
    assert not cn.last_fault and cn.last_commands["Drv1_Cmd"]["Enable"] == 1
    assert rig.node.inp.drive_enable[0]
    assert "Drv1_Status" not in cn.plausibility.implausible(rig.node.t)


def test_rate_rule_uses_the_sender_cycle_for_bunched_frames():
    """Real time: frames of a 10 ms message can arrive bunched (same receive time after a scheduler
    stall); the change between them is still one sender cycle's worth, so a physically possible step must
    not be flagged - while a step beyond one cycle's physics still is."""
    from rt.nodes.ctrl.plausibility import load_rules
    rules = load_rules()[0]
    r = next(x for x in rules if x.kind == "rate" and x.message == "Drv1_Status" and x.signal == "Speed")
    assert r.min_dt == pytest.approx(0.010)             # Drv1_Status GenMsgCycleTime 10 ms (DBC)
    max_step = r.max_rate * 0.010                       # what one 10 ms cycle can do physically
    assert r.on("Drv1_Status", {"Speed": 1000.0}, 5.000) is None
    assert r.on("Drv1_Status", {"Speed": 1000.0 + 0.5 * max_step}, 5.000) is None    # same arrival time
    assert r.on("Drv1_Status", {"Speed": 1000.0 + 0.5 * max_step + 3 * max_step}, 5.0001) is not None


@pytest.mark.parametrize("mode, fires", [(2, False), (1, True)])
def test_stuck_vbatt_is_expected_in_cv(mode, fires):
    """In CV (thesis ch. 5.2.4) the charger holds the terminal at 630 V while the current decays: Vbatt
    bit-identical while Ibatt moves by hundreds of amperes is the physics, not a stuck sensor. In CC the
    same pattern cannot happen (R0 x 50 A > 0.36 V = 18 bits) and is flagged."""
    mon = PlausibilityMonitor.for_inputs(CHG_IN)
    fired = 0
    for k in range(100):                       # 2 s of 20 ms Batt_Status, Chg_Status every 100 ms
        t = 0.02 * k
        if k % 5 == 0:
            mon.observe("Chg_Status", {"VOut": 630.0, "ContactorClosed": 1, "Mode": mode}, t)
        fired += mon.observe("Batt_Status", {"Vbatt": 630.0, "Ibatt": -4000.0 + 20.0 * k, "SOC": 0.9}, t)
    assert (mon.counts.get("Batt_Status", {}).get("stuck:Vbatt~Ibatt", 0) > 0) is fires, mon.counts
