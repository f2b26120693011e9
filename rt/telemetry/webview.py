"""The web viewer kept to this machine: a loopback HTTP server in front of `rerun --serve-web`.

Rerun's web viewer page (rerun-sdk 0.41) asks the browser for web fonts (fonts.googleapis.com), and the
viewer itself for analytics (tel.rerun.io), a version check (api.github.com) and an examples manifest
(app.rerun.io). The bench promises that nothing leaves the machine unless configured, so the browser gets
the viewer from this server instead (`LoopbackViewer`, started by rt/telemetry/sinks.py for `--serve`):

  * every file comes from rerun's own web server, on a private port of 127.0.0.1, and is passed on as it is;
  * the page itself (`/`, `/index.html`) is patched: its web-font links are dropped, and a first script makes
    fetch, XMLHttpRequest, sendBeacon, WebSocket and EventSource refuse any URL that is not on this machine -
    so the viewer's own requests are never made (they fail in the page, as they would offline);
  * every response carries a Content-Security-Policy that lets the page reach only this server and the
    gRPC server on 127.0.0.1: a request the script did not catch is blocked by the browser.

    viewer = LoopbackViewer(web_port=9090, upstream_port=free, grpc_port=9876).start()
    viewer.url                 # http://127.0.0.1:9090
    viewer.close()

tests/integration/test_web_viewer.py opens it in chromium and counts every request the page makes: none
leaves 127.0.0.1.
"""
from __future__ import annotations

import http.client
import re
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

HOST = "127.0.0.1"
PAGES = ("/", "/index.html")
CHUNK = 1 << 16
PASSED_HEADERS = ("content-type", "content-encoding", "rerun-final-length", "cache-control", "last-modified",
                  "etag")

#: runs before anything else on the page: requests off this machine are refused where they are made
GUARD_SCRIPT = """<script>
/* beips-hil: this page makes no request off this machine (docs/telemetry.md) */
(function () {
  "use strict";
  function local(u) {
    try {
      var h = new URL(String(u && u.url !== undefined ? u.url : u), location.href).hostname;
      return h === "localhost" || h === "[::1]" || /^127\\./.test(h);
    } catch (e) {
      return false;
    }
  }
  function refused(u) {
    return new TypeError("request off this machine refused: " + String(u && u.url !== undefined ? u.url : u));
  }
  var fetch0 = window.fetch;
  window.fetch = function (input, init) {
    return local(input) ? fetch0.call(this, input, init) : Promise.reject(refused(input));
  };
  var open0 = XMLHttpRequest.prototype.open;
  XMLHttpRequest.prototype.open = function (method, url) {
    if (!local(url)) throw refused(url);
    return open0.apply(this, arguments);
  };
  if (navigator.sendBeacon) {
    var beacon0 = navigator.sendBeacon.bind(navigator);
    navigator.sendBeacon = function (url, data) { return local(url) ? beacon0(url, data) : false; };
  }
  ["WebSocket", "EventSource"].forEach(function (name) {
    if (!window[name]) return;
    window[name] = new Proxy(window[name], {
      construct: function (target, args) {
        if (!local(args[0])) throw refused(args[0]);
        return Reflect.construct(target, args);
      }
    });
  });
})();
</script>
"""

_FONT_LINKS = re.compile(r"\s*<link[^>]*fonts\.(?:googleapis|gstatic)\.com[^>]*/?>", re.S)


def patch_page(html: str) -> str:
    """The viewer's index.html without its web-font links, with GUARD_SCRIPT first in <head>. ValueError if
    the page has no <head> (another Rerun version: refuse rather than serve it unguarded)."""
    out = _FONT_LINKS.sub("", html)
    if "<head>" not in out:
        raise ValueError("the Rerun web viewer page has no <head>: cannot guard it")
    return out.replace("<head>", "<head>\n" + GUARD_SCRIPT, 1)


def content_security_policy(grpc_port: int) -> str:
    """This origin and the gRPC server on 127.0.0.1, nothing else; inline scripts (the page's own) and
    WebAssembly allowed."""
    grpc = f"http://{HOST}:{grpc_port}"
    return ("default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
            f"connect-src 'self' {grpc}; worker-src 'self' blob:; object-src 'none'; base-uri 'self'; "
            "form-action 'self'")


class LoopbackViewer:
    """The server (module docstring): `web_port` for the browser, the files from `upstream_port` (rerun's
    own web server), gRPC on `grpc_port`."""

    def __init__(self, web_port: int, upstream_port: int, grpc_port: int):
        self.web_port, self.upstream_port, self.grpc_port = int(web_port), int(upstream_port), int(grpc_port)
        self.csp = content_security_policy(self.grpc_port)
        self.requests = 0
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.web_port}"

    def start(self) -> "LoopbackViewer":
        viewer = self

        class Handler(_Handler):
            owner = viewer
        self._server = ThreadingHTTPServer((HOST, self.web_port), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="web-viewer", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None


class _Handler(BaseHTTPRequestHandler):
    owner: LoopbackViewer
    server_version = "beips-viewer"

    def log_message(self, format, *args):   # noqa: A002 - the base class's name; no log lines on stderr
        pass

    def do_GET(self):                        # noqa: N802 - the base class's name
        self.owner.requests += 1
        try:
            page = self.path.split("?", 1)[0] in PAGES
            conn = http.client.HTTPConnection(HOST, self.owner.upstream_port, timeout=60)
            conn.request("GET", self.path, headers={
                "Accept-Encoding": "identity" if page else self.headers.get("Accept-Encoding", "identity")})
            up = conn.getresponse()
        except OSError as exc:
            self.send_error(502, f"the Rerun web server on {HOST}:{self.owner.upstream_port}: {exc}")
            return
        try:
            if page and up.status == 200:
                self._page(up)
            else:
                self._pass(up)
        except (OSError, ValueError) as exc:
            self.log_error("%s", exc)
        finally:
            conn.close()

    def _headers(self, up, length: int | None = None) -> None:
        self.send_response(up.status)
        for k, v in up.getheaders():
            if k.lower() in PASSED_HEADERS and not (length is not None and k.lower() == "rerun-final-length"):
                self.send_header(k, v)
        if length is not None:
            self.send_header("Content-Length", str(length))
        self.send_header("Content-Security-Policy", self.owner.csp)
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()

    def _page(self, up) -> None:
        body = patch_page(up.read().decode("utf-8")).encode("utf-8")
        self._headers(up, len(body))
        self.wfile.write(body)

    def _pass(self, up) -> None:
        """Stream the upstream body through; the connection closes at its end (HTTP/1.0)."""
        self._headers(up)
        while chunk := up.read(CHUNK):
            self.wfile.write(chunk)
