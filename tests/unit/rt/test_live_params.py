"""Live parameters (rt/nodes/plant/live_params.py, `beips param`): every key reaches the running physics from the
next step, checked against the schema and its range, refused whole otherwise, and each change is logged
(fault log, summary params, the CAN log's side file)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from plant.klitsa import KlitsaPlant, PlantIn
from plant.params import load
from rt.nodes.plant.live_params import EVENTS_FILE, LIVE, LiveParamError, LiveParams, _attr, check

DT = 0.01


def _live(soc0=0.5):
    p = load("klitsa")
    plant = KlitsaPlant(p, soc0=soc0)
    return plant, LiveParams(plant, p)


def _set(live, t=0.0, **changes):
    res = live.command({"op": "param", "set": {k.replace("__", "."): v for k, v in changes.items()}}, t)
    assert res["ok"], res
    live.apply_pending(t)


def test_every_key_writes_attributes_the_running_plant_has_and_starts_in_range():
    plant, live = _live()
    for e in LIVE.values():
        for w in e.writes:
            if not w.startswith("PlantIn."):
                _attr(plant, w)                      # raises if plant/ renamed it
        v = live.values[e.key]
        assert (e.lo < v if e.lo_open else e.lo <= v) and v <= e.hi, (e.key, v, e.range_text())
        assert e.why and live.sources[e.key]


def test_lower_charger_p_max_limits_the_charge_current_to_p_max_over_v_then_chg_trip_opens():
    """Thesis Table 29: the charger delivers min(i_max, p_max / V). With p_max cut to 1 MW live, the charge
    current settles at 1 MW / v_batt; a charger over-current trip set live below it then opens the contactors."""
    plant, live = _live(soc0=0.5)
    inp = PlantIn(shore_connected=True, charger_contactor_req=True, charger_i_ref=5000.0, charger_v_limit=630.0,
                  conv_enable=(False, False))
    _set(live, charger__p_max=1.0e6)
    for _ in range(400):                       # 0.5 s contactor closing + 8 tau_i of the 0.5 s current lag
        o = plant.step(DT, inp)
    i, v = o.charger.i_out, o.battery.v_term
    assert i == pytest.approx(1.0e6 / v, rel=0.01)          # the power rating binds, not the 5000 A
    assert o.charger.power_limited and i < 5000.0
    _set(live, t=4.0, protection__chg_i_trip=0.5 * i)
    for _ in range(10):
        o = plant.step(DT, inp)
    assert o.protection.charger_trip and o.charger.i_out == 0.0


def test_higher_hotel_load_raises_the_dc_hotel_power_by_delta_over_eta():
    """Through the plant node: hotel.load_scale 1 -> 2 adds the profile's hotel demand once more on the AC
    side, so the DC side rises by hotel_kw / eta_islanding (thesis ch. 5.2.5, 93 %) at the next step."""
    from rt.bus.urls import open_bus
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    bus = open_bus("virtual:live-hotel")
    node = PlantNode(bus, PlantNodeConfig(mode="realtime", progress=False, control=False))
    try:
        node.apply_commands()
        node.physics_step()
        p0, ac = node.plant.out.islanding.p_dc, node.sample.hotel_kw * 1e3
        res = node.live.command({"op": "param", "set": {"hotel.load_scale": 2}}, node.t)
        assert res["ok"] and res["params"][0]["pending"] == 2
        assert node.plant.out.islanding.p_dc == p0                     # not before the next step
        node.apply_commands()
        node.physics_step()
        assert node.plant.out.islanding.p_dc - p0 == pytest.approx(ac / 0.93, rel=1e-6)
        node.live.command({"op": "param", "set": {"hotel.eta_islanding": 0.8}}, node.t)
        node.apply_commands()
        node.physics_step()
        assert node.plant.out.islanding.p_dc == pytest.approx(2 * node.sample.hotel_kw * 1e3 / 0.8, rel=1e-6)
        ch = node.summary()["params"]["changed"]
        assert ch["hotel.load_scale"]["value"] == 2 and ch["hotel.load_scale"]["base"] == 1
        assert ch["hotel.eta_islanding"]["source"].startswith("live: beips param set at t = ")
        assert any("param set hotel.load_scale=2 (was 1" in line for line in node.fault_log)
        assert ch["hotel.eta_islanding"]["base"] == 0.93 and node.params.hotel.eta_islanding == 0.8
    finally:
        node.close()
        bus.shutdown()


def test_converter_rating_current_and_drive_limits_reach_the_models():
    plant, live = _live()
    c = plant.grid.conv1
    eta_half = c.efficiency(150e3)                         # the per-unit loss curve at capacity factor 0.5
    _set(live, converter__p_rated=200e3, environment__current_speed=0.5, environment__current_dir_deg=90,
         drive__I_peak=600, drive__I_cont=400)
    for conv in (plant.grid.conv1, plant.grid.conv2):
        assert conv.limits(630.0, 3000.0, 7000.0)[1] == pytest.approx(200e3)       # the rating caps boost
        assert conv.efficiency(100e3) == pytest.approx(eta_half, rel=1e-9)          # same cf -> same eta
    h = plant.ship.hull
    assert h.cur_n == pytest.approx(0.0, abs=1e-12) and h.cur_e == pytest.approx(0.5)  # flowing toward east
    assert [d.I_peak for d in plant.drives] == [600, 600] and [d.I_cont for d in plant.drives] == [400, 400]


@pytest.mark.parametrize("changes,words", [
    ({"charger.p_max": 9e6}, ["charger.p_max", "(0, 4.41e+06] W"]),
    ({"charger.p_max": -1}, ["charger.p_max", "> 0"]),
    ({"hotel.eta_islanding": 1.2}, ["hotel.eta_islanding", "[0.5, 1]"]),
    ({"charger.pmax": 1e6}, ["did you mean 'charger.p_max'"]),
    ({"battery.n_parallel": 10}, ["not a live parameter"]),              # structural
    ({"drive.I_cont": 950}, ["drive.I_cont = 950", "at most drive.I_peak = 900"]),
    ({"protection.bus_v_uv_trip": 750, "protection.bus_v_ov_trip": 750}, ["below protection.bus_v_ov_trip"]),
    ({"charger.p_max": 1e6, "charger.i_max": math.inf}, ["charger.i_max", "finite"]),
])
def test_refused_whole_with_key_and_range(changes, words):
    plant, live = _live()
    res = live.command({"op": "param", "set": changes}, 1.0)
    assert not res["ok"] and res["refused"] and all(w in res["error"] for w in words), res
    live.apply_pending(1.0)
    assert plant.charger.p_max == 2.76e6 and live.values["charger.p_max"] == 2.76e6 and live.log == []


def test_check_is_the_same_for_the_cli():
    assert check("charger.i_max", 3000, 5000.0) == 3000.0
    with pytest.raises(LiveParamError, match=r"charger.i_max = 8000 outside \(0, 7000\] A"):
        check("charger.i_max", 8000, 5000.0)


def test_side_file_lines_carry_the_can_log_timestamp(tmp_path):
    plant, live = _live()
    live.events_path = tmp_path / EVENTS_FILE
    live.can_time = lambda t: 1.7e9 + t                    # the CAN log's epoch + sim time (lockstep)
    _set(live, t=12.5, charger__i_max=3000)
    live.note_helm({"op": "helm", "set": {"Drv1SpeedRef": 900}}, {"ok": True, "override": {"Drv1SpeedRef": 900}}, 13.0)
    lines = [json.loads(x) for x in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert lines[0] == {"t": 12.5, "timestamp": 1.7e9 + 12.5, "kind": "param", "key": "charger.i_max",
                        "value": 3000.0, "old": 5000.0, "unit": "A"}
    assert lines[1]["kind"] == "helm" and lines[1]["set"] == {"Drv1SpeedRef": 900}


@pytest.mark.parametrize("argv,words", [
    (["set", "charger.p_max=9e6"], ["beips param: charger.p_max", "(0, 4.41e+06] W"]),
    (["set", "charger.pmax=1"], ["did you mean 'charger.p_max'"]),
    (["set", "charger.p_max"], ["expected KEY=NUMBER"]),
    (["get", "charger.pmax"], ["did you mean 'charger.p_max'"]),
])
def test_cli_refuses_before_connecting(capsys, argv, words):
    from rt.cli import main
    rc = main(["param", "--wait", "0", "--bus-control", "tcp/127.0.0.1:9", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and all(w in err for w in words) and len(err.splitlines()) == 1, err


def test_the_manual_lists_every_live_key_with_its_range():
    text = (Path(__file__).resolve().parents[3] / "docs" / "running.md").read_text()
    rows = {ln.split("|")[1].strip().strip("`"): ln.split("|")[3].strip() for ln in text.splitlines()
            if ln.startswith("| `")}
    assert {k: rows.get(k) for k in LIVE} == {k: e.range_text() for k, e in LIVE.items()}
