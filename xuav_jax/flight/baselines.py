"""Scripted controllers: the fly-straight-at-the-goal baseline that shows how much avoidance
a learned policy adds."""

from __future__ import annotations

import jax.numpy as jnp

from xuav_jax.sim import features

ALIGN_TOLERANCE = 0.01  # |relative yaw| / pi below which the baseline flies (1.8 deg)
YAW_GAIN = 4.0  # yaw-rate action per unit of normalised relative yaw
SETTLED_YAW_RATE = 0.05  # |yaw rate| / omega_max below which the turn has settled (4 deg/s)


def straight_policy(obs: jnp.ndarray) -> jnp.ndarray:
    """Turn in place to face the goal, wait for the turn to settle, then fly straight at full speed.

    Ignores the depth features entirely, so it flies any grid: ``obs`` (..., F) -> action (..., 2) in
    [-1, 1], reading the state features from the end of the observation.
    """
    rel = obs[..., features.RELATIVE_YAW]  # theta / pi, positive = goal to the right
    yaw_action = jnp.clip(YAW_GAIN * rel, -1.0, 1.0)
    aligned = (jnp.abs(rel) < ALIGN_TOLERANCE) & (jnp.abs(obs[..., features.YAW_RATE]) < SETTLED_YAW_RATE)
    aligned |= obs[..., features.VELOCITY] > 0.05  # once flying, keep flying
    vel_action = jnp.where(aligned, 1.0, -1.0)  # -1 = hover (0 m/s), 1 = 8 m/s
    return jnp.stack([vel_action, yaw_action], axis=-1)
