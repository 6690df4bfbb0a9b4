"""The report in a real browser: headless Chromium (Debian's package, driven by Playwright).

``.ci/run`` installs Chromium when it is missing; outside CI a machine without it skips these.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


def _need_chromium():
    if not os.path.exists(CHROMIUM):
        if os.environ.get("CI"):
            pytest.fail(f"no Chromium at {CHROMIUM}: .ci/run should have installed Debian's chromium")
        pytest.skip("Chromium is not installed (apt-get install chromium; .ci/run does it)")


@pytest.fixture(scope="module")
def report(tmp_path_factory, urban_env):
    from xuav_jax.flight.table import evaluate

    _need_chromium()
    out = tmp_path_factory.mktemp("browser")
    evaluate(urban_env.config, 3, 0, "sac", None, out, quiet=True, plot=False, env=urban_env)  # the session's env
    r = subprocess.run([sys.executable, "-m", "xuav_jax.report", "--scene", "urban", "--recording",
                        str(out / "episodes.npz"), "--episode", "2", "--method", "gradient", "--out", str(out / "report.html")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    with np.load(out / "episodes.npz") as z:
        rec = {k: z[k] for k in z.files}
    return out / "report.html", rec


@pytest.fixture(scope="module")
def page(report):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        pg = browser.new_page(viewport={"width": 1400, "height": 1300})
        pg.errors, pg.requests = [], []
        pg.on("console", lambda m: pg.errors.append(m.text) if m.type in ("error", "warning") else None)
        pg.on("pageerror", lambda e: pg.errors.append(str(e)))
        pg.on("request", lambda r: pg.requests.append(r.url))
        pg.goto(report[0].as_uri())
        pg.wait_for_selector("body[data-ready='1']", timeout=30000)
        yield pg
        browser.close()


_GRADS = []


def _window_lines(rec, k, w):
    """What ``python -m xuav_jax.explain --episode k --window w`` computes."""
    from xuav_jax.explain import explain_window
    from xuav_jax.explain.attribution import make_window_gradients
    from xuav_jax.flight.policy import load as load_policy_fn

    if not _GRADS:
        _GRADS.append(make_window_gradients(load_policy_fn("sac", None)[0]))
    n = int(rec["length"][k])
    return explain_window(_GRADS[0], rec["obs"][:n, k], rec["action"][:n, k], w)


def test_opens_without_errors_or_requests_and_the_scrubber_moves_the_step(page, report, tmp_path):
    _, rec = report
    assert page.errors == []
    assert page.requests == [report[0].as_uri()], "the page requested something besides itself"
    state = page.evaluate("window.xuavReport.state()")
    assert state["episode"] == 2 and state["step"] == 0
    before = page.inner_text("#step-label")
    page.focus("#scrubber")
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    state = page.evaluate("window.xuavReport.state()")
    assert state["step"] == 3 and page.inner_text("#step-label") != before
    assert page.input_value("#scrubber") == "3"
    # drag the scrubber to a window with a distinguishable action: the step and the text follow,
    # as python -m xuav_jax.explain prints them
    length = int(rec["length"][2])
    target = next(w for w in range(length // 3, length - 5)
                  if any(c != "-" for c in _window_lines(rec, 2, w).classes.values()))
    text_before = page.text_content("#text")
    page.eval_on_selector("#scrubber", "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", target)
    state = page.evaluate("window.xuavReport.state()")
    assert state["step"] == target and state["window"] == target
    e = _window_lines(rec, 2, target)
    assert page.text_content("#text").strip() == "\n".join(e.lines) != text_before.strip()
    assert f"steps {target} to {target + 4}" in page.text_content("#window-title")
    # the last steps keep the last window
    page.eval_on_selector("#scrubber", "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", length - 1)
    assert page.evaluate("window.xuavReport.state()")["window"] == length - 5
    # clicking another flight in the top view opens it
    page.dispatch_event('#topview .hit[data-episode="0"]', "click")
    state = page.evaluate("window.xuavReport.state()")
    assert state["episode"] == 0 and state["step"] == 0
    assert page.input_value("#scrubber") == "0" and page.get_attribute("#scrubber", "max") == str(int(rec["length"][0]) - 1)
    assert page.errors == []

    shot = tmp_path / "report.png"
    page.screenshot(path=str(shot), full_page=True)
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[0] > 800 and img.shape[1] >= 1400
    assert img.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200, "blank screenshot"
    depth = np.asarray(Image.open(__import__("io").BytesIO(page.locator("#depth").screenshot())).convert("RGB"))
    assert depth.std() > 5, "blank depth image"


def test_depth_image_and_flood_fill_match_the_python_visual(page, report, urban_env):
    """The page re-renders the depth image in JavaScript (the exact camera, per pixel cell): it must
    be explain's image and masks, and each grid cell's minimum over its pixels the recorded feature."""
    from xuav_jax.explain.visual import Renderer, VisualConfig, segments
    from xuav_jax.sim import features

    _, rec = report
    renderer, cfg = Renderer(urban_env), VisualConfig()
    checked = 0
    for k in range(3):
        n = int(rec["length"][k])
        for s in range(0, n - 5, 10):
            img = renderer(rec["xy"][s, k], rec["yaw"][s, k])
            js = np.array(page.evaluate(f"window.xuavReport.depthImage({k}, {s})"), np.float64).reshape(img.shape)
            js[js < 0] = np.inf
            assert np.array_equal(np.isfinite(js), np.isfinite(img)), (k, s)
            fin = np.isfinite(img)
            assert np.abs(js[fin] - img[fin]).max(initial=0.0) < 2e-3, (k, s)
            h, w = js.shape
            cell_min = js.reshape(features.GRID_ROWS, h // features.GRID_ROWS, features.GRID_COLS,
                                  w // features.GRID_COLS).min(axis=(1, 3)).reshape(-1)
            feature = features.feature_to_depth(rec["obs"][s, k, :features.NUM_DEPTH])
            assert np.array_equal(np.isfinite(cell_min), np.isfinite(feature)), (k, s)
            seen = np.isfinite(feature)
            assert np.abs(cell_min[seen] - feature[seen]).max(initial=0.0) < 2e-3, (k, s)
            e = _window_lines(rec, k, s)
            chosen = sorted({i for v in e.chosen.values() for i in v})
            want = {i: int(m.sum()) for i, m in segments(img, chosen, e.values, cfg).items()}
            got = {int(i): v for i, v in page.evaluate(f"window.xuavReport.masks({k}, {s})").items()}
            assert got.keys() == want.keys(), (k, s)
            for i in want:
                assert abs(got[i] - want[i]) <= 0.02 * want[i] + 2, (k, s, i)
            checked += len(want)
    assert checked > 0, "no window highlighted an obstacle: nothing compared"


def test_depth_image_matches_python_near_and_inside_obstacles(page, urban_env):
    """Poses that flights seldom reach: beside obstacles (their bounding boxes across the camera's
    plane, so no pixel range bounds them) and inside one (every pixel 0)."""
    from xuav_jax.explain.visual import Renderer
    from xuav_jax.sim import depth

    renderer = Renderer(urban_env)
    arrays = depth.obstacle_arrays(urban_env.scene_model)
    box = arrays[depth.BOX]
    rng = np.random.default_rng(0)
    centres = box["pos"][rng.choice(len(box["pos"]), 12, replace=False), :2]
    reach = box["size"][:, :2].max(axis=1).mean() + 4.0
    poses = [(c + rng.normal(0.0, reach, 2), rng.uniform(-np.pi, np.pi)) for c in centres]
    poses.append((box["pos"][0, :2] - [depth.CameraConfig().forward_offset, 0.0], 0.0))  # the camera at a building's centre
    for xy, yaw in poses:
        xy, yaw = np.asarray(xy, np.float32), np.float32(yaw)
        img = renderer(xy, yaw)
        js = np.array(page.evaluate(f"window.xuavReport.depthAt({float(xy[0])!r}, {float(xy[1])!r}, {float(yaw)!r})"),
                      np.float64).reshape(img.shape)
        js[js < 0] = np.inf
        assert np.array_equal(np.isfinite(js), np.isfinite(img)), (xy, yaw)
        fin = np.isfinite(img)
        assert np.abs(js[fin] - img[fin]).max(initial=0.0) < 2e-3, (xy, yaw)
    assert (js == 0).all(), "the camera inside a building sees 0 everywhere"
