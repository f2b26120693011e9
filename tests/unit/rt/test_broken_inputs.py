"""Broken input files through every command that reads one: each is refused with one line naming the
option and the file, exit status 2, no traceback, no hang, and never a value echoed whole (a 10 MB
string is cut to a few dozen characters).

The set: what a user's mistake or a hostile file can be - deep nesting (arrays, tables, 200,000-deep
JSON), bad UTF-8, a device (/dev/zero), a FIFO, a directory, a missing file, a file over the size bound,
a 10 MB string or field, an integer of 400 digits, 1e308 where a count is, a string where a number is,
a JSON null, a syntax error, a vessel file that is only [meta], values outside their physical range
(a profile's hotel_kw = -1e308, ship speed 1e308). Each command runs in this process (rt.cli.main):
one that started a process or a run would fail the test (tests/conftest.py's guard), and every case
returns before any simulation step.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from rt.cli import main

REPO = Path(__file__).resolve().parents[3]
DEEP = 5000
BIG = 10_000_000
LINE_MAX = 400           # characters of the one error line


def _profile_rows(edit: dict[str, str] | None = None) -> str:
    rows = [ln for ln in (REPO / "plant/profiles/LP1.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    head = rows[0].split(",")
    out = [rows[0]]
    for r in rows[1:4]:
        cells = r.split(",")
        for col, v in (edit or {}).items():
            cells[head.index(col)] = v
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


# name -> (suffix, content: bytes/str, or a special: "fifo", "zero", "dir", "missing", "huge")
COMMON = {
    "deep arrays": (".toml", "a = " + "[" * DEEP + "]" * DEEP + "\n"),
    "deep tables": (".toml", "[" + ".".join(["a"] * 200) + "]\nx = 1\n"),
    "bad utf-8": (".toml", b"[battery]\nn_parallel = 19 # \xff\xfe\n"),
    "syntax error": (".toml", "[battery\nn_parallel = 3\n"),
    "10 MB string": (".toml", '[hotel]\nprofile_default = "' + "x" * BIG + '"\n'),
    "device": (".toml", "zero"),
    "fifo": (".toml", "fifo"),
    "directory": (".toml", "dir"),
    "missing": (".toml", "missing"),
    "over 16 MiB": (".toml", "huge"),
}
PARAMS = {
    **COMMON,
    "meta only": (".toml", '[meta]\nname = "x"\n'),
    "n_parallel 1e308": (".toml", "[battery]\nn_parallel = 1e308\n"),
    "n_parallel 10^400": (".toml", "[battery]\nn_parallel = 1" + "0" * 400 + "\n"),
    "string for a number": (".toml", '[battery]\nn_parallel = "many"\n'),
    "negative capacity": (".toml", "[battery]\nmodule_capacity_Ah = -1e308\n"),
}
FAULTS = {
    **COMMON,
    "string value": (".toml", '[[event]]\nt = 1\nkind = "string_lost"\nvalue = "x"\n'),
    "string delay": (".toml", '[[event]]\nt = 1\nkind = "delay"\nmessage = "Drv1_Cmd"\nvalue = "x"\n'),
    "prob null": (".json", '{"events": [{"t": 1, "kind": "drop", "message": "Drv1_Cmd", "prob": null}]}'),
    "200,000-deep JSON": (".json", '{"events": ' + "[" * 200_000 + "]" * 200_000 + "}"),
    "10 MB message": (".json", '{"events": [{"t": 1, "kind": "stop", "message": "' + "M" * BIG + '"}]}'),
    "10^400 start": (".json", '{"events": [{"t": 1' + "0" * 400 + ', "kind": "shore_lost"}]}'),
    "no events": (".toml", 'name = "x"\n'),
}
CONFIG = {
    **COMMON,
    "deep option": (".toml", "profile = " + "[" * DEEP + "]" * DEEP + "\n"),
    "10 MB option": (".toml", 'profile = "' + "x" * BIG + '"\n'),
    "unknown key": (".toml", 'profle = "LP1"\n'),
    "bad soc0": (".toml", "soc0 = 1e308\n"),
    "10,000-item flag": (".toml", "restart = [" + ", ".join(["1"] * 10_000) + "]\n"),
    "long list for one value": (".toml", "profile = [" + ", ".join(['"LP1"'] * 10_000) + "]\n"),
    "table for a value": (".toml", "[profile]\nx = 1\n"),
}
PROFILES = {
    "hotel_kw -1e308": (".csv", _profile_rows({"hotel_kw": "-1e308"})),
    "ship speed 1e308": (".csv", _profile_rows({"ship_speed_m_s": "1e308"})),
    "nan": (".csv", _profile_rows({"route_s_m": "nan"})),
    "10 MB field": (".csv", _profile_rows({"phase": "x" * BIG})),
    "not a number": (".csv", _profile_rows({"crossing": "one"})),
    "half a crossing": (".csv", _profile_rows({"crossing": "1.5"})),
    "bad utf-8": (".csv", b"t_s,phase\n\xff\n"),
    "no header": (".csv", "1,2,3\n"),
    "device": (".csv", "zero"),
    "fifo": (".csv", "fifo"),
    "directory": (".csv", "dir"),
    "missing": (".csv", "missing"),
    "over 16 MiB": (".csv", "huge"),
}
TOKENS = {
    "not a token": (".token", "hello\n"),
    "10 MB": (".token", "a" * BIG),
    "device": (".token", "zero"),
    "fifo": (".token", "fifo"),
    "directory": (".token", "dir"),
    "missing": (".token", "missing"),
    "bad utf-8": (".token", b"\xff" * 32),
}
STUDIES = {
    **COMMON,
    "no axes": (".toml", '[base]\nprofile = "LP1"\n'),
    "axis 1e308": (".toml", '[base]\nprofile = "LP1"\n[axes]\n"battery.n_parallel" = [1e308]\n'),
    "hotel 1e308": (".toml", '[base]\nprofile = "LP1"\nhotel_kw = 1e308\n[axes]\n"battery.n_parallel" = [10]\n'),
    "broken profile": (".toml", '[base]\nprofile = "broken.csv"\n[axes]\n"battery.n_parallel" = [10]\n'),
    "fast a long list": (".toml", '[base]\nprofile = "LP1"\nfast = [' + ", ".join(["1"] * 10_000) + ']\n[axes]\n'
                         '"battery.n_parallel" = [10]\n'),
}


def _make(tmp_path: Path, name: str, suffix: str, content) -> str:
    f = tmp_path / f"input{suffix}"
    if content == "zero":
        f.symlink_to("/dev/zero")
    elif content == "fifo":
        os.mkfifo(f)
    elif content == "dir":
        f.mkdir()
    elif content == "missing":
        pass
    elif content == "huge":
        with open(f, "wb") as fh:
            fh.truncate(17 * 1024 * 1024)            # sparse: the size bound refuses it unread
    else:
        f.write_bytes(content if isinstance(content, bytes) else content.encode())
    (tmp_path / "broken.csv").write_text(_profile_rows({"hotel_kw": "-5"}))
    return str(f)


def _option(argv: list[str]) -> str:
    """The option the file is given to: the one before the PATH token, or the last."""
    at = [i for i, a in enumerate(argv) if "PATH" in a]
    return argv[at[0] - 1] if at else argv[-1]


def _cases(table: dict, *commands) -> list:
    return [pytest.param(argv, name, *table[name], id=f"{argv[0]}{_option(argv)}:{name}")
            for argv in commands for name in table]


CASES = (
    _cases(PARAMS, ["sim", "--until", "0.01", "--params"], ["run", "--until", "0.01", "--params"],
           ["plant", "--params"], ["ctrl", "drive", "--params"], ["replay", "LOG", "--params"],
           ["fmu", "export", "--out", "OUT/p.fmu", "--params"])
    + _cases(FAULTS, ["run", "--until", "0.01", "--faults"], ["plant", "--faults"])
    + _cases(CONFIG, ["run", "--config"])
    + _cases(COMMON, ["run", "--until", "0.01", "--fmu", "DRV1_CTRL=FMU", "--fmu-map", "DRV1_CTRL=PATH"])
    + _cases(PROFILES, ["sim", "--until", "0.01", "--profile"], ["run", "--until", "0.01", "--profile"],
             ["plant", "--profile"], ["fmu", "export", "--out", "OUT/p.fmu", "--profile"])
    + _cases(STUDIES, ["sweep", "--dry-run", "STUDY"])
    + _cases(TOKENS, *[[cmd, "--wait", "0", "--bus-control", "tcp/127.0.0.1:9", "--token-file", "PATH", op]
                       for cmd, op in (("fault", "list"), ("helm", "get"), ("param", "get"))])
)


@pytest.mark.parametrize("argv,name,suffix,content", CASES)
def test_a_broken_input_file_is_one_line_and_exit_2(tmp_path, capsys, argv, name, suffix, content):
    path = _make(tmp_path, name, suffix, content)
    out = tmp_path / "out"
    args = [a.replace("OUT", str(out)).replace("=FMU", f"={tmp_path / 'ecu.fmu'}") for a in argv]
    (tmp_path / "ecu.fmu").write_bytes(b"")           # exists: the map is what is broken
    if args[0] == "replay":
        args[1] = str(tmp_path / "day.log")              # read after --params: never reached
    if "STUDY" in args:
        args[args.index("STUDY")] = path
    elif any("PATH" in a for a in args):
        args = [a.replace("PATH", path) for a in args]
    else:
        args.append(path)
    if args[0] in ("sim", "run", "plant", "replay"):
        args += ["--record", str(out / "rec")]
    rc = main(args)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, f"exit status {rc}: {err[-2000:]}"
    assert len(lines) == 1 and "Traceback" not in err, err[-2000:]
    assert len(lines[0]) <= LINE_MAX, lines[0][:LINE_MAX] + "..."
    assert lines[0].startswith(f"beips {args[0]}: "), lines[0]
    assert _option(argv) in lines[0] or "input" in lines[0], lines[0]       # names the option or the file
