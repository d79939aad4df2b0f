"""Screenshot a page after clicking an element by its text, with headless Chromium over the
DevTools protocol (Dagster shows markdown metadata behind a "[Show Markdown]" link).

usage: python click_shot.py URL OUT.png [TEXT [NTH]]   (websocket-client; Debian's chromium)
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import tempfile
import time
import urllib.request

import websocket


def main(url: str, out: str, text: str | None = None, nth: int = 0) -> None:
    port = 9333
    profile = tempfile.mkdtemp(prefix="chromium-")
    chrome = subprocess.Popen(
        [
            "chromium",
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            f"--remote-debugging-port={port}",
            f"--user-data-dir={profile}",
            "--window-size=1600,1100",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        for _ in range(50):
            try:
                tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json"))
                break
            except OSError:
                time.sleep(0.2)
        page = next(t for t in tabs if t["type"] == "page")
        ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=60)
        ids = iter(range(1, 10**6))

        def call(method: str, **params: object) -> dict:
            i = next(ids)
            ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                msg = json.loads(ws.recv())
                if msg.get("id") == i:
                    return msg.get("result", {})

        call(
            "Emulation.setDeviceMetricsOverride",
            width=1600,
            height=1100,
            deviceScaleFactor=1,
            mobile=False,
        )
        call("Page.navigate", url=url)
        time.sleep(12)
        if text:
            js = (
                "(() => { const els = [...document.querySelectorAll('button, a, span, div')]"
                f".filter(e => e.childElementCount === 0 && e.textContent.trim() === {json.dumps(text)});"
                f" if (els.length > {nth}) {{ els[{nth}].click(); return els.length; }} return 0; }})()"
            )
            found = call("Runtime.evaluate", expression=js, returnByValue=True)
            print("clicked of", found.get("result", {}).get("value"))
            time.sleep(4)
        shot = call("Page.captureScreenshot", format="png")
        with open(out, "wb") as f:
            f.write(base64.b64decode(shot["data"]))
        ws.close()
    finally:
        chrome.terminate()
        chrome.wait(timeout=20)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(sys.argv[3:4]), *(int(a) for a in sys.argv[4:5]))
