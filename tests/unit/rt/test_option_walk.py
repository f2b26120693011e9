"""Every number option of every `beips` command, walked with bad values: one line naming the option on
stderr, exit status 2, no traceback, nothing started. Zero is refused where the option is a duration,
rate, speed, time-out or a state of charge; a profile, record directory or bus that cannot be had is
refused before anything starts."""
from __future__ import annotations

import argparse
import signal

import pytest

from rt.cli import NEGATIVE_OK, build_parser, main

# what each command needs around the option under test (nothing that connects or waits): (before, after)
_FAULT = ["fault", "--wait", "0", "--bus-control", "tcp/127.0.0.1:9"]
BASE = {
    ("ctrl",): (["ctrl", "drive"], []),
    ("telemetry",): (["telemetry", "--bus", "virtual:walk", "--save", "/tmp/beips-walk.rrd"], []),
    ("gateway",): (["gateway", "--a", "virtual:walk-a", "--b", "virtual:walk-b"], []),
    ("fault",): (_FAULT, ["list"]),
    ("fault", "inject"): ([*_FAULT, "inject", "stuck"], []),
    ("fault", "clear"): ([*_FAULT, "clear"], []),
    ("helm",): (["helm", "--wait", "0", "--bus-control", "tcp/127.0.0.1:9"], ["get"]),
}
ZERO_REFUSED = {("run", "--speed"), ("run", "--rate"), ("run", "--until"), ("run", "--ack-timeout"), ("run", "--soc0"),
                ("sim", "--dt"), ("sim", "--until"), ("sim", "--soc0"),
                ("plant", "--rate"), ("plant", "--speed"), ("plant", "--until"), ("plant", "--soc0"),
                ("plant", "--ack-timeout"), ("plant", "--join-timeout"),
                ("ctrl", "--speed"), ("ctrl", "--timeout"), ("ctrl", "--start-timeout"), ("ctrl", "--duration"),
                ("telemetry", "--duration"), ("fault", "--timeout"), ("helm", "--timeout"),
                ("dbc", "--bitrate")}


def _options():
    def walk(parser, path):
        for a in parser._actions:                                  # noqa: SLF001
            if isinstance(a, argparse._SubParsersAction):          # noqa: SLF001
                for name, sp in a.choices.items():
                    yield from walk(sp, path + (name,))
            elif a.option_strings and a.type in (float, int) and not a.choices:
                yield path, a.option_strings[-1], a.type
    return list(walk(build_parser(), ()))


OPTIONS = _options()


def _argv(path, opt, value):
    before, after = BASE.get(path, (list(path), []))
    return [*before, opt, value, *after]


def _refused(capsys, argv, opt):
    def alarm(signum, frame):
        raise AssertionError(f"{' '.join(argv)} started instead of refusing")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(30)
    try:
        try:
            rc = main(argv)
        except SystemExit as exc:                                   # argparse's own refusal
            rc = exc.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    err = capsys.readouterr().err
    assert rc == 2, (argv, rc, err)
    assert "Traceback" not in err and "unrecognized" not in err and opt in err, (argv, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1].startswith("beips"), (argv, err)


@pytest.mark.parametrize("path,opt,typ", OPTIONS, ids=[f"{' '.join(p)} {o}" for p, o, _ in OPTIONS])
def test_not_a_number_and_negative_are_refused(capsys, path, opt, typ):
    _refused(capsys, _argv(path, opt, "nan"), opt)
    _refused(capsys, _argv(path, opt, "inf" if typ is float else "1.5x"), opt)
    if opt not in NEGATIVE_OK:
        _refused(capsys, _argv(path, opt, "-5"), opt)


@pytest.mark.parametrize("path,opt", sorted(ZERO_REFUSED), ids=[f"{p} {o}" for p, o in sorted(ZERO_REFUSED)])
def test_zero_is_refused_where_it_means_nothing(capsys, path, opt):
    _refused(capsys, _argv((path,), opt, "0"), opt)


@pytest.mark.parametrize("argv,opt", [
    (["run", "--profile", "LP9"], "--profile"),
    (["plant", "--profile", "/nonexistent/profile.csv"], "--profile"),
    (["run", "--record", "/proc/beips-no"], "--record"),
    (["plant", "--record", "/proc/beips-no"], "--record"),
    (["sim", "--out", "/proc/beips-no"], "--record"),
    (["run", "--soc0", "1.5"], "--soc0"),
    (["run", "--external", "DRV9_CTRL"], "--external"),
    (["run", "--rt-priority", "100"], "--rt-priority"),
    (["run", "--faults", "/nonexistent/faults.toml"], "--faults"),
    (["run", "--config", "/nonexistent/bench.toml"], "--config"),
])
def test_bad_values_are_refused_before_anything_starts(capsys, argv, opt):
    _refused(capsys, argv, opt)


def test_the_walk_covers_every_command():
    assert {p[0] for p, _, _ in OPTIONS} >= {"run", "sim", "plant", "ctrl", "telemetry", "gateway", "fault", "dbc"}


@pytest.mark.parametrize("argv, loads", [
    (["ctrl", "--help"], False), (["--help"], False), (["plant", "--help"], False),
    (["plant", "--formats", "blf,mf4", "--help"], True), (["run", "--config", "x.toml", "--help"], True),
    (["export", "--help"], True)])
@pytest.mark.subprocess
def test_asammdf_is_loaded_only_where_mdf4_can_be_written(argv, loads):
    """A process of its own (`python -m rt.cli`) that cannot write MDF4 does not import asammdf, which
    python-can loads with `can` (most of a node's start-up); one that may write it does."""
    import subprocess
    import sys
    code = ("import sys; sys.argv = ['beips', *sys.argv[1:]]\nfrom rt.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('LOADED' if sys.modules.get('asammdf') is not None else 'LEAN')")
    r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip().splitlines()[-1] == ("LOADED" if loads else "LEAN"), r.stderr[-500:]
