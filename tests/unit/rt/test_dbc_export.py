"""`beips dbc --export` (one database for tools that take one) and `beips dbc --signals`."""
from __future__ import annotations

import pytest

import subprocess
import sys
from pathlib import Path

import can
import cantools

import dbc
from rt.cli import main

REPO = Path(__file__).resolve().parents[3]


def _all_messages():
    out = []
    for p in dbc.paths():
        out += cantools.database.load_file(str(p)).messages
    return out


@pytest.mark.subprocess
def test_export_is_one_database_with_every_frame_that_cantools_decode_reads(tmp_path, capsys):
    merged = tmp_path / "merged.dbc"
    assert main(["dbc", "--export", str(merged)]) == 0
    msgs = _all_messages()
    one = cantools.database.load_file(str(merged))
    assert {m.name for m in one.messages} == {m.name for m in msgs}
    import canmatrix.formats
    assert len(next(iter(canmatrix.formats.loadp(str(merged)).values())).frames) == len(msgs)
    # a candump log with one frame of every message, as the recorder writes it (python-can's writer)
    log = tmp_path / "can.log"
    with can.CanutilsLogWriter(str(log), channel="bench") as w:
        for i, m in enumerate(msgs):
            data = m.encode({s.name: (s.minimum or 0) for s in m.signals}, strict=False)
            w.on_message_received(can.Message(timestamp=i * 0.01, arbitration_id=m.frame_id, data=data,
                                              is_extended_id=False))
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", str(merged)], stdin=log.open(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Unknown frame id" not in r.stdout
    assert all(f"{m.name}(" in r.stdout for m in msgs)


def test_export_to_an_unwritable_place_is_one_line(capsys):
    assert main(["dbc", "--export", "/proc/beips-no/merged.dbc"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("beips dbc: --export") and err.count("\n") == 1


def test_signals_of_one_message_name_unit_range_and_sender(capsys):
    assert main(["dbc", "--signals", "Conv_Cmd"]) == 0
    out = capsys.readouterr().out
    assert "VdcRef" in out and " V " in out and "0..1000" in out and "CONV_CTRL" in out
    assert main(["dbc", "--signals", "ConvCmd"]) == 2
    assert "did you mean 'Conv_Cmd'" in capsys.readouterr().err
