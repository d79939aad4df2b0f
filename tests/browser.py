"""Debian's headless Chromium over the DevTools protocol, for the tests that read what a user
sees: open a page, wait (bounded) until its text holds what is expected, click an element by
its text, read the text and images back, take a screenshot. Loopback only."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipeline.services.postgres import free_port
from tests.processes import stop_group

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def wait_http(url: str, seconds: float, proc: subprocess.Popen[bytes] | None = None) -> None:
    """Until `url` answers (any HTTP status), at most `seconds`; a server that died says so."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the server for {url} exited with {proc.returncode}")
        try:
            urllib.request.urlopen(url, timeout=5).close()
            return
        except urllib.error.HTTPError:
            return
        except OSError:
            time.sleep(0.5)
    raise TimeoutError(f"{url} did not answer in {seconds:.0f} s")


@contextlib.contextmanager
def server(cmd: list[str], env: dict[str, str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """A server in its own process group, stopped with the whole group on the way out."""
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            cmd, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        yield proc
    finally:
        stop_group(proc, grace_s=30.0)


@contextlib.contextmanager
def ui_servers(state: Path, env: dict[str, str], logs: Path) -> Iterator[tuple[str, str]]:
    """`dagster-webserver` and `mlflow ui` over `state` on free ports: (Dagster URL, MLflow
    URL), both answering. Dagster on 127.0.0.2: it shows a newsletter dialog only on 127.0.0.1
    and localhost."""
    import sys

    from pipeline.paths import PROJECT_ROOT

    bin_dir = Path(sys.executable).parent
    d_port, m_port = free_port(), free_port()
    dagster, mlflow = f"http://127.0.0.2:{d_port}", f"http://127.0.0.1:{m_port}"
    web = [str(bin_dir / "dagster-webserver"), "-h", "127.0.0.2", "-p", str(d_port)]
    web += ["-w", str(PROJECT_ROOT / "workspace.yaml")]
    ui = [str(bin_dir / "mlflow"), "ui", "--host", "127.0.0.1", "--port", str(m_port)]
    ui += ["--backend-store-uri", f"sqlite:///{state}/mlflow/mlflow.db"]
    ui += ["--default-artifact-root", str(state / "mlflow" / "artifacts")]
    with (
        server(web, env, logs / "dagster-webserver.log") as w,
        server(ui, env, logs / "mlflow-ui.log") as m,
    ):
        wait_http(f"{dagster}/server_info", 180, w)
        wait_http(f"{mlflow}/", 180, m)
        yield dagster, mlflow


class Page:
    """One tab of a headless Chromium."""

    def __init__(self, ws: Any) -> None:
        self.ws, self._ids = ws, iter(range(1, 10**9))

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        i = next(self._ids)
        self.ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))

    def js(self, expression: str) -> Any:
        out = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return out.get("result", {}).get("value")

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def text(self) -> str:
        return str(self.js("document.body ? document.body.innerText : ''") or "")

    def wait_text(self, *wanted: str, seconds: float = 60.0) -> str:
        """The page's text once it holds every `wanted` string (bounded)."""
        end = time.monotonic() + seconds
        text = ""
        while time.monotonic() < end:
            text = self.text()
            if all(w in text for w in wanted):
                return text
            time.sleep(0.5)
        missing = [w for w in wanted if w not in text]
        raise AssertionError(f"not on the page after {seconds:.0f} s: {missing}\n{text[:3000]}")

    def click_text(self, text: str, nth: int = 0) -> int:
        """Click the `nth` innermost element whose text is `text` (an icon beside the words
        may share it); how many there were."""
        t = json.dumps(text)
        return int(
            self.js(
                "(() => { const same = e => e.textContent.trim() === " + t + ";"
                " const els = [...document.querySelectorAll('*')].filter(e => same(e)"
                " && ![...e.children].some(same));"
                f" if (els.length > {nth}) {{ els[{nth}].click(); }} return els.length; }})()"
            )
            or 0
        )

    def scroll_to(self, text: str) -> bool:
        """Scroll the innermost element whose text is `text` into view."""
        t = json.dumps(text)
        return bool(
            self.js(
                "(() => { const same = e => e.textContent.trim() === " + t + ";"
                " const el = [...document.querySelectorAll('*')].find(e => same(e)"
                " && ![...e.children].some(same));"
                " if (el) { el.scrollIntoView({block: 'start'}); return true; } return false; })()"
            )
        )

    def png_images(self) -> int:
        """Inline PNG images on the page that have loaded with a size."""
        return int(
            self.js(
                "[...document.querySelectorAll('img')].filter(i => i.src.startsWith("
                "'data:image/png') && i.naturalWidth > 0).length"
            )
            or 0
        )

    def wait_images(self, seconds: float = 30.0) -> int:
        """Inline PNG images on the page once there is one (bounded); 0 if none came."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if n := self.png_images():
                return n
            time.sleep(0.5)
        return 0

    def screenshot(self, path: Path) -> Path:
        shot = self.call("Page.captureScreenshot", format="png")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(shot["data"]))
        return path


@contextlib.contextmanager
def chromium(width: int = 1600, height: int = 1100) -> Iterator[Page]:
    import websocket

    port = free_port()
    profile = tempfile.mkdtemp(prefix="chromium-")
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        f"--remote-debugging-port={port}",
        "--remote-allow-origins=*",
        f"--user-data-dir={profile}",
        f"--window-size={width},{height}",
        "about:blank",
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        wait_http(f"http://127.0.0.1:{port}/json/version", 30, proc)
        tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=10))
        tab = next(t for t in tabs if t["type"] == "page")
        ws = websocket.create_connection(tab["webSocketDebuggerUrl"], timeout=60)
        page = Page(ws)
        page.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )
        yield page
        ws.close()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=20)
        shutil.rmtree(profile, ignore_errors=True)
