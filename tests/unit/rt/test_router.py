"""`beips router`'s configuration checks (rt/bus/zenoh/router.py) and the spread bench's generated
configuration (rt/bench/multihost.py): what is refused, naming file and key, and what the generated
access control allows."""
from __future__ import annotations

import json
import os

import pytest

from rt.bus.zenoh.router import RouterConfigError, access_control, key_at, load_config
from rt.bench.multihost import json5, node_url, render, router_config

GOOD = '{\n  mode: "router",\n  listen: { endpoints: ["tcp/127.0.0.1:7447"] },\n  scouting: { multicast: { enabled: false } },\n}\n'


def _load(tmp_path, text, **kw):
    p = tmp_path / "router.json5"
    p.write_text(text)
    return load_config(str(p), **kw)


def test_a_good_config_loads(tmp_path):
    rc = _load(tmp_path, GOOD)
    assert rc.listen == ["tcp/127.0.0.1:7447"] and rc.connect == []


@pytest.mark.parametrize("text, key, what", [
    (GOOD.replace("enabled: false", "enabeld: false"), "scouting/multicast/enabeld", "unknown field `enabeld`"),
    (GOOD.replace("enabled: false", "enabled: true"), "scouting/multicast/enabled", "multicast scouting must be off"),
    (GOOD.replace("  scouting: { multicast: { enabled: false } },\n", ""), "scouting/multicast/enabled",
     "multicast scouting must be off"),
    (GOOD.replace('"router"', '"peer"'), "mode", "runs a router"),
    (GOOD.replace('"router"', '"routr"'), "mode", "unknown variant `routr`"),
    (GOOD.replace("tcp/127.0.0.1:7447", "tcp/0.0.0.0:7447"), "listen/endpoints", "is not loopback"),
    (GOOD.replace('"tcp/127.0.0.1:7447"', ""), "listen/endpoints", "empty"),
    (GOOD.replace("  mode", '  connect: { endpoints: ["tcp/192.0.2.1:7447"] },\n  mode'), "connect/endpoints",
     "is not loopback"),
    (GOOD.replace("  mode", '  transport: { link: { tls: { root_ca_certificate: "/nonexistent/ca.pem" } } },\n'
                  "  mode"), "transport/link/tls/root_ca_certificate", "no such file"),
    (GOOD.replace("  mode", '  access_control: { rules: [{ id: "r", messages: ["pot"] }] },\n  mode'),
     "access_control/rules/0/messages/0", "unknown variant `pot`"),
])
def test_refused_naming_file_and_key(tmp_path, text, key, what):
    with pytest.raises(RouterConfigError) as e:
        _load(tmp_path, text)
    msg = str(e.value)
    assert msg.startswith(f"router.json5: {key}: "), msg
    assert what in msg and "\n" not in msg and ".rs:" not in msg


EXPOSED = GOOD.replace('["tcp/127.0.0.1:7447"]', '["tcp/127.0.0.1:7447", "tls/0.0.0.0:7448"]')
MTLS = '  transport: { link: { tls: { enable_mtls: true } } },\n'
USRPWD = '  transport: { auth: { usrpwd: { dictionary_file: "USERS" } } },\n'
ACL = '  access_control: { enabled: true, default_permission: "deny" },\n'


@pytest.mark.parametrize("auth", [MTLS, USRPWD])
def test_secure_endpoints_may_leave_loopback_authenticated_under_access_control(tmp_path, auth):
    (tmp_path / "users.txt").write_text("PLANT:x\n")
    rc = _load(tmp_path, EXPOSED.replace("  mode", auth.replace("USERS", str(tmp_path / "users.txt")) + ACL + "  mode"))
    assert rc.listen[1] == "tls/0.0.0.0:7448"


@pytest.mark.parametrize("extra, key, what", [
    ("", "listen/endpoints", "admits anyone unless sessions authenticate"),      # the config
    (ACL, "listen/endpoints", "admits anyone unless sessions authenticate"),
    (MTLS, "access_control", "give access control"),
    (MTLS + '  access_control: { enabled: true, default_permission: "allow" },\n', "access_control",
     "give access control"),
    (MTLS.replace("true", "false") + ACL, "listen/endpoints", "admits anyone"),
])
def test_an_exposed_listener_without_authentication_or_access_control_is_refused(tmp_path, extra, key, what):
    with pytest.raises(RouterConfigError) as e:
        _load(tmp_path, EXPOSED.replace("  mode", extra + "  mode"))
    msg = str(e.value)
    assert msg.startswith(f"router.json5: {key}: tls/0.0.0.0:7448 is not loopback"), msg
    assert what in msg and "\n" not in msg


@pytest.mark.parametrize("text, what", [
    ("{ a: " + "[" * 50_000 + "]" * 50_000 + " }", "line 1: nested deeper than 32"),     # zenoh's parser: SIGSEGV
    ("{\n" + "{ a: " * 40 + "1" + " }" * 40 + "\n}", "line 2: nested deeper than 32"),
    ("{ s: '" + "[" * 100 + "' }", "unknown field `s`"),         # brackets in a string are not nesting
])
def test_config_parsing_is_bounded(tmp_path, text, what):
    with pytest.raises(RouterConfigError, match=what.replace("[", r"\[")):
        _load(tmp_path, text)


@pytest.mark.parametrize("make, what", [
    (lambda p: p.write_bytes(b"{ mode: \"router\" \xff }"), "not UTF-8"),
    (lambda p: p.mkdir(), "a directory"),
    (lambda p: os.mkfifo(p), "not a regular file"),
    (lambda p: p.symlink_to("/dev/zero"), "not a regular file"),
    (lambda p: None, "cannot read it"),
])
def test_an_unreadable_config_is_one_line(tmp_path, make, what):
    p = tmp_path / "router.json5"
    make(p)
    with pytest.raises(RouterConfigError, match=what):
        load_config(str(p))


def test_own_credentials_from_a_file(tmp_path):
    (tmp_path / "pw").write_text("s3cret\n")
    rc = _load(tmp_path, GOOD, user="hil-b", password_file=str(tmp_path / "pw"))
    assert json.loads(rc.config.get_json("transport/auth/usrpwd/password")) == "s3cret"
    assert json.loads(rc.config.get_json("transport/auth/usrpwd/user")) == "hil-b"
    with pytest.raises(RouterConfigError, match="together"):
        _load(tmp_path, GOOD, user="hil-b")
    with pytest.raises(RouterConfigError, match="the password: cannot read it"):
        _load(tmp_path, GOOD, user="hil-b", password_file=str(tmp_path / "nope"))


def test_key_at_follows_nesting_arrays_and_comments():
    text = '{\n  // a: {\n  b: { "c": [1, {d: 2}] },\n}'
    line = text.splitlines()[2]
    assert key_at(text, 3, line.index("d:") + 1) == "b/c/1/d"
    assert key_at(text, 3, line.index("1") + 1) == "b/c/0"


def test_access_control_is_default_deny_and_puts_only_own_keys():
    acl = access_control({"A": {"user": "A", "keys": ["k/frames/A"]}, "m": {"cert": "m", "keys": ["k/frames/B"]}},
                         ["k/**"])
    assert acl["default_permission"] == "deny"
    puts = {r["id"]: r["key_exprs"] for r in acl["rules"] if r["messages"] == ["put"] and r["flows"] == ["ingress"]}
    assert puts == {"put-A": ["k/frames/A"], "put-m": ["k/frames/B"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["A"] == {"id": "A", "usernames": ["A"], "interfaces": ["lo"]}
    assert subjects["m"] == {"id": "m", "cert_common_names": ["m"], "link_protocols": ["tls"]}
    with pytest.raises(ValueError):
        access_control({"x": {"user": "x", "cert": "x", "keys": []}}, ["k/**"])


def _machine_b(tmp_path):
    return router_config("hil-b", ["CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL"], {"hil-a": ["PLANT"]},
                         connect=["tls/192.0.2.1:7448"], directory=str(tmp_path))


def test_generated_config_is_accepted_by_zenoh_and_the_router(tmp_path):
    for f in ("ca.pem", "hil-b.pem", "hil-b.key", "users.txt"):
        (tmp_path / f).write_text("x")
    cfg = _machine_b(tmp_path)
    text = render(cfg, "hil-b", ["CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL"], directory=str(tmp_path))
    assert "--user hil-b --password-file" in text
    rc = _load(tmp_path, text)
    assert rc.listen == ["tcp/127.0.0.1:7447"] and rc.connect == ["tls/192.0.2.1:7448"]
    acl = json.loads(rc.config.get_json("access_control"))
    puts = {r["id"]: r["key_exprs"] for r in acl["rules"] if r["flows"] == ["ingress"] and r["messages"] == ["put"]}
    assert puts["put-DRV1_CTRL"] == ["beips/can/bench/frames/DRV1_CTRL"]
    assert puts["put-machine hil-a"] == ["beips/can/bench/frames/PLANT", "beips/can/bench/log",
                                         "beips/can/bench/lane/*"]


def test_generated_config_refuses_what_cannot_work():
    with pytest.raises(ValueError, match="two machines"):
        router_config("a", ["PLANT"], {"b": ["PLANT"]})
    with pytest.raises(ValueError, match="over TLS"):
        router_config("a", ["PLANT"], {}, listen=["tcp/0.0.0.0:7448"])
    with pytest.raises(ValueError, match="bad source tag"):
        router_config("a", ["PL/ANT"], {})


def test_node_urls_are_the_launchers():
    from rt.bus.urls import parse_bus_url
    u = parse_bus_url(node_url("CHG_CTRL", port=7500, directory="/d")).options
    assert u == {"connect": ["tcp/127.0.0.1:7500"], "mode": "client", "auth_user": "CHG_CTRL",
                 "auth_password_file": "/d/CHG_CTRL.pw", "tag": "CHG_CTRL", "lane": 100}
    assert parse_bus_url(node_url("DRV1_CTRL")).options["accept_from"] == ["PLANT"]
    assert parse_bus_url(node_url("PLANT")).options["tag"] == "PLANT"


def test_json5_is_read_back_by_zenoh(tmp_path):
    """json5() output, parsed by zenoh, gives the same values (zenoh drops nothing, adds only nulls)."""
    import zenoh
    cfg = _machine_b(tmp_path)
    back = zenoh.Config.from_json5(json5({k: cfg[k] for k in ("mode", "listen", "connect", "scouting",
                                                              "access_control")}))

    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if x is not None}
        return [strip(x) for x in v] if isinstance(v, list) else v
    for key in ("access_control", "scouting/multicast/enabled", "connect/endpoints"):
        want = cfg
        for part in key.split("/"):
            want = want[part]
        assert strip(json.loads(back.get_json(key))) == want, key


def test_the_configuration_in_the_manual_is_the_generated_one():
    """docs/security.md shows `beips router --example-config` for machine hil-a: it must be what the
    command prints."""
    from pathlib import Path
    page = (Path(__file__).resolve().parents[3] / "docs" / "security.md").read_text()
    shown = page.split("```json5\n", 1)[1].split("\n```", 1)[0]
    cfg = router_config("hil-a", ["PLANT"], {"hil-b": ["CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL"]},
                        ["tls/192.168.10.1:7448"])
    assert shown == json5(cfg)
    assert "--example-config --host hil-a --nodes PLANT" in page


@pytest.mark.subprocess
def test_the_lab_writes_secrets_for_their_owner_only_and_configs_the_router_accepts(tmp_path):
    """tools/multihost_lab.py: private keys, passwords and user files 0600, directories 0700; each
    machine's router.json5 (a TLS listener off loopback) passes load_config's exposed-listener check."""
    import importlib.util
    import stat
    from pathlib import Path
    repo = Path(__file__).resolve().parents[3]
    spec = importlib.util.spec_from_file_location("multihost_lab", repo / "tools" / "multihost_lab.py")
    lab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lab)
    dirs = lab.make_lab(tmp_path / "lab", {"hil-a": ("192.0.2.1", ["PLANT"]), "hil-b": ("192.0.2.2", ["CONV_CTRL"])})
    mode = lambda p: stat.S_IMODE(os.stat(p).st_mode)      # noqa: E731
    assert mode(tmp_path / "lab") == 0o700 and mode(tmp_path / "lab" / "ca.key") == 0o600
    for d in dirs.values():
        assert mode(d) == 0o700
        secrets = [*d.glob("*.pw"), *d.glob("*.key"), d / "users.txt"]
        assert len(secrets) >= 4 and all(mode(p) == 0o600 for p in secrets), {p.name: oct(mode(p)) for p in secrets}
        rc = load_config(str(d / "router.json5"))
        assert any(ep.startswith("tls/192.0.2.") for ep in rc.listen + rc.connect)


def test_a_wrong_password_fails_within_seconds_with_a_line_that_says_so(tmp_path, capsys):
    """A client whose router refuses its credentials used to retry forever (open_bus: 200 s and on;
    `beips plant --join-timeout 20`: 300 s). Now: ZenohAuthError after a few refusals, and `beips plant`
    exits with status 2 and that line; the right password opens as before."""
    import time

    from rt.bench.launcher import free_port
    from rt.bus.urls import open_bus
    from rt.bus.zenoh.router import Router
    from rt.bus.zenoh.session import ZenohAuthError
    from rt.cli import main
    port = free_port()
    (tmp_path / "users.txt").write_text("PLANT:right\n")
    (tmp_path / "right.pw").write_text("right\n")
    (tmp_path / "wrong.pw").write_text("wrong\n")
    router = Router(_load(tmp_path, GOOD.replace("7447", str(port)).replace(
        "  mode", f'  transport: {{ auth: {{ usrpwd: {{ dictionary_file: "{tmp_path}/users.txt" }} }} }},\n  mode')))
    url = f"zenoh:auth?connect=tcp/127.0.0.1:{port}&mode=client&auth_user=PLANT&auth_password_file={tmp_path}/"
    try:
        bus = open_bus(url + "right.pw")
        bus.shutdown()
        t0 = time.monotonic()
        with pytest.raises(ZenohAuthError, match=f"tcp/127.0.0.1:{port} refused the session 3 times for user "
                                                 "PLANT: wrong password"):
            open_bus(url + "wrong.pw")
        assert time.monotonic() - t0 < 30.0
        rc = main(["plant", "--bus", url + "wrong.pw", "--join-timeout", "20", "--rt-priority", "0",
                   "--no-progress", "--until", "1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and "wrong password" in err[0], err
    finally:
        router.close()
