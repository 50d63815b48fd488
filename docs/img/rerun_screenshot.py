"""Screenshot of ``quad-gcs view --web`` for the README (docs/img/rerun-view.png), by
headless Chromium (Debian's ``chromium`` package) on the web viewer inside rerun-sdk.

    python docs/img/rerun_screenshot.py [FLIGHT.rrd] [--out docs/img/rerun-view.png]

Without FLIGHT.rrd it flies first, as tests/process/test_flight_view.py does: circle_land
in lockstep with fence_example.plan's fence uploaded, ``quad-gcs view --save`` subscribed to
the Zenoh telemetry from before the flight. The recording is then sent to a Rerun relay as
``view --web`` streams it live (groundstation.telemetry.view.open_recording, 127.0.0.1
only; compacted into fewer chunks), so the viewer follows the newest data, and Chromium
takes the picture of the web viewer after ``--wait`` s, through the DevTools protocol on a
pipe. Software GL (SwiftShader): no GPU needed.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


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


def fly() -> Path:
    """A flight recorded live by ``quad-gcs view --save`` (the process test's flight)."""
    from tests.process.test_flight_view import fly_viewed

    return Path(fly_viewed(Path(tempfile.mkdtemp(prefix="rerun-shot-")))["rrd"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rrd", nargs="?", help="a recording (default: fly one)")
    ap.add_argument("--out", default=str(ROOT / "docs/img/rerun-view.png"))
    ap.add_argument("--size", default="1600,900", help="window W,H in pixels")
    ap.add_argument("--wait", type=float, default=30.0,
                    help="s before the picture (the viewer's wasm and the data load)")
    a = ap.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print("no chromium: apt-get install chromium", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))  # the project, run from anywhere
    from rerun.chunk import OptimizationProfile, RrdReader

    from groundstation.telemetry import view

    rrd = Path(a.rrd) if a.rrd else fly()
    web_port = free_port()
    rec, url = view.open_recording(None, True, web_port, free_port(), rrd.stem)
    # compacted (thousands of 0.1 s chunks into a few dozen): a software-rendered viewer
    # takes the small ones in more slowly than the live view wrote them
    rec.send_chunks(RrdReader(rrd).stream().collect(optimize=OptimizationProfile.LIVE))
    rec.send_blueprint(view.blueprint())
    rec.flush()
    assert url is not None
    try:
        png = screenshot(browser, url, a.size, a.wait)
    finally:
        rec.disconnect()
    Path(a.out).write_bytes(png)
    print(f"{a.out} from {url}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
