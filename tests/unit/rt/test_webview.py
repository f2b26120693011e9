"""The loopback web viewer server (rt/telemetry/webview.py) in front of a stand-in for rerun's web server,
in this process: the page comes back without its web-font links and with the guard script first, every
response carries the Content-Security-Policy, other files pass through byte for byte. The real page in a
real browser: tests/integration/test_web_viewer.py."""
from __future__ import annotations

import http.client
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from rt.telemetry.webview import GUARD_SCRIPT, LoopbackViewer, content_security_policy, patch_page

# the parts of rerun 0.41's index.html that matter here
PAGE = """<!doctype html>
<html>
  <head>
    <link rel="icon" href="favicon.ico" sizes="16x16 32x32 48x48" />
    <link rel="preconnect" href="https://fonts.googleapis.com" />
    <link rel="preconnect" href="https://fonts.gstatic.com" crossorigin />
    <link
      href="https://fonts.googleapis.com/css2?family=Inter:wght@100;500&display=swap"
      rel="stylesheet"
    />
    <title>Rerun Viewer</title>
  </head>
  <body><script src="re_viewer.js"></script></body>
</html>
"""
WASM = bytes(range(256)) * 1000


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def viewer():
    class Upstream(BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass

        def do_GET(self):                    # noqa: N802
            body, kind = (PAGE.encode(), "text/html") if self.path.split("?")[0] in ("/", "/index.html") else (
                (WASM, "application/wasm") if self.path == "/re_viewer_bg.wasm" else (b"", None))
            self.send_response(200 if kind else 404)
            if kind:
                self.send_header("Content-Type", kind)
                self.send_header("rerun-final-length", str(len(body)))
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
    up = ThreadingHTTPServer(("127.0.0.1", 0), Upstream)
    threading.Thread(target=up.serve_forever, daemon=True).start()
    v = LoopbackViewer(_port(), up.server_address[1], grpc_port=9876).start()
    yield v
    v.close()
    up.shutdown()
    up.server_close()


def _get(v: LoopbackViewer, path: str):
    c = http.client.HTTPConnection("127.0.0.1", v.web_port, timeout=10)
    c.request("GET", path)
    r = c.getresponse()
    body = r.read()
    c.close()
    return r, body


def test_the_page_asks_nothing_of_other_hosts(viewer):
    r, body = _get(viewer, "/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy")
    text = body.decode()
    assert r.status == 200 and "fonts.googleapis.com" not in text and "fonts.gstatic.com" not in text
    assert text.index(GUARD_SCRIPT) < text.index("<title>") < text.index("re_viewer.js")
    assert int(r.getheader("Content-Length")) == len(body)
    assert r.getheader("Content-Security-Policy") == content_security_policy(9876)


def test_other_files_pass_through(viewer):
    r, body = _get(viewer, "/re_viewer_bg.wasm")
    assert r.status == 200 and body == WASM
    assert r.getheader("Content-Type") == "application/wasm" and r.getheader("rerun-final-length") == str(len(WASM))
    assert "default-src 'self'" in r.getheader("Content-Security-Policy")
    r, _ = _get(viewer, "/nothing")
    assert r.status == 404


def test_the_policy_allows_this_origin_and_the_grpc_server_only():
    csp = dict(d.strip().split(" ", 1) for d in content_security_policy(4321).split(";"))
    assert csp["default-src"] == "'self'"
    assert csp["connect-src"] == "'self' http://127.0.0.1:4321"
    assert all("http" not in v or "127.0.0.1:4321" in v for v in csp.values())


def test_an_unknown_page_is_refused_rather_than_served_unguarded():
    with pytest.raises(ValueError):
        patch_page("<html><body>no head</body></html>")


def test_it_listens_on_loopback_only(viewer):
    with socket.socket() as s:
        s.settimeout(2)
        assert s.connect_ex(("127.0.0.2", viewer.web_port)) != 0
