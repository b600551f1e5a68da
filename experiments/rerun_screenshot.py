"""Screenshot of the Rerun web viewer on a recording, with headless Chromium (for docs/img/rerun_demo.png).

    python experiments/rerun_screenshot.py run.rrd docs/img/rerun_demo.png [--wait 40] [--size 1600x1000]

Serves the recording with the wheel's offline web viewer (``rerun --serve-web``), opens it in headless Chromium
(Debian ``chromium``; software WebGL), waits until the viewer has loaded, and saves a PNG through the DevTools
protocol (tornado's websocket client, a dependency of dask's distributed).
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_http(url: str, timeout_s: float) -> str:
    end = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as resp:
                return str(resp.read().decode())
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.5)


def serve_file(path: Path, port: int) -> None:
    """Serve ``path`` (only) over HTTP with CORS, so the viewer on another port may fetch it."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            data = path.read_bytes()
            self.send_response(200)
            self.send_header("Access-Control-Allow-Origin", "*")
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args: object) -> None:
            return

    ThreadingHTTPServer(("127.0.0.1", port), Handler).serve_forever()


async def capture(ws_url: str, out: Path) -> None:
    from tornado.websocket import websocket_connect

    conn = await websocket_connect(ws_url, max_message_size=256 << 20)
    await conn.write_message(json.dumps({"id": 1, "method": "Page.captureScreenshot", "params": {"format": "png"}}))
    while True:
        raw = await conn.read_message()
        if raw is None:
            raise RuntimeError("the browser closed the DevTools connection before the screenshot")
        msg = json.loads(raw)
        if msg.get("id") == 1:
            out.write_bytes(base64.b64decode(msg["result"]["data"]))
            return


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--wait", type=float, default=40.0, help="seconds for the viewer to load and lay out")
    parser.add_argument("--size", default="1600x1000")
    args = parser.parse_args()
    rerun = Path(sys.executable).with_name("rerun")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if not rerun.is_file() or chromium is None:
        print("needs the rerun CLI (extra 'rerun') and chromium (apt-get install chromium)", file=sys.stderr)
        return 1
    web, grpc, debug, files = free_port(), free_port(), free_port(), free_port()
    env = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}
    server = subprocess.Popen([str(rerun), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # the viewer fetches the whole file over HTTP (much faster than streaming it through the gRPC proxy)
    host = threading.Thread(target=serve_file, args=(args.recording.resolve(), files), daemon=True)
    host.start()
    browser = None
    try:
        wait_http(f"http://127.0.0.1:{web}/", 30)
        url = f"http://127.0.0.1:{web}/?url=http%3A%2F%2F127.0.0.1%3A{files}%2F{args.recording.name}"
        w, h = args.size.split("x")
        browser = subprocess.Popen(
            [chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             f"--window-size={w},{h}", f"--remote-debugging-port={debug}", "--user-data-dir=/tmp/mucaslam-chromium",
             url], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pages = json.loads(wait_http(f"http://127.0.0.1:{debug}/json/list", 30))
        page = next(p for p in pages if p.get("type") == "page")
        time.sleep(args.wait)
        args.png.parent.mkdir(parents=True, exist_ok=True)
        asyncio.run(capture(page["webSocketDebuggerUrl"], args.png))
    finally:
        for proc in (browser, server):
            if proc is not None:
                proc.terminate()
                proc.wait(timeout=10)
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
