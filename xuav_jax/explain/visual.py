"""Visual explanation (paper IV-B): the obstacle behind a depth feature, flood-filled.

The depth image of the window's first step is re-rendered from the recorded pose with the
env's camera, ``upscale`` times finer than its ray image (``grid_rows * rows_per_cell * upscale``
x ``grid_cols * cols_per_cell * upscale`` pixels, 45 x 180 for the default 5 x 5 grid).  With the exact camera (the
default) every pixel is a small cell of the same view, given its exact closest planar depth by
the same function as the features (:func:`xuav_jax.sim.depth.exact_depth_image`), so each grid
cell's minimum over its pixels *is* its feature (up to float32 rounding).  With the ray camera
(``CameraConfig.method = 'rays'``) the pixels are rays and ``upscale`` must be odd, so that
every low-resolution ray is also a ray of the high-resolution image (pixel ``(i, j)`` is
``(u*i + u//2, u*j + u//2)``).  For each chosen depth feature that marks an obstacle, the
pixel of its cell whose depth equals the feature's depth is the seed; neighbouring pixels
join while the depth stays continuous (:func:`flood_fill`); the structure is coloured by
depth with a colormap.  A chosen depth feature read as vacant (nothing within range in its
cell) is drawn too: its cell's vacant pixels in :data:`VACANT_COLOUR` inside a frame, labelled
``Vacant``, so that "nothing ahead" is visibly the reason (:func:`vacant_cells`).
"""

from __future__ import annotations

import collections
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.explain.text import is_obstacle
from xuav_jax.files import save_figure, save_image
from xuav_jax.sim import depth, features


VACANT_COLOUR = (0.0, 0.78, 0.33)
"""RGB of the vacant pixels of a chosen vacant cell (green, apart from the sky blue of other vacant pixels)"""


@dataclasses.dataclass(frozen=True)
class VisualConfig:
    """Settings of the visual explanation."""

    upscale: int = 3
    """factor by which the rendered image is finer than the env camera's ray image (odd for the ray camera)"""
    abs_tol: float = 0.6
    """metres: neighbouring pixels of one structure differ by at most this ..."""
    rel_tol: float = 0.05
    """... plus this fraction of the depth"""
    match_tol: float = 1e-3
    """metres: a seed pixel's depth must equal the feature's depth within this"""


def flood_fill(image: np.ndarray, seed: tuple[int, int], abs_tol: float, rel_tol: float) -> np.ndarray:
    """Mask of the pixels connected to ``seed`` (4-neighbours) through continuous depth.

    ``image`` (H, W) is planar depth with ``inf`` for vacant pixels; a neighbour joins when
    it is finite and ``|d_neighbour - d_pixel| <= abs_tol + rel_tol * d_pixel``.
    """
    h, w = image.shape
    mask = np.zeros((h, w), bool)
    if not np.isfinite(image[seed]):
        return mask
    mask[seed] = True
    queue = collections.deque([seed])
    while queue:
        i, j = queue.popleft()
        d = image[i, j]
        tol = abs_tol + rel_tol * d
        for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
            if 0 <= a < h and 0 <= b < w and not mask[a, b]:
                nd = image[a, b]
                if np.isfinite(nd) and abs(nd - d) <= tol:
                    mask[a, b] = True
                    queue.append((a, b))
    return mask


def seed_pixel(image: np.ndarray, cell: tuple[int, int], feature_value: float, cfg: VisualConfig,
               layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> tuple[int, int] | None:
    """The pixel of grid ``cell`` (1-based row, col of ``layout``'s grid) whose depth equals the feature's depth."""
    target = float(layout.feature_to_depth(feature_value))
    if not np.isfinite(target):
        return None
    h, w = image.shape
    rh, cw = h // layout.rows, w // layout.cols
    r0, c0 = (cell[0] - 1) * rh, (cell[1] - 1) * cw
    block = image[r0:r0 + rh, c0:c0 + cw]
    err = np.abs(np.where(np.isfinite(block), block, np.inf) - target)
    i, j = np.unravel_index(np.argmin(err), err.shape)
    if err[i, j] > cfg.match_tol:
        return None
    return int(r0 + i), int(c0 + j)


class Renderer:
    """Re-renders planar depth images from recorded poses with an env's camera, finer.

    The exact camera renders each pixel as a cell of its own (the same culling and the same
    function as the env's features), so the minimum over a grid cell's pixels equals the
    cell's feature depth; the ray camera renders ``upscale`` times as many rays.
    """

    def __init__(self, env, cfg: VisualConfig = VisualConfig()):
        base = env.config.camera
        if int(cfg.upscale) != cfg.upscale or cfg.upscale < 1 or (base.method == "rays" and cfg.upscale % 2 == 0):
            raise ValueError("upscale must be a positive integer (odd for the ray camera)"
                             f", got {cfg.upscale}")
        self.cfg = cfg
        self.camera = dataclasses.replace(base, cols_per_cell=base.cols_per_cell * cfg.upscale,
                                          rows_per_cell=base.rows_per_cell * cfg.upscale)
        cam = self.camera
        if base.method == "rays":
            tables = env.tables.replace(dirs=jnp.asarray(depth.ray_directions(cam), jnp.float32))

            def render(xy, yaw):
                dist, _ = depth.cast(tables, xy, yaw, cam)
                return depth.planar_depth(tables, dist, cam)
        else:
            tables = env.tables

            def render(xy, yaw):  # the env's camera (its culling), at pixel granularity
                return depth.exact_depth_image(tables, xy, yaw, base, cam.rows, cam.cols)[0]

        self._render = jax.jit(render)

    def __call__(self, xy, yaw) -> np.ndarray:
        """Planar depth image (rows * upscale, cols * upscale), metres, inf where vacant."""
        return np.asarray(self._render(jnp.asarray(xy, jnp.float32), jnp.float32(yaw)))


def segments(image: np.ndarray, chosen: list[int], values: np.ndarray, cfg: VisualConfig,
             layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> dict[int, np.ndarray]:
    """Flood-filled masks for the chosen depth features that mark obstacles (:func:`text.is_obstacle`);
    ``values`` (F,) of ``layout``, the grid whose cells split ``image``."""
    if np.shape(values)[-1:] != (layout.num_features,):
        raise ValueError(f"{np.shape(values)[-1]} feature values do not fit the {layout} grid's {layout.num_features}")
    out = {}
    for i in chosen:
        if not layout.is_depth(i) or not is_obstacle(values[i], layout):
            continue
        seed = seed_pixel(image, layout.depth_cell(i), float(values[i]), cfg, layout)
        if seed is not None:
            out[i] = flood_fill(image, seed, cfg.abs_tol, cfg.rel_tol)
    return out


def vacant_cells(chosen: list[int], values: np.ndarray, layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> list[int]:
    """The chosen depth features (indices of ``layout``) read as vacant (:func:`text.is_obstacle` false)."""
    return [i for i in chosen if layout.is_depth(i) and not is_obstacle(values[i], layout)]


def _cell_box(index: int, shape: tuple[int, int], layout: features.FeatureLayout) -> tuple[int, int, int, int]:
    """Pixel rows ``r0:r1`` and columns ``c0:c1`` of depth feature ``index``'s cell in an image of ``shape``."""
    h, w = shape
    r, c = layout.depth_cell(index)
    return (r - 1) * h // layout.rows, r * h // layout.rows, (c - 1) * w // layout.cols, c * w // layout.cols


def plot_visual(image: np.ndarray, masks: dict[int, np.ndarray], path, title: str, lines: list[str] | None = None,
                depth_range: float | None = None, fov_deg: tuple[float, float] = (110.0, 70.0),
                layout: features.FeatureLayout = features.DEFAULT_LAYOUT, vacant: list[int] = ()) -> None:
    """The depth image with ``layout``'s grid and the flood-filled obstacles coloured by depth.

    Vacant pixels (nothing within range) are sky blue, other depths grey (darker = nearer),
    highlighted obstacles in a colormap by depth; the cells of the chosen vacant features
    ``vacant`` (:func:`vacant_cells`) have their vacant pixels in :data:`VACANT_COLOUR`, framed and
    labelled; pixels are drawn at the camera's angular aspect (``fov_deg`` over the image
    shape), so the picture has the 110 x 70 deg field.
    """
    import matplotlib
    import matplotlib.patches

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth_range = layout.depth_range if depth_range is None else depth_range
    h, w = image.shape
    aspect = (fov_deg[1] / h) / (fov_deg[0] / w)
    fig, ax = plt.subplots(figsize=(10, 10 * fov_deg[1] / fov_deg[0] + 1.6))
    gray = matplotlib.colormaps["gray"].copy()
    gray.set_bad("#9ecae1")
    ax.imshow(np.where(np.isfinite(image), image, np.nan), cmap=gray, vmin=0, vmax=depth_range * 1.3,
              interpolation="nearest", aspect=aspect)
    union = np.zeros_like(image, bool)
    for m in masks.values():
        union |= m
    if union.any():
        im = ax.imshow(np.where(union, image, np.nan), cmap="turbo_r", vmin=0, vmax=depth_range,
                       interpolation="nearest", aspect=aspect)
        fig.colorbar(im, ax=ax, fraction=0.03, pad=0.02, label="depth of highlighted obstacle (m)")
    for i in vacant:
        r0, r1, c0, c1 = _cell_box(i, image.shape, layout)
        cell = np.full(image.shape, np.nan)
        cell[r0:r1, c0:c1] = np.where(np.isfinite(image[r0:r1, c0:c1]), np.nan, 1.0)
        ax.imshow(cell, cmap=matplotlib.colors.ListedColormap([VACANT_COLOUR]), vmin=0, vmax=1,
                  interpolation="nearest", aspect=aspect)
        ax.add_patch(matplotlib.patches.Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0, r1 - r0, fill=False,
                                                  edgecolor=VACANT_COLOUR, lw=2.5))
        r, c = layout.depth_cell(i)
        ax.text((c0 + c1) / 2 - 0.5, (r0 + r1) / 2 - 0.5, f"Vacant\nGrid ({r},{c})", color="k", ha="center",
                va="center", fontsize=10, weight="bold", bbox=dict(facecolor="w", alpha=0.6, lw=0))
    for k in range(1, layout.cols):
        ax.axvline(k * w / layout.cols - 0.5, color="k", lw=0.8, ls="--")
    for k in range(1, layout.rows):
        ax.axhline(k * h / layout.rows - 0.5, color="k", lw=0.8, ls="--")
    for i in masks:
        r, c = layout.depth_cell(i)
        ax.text((c - 0.5) * w / layout.cols, (r - 0.5) * h / layout.rows, f"Grid ({r},{c})", color="k", ha="center", va="center",
                fontsize=10, weight="bold", bbox=dict(facecolor="w", alpha=0.6, lw=0))
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=10)
    if lines:
        fig.text(0.02, 0.02, "\n".join(lines), fontsize=9, family="monospace", va="bottom")
    fig.tight_layout(rect=(0, 0.08 if lines else 0, 1, 1))
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot_gradients(grads: np.ndarray, chosen: dict[str, list[int]], classes: dict[str, str], path, title: str,
                   quantity: str = "d {action} / d feature", layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> None:
    """Fig. 5a: window-mean attributions (2, F) of each action over ``layout``'s F named features.

    ``quantity`` labels the y axis (``{action}`` becomes the action's name).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    x = np.arange(layout.num_features)
    for ax, row, name in zip(axes, grads, features.ACTION_NAMES):
        picked = set(chosen.get(name, []))
        colours = ["#d32f2f" if i in picked else ("#1565c0" if v >= 0 else "#90a4ae") for i, v in enumerate(row)]
        ax.bar(x, row, color=colours)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel(quantity.format(action=name))
        ax.set_title(f"{name} action: {classes.get(name, '-')} (chosen in red)", fontsize=10)
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels(layout.names, rotation=70, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def visual_rgb(image: np.ndarray, masks: dict[int, np.ndarray], depth_range: float | None = None,
               layout: features.FeatureLayout = features.DEFAULT_LAYOUT, vacant: list[int] = ()) -> np.ndarray:
    """The visual explanation as an RGB array (H, W, 3) uint8, without a figure (fast path).

    Same encoding as :func:`plot_visual`: vacant sky blue, depth in grey (darker = nearer),
    highlighted obstacles coloured by depth (turbo), the chosen vacant cells' vacant pixels in
    :data:`VACANT_COLOUR`, ``layout``'s grid in black.
    """
    import matplotlib

    depth_range = layout.depth_range if depth_range is None else depth_range
    h, w = image.shape
    finite = np.isfinite(image)
    g = np.clip(np.where(finite, image, 0.0) / (depth_range * 1.3), 0.0, 1.0)
    rgb = np.repeat(g[..., None], 3, axis=2)
    rgb[~finite] = (0.62, 0.79, 0.88)
    union = np.zeros_like(finite)
    for m in masks.values():
        union |= m
    if union.any():
        colours = matplotlib.colormaps["turbo_r"](np.clip(image[union] / depth_range, 0.0, 1.0))[:, :3]
        rgb[union] = colours
    for i in vacant:
        r0, r1, c0, c1 = _cell_box(i, image.shape, layout)
        block = rgb[r0:r1, c0:c1]
        block[~finite[r0:r1, c0:c1]] = VACANT_COLOUR
    for k in range(1, layout.cols):
        rgb[:, k * w // layout.cols] = 0.0
    for k in range(1, layout.rows):
        rgb[k * h // layout.rows, :] = 0.0
    return (rgb * 255).astype(np.uint8)


def save_png(rgb: np.ndarray, path, scale: int = 4) -> None:
    """Write an RGB array as PNG, each pixel ``scale`` x ``scale`` (nearest), with Pillow."""
    from PIL import Image

    save_image(Image.fromarray(rgb).resize((rgb.shape[1] * scale, rgb.shape[0] * scale), Image.NEAREST), path)
