"""Replay page figures: size, build time, load time in headless Chromium, frame cost, playback rate.

    uv run python benchmarks/bench_replay.py [--seed 1]

Simulates scenario A (78 s), writes its replay with the three paper configurations, then opens it
in Debian's chromium (Selenium + chromedriver, explicit paths: nothing is downloaded) and prints:
file size, `forktrack replay` build time (the locator runs included), page load time (navigation
to ready script), the synchronous cost of one frame (300 frames across the run) and the frame rate
requestAnimationFrame actually delivers while playing at 8× for 3 s.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from forktrack.cli import main


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if chromium is None or driver is None:
        sys.exit("needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1100,1000",
                "--force-device-scale-factor=1"):  # fmt: skip
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(executable_path=driver), options=opts)


def measure(page: Path) -> dict[str, float]:
    d = browser()
    try:
        d.get("about:blank")
        t0 = time.perf_counter()
        d.get(page.as_uri())
        assert d.execute_script("return window.forktrackReplay.ready")
        load = time.perf_counter() - t0
        frame_ms = d.execute_script("return window.forktrackReplay.benchmark(300)")
        r0 = d.execute_script(
            "const r = window.forktrackReplay; r.setTime(r.t0); document.getElementById('speed').value = '8';"
            "document.getElementById('speed').dispatchEvent(new Event('change')); r.setPlaying(true);"
            "return r.rendered()"
        )
        time.sleep(3.0)
        r1 = d.execute_script("const r = window.forktrackReplay; r.setPlaying(false); return r.rendered()")
        return {"load_s": load, "frame_ms": frame_ms, "play_fps": (r1 - r0) / 3.0}
    finally:
        d.quit()


def run(seed: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir, page = Path(tmp) / "run-a", Path(tmp) / "replay.html"
        assert main(["simulate", "scenario-a", "--seed", str(seed), "--out", str(run_dir)]) == 0
        t0 = time.perf_counter()
        assert main(["replay", str(run_dir), "--out", str(page)]) == 0
        build = time.perf_counter() - t0
        m = measure(page)
        print(f"scenario A, seed {seed}, 3 configurations: {page.stat().st_size / 1e6:.3f} MB "
              f"(target <= 1.5 MB), built in {build:.1f} s")  # fmt: skip
        print(f"load {m['load_s']:.2f} s (target <= 2 s); frame {m['frame_ms']:.2f} ms "
              f"(60 fps budget 16.7 ms); playback {m['play_fps']:.0f} frames/s")  # fmt: skip


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    run(ap.parse_args().seed)
