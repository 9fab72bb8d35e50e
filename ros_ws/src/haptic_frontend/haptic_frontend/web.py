"""The HTTP server of the browser view: the bundled page, and /config.json (ROS-free).

Serves the files of one folder (the page built by ``npm run build``, installed into the
package's share/haptic_frontend/web) and nothing outside it; ``/config.json`` tells the page
the WebSocket port. Runs in its own daemon threads (``ThreadingHTTPServer``).
"""

from __future__ import annotations

from functools import partial
import http.server
import json
from pathlib import Path
import threading


class WebRootError(FileNotFoundError):
    """The page folder does not exist or has no index.html (build the workspace)."""


class _Handler(http.server.SimpleHTTPRequestHandler):
    config_json = b'{}'

    def do_GET(self) -> None:  # noqa: N802 - the http.server API
        if self.path.split('?', 1)[0] == '/config.json':
            self.send_response(200)
            self.send_header('Content-Type', 'application/json')
            self.send_header('Cache-Control', 'no-store')
            self.send_header('Content-Length', str(len(self.config_json)))
            self.end_headers()
            self.wfile.write(self.config_json)
            return
        super().do_GET()

    def end_headers(self) -> None:
        # the page is rebuilt by make setup: never serve a stale bundle from the cache
        self.send_header('Cache-Control', 'no-cache')
        super().end_headers()

    def list_directory(self, path):  # no directory listings
        self.send_error(404, 'Not found')
        return None

    def log_message(self, format, *args) -> None:  # noqa: A002 - quiet: the node logs
        pass


class WebServer:
    """Static files of ``root`` on ``host:port`` (port 0: any free port)."""

    def __init__(self, root: str | Path, host: str, port: int, config: dict) -> None:
        root = Path(root)
        if not (root / 'index.html').is_file():
            raise WebRootError(f'no index.html in {root} (run make setup to build the page)')
        handler = type('Handler', (_Handler,), {'config_json': json.dumps(config).encode()})
        self._server = http.server.ThreadingHTTPServer(
            (host, port), partial(handler, directory=str(root)))
        self._server.daemon_threads = True
        # shutdown() waits for the loop to look at its flag: 0.5 s by default, on every stop
        self._thread = threading.Thread(target=self._server.serve_forever, name='http',
                                        kwargs={'poll_interval': 0.05}, daemon=True)

    @property
    def port(self) -> int:
        return self._server.server_address[1]

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
