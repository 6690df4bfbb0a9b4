"""The trust suite's timings: one window's attribution and text, and its visual, on this machine."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from xuav_jax.explain import explain_window
from xuav_jax.explain.attribution import make_attribution
from xuav_jax.explain.trust.windows import WINDOW, Windows
from xuav_jax.explain.visual import Renderer, VisualConfig, save_png, segments, visual_rgb
from xuav_jax.sim.env import EnvConfig, make_env

def _robust_ms(times: list[float], rounds: int = 5) -> dict:
    """Median ms over all calls, and the smallest of the ``rounds`` consecutive rounds' medians
    (other processes on a shared CPU only add time, so that is the nearest to an idle machine)."""
    t = np.asarray(times) * 1e3
    parts = np.array_split(t, min(rounds, len(t)))
    return {"median": float(np.median(t)), "best_round_median": float(min(np.median(p) for p in parts))}


def time_per_window(policy_fn, method: str, reference: np.ndarray, w: Windows, repeats: int) -> dict:
    """ms of one window's attribution and text (jitted, after warm-up; see :func:`_robust_ms`)."""
    attribute = make_attribution(policy_fn, method, reference)
    times = []
    for i in range(repeats + 3):
        b = i % len(w.obs)
        t0 = time.perf_counter()
        explain_window(attribute, w.obs[b], w.actions[b], 0, WINDOW, layout=w.layout)
        times.append(time.perf_counter() - t0)
    return _robust_ms(times[3:])


def time_visual(w: Windows, rec_xy: dict, repeats: int, env_config=None) -> dict:
    """ms of the visual explanation (re-render, seeds, flood fill, colour, PNG) of a window, in
    the env of ``env_config`` (an ``EnvConfig``; its scene and layout are the recording's)."""
    scene = "suburban" if "suburban" in rec_xy else next(iter(rec_xy))
    env = make_env(dataclasses.replace(env_config or EnvConfig(), scene=scene, scene_seed=rec_xy[scene]["scene_seed"]))
    renderer = Renderer(env, VisualConfig())
    idx = np.flatnonzero(w.scene == scene)
    out = Path("runs") / "explanation_trust_visual.png"
    out.parent.mkdir(exist_ok=True)
    times = []
    for i in range(repeats + 3):
        b = idx[i % len(idx)]
        xy, yaw = rec_xy[scene]["xy"][w.start[b], w.episode[b]], rec_xy[scene]["yaw"][w.start[b], w.episode[b]]
        t0 = time.perf_counter()
        image = renderer(xy, yaw)
        nearest = list(np.argsort(-w.obs[b, 0, :w.layout.num_depth])[:3])  # three cells to flood-fill
        masks = segments(image, nearest, w.obs[b, 0], renderer.cfg, w.layout)
        save_png(visual_rgb(image, masks, layout=w.layout), out)
        times.append(time.perf_counter() - t0)
    return _robust_ms(times[3:])
