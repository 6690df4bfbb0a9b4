"""Measure the flight report: page size, its open and frame times in Chromium, the video's render time.

``python -m experiments.bench_report`` makes the 100-episode report of each scene with
``python -m xuav_jax.report`` (re-running the evaluation where there is no recording), opens
each ``--repeats`` times in headless Chromium (a fresh browser context each time) and times
navigation to the page's ready mark; times an interactive frame (the scrubber moving the
longest flight one step: its exact depth image re-rendered, :func:`frame_times`); saves a
screenshot of the urban report; renders a 500-step urban flight at 640x360 with ``--video``
and times the command and its frames.  Writes ``experiments/results/bench_report.json`` and
``report_urban.png``.  Targets (issue 20): a page under 20 MB that opens in under 2 s, a frame
well under 100 ms; a 500-step video in at most a minute.
"""

from __future__ import annotations

import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from xuav_jax import cli
from xuav_jax.explain.attribution import DEFAULT_METHOD
from xuav_jax.files import portable_command

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "experiments" / "results"
CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


_CPU = {}


def _children_cpu() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _run(cmd: list[str]) -> tuple[float, str]:
    """Wall seconds and stdout of a command; its CPU seconds (user + system) in ``_CPU['last']``."""
    c0, t0 = _children_cpu(), time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip().splitlines()[-1:]}")
    _CPU["last"] = round(_children_cpu() - c0, 1)
    return time.perf_counter() - t0, r.stdout


def open_times(path: Path, repeats: int, shot: Path | None = None) -> dict:
    """Median / max seconds from ``page.goto`` to the page's ready mark, fresh context each time."""
    from playwright.sync_api import sync_playwright

    walls, in_page = [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        for i in range(repeats):
            context = browser.new_context(viewport={"width": 1400, "height": 1300})
            page = context.new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            t0 = time.perf_counter()
            page.goto(path.resolve().as_uri())
            page.wait_for_selector("body[data-ready='1']", timeout=60000)
            walls.append(time.perf_counter() - t0)
            in_page.append(page.evaluate("performance.now()"))  # ms since navigation start, just after ready
            if errors:
                raise SystemExit(f"{path}: page errors {errors}")
            if shot is not None and i == repeats - 1:
                k, s = page.evaluate(_PICK, candidates(path)[:200])
                page.evaluate(f"window.xuavReport.setEpisode({k}, {s})")
                page.screenshot(path=str(shot), full_page=True)
            context.close()
        browser.close()
    return {"goto_to_ready_s_median": round(statistics.median(walls), 3), "goto_to_ready_s_max": round(max(walls), 3),
            "navigation_to_ready_ms_median": round(statistics.median(in_page), 1), "repeats": repeats}


_SCRUB = """([k, poses]) => {
  const r = window.xuavReport, frame = [], image = [];
  r.setEpisode(k, 0);
  for (let s = 1; s < poses.length; s++) { const t0 = performance.now(); r.setStep(s); frame.push(performance.now() - t0); }
  for (const [x, y, yaw] of poses) { const t0 = performance.now(); r.depthAt(x, y, yaw); image.push(performance.now() - t0); }
  return [frame, image];
}"""


def frame_times(path: Path, rec_path: Path, steps: int = 300) -> dict:
    """Milliseconds per interactive frame in Chromium, scrubbing the longest flight step by step.

    A frame is ``setStep`` on a step not seen before: the exact depth image (every pixel a cell),
    the flood fills, the canvases (depth image, grid, bars, timeline) and the text, not the
    browser's paint after it; the depth image is also timed alone (``depthAt``, the same poses).
    """
    from playwright.sync_api import sync_playwright

    with np.load(rec_path) as z:
        k = int(np.argmax(z["length"]))
        n = min(int(z["length"][k]), steps)
        poses = [[float(z["xy"][s, k, 0]), float(z["xy"][s, k, 1]), float(z["yaw"][s, k])] for s in range(n)]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1300})
        page.goto(path.resolve().as_uri())
        page.wait_for_selector("body[data-ready='1']", timeout=60000)
        frame, image = page.evaluate(_SCRUB, [k, poses])
        browser.close()
    pct = lambda v, q: round(float(np.percentile(v, q)), 2)  # noqa: E731
    return {"episode": k, "frames": len(frame), "frame_ms_median": pct(frame, 50), "frame_ms_p95": pct(frame, 95),
            "frame_ms_max": round(max(frame), 2), "depth_image_ms_median": pct(image, 50),
            "depth_image_ms_max": round(max(image), 2)}


def candidates(path: Path) -> list[tuple[int, int]]:
    """(episode, step) whose window turns rapidly because of an obstacle: the screenshot's subject."""
    import base64
    import zlib

    html = path.read_text()
    manifest = json.loads(re.search(r'<script type="application/json" id="manifest">(.*?)</script>', html, re.S).group(1))
    raw = zlib.decompress(base64.b64decode(re.search(r'<script type="text/plain" id="blob">(.*?)</script>', html, re.S).group(1)))
    d = manifest["arrays"]["line"]
    line = np.frombuffer(raw, "<u4", int(np.prod(d["shape"])), d["offset"]).reshape(d["shape"])
    out = []
    for e in manifest["episodes"]:
        for w in range(e["windows"]):
            yaw_line = manifest["lines"][line[e["window"] + w, 1]]
            if "Rapid Turn" in yaw_line and "Obstacle" in yaw_line and w >= 40:
                out.append((e["k"], w))
    return out


_PICK = """(cands) => {
  for (const [k, s] of cands) if (Object.keys(window.xuavReport.masks(k, s)).length) return [k, s];
  return [0, 0];
}"""


def main(argv=None) -> int:
    p = cli.OneLineParser(prog="python -m experiments.bench_report", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=cli.integer(1, 1000, "--repeats"), default=5, help="page opens timed per report")
    p.add_argument("--scenes", default="urban,suburban", help="reports to measure")
    p.add_argument("--out", default=str(RESULTS / "bench_report.json"), help="result JSON path")
    args = p.parse_args(argv)
    py = sys.executable
    result = {"command": portable_command("experiments.bench_report", sys.argv[1:] if argv is None else argv),
              "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared)", "date": time.strftime("%Y-%m-%d"),
              "targets": {"page_mb": 20, "open_s": 2.0, "frame_ms": 100, "video_500_steps_s": 60}, "pages": {},
              "load_average_1min_at_start": round(os.getloadavg()[0], 2),
              "note": "the 2 cores are shared with other sessions: the load average says how busy they were",
              "build_attribution_method": DEFAULT_METHOD}
    for scene in args.scenes.split(","):
        html = ROOT / "runs" / "report" / scene / "report.html"
        rec_path = ROOT / "runs" / "eval" / scene / "episodes.npz"
        if not rec_path.exists():
            _run([py, "-m", "xuav_jax.eval", "--scene", scene, "--quiet"])
        seconds, out = _run([py, "-m", "xuav_jax.report", "--scene", scene, "--out", str(html)])
        with np.load(rec_path) as z:
            episodes, steps = z["length"].shape[0], int(z["length"].sum())
        result["pages"][scene] = {
            "episodes": episodes, "steps": steps, "bytes": html.stat().st_size,
            "mb": round(html.stat().st_size / 1e6, 2), "build_command_s": round(seconds, 1),
            "build_command_cpu_s": _CPU["last"],
            **open_times(html, args.repeats, RESULTS / "report_urban.png" if scene == "urban" else None),
            "scrub": frame_times(html, rec_path),
        }
        print(scene, result["pages"][scene])

    # video: each scene's longest flight (urban: a 500-step time-limit one), 640x360
    import imageio_ffmpeg

    result["videos"] = {}
    for scene in args.scenes.split(","):
        with np.load(ROOT / "runs" / "eval" / scene / "episodes.npz") as z:
            k = int(np.argmax(z["length"]))
            length = int(z["length"][k])
        video = ROOT / "runs" / "report" / scene / f"episode{k}.mp4"
        seconds, out = _run([py, "-m", "xuav_jax.report", "--scene", scene, "--episode", str(k), "--no-html",
                             "--video", str(video), "--video-size", "640x360", "--quiet"])
        m = re.search(r"(\d+) frames at (\d+x\d+) in ([\d.]+) s with (\w+)", out)
        frames, secs = imageio_ffmpeg.count_frames_and_secs(str(video))
        result["videos"][scene] = {
            "episode": k, "steps": length, "size": m.group(2), "backend": m.group(4),
            "frames_in_file": frames, "video_seconds": secs, "bytes": video.stat().st_size,
            "render_s": float(m.group(3)), "render_s_per_frame": round(float(m.group(3)) / frames, 4),
            "command_s": round(seconds, 1), "command_cpu_s": _CPU["last"],
        }
        print("video", scene, result["videos"][scene])
    result["build_command_includes"] = ("interpreter start, recording and policy load, the attribution of every "
                                        "window with build_attribution_method, the page's payload")
    result["frame_includes"] = ("setStep on a step not seen before: the exact depth image (every pixel a cell), "
                                "flood fills, canvases (depth image, grid, bars, timeline), text; not the paint after it; "
                                "depth_image_ms alone (the same poses)")
    result["video_render_includes"] = ("model build, GL context, per frame: pose, scene update, render, readback, "
                                       "text overlay, H.264 encode")
    result["video_command_includes"] = ("interpreter start, recording and policy load, attribution of the flight's "
                                        "windows, backend probe")
    result["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
