"""Telemetry node: frames on a real bus -> .rrd -> read back with rerun.chunk.RrdReader.

Expected values are computed here independently with cantools (the DBC files loaded directly), never
taken from the node's own code.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

import dbc as dbcpkg

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


@pytest.fixture(autouse=True)
def _quiet_home(tmp_path, monkeypatch):
    """Analytics off and nothing written to the real HOME."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("CI", "true")
    monkeypatch.delenv("FORCE_RERUN_ANALYTICS", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    yield home


def _env(home: Path) -> dict:
    env = dict(os.environ)
    env.update(HOME=str(home), CI="true", PYTHONPATH=str(ROOT))
    return env


def _cantools_db():
    """Independent decoder: each file loaded with cantools on its own."""
    out = {}
    for p in dbcpkg.paths():
        for m in cantools.database.load_file(str(p)).messages:
            out[m.frame_id] = m
    return out


CDB = _cantools_db()
BY_NAME = {m.name: m for m in CDB.values()}


def _signal_value(sig, k: int, j: int):
    """A deterministic value inside the signal's DBC range (away from the edges)."""
    lo = sig.minimum if sig.minimum is not None else 0.0
    hi = sig.maximum if sig.maximum is not None else 1.0
    frac = 0.1 + 0.8 * ((k * 0.6180339887 + j * 0.37) % 1.0)
    v = lo + (hi - lo) * frac
    if sig.scale == 1 and sig.offset == 0 and not sig.is_float:
        v = int(round(v))
    return v


def _user_signals(m):
    return [s for s in m.signals if s.name not in ("Counter", "CRC")]


def synthetic_run(steps: int):
    """Frames of a synthetic lockstep run: per 10 ms step a SimClock, then every message whose
    DBC cycle time divides the step time. Returns (frames, {name: count})."""
    from rt.frames.codec import Codec
    codec = Codec()
    frames, counts = [], {}
    msgs = sorted(CDB.values(), key=lambda m: m.frame_id)
    for k in range(steps):
        t = round(k * 0.01, 4)
        frames.append(codec.encode("SimClock", {"StepIndex": k, "SimTime": t}))
        counts["SimClock"] = counts.get("SimClock", 0) + 1
        for m in msgs:
            if m.name == "SimClock":
                continue
            every = max(1, round(m.cycle_time / 10)) if m.cycle_time else 10
            if k % every:
                continue
            vals = {s.name: _signal_value(s, k, j) for j, s in enumerate(_user_signals(m))}
            frames.append(codec.encode(m.name, vals))
            counts[m.name] = counts.get(m.name, 0) + 1
    return frames, counts


def read_rrd(path):
    """{entity: {"sim": ns array or None, "wall": ns array, "v": values list}} in logging order."""
    from rerun.chunk import RrdReader
    acc: dict[str, dict[str, list]] = {}
    for ch in RrdReader(str(path)).stream():
        if ch.is_static or ch.entity_path.startswith("/__"):
            continue
        rb = ch.to_record_batch()
        names = rb.schema.names
        data_cols = [n for n in names if ":" in n and not n.startswith("rerun.")]
        d = acc.setdefault(ch.entity_path, {"row": [], "sim": [], "wall": [], "v": [], "comp": data_cols})
        rid = rb.column("rerun.controls.RowId")
        d["row"] += (rid.storage if hasattr(rid, "storage") else rid).to_pylist()
        n = rb.num_rows
        d["sim"] += (rb.column("sim_time").cast("int64").to_pylist() if "sim_time" in names else [None] * n)
        d["wall"] += rb.column("wall_time").cast("int64").to_pylist()
        main = next((c for c in data_cols if c.split(":")[1] in ("scalars", "text", "strips", "positions")),
                    data_cols[0])
        col = rb.column(main).to_pylist()
        col = [c[0] if isinstance(c, list) and len(c) == 1 else c for c in col]   # one instance per row
        d["v"] += col
    out = {}
    for ent, d in acc.items():
        # logging order: frame (wall) time, then row id (rows without sim time go in their own chunk)
        order = sorted(range(len(d["row"])), key=lambda i: (d["wall"][i], d["row"][i]))
        out[ent] = {"sim": [d["sim"][i] for i in order], "wall": [d["wall"][i] for i in order],
                    "v": [d["v"][i] for i in order], "comp": d["comp"]}
    return out


def rrd_verify(path, home):
    rerun = Path(sys.executable).with_name("rerun")
    r = subprocess.run([str(rerun), "rrd", "verify", str(path)], env=_env(home), capture_output=True,
                       text=True, timeout=60)
    return r.returncode, r.stdout + r.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_node_virtual(frames, path, channel, extra=None, raw=None, **kw):
    import rerun as rr

    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import new_recording
    rec = new_recording("beips_test")
    rec.set_sinks(rr.FileSink(str(path), write_footer=False))     # as open_sinks() does
    rx = can.Bus(interface="virtual", channel=channel)
    tx = can.Bus(interface="virtual", channel=channel)
    node = TelemetryNode(rx, rec, **kw).start()
    try:
        for i, f in enumerate(frames):
            tx.send(f)
            if extra is not None:
                extra(i, tx)
            if i % 500 == 499:
                time.sleep(0.001)   # let the listener run (the virtual bus queue is unbounded anyway)
        deadline = time.monotonic() + 10
        while node.stats["frames"] < len(frames) and time.monotonic() < deadline:
            time.sleep(0.02)
        stats = node.stop(drain_s=0.2)
    finally:
        tx.shutdown()
        rx.shutdown()
        rec.flush()
        rec.disconnect()
    if raw is not None:
        shutil.copy(path, raw)
    from rt.telemetry.sinks import optimize_rrd
    optimize_rrd(str(path))          # what `beips telemetry --save` does at exit: compact + footer
    return stats


# ---------------------------------------------------------------------------------------------------
STEPS = 300


@pytest.fixture(scope="module")
def run300(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tel")
    home = tmp / "home"
    home.mkdir()
    old_home = os.environ.get("HOME")
    os.environ["HOME"], os.environ["CI"] = str(home), "true"
    try:
        frames, counts = synthetic_run(STEPS)
        path = tmp / "run.rrd"
        stats = _run_node_virtual(frames, path, "tel_run300", raw=tmp / "raw.rrd")
        data = read_rrd(path)
        import warnings
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*no footer")    # expected for the live file
            raw = read_rrd(tmp / "raw.rrd")
        # the footerless file as written live holds the same samples as the optimized one
        assert {k: len(v["v"]) for k, v in raw.items()} == {k: len(v["v"]) for k, v in data.items()}
    finally:
        if old_home is not None:
            os.environ["HOME"] = old_home
    return frames, counts, stats, data, path, home


def _decoded(frames, name):
    m = BY_NAME[name]
    return [m.decode(f.data, decode_choices=False) for f in frames if f.arbitration_id == m.frame_id]


def _sim_of(frames, name):
    """Expected sim time (ns) of every frame of `name`: SimTime of the latest SimClock before it."""
    sc = BY_NAME["SimClock"]
    cur, out = None, []
    for f in frames:
        if f.arbitration_id == sc.frame_id:
            cur = sc.decode(f.data)["SimTime"]
        if f.arbitration_id == BY_NAME[name].frame_id:
            out.append(round(cur * 1e9))
    return out


def test_every_signal_present_with_counts_and_values(run300):
    frames, counts, stats, data, _, _ = run300
    assert stats["frames"] == len(frames)
    assert stats["errors"] == 0 and stats["send_errors"] == 0
    assert set(counts) == {m.name for m in CDB.values()}
    for name, n in counts.items():
        dec = _decoded(frames, name)
        assert len(dec) == n
        for sig in BY_NAME[name].signals:
            ent = f"/can/{name}/{sig.name}"
            assert ent in data, ent
            got = np.array(data[ent]["v"], dtype=float)
            want = np.array([d[sig.name] for d in dec], dtype=float)
            assert got.shape == want.shape, (ent, got.shape, want.shape)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9, err_msg=ent)
        # sim_time: the latest SimClock's SimTime
        ent = f"/can/{name}/{BY_NAME[name].signals[0].name}"
        assert data[ent]["sim"] == _sim_of(frames, name), name


def test_wall_time_is_the_frame_timestamp(run300):
    frames, _, _, data, _, _ = run300
    wall = np.array(data["/can/SimClock/SimTime"]["wall"], dtype=np.int64) / 1e9
    assert np.all(np.diff(wall) >= 0)
    assert abs(wall[0] - time.time()) < 600          # epoch timestamps from the virtual bus, not 0


def test_physical_views_equal_independent_computation(run300):
    frames, counts, _, data, _, _ = run300
    batt = _decoded(frames, "Batt_Status")
    np.testing.assert_allclose(data["/power/battery"]["v"], [d["Vbatt"] * d["Ibatt"] / 1e3 for d in batt], rtol=1e-9)
    np.testing.assert_allclose(data["/battery/soc"]["v"], [100 * d["SOC"] for d in batt], rtol=1e-9)
    np.testing.assert_allclose(data["/battery/voltage"]["v"], [d["Vbatt"] for d in batt], rtol=1e-12)
    np.testing.assert_allclose(data["/battery/current"]["v"], [d["Ibatt"] for d in batt], rtol=1e-12)
    # drive DC power: Idc of Drv*_Status times the Vdc of the DcBus_Status before it
    dc_id, vdc = BY_NAME["DcBus_Status"].frame_id, None
    want = {1: [], 2: []}
    loss = []
    last = {}
    for f in frames:
        m = CDB[f.arbitration_id]
        d = m.decode(f.data, decode_choices=False)
        if f.arbitration_id == dc_id:
            vdc = d["Vdc"]
            if {"battery", "drive1", "drive2"} <= set(last):
                loss.append(last["battery"] + last.get("charger", 0) - last["drive1"] - last["drive2"]
                            - last.get("hotel", 0))
        elif m.name in ("Drv1_Status", "Drv2_Status") and vdc is not None:
            i = int(m.name[3])
            want[i].append(d["Idc"] * vdc / 1e3)
            last[f"drive{i}"] = want[i][-1]
        elif m.name == "Batt_Status":
            last["battery"] = d["Vbatt"] * d["Ibatt"] / 1e3
        elif m.name == "Chg_Status":
            last["charger"] = d["ShorePower"]
        elif m.name == "Hotel_Status":
            last["hotel"] = d["AcLoad"]
    for i in (1, 2):
        np.testing.assert_allclose(data[f"/power/drive{i}"]["v"], want[i], rtol=1e-9)
    np.testing.assert_allclose(data["/power/losses"]["v"], loss, rtol=1e-9, atol=1e-9)
    for i in (1, 2):
        np.testing.assert_allclose(data[f"/power/conv{i}"]["v"], [d["Power"] for d in _decoded(frames, f"Conv{i}_Status")])
    np.testing.assert_allclose(data["/power/hotel"]["v"], [d["AcLoad"] for d in _decoded(frames, "Hotel_Status")])
    np.testing.assert_allclose(data["/power/charger"]["v"], [d["ShorePower"] for d in _decoded(frames, "Chg_Status")])
    dcb = _decoded(frames, "DcBus_Status")
    np.testing.assert_allclose(data["/dcbus/voltage"]["v"], [d["Vdc"] for d in dcb])
    np.testing.assert_allclose(data["/dcbus/converters_active"]["v"], [d["ConvActive"] for d in dcb])
    helm, thr = _decoded(frames, "Helm_Cmd"), _decoded(frames, "Thr_Status")
    for i in (1, 2):
        np.testing.assert_allclose(data[f"/thruster{i}/azimuth_ref"]["v"], [d[f"Az{i}Ref"] for d in helm])
        np.testing.assert_allclose(data[f"/thruster{i}/azimuth_act"]["v"], [d[f"Az{i}Act"] for d in thr])
        drv = _decoded(frames, f"Drv{i}_Status")
        for ent, sig in (("speed_rpm", "Speed"), ("torque", "Torque"), ("id", "Id"), ("iq", "Iq")):
            np.testing.assert_allclose(data[f"/drive{i}/{ent}"]["v"], [d[sig] for d in drv])
    ves = _decoded(frames, "Vessel_Status")
    np.testing.assert_allclose(data["/vessel/speed"]["v"], [d["SpeedThroughWater"] for d in ves])
    np.testing.assert_allclose(data["/vessel/phase"]["v"], [d["Phase"] for d in ves])
    tim = _decoded(frames, "Plant_Timing")
    np.testing.assert_allclose(data["/timing/exec_last_us"]["v"], [d["ExecLast"] for d in tim])
    np.testing.assert_allclose(data["/timing/exec_max_us"]["v"], [d["ExecMax"] for d in tim])
    np.testing.assert_allclose(data["/timing/overruns"]["v"], [d["Overruns"] for d in tim])


def test_track_is_the_north_east_path(run300):
    frames, _, _, data, _, _ = run300
    ves = _decoded(frames, "Vessel_Status")
    strips = data["/vessel/track"]["v"]
    # 1 Hz segments over a 3 s run (plus the last partial one at shutdown)
    assert 2 <= len(strips) <= 5
    pts = [tuple(p) for p in strips[0]]
    for s in strips[1:]:
        seg = [tuple(p) for p in s]
        assert seg[0] == pts[-1]                      # segments join up
        pts += seg[1:]
    want = [(d["PosEast"], d["PosNorth"]) for d in ves]   # x = east, y = north
    np.testing.assert_allclose(np.array(pts), np.array(want), rtol=1e-6, atol=1e-2)
    assert data["/vessel/position"]["v"][-1] == pytest.approx(list(want[-1]), abs=1e-2)


def test_blueprint_and_rrd_verify(run300):
    from rerun.chunk import RrdReader
    *_, path, home = run300
    r = RrdReader(str(path))
    assert len(r.recordings()) == 1 and len(r.blueprints()) == 1
    rc, out = rrd_verify(path, home)
    assert rc == 0, out
    assert not any(home.iterdir()), list(home.rglob("*"))   # nothing written to HOME


def test_blueprint_refers_to_logged_entities(run300):
    """Every entity the default blueprint shows on the powertrain tab is logged."""
    _, _, _, data, _, _ = run300
    from rt.telemetry.blueprint import POWER
    for p in POWER:
        assert f"/power/{p}" in data
    for ent in ("/battery/soc", "/battery/voltage", "/battery/current", "/dcbus/voltage",
                "/dcbus/converters_active", "/drive1/speed_rpm", "/drive2/iq", "/thruster1/azimuth_ref",
                "/thruster2/azimuth_act", "/vessel/speed", "/vessel/phase", "/vessel/track",
                "/timing/exec_last_us", "/timing/exec_max_us", "/timing/overruns"):
        assert ent in data, ent


# ---------------------------------------------------------------------------------------------------
def test_malformed_frames_are_counted_and_the_node_keeps_going(tmp_path):
    from rt.frames.codec import Codec
    good, counts = synthetic_run(60)
    rng = np.random.default_rng(7)
    enc = Codec()
    bad = []
    n_crc = n_dlc = n_unknown = n_ext = n_rtr = n_err = 0
    for k in range(400):
        f = enc.encode("Drv1_Cmd", {"IdRef": 1.0, "IqRef": 2.0, "Enable": 1, "Mode": 2})
        data = bytearray(f.data)
        data[5] ^= 0x5A                                  # CRC byte
        bad.append(can.Message(arbitration_id=f.arbitration_id, data=bytes(data), is_extended_id=False))
        n_crc += 1
    for k in range(100):
        bad.append(can.Message(arbitration_id=BY_NAME["Batt_Status"].frame_id, data=b"\x01\x02\x03",
                               is_extended_id=False))
        n_dlc += 1
        bad.append(can.Message(arbitration_id=0x7F0 + (k % 8), data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)),
                               is_extended_id=False))
        n_unknown += 1
    for k in range(20):
        bad.append(can.Message(arbitration_id=0x18FF0000 + k, data=b"\x00" * 8, is_extended_id=True))
        n_ext += 1
        bad.append(can.Message(arbitration_id=0x40, is_remote_frame=True, dlc=8, is_extended_id=False))
        n_rtr += 1
        bad.append(can.Message(is_error_frame=True))
        n_err += 1
    # random payloads of the right length on CRC-less messages: decoded (maybe out of range), never fatal
    rand_ok = []
    for k in range(50):
        m = BY_NAME["Vessel_Status"]
        rand_ok.append(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                                   data=bytes(rng.integers(0, 256, m.length, dtype=np.uint8))))
    order = list(rng.permutation(len(bad)))
    # interleave: good run, flood of bad frames in the middle, random payloads, then the rest
    frames = good[:len(good) // 2] + [bad[i] for i in order] + rand_ok + good[len(good) // 2:]
    path = tmp_path / "bad.rrd"
    st = _run_node_virtual(frames, path, "tel_bad")
    c = st["codec"]
    assert st["frames"] == len(frames)
    assert c["bad_crc"] == n_crc and c["wrong_dlc"] == n_dlc and c["unknown_id"] == n_unknown
    assert c["extended_id"] == n_ext and c["remote_frame"] == n_rtr and c["error_frame"] == n_err
    assert st["undecodable"] == n_crc + n_dlc + n_unknown + n_ext + n_rtr + n_err == st["errors"]
    assert st["decoded"] == len(good) + len(rand_ok)
    data = read_rrd(path)
    # every good frame is still logged
    for name, n in counts.items():
        extra = len(rand_ok) if name == "Vessel_Status" else 0
        assert len(data[f"/can/{name}/{BY_NAME[name].signals[0].name}"]["v"]) == n + extra, name
    # the flood is in the fault log, but aggregated: far fewer lines than bad frames
    lines = data["/log/faults"]["v"]
    text = "\n".join(lines)
    assert "bad_crc" in text and "wrong_dlc" in text and "unknown_id" in text
    flood = [ln for ln in lines if any(k in ln for k in ("bad_crc", "wrong_dlc", "unknown_id", "extended_id",
                                                          "remote_frame", "error_frame"))]
    # 6 kinds x (first line + a summary per 1 s window) for a run well under a few seconds
    assert 6 <= len(flood) <= 30, flood
    assert "more in the last" in text or "suppressed" in text
    rc, out = rrd_verify(path, Path(os.environ["HOME"]))
    assert rc == 0, out


def test_fault_flags_and_plant_fault_counters_are_logged(tmp_path):
    from rt.frames.codec import Codec
    c = Codec()
    frames = []
    drv = {"Speed": 100.0, "Torque": 10.0, "Id": 0, "Iq": 5, "Idc": 1, "Fault": 0, "CmdTimeout": 0}
    pf = {"Timeouts": 0, "CrcErrors": 0, "CounterErrors": 0, "DlcErrors": 0, "UnknownIds": 0, "Spoofed": 0}
    for k in range(30):
        frames.append(c.encode("SimClock", {"StepIndex": k, "SimTime": k * 0.01}))
        frames.append(c.encode("Drv1_Status", {**drv, "Fault": 1 if 10 <= k < 20 else 0}))
        if k == 15:
            pf["CrcErrors"] = 3
        frames.append(c.encode("Plant_Faults", pf))
    path = tmp_path / "flags.rrd"
    _run_node_virtual(frames, path, "tel_flags")
    d = read_rrd(path)["/log/faults"]
    text = d["v"]
    raised = [i for i, t in enumerate(text) if "Drv1_Status.Fault = FAULT (raised)" in t]
    cleared = [i for i, t in enumerate(text) if "Drv1_Status.Fault = OK (cleared)" in t]
    assert len(raised) == 1 and len(cleared) == 1
    assert d["sim"][raised[0]] == round(0.10 * 1e9) and d["sim"][cleared[0]] == round(0.20 * 1e9)
    assert any("PLANT saw 3 new CrcErrors" in t for t in text)


def test_frames_before_the_first_clock_have_no_sim_time_and_plant_timing_is_a_fallback(tmp_path):
    from rt.frames.codec import Codec
    c = Codec()
    frames = [c.encode("Hotel_Status", {"AcLoad": 50.0, "IslandIdc": 10.0})]
    for k in range(1, 6):     # no SimClock at all: Plant_Timing.StepCount x 10 ms (SimClock cycle)
        frames.append(c.encode("Plant_Timing", {"StepCount": 100 * k, "ExecLast": 40, "ExecMax": 80, "Overruns": 0}))
        frames.append(c.encode("Hotel_Status", {"AcLoad": 50.0 + k, "IslandIdc": 10.0}))
    path = tmp_path / "noclock.rrd"
    _run_node_virtual(frames, path, "tel_noclock")
    d = read_rrd(path)
    hotel = d["/can/Hotel_Status/AcLoad"]
    assert hotel["v"] == pytest.approx([50.0, 51.0, 52.0, 53.0, 54.0, 55.0])
    assert hotel["sim"] == [None] + [round(k * 1.0 * 1e9) for k in range(1, 6)]


# ---------------------------------------------------------------------------------------------------
def test_cli_over_zenoh_from_another_process_and_sigterm_closes_the_file(tmp_path, _quiet_home):
    """`beips telemetry --bus zenoh:...` in a child process; this process sends; SIGTERM; valid .rrd."""
    pytest.importorskip("zenoh")
    port = _free_port()
    chan = f"tel_test_{os.getpid()}"
    path = tmp_path / "cli.rrd"
    env = _env(_quiet_home)
    node = subprocess.Popen([PY, "-m", "rt.cli", "telemetry", "--bus", f"zenoh:{chan}?listen=tcp/127.0.0.1:{port}",
                             "--save", str(path), "--stats"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        from rt.bus.urls import open_bus
        from rt.telemetry.sinks import wait_port
        wait_port(port, node, timeout=20)      # the node's zenoh listener is up
        bus = open_bus(f"zenoh:{chan}?connect=tcp/127.0.0.1:{port}")
        assert bus is not None
        try:
            assert bus.wait_for_peers(1, timeout=20), "telemetry node did not join the zenoh channel"
            frames, counts = synthetic_run(100)
            for f in frames:
                bus.send(f)
            time.sleep(1.0)
        finally:
            bus.shutdown()
        node.send_signal(signal.SIGTERM)
        out, err = node.communicate(timeout=30)
    finally:
        if node.poll() is None:
            node.kill()
    assert node.returncode == 0, err
    assert "listening on zenoh:" in err
    data = read_rrd(path)
    for name, n in counts.items():
        assert len(data[f"/can/{name}/{BY_NAME[name].signals[-1].name}"]["v"]) == n, name
    np.testing.assert_allclose(data["/can/SimClock/SimTime"]["v"], [k * 0.01 for k in range(100)], atol=1e-9)
    rc, vout = rrd_verify(path, _quiet_home)
    assert rc == 0, vout


def test_cli_without_sink_or_display_explains(tmp_path, _quiet_home):
    r = subprocess.run([PY, "-m", "rt.cli", "telemetry", "--bus", "virtual:x"], cwd=ROOT, env=_env(_quiet_home),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--save" in r.stderr and "--serve" in r.stderr


def test_spawn_without_display_gives_a_clear_message():
    from rt.telemetry.sinks import new_recording, open_sinks
    rec = new_recording("beips_test")
    s = open_sinks(rec, spawn=True)
    assert s.grpc_url is None and not s.procs
    assert any("no display" in m for m in s.messages)
    rec.disconnect()


# ---------------------------------------------------------------------------------------------------
def _listeners(port: int) -> list[str]:
    """Local addresses of LISTEN sockets on `port` (IPv4 and IPv6), from /proc/net/tcp*."""
    out = []
    for f, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            parts = ln.split()
            addr, st = parts[1], parts[3]
            ip_hex, port_hex = addr.split(":")
            if st != "0A" or int(port_hex, 16) != port:
                continue
            if v6:
                out.append("::1" if ip_hex == "0" * 24 + "01000000" else ip_hex)
            else:
                b = bytes.fromhex(ip_hex)[::-1]
                out.append(".".join(str(x) for x in b))
    return out


def test_serve_binds_127_0_0_1_only_and_answers(tmp_path):
    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import new_recording, open_sinks
    web, grpc = _free_port(), _free_port()
    rec = new_recording("beips_test")
    sinks = open_sinks(rec, serve=True, web_port=web, grpc_port=grpc)
    rx = can.Bus(interface="virtual", channel="tel_serve")
    tx = can.Bus(interface="virtual", channel="tel_serve")
    node = TelemetryNode(rx, rec).start()
    try:
        frames, _ = synthetic_run(50)
        for f in frames:
            tx.send(f)
        assert _listeners(web) == ["127.0.0.1"] and _listeners(grpc) == ["127.0.0.1"], \
            (_listeners(web), _listeners(grpc))
        page = urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10).read().decode()
        assert "<html" in page.lower() and "rerun" in page.lower()
        assert sinks.web_url.startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}")
    finally:
        node.stop()
        tx.shutdown()
        rx.shutdown()
        rec.flush()
        rec.disconnect()
        sinks.close()
    assert sinks.procs[0][0].poll() is not None        # the server child is gone ...
    deadline = time.monotonic() + 5
    while (_listeners(web) or _listeners(grpc)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _listeners(web) == [] and _listeners(grpc) == []   # ... and nothing it started still listens


def test_connect_streams_to_a_running_server(tmp_path, _quiet_home):
    """--connect: stream over gRPC to a running `rerun` (here one that saves what it receives)."""
    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import analytics_off_env, new_recording, open_sinks, rerun_executable
    port = _free_port()
    out = tmp_path / "received.rrd"
    srv = subprocess.Popen([rerun_executable(), "--bind", "127.0.0.1", "--port", str(port), "--save", str(out)],
                           env=analytics_off_env(_env(_quiet_home)), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        from rt.telemetry.sinks import wait_port
        wait_port(port, srv)
        assert _listeners(port) == ["127.0.0.1"]
        rec = new_recording("beips_test")
        sinks = open_sinks(rec, connect=f"rerun+http://127.0.0.1:{port}/proxy")
        rx = can.Bus(interface="virtual", channel="tel_connect")
        tx = can.Bus(interface="virtual", channel="tel_connect")
        node = TelemetryNode(rx, rec).start()
        frames, counts = synthetic_run(100)
        for f in frames:
            tx.send(f)
        deadline = time.monotonic() + 10
        while node.stats["frames"] < len(frames) and time.monotonic() < deadline:
            time.sleep(0.02)
        node.stop()
        tx.shutdown()
        rx.shutdown()
        rec.flush()
        rec.disconnect()
        sinks.close()
        time.sleep(0.5)
    finally:
        srv.send_signal(signal.SIGINT)
        try:
            srv.wait(10)
        except subprocess.TimeoutExpired:
            srv.kill()
            srv.wait(10)
    import warnings
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no footer")
        data = read_rrd(out)
    assert len(data["/can/Batt_Status/Vbatt"]["v"]) == counts["Batt_Status"]
    assert len(data["/can/SimClock/SimTime"]["v"]) == counts["SimClock"]


# stands in for the rerun CLI in the compaction tests below: writes part of its output (standard output),
# records its pid next to its input, then works "forever" - the process handling around it is what is
# tested, not rerun
_SLOW_RERUN = """#!{python}
import os, sys, time
sys.stdout.buffer.write(b"partial")
sys.stdout.flush()
open(sys.argv[-1] + ".pid", "w").write(str(os.getpid()))
time.sleep(60)
"""


def _slow_rerun(tmp_path, monkeypatch):
    import sys

    import rt.telemetry.sinks as tel
    exe = tmp_path / "slow-rerun"
    exe.write_text(_SLOW_RERUN.format(python=sys.executable))
    exe.chmod(0o755)
    monkeypatch.setattr(tel, "rerun_executable", lambda: str(exe))
    path = tmp_path / "live.rrd"
    path.write_bytes(b"live recording " * 1000)
    return path, path.read_bytes()


def _gone(pid_file) -> bool:
    """The compactor process no longer exists (killed and reaped)."""
    pid = int(pid_file.read_text())
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_a_compaction_that_times_out_leaves_the_recording_as_it_was(tmp_path, monkeypatch):
    """optimize_rrd past its budget: the compactor is killed, its partial output removed and the live
    file left byte for byte; the budget the launcher waits for grows with the file."""
    import subprocess

    from rt.telemetry.sinks import OPTIMIZE_MIN_S, optimize_budget_s, optimize_rrd
    path, before = _slow_rerun(tmp_path, monkeypatch)
    with pytest.raises(subprocess.TimeoutExpired):
        optimize_rrd(str(path), timeout=2.0)
    assert path.read_bytes() == before
    assert sorted(f.name for f in tmp_path.glob("live.rrd*")) == ["live.rrd", "live.rrd.pid"]   # no partial
    assert _gone(tmp_path / "live.rrd.pid")
    assert optimize_budget_s(str(path)) == OPTIMIZE_MIN_S          # small file: the floor
    big = tmp_path / "big.rrd"
    with open(big, "wb") as f:
        f.truncate(1_000_000_000)                                  # 1 GB (sparse)
    assert optimize_budget_s(str(big)) > 3 * 0.08 * 1000           # 3x the ~0.08 s/MB measured here


def test_sigterm_during_compaction_keeps_the_unoptimized_file(tmp_path, monkeypatch, capsys):
    """`beips telemetry` stopping: a SIGTERM while the recording is compacted (the launcher's second
    Ctrl-C) ends the compaction - compactor killed, partial output removed, the live file kept - and the
    node says so; the previous SIGTERM handler is back afterwards."""
    import signal
    import threading

    from rt.cli.telemetry import _optimize
    path, before = _slow_rerun(tmp_path, monkeypatch)
    started = tmp_path / "live.rrd.pid"

    def _term_when_started():
        deadline = time.monotonic() + 20
        while not started.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(os.getpid(), signal.SIGTERM)

    before_handler = signal.getsignal(signal.SIGTERM)
    t = threading.Thread(target=_term_when_started)
    t0 = time.monotonic()
    t.start()
    _optimize(str(path))
    t.join()
    assert time.monotonic() - t0 < 30                              # not the compactor's 60 s
    assert "compaction interrupted (the unoptimized file is kept)" in capsys.readouterr().err
    assert path.read_bytes() == before
    assert sorted(f.name for f in tmp_path.glob("live.rrd*")) == ["live.rrd", "live.rrd.pid"]   # no partial
    assert _gone(started)
    assert signal.getsignal(signal.SIGTERM) is before_handler


def test_every_nodes_timing_report_lands_at_its_sim_time_and_a_bad_one_is_counted(tmp_path):
    """A node's time meter, published on the zenoh interface's timing key, becomes /timing/<node>/... in the
    recording at the report's sim time; its shares are what the node did (a known 0.3 s wait and 0.1 s of
    CPU work, timed independently here); a report that is not one is counted and dropped."""
    import rerun as rr

    from rt.bus.urls import open_bus
    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import new_recording
    from rt.timing.meter import KINDS, Meter, TimingReporter
    meter = Meter(every=1)
    meter.to("wait")
    time.sleep(0.3)
    meter.to("compute")
    t0 = time.thread_time()
    while time.thread_time() - t0 < 0.1:
        pass
    meter.to("other")
    meter.step()
    port = _free_port()
    chan = f"timing_{os.getpid()}"
    pub = open_bus(f"zenoh:{chan}?listen=tcp/127.0.0.1:{port}")
    sub = open_bus(f"zenoh:{chan}?connect=tcp/127.0.0.1:{port}&stream=log")
    path = tmp_path / "timing.rrd"
    rec = new_recording("beips_test")
    rec.set_sinks(rr.FileSink(str(path), write_footer=False))
    node = TelemetryNode(sub, rec, send_blueprint=False).start()
    try:
        rep = TimingReporter(pub, "PLANT", meter)
        deadline = time.monotonic() + 20
        while rep.sent == 0 and time.monotonic() < deadline:     # until the telemetry's subscriber matches
            rep.final(12.5)
            time.sleep(0.05)
        assert rep.sent >= 1
        pub.publish_timing("PLANT", b"not a report")
        deadline = time.monotonic() + 10
        while node.stats["timing_reports"]["bad"] == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        stats = node.stop()
    finally:
        pub.shutdown()
        sub.shutdown()
        rec.flush()
        rec.disconnect()
    assert stats["timing_reports"]["received"] >= 1 and stats["timing_reports"]["bad"] == 1
    data = read_rrd(path)
    wait, comp = data["/timing/PLANT/share/wait"], data["/timing/PLANT/share/compute"]
    assert wait["sim"][0] == int(12.5e9)                    # at the report's sim time
    w, c = wait["v"][0], comp["v"][0]                       # shares of all its wall time so far
    assert w / (w + c) == pytest.approx(0.75, abs=0.08)      # 0.3 s waited, 0.1 s computed
    assert sum(data[f"/timing/PLANT/share/{k}"]["v"][0] for k in KINDS) == pytest.approx(1.0, abs=0.01)
    assert data["/timing/PLANT/cpu/compute"]["v"][0] == pytest.approx(0.1 / (12.5 / 60), rel=0.2)
