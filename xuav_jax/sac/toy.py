"""A tiny jittable env with the navigation env's exact contract, for tests and smoke runs.

A point in ``[-bound, bound]^dims`` must reach a random target.  Observation
``[pos - target, vel / max_speed]`` ``(2 * dims,)``; action ``(dims,)`` in ``[-1, 1]`` is a
velocity command (``vel = action * max_speed``).  Episode ends on success (within
``tolerance``), out of bounds, or the time limit (truncation).

Contract (same as ``xuav_jax.sim.env``): single-env ``reset(rng)`` / ``step(state, action)``
returning ``brax.envs.base.State``, no reset inside ``step`` (training wraps it in
:class:`xuav_jax.sim.wrappers.AutoReset`); ``done`` is 1.0 on the step an episode ended;
``info['truncation']`` 1.0 when it ended only by the time limit; ``info['rng']`` the key of the
next episode; ``info['goal']`` the target; ``info['outcome']`` an index into
``xuav_jax.sim.env.OUTCOMES``; ``metrics`` has 'success', 'crash', 'out_of_bounds', 'time_limit',
'episode_return', 'episode_length'.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State

import xuav_jax._quiet  # noqa: F401  (brax imports MuJoCo, which prints warp warnings)

METRIC_NAMES = ("success", "crash", "out_of_bounds", "time_limit", "episode_return", "episode_length")


class PointToTarget:
    """Move a ``dims``-D point onto a target; see the module docstring."""

    def __init__(
        self,
        dims: int = 1,
        max_steps: int = 50,
        max_speed: float = 0.2,
        tolerance: float = 0.1,
        bound: float = 2.0,
        success_reward: float = 5.0,
        out_of_bounds_reward: float = -5.0,
        step_penalty: float = 0.5,
    ):
        self.dims = dims
        self.max_steps = max_steps
        self.max_speed = max_speed
        self.tolerance = tolerance
        self.bound = bound
        self.success_reward = success_reward
        self.out_of_bounds_reward = out_of_bounds_reward
        self.step_penalty = step_penalty

    @property
    def observation_size(self) -> int:
        return 2 * self.dims

    @property
    def action_size(self) -> int:
        return self.dims

    def _obs(self, pos, vel, target):
        return jnp.concatenate([pos - target, vel / self.max_speed])

    def _new_episode(self, rng):
        k_pos, k_target = jax.random.split(rng)
        pos = jax.random.uniform(k_pos, (self.dims,), jnp.float32, -1.0, 1.0)
        target = jax.random.uniform(k_target, (self.dims,), jnp.float32, -1.0, 1.0)
        return pos, jnp.zeros((self.dims,), jnp.float32), target

    def reset(self, rng: jax.Array) -> State:
        rng, k_episode = jax.random.split(rng)
        pos, vel, target = self._new_episode(k_episode)
        obs = self._obs(pos, vel, target)
        zero = jnp.zeros((), jnp.float32)
        info = {"rng": rng, "pos": pos, "vel": vel, "goal": target, "step": jnp.zeros((), jnp.int32),
                "return": zero, "truncation": zero, "outcome": jnp.zeros((), jnp.int32)}
        return State(None, obs, zero, zero, {name: zero for name in METRIC_NAMES}, info)

    def step(self, state: State, action: jax.Array) -> State:
        info = state.info
        vel = jnp.clip(action, -1.0, 1.0) * self.max_speed
        pos = info["pos"] + vel
        target = info["goal"]
        dist_before = jnp.linalg.norm(info["pos"] - target)
        dist = jnp.linalg.norm(pos - target)
        step = info["step"] + 1

        success = dist < self.tolerance
        out_of_bounds = jnp.any(jnp.abs(pos) > self.bound) & ~success
        time_limit = (step >= self.max_steps) & ~success & ~out_of_bounds
        done = success | out_of_bounds | time_limit

        # progress towards the target in units of one full-speed step, a per-step cost (without
        # it SAC's entropy bonus makes dawdling pay), and terminal bonuses
        reward = (dist_before - dist) / self.max_speed - self.step_penalty
        reward = reward + jnp.where(success, self.success_reward, 0.0) + jnp.where(out_of_bounds, self.out_of_bounds_reward, 0.0)
        episode_return = info["return"] + reward
        f32 = lambda x: x.astype(jnp.float32)  # noqa: E731
        metrics = {
            "success": f32(success),
            "crash": jnp.zeros((), jnp.float32),
            "out_of_bounds": f32(out_of_bounds),
            "time_limit": f32(time_limit),
            "episode_return": jnp.where(done, episode_return, 0.0),
            "episode_length": jnp.where(done, f32(step), 0.0),
        }
        outcome = jnp.select([success, out_of_bounds, time_limit], [1, 3, 4], 0).astype(jnp.int32)  # xuav_jax.sim.env.OUTCOMES
        info = dict(info, pos=pos, vel=vel, step=step, outcome=outcome, truncation=f32(time_limit), **{"return": episode_return})
        return state.replace(obs=self._obs(pos, vel, target), reward=f32(reward), done=f32(done), metrics=metrics, info=info)
