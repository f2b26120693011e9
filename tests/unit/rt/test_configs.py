"""The process configurations (rt/config/processes.py, rt/config/processes.py, rt/bench/launcher.py): a
configuration's `to_argv()` parsed by the real `beips` parser gives the configuration back; bad values
are one-line `beips CMD: ...` errors with exit status 2; the launcher's node command lines are the
`to_argv()` of their configurations."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from rt.cli import build_parser, main
from rt.contract import registry
from rt.base.check import ConfigError
from rt.config.processes import CtrlConfig
from rt.config.processes import PlantNodeConfig

PARSER = build_parser()


def parse(argv):
    return PARSER.parse_args(argv)


SCENARIO = str(Path(__file__).resolve().parents[3] / "examples" / "drive1_trip.toml")   # a real one: it is read
PLANTS = [
    dict(profile="LP2", until=12.5, soc0=0.8, damping="linear", record_dir="/tmp/rec", print_summary=False),
    dict(mode="realtime", dt=0.002, speed=3.0, damping="coulomb", gc="freeze", cpus=(0, 1), lock_memory=True, overrun_policy="skip",
         rt_priority=7, progress=False),
    dict(bus="zenoh:bench?listen=tcp/127.0.0.1:7447&tag=PLANT", external=("DRV1_CTRL", "HELM"), dynamics="1dof",
         ack_timeout_s=9.0, join_timeout_s=30.0, wait_log_s=120.0, faults=SCENARIO, log_epoch=1766102400.0, dt=0.005),
]


@pytest.mark.parametrize("fields", PLANTS)
def test_plant_config_round_trips_through_its_argv(fields):
    cfg = PlantNodeConfig.for_command(**fields)
    argv = cfg.to_argv()
    assert argv[0] == "plant"
    back = PlantNodeConfig.from_args(parse(argv))
    assert back == cfg
    for f, v in fields.items():                  # and carries what was asked, not only the defaults
        assert getattr(back, f) == v


def test_plant_config_for_command_is_the_command_lines_defaults():
    cfg = PlantNodeConfig.for_command()
    assert cfg.to_argv() == ["plant"]
    assert cfg.join_timeout_s == 300.0 and PlantNodeConfig().join_timeout_s == 60.0   # the help text's 300
    rt = PlantNodeConfig.for_command(mode="realtime")
    assert cfg.dt == 0.01 and rt.dt == 0.001 and rt.to_argv() == ["plant", "--mode", "realtime"]


def test_plant_config_refuses_an_argv_for_what_no_option_carries():
    with pytest.raises(ConfigError, match="conv_trip_s"):
        PlantNodeConfig.for_command(conv_trip_s=2.0).to_argv()
    with pytest.raises(ConfigError, match="3dof"):
        PlantNodeConfig.for_command(dynamics="3dof").to_argv()


CTRLS = [
    dict(kind="converter", bus="zenoh:bench?connect=tcp/127.0.0.1:7447&tag=CONV_CTRL", mode="lockstep", quiet=True),
    dict(kind="drive", drive=2, mode="realtime", speed=10.0, duration=5.0, ack=False, rt_priority=10,
         params="klitsa", wait_peers=3.0),
    dict(kind="charger", timeout=2.0, start_timeout=30.0, plausibility=False),
]


@pytest.mark.parametrize("fields", CTRLS)
def test_ctrl_config_round_trips_through_its_argv(fields):
    cfg = CtrlConfig(**fields)
    back = CtrlConfig.from_args(parse(cfg.to_argv()))
    assert back == cfg
    assert back.spec.node == {"converter": "CONV_CTRL", "drive": "DRV2_CTRL", "charger": "CHG_CTRL"}[cfg.kind]


@pytest.mark.parametrize("argv, message", [
    (["plant", "--external", "FOO"], "beips plant: unknown --external node(s) ['FOO']"),
    (["plant", "--rate", "0.5"], "beips plant: --rate 0.5 Hz: must be >= 1 Hz and <= 10000 Hz"),
    (["plant", "--cpus", "a,b"], "beips plant: --cpus 'a,b': give CPU numbers"),
    (["plant", "--gc", "freeze"], "beips plant: --gc, --mlock and --cpus apply to the real-time loop"),
    (["plant", "--rt-priority", "100"], "beips plant: --rt-priority 100 outside 0..99"),
    (["ctrl", "drive", "--rt-priority", "-1"], "beips ctrl: --rt-priority -1: must be >= 0"),
    (["run", "--rt-priority", "100"], "beips run: --rt-priority 100 outside 0..99"),
    (["run", "--external", "DRV9_CTRL"], "beips run: unknown --external node(s) ['DRV9_CTRL']"),
])
def test_a_bad_value_is_one_line_and_exit_status_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1


def test_validate_checks_the_declared_choices():
    with pytest.raises(ConfigError, match="--overrun 'later'"):
        dataclasses.replace(PlantNodeConfig.for_command(), overrun_policy="later").validate()
    with pytest.raises(ConfigError, match="--mode 'fast'"):
        CtrlConfig("drive", mode="fast").validate()


class _Recorder:
    """Stands in for the launcher's Supervisor: records what it is asked to start."""

    def __init__(self):
        self.procs = {}
        self.started = {}

    def start(self, name, argv, **kw):
        self.started[name] = argv


def test_the_launcher_starts_its_nodes_with_their_configurations_argv(tmp_path, monkeypatch):
    from rt.bench import launcher
    from rt.config import processes
    from rt.bench.supervisor import beips_argv
    monkeypatch.setattr(launcher.time, "sleep", lambda s: None)
    cfg = processes.RunConfig(profile="LP2", until=10.0, rate=200.0, external=("DRV2_CTRL",), telemetry=False,
                             record=str(tmp_path / "rec"), rt_priority=3, progress=False)
    la = launcher.Launcher(cfg, echo=lambda *a: None)
    la.sup = _Recorder()
    la.start()
    started = la.sup.started
    assert set(started) == {"PLANT", "CONV_CTRL", "CHG_CTRL", "DRV1_CTRL"}
    plant = PlantNodeConfig.from_args(parse(started["PLANT"][3:]))
    assert started["PLANT"] == beips_argv(*plant.to_argv())
    assert (plant.profile, plant.until, plant.dt, plant.external, plant.rt_priority) == ("LP2", 10.0, 0.005,
                                                                                         ("DRV2_CTRL",), 3)
    assert plant.record_dir == str(tmp_path / "rec") and not plant.print_summary and not plant.progress
    assert plant.join_timeout_s == 300.0 and plant.bus == la.plant_url      # `beips plant`'s default
    for node in ("CONV_CTRL", "CHG_CTRL", "DRV1_CTRL"):
        ctrl = CtrlConfig.from_args(parse(started[node][3:]))
        assert started[node] == beips_argv(*ctrl.to_argv())
        assert ctrl.spec is registry.by_node(node)
        assert (ctrl.mode, ctrl.quiet, ctrl.rt_priority) == ("lockstep", True, 3)
        assert ctrl.bus.startswith(la.node_url) and f"tag={node}" in ctrl.bus
