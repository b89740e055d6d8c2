"""forktrack replay in a real browser: Debian's headless Chromium driven by Selenium.

The page must load in ≤ 2 s with an empty console and no request besides the file itself
(DevTools Network events and the page's resource timing entries; a positive control shows that a
request would be seen). Screenshots at fixed instants are checked pixel by pixel against the run
(independently of the page's own data): the truth disc is centred where truth.csv puts the vehicle,
mapped through the page's world → pixel transform, and each anchor's centre has the Figure 1 colour
of its link class in the last UWB cycle of ranges.csv.

Chromium and chromedriver are taken from the PATH (Debian: ``apt-get install chromium
chromium-driver``) and given to Selenium explicitly, so Selenium Manager never runs (nothing is
downloaded). Without them the tests skip. ``FORKTRACK_REPLAY_FIGURES=DIR`` also saves the
screenshots there (docs/figures/replay-*.png are made so).
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from forktrack.cli import main
from forktrack.streams import LINK_CLASS_COLOURS, LINK_CLASS_NAMES

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
selenium = pytest.importorskip("selenium", reason="selenium is not installed (dev dependency group)")
Image = pytest.importorskip("PIL.Image")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or CHROMEDRIVER is None,
    reason="Debian's chromium and chromium-driver are not installed (apt-get install chromium "
    "chromium-driver)",
)
WINDOW = (1100, 1000)


def rgb(hex_colour: str) -> tuple[int, int, int]:
    return tuple(int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))


def read_columns(path: Path) -> dict[str, np.ndarray]:
    import csv

    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    out = {}
    for k in rows[0]:
        try:
            out[k] = np.array([float(r[k]) for r in rows])
        except ValueError:
            out[k] = np.array([r[k] for r in rows])
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("browser") / "run-a"
    assert main(["simulate", "scenario-a", "--seed", "1", "--out", str(d)]) == 0
    return d


@pytest.fixture(scope="module")
def page(run_dir) -> Path:
    out = run_dir.parent / "replay-a.html"
    assert main(["replay", str(run_dir), "--configs", "uwb,uwb+imu+flow", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def driver():
    os.environ.setdefault("SE_OFFLINE", "true")  # belt and braces: Selenium Manager stays offline
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={WINDOW[0]},{WINDOW[1]}", "--force-device-scale-factor=1",
                "--disable-extensions", "--no-first-run", "--disable-background-networking"):  # fmt: skip
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    d = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    yield d
    d.quit()


def open_page(driver, path: Path) -> float:
    """Load the page; returns seconds until its script is ready. Clears the logs first."""
    driver.get("about:blank")
    driver.get_log("browser"), driver.get_log("performance")
    t0 = time.perf_counter()
    driver.get(path.as_uri())
    ready = driver.execute_script("return !!(window.forktrackReplay && window.forktrackReplay.ready)")
    assert ready
    return time.perf_counter() - t0


def requests_sent(driver) -> list[str]:
    urls = []
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg["method"] == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    return urls


def screenshot(driver, figure: str | None = None):
    """The window as an RGB image; saved as replay-<figure>.png if FORKTRACK_REPLAY_FIGURES is set."""
    png = driver.get_screenshot_as_png()
    figures = os.environ.get("FORKTRACK_REPLAY_FIGURES")
    if figures and figure:
        Path(figures).mkdir(parents=True, exist_ok=True)
        (Path(figures) / f"replay-{figure}.png").write_bytes(png)
    return Image.open(io.BytesIO(png)).convert("RGB")


def map_rect(driver) -> tuple[int, int, int, int]:
    """(left, top, right, bottom) screen pixels of the map canvas's drawing area."""
    js = "const r = document.getElementById('map').getBoundingClientRect();"
    js += " return [r.left, r.top, r.right, r.bottom]"
    left, top, right, bottom = driver.execute_script(js)
    return int(left) + 1, int(top) + 1, int(right) - 1, int(bottom) - 1  # inside the 1 px CSS border


def map_pixel(driver, x: float, y: float) -> tuple[float, float]:
    """Screen pixel of world (x, y) [m] from the page's transform (applied here, not by the page)."""
    T = driver.execute_script("return window.forktrackReplay.transform")
    left, top, _, _ = map_rect(driver)
    return left + T["ox"] + (x - T["xmin"]) * T["scale"], top + T["oy"] + (T["ymax"] - y) * T["scale"]


def map_black(driver, img: np.ndarray) -> np.ndarray:
    """(row, col) of the pure black pixels on the map: the truth disc is the only thing drawn so."""
    left, top, right, bottom = map_rect(driver)
    return np.argwhere(np.all(img[top:bottom, left:right] == 0, axis=2)) + np.array([top, left])


def link_classes_at(run_dir: Path, t: float) -> dict[str, int]:
    """Per anchor id, the class in the last UWB cycle at or before t (no range: out of range)."""
    r = read_columns(run_dir / "ranges.csv")
    anchors = [str(int(a)) for a in read_columns(run_dir / "anchors.csv")["anchor_id"]]
    seq = r["seq"][r["t_s"] <= t + 1e-9].max()
    rows = r["seq"] == seq
    got = {str(int(a)): LINK_CLASS_NAMES.index(c) for a, c in zip(r["anchor_id"][rows], r["link_class"][rows],
                                                                  strict=True)}  # fmt: skip
    return {a: got.get(a, 3) for a in anchors}


def test_loads_fast_with_no_console_message_and_no_request(driver, page):
    assert page.stat().st_size <= 1_500_000
    seconds = open_page(driver, page)
    assert seconds <= 2.0
    assert driver.get_log("browser") == []
    assert requests_sent(driver) == [page.as_uri()]
    assert driver.execute_script("return performance.getEntriesByType('resource').length") == 0
    # positive control: a request from the page is blocked by its CSP, and both checks see it
    driver.execute_script(
        "fetch('http://127.0.0.1:9/x').catch(() => {}); new Image().src = 'http://127.0.0.1:9/i.png'"
    )
    time.sleep(0.3)
    log = driver.get_log("browser")
    assert any("Content Security Policy" in e["message"] for e in log)


def test_tag_is_drawn_where_the_truth_says(driver, page, run_dir):
    open_page(driver, page)
    truth = read_columns(run_dir / "truth.csv")
    for t in (8.0, 31.3, 62.7):
        driver.execute_script(f"window.forktrackReplay.setTime({t})")
        img = np.asarray(screenshot(driver, "scenario-a" if t == 31.3 else None))
        x, y = np.interp(t, truth["t_s"], truth["x_m"]), np.interp(t, truth["t_s"], truth["y_m"])
        ex, ey = map_pixel(driver, x, y)
        black = map_black(driver, img)
        near = black[np.hypot(black[:, 1] + 0.5 - ex, black[:, 0] + 0.5 - ey) < 30]
        assert len(near) > 60 and len(near) == len(black), f"t = {t}: truth disc missing or duplicated"
        cy, cx = near.mean(axis=0) + 0.5
        assert abs(cx - ex) < 1.0 and abs(cy - ey) < 1.0, (t, (cx, cy), (ex, ey))


def instants_with_every_link_class(run_dir: Path) -> list[float]:
    """Mid-cycle instants at which, together, the anchors show LOS, NLOS-soft, NLOS-hard and out."""
    r = read_columns(run_dir / "ranges.csv")
    picks = []
    for cls in ("nlos_soft", "nlos_hard", "out"):
        if cls == "out":
            counts = {s: int((r["seq"] == s).sum()) for s in np.unique(r["seq"])}
            seq = next(s for s, n in counts.items() if n < 4)
        else:
            seq = r["seq"][r["link_class"] == cls][len(r["seq"][r["link_class"] == cls]) // 2]
        picks.append(float(r["t_s"][r["seq"] == seq][0]) + 0.05)
    return picks


def test_anchor_colours_are_the_link_classes_of_the_run(driver, page, run_dir):
    open_page(driver, page)
    anchors = read_columns(run_dir / "anchors.csv")
    seen = set()
    for t, name in zip(
        instants_with_every_link_class(run_dir), ("nlos-soft", "nlos-hard", "out"), strict=True
    ):
        driver.execute_script(f"window.forktrackReplay.setTime({t})")
        img = screenshot(driver, f"scenario-a-{name}" if name == "nlos-hard" else None)
        want = link_classes_at(run_dir, t)
        for aid, x, y in zip(anchors["anchor_id"], anchors["x_m"], anchors["y_m"], strict=True):
            px, py = map_pixel(driver, x, y)
            colour = img.getpixel((int(px), int(py)))
            cls = want[str(int(aid))]
            assert colour == rgb(LINK_CLASS_COLOURS[cls]), (t, int(aid), LINK_CLASS_NAMES[cls], colour)
            seen.add(cls)
    assert seen == {0, 1, 2, 3}


def test_slider_play_and_toggles_drive_the_view(driver, page):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    open_page(driver, page)
    replay = "window.forktrackReplay"
    t0, t1 = driver.execute_script(f"return [{replay}.t0, {replay}.t1]")
    slider = driver.find_element(By.ID, "slider")
    w = slider.size["width"]
    ActionChains(driver).move_to_element_with_offset(slider, int(w * 0.25), 0).click().perform()
    t = driver.execute_script(f"return {replay}.time()")
    assert t0 + 0.5 * (t1 - t0) < t < t0 + 0.9 * (t1 - t0)  # clicked 3/4 of the way along
    assert driver.find_element(By.ID, "clock").text == f"t = {t:.2f} s"
    driver.find_element(By.ID, "show-truth").click()  # hide the truth: no black disc left
    assert len(map_black(driver, np.asarray(screenshot(driver)))) == 0
    driver.find_element(By.ID, "show-truth").click()
    assert len(map_black(driver, np.asarray(screenshot(driver)))) > 60
    driver.execute_script(f"{replay}.setTime({t0})")
    driver.find_element(By.ID, "play").click()
    time.sleep(0.6)
    driver.find_element(By.ID, "play").click()
    played = driver.execute_script(f"return {replay}.time()") - t0
    assert 0.2 < played < 3.0  # real time at 1x, give or take a loaded machine


def test_error_plot_cursor_follows_the_time(driver, page):
    open_page(driver, page)
    js = "const r = document.getElementById('plot').getBoundingClientRect(); return [r.left, r.top, r.bottom]"
    left, top, bottom = driver.execute_script(js)
    box = driver.execute_script("return window.forktrackReplay.plotBox")
    t0, t1 = driver.execute_script("return [window.forktrackReplay.t0, window.forktrackReplay.t1]")
    for t in (5.0, 40.0, 70.0):
        driver.execute_script(f"window.forktrackReplay.setTime({t})")
        img = np.asarray(screenshot(driver))[int(top) + 1 : int(bottom) - 1]
        cols = np.unique(np.argwhere(np.all(img == rgb("#d62728"), axis=2))[:, 1])
        want = left + 1 + box["l"] + (t - t0) / (t1 - t0) * (box["r"] - box["l"])
        assert len(cols) == 1 and abs(cols[0] + 0.5 - want) <= 1.0, (t, cols, want)


def test_a_frame_costs_less_than_a_60_hz_refresh(driver, page):
    open_page(driver, page)
    ms = driver.execute_script("return window.forktrackReplay.benchmark(300)")
    assert ms < 1000 / 60


@pytest.fixture(scope="module")
def real_log(run_dir) -> tuple[Path, Path]:
    """A locate output of the run's ranges as a real device logs them (no truth, no link classes)
    and its replay (building from --scenario)."""
    r = read_columns(run_dir / "ranges.csv")
    log = run_dir.parent / "real-ranges.csv"
    rows = zip(r["t_s"], r["anchor_id"], r["range_m"], strict=True)
    log.write_text("t_s,anchor_id,range_m\n" + "".join(f"{t:.6f},{int(a)},{v:.6f}\n" for t, a, v in rows))
    loc, out = run_dir.parent / "loc", run_dir.parent / "real.html"
    args = ["--ranges", str(log), "--anchors", str(run_dir / "anchors.csv")]
    assert main(["locate", *args, "--tag-z", "1.5", "--config", "uwb", "--out", str(loc)]) == 0
    assert main(["replay", str(loc), *args, "--scenario", "scenario-a", "--out", str(out)]) == 0
    return loc, out


def test_real_log_replay_has_grey_anchors_and_no_truth(driver, run_dir, real_log):
    open_page(driver, real_log[1])
    assert driver.get_log("browser") == []
    driver.execute_script("window.forktrackReplay.setTime(20)")
    img = screenshot(driver, "real-log")
    anchors = read_columns(run_dir / "anchors.csv")
    for x, y in zip(anchors["x_m"], anchors["y_m"], strict=True):
        assert img.getpixel(tuple(int(v) for v in map_pixel(driver, x, y))) == rgb("#9e9e9e")
    bare = run_dir.parent / "bare.html"  # the estimate alone: no anchors, ranges or building
    assert main(["replay", str(real_log[0]), "--out", str(bare)]) == 0
    open_page(driver, bare)
    driver.execute_script("window.forktrackReplay.setTime(30)")
    assert driver.get_log("browser") == []


def test_covariance_ellipse_spans_the_estimates_sigmas(driver, real_log):
    """An ellipse {d : dᵀ P⁻¹ d ≤ k²} has the axis-aligned half extents k·√Pxx and k·√Pyy whatever
    its tilt; the pixels the estimate adds (shown minus hidden) must span them, P from estimate.csv."""
    loc, page = real_log
    est = read_columns(loc / "estimate.csv")
    open_page(driver, page)
    replay = "window.forktrackReplay"
    for name in ("ranges", "trails"):
        driver.execute_script(f"{replay}.setVisible('{name}', false)")
    t0, scale = driver.execute_script(f"return [{replay}.t0, {replay}.transform.scale]")
    left, top, right, bottom = map_rect(driver)
    k = math.sqrt(5.991)
    # ellipses of tens of pixels on both axes (a thin one's height is the marker's and the stroke's);
    # a log that is not a forktrack simulation is located with the generic device levels, whose
    # largest σ on this run is 0.22 m
    big = np.flatnonzero(np.sqrt(np.minimum(est["cov_xx_m2"], est["cov_yy_m2"])) > 0.15)
    for i in (big[0], big[len(big) // 2]):
        frame = math.ceil((est["t_s"][i] - t0) * 25 - 1e-9)
        t = t0 + frame / 25
        j = np.searchsorted(est["t_s"], t + 1e-9, side="right") - 1  # the output held at that frame
        driver.execute_script(f"{replay}.setTime({t})")
        shown = np.asarray(screenshot(driver))[top:bottom, left:right].astype(int)
        driver.execute_script(f"{replay}.setVisible('uwb', false)")
        hidden = np.asarray(screenshot(driver))[top:bottom, left:right].astype(int)
        driver.execute_script(f"{replay}.setVisible('uwb', true)")
        ys, xs = np.nonzero(np.abs(shown - hidden).sum(axis=2) > 0)
        half_w, half_h = (xs.max() - xs.min() + 1) / 2, (ys.max() - ys.min() + 1) / 2
        want_w, want_h = (
            k * math.sqrt(est["cov_xx_m2"][j]) * scale,
            k * math.sqrt(est["cov_yy_m2"][j]) * scale,
        )
        assert abs(half_w - want_w) < 2.0 and abs(half_h - want_h) < 2.0, (t, half_w, want_w, half_h, want_h)
        cx, cy = map_pixel(driver, est["x_m"][j], est["y_m"][j])
        assert abs((xs.min() + xs.max() + 1) / 2 + left - cx) < 1.5
        assert abs((ys.min() + ys.max() + 1) / 2 + top - cy) < 1.5
