"""What a report shows, from an evaluation recording: every window's explanation, the scene.

A flight of ``L`` steps has windows ``W = 0 .. L - size`` (paper IV: 5 steps, 0.5 s).  The
report's *current window* at step ``s`` is the one that starts there, ``W = min(s, L - size)``,
so step ``s`` shows what ``python -m xuav_jax.explain --episode k --window s`` prints.

:func:`window_attributions` is the only place an attribution method is chosen (today only
``"gradient"``, paper IV: the window-mean Jacobian); classes, chosen features and text come
from :func:`xuav_jax.explain.explain_window` unchanged.
"""

from __future__ import annotations

import base64
import dataclasses
import subprocess
import zlib
from pathlib import Path

import numpy as np

from xuav_jax.explain import DEFAULT_WINDOW, WindowExplanation, explain_window
from xuav_jax.explain.attribution import DEFAULT_METHOD, METHODS, get_method
from xuav_jax.explain.classes import HELD, VELOCITY_CLASSES, YAW_CLASSES
from xuav_jax.explain.text import obstacle_min_value
from xuav_jax.sim import features

OUTCOME_COLOURS = {"success": "#1565c0", "crash": "#d32f2f", "time_limit": "#ff8f00", "out_of_bounds": "#6a1b9a",
                   "running": "#616161"}
"""the top view's colours, as in :func:`xuav_jax.eval.plot_topview` (Fig. 4)"""

TABLE_OUTCOMES = ("success", "crash", "time_limit", "out_of_bounds")
PAGE_VELOCITY_CLASSES = VELOCITY_CLASSES + (HELD,)
"""the classes the page shows: Fig. 2's and Held (a steady window's, xuav_jax.explain.classes)"""
PAGE_YAW_CLASSES = YAW_CLASSES + (HELD,)
"""Table I's columns (:data:`xuav_jax.eval.TABLE_COLUMNS`) by outcome name"""

_CHUNK = 1024  # windows per attribution call: one compiled shape whatever the recording


def window_attributions(method: str, policy_fn, windows: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Attributions (n, 2, F) of the two actions to the F features for windows (n, size, F):
    :func:`xuav_jax.explain.attribution.window_attribution` of ``method`` against ``reference``
    (F,) (unused by the paper's gradient), vmapped over windows in fixed-size chunks."""
    import jax
    import jax.numpy as jnp

    from xuav_jax.explain.attribution import get_method, window_attribution

    m = get_method(method)
    windows = np.asarray(windows, np.float32)
    nf = windows.shape[-1]
    ref = jnp.zeros(nf, jnp.float32) if reference is None else jnp.asarray(reference, jnp.float32)
    batched = jax.jit(jax.vmap(lambda w: window_attribution(policy_fn, w, ref, m)))
    out = np.zeros((len(windows), features.NUM_ACTIONS, nf), np.float32)
    for start in range(0, len(windows), _CHUNK):
        part = windows[start:start + _CHUNK]
        padded = np.zeros((_CHUNK,) + windows.shape[1:], np.float32)
        padded[:len(part)] = part
        out[start:start + len(part)] = np.asarray(batched(jnp.asarray(padded)))[:len(part)]
    return out


def explain_episodes(policy_fn, rec: dict, episodes, method: str = DEFAULT_METHOD, size: int = DEFAULT_WINDOW,
                     reference: np.ndarray | None = None,
                     layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> dict[int, list[WindowExplanation]]:
    """Every window of each episode in ``episodes``: ``{k: [window W = 0 .. L - size]}``.

    One batched attribution call for all windows, then :func:`explain_window` per window (steady
    windows get their held classes, explained when the method measures contributions against a
    reference); ``layout`` is the recording's depth grid (the env's).
    """
    contributions = get_method(method).uses_reference
    spans, stacks = [], []
    for k in episodes:
        length = int(rec["length"][k])
        n = max(length - size + 1, 0)
        obs = rec["obs"][:length, k]
        spans.append((k, n))
        if n:
            idx = np.arange(n)[:, None] + np.arange(size)[None, :]
            stacks.append(obs[idx])
    windows = np.concatenate(stacks) if stacks else np.zeros((0, size, layout.num_features), np.float32)
    attributions = window_attributions(method, policy_fn, windows, reference)
    out, at = {}, 0
    for k, n in spans:
        length = int(rec["length"][k])
        obs, act = rec["obs"][:length, k], rec["action"][:length, k]
        out[k] = [explain_window(lambda _window, g=attributions[at + w]: g, obs, act, w, size, layout=layout,
                                 contributions=contributions) for w in range(n)]
        at += n
    return out


def current_window(length: int, step: int, size: int = DEFAULT_WINDOW) -> int:
    """First step of the window the report shows at ``step`` of a flight of ``length`` steps (-1: none)."""
    if length < size:
        return -1
    return min(step, length - size)


def outcome_name(rec: dict, k: int) -> str:
    names = [str(n) for n in rec["outcome_names"]] if "outcome_names" in rec else None
    code = int(rec["outcome"][k])
    return names[code] if names else str(code)


def table_row(rec: dict) -> dict:
    """Table I's row of the recording: counts per outcome and the success rate."""
    names = [outcome_name(rec, k) for k in range(len(rec["outcome"]))]
    counts = {o: names.count(o) for o in TABLE_OUTCOMES}
    return {"counts": counts, "episodes": len(names), "success_rate": counts["success"] / max(len(names), 1)}


def git_commit(root: Path | None = None) -> str:
    """``HEAD``'s short hash of the code making the report (``+dirty`` with local changes), or ``unknown``."""
    root = root or Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# ----------------------------------------------------------------------------- the scene


@dataclasses.dataclass
class Obstacle:
    """One obstacle geom of the MJCF, world frame."""

    name: str
    kind: str  # box | capsule | sphere
    pos: np.ndarray  # (3,)
    mat: np.ndarray  # (3, 3) columns = local axes
    size: np.ndarray  # (3,) MJCF size
    radius: float  # bounding sphere
    extent: np.ndarray  # (3,) world AABB half-extents
    rgba: np.ndarray  # (4,)


def obstacles(model) -> list[Obstacle]:
    """The scene's obstacles as the depth camera sees them (:func:`xuav_jax.sim.depth.obstacle_arrays`)."""
    from xuav_jax._quiet import mujoco
    from xuav_jax.sim import depth

    out = []
    for kind, a in depth.obstacle_arrays(model).items():
        for i, gid in enumerate(a["geom_id"]):
            mat_id = int(model.geom_matid[gid])
            rgba = model.mat_rgba[mat_id] if mat_id >= 0 else model.geom_rgba[gid]
            out.append(Obstacle(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(gid)) or f"geom_{gid}", kind,
                                a["pos"][i], a["mat"][i], a["size"][i], float(a["radius"][i]), a["extent"][i],
                                np.asarray(rgba, np.float64)))
    return out


def footprints(obs: list[Obstacle], altitude: float) -> list[dict]:
    """Top-view shapes, by :func:`xuav_jax.flight.topview.draw_obstacles`'s rules: dark if the obstacle
    reaches the flight level (a hazard), light if below; canopies cut at the flight level."""
    out = []
    for o in obs:
        top, bottom = o.pos[2] + o.extent[2], o.pos[2] - o.extent[2]
        hazard = bool(bottom <= altitude + 1.0 <= top + 2.0)
        colour = "#5a3d2b" if hazard else "#c8c0b0"
        if o.kind == "box":
            corners = np.array([[sx, sy, 0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) * o.size
            pts = corners @ o.mat.T + o.pos
            out.append({"poly": np.round(pts[:, :2], 2).tolist(), "fill": colour, "hazard": hazard})
        elif o.kind == "capsule":
            out.append({"circle": [round(float(o.pos[0]), 2), round(float(o.pos[1]), 2)],
                        "r": round(max(float(o.size[0]), 0.6), 2), "fill": colour, "hazard": hazard})
        else:
            r = float(o.size[0])
            if hazard and abs(o.pos[2] - altitude) < r:
                r = float(np.sqrt(r * r - (o.pos[2] - altitude) ** 2))
            out.append({"circle": [round(float(o.pos[0]), 2), round(float(o.pos[1]), 2)], "r": round(r, 2),
                        "fill": "#2e7d32" if hazard else "#a5d6a7", "hazard": hazard})
    return out


# ----------------------------------------------------------------------------- the payload


class _Blob:
    """Typed arrays packed one after another (8-byte aligned), described for the page's decoder."""

    def __init__(self):
        self.parts, self.index, self.size = [], {}, 0

    def add(self, name: str, array: np.ndarray) -> None:
        array = np.ascontiguousarray(array)
        dtype = {np.dtype(np.float32): "f4", np.dtype(np.float64): "f8", np.dtype(np.int32): "i4",
                 np.dtype(np.int8): "i1", np.dtype(np.uint8): "u1", np.dtype(np.uint16): "u2",
                 np.dtype(np.uint32): "u4"}[array.dtype]
        raw = array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
        self.index[name] = {"offset": self.size, "dtype": dtype, "shape": list(array.shape)}
        pad = (-len(raw)) % 8
        self.parts.append(raw + b"\0" * pad)
        self.size += len(raw) + pad

    def encoded(self) -> str:
        """zlib-deflated, base64: the page inflates it with the browser's ``DecompressionStream``."""
        return base64.b64encode(zlib.compress(b"".join(self.parts), 6)).decode("ascii")


def payload(rec: dict, explained: dict[int, list[WindowExplanation]], model, meta: dict,
            size: int = DEFAULT_WINDOW, camera=None) -> tuple[dict, str]:
    """The page's manifest (JSON) and data blob (base64 of deflated typed arrays).

    Per step of every episode: position and yaw (``L + 1`` poses), the F features and both
    actions; per window: its attributions (2, F), classes, chosen features and text lines
    (indices into a table of distinct lines).  ``meta`` (scene, provenance, open episode)
    goes into the manifest as it is.  ``camera`` is the env's
    (:class:`xuav_jax.sim.depth.CameraConfig`, default ``CameraConfig()``): its depth grid names
    the features and splits the page's re-rendered depth image.
    """
    from xuav_jax.explain.visual import VisualConfig
    from xuav_jax.scenes.layout import FLIGHT_ALTITUDE, WORKSPACE_HALF
    from xuav_jax.sim.depth import EXACT_CONSTANTS, CameraConfig

    n_eps = rec["obs"].shape[1]
    lengths = [int(rec["length"][k]) for k in range(n_eps)]
    xy, yaw, obs, act = [], [], [], []
    grads, cls, chosen, line_idx = [], [], [], []
    lines: dict[str, int] = {}
    episodes = []
    step_at = pose_at = win_at = 0
    for k in range(n_eps):
        length = lengths[k]
        xy.append(rec["xy"][:length + 1, k])
        yaw.append(rec["yaw"][:length + 1, k])
        obs.append(rec["obs"][:length, k])
        act.append(rec["action"][:length, k])
        wins = explained.get(k, [])
        for e in wins:
            grads.append(e.gradients)
            cls.append([PAGE_VELOCITY_CLASSES.index(e.classes["Velocity"]), PAGE_YAW_CLASSES.index(e.classes["Yaw Rate"])])
            row = np.full((features.NUM_ACTIONS, 3), -1, np.int8)
            for a, name in enumerate(features.ACTION_NAMES):
                row[a, :len(e.chosen[name])] = e.chosen[name]
            chosen.append(row)
            line_idx.append([lines.setdefault(t, len(lines)) for t in e.lines])
        episodes.append({"k": k, "length": length, "outcome": outcome_name(rec, k),
                         "goal": [round(float(v), 3) for v in rec["goal"][k]],
                         "step": step_at, "pose": pose_at, "window": win_at, "windows": len(wins)})
        step_at += length
        pose_at += length + 1
        win_at += len(wins)
    blob = _Blob()
    blob.add("xy", np.concatenate(xy).astype(np.float32))
    blob.add("yaw", np.concatenate(yaw).astype(np.float32))
    blob.add("obs", np.concatenate(obs).astype(np.float32))
    blob.add("action", np.concatenate(act).astype(np.float32))
    cam, vis = camera or CameraConfig(), VisualConfig()
    layout = cam.layout
    nf = layout.num_features
    blob.add("grad", np.asarray(grads, np.float32).reshape(-1, features.NUM_ACTIONS, nf))
    blob.add("cls", np.asarray(cls, np.uint8).reshape(-1, features.NUM_ACTIONS))
    blob.add("chosen", np.asarray(chosen, np.int8).reshape(-1, features.NUM_ACTIONS, 3))
    blob.add("line", np.asarray(line_idx, np.uint32).reshape(-1, features.NUM_ACTIONS))
    obs_list = obstacles(model)
    kinds = {"box": 0, "capsule": 1, "sphere": 2}
    blob.add("geom_kind", np.array([kinds[o.kind] for o in obs_list], np.uint8))
    blob.add("geom_pos", np.array([o.pos for o in obs_list], np.float64).reshape(-1, 3))
    blob.add("geom_mat", np.array([o.mat for o in obs_list], np.float64).reshape(-1, 3, 3))
    blob.add("geom_size", np.array([o.size for o in obs_list], np.float64).reshape(-1, 3))
    blob.add("geom_radius", np.array([o.radius for o in obs_list], np.float64))
    import matplotlib

    turbo = (matplotlib.colormaps["turbo_r"](np.linspace(0, 1, 256))[:, :3] * 255).round().astype(int)
    manifest = {
        **meta,
        "episodes": episodes,
        "window_size": size,
        "table": table_row(rec),
        "feature_names": list(layout.names),
        "action_names": list(features.ACTION_NAMES),
        "velocity_classes": list(PAGE_VELOCITY_CLASSES),
        "yaw_classes": list(PAGE_YAW_CLASSES),
        "lines": list(lines),
        "outcome_colours": OUTCOME_COLOURS,
        "constants": {"v_max": features.V_MAX, "omega_max": features.OMEGA_MAX, "depth_range": layout.depth_range,
                      "goal_distance": features.GOAL_DISTANCE, "altitude": FLIGHT_ALTITUDE,
                      "workspace_half": WORKSPACE_HALF, "grid_rows": layout.rows,
                      "grid_cols": layout.cols, "obstacle_min_value": obstacle_min_value(layout)},
        "camera": {"fov_h_deg": cam.fov_h_deg, "fov_v_deg": cam.fov_v_deg, "rows": cam.rows * vis.upscale,
                   "cols": cam.cols * vis.upscale, "forward_offset": cam.forward_offset,
                   "horizontal_reach": cam.horizontal_reach},
        "exact": dict(EXACT_CONSTANTS),
        "visual": {"upscale": vis.upscale, "abs_tol": vis.abs_tol, "rel_tol": vis.rel_tol, "match_tol": vis.match_tol},
        "turbo_r": turbo.reshape(-1).tolist(),
        "footprints": footprints(obs_list, FLIGHT_ALTITUDE),
        "geom_names": [o.name for o in obs_list],
        "arrays": blob.index,
        "blob_bytes": blob.size,
    }
    return manifest, blob.encoded()
