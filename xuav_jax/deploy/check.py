"""How close the features from a rendered depth image come to the env's exact camera.

The shipped policy flies ``episodes`` episodes per scene (:func:`xuav_jax.sim.rollout.run_episodes`,
``record=True``); at every ``every``-th recorded pose MuJoCo's offscreen renderer draws the
depth image (:class:`~xuav_jax.deploy.render.DepthRenderer`, 1280 x 720 at 110 x 70 deg by
default), :class:`~xuav_jax.deploy.DepthGrid` turns it into the depth features (25 for the 5 x 5 grid), and each is
compared with the env's exact camera at the same pose (:func:`xuav_jax.sim.depth.grid_features`).
A cell's error is ``|min(d_image, 20) - min(d_env, 20)|`` in metres (a vacant cell counts as
20 m: the feature difference times 20).  The bars: within 0.1 m in at least
99% of cells, and no cell whose exact depth is under 10 m read vacant.  The env's features at
each pose are also checked against the recorded observation (they are the same function).
"""

from __future__ import annotations

import time

import numpy as np


BARS = {"within_0_1m": 0.99, "vacant_within_10m": 0}


def measure(scenes=("suburban", "urban"), episodes: int = 4, every: int = 5, seed: int = 0, intrinsics=None,
            checkpoint: str | None = None, backend: str = "egl", progress=None, env_config=None) -> dict:
    """The measurement (JSON-ready): per scene and overall, the share of cells within 0.1 m, the
    error's p99 and maximum, cells under 10 m read vacant, the worst cells, and timings.
    ``env_config``: the env's settings (default ``EnvConfig()``), its scene replaced by each of ``scenes``."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from xuav_jax.deploy import DepthGrid, Intrinsics
    from xuav_jax.deploy.render import DepthRenderer, scene_spec
    from xuav_jax.flight import policy
    from xuav_jax.sim import depth
    from xuav_jax.sim.env import EnvConfig, make_env
    from xuav_jax.sim.rollout import run_episodes

    intrinsics = intrinsics or Intrinsics.from_fov(1280, 720)
    layout = (env_config or EnvConfig()).camera.layout
    policy_fn, desc = policy.load("sac", checkpoint, (env_config or EnvConfig()).contract)
    per_scene, all_err, all_env, all_img, worst = {}, [], [], [], []
    for scene in scenes:
        env = make_env(dataclasses.replace(env_config or EnvConfig(), scene=scene))
        cam = env.config.camera
        grid = DepthGrid(intrinsics, cam)
        renderer = DepthRenderer(scene_spec(scene), intrinsics, cam, backend)
        exact = jax.jit(lambda xy, yaw: depth.grid_features(env.tables, xy, yaw, cam)[0])
        rec = run_episodes(env, jax.jit(policy_fn), episodes, seed, record=True)
        poses = [(k, t) for k in range(episodes) for t in range(0, int(rec["length"][k]), every)]
        f_env, f_img, render_s, grid_s, obs_gap = [], [], [], [], 0.0
        for n, (k, t) in enumerate(poses):
            xy, yaw = rec["xy"][t, k], rec["yaw"][t, k]
            t0 = time.perf_counter()
            image = renderer(xy, yaw)
            t1 = time.perf_counter()
            f = grid(image)
            t2 = time.perf_counter()
            g = np.asarray(exact(jnp.asarray(xy, jnp.float32), jnp.float32(yaw)))
            obs_gap = max(obs_gap, float(np.abs(g - rec["obs"][t, k, :layout.num_depth]).max()))
            f_env.append(g)
            f_img.append(f)
            render_s.append(t1 - t0)
            grid_s.append(t2 - t1)
            if progress:
                progress(scene, n + 1, len(poses))
        renderer.close()
        f_env, f_img = np.stack(f_env), np.stack(f_img)
        err = np.abs(f_img.astype(np.float64) - f_env) * cam.depth_range
        d_env = layout.feature_to_depth(f_env)
        d_img = layout.feature_to_depth(f_img)
        per_scene[scene] = {**_summary(err, d_env, d_img, cam.depth_range), "poses": len(poses), "episodes": episodes,
                            "outcomes": [int(o) for o in rec["outcome"]],
                            "env_features_vs_recorded_obs_max": obs_gap,
                            "render_ms_median": 1e3 * float(np.median(render_s)),
                            "features_ms_median": 1e3 * float(np.median(grid_s))}
        for i in np.argsort(-err.reshape(-1))[:5]:
            p, c = divmod(int(i), layout.num_depth)
            k, t = poses[p]
            worst.append({"scene": scene, "episode": k, "step": t, "cell": layout.names[c],
                          "error_m": float(err[p, c]), "env_depth_m": _metres(d_env[p, c]),
                          "image_depth_m": _metres(d_img[p, c])})
        all_err.append(err)
        all_env.append(d_env)
        all_img.append(d_img)
    overall = _summary(np.concatenate(all_err), np.concatenate(all_env), np.concatenate(all_img), cam.depth_range)
    overall["passes"] = bool(overall["within_0_1m"] >= BARS["within_0_1m"]
                             and overall["vacant_within_10m"] <= BARS["vacant_within_10m"])
    worst.sort(key=lambda w: -w["error_m"])
    return {"overall": overall, "bars": BARS, "scenes": per_scene, "worst_cells": worst[:10],
            "camera": {"width": intrinsics.width, "height": intrinsics.height, "fx": intrinsics.fx, "fy": intrinsics.fy,
                       "cx": intrinsics.cx, "cy": intrinsics.cy, "fov_deg": list(intrinsics.fov_deg()),
                       "depth": "planar (MuJoCo's depth buffer)"},
            "every": every, "seed": seed, **desc}


def _metres(d) -> float | None:
    return None if not np.isfinite(d) else float(d)


def _summary(err: np.ndarray, d_env: np.ndarray, d_img: np.ndarray, depth_range: float) -> dict:
    """Shares and counts over cells (poses, cells); depths beyond ``depth_range`` metres read as vacant."""
    near = d_env < 10.0
    return {"cells": int(err.size), "within_0_1m": float((err <= 0.1).mean()),
            "error_p99_m": float(np.quantile(err, 0.99)), "error_max_m": float(err.max()),
            "error_mean_m": float(err.mean()),
            "cells_within_10m": int(near.sum()),
            "vacant_within_10m": int((near & ~np.isfinite(d_img)).sum()),
            "image_nearer_by_0_1m": int((d_img < np.minimum(d_env, depth_range) - 0.1).sum()),
            "image_farther_by_0_1m": int((np.minimum(d_img, depth_range) > d_env + 0.1).sum())}
