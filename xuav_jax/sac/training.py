"""The SAC training loop as pure jitted functions (Brax ``sac/train.py`` / PureJaxRL shape).

``make_trainer(env, config)`` returns:

* ``init(key) -> TrainingState``: networks, optimiser states, alpha, normaliser, counters, RNG.
* ``reset(ts) -> (ts, env_state, buffer)``: ``num_envs`` fresh episodes and an empty replay.
* ``iteration((ts, env_state, buffer), _) -> (carry, metrics)``: ONE training iteration: step
  every env with the stochastic policy, store the transitions, then ``updates_per_iteration``
  gradient updates (each samples its own batch).  Pure; a ``lax.scan`` body.
* ``train_call(ts, env_state, buffer) -> (ts, env_state, buffer, summary)``: jitted;
  ``iterations_per_call`` iterations under ``lax.scan``, no host round trip inside, and a
  summary of scalars (episodes finished, successes, mean losses, ``finite``).

``TrainingState`` is everything a resumed run needs; env states and the replay buffer are not
in it (they are rebuilt on resume).  Arrays are created strongly typed so the jitted call
compiles exactly once.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from xuav_jax.sac.config import TrainConfig
from xuav_jax.sac.losses import make_losses
from xuav_jax.sac.networks import (
    RunningStats,
    make_networks,
    normalize,
    normalizer_params,
    running_stats_init,
    running_stats_update,
    sample_tanh_gaussian,
)
from xuav_jax.sac.replay import ReplayBuffer, Transition, replay_add, replay_init, replay_sample

EPISODE_METRICS = ("success", "crash", "out_of_bounds", "time_limit")
UPDATE_METRICS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q_mean")


@struct.dataclass
class TrainingState:
    """All training progress; this is what a checkpoint stores."""

    actor_params: Any
    critic_params: Any
    target_critic_params: Any
    log_alpha: jax.Array  # () float32
    actor_opt_state: Any
    critic_opt_state: Any
    alpha_opt_state: Any
    obs_stats: RunningStats
    env_steps: jax.Array  # () int32, environment steps taken (summed over envs)
    iteration: jax.Array  # () int32, training iterations done
    updates: jax.Array  # () int32, gradient updates done
    rng: jax.Array  # (2,) uint32 PRNG key


class Trainer(NamedTuple):
    init: Callable
    reset: Callable
    iteration: Callable
    train_call: Callable
    policy_params: Callable


def tree_all_finite(tree) -> jax.Array:
    """``()`` bool: every floating leaf of ``tree`` is finite."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.ones((), bool)


def _adam(lr: float, max_grad_norm: float) -> optax.GradientTransformation:
    if max_grad_norm > 0:
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(lr))
    return optax.adam(lr)


def make_trainer(env, config: TrainConfig) -> Trainer:
    """Build the pure training functions for ``env`` (single-env ``reset``/``step``, vmapped here)."""
    sac = config.sac
    obs_size, action_size = int(env.observation_size), int(env.action_size)
    num_envs = config.num_envs
    networks = make_networks(action_size, sac)
    losses = make_losses(
        networks,
        gamma=sac.gamma,
        reward_scale=sac.reward_scale,
        target_entropy=sac.target_entropy_per_dim * action_size,
    )
    actor_opt = _adam(sac.actor_lr, sac.max_grad_norm)
    critic_opt = _adam(sac.critic_lr, sac.max_grad_norm)
    alpha_opt = optax.adam(sac.alpha_lr)
    # Updates start once the replay holds this many transitions (again after a resume).
    min_replay = max(sac.batch_size, min(config.learning_starts, config.replay_capacity))

    @jax.jit  # one compilation instead of hundreds of eager op dispatches
    def init(key: jax.Array) -> TrainingState:
        k_actor, k_critic, rng = jax.random.split(key, 3)
        obs = jnp.zeros((1, obs_size), jnp.float32)
        action = jnp.zeros((1, action_size), jnp.float32)
        actor_params = networks.actor.init(k_actor, obs)
        critic_params = networks.critic.init(k_critic, obs, action)
        log_alpha = jnp.asarray(math.log(sac.init_alpha), jnp.float32)
        counter = jnp.zeros((), jnp.int32)
        return TrainingState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            log_alpha=log_alpha,
            actor_opt_state=actor_opt.init(actor_params),
            critic_opt_state=critic_opt.init(critic_params),
            alpha_opt_state=alpha_opt.init(log_alpha),
            obs_stats=running_stats_init(obs_size),
            env_steps=counter,
            iteration=counter,
            updates=counter,
            rng=rng,
        )

    @jax.jit
    def reset(ts: TrainingState):
        rng, key = jax.random.split(ts.rng)
        env_state = jax.vmap(env.reset)(jax.random.split(key, num_envs))
        return ts.replace(rng=rng), env_state, replay_init(config.replay_capacity, obs_size, action_size)

    def obs_norm(ts: TrainingState) -> dict:
        return normalizer_params(ts.obs_stats, sac.normalize_observations, sac.obs_std_min)

    def policy_params(ts: TrainingState) -> dict:
        """Params for ``policy_apply``: actor weights plus the normaliser it was trained with."""
        return {"actor": ts.actor_params, **obs_norm(ts)}

    def sgd_step(ts: TrainingState, key: jax.Array, buffer: ReplayBuffer):
        """One critic, actor and temperature update on a fresh batch, then the Polyak target."""
        k_sample, k_critic, k_actor = jax.random.split(key, 3)
        norm = obs_norm(ts)
        batch = replay_sample(buffer, k_sample, sac.batch_size)
        batch = batch.replace(
            obs=normalize(batch.obs, norm["obs_mean"], norm["obs_std"]),
            next_obs=normalize(batch.next_obs, norm["obs_mean"], norm["obs_std"]),
        )
        alpha = jnp.exp(ts.log_alpha)

        (critic_loss, q_mean), grads = jax.value_and_grad(losses.critic_loss, has_aux=True)(
            ts.critic_params, ts.actor_params, ts.target_critic_params, alpha, batch, k_critic
        )
        updates, critic_opt_state = critic_opt.update(grads, ts.critic_opt_state, ts.critic_params)
        critic_params = optax.apply_updates(ts.critic_params, updates)

        (actor_loss, log_prob), grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
            ts.actor_params, critic_params, alpha, batch.obs, k_actor
        )
        updates, actor_opt_state = actor_opt.update(grads, ts.actor_opt_state, ts.actor_params)
        actor_params = optax.apply_updates(ts.actor_params, updates)

        alpha_loss, grad = jax.value_and_grad(losses.alpha_loss)(ts.log_alpha, log_prob)
        updates, alpha_opt_state = alpha_opt.update(grad, ts.alpha_opt_state, ts.log_alpha)
        log_alpha = optax.apply_updates(ts.log_alpha, updates)

        target_critic_params = optax.incremental_update(critic_params, ts.target_critic_params, sac.tau)
        ts = ts.replace(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=target_critic_params,
            log_alpha=log_alpha,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            alpha_opt_state=alpha_opt_state,
            updates=ts.updates + 1,
        )
        metrics = {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "alpha_loss": alpha_loss,
            "alpha": alpha,
            "entropy": -jnp.mean(log_prob),
            "q_mean": q_mean,
        }
        return ts, metrics

    def iteration(carry, _unused=None):
        """Step all envs once, store the transitions, run the gradient updates."""
        ts, env_state, buffer = carry
        rng, k_act, k_random, k_update = jax.random.split(ts.rng, 4)
        obs = env_state.obs  # (num_envs, obs_size)
        if sac.normalize_observations:
            ts = ts.replace(obs_stats=running_stats_update(ts.obs_stats, obs))
        norm = obs_norm(ts)
        mean, log_std = networks.actor.apply(ts.actor_params, normalize(obs, norm["obs_mean"], norm["obs_std"]))
        policy_action, _ = sample_tanh_gaussian(mean, log_std, k_act)
        random_action = jax.random.uniform(k_random, policy_action.shape, jnp.float32, -1.0, 1.0)
        action = jnp.where(ts.env_steps < config.learning_starts, random_action, policy_action)

        next_state = jax.vmap(env.step)(env_state, action)
        done = next_state.done
        buffer = replay_add(
            buffer,
            Transition(
                obs=obs,
                action=action,
                reward=next_state.reward,
                # a time-limit truncation is not a termination: keep bootstrapping through it
                terminal=done * (1.0 - next_state.info["truncation"]),
                next_obs=next_state.info["terminal_obs"],
            ),
        )
        ts = ts.replace(rng=rng, env_steps=ts.env_steps + num_envs)

        def updates(ts):
            ts, m = jax.lax.scan(
                lambda t, k: sgd_step(t, k, buffer), ts, jax.random.split(k_update, config.updates_per_iteration)
            )
            finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(m[k])) for k in UPDATE_METRICS]))
            return ts, {**{k: jnp.mean(v) for k, v in m.items()}, "updated": jnp.ones((), jnp.float32), "finite": finite}

        def no_updates(ts):
            zero = jnp.zeros((), jnp.float32)
            return ts, {**{k: zero for k in UPDATE_METRICS}, "updated": zero, "finite": jnp.ones((), bool)}

        ts, metrics = jax.lax.cond(buffer.size >= min_replay, updates, no_updates, ts)
        ts = ts.replace(iteration=ts.iteration + 1)

        m = next_state.metrics
        metrics["episodes"] = jnp.sum(done)
        for name in EPISODE_METRICS:
            metrics[name] = jnp.sum(m[name] * done)
        metrics["return_sum"] = jnp.sum(m["episode_return"] * done)
        metrics["length_sum"] = jnp.sum(m["episode_length"] * done)
        return (ts, next_state, buffer), metrics

    @functools.partial(jax.jit, donate_argnums=(0, 1, 2))
    def train_call(ts: TrainingState, env_state, buffer: ReplayBuffer):
        """``iterations_per_call`` iterations in one ``lax.scan``; returns a scalar summary."""
        (ts, env_state, buffer), m = jax.lax.scan(iteration, (ts, env_state, buffer), None, config.iterations_per_call)
        updated = m["updated"]
        n_updated = jnp.sum(updated)
        summary = {k: jnp.sum(m[k]) for k in ("episodes", *EPISODE_METRICS, "return_sum", "length_sum")}
        summary.update({k: jnp.sum(m[k] * updated) / jnp.maximum(n_updated, 1.0) for k in UPDATE_METRICS})
        summary["alpha"] = jnp.exp(ts.log_alpha)
        summary["replay_size"] = buffer.size
        summary["finite"] = jnp.all(m["finite"]) & tree_all_finite(
            (ts.actor_params, ts.critic_params, ts.target_critic_params, ts.log_alpha)
        )
        return ts, env_state, buffer, summary

    return Trainer(init=init, reset=reset, iteration=iteration, train_call=train_call, policy_params=policy_params)


# --- evaluation ------------------------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def _eval_rollout(env, policy_fn, has_params: bool, num_episodes: int, max_steps: int):
    """Jitted rollout of ``num_episodes`` envs until each finished its first episode."""
    act = policy_fn if has_params else (lambda _params, obs: policy_fn(obs))

    @jax.jit
    def rollout(params, rng):
        state = jax.vmap(env.reset)(jax.random.split(rng, num_episodes))
        zeros = jnp.zeros((num_episodes,), jnp.float32)
        record = {name: zeros for name in (*EPISODE_METRICS, "episode_return", "episode_length")}
        finished = jnp.zeros((num_episodes,), bool)

        def cond(carry):
            _, finished, _, t = carry
            return ~jnp.all(finished) & (t < max_steps)

        def body(carry):
            state, finished, record, t = carry
            state = jax.vmap(env.step)(state, act(params, state.obs))
            first = (state.done > 0) & ~finished
            record = {k: jnp.where(first, state.metrics[k], v) for k, v in record.items()}
            return state, finished | first, record, t + 1

        _, finished, record, steps = jax.lax.while_loop(cond, body, (state, finished, record, jnp.zeros((), jnp.int32)))
        out = {k: jnp.mean(v) for k, v in record.items() if k in EPISODE_METRICS}
        n_done = jnp.maximum(jnp.sum(finished), 1)
        out["mean_return"] = jnp.sum(record["episode_return"]) / n_done
        out["mean_length"] = jnp.sum(record["episode_length"]) / n_done
        out["unfinished"] = jnp.mean(~finished)
        out["steps"] = steps
        return out

    return rollout


def evaluate_policy(env, policy_fn, params, num_episodes: int, rng: jax.Array, max_steps: int = 100_000) -> dict:
    """Success rate etc. of the deterministic policy over ``num_episodes`` fresh episodes.

    All episodes run in parallel (vmapped) in one jitted ``while_loop`` until every env has
    finished its first episode (or ``max_steps``; unfinished episodes count as failures).
    ``policy_fn(params, obs (N, obs_size)) -> actions (N, action_size)``, e.g. ``policy_apply``;
    pass ``params=None`` when ``policy_fn(obs)`` already holds its params (``load_policy``'s).
    Returns floats: ``success_rate``, ``crash``, ``out_of_bounds``, ``time_limit`` (fractions
    of episodes), ``mean_return``, ``mean_length``, ``unfinished``, ``num_episodes``, ``steps``.
    """
    key = (env, policy_fn, params is not None, int(num_episodes), int(max_steps))
    try:
        rollout = _eval_rollout(*key)
    except TypeError:  # an unhashable env or policy_fn: build (and compile) uncached
        rollout = _eval_rollout.__wrapped__(*key)
    out = jax.device_get(rollout(params, rng))
    result = {"success_rate": float(out.pop("success"))}
    result.update({k: float(v) for k, v in out.items()})
    result["num_episodes"] = int(num_episodes)
    result["steps"] = int(out["steps"])
    return result
