"""Screenshot of ``quad-gcs view`` for the README (docs/img/rerun-view.png), by headless
Chromium (Debian's ``chromium`` package) on the web viewer inside rerun-sdk.

    python docs/img/rerun_screenshot.py [FLIGHT.rrd] [--out docs/img/rerun-view.png]

Without FLIGHT.rrd it flies circle_land first (``quad-sitl fly --rerun``, lockstep). The
recording is served by a loopback HTTP server, the viewer by rerun's own (``rr.serve_web_
viewer``), both on 127.0.0.1 only; Chromium loads ``viewer/?url=<the .rrd>`` and takes the
picture after ``--wait`` s (the viewer's wasm and the recording load first), through the
DevTools protocol on a pipe. Software GL (SwiftShader): no GPU needed.
"""

from __future__ import annotations

import argparse
import base64
import functools
import http.server
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any
from urllib.parse import quote

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


class _Cors(http.server.SimpleHTTPRequestHandler):
    """The viewer (another port) fetches the recording: allow it."""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args: object) -> None:
        pass


class DevTools:
    """Chromium's DevTools protocol over ``--remote-debugging-pipe`` (fd 3 in, fd 4 out,
    NUL-terminated JSON): enough to wait for the viewer and take the picture."""

    def __init__(self, browser: str, args: list[str]) -> None:
        to_child, self._tx = os.pipe()
        self._rx, from_child = os.pipe()

        def fds() -> None:  # in the child: the pipe ends at 3 and 4 (dup2: inherited)
            os.dup2(to_child, 3)
            os.dup2(from_child, 4)

        self.proc = subprocess.Popen([browser, "--remote-debugging-pipe", *args],
                                     close_fds=False, preexec_fn=fds,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child)
        os.close(from_child)
        self._buf = b""
        self._id = 0

    def call(self, method: str, session: str | None = None, **params: Any) -> dict[str, Any]:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._tx, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = os.read(self._rx, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the DevTools pipe")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return dict(reply.get("result", {}))

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


def screenshot(browser: str, url: str, size: str, wait_s: float) -> bytes:
    """The page at ``url`` after ``wait_s`` s, as PNG bytes."""
    with tempfile.TemporaryDirectory() as profile:
        dt = DevTools(browser, ["--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                                "--enable-unsafe-swiftshader", f"--user-data-dir={profile}",
                                f"--window-size={size}", "about:blank"])
        try:
            target = dt.call("Target.createTarget", url=url)["targetId"]
            session = dt.call("Target.attachToTarget", targetId=target,
                              flatten=True)["sessionId"]
            time.sleep(wait_s)
            shot = dt.call("Page.captureScreenshot", session, format="png")
        finally:
            dt.close()
    return base64.b64decode(shot["data"])


def fly(out: Path) -> None:
    work = Path(tempfile.mkdtemp(prefix="rerun-shot-"))
    subprocess.run([sys.executable, "-m", "groundstation.sitl.launcher", "fly", "circle_land",
                    "--gains", str(ROOT / "missions/gains/paper-pso.parm"),
                    "--report", str(work), "--rerun", str(out)],
                   check=True, cwd=ROOT, timeout=600)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rrd", nargs="?", help="a recording (default: fly circle_land)")
    ap.add_argument("--out", default=str(ROOT / "docs/img/rerun-view.png"))
    ap.add_argument("--size", default="1600,900", help="window W,H in pixels")
    ap.add_argument("--wait", type=float, default=25.0, help="s before the picture")
    a = ap.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print("no chromium: apt-get install chromium", file=sys.stderr)
        return 2
    import rerun as rr

    rrd = Path(a.rrd) if a.rrd else Path(tempfile.mkdtemp()) / "flight.rrd"
    if not a.rrd:
        fly(rrd)
    handler = functools.partial(_Cors, directory=str(rrd.parent))
    files = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), handler)
    threading.Thread(target=files.serve_forever, daemon=True).start()
    web_port = free_port()
    rr.serve_web_viewer(bind_ip="127.0.0.1", web_port=web_port, open_browser=False)
    data_url = f"http://127.0.0.1:{files.server_address[1]}/{rrd.name}"
    url = f"http://127.0.0.1:{web_port}/?url={quote(data_url, safe='')}"
    try:
        png = screenshot(browser, url, a.size, a.wait)
    finally:
        files.shutdown()
    Path(a.out).write_bytes(png)
    print(f"{a.out} from {url}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
