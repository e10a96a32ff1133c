"""Does Rerun's web viewer show a recording's learning curves, and how soon?

    python runners/viewer_check.py [RRD] [--wait 15] [--chromium /usr/bin/chromium]
                                   [--screenshot FILE.png] [--json]

Serves ``RRD`` (default: the main job's ``results/pendulum-cartpole-default/recording.rrd``)
with ``rerun --serve-web`` on the loopback (free ports), opens the web viewer in headless
Chromium (software rasteriser, driven by Playwright) and watches the frames the viewer itself
paints (Chromium's screencast: each frame as the compositor produces it, with no screenshot
that would make the page wait for a frame).  It reports when the first frame came whose plot
area is not blank: at least ``--min-colour`` (0.2 %) of the pixels between the side panels are
coloured (the curves; the viewer's own chrome is grey), timed by the frame's own timestamp.
``frames_s`` lists when the frames it looked at were painted (up to 4 a second).  Exit 0 if
data showed within ``--wait`` seconds, 1 if not, 2 if Playwright, Chromium or the recording is
missing or the browser failed.  Needs the ``viewer`` extra (``pip install -e '.[viewer]'``)
and a Chromium (Debian: ``apt-get install chromium``).
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

try:  # the project and its dependencies (the README's set-up); --help needs neither
    import matplotlib.image as mpimg
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

DEFAULT_RRD = Path("results/pendulum-cartpole-default/recording.rrd")
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--enable-unsafe-swiftshader"]
"""Headless on a machine without a GPU or a network (background requests are refused)."""


def colour_fraction(png: Path | io.BytesIO) -> float:
    """Share of coloured pixels (max − min channel > 0.3) in the plot area: 10–80 % of the
    height, 16–77 % of the width (between the blueprint and the selection panels)."""
    im = mpimg.imread(png)[..., :3]
    h, w, _ = im.shape
    area = im[int(0.10 * h):int(0.80 * h), int(0.16 * w):int(0.77 * w)]
    return float(((area.max(axis=2) - area.min(axis=2)) > 0.3).mean())


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_listening(port: int, proc: subprocess.Popen, timeout: float) -> None:
    """Until something accepts on ``127.0.0.1:port`` (polling, not a fixed sleep)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"rerun exited with status {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"nothing listens on 127.0.0.1:{port} after {timeout:g} s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", nargs="?", type=Path, default=DEFAULT_RRD, help="recording")
    parser.add_argument("--wait", type=float, default=15.0, help="seconds to wait for data")
    parser.add_argument("--min-colour", type=float, default=0.002,
                        help="coloured share of the plot area that counts as data")
    parser.add_argument("--chromium", default="/usr/bin/chromium", help="Chromium binary")
    parser.add_argument("--screenshot", type=Path, default=None,
                        help="keep the last screenshot here (PNG)")
    parser.add_argument("--json", action="store_true", help="one line of JSON")
    args = parser.parse_args()
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("viewer_check: error: needs Playwright: pip install -e '.[viewer]'",
              file=sys.stderr)
        return 2
    if shutil.which(args.chromium) is None:
        print(f"viewer_check: error: no Chromium at {args.chromium} (--chromium)",
              file=sys.stderr)
        return 2
    if not args.rrd.is_file():
        print(f"viewer_check: error: no recording at {args.rrd}", file=sys.stderr)
        return 2
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    web, grpc = free_port(), free_port()
    server = subprocess.Popen([rerun, "--serve-web", "--bind", "127.0.0.1",
                               "--web-viewer-port", str(web), "--port", str(grpc),
                               str(args.rrd)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)  # `rerun` is a wrapper of the binary
    first, fraction, seen, failure = None, 0.0, [], None
    try:
        wait_listening(web, server, 30.0)
        wait_listening(grpc, server, 30.0)
        url = (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
               f"%2Fproxy")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=args.chromium, headless=True,
                                         args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            cdp = page.context.new_cdp_session(page)
            frames: list[dict] = []  # screencast frames not yet looked at
            cdp.on("Page.screencastFrame", frames.append)
            cdp.send("Page.startScreencast", {"format": "png"})
            t0, t0_wall = time.monotonic(), time.time()
            page.goto(url, wait_until="commit")
            last = None
            while first is None and time.monotonic() - t0 < args.wait:
                page.wait_for_timeout(250)  # lets the frames in (a polling interval)
                if not frames:
                    continue
                frame = frames[-1]  # the newest is enough; when it was painted (s after t0):
                elapsed = frame.get("metadata", {}).get("timestamp", time.time()) - t0_wall
                for f in frames:  # Chromium sends the next frame once this one is acked
                    cdp.send("Page.screencastFrameAck", {"sessionId": f["sessionId"]})
                frames.clear()
                last = base64.b64decode(frame["data"])
                seen.append(round(elapsed, 2))
                fraction = colour_fraction(io.BytesIO(last))
                if fraction >= args.min_colour:
                    first = elapsed
            browser.close()
            if args.screenshot is not None and last is not None:
                args.screenshot.write_bytes(last)
    except Exception as err:  # the browser or the server failed: say so in one line
        failure = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    finally:
        try:
            os.killpg(server.pid, signal.SIGTERM)  # the wrapper and the server it started
        except ProcessLookupError:
            pass
        server.wait(timeout=10)
    if failure is not None:
        print(f"viewer_check: error: {failure}", file=sys.stderr)
        return 2
    ok = first is not None and first <= args.wait
    out = {"rrd": str(args.rrd), "bytes": args.rrd.stat().st_size, "wait_s": args.wait,
           "first_data_s": None if first is None else round(first, 2),
           "colour_fraction": round(fraction, 5), "frames_s": seen, "ok": ok}
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>16}: {v}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
