"""Fixtures of the mission-view tests: a flying agent, a replay server, a real browser.

The browser is Debian's ``chromium`` driven by Playwright (``make chromium`` installs it as
root; ``UAV_SOIL_CHROMIUM`` names another binary); without one, the browser tests skip with
the reason. Every page runs with the network blocked except loopback, and records what it
was refused. Every wait is bounded in time and count; processes are stopped by their PID.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]
_URL = re.compile(r"web view\s+(http://\S+)")


def chromium_path() -> str | None:
    """The browser to drive: ``UAV_SOIL_CHROMIUM`` when set (even to nothing usable, which
    skips the browser tests), else Debian's chromium."""
    if "UAV_SOIL_CHROMIUM" in os.environ:
        cand = os.environ["UAV_SOIL_CHROMIUM"]
        return cand if cand and os.access(cand, os.X_OK) else None
    for found in (shutil.which("chromium"), "/usr/bin/chromium",
                  shutil.which("chromium-browser")):
        if found and os.access(found, os.X_OK):
            return found
    return None


@dataclass
class Served:
    """A ``uav-soil`` process that serves the mission view."""

    proc: subprocess.Popen[str]
    url: str
    out: Path
    stderr: list[str] = field(default_factory=list)

    @property
    def base(self) -> str:
        p = urlsplit(self.url)
        return f"{p.scheme}://{p.netloc}"

    @property
    def token(self) -> str:
        return self.url.split("token=", 1)[1] if "token=" in self.url else ""

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


def serve(args: list[str], out: Path, timeout: float = 60.0, cwd: Path = REPO) -> Served:
    """Start ``uav-soil ARGS`` in ``cwd`` and wait (bounded) for the URL it prints on
    stderr."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([PY, "-m", "uav_soil.cli", *args], cwd=cwd, env=env, text=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, bufsize=1)
    lines: list[str] = []
    found: list[str] = []
    got = threading.Event()

    def reader() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            m = _URL.search(line)
            if m and not found:
                found.append(m.group(1))
                got.set()
        got.set()

    threading.Thread(target=reader, daemon=True, name="stderr-reader").start()
    if not got.wait(timeout) or not found:
        proc.kill()
        proc.wait(timeout=10)
        raise AssertionError(f"no URL printed within {timeout} s: {''.join(lines)[-2000:]}")
    return Served(proc, found[0], out, lines)


@pytest.fixture
def browser() -> Iterator[Any]:
    exe = chromium_path()
    if exe is None:
        pytest.skip("no Chromium found (make chromium installs Debian's as root; or set "
                    f"UAV_SOIL_CHROMIUM; it is {os.environ.get('UAV_SOIL_CHROMIUM')!r})")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=CHROMIUM_FLAGS, timeout=60_000)
        try:
            yield b
        finally:
            b.close()


@dataclass
class OfflinePage:
    """A page that may only talk to 127.0.0.1; ``refused`` lists what it tried elsewhere."""

    page: Any
    refused: list[str]
    errors: list[str]
    """Uncaught exceptions in the page's script."""


def open_offline(browser: Any, url: str) -> OfflinePage:
    ctx = browser.new_context(viewport={"width": 1400, "height": 860})
    refused: list[str] = []
    errors: list[str] = []

    def route(r: Any) -> None:
        host = urlsplit(r.request.url).hostname
        if host in ("127.0.0.1", "localhost", "::1"):
            r.continue_()
        else:
            refused.append(r.request.url)
            r.abort()

    ctx.route("**/*", route)
    page = ctx.new_page()
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url, wait_until="load", timeout=30_000)
    return OfflinePage(page, refused, errors)


def poll(fn: Any, timeout: float, what: str, period: float = 0.1) -> Any:
    """``fn()`` until it is truthy, at most ``timeout`` s (and a bounded number of tries)."""
    end = time.monotonic() + timeout
    for _ in range(int(timeout / period) + 1):
        v = fn()
        if v:
            return v
        if time.monotonic() > end:
            break
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
