"""The paper's reward, eqs. (1)-(5) (section III-B), every constant in :class:`RewardConfig`.

    R(S_t) = goal_reward if goal reached, crash_penalty if crashed,
             out_penalty if outside the workspace, R_C otherwise           (1)
    R_C    = a1 R_dist - a2 R_pos - a3 R_obs - a4 R_act - a5 R_yaw          (2)
    R_dist = (delta * d(S_{t-1}) - d(S_t)) / d(S_0)                         (3)
    R_pos  = max(0, min(1, (d(S_t) - d(S_0)) / beta))                       (4)
    R_obs  = 1 - max(0, min(1, (d_obs - d_crash) / iota)),  only if d_obs < 10 m, else 0   (5)
    R_act  = |omega_cmd| / omega_max
    R_yaw  = |yaw error in degrees| / 90

The paper gives the terminal values, d_crash, the 10 m obstacle range, omega_max and the
90 deg yaw normaliser, but not alpha_1..alpha_5, delta, beta or iota ("determined through
comprehensive simulations").  Their scale against the terminal values sets what a crash
costs next to the progress it buys: alpha_1 = 40 pays +0.27 per control step of full-speed
progress (eq. (3) at 8 m/s), so the paper's -20 for a crash costs as much as 75 such steps;
the shaping weights alpha_2..alpha_5 are in proportion (how they were chosen:
``docs/results.md``).
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Constants of eqs. (1)-(5)."""

    goal_reward: float = 10.0
    """eq. (1): reward when the goal is reached"""
    crash_penalty: float = -20.0
    """eq. (1): reward on a crash (closer than d_crash to an obstacle)"""
    out_penalty: float = -10.0
    """eq. (1): reward on leaving the workspace"""
    alpha1: float = 40.0
    """eq. (2): weight of the distance reward R_dist"""
    alpha2: float = 0.2
    """eq. (2): weight of the position punishment R_pos"""
    alpha3: float = 0.2
    """eq. (2): weight of the obstacle punishment R_obs"""
    alpha4: float = 0.02
    """eq. (2): weight of the action punishment R_act"""
    alpha5: float = 0.04
    """eq. (2): weight of the yaw-error punishment R_yaw"""
    delta: float = 1.0
    """eq. (3): discount on the previous distance"""
    beta: float = 20.0
    """eq. (4): metres beyond the start distance at which R_pos saturates"""
    iota: float = 9.0
    """eq. (5): metres over which R_obs falls from 1 (at d_crash) to 0"""
    d_crash: float = 1.0
    """eq. (5): crash distance, metres (the paper's 1 m)"""
    obstacle_range: float = 10.0
    """eq. (5): R_obs is computed only within this distance of an obstacle, metres"""
    omega_max: float = math.radians(80.0)
    """R_act: maximum yaw rate, rad/s (80 deg/s)"""
    yaw_norm_deg: float = 90.0
    """R_yaw: yaw error normaliser, degrees (90, doubling the penalty of 180)"""

    def check(self):
        return [
            (self.d_crash > 0.0, "d_crash must be > 0"),
            (self.obstacle_range > self.d_crash, "obstacle_range must be > d_crash"),
            (self.beta > 0.0 and self.iota > 0.0, "beta and iota must be > 0"),
            (self.omega_max > 0.0 and self.yaw_norm_deg > 0.0, "omega_max and yaw_norm_deg must be > 0"),
        ]


def r_dist(d_prev, d_now, d_start, cfg: RewardConfig):
    """Eq. (3): progress towards the goal, normalised by the start distance."""
    return (cfg.delta * d_prev - d_now) / d_start


def r_pos(d_now, d_start, cfg: RewardConfig):
    """Eq. (4): punishment for being farther from the goal than at the start."""
    return jnp.clip((d_now - d_start) / cfg.beta, 0.0, 1.0)


def r_obs(d_obs, cfg: RewardConfig):
    """Eq. (5): obstacle punishment, 0 beyond ``obstacle_range`` metres."""
    value = 1.0 - jnp.clip((d_obs - cfg.d_crash) / cfg.iota, 0.0, 1.0)
    return jnp.where(d_obs < cfg.obstacle_range, value, 0.0)


def r_act(yaw_rate_cmd, cfg: RewardConfig):
    """Action punishment |omega_cmd| / omega_max (``yaw_rate_cmd`` in rad/s)."""
    return jnp.abs(yaw_rate_cmd) / cfg.omega_max


def r_yaw(yaw_error, cfg: RewardConfig):
    """Yaw-error punishment |error in degrees| / 90 (``yaw_error`` in radians, in [-pi, pi])."""
    return jnp.abs(jnp.degrees(yaw_error)) / cfg.yaw_norm_deg


def continuous_reward(d_prev, d_now, d_start, d_obs, yaw_rate_cmd, yaw_error, cfg: RewardConfig):
    """Eq. (2): R_C, the weighted sum of the five components."""
    return (
        cfg.alpha1 * r_dist(d_prev, d_now, d_start, cfg)
        - cfg.alpha2 * r_pos(d_now, d_start, cfg)
        - cfg.alpha3 * r_obs(d_obs, cfg)
        - cfg.alpha4 * r_act(yaw_rate_cmd, cfg)
        - cfg.alpha5 * r_yaw(yaw_error, cfg)
    )


def reward(goal, crash, out, r_c, cfg: RewardConfig):
    """Eq. (1): the terminal values override R_C (crash first, then out of bounds, then goal)."""
    r = jnp.where(goal, cfg.goal_reward, r_c)
    r = jnp.where(out, cfg.out_penalty, r)
    return jnp.where(crash, cfg.crash_penalty, r)
