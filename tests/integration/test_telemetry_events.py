"""The plant's side file of live changes (can.events.jsonl: `beips param set`, `beips helm set`) reaches
the telemetry recording under /log/events at the sim time of each change."""
from __future__ import annotations

import json
import time

import can


def _events(path):
    from rerun.chunk import RrdReader
    out = []
    for ch in RrdReader(str(path)).stream():
        if ch.entity_path != "/log/events" or ch.is_static:
            continue
        rb = ch.to_record_batch()
        col = next(n for n in rb.schema.names if n.endswith(":text"))
        sims = rb.column("sim_time").cast("int64").to_pylist()
        texts = [c[0] if isinstance(c, list) else c for c in rb.column(col).to_pylist()]
        out += list(zip(sims, texts))
    return sorted(out)


def test_side_file_lines_land_in_log_events(tmp_path):
    import rerun as rr

    from rt.frames.codec import Codec
    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import new_recording
    side = tmp_path / "can.events.jsonl"
    rec = new_recording("beips_test")
    path = tmp_path / "ev.rrd"
    rec.set_sinks(rr.FileSink(str(path), write_footer=False))
    rx = can.Bus(interface="virtual", channel="tel_events")
    tx = can.Bus(interface="virtual", channel="tel_events")
    node = TelemetryNode(rx, rec, flush_hz=20.0, events_file=side).start()     # the file appears later
    c = Codec()
    try:
        for k in range(20):
            tx.send(c.encode("SimClock", {"StepIndex": k, "SimTime": k * 0.01}))
        time.sleep(0.3)
        with side.open("a") as f:
            f.write(json.dumps({"t": 0.05, "timestamp": 1.0, "kind": "param", "key": "charger.p_max",
                                "value": 1.5e6, "old": 2.76e6, "unit": "W"}) + "\n")
            f.write("not json\n")
            f.write(json.dumps({"t": 0.12, "timestamp": 1.1, "kind": "helm", "set": {"Az1Ref": 30.0},
                                "clear": False}))          # no newline yet: read once it is complete
        time.sleep(0.3)
        with side.open("a") as f:
            f.write("\n")
    finally:
        node.stop()
        tx.shutdown()
        rx.shutdown()
        rec.flush()
        rec.disconnect()
    ev = [(s, t) for s, t in _events(path) if "param" in t or "helm" in t]
    assert ev == [(50_000_000, "param set charger.p_max = 1500000.0 W (was 2760000.0)"),
                  (120_000_000, "helm set Az1Ref=30.0")], ev
    assert node.events.bad == 1 and node.events.lines == 2
