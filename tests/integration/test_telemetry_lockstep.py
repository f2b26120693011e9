"""Telemetry during a real lockstep run (`beips run`, every node its own process): the recording read back
with rerun.chunk.RrdReader has every expected entity, one sample per frame on the bus (the CAN log is the
independent record of the bus), values equal to the frames decoded with cantools, and `rerun rrd verify`
accepts it."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

import dbc
from test_telemetry import read_rrd, rrd_verify

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def lockstep_record(tmp_path_factory, short_profile):
    rec = tmp_path_factory.mktemp("telemetry-run")
    home = tmp_path_factory.mktemp("home")
    env = {"HOME": str(home), "CI": "true", "PATH": "/usr/bin:/bin"}
    import os
    env = dict(os.environ, **env)
    r = subprocess.run([sys.executable, "-m", "rt.cli", "run", "--profile", str(short_profile), "--until", "8",
                        "--record", str(rec), "--no-progress"], cwd=REPO, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert not any(home.iterdir()), "rerun wrote into HOME"
    return rec, home


def test_recording_matches_the_bus(lockstep_record):
    rec, home = lockstep_record
    db = cantools.database.Database()
    db.add_dbc_file(str(dbc.DAQ))
    db.add_dbc_file(str(dbc.HIL))
    frames = [m for m in can.LogReader(str(rec / "can.log"))]
    by_name: dict[str, list] = {}
    for m in frames:
        msg = db.get_message_by_frame_id(m.arbitration_id)
        by_name.setdefault(msg.name, []).append(msg.decode(bytes(m.data), decode_choices=False))
    data = read_rrd(rec / "telemetry.rrd")
    for ent in ("/battery/soc", "/dcbus/voltage", "/drive1/speed_rpm", "/vessel/speed", "/power/battery"):
        assert ent in data, ent
    assert {"SimClock", "DcBus_Status", "Drv1_Cmd", "ConvCtrl_Ack", "Eng1_Signals"} <= set(by_name)
    for name, decoded in by_name.items():
        for sig in db.get_message_by_name(name).signals:
            ent = f"/can/{name}/{sig.name}"
            assert ent in data, ent
            got = np.array(data[ent]["v"], dtype=float)
            want = np.array([d[sig.name] for d in decoded], dtype=float)
            assert got.shape == want.shape, (ent, got.shape, want.shape)
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9, err_msg=ent)
    rc, out = rrd_verify(rec / "telemetry.rrd", home)
    assert rc == 0, out


def test_every_node_says_where_its_time_goes(lockstep_record):
    """summary.json has each node's time table (the plant, the four controllers, the telemetry node), every
    node's kinds adding up to its wall time; the recording shows the same nodes under /timing/<node>/."""
    import json

    from rt.timing.meter import KINDS
    rec, _home = lockstep_record
    nodes = json.loads((rec / "summary.json").read_text())["timing"]["nodes"]
    every = {"PLANT", "CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL", "TELEMETRY"}
    assert set(nodes) == every
    for name, use in nodes.items():
        assert abs(sum(use["kinds"][k]["share"] for k in KINDS) - 1.0) < 0.01, name
    data = read_rrd(rec / "telemetry.rrd")
    for name in every:
        shares = [data[f"/timing/{name}/share/{k}"]["v"][-1] for k in KINDS]
        assert sum(shares) == pytest.approx(1.0, abs=0.01), name
        assert all(0.0 <= v <= 1.0 for v in shares), name
