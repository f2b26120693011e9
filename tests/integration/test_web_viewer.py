"""The served web viewer (`beips telemetry --serve`) in a real browser: Debian's chromium driven by Playwright.

What a user sees is read from the viewer itself, not from our code:
- the views of the blueprint, as the viewer reports them (`viewer_state()` of the Rerun web viewer's
  JavaScript handle, `window._handle` once the app started: the `GetViewerStateResponse` protobuf of
  Rerun's viewer-control API) and as drawn on screen (the egui AccessKit tree through the handle's
  `inspect()`: each view's title and its place in the 4 x 3 grid of the "Powertrain" tab);
- the SOC and DC-bus series drawn: coloured pixels across the plot regions of those two views in a
  screenshot taken after the data arrived, compared with one taken before (and with a view that gets no
  data, which must stay blank);
- served on 127.0.0.1 only: the viewer's HTTP and gRPC ports listen on 127.0.0.1 (from /proc/net/tcp),
  answer there and refuse on another address of this machine (127.0.0.2: a listener on 0.0.0.0 would
  answer it), and the browser fetched the page and the data from 127.0.0.1;
- nothing leaves the machine: every request the page and its workers make - as the browser reports them,
  nothing is intercepted or blocked by the test - goes to 127.0.0.1 (Rerun's own page would ask for web
  fonts, a version check, an examples manifest and analytics: rt/telemetry/webview.py serves it so that it
  does not).

The browser is /usr/bin/chromium (`tools/ensure-chromium.sh`, run by `make test`, installs it); Playwright
never downloads one. WebGL comes from SwiftShader (chromium's software rasteriser: the viewer shows
"Software rasterizer" in its top bar). Host names do not resolve in this browser (a request that did
leave would fail, but would still be counted). BEIPS_SCREENSHOT_DIR=DIR keeps the two screenshots.
"""
from __future__ import annotations

import errno
import os
import shutil
import socket
import struct
import subprocess
import time
from pathlib import Path
from urllib.parse import urlsplit

import can
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
WIDTH, HEIGHT = 1024, 680
#: chromium flags: no background traffic, no first-run UI, WebGL through SwiftShader (without the two
#: swiftshader flags headless chromium has no WebGL here and the viewer cannot start)
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-background-networking", "--disable-component-update",
    "--no-first-run", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
    "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
]
#: the whole scenario (page load, blueprint, data, screenshots) waits at most this long for a condition
WAIT_S = 240.0
STEPS = 200            # 2 s of sim time at 10 ms


@pytest.fixture
def chromium():
    """Path of Debian's chromium; installs it (tools/ensure-chromium.sh) as root with apt-get, else skips."""
    if not os.path.exists(CHROMIUM):
        if os.geteuid() != 0 or shutil.which("apt-get") is None:
            pytest.skip("Debian's chromium is not installed (/usr/bin/chromium) and this is not root with "
                        "apt-get to install it: run tools/ensure-chromium.sh as root")
        r = subprocess.run(["bash", str(ROOT / "tools" / "ensure-chromium.sh")], capture_output=True, text=True,
                           timeout=900)
        if not os.path.exists(CHROMIUM):
            pytest.fail(f"tools/ensure-chromium.sh did not install chromium:\n{r.stdout}{r.stderr}")
    return CHROMIUM


@pytest.fixture
def quiet_env(tmp_path, monkeypatch):
    """Nothing written to the real HOME (Playwright's driver and chromium's profile live in tmp_path),
    no browser download, Rerun analytics off."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("CI", "true")
    monkeypatch.setenv("PLAYWRIGHT_BROWSERS_PATH", str(tmp_path / "pw-browsers"))
    monkeypatch.setenv("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    for k in ("DISPLAY", "WAYLAND_DISPLAY", "FORCE_RERUN_ANALYTICS"):
        monkeypatch.delenv(k, raising=False)
    return home


# --- frames: a short discharge, SOC and DC bus only --------------------------------------------------------
def soc_and_dc_bus_frames(steps: int = STEPS) -> list[can.Message]:
    """SimClock every 10 ms step, Batt_Status and DcBus_Status every step: SOC falling from 90 % to 80 %,
    the DC bus at 750 V with a 10 V ripple, one converter active. Nothing for the drives."""
    from rt.frames.codec import Codec
    codec = Codec()
    out = []
    for k in range(steps):
        t = k * 0.01
        out.append(codec.encode("SimClock", {"StepIndex": k, "SimTime": t}))
        out.append(codec.encode("Batt_Status", {"Vbatt": 700.0, "Ibatt": 1000.0, "SOC": 0.90 - 0.10 * k / steps,
                                                "Temp": 25.0}))
        out.append(codec.encode("DcBus_Status", {"Vdc": 750.0 + 10.0 * np.sin(2 * np.pi * t), "ConvPower": 500.0,
                                                 "ConvActive": 1, "Conv1Mode": 1, "Conv2Mode": 0,
                                                 "LoadPower": 500.0}))
    return out


# --- sockets -------------------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> list[str]:
    """Local addresses of the LISTEN sockets on `port` (IPv4 and IPv6), from /proc/net/tcp and tcp6."""
    out = []
    for f, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            lines = Path(f).read_text().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            parts = ln.split()
            ip_hex, port_hex = parts[1].split(":")
            if parts[3] != "0A" or int(port_hex, 16) != port:
                continue
            raw = bytes.fromhex(ip_hex)
            if v6:    # four 32-bit words, each in host (little-endian) order
                raw = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
                out.append(socket.inet_ntop(socket.AF_INET6, raw))
            else:
                out.append(socket.inet_ntop(socket.AF_INET, raw[::-1]))
    return out


def connect_errno(host: str, port: int) -> int:
    """0 if a TCP connection to host:port is accepted, else the errno (ECONNREFUSED when nothing listens)."""
    with socket.socket() as s:
        s.settimeout(5)
        return s.connect_ex((host, port))


# --- the viewer's own reports: protobuf (viewer state) and MessagePack (egui inspection) --------------------
def _varint(b: bytes, i: int) -> tuple[int, int]:
    x = shift = 0
    while True:
        c = b[i]
        i += 1
        x |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return x, i


def pb_fields(b: bytes) -> dict[int, list]:
    """Protobuf wire format -> {field number: [values]} (varints as int, length-delimited as bytes)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _varint(b, i)
        elif wire == 2:
            n, i = _varint(b, i)
            v, i = b[i:i + n], i + n
        elif wire in (1, 5):
            n = 8 if wire == 1 else 4
            v, i = b[i:i + n], i + n
        else:
            raise ValueError(f"protobuf wire type {wire}")
        out.setdefault(num, []).append(v)
    return out


def viewer_views(page) -> list[dict]:
    """The views of the viewer's current blueprint (GetViewerStateResponse.views, field 5; ViewerView:
    view_id 1, class 2, name 3, origin 4, visible 5, reports 6)."""
    state = pb_fields(bytes(page.evaluate("Array.from(window._handle.viewer_state())")))
    views = []
    for raw in state.get(5, []):
        f = pb_fields(raw)
        views.append({"class": f.get(2, [b""])[0].decode(), "name": f.get(3, [b""])[0].decode(),
                      "origin": f.get(4, [b""])[0].decode(), "visible": bool(f.get(5, [0])[0]),
                      "reports": [pb_fields(r) for r in f.get(6, [])]})
    return views


def viewer_timelines(page) -> dict[str, tuple[int, int] | None]:
    """{timeline name: (first, last) time or None while it holds no data} of the open recordings
    (GetViewerStateResponse.recordings 3; ViewerRecording.timelines 2; ViewerTimeline: timeline 1 with
    Timeline.name 1, time_range 3 with TimeRange.min 1, max 2; zeros are left out on the wire)."""
    state = pb_fields(bytes(page.evaluate("Array.from(window._handle.viewer_state())")))
    out = {}
    for rec in state.get(3, []):
        for tl in pb_fields(rec).get(2, []):
            f = pb_fields(tl)
            name = pb_fields(f[1][0])[1][0].decode() if 1 in f else ""
            if 3 in f:
                r = pb_fields(f[3][0])
                out[name] = (r.get(1, [0])[0], r.get(2, [0])[0])
            else:
                out[name] = None
    return out


def unpack_msgpack(b: bytes):
    """MessagePack -> Python (the subset rmp-serde writes: nil, bool, ints, floats, str, bin, array, map)."""
    def one(i):
        t = b[i]
        i += 1
        if t <= 0x7F:
            return t, i
        if t >= 0xE0:
            return t - 0x100, i
        if 0x80 <= t <= 0x8F:
            return mapping(i, t & 0x0F)
        if 0x90 <= t <= 0x9F:
            return array(i, t & 0x0F)
        if 0xA0 <= t <= 0xBF:
            n = t & 0x1F
            return b[i:i + n].decode(), i + n
        if t in (0xC0, 0xC2, 0xC3):
            return {0xC0: None, 0xC2: False, 0xC3: True}[t], i
        if t in (0xC4, 0xC5, 0xC6, 0xD9, 0xDA, 0xDB):            # bin / str 8, 16, 32
            w = {0xC4: 1, 0xC5: 2, 0xC6: 4, 0xD9: 1, 0xDA: 2, 0xDB: 4}[t]
            n = int.from_bytes(b[i:i + w], "big")
            i += w
            v = b[i:i + n]
            return (v.decode() if t >= 0xD9 else v), i + n
        if t in (0xCA, 0xCB):
            w = 4 if t == 0xCA else 8
            return struct.unpack(">f" if w == 4 else ">d", b[i:i + w])[0], i + w
        if 0xCC <= t <= 0xD3:                                     # uint / int 8..64
            w = 1 << ((t - 0xCC) % 4)
            return int.from_bytes(b[i:i + w], "big", signed=t >= 0xD0), i + w
        if t in (0xDC, 0xDD, 0xDE, 0xDF):
            w = 2 if t in (0xDC, 0xDE) else 4
            n = int.from_bytes(b[i:i + w], "big")
            return (array if t <= 0xDD else mapping)(i + w, n)
        raise ValueError(f"msgpack type 0x{t:02x}")

    def array(i, n):
        out = []
        for _ in range(n):
            v, i = one(i)
            out.append(v)
        return out, i

    def mapping(i, n):
        out = {}
        for _ in range(n):
            k, i = one(i)
            v, i = one(i)
            out[k] = v
        return out, i

    return one(0)[0]


def accessibility_nodes(page) -> tuple[float, list[tuple[str, dict]]]:
    """(pixels_per_point, [(role, properties)]) of the viewer's AccessKit tree: egui_inspection's GetTree
    request (MessagePack string "GetTree") through the web handle's inspect()."""
    req = list(b"\xa7GetTree")
    raw = bytes(page.evaluate("async (b) => Array.from(await window._handle.inspect(new Uint8Array(b)))", req))
    _step, ppp, update = unpack_msgpack(raw)["Tree"]
    return ppp, [(node[0], node[-1]) for _id, node in update[0]]


# --- what is on screen ---------------------------------------------------------------------------------------
def plot_regions(nodes, names: list[str]) -> dict[str, tuple[int, int, int, int]]:
    """Screen rectangle (x0, y0, x1, y1) of each view's content, in points, from the AccessKit tree: a view
    is a pane (its top-left corner: below the title bar) and a title button; a grid cell reaches to the
    next column's pane and the next row's title, or to the edge of the viewport."""
    panes = {p["label"]: p["bounds"] for r, p in nodes if r == "pane" and "label" in p and "bounds" in p}
    titles = {p["label"]: p["bounds"] for r, p in nodes if r == "button" and "label" in p and "bounds" in p}
    vp = panes["Viewport"]
    xs = sorted({round(panes[n][0]) for n in names})
    ys = sorted({round(titles[n][1]) for n in names})
    out = {}
    for n in names:
        x0, y0 = round(panes[n][0]), round(panes[n][1])
        right = [x for x in xs if x > x0] + [round(vp[2])]
        below = [y for y in ys if y > y0] + [round(vp[3])]
        out[n] = (x0, y0, right[0], below[0])
    return out


def colour_coverage(png: Path, box, margin: int = 2) -> float:
    """Fraction of the columns of `box` (shrunk by `margin`) holding a coloured pixel (max - min channel > 60):
    a series drawn across the plot. Grid, axes, text and the time cursor are grey; a legend's coloured dots
    take a few columns. A line at the top or bottom of its plot (the auto-scaled range ends there) lies on
    the box's edge: hence the small margin."""
    from PIL import Image
    x0, y0, x1, y1 = box
    img = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)[y0 + margin:y1 - margin, x0 + margin:x1 - margin]
    chroma = img.max(axis=2) - img.min(axis=2)
    return float((chroma > 60).any(axis=0).mean())


def _wait(what: str, cond, end: float, every: float = 1.0):
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"the web viewer: {what} (waited {WAIT_S:g} s)")
        time.sleep(every)


def _expected_views():
    from rt.frames.database import default_database
    from rt.telemetry.blueprint import default_blueprint
    bp = default_blueprint(default_database())
    tabs = bp.root_container.contents
    return {t.name: [(v.class_identifier, v.name, list(v.contents or [])) for v in t.contents] for t in tabs}


@pytest.mark.slow
def test_web_viewer_in_chromium_shows_the_blueprint_and_the_series_on_127_0_0_1(tmp_path, chromium, quiet_env):
    """`--serve` as a user opens it: the blueprint's views on screen, SOC and DC bus drawn once 2 s of
    frames arrived, HTTP and gRPC on 127.0.0.1 only."""
    from playwright.sync_api import sync_playwright

    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import new_recording, open_sinks

    expected = _expected_views()
    power = [name for _cls, name, _c in expected["Powertrain"]]
    soc_view = next(n for _cls, n, c in expected["Powertrain"] if "+ /battery/soc" in c)
    dc_view = next(n for _cls, n, c in expected["Powertrain"] if "+ /dcbus/voltage" in c)
    empty_view = next(n for _cls, n, c in expected["Powertrain"] if "+ /drive1/torque" in c)   # gets no data

    web, grpc = _free_port(), _free_port()
    rec = new_recording("beips_test")
    sinks = open_sinks(rec, serve=True, web_port=web, grpc_port=grpc)
    rx = can.Bus(interface="virtual", channel="web_viewer")
    tx = can.Bus(interface="virtual", channel="web_viewer")
    node = TelemetryNode(rx, rec).start()
    before, after = tmp_path / "viewer_before_data.png", tmp_path / "viewer_with_data.png"
    requests, failed = [], []
    t0 = time.monotonic()
    end = t0 + WAIT_S
    try:
        # served on 127.0.0.1 only
        for port in (web, grpc):
            assert listening_addresses(port) == ["127.0.0.1"], (port, listening_addresses(port))
            assert connect_errno("127.0.0.1", port) == 0
            assert connect_errno("127.0.0.2", port) == errno.ECONNREFUSED, port

        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                         env={**os.environ, "HOME": str(quiet_env)})
            try:
                context = browser.new_context(viewport={"width": WIDTH, "height": HEIGHT}, device_scale_factor=1)
                context.on("request", lambda r: requests.append(r.url))        # the page's and its workers'
                context.on("requestfailed", lambda r: failed.append((r.url, r.failure)))
                page = context.new_page()
                response = page.goto(sinks.web_url)
                csp = response.headers.get("content-security-policy", "")
                # (polled from here: the page's Content-Security-Policy forbids the string evaluation of
                # Playwright's wait_for_function, as it forbids any other eval)
                _wait("the viewer app never started", lambda: page.evaluate("window._handle !== undefined"), end,
                      every=0.5)
                t_app = time.monotonic() - t0

                # the blueprint: every view of every tab, as the viewer has it
                names = {n for tab in expected.values() for _c, n, _x in tab}
                views = _wait("the blueprint's views never all appeared",
                              lambda: (lambda v: v if names <= {x["name"] for x in v} else None)(viewer_views(page)),
                              end)
                by_name = {v["name"]: v for v in views}
                for tab in expected.values():
                    for cls, name, _contents in tab:
                        assert by_name[name]["class"] == cls and by_name[name]["visible"], by_name[name]

                # ... and on screen: the Powertrain tab, its 12 views in a grid of 4 columns and 3 rows
                ppp, nodes = _wait("the Powertrain views are not on screen", lambda: (lambda t: t if set(power) <= {
                    p.get("label") for r, p in t[1] if r == "pane"} else None)(accessibility_nodes(page)), end)
                assert ppp == 1.0
                boxes = plot_regions(nodes, power)
                # the tab bar between the viewport's top and the first row of view titles: three tabs
                # (the tree gives tab buttons no label), the first (Powertrain) selected
                viewport = next(p["bounds"] for r, p in nodes if r == "pane" and p.get("label") == "Viewport")
                top = min(b[1] for b in boxes.values()) - 24
                tabs = sorted((p["bounds"][0], p.get("toggled")) for r, p in nodes if r == "button" and "label" not in p
                              and "bounds" in p and viewport[1] <= p["bounds"][1] and p["bounds"][3] <= top)
                assert list(expected) == ["Powertrain", "Raw CAN", "Where the time goes"]
                assert [t for _x, t in tabs] == ["true", "false", "false"], tabs
                assert len({b[0] for b in boxes.values()}) == 4 and len({b[1] for b in boxes.values()}) == 3, boxes
                for name, (x0, y0, x1, y1) in boxes.items():
                    assert 0 <= x0 < x1 <= WIDTH and 0 <= y0 < y1 <= HEIGHT and (x1 - x0) > 200 and (y1 - y0) > 80, \
                        (name, boxes[name])
                assert viewer_timelines(page).get("sim_time") is None      # no data yet

                def blank():        # nothing drawn before the data (a notification toast, which can cover a
                    page.screenshot(path=str(before))                   # view's corner for a few seconds, gone)
                    cov = {n: colour_coverage(before, boxes[n]) for n in (soc_view, dc_view, empty_view)}
                    return cov if max(cov.values()) < 0.05 else None
                _wait("a view was coloured before any data arrived", blank, end, every=1.0)

                # data arrives: SOC and DC bus drawn across their plots, the drive-torque view stays blank
                for f in soc_and_dc_bus_frames():
                    tx.send(f)
                last_ns = round((STEPS - 1) * 0.01 * 1e9)        # the last SimClock step, 1.99 s
                _wait("the sim_time timeline never reached the last step",
                      lambda: (viewer_timelines(page).get("sim_time") or (0, -1))[1] == last_ns, end, every=0.5)

                def drawn():
                    page.screenshot(path=str(after))
                    cov = {n: colour_coverage(after, boxes[n]) for n in (soc_view, dc_view)}
                    return cov if min(cov.values()) > 0.75 else None
                cov_after = _wait("the SOC and DC-bus series were never drawn", drawn, end, every=2.0)
                t_drawn = time.monotonic() - t0
                reports = {v["name"]: v["reports"] for v in viewer_views(page)}
                assert reports[soc_view] == [] and reports[dc_view] == [], reports    # no warning or error
            finally:
                browser.close()
    finally:
        node.stop()
        tx.shutdown()
        rx.shutdown()
        rec.flush()
        rec.disconnect()
        sinks.close()
        keep = os.environ.get("BEIPS_SCREENSHOT_DIR")
        if keep:
            for p in (before, after):
                if p.exists():
                    shutil.copy(p, Path(keep) / f"telemetry_web_{p.name}")
    off = sorted({u.split("?")[0] for u in requests                # data: and blob: URLs are no requests
                  if urlsplit(u).scheme not in ("data", "blob") and urlsplit(u).hostname != "127.0.0.1"})
    print(f"web viewer: app started after {t_app:.1f} s, series drawn after {t_drawn:.1f} s; coverage "
          f"{cov_after}; {len(requests)} requests, {len(off)} off the machine; failed: {failed[:5]}")
    # nothing left the machine: no request of the page, its scripts or workers went anywhere but 127.0.0.1
    assert off == [], off
    assert "default-src 'self'" in csp and f"connect-src 'self' http://127.0.0.1:{grpc}" in csp, csp

    assert colour_coverage(after, boxes[empty_view]) < 0.05          # a view without data stays blank
    # the page and the data came from 127.0.0.1: the viewer's HTTP port and its gRPC proxy
    assert any(u.startswith(f"http://127.0.0.1:{web}/") for u in requests)
    assert any(u.startswith(f"http://127.0.0.1:{grpc}/") for u in requests)
    # the server is gone with the node, and nothing it started still listens
    deadline = time.monotonic() + 5
    while (listening_addresses(web) or listening_addresses(grpc)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert listening_addresses(web) == [] and listening_addresses(grpc) == []
