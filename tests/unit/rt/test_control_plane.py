"""The control plane (rt/control): every request gets a one-line reply - the bad payloads of a tester
included - and none of them disturbs the plant; only requests with the run's token are served; the
fault list is bounded; the token file is the run user's alone.

The server is the plant node's own (its handlers, `PlantNode.control_handlers`), answering payload bytes
as the Zenoh queryable passes them (`ControlServer.answer`) on the in-process bench, which then steps on.
"""
from __future__ import annotations

import json
import os
import stat
import time

import pytest

from rt.base.check import ConfigError
from rt.bench.inprocess import InProcessBench
from rt.control.server import ControlServer
from rt.control.token import TOKEN_FILE, read_token, write_token
from rt.faults.injector import MAX_HELD

TOKEN = "0123456789abcdef0123456789abcdef"


@pytest.fixture(scope="module")
def rig():
    r = InProcessBench(profile="LP1", soc0=0.8)
    server = ControlServer(None, token=TOKEN)
    for op, (handler, fields) in r.node.control_handlers().items():
        server.register(op, handler, fields)
    r.server = server
    yield r
    r.close()


def _ask(rig, payload) -> dict:
    raw = payload if isinstance(payload, bytes) else json.dumps(payload).encode() if not isinstance(payload, str) \
        else payload.encode()
    res = rig.server.answer(raw)
    json.dumps(res)                                  # the reply is JSON
    return res


def _req(**kw) -> dict:
    return {"token": TOKEN, **kw}


DEEP = "[" * 30_000 + "]" * 30_000             # within the size bound: refused by its depth
BAD = [
    # the payloads
    ("param get 5", _req(op="param", get=5), "field 'get'"),
    ("param set unknown key", _req(op="param", set={"charger.p_maxx": 1.0}), "did you mean 'charger.p_max'"),
    ("param set 10^400", json.dumps(_req(op="param")).replace("}", ', "set": {"charger.p_max": 1' + "0" * 400 + "}}"),
     "not a finite number"),
    ("helm 10^400", json.dumps(_req(op="helm")).replace("}", ', "set": {"Drv1SpeedRef": 1' + "0" * 400 + "}}"),
     "Drv1SpeedRef"),
    ("inject value x", _req(op="inject", kind="string_lost", value="x"), "field 'value': must be a finite number"),
    ("inject delay x", _req(op="inject", kind="delay", message="Drv1_Cmd", value="x"), "field 'value'"),
    ("inject prob null", _req(op="inject", kind="drop", message="Drv1_Cmd", prob=None), "field 'prob'"),
    ("200,000-deep", ("[" * 200_000 + "]" * 200_000).encode(), "at most 65,536"),
    ("30,000-deep", DEEP.encode(), "nested deeper than"),
    ("30,000-deep in an object", ('{"op": "list", "x": ' + DEEP + "}").encode(), "nested deeper than"),
    # more of the same kind
    ("not JSON", b"{op: list}", "not valid JSON"),
    ("not UTF-8", b'{"op": "list", "x": "\xff"}', "not UTF-8"),
    ("too long", b'{"op": "list", "x": "' + b"x" * 70_000 + b'"}', "at most 65,536"),
    ("long string", _req(op="inject", kind="stop", message="M" * 5000), "characters"),
    ("a list", [1, 2], "give a JSON object"),
    ("a number", 5, "give a JSON object"),
    ("no op", _req(), "unknown control op None"),
    ("op a list", _req(op=[1]), "unknown control op [1]"),
    ("unknown op", _req(op="injct"), "did you mean 'inject'"),
    ("NaN", ('{"op": "param", "token": "%s", "set": {"charger.p_max": NaN}}' % TOKEN).encode(), "not valid JSON"),
    ("clear id x", _req(op="clear", id="x"), "field 'id'"),
    ("clear id true", _req(op="clear", id=True), "field 'id'"),
    ("list extra", _req(op="list", all=True), "unknown field 'all'"),
    ("helm set list", _req(op="helm", set=[1]), "field 'set'"),
    ("helm clear 1", _req(op="helm", clear=1), "field 'clear'"),
    ("helm unknown", _req(op="helm", set={"Speed": 1}), "unknown set-point 'Speed'"),
    ("param get unknown", _req(op="param", get=["x"]), "'x' is not a live parameter"),
    ("param get a number in a list", _req(op="param", get=[5]), "5 is not a live parameter"),
    ("param set empty", _req(op="param", set={}), "'set' must be an object"),
    ("inject unknown field", _req(op="inject", kind="stop", mesage="Drv1_Cmd"), "did you mean 'message'"),
    ("inject kind list", _req(op="inject", kind=["stop"]), "field 'kind'"),
    ("inject index 1.5", _req(op="inject", kind="conv_fail", index=1.5), "field 'index'"),
    ("inject string_lost 25", _req(op="inject", kind="string_lost", value=25), "1..19"),
    ("inject duration -1", _req(op="inject", kind="shore_lost", duration=-1), "field 'duration'"),
    ("no token", {"op": "list"}, "token"),
    ("wrong token", {"op": "list", "token": "f" * 32}, "token"),
    ("token a number", {"op": "list", "token": 5}, "token"),
]


@pytest.mark.parametrize("name,payload,expect", BAD, ids=[b[0] for b in BAD])
def test_a_bad_request_gets_a_one_line_error_reply(rig, name, payload, expect):
    res = _ask(rig, payload)
    assert res["ok"] is False, res
    assert expect in res["error"] and "\n" not in res["error"] and len(res["error"]) < 400, res["error"][:500]
    assert "Traceback" not in res["error"] and "TypeError" not in res["error"], res["error"]


def test_the_plant_steps_on_after_every_bad_request_and_good_ones_work(rig):
    """After all of the above the bench steps as before, and well-formed requests are served."""
    t0 = rig.node.t
    rig.run(0.5)
    assert rig.node.t == pytest.approx(t0 + 0.5)
    res = _ask(rig, _req(op="inject", kind="stop", message="Drv1_Cmd", duration=0.2))
    assert res["ok"] and res["fault"] == "stop message=Drv1_Cmd", res
    res = _ask(rig, _req(op="param", set={"charger.p_max": 1.5e6}))
    assert res["ok"] and res["params"][0]["pending"] == 1.5e6, res
    res = _ask(rig, _req(op="helm", set={"Drv1SpeedRef": 900}))
    assert res["ok"] and res["override"] == {"Drv1SpeedRef": 900}, res
    rig.run(0.5)
    assert [f.kind for f in rig.node.injector.faults] == [] and rig.node.injector.ended[-1].kind == "stop"
    assert _ask(rig, _req(op="helm", clear=True))["ok"]
    assert _ask(rig, _req(op="list"))["ok"]


def test_the_fault_list_is_bounded_and_costs_no_step_time_once_cleared(rig):
    """20,000 injections: the first MAX_HELD are held, the rest refused with one line; after `clear` the
    held list is empty again, the ended ones are kept only as a bounded history, and a step costs what it
    cost before (process time per step, compared on this machine in this run)."""
    inj = rig.node.injector
    inj.clear()
    rig.run(0.1)

    def step_cost(n: int = 50) -> float:
        c0 = time.process_time()
        for _ in range(n):
            inj.update(rig.node.t, rig.node.plant)
        return (time.process_time() - c0) / n
    before = step_cost()
    replies = [_ask(rig, _req(op="inject", kind="shore_lost", start=1e6)) for _ in range(20_000)]
    ok = sum(r["ok"] for r in replies)
    assert ok == MAX_HELD and len(inj.faults) == MAX_HELD, ok
    refused = {r["error"] for r in replies if not r["ok"]}
    assert len(refused) == 1 and f"at most {MAX_HELD}" in refused.pop()
    assert _ask(rig, _req(op="clear", id=None))["cleared"] == MAX_HELD
    rig.run(0.05)
    assert inj.faults == [] and len(inj.ended) <= 256 and inj.n_ended >= MAX_HELD
    assert step_cost() < 3 * before + 20e-6
    listing = _ask(rig, _req(op="list"))
    assert listing["ok"] and len(listing["faults"]) <= 256 and listing["ended_not_listed"] >= 0
    assert _ask(rig, _req(op="inject", kind="shore_lost", start=1e6))["ok"]       # room again


def test_the_token_file_is_the_run_users_alone(tmp_path):
    token, path = write_token(tmp_path)
    assert path == tmp_path / TOKEN_FILE and stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert read_token(path) == token and len(token) == 32
    token2, _ = write_token(tmp_path)                 # a new run in the same directory: a new token
    assert token2 != token and read_token(path) == token2
    os.chmod(path, 0o644)
    with pytest.raises(ConfigError, match=r"readable by other users \(mode 0644\)"):
        read_token(path)
    (tmp_path / "x").write_text("not a token\n")
    os.chmod(tmp_path / "x", 0o600)
    with pytest.raises(ConfigError, match="not a control token"):
        read_token(tmp_path / "x")
    with pytest.raises(ConfigError, match="cannot read it"):
        read_token(tmp_path / "missing")
    _, private = write_token(None)                    # no record directory: a private temporary one
    assert stat.S_IMODE(os.stat(private.parent).st_mode) == 0o700


# ------------------------------------------------------------------------------ kills: the launcher's own

@pytest.mark.subprocess
def test_a_kill_fault_signals_only_what_the_launcher_started(tmp_path):
    """The plant's kill hook asks the launcher over its kill channel; the launcher signals its own Popen
    by name. A PID written into pids.json (the issue's attack: an unrelated process's PID under
    CONV_CTRL) is never read, a name the launcher does not run is refused with the names it does, and a
    child that has ended is never signalled (its PID may be someone else's by now)."""
    import signal
    import subprocess
    import sys
    import threading

    from rt.bench.supervisor import Supervisor
    from rt.faults.processes import kill_channel, launcher_killer, serve_kills
    from rt.faults.spec import FaultSpecError, make_fault
    sleeper = [sys.executable, "-c", "import time; time.sleep(120)"]
    sup = Supervisor(echo=lambda *_: None)
    bystander = subprocess.Popen(sleeper)               # not the launcher's
    try:
        sup.start("DRV1_CTRL", sleeper)
        sup.start("CHG_CTRL", [sys.executable, "-c", "pass"])
        sup.wait("CHG_CTRL", 60)                        # ended: must never be signalled again
        (tmp_path / "pids.json").write_text(json.dumps({"CONV_CTRL": bystander.pid}))
        ours, theirs = kill_channel()
        threading.Thread(target=serve_kills, args=(ours, lambda: dict(sup.procs)), daemon=True).start()
        kill = launcher_killer(os.dup(theirs.fileno()))
        with pytest.raises(FaultSpecError, match=r"runs no process 'CONV_CTRL' now \(running: DRV1_CTRL\)"):
            kill(make_fault({"kind": "kill", "node": "CONV_CTRL"}, "t"))
        with pytest.raises(FaultSpecError, match="runs no process 'CHG_CTRL'"):
            kill(make_fault({"kind": "kill", "node": "CHG_CTRL"}, "t"))
        kill(make_fault({"kind": "kill", "node": "DRV1_CTRL"}, "t"))
        assert sup.wait("DRV1_CTRL", 60) == -signal.SIGKILL
        assert bystander.poll() is None                 # the PID in pids.json was never signalled
        ours.close()
        with pytest.raises(FaultSpecError, match="kill DRV1_CTRL"):
            kill(make_fault({"kind": "kill", "node": "DRV1_CTRL"}, "t"))     # the launcher has gone
    finally:
        bystander.kill()
        bystander.wait()
        sup.stop_all()
