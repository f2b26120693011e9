"""`beips run` refuses what one of its processes would refuse before it starts anything (one line, exit status
2), takes --join-timeout to the plant, and says how an --external ECU connects (the printed lines and the
--connect-file). In this process: the unit lane's guard fails the test if anything starts a process."""
from __future__ import annotations

import json

import pytest

from rt.bench import launcher
from rt.bus.urls import parse_bus_url
from rt.config.processes import RunConfig


def _run(capsys, *argv: str) -> tuple[int, str]:
    from rt.cli import main
    rc = main(["run", *argv])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("argv, says", [
    (("--bus", "zenoh:x?bogus=1"), "--bus: unknown zenoh option 'bogus'"),
    (("--bus", "zenoh:bench?accept_frm=PLANT"), "did you mean"),
    (("--bus", "zenoh:bench?connect=tcp/10.0.0.1:7447"), "not on loopback"),
    (("--bus", "nosuchcan:0"), "unknown CAN interface"),
    (("--connect-file", "c.json"), "give --external NODE too"),
    (("--external", "CONV_CTRL", "--connect-file", "/no/such/dir/c.json"), "no such directory"),
    (("--join-timeout", "0"), "--join-timeout"),
    (("--external", "CONV_CTL"), "unknown --external node"),
    (("--params", "no_such_vessel"), "--params"),
])
def test_refused_before_anything_starts(tmp_path, capsys, argv, says):
    record = tmp_path / "record"
    rc, err = _run(capsys, "--record", str(record), *argv)
    assert rc == 2
    assert says.lower() in err.lower(), err
    assert err.count("\n") == 1 and err.startswith("beips run: "), err
    assert not record.exists()


def test_join_timeout_reaches_the_plant():
    cfg = RunConfig(join_timeout=7.0)
    argv = cfg.plant_config("zenoh:bench", __import__("pathlib").Path("r")).to_argv()
    assert argv[argv.index("--join-timeout") + 1] == "7.0"
    assert "--join-timeout" not in RunConfig().plant_config("zenoh:bench", __import__("pathlib").Path("r")).to_argv()


def test_the_connection_of_an_external_ecu():
    node_url = "zenoh:bench?connect=tcp/127.0.0.1:40213"
    info = launcher.external_connections(RunConfig(external=("CONV_CTRL",)), node_url)["CONV_CTRL"]
    assert info["tag"] == "CONV_CTRL" and info["accept_from"] == ["PLANT"]
    assert info["bus"] == f"{node_url}&tag=CONV_CTRL&accept_from=PLANT"
    assert info["can_bus"] == {"interface": "zenoh", "channel": "bench", "connect": ["tcp/127.0.0.1:40213"],
                               "tag": "CONV_CTRL", "accept_from": ["PLANT"]}
    assert parse_bus_url(info["bus"]).kwargs() == info["can_bus"]
    both = launcher.external_connections(RunConfig(external=("CHG_CTRL", "HELM")), node_url)
    assert both["CHG_CTRL"]["accept_from"] == ["PLANT", "HELM"]      # the helm's frames come from HELM then
    assert both["HELM"]["accept_from"] is None
    own = launcher.external_connections(RunConfig(bus="socketcan:vcan0", external=("DRV1_CTRL",)),
                                        "socketcan:vcan0")["DRV1_CTRL"]
    assert own["bus"] == "socketcan:vcan0" and own["tag"] is None
    assert own["can_bus"] == {"interface": "socketcan", "channel": "vcan0"}


def test_the_connect_file(tmp_path):
    info = launcher.external_connections(RunConfig(external=("CONV_CTRL",)), "zenoh:bench?connect=tcp/127.0.0.1:1")
    path = tmp_path / "connect.json"
    launcher.write_connect_file(path, info, tmp_path / "rec")
    doc = json.loads(path.read_text())
    assert doc == {"version": 1, "record": str(tmp_path / "rec"), "nodes": json.loads(json.dumps(info))}
    assert not list(tmp_path.glob("*.tmp"))


def test_the_printed_lines_name_accept_from():
    out = []
    la = launcher.Launcher.__new__(launcher.Launcher)
    la.cfg, la.echo, la.record = RunConfig(external=("CONV_CTRL",), rt_priority=0), out.append, None
    la.say_external("zenoh:bench?connect=tcp/127.0.0.1:40213")
    text = "\n".join(out)
    assert ('can.Bus(interface="zenoh", channel="bench", connect=["tcp/127.0.0.1:40213"], tag="CONV_CTRL", '
            'accept_from=["PLANT"])') in text
    assert "python examples/ecu_converter.py --channel bench --connect tcp/127.0.0.1:40213 --tag CONV_CTRL" in text
