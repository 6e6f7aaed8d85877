"""Mission-view benchmark (prints figures, not a test).

1. The page's own JavaScript + CSS size. Target ≤ 300 kB.
2. Telemetry → page latency: the agent stamps each 10 Hz telemetry sample with the wall clock
   when it reads it; the page (Debian's chromium via Playwright, or an aiohttp WebSocket
   client with ``--no-browser``) subtracts that from the clock when it has applied the
   message. Target p50 ≤ 100 ms, p95 ≤ 250 ms.
3. Agent decision latency with 0 and 5 connected pages, against no ``--web`` at all: the
   planner's ``decide_ms`` and the step period (step event to step event, the whole loop:
   capture, decide, move) from events.jsonl, same seed and speed-up, over a field of small
   soil specks that is never found, so every flight takes ``--steps`` steps.

    .venv/bin/python bench/bench_web.py [--seed 2] [--speedup 10] [--pages 5] [--no-browser]
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def page_size() -> dict[str, int]:
    static = resources.files("uav_soil.web") / "static"
    sizes = {p.name: len(p.read_bytes()) for p in static.iterdir() if p.is_file()}
    return {**sizes, "js+css": sizes.get("app.js", 0) + sizes.get("app.css", 0)}


class Fly:
    """``uav-soil fly --sim`` as a child; ``url`` once it printed one."""

    def __init__(self, out: Path, seed: int, speedup: float, web: bool,
                 mission: Path | None = None) -> None:
        args = [sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--seed", str(seed),
                "--speedup", str(speedup), "--out", str(out), "--no-live"]
        if web:
            args += ["--web", "0"]
        if mission is not None:
            args += ["--mission", str(mission)]
        self.out = out
        self.proc = subprocess.Popen(args, cwd=REPO, text=True, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                     env={**os.environ, "PYTHONPATH": str(REPO)})
        self.url: str | None = None
        self._got = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            m = re.search(r"web view\s+(\S+)", line)
            if m and self.url is None:
                self.url = m.group(1)
                self._got.set()
        self._got.set()

    def wait_url(self, timeout: float = 60.0) -> str:
        if not self._got.wait(timeout) or self.url is None:
            raise RuntimeError("the agent printed no URL")
        return self.url

    def wait(self, timeout: float = 600.0) -> int:
        return self.proc.wait(timeout)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def specks_mission(tmp: Path, steps: int) -> Path:
    """The paper's mission over 400 soil specks of 1.2 m: never found, ``steps`` steps."""
    import cv2

    rng = np.random.default_rng(7)
    field = np.zeros((1000, 1000), np.uint8)
    for x, y in rng.integers(20, 980, (400, 2)):
        cv2.circle(field, (int(x), int(y)), 6, 255, -1)
    cv2.imwrite(str(tmp / "specks.png"), field)
    text = (REPO / "missions" / "paper-high-visibility.toml").read_text()
    text = text.replace("[sim]\n", f"[sim]\nmap = \"{tmp / 'specks.png'}\"\n")
    text = text.replace("max_steps = 300", f"max_steps = {steps}")
    (tmp / "specks.toml").write_text(text)
    return tmp / "specks.toml"


def loop_figures(out: Path) -> dict[str, float]:
    steps = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    steps = [e for e in steps if e.get("event") == "step"]
    decide = [float(e["decide_ms"]) for e in steps]
    period = [1e3 * (b["t_rel_s"] - a["t_rel_s"]) for a, b in itertools.pairwise(steps)]
    return {"steps": len(steps), "decide_p50_ms": _pct(decide, 50),
            "decide_p95_ms": _pct(decide, 95), "step_p50_ms": _pct(period, 50),
            "step_p95_ms": _pct(period, 95)}


def chromium() -> str | None:
    try:
        import playwright  # noqa: F401
    except ImportError:
        return None
    return next((p for p in (os.environ.get("UAV_SOIL_CHROMIUM"), shutil.which("chromium"),
                             "/usr/bin/chromium") if p and os.access(p, os.X_OK)), None)


def with_browser(fn: Callable[[Any], Any]) -> Any:
    from playwright.sync_api import sync_playwright

    exe = chromium()
    if exe is None:
        raise RuntimeError("no chromium (make chromium), or run with --no-browser")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=FLAGS)
        try:
            return fn(b)
        finally:
            b.close()


def open_pages(browser: Any, url: str, n: int) -> list[Any]:
    pages = []
    for _ in range(n):
        ctx = browser.new_context(viewport={"width": 1280, "height": 800})
        ctx.route("**/*", lambda r: r.continue_() if "127.0.0.1" in r.request.url
                  else r.abort())
        page = ctx.new_page()
        page.goto(url, wait_until="load")
        pages.append(page)
    return pages


def latency_browser(seed: int, speedup: float, seconds: float, tmp: Path) -> dict[str, float]:
    fly = Fly(tmp / "latency", seed, speedup, web=True, mission=specks_mission(tmp, 300))
    try:
        url = fly.wait_url()

        def measure(browser: Any) -> list[float]:
            [page] = open_pages(browser, url, 1)
            page.wait_for_function("() => window.uavView.latencies.length > 5", timeout=60_000)
            n0 = page.evaluate("() => window.uavView.latencies.length")
            page.wait_for_timeout(int(1000 * seconds))
            return list(page.evaluate(f"() => window.uavView.latencies.slice({n0})"))
        lat = with_browser(measure)
    finally:
        fly.stop()
    return {"samples": len(lat), "rate_hz": len(lat) / seconds, "p50_ms": _pct(lat, 50),
            "p95_ms": _pct(lat, 95), "max_ms": max(lat) if lat else float("nan")}


def latency_ws(seed: int, speedup: float, seconds: float, tmp: Path) -> dict[str, float]:
    import aiohttp

    fly = Fly(tmp / "latency", seed, speedup, web=True, mission=specks_mission(tmp, 300))
    try:
        url = fly.wait_url()
        base = url.split("?")[0]

        async def run() -> list[float]:
            lat: list[float] = []
            async with aiohttp.ClientSession() as http, http.ws_connect(f"{base}ws") as ws:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    raw = await ws.receive(timeout=10)
                    if raw.type != aiohttp.WSMsgType.TEXT:
                        break
                    msg = json.loads(raw.data)
                    if msg.get("type") == "tel":
                        lat.append(1e3 * (time.time() - msg["t_wall"]))
            return lat
        lat = asyncio.run(run())
    finally:
        fly.stop()
    return {"samples": len(lat), "rate_hz": len(lat) / seconds, "p50_ms": _pct(lat, 50),
            "p95_ms": _pct(lat, 95), "max_ms": max(lat) if lat else float("nan")}


def _ws_pages(url: str, n: int, fly: Fly) -> None:
    """``n`` WebSocket readers (no browser) until the flight ends."""
    import aiohttp

    async def reader(http: aiohttp.ClientSession) -> None:
        async with http.ws_connect(url.split("?")[0] + "ws") as ws:
            async for _ in ws:
                pass

    async def run() -> None:
        async with aiohttp.ClientSession() as http:
            tasks = [asyncio.create_task(reader(http)) for _ in range(n)]
            while fly.proc.poll() is None:
                await asyncio.sleep(0.2)
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
    asyncio.run(run())


def decision(seed: int, speedup: float, pages: int, browser_ok: bool, tmp: Path,
             steps: int) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    mission = specks_mission(tmp, steps)
    for label, web, n in (("no --web", False, 0), ("--web, 0 pages", True, 0),
                          (f"--web, {pages} pages", True, pages)):
        d = tmp / label.replace(" ", "_").replace(",", "")
        fly = Fly(d, seed, speedup, web, mission)
        try:
            if n:
                url = fly.wait_url()
                if browser_ok:
                    def watch(b: Any, url: str = url, n: int = n, fly: Fly = fly) -> None:
                        open_pages(b, url, n)
                        fly.wait()
                    with_browser(watch)
                else:
                    _ws_pages(url, n, fly)
            fly.wait()
        finally:
            fly.stop()
        out[label] = loop_figures(d)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=2, help="simulator seed (2: ~100 steps)")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--pages", type=int, default=5)
    ap.add_argument("--steps", type=int, default=60, help="steps per decision-loop flight")
    ap.add_argument("--seconds", type=float, default=15.0, help="latency sampling window")
    ap.add_argument("--no-browser", action="store_true",
                    help="measure with an aiohttp WebSocket client instead of chromium")
    args = ap.parse_args()
    if not args.no_browser and chromium() is None:
        print("no chromium or playwright (make chromium): measuring with a WebSocket client")
        args.no_browser = True
    sizes = page_size()
    print(f"page size        js+css {sizes['js+css'] / 1000:.1f} kB (app.js "
          f"{sizes.get('app.js', 0) / 1000:.1f}, app.css {sizes.get('app.css', 0) / 1000:.1f},"
          f" index.html {sizes.get('index.html', 0) / 1000:.1f}); target <= 300 kB", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-web-") as t:
        tmp = Path(t)
        how = latency_ws if args.no_browser else latency_browser
        lat = how(args.seed, args.speedup, args.seconds, tmp)
        print(f"tel -> page      {'ws client' if args.no_browser else 'chromium'}: "
              f"{lat['samples']} samples at {lat['rate_hz']:.1f} Hz, p50 {lat['p50_ms']:.1f} ms,"
              f" p95 {lat['p95_ms']:.1f} ms, max {lat['max_ms']:.1f} ms; target <= 100/250 ms",
              flush=True)
        dec = decision(args.seed, args.speedup, args.pages, not args.no_browser, tmp,
                       args.steps)
        for label, f in dec.items():
            print(f"decision loop    {label:>16}: {f['steps']:3.0f} steps, decide p50 "
                  f"{f['decide_p50_ms']:.2f} / p95 {f['decide_p95_ms']:.2f} ms, step period "
                  f"p50 {f['step_p50_ms']:.0f} / p95 {f['step_p95_ms']:.0f} ms", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
