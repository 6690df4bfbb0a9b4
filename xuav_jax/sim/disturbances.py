"""What the paper leaves for future work: wind on the UAV and noise in the depth camera.

**Wind** (:class:`WindConfig`).  Each episode draws a mean wind (``mean_speed``, plus or minus
``speed_spread``, uniformly; towards ``direction_deg``, or a random direction if None) and adds gusts:
per horizontal axis an Ornstein-Uhlenbeck process with standard deviation
``gust_intensity`` and correlation time ``gust_time_constant``, stepped once per control step

    g' = g - g dt / tau + sigma sqrt(2 dt / tau) eps,   eps ~ N(0, 1)

(a first-order Dryden-like model: exponentially correlated gusts of stationary variance
sigma^2).  The wind acts as a horizontal force through quadratic drag on the airspeed,

    F = 1/2 rho C_d A |w - v| (w - v)

(``air_density`` rho, ``drag_area`` C_d A), applied to the UAV's slide joints beside its
motors, which do not know about it: the velocity controller only sees the drift it causes.

**Depth noise** (:class:`DepthNoiseConfig`).  The camera's image (``camera.rows_per_cell x
camera.cols_per_cell`` pixels per grid cell, by whichever method the camera uses:
:meth:`xuav_jax.sim.depth.Camera.image`; the exact camera's pixels are each the closest depth in
the pixel); each pixel gets range noise growing with the square of its depth (ZED 2-like: sigma = k d^2,
k = 0.0033 / m gives 3 cm at 3 m, 0.75 m at 15 m), drops out (reads no depth) with
probability ``dropout``, and reads vacant beyond ``max_range``; the grid cell takes the
closest pixel left.  With every setting 0 the env runs the noiseless program unchanged.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

ZED_RANGE_NOISE = 0.0033
"""1/m: sigma = k d^2 of the ZED 2's depth error (about 1% at 3 m, 5% at 15 m)"""
ZED_DROPOUT = 0.02
"""share of ZED 2-like pixels that report no depth"""
MAX_WIND_SPEED = 30.0
"""m/s: the most wind an episode may draw (``mean_speed + speed_spread``) and the largest gust
intensity: a storm (Beaufort 11), twice the 15 m/s a Matrice 300 is rated for"""


@dataclasses.dataclass(frozen=True)
class WindConfig:
    """Horizontal wind: a mean per episode plus Ornstein-Uhlenbeck gusts, as drag on the UAV."""

    mean_speed: float = 0.0
    """m/s, mean wind speed of an episode (0 and no gusts = calm air)"""
    speed_spread: float = 0.0
    """m/s, an episode's mean speed is drawn uniformly from mean_speed +- this (clipped at 0): randomised training"""
    direction_deg: float | None = None
    """direction the wind blows towards, degrees counter-clockwise from +x; None = a random direction per episode"""
    gust_intensity: float = 0.0
    """m/s, standard deviation of the gusts on each horizontal axis"""
    gust_time_constant: float = 2.0
    """s, correlation time of the gusts"""
    drag_area: float = 0.3
    """m^2, drag coefficient times frontal area of the UAV (DJI Matrice 300 class)"""
    air_density: float = 1.225
    """kg/m^3"""

    @property
    def enabled(self) -> bool:
        return self.mean_speed + self.speed_spread > 0.0 or self.gust_intensity > 0.0

    def check(self):
        return [
            (self.mean_speed >= 0.0, "mean_speed must be >= 0 (m/s)"),
            (self.speed_spread >= 0.0, "speed_spread must be >= 0 (m/s)"),
            (self.mean_speed + self.speed_spread <= MAX_WIND_SPEED,
             f"mean_speed + speed_spread must be <= {MAX_WIND_SPEED:g} m/s (a storm; the UAV flies at 8)"),
            (0.0 <= self.gust_intensity <= MAX_WIND_SPEED, f"gust_intensity must be in [0, {MAX_WIND_SPEED:g}] (m/s)"),
            (self.direction_deg is None or abs(self.direction_deg) <= 360.0, "direction_deg must be in [-360, 360] or None"),
            (self.gust_time_constant > 0.0, "gust_time_constant must be > 0 (s)"),
            (self.drag_area > 0.0 and self.air_density > 0.0, "drag_area and air_density must be > 0"),
        ]


@dataclasses.dataclass(frozen=True)
class DepthNoiseConfig:
    """Depth-camera noise on pixels before the grid: range noise, dropout, a range clamp."""

    range_noise: float = 0.0
    """1/m: each pixel's depth error has standard deviation range_noise * d^2 (ZED 2-like: 0.0033)"""
    dropout: float = 0.0
    """probability that a pixel reports no depth (ZED 2-like: 0.02)"""
    max_range: float = math.inf
    """metres: pixels deeper than this (after noise) read vacant (inf: only the camera's 20 m range)"""

    @property
    def enabled(self) -> bool:
        return self.range_noise > 0.0 or self.dropout > 0.0 or math.isfinite(self.max_range)

    def check(self):
        return [
            (0.0 <= self.range_noise <= 0.05, "range_noise must be in [0, 0.05] 1/m (ZED 2-like: 0.0033)"),
            (0.0 <= self.dropout < 1.0, "dropout must be in [0, 1)"),
            (self.max_range > 0.0, "max_range must be > 0 (metres)"),
        ]


def wind_reset(key: jax.Array, cfg: WindConfig, scale: jax.Array | None = None) -> dict:
    """An episode's wind state: ``mean`` (2,) m/s, ``gust`` (2,) m/s (drawn from the stationary law)
    and ``scale`` (1 = this wind, 0 = calm air for the whole episode: ``EnvConfig.calm_share``)."""
    scale = jnp.ones((), jnp.float32) if scale is None else jnp.asarray(scale, jnp.float32)
    k_speed, k_dir, k_gust = jax.random.split(key, 3)
    speed = scale * jnp.maximum(cfg.mean_speed + cfg.speed_spread * jax.random.uniform(k_speed, (), jnp.float32, -1.0, 1.0), 0.0)
    if cfg.direction_deg is None:
        angle = jax.random.uniform(k_dir, (), jnp.float32, -jnp.pi, jnp.pi)
    else:
        angle = jnp.asarray(math.radians(cfg.direction_deg), jnp.float32)
    mean = speed * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
    gust = scale * (cfg.gust_intensity * jax.random.normal(k_gust, (2,), jnp.float32))
    return {"mean": mean.astype(jnp.float32), "gust": gust, "scale": scale}


def wind_step(key: jax.Array, state: dict, cfg: WindConfig, dt: float) -> dict:
    """One control step of the gust process (the mean and the scale stay)."""
    a = dt / cfg.gust_time_constant
    draw = cfg.gust_intensity * math.sqrt(2.0 * a) * jax.random.normal(key, (2,), jnp.float32)
    gust = state["gust"] * (1.0 - a) + state["scale"] * draw
    return {"mean": state["mean"], "gust": gust.astype(jnp.float32), "scale": state["scale"]}


def wind_velocity(state: dict) -> jax.Array:
    """The wind (2,) m/s now: mean plus gust."""
    return state["mean"] + state["gust"]


def drag_force(wind: jax.Array, velocity: jax.Array, cfg: WindConfig) -> jax.Array:
    """Quadratic drag (2,) newtons on the UAV moving at ``velocity`` (2,) in ``wind`` (2,)."""
    rel = wind - velocity
    return (0.5 * cfg.air_density * cfg.drag_area * jnp.linalg.norm(rel) * rel).astype(jnp.float32)


def noisy_image(key: jax.Array, image: jax.Array, cfg: DepthNoiseConfig, depth_range: float,
                strength: jax.Array | None = None) -> jax.Array:
    """``image`` (H, W) of exact pixel depths (inf = nothing within range) with range noise,
    dropout and the range clamp: inf where a pixel reads no depth.  ``strength`` 0 (a calm,
    noiseless episode of ``EnvConfig.calm_share``) leaves the image as it is; None or 1 applies ``cfg``."""
    k_noise, k_drop = jax.random.split(key)
    finite = jnp.isfinite(image)
    d = jnp.where(finite, image, 0.0)
    k = cfg.range_noise if strength is None else strength * cfg.range_noise
    d = d + k * d * d * jax.random.normal(k_noise, image.shape, jnp.float32)
    limit = min(cfg.max_range, depth_range)
    if strength is not None:
        limit = jnp.where(strength > 0, limit, depth_range)
    keep = finite & (d > 0.0) & (d <= limit)
    if cfg.dropout > 0.0:
        p = cfg.dropout if strength is None else strength * cfg.dropout
        keep &= jax.random.uniform(k_drop, image.shape) >= p
    return jnp.where(keep, d, jnp.inf)
