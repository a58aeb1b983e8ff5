#!/usr/bin/env bash
# A screenshot of a recording in Rerun's web viewer, as a person would see it in a browser:
#
#   scripts/viewer_screenshot.sh RRD OUT.png [WIDTHxHEIGHT]     (default 1600x1000)
#
# Serves RRD with `rerun --serve-web --bind 127.0.0.1` (free ports), opens the viewer in headless
# Chromium (Debian's `chromium`: apt-get install chromium; software WebGL through SwiftShader),
# waits until the page has stopped changing (at least VIEWER_WAIT_S seconds, default 45: on two
# cores the viewer needs about that long to fill its views; at most VIEWER_MAX_S, default 240)
# and writes the page as a PNG. It stops the server and the browser it started, also on Ctrl-C.
# For people changing the blueprint (irtrack/io/recording.py); not part of CI.
# Environment: PYTHON (default .venv/bin/python, with rerun-sdk, tornado, opencv), RERUN (the
# `rerun` beside that interpreter), CHROMIUM (chromium on PATH).
set -euo pipefail

usage() { echo "usage: $0 RRD OUT.png [WIDTHxHEIGHT]" >&2; exit 2; }
[ $# -ge 2 ] && [ $# -le 3 ] || usage
RRD=$1
OUT=$2
SIZE=${3:-1600x1000}
[ -f "$RRD" ] || { echo "$0: no recording at $RRD" >&2; exit 2; }
[[ $SIZE =~ ^[0-9]+x[0-9]+$ ]] || { echo "$0: size must read WIDTHxHEIGHT, found $SIZE" >&2; exit 2; }
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PYTHON:-$ROOT/.venv/bin/python}
RERUN=${RERUN:-$(dirname "$PY")/rerun}
CHROMIUM=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}
[ -x "$PY" ] || { echo "$0: no python at $PY (make the venv: make test, or set PYTHON)" >&2; exit 2; }
[ -x "$RERUN" ] || { echo "$0: no rerun at $RERUN (pip install rerun-sdk, or set RERUN)" >&2; exit 2; }
[ -n "$CHROMIUM" ] || { echo "$0: no chromium; install it: apt-get install chromium" >&2; exit 2; }

free_port() { "$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
GRPC=$(free_port)
WEB=$(free_port)
CDP=$(free_port)
WORK=$(mktemp -d "${TMPDIR:-/tmp}/viewer-shot.XXXXXX")
PIDS=()  # each started in a session of its own (setsid): its whole process group is stopped,
         # the viewer binary that the `rerun` wrapper starts and Chromium's helpers included
cleanup() {
  for pid in "${PIDS[@]}"; do kill -- "-$pid" 2>/dev/null || kill "$pid" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
  rm -rf "$WORK"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

setsid "$RERUN" --serve-web --bind 127.0.0.1 --port "$GRPC" --web-viewer-port "$WEB" "$RRD" \
  >"$WORK/rerun.log" 2>&1 &
PIDS+=($!)
SANDBOX=()
[ "$(id -u)" = 0 ] && SANDBOX=(--no-sandbox)  # Chromium refuses to run as root with its sandbox
setsid "$CHROMIUM" --headless=new "${SANDBOX[@]}" --use-angle=swiftshader --enable-unsafe-swiftshader \
  --window-size="${SIZE/x/,}" --hide-scrollbars --no-first-run --no-default-browser-check \
  --user-data-dir="$WORK/profile" --remote-debugging-address=127.0.0.1 \
  --remote-debugging-port="$CDP" about:blank >"$WORK/chromium.log" 2>&1 &
PIDS+=($!)

URL="http://127.0.0.1:$WEB/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A$GRPC%2Fproxy"
"$PY" - "$CDP" "$URL" "$OUT" "$SIZE" "${VIEWER_WAIT_S:-45}" "${VIEWER_MAX_S:-240}" <<'PY'
"""Drive the page over the Chrome DevTools protocol (tornado's websocket client): load the
viewer, screenshot every few seconds, keep the first one that matches the previous after the
minimum wait (the views have their data), write it."""
import base64
import json
import sys
import time
import urllib.request

import cv2
import numpy as np
from tornado.ioloop import IOLoop
from tornado.websocket import websocket_connect

cdp_port, url, out, size, wait_s, max_s = sys.argv[1:7]
width, height = (int(v) for v in size.split("x"))
wait_s, max_s = float(wait_s), float(max_s)


def page_socket() -> str:
    deadline = time.monotonic() + 30
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{cdp_port}/json/list", timeout=2) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        if time.monotonic() > deadline:
            sys.exit("chromium did not open its DevTools port within 30 s")
        time.sleep(0.5)


def changed_share(a: bytes, b: bytes) -> float:
    """Share of pixels that differ between two PNG screenshots."""
    ia, ib = (cv2.imdecode(np.frombuffer(x, np.uint8), cv2.IMREAD_GRAYSCALE) for x in (a, b))
    if ia is None or ib is None or ia.shape != ib.shape:
        return 1.0
    return float(np.mean(cv2.absdiff(ia, ib) > 8))


async def main() -> None:
    ws = await websocket_connect(page_socket(), max_message_size=256 << 20)
    ids = iter(range(1, 1 << 30))

    async def call(method: str, **params):
        n = next(ids)
        await ws.write_message(json.dumps({"id": n, "method": method, "params": params}))
        while True:
            msg = await ws.read_message()
            if msg is None:
                sys.exit(f"chromium closed the DevTools connection during {method}")
            reply = json.loads(msg)
            if reply.get("id") == n:
                if "error" in reply:
                    sys.exit(f"{method}: {reply['error']}")
                return reply.get("result", {})

    await call("Emulation.setDeviceMetricsOverride", width=width, height=height,
               deviceScaleFactor=1, mobile=False)
    await call("Page.navigate", url=url)
    t0 = time.monotonic()
    previous = shot = None
    while True:
        await IOLoop.current().run_in_executor(None, time.sleep, 5.0)
        shot = base64.b64decode((await call("Page.captureScreenshot", format="png"))["data"])
        elapsed = time.monotonic() - t0
        if previous is not None and elapsed >= wait_s and changed_share(previous, shot) < 1e-3:
            break
        if elapsed >= max_s:
            print(f"the page still changed after {max_s:g} s; writing the last screenshot",
                  file=sys.stderr)
            break
        previous = shot
    with open(out, "wb") as f:
        f.write(shot)
    print(f"{out}: {width}x{height} after {time.monotonic() - t0:.0f} s")
    ws.close()


IOLoop.current().run_sync(main)
PY
