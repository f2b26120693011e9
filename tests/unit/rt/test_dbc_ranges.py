"""The DBC ranges agree with what the bench puts on the bus: over a run, every signal value the plant (its
status, the DAQ rest-bus, the built-in helm, the join frames) and the built-in controllers hand to the
encoder - before any clamping - lies within the signal's [minimum, maximum] as the DBC files state them
(read here with cantools, independently of the bench's codec). So an ECU that passes a value on, or computes
it as docs/ecu.md says, never produces an out-of-range frame.

The in-process bench (rt/bench/inprocess.py) runs the short profile of tests/conftest.py from SOC 0.8 (the
second converter's cut-in and cut-out, the berth's rapid charge) in the default lanes; `--run-long` walks
the whole LP1 crossing and its berth charge from SOC 1.0, as `beips run` does."""
from __future__ import annotations

import math

import cantools
import pytest

import dbc


def _walk(monkeypatch, profile: str, soc0: float, seconds: float | None = None) -> dict:
    from rt.bench.inprocess import InProcessBench
    from rt.frames.codec import Codec
    seen: dict[tuple[str, str], list[float]] = {}
    encode = Codec.encode

    def recording(self, name, signals, **kw):
        for s, v in signals.items():
            if isinstance(v, (int, float)):        # (a value label, "FAULT", is in range by construction)
                lo_hi = seen.setdefault((name, s), [math.inf, -math.inf])
                lo_hi[0], lo_hi[1] = min(lo_hi[0], float(v)), max(lo_hi[1], float(v))
        return encode(self, name, signals, **kw)
    monkeypatch.setattr(Codec, "encode", recording)
    rig = InProcessBench(profile=profile, soc0=soc0)
    try:
        rig.run(seconds if seconds is not None else rig.node.profile.duration)
    finally:
        rig.close()
    return seen


def _out_of_range(seen: dict) -> list[str]:
    dbs = [cantools.database.load_file(str(p)) for p in (dbc.HIL, dbc.DAQ)]
    msgs = {m.name: m for d in dbs for m in d.messages}
    bad = []
    for (name, sig), (lo, hi) in sorted(seen.items()):
        s = msgs[name].get_signal_by_name(sig)
        if (s.minimum is not None and lo < s.minimum) or (s.maximum is not None and hi > s.maximum):
            bad.append(f"{name}.{sig}: {lo:g}..{hi:g} outside [{s.minimum:g}, {s.maximum:g}]")
    return bad


def _walked_everything(seen: dict) -> None:
    """Every message of both DBC files that the bench sends periodically was walked."""
    from rt.timing import lockstep
    names = {n for n, _ in seen}
    due = {n for k in range(10) for n in lockstep.messages_due(k, 10.0, ("PLANT", "HELM", *lockstep.daq_senders()))}
    assert due - names == set()
    assert {"Conv_Cmd", "Chg_Cmd", "Drv1_Cmd", "Drv2_Cmd", "ConvCtrl_Ack", "SimClock"} <= names


@pytest.mark.slow
def test_every_transmitted_signal_within_its_dbc_range_short_profile(monkeypatch, short_profile):
    seen = _walk(monkeypatch, str(short_profile), 0.8)
    _walked_everything(seen)
    assert _out_of_range(seen) == []
    # the values that needed the wider Conv_Cmd ranges (7000 A of IChgMax while idle; IDisMax + IOut while
    # charging) were reached
    assert seen[("Conv_Cmd", "IBattChgLim")][1] > 6000 and seen[("Conv_Cmd", "IBattDisLim")][1] > 6000


@pytest.mark.long
def test_every_transmitted_signal_within_its_dbc_range_lp1(monkeypatch):
    seen = _walk(monkeypatch, "LP1", 1.0)
    _walked_everything(seen)
    assert _out_of_range(seen) == []
