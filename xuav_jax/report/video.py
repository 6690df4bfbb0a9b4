"""A flight video: one episode from a chase camera, its explanation on every frame, to MP4.

MuJoCo's offscreen renderer draws the scene with the UAV at each recorded pose; the text
panel shows the step, both actions and the current window's textual explanation (IV-A).
A whole-scene frame costs about 1 s at 960x720 on this project's CPU (software OpenGL), so
the video's model is made cheap: it holds only the obstacles near the flight, each frame
draws only those within 80 m of the camera and not behind it (fog from 35 m hides where the
drawn scene ends), no shadows or reflections, an offscreen buffer of the frame's size
(``experiments/results/bench_report.json``: about 65 ms a 640x360 frame, all included).
Frames go straight to ffmpeg (imageio-ffmpeg's bundled binary, H.264) into a temporary file
that replaces the output when done.

The OpenGL backend is chosen by :func:`pick_backend`: each candidate (EGL, then OSMesa) is
tried in a child process first, since a backend fixes PyOpenGL's platform for the process
that loads it.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from xuav_jax import signals
from xuav_jax.errors import UserError
from xuav_jax.sim import features

BACKENDS = ("egl", "osmesa", "glfw")
_HIDDEN = 5  # geom group not drawn


class RendererError(UserError):
    """No offscreen OpenGL backend works here."""


_PROBE = """
import sys
from xuav_jax.report.video import gl_context
from xuav_jax._quiet import mujoco
ctx = gl_context(sys.argv[1], 32, 32)
ctx.make_current()
model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
print("ok")
"""


def gl_context(backend: str, width: int, height: int):
    """An offscreen OpenGL context of ``backend`` (MuJoCo's ``GLContext`` classes)."""
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise RendererError(f"unknown OpenGL backend {backend!r}; valid: {', '.join(BACKENDS)}")
    return GLContext(width, height)


def probe(backend: str, timeout: float = 60.0) -> str | None:
    """``None`` when ``backend`` can make an offscreen MuJoCo context here, else why not (one line)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        with warnings.catch_warnings():  # JAX warns on any fork; this one execs a fresh interpreter at once
            warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
            r = subprocess.run([sys.executable, "-c", _PROBE, backend], capture_output=True, text=True,
                               timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return f"no answer in {timeout:.0f} s"
    if r.returncode == 0 and r.stdout.strip().endswith("ok"):
        return None
    lines = [line.strip() for line in r.stderr.strip().splitlines() if line.strip()]
    # the first exception line is the cause; later ones come from destructors of the half-made context
    errors = [line for line in lines if re.match(r"^[\w.]*(Error|Exception)\b.*:", line)]
    return (errors[0] if errors else lines[-1] if lines else f"exit status {r.returncode}")[:200]


def pick_backend(candidates: list[str]) -> str:
    """The first of ``candidates`` that works (:func:`probe`); else a RendererError naming every one tried."""
    unknown = [b for b in candidates if b not in BACKENDS]
    if unknown or not candidates:
        raise RendererError(f"--gl takes backends from {', '.join(BACKENDS)}, got {','.join(candidates) or 'none'}")
    tried = []
    for b in candidates:
        reason = probe(b)
        if reason is None:
            return b
        tried.append(f"{b} ({reason})")
    raise RendererError("no offscreen OpenGL renderer for --video; tried " + "; ".join(tried)
                        + " - install libegl1 (EGL) or libosmesa6 (OSMesa), or pick others with --gl")


# ----------------------------------------------------------------------------- the video's model


def video_xml(scene_xml: str, keep: set[str], size: tuple[int, int], fog: tuple[float, float]) -> str:
    """The scene's MJCF with only the obstacle geoms named in ``keep``, a sky, fog and a frame-sized buffer."""
    # the scenes' header comments hold "--" (command lines), which strict XML forbids
    root = ET.fromstring(re.sub(r"<!--.*?-->", "", scene_xml, flags=re.S))
    world = root.find("worldbody")
    for geom in list(world.findall("geom")):
        if geom.get("type") != "plane" and geom.get("name") not in keep:
            world.remove(geom)
    asset = root.find("asset")
    ET.SubElement(asset, "texture", type="skybox", builtin="gradient", rgb1="0.55 0.72 0.92", rgb2="0.93 0.95 0.98",
                  width="16", height="256")
    visual = root.find("visual")
    if visual is None:
        visual = ET.SubElement(root, "visual")
    for tag in ("global", "map", "rgba", "quality", "headlight"):
        for old in visual.findall(tag):
            visual.remove(old)
    ET.SubElement(visual, "global", offwidth=str(size[0]), offheight=str(size[1]))
    ET.SubElement(visual, "map", fogstart=f"{fog[0]:.3f}", fogend=f"{fog[1]:.3f}", znear="0.02", zfar="6")
    ET.SubElement(visual, "rgba", fog="0.8 0.86 0.94 1", haze="0.8 0.86 0.94 1")
    ET.SubElement(visual, "quality", shadowsize="0", offsamples="0")
    ET.SubElement(visual, "headlight", ambient="0.35 0.35 0.35", diffuse="0.55 0.55 0.55", specular="0.1 0.1 0.1")
    return ET.tostring(root, encoding="unicode")


def near_flight(obstacles, path_xy: np.ndarray, radius: float) -> set[str]:
    """Names of the obstacles whose bounding sphere comes within ``radius`` (planar) of the flight."""
    keep = set()
    pts = np.asarray(path_xy, np.float64)[::2]
    for o in obstacles:
        d = np.min(np.hypot(pts[:, 0] - o.pos[0], pts[:, 1] - o.pos[1])) - o.radius
        if d <= radius:
            keep.add(o.name)
    return keep


# ----------------------------------------------------------------------------- the text panel


def _font(size: int):
    import matplotlib
    from PIL import ImageFont

    try:
        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"), size)
    except OSError:
        return ImageFont.load_default()


def _wrap(draw, text: str, font, width: int) -> list[str]:
    words, lines, line = text.split(" "), [], ""
    for w in words:
        trial = (line + " " + w).strip()
        if line and draw.textlength(trial, font=font) > width:
            lines.append(line)
            line = "   " + w
        else:
            line = trial
    return lines + [line] if line else lines


def text_panel(lines: list[str], width: int, font, title: str | None = None):
    """An RGBA strip with the explanation lines wrapped to ``width`` pixels, on translucent dark."""
    from PIL import Image, ImageDraw

    probe_img = ImageDraw.Draw(Image.new("RGBA", (1, 1)))
    wrapped = ([title] if title else []) + [w for line in lines for w in _wrap(probe_img, line, font, width - 16)]
    step = int(font.size * 1.3) if hasattr(font, "size") else 14
    panel = Image.new("RGBA", (width, step * len(wrapped) + 10), (10, 14, 20, 170))
    draw = ImageDraw.Draw(panel)
    for i, line in enumerate(wrapped):
        draw.text((8, 5 + i * step), line, font=font, fill=(255, 236, 140, 255) if (title and i == 0) else (255, 255, 255, 255))
    return panel


# ----------------------------------------------------------------------------- rendering


def render_episode(model, rec: dict, k: int, windows: list, path, backend: str, size=(640, 360), steps: int | None = None,
                   window_size: int = 5, label: str = "", quiet: bool = False, keep_radius: float = 95.0,
                   view_range: float = 80.0, fog_start: float = 35.0,
                   scene: str | None = None, scene_seed: int | None = None) -> dict:
    """Render steps ``0 .. steps - 1`` of episode ``k`` to MP4 at ``path``; returns timings.

    ``windows``: the episode's window explanations (:func:`xuav_jax.report.data.explain_episodes`).
    The model holds the obstacles within ``keep_radius`` of the flight; each frame draws those
    within ``view_range`` of the camera and not behind it, fog hiding them from ``fog_start`` on
    (metres).
    """
    import imageio_ffmpeg
    from PIL import Image
    from tqdm import tqdm

    from xuav_jax._quiet import mujoco
    from xuav_jax.report.data import current_window, obstacles, outcome_name
    from xuav_jax.scenes import scene_xml
    from xuav_jax.scenes.layout import FLIGHT_ALTITUDE
    from xuav_jax.scenes.loading import scene_path

    t_start = time.perf_counter()
    width, height = size
    length = int(rec["length"][k])
    steps = length if steps is None else min(steps, length)
    scene = scene or str(rec.get("scene"))
    seed = int(rec.get("scene_seed", -1)) if scene_seed is None else scene_seed
    source = scene_path(scene).read_text() if seed < 0 else scene_xml(scene, seed)
    xy = rec["xy"][:length + 1, k].astype(np.float64)
    yaw = rec["yaw"][:length + 1, k].astype(np.float64)
    keep = near_flight(obstacles(model), xy[:steps + 1], keep_radius)
    vmodel = mujoco.MjModel.from_xml_string(video_xml(source, keep, size, fog=(fog_start / 150.0, view_range / 150.0)))
    vmodel.stat.extent = 150.0  # fog start and end are fractions of the model's extent
    # per frame, obstacles beyond the fog's end or behind the camera go to a hidden geom group
    ids = np.array([mujoco.mj_name2id(vmodel, mujoco.mjtObj.mjOBJ_GEOM, n) for n in sorted(keep)], np.int64)
    by_name = {o.name: o for o in obstacles(model)}
    centres = np.array([by_name[n].pos[:2] for n in sorted(keep)], np.float64).reshape(-1, 2)
    radii = np.array([by_name[n].radius for n in sorted(keep)], np.float64)
    data = mujoco.MjData(vmodel)

    ctx, mjr, scn, opt, pert, cam = _gl_scene(mujoco, vmodel, backend, width, height)
    rect = mujoco.MjrRect(0, 0, width, height)
    rgb = np.empty((height, width, 3), np.uint8)

    goal = rec["goal"][k].astype(np.float64)
    font, small = _font(max(11, height // 28)), _font(max(10, height // 32))
    panels: dict = {}
    outcome = outcome_name(rec, k).replace("_", " ")
    tmp = Path(path).parent / f".{Path(path).name}.{os.getpid()}.tmp.mp4"
    writer = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=10, codec="libx264", pix_fmt_in="rgb24",
                                         pix_fmt_out="yuv420p", macro_block_size=2, ffmpeg_log_level="error",
                                         output_params=["-preset", "veryfast", "-crf", "24", "-movflags", "+faststart"])
    timing = {"render_s": 0.0, "overlay_s": 0.0, "encode_s": 0.0}
    stop = signals.active()
    forget_tmp = lambda: tmp.unlink(missing_ok=True)  # noqa: E731  (a stop mid-video leaves no temp file)
    if stop is not None:
        stop.on_abort(forget_tmp)
    smooth_yaw = float(yaw[0])
    unwrapped = np.unwrap(yaw)
    try:
        with warnings.catch_warnings():  # JAX warns on any fork; this one starts ffmpeg
            warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
            writer.send(None)
        bar = tqdm(total=steps, desc=f"video episode {k}", unit="frame", disable=quiet, leave=False)
        for s in range(steps):
            t0 = time.perf_counter()
            data.qpos[:3] = [xy[s, 0], xy[s, 1], yaw[s]]
            mujoco.mj_kinematics(vmodel, data)
            smooth_yaw += 0.25 * (unwrapped[s] - smooth_yaw) if s else 0.0  # chase camera lags the turns
            _chase(cam, vmodel, xy[s], smooth_yaw, ids, centres, radii, view_range, FLIGHT_ALTITUDE)
            mujoco.mjv_updateScene(vmodel, data, opt, pert, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
            _add_markers(mujoco, scn, xy[:s + 1], goal, FLIGHT_ALTITUDE)
            mujoco.mjr_render(rect, scn, mjr)
            mujoco.mjr_readPixels(rgb, None, rect, mjr)
            t1 = time.perf_counter()
            frame = Image.fromarray(rgb[::-1])
            _overlay(frame, rec, k, s, length, windows, window_size, panels, font, small, label, outcome,
                     current_window)
            t2 = time.perf_counter()
            writer.send(frame.tobytes())
            t3 = time.perf_counter()
            timing["render_s"] += t1 - t0
            timing["overlay_s"] += t2 - t1
            timing["encode_s"] += t3 - t2
            bar.update(1)
        bar.close()
        writer.close()
        os.replace(tmp, path)
    except BaseException:
        writer.close()
        if tmp.exists():
            tmp.unlink()
        raise
    finally:
        if stop is not None:
            stop.forget(forget_tmp)
        mjr.free()
        ctx.free()
    return {"frames": steps, "seconds": time.perf_counter() - t_start, "obstacles_drawn": len(keep),
            **{key: round(v, 3) for key, v in timing.items()}}


def _gl_scene(mujoco, vmodel, backend: str, width: int, height: int):
    """The offscreen context and the scene options of the video: no shadows or reflections, fog,
    the hidden geom group off; a free camera."""
    ctx = gl_context(backend, width, height)
    ctx.make_current()
    mjr = mujoco.MjrContext(vmodel, mujoco.mjtFontScale.mjFONTSCALE_100)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, mjr)
    scn = mujoco.MjvScene(vmodel, maxgeom=2000)
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
        scn.flags[flag] = 0
    scn.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1
    opt, pert = mujoco.MjvOption(), mujoco.MjvPerturb()
    opt.geomgroup[_HIDDEN] = 0
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    return ctx, mjr, scn, opt, pert, cam


def _chase(cam, vmodel, xy: np.ndarray, yaw: float, ids, centres, radii, view_range: float, altitude: float) -> None:
    """Place the chase camera behind the UAV at ``xy`` heading ``yaw``; hide the obstacles beyond
    ``view_range`` of it or behind it."""
    ahead = np.array([math.cos(yaw), math.sin(yaw)])
    cam.lookat[:] = [xy[0] + 5 * ahead[0], xy[1] + 5 * ahead[1], altitude - 1.0]
    cam.distance, cam.azimuth, cam.elevation = 17.0, math.degrees(yaw), -17.0
    if len(ids):
        rel = centres - (np.asarray(xy) - 12.0 * ahead)  # about where the chase camera is
        seen = (np.hypot(rel[:, 0], rel[:, 1]) - radii <= view_range) & (rel @ ahead >= -radii - 5.0)
        vmodel.geom_group[ids] = np.where(seen, 0, _HIDDEN)


def _add_markers(mujoco, scn, past_xy: np.ndarray, goal: np.ndarray, altitude: float) -> None:
    """The goal (translucent red sphere of the goal radius) and the flown path as a trail."""
    def add(kind, size, pos, rgba):
        if scn.ngeom >= scn.maxgeom:
            return None
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, kind, np.asarray(size, np.float64), np.asarray(pos, np.float64), np.eye(3).reshape(-1),
                            np.asarray(rgba, np.float32))
        scn.ngeom += 1
        return g

    add(mujoco.mjtGeom.mjGEOM_SPHERE, [3.0, 0, 0], [goal[0], goal[1], altitude], [1.0, 0.2, 0.2, 0.5])
    add(mujoco.mjtGeom.mjGEOM_CYLINDER, [0.15, altitude / 2, 0], [goal[0], goal[1], altitude / 2], [1.0, 0.2, 0.2, 0.8])
    trail = past_xy[::-2][::-1][-120:]  # every second pose, the last 24 s, ending at the current one
    for a, b in zip(trail[:-1], trail[1:]):
        if np.hypot(*(b - a)) < 1e-3:
            continue
        g = add(mujoco.mjtGeom.mjGEOM_CAPSULE, [0.07, 0, 0], [0, 0, 0], [1.0, 0.85, 0.1, 0.9])
        if g is not None:
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.07, np.array([a[0], a[1], altitude - 0.4]),
                                 np.array([b[0], b[1], altitude - 0.4]))


def _overlay(frame, rec, k, s, length, windows, window_size, panels, font, small, label, outcome, current_window):
    from PIL import ImageDraw

    w, h = frame.size
    a = rec["action"][s, k]
    v = (float(a[0]) + 1.0) * 0.5 * features.V_MAX
    yr = math.degrees(float(a[1]) * features.OMEGA_MAX)
    draw = ImageDraw.Draw(frame, "RGBA")
    head = f"{label}  episode {k} ({outcome})   step {s}/{length - 1}   t = {s / 10:.1f} s"
    act = f"velocity command {v:.1f} m/s    yaw-rate command {yr:+.0f} deg/s" + (
        " (right)" if yr > 0.5 else " (left)" if yr < -0.5 else "")
    step = int(small.size * 1.3) if hasattr(small, "size") else 13
    draw.rectangle([0, 0, w, 2 * step + 8], fill=(10, 14, 20, 150))
    draw.text((8, 4), head, font=small, fill=(255, 255, 255, 255))
    draw.text((8, 4 + step), act, font=small, fill=(200, 230, 255, 255))
    win = current_window(length, s, window_size)
    if win < 0:
        return
    if win not in panels:
        e = windows[win]
        panels.clear()
        panels[win] = text_panel(e.lines, w, font, title=f"window: steps {e.start}-{e.start + e.size - 1}")
    panel = panels[win]
    frame.paste(panel, (0, h - panel.size[1]), panel)
