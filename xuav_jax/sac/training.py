"""The SAC training loop as pure jitted functions (Brax ``sac/train.py`` / PureJaxRL shape),
data-parallel over the devices of a 1-D mesh.

``make_trainer(env, config, mesh=None)`` returns:

* ``init(key) -> TrainingState``: networks, optimiser states, alpha, normaliser, counters, RNG.
* ``reset(ts) -> (ts, env_state, buffer)``: ``num_envs`` fresh episodes and an empty replay.
* ``train_call(ts, env_state, buffer) -> (ts, env_state, buffer, summary)``: jitted;
  ``iterations_per_call`` training iterations under ``lax.scan`` (each: step this device's
  envs with the stochastic policy, store the transitions, then ``updates_per_iteration``
  gradient updates), no host round trip inside, and a summary of scalars (episodes
  finished, successes, mean losses, ``finite``).

Data parallelism (``mesh`` of ``D`` devices, default: one device).  The envs and the replay
buffer are split over the devices (``num_envs / D`` envs and ``replay_capacity / D`` rows on
each); the ``TrainingState`` is replicated.  Each update draws ONE global batch of
``batch_size`` row indices from the shared key, exactly as one device would, and device ``d``
trains on rows ``[d B / D, (d + 1) B / D)`` of it: every device gathers the sampled rows it
holds and a ``psum_scatter`` hands each device its slice.  Gradients, losses and the
observation statistics are averaged with ``lax.pmean``, so the parameters stay identical on
every device and the run matches the one-device run to float32 round-off (same batches,
same noise: every random draw is made globally and cut per device).  ``D = 1`` is the same
per-device code, jitted without ``shard_map`` and with every collective the identity, so it
compiles to exactly the one-device program (see ``xuav_jax.parallel.DataParallel``).

Replay rows: the logical (one-device) row ``r`` holds env ``r % num_envs`` of ring slot
``r // num_envs``; outside ``shard_map`` ``buffer.size`` and ``insert_index`` count logical
rows.  With several devices ``replay_capacity`` must be a multiple of ``num_envs`` so that a
slot never straddles the ring's end.

Many seeds in one program (``num_seeds`` S > 1, PureJaxRL's ``vmap(train)``): every
``TrainingState`` leaf, env state and replay row gets a leading seed axis and the same
iteration is ``jax.vmap``ped over it, so S independent runs share each kernel launch (on one
device; the seeds never interact).  ``init`` then takes S keys.

``TrainingState`` with the env states and the replay buffer is everything a resumed run needs
(the host loop checkpoints all three, so a resume continues bit for bit).  Arrays are created strongly typed and placed on the mesh
so the jitted call compiles exactly once.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jax.sharding import Mesh, NamedSharding

from xuav_jax.parallel import AXIS, REPLICATED, SPLIT, DataParallel, DeviceError, device_mesh
from xuav_jax.sac.config import SACConfig, TrainConfig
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
from xuav_jax.sac.replay import ReplayBuffer, Transition, replay_add, replay_init, replay_rows, replay_sample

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
    average_actor_params: Any = None  # Polyak average of the actor (sac.policy_average > 0), else None


class Trainer(NamedTuple):
    init: Callable  # key (or (S, 2) keys with a seed axis) -> TrainingState
    reset: Callable  # ts -> (ts, env_state, buffer)
    train_call: Callable  # (ts, env_state, buffer) -> (ts, env_state, buffer, summary), jitted
    policy_params: Callable  # ts of one seed (no seed axis) -> params for policy_apply
    mesh: Mesh
    num_seeds: int = 1
    seed_axis: bool = False  # every state leaf carries a leading seed axis (always when num_seeds > 1)
    training_flops: Callable | None = None  # (ts, env_state, buffer) -> XLA's FLOPs of one call (one seed, one device)


def tree_all_finite(tree) -> jax.Array:
    """``()`` bool: every floating leaf of ``tree`` is finite."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.ones((), bool)


def planned_updates(config: TrainConfig, sac: SACConfig) -> int:
    """The gradient updates the step budget makes: every iteration once the replay holds
    ``max(batch_size, min(learning_starts, replay_capacity))`` rows."""
    iterations = -(-config.total_env_steps // (config.num_envs * config.iterations_per_call)) * config.iterations_per_call
    first = -(-max(sac.batch_size, min(config.learning_starts, config.replay_capacity)) // config.num_envs)
    return max(0, iterations - first + 1) * config.updates_per_iteration


def _adam(lr: float, max_grad_norm: float, decay_to: float = 1.0, updates: int = 0) -> optax.GradientTransformation:
    """Adam at ``lr``, or along a cosine from ``lr`` to ``decay_to * lr`` over ``updates`` updates."""
    if decay_to < 1.0 and updates > 0:
        lr = optax.cosine_decay_schedule(lr, updates, alpha=decay_to)
    if max_grad_norm > 0:
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(lr))
    return optax.adam(lr)


# shard_map specs: the state replicated, env states and replay rows split on their leading axis
_BUFFER_SPEC = ReplayBuffer(data=SPLIT, insert_index=REPLICATED, size=REPLICATED)


def check_split(train: TrainConfig, sac: SACConfig, devices: int) -> None:
    """``DeviceError`` (one line) unless the envs and batches split evenly over ``devices`` devices."""
    for name, total in (("num_envs", train.num_envs), ("batch_size", sac.batch_size)):
        if total % devices:
            raise DeviceError(f"{name} {total} does not split evenly over {devices} devices; choose a multiple of {devices}")
    if devices > 1 and train.replay_capacity % train.num_envs:
        raise DeviceError(f"replay_capacity {train.replay_capacity} must be a multiple of num_envs {train.num_envs} "
                          f"to train on {devices} devices")


class _Program:
    """The per-device training program of :func:`make_trainer`: its settings, networks, losses
    and optimisers, and the functions the trainer jits (``init_local``, ``reset_local``,
    ``train_call_local``) with their parts (``collect``, ``sgd_step``, ``iteration``), each
    written for one device's share (``num_envs / D`` envs, ``replay_capacity / D`` rows)."""

    def __init__(self, env, config: TrainConfig, sac: SACConfig, mesh: Mesh | None, num_seeds: int, seed_axis: bool):
        from xuav_jax.sim.wrappers import auto_reset

        self.env = auto_reset(env)
        self.mesh = device_mesh(1) if mesh is None else mesh
        self.n_dev = self.mesh.size
        check_split(config, sac, self.n_dev)
        if num_seeds < 1 or (num_seeds > 1 and self.n_dev > 1):
            raise DeviceError(f"num_seeds {num_seeds}: several seeds run on one device (got a mesh of {self.n_dev})")
        self.config, self.sac, self.num_seeds, self.seed_axis = config, sac, num_seeds, seed_axis
        self.obs_size, self.action_size = int(self.env.observation_size), int(self.env.action_size)
        self.num_envs, self.batch_size = config.num_envs, sac.batch_size
        self.local_envs, self.local_capacity = self.num_envs // self.n_dev, config.replay_capacity // self.n_dev
        self.dp = DataParallel(self.mesh)
        self.networks = make_networks(self.action_size, sac)
        self.losses = make_losses(
            self.networks,
            gamma=sac.gamma,
            reward_scale=sac.reward_scale,
            target_entropy=sac.target_entropy_per_dim * self.action_size,
        )
        total_updates = planned_updates(config, sac)
        self.actor_opt = _adam(sac.actor_lr, sac.max_grad_norm, sac.lr_decay_to, total_updates)
        self.critic_opt = _adam(sac.critic_lr, sac.max_grad_norm, sac.lr_decay_to, total_updates)
        self.alpha_opt = optax.adam(sac.alpha_lr)
        # Updates start once the replay holds this many transitions (again after a resume).
        self.min_replay = max(self.batch_size, min(config.learning_starts, config.replay_capacity))

    def per_device_grad(self, fn, has_aux=False):
        """``value_and_grad`` of this device's loss (its share of the batch); loss and gradient
        averaged over the devices (equal shares: the mean of the means is the global-batch
        mean), the auxiliary output left per device."""
        vg = jax.value_and_grad(fn, has_aux=has_aux)
        dp = self.dp

        def wrapped(*args):
            value, grads = vg(*args)
            value = (dp.pmean(value[0]), value[1]) if has_aux else dp.pmean(value)
            return value, dp.pmean(grads)

        return wrapped

    def local_view(self, buffer: ReplayBuffer) -> ReplayBuffer:
        """Counters of this device's rows (``size`` and ``insert_index`` count logical rows)."""
        n_dev = self.n_dev
        return buffer if n_dev == 1 else buffer.replace(insert_index=buffer.insert_index // n_dev, size=buffer.size // n_dev)

    def logical_view(self, buffer: ReplayBuffer) -> ReplayBuffer:
        n_dev = self.n_dev
        return buffer if n_dev == 1 else buffer.replace(insert_index=buffer.insert_index * n_dev, size=buffer.size * n_dev)

    def sample_batch(self, buffer: ReplayBuffer, key: jax.Array) -> Transition:
        """This device's ``batch_size / D`` rows of one global uniform batch (with replacement).

        The global row indices are ``replay_sample``'s (the same key gives the same batch on
        any device count); logical row ``r`` lives on device ``(r % num_envs) // local_envs``.
        """
        dp, n_dev, num_envs, local_envs = self.dp, self.n_dev, self.num_envs, self.local_envs
        if n_dev == 1:
            return replay_sample(buffer, key, self.batch_size)
        rows = replay_rows(key, buffer.size * n_dev, self.batch_size)  # logical rows stored, the same on every device
        slot, env_index = rows // num_envs, rows % num_envs
        held = env_index // local_envs == dp.index()
        local_rows = jnp.where(held, slot * local_envs + env_index % local_envs, 0)

        def pick(store):
            mask = held.reshape((-1,) + (1,) * (store.ndim - 1))
            return jnp.where(mask, store[local_rows], jnp.zeros((), store.dtype))

        # every sampled row is held by exactly one device: the sum over devices is that row
        return jax.tree.map(lambda x: dp.psum_scatter(pick(x)), buffer.data)

    def init_local(self, key: jax.Array) -> TrainingState:
        k_actor, k_critic, rng = jax.random.split(key, 3)
        obs = jnp.zeros((1, self.obs_size), jnp.float32)
        action = jnp.zeros((1, self.action_size), jnp.float32)
        actor_params = self.networks.actor.init(k_actor, obs)
        critic_params = self.networks.critic.init(k_critic, obs, action)
        log_alpha = jnp.asarray(math.log(self.sac.init_alpha), jnp.float32)
        counter = jnp.zeros((), jnp.int32)
        return TrainingState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            log_alpha=log_alpha,
            actor_opt_state=self.actor_opt.init(actor_params),
            critic_opt_state=self.critic_opt.init(critic_params),
            alpha_opt_state=self.alpha_opt.init(log_alpha),
            obs_stats=running_stats_init(self.obs_size),
            env_steps=counter,
            iteration=counter,
            updates=counter,
            rng=rng,
            average_actor_params=actor_params if self.sac.policy_average > 0 else None,
        )

    def reset_local(self, ts: TrainingState):
        rng, key = jax.random.split(ts.rng)
        env_state = jax.vmap(self.env.reset)(self.dp.own(jax.random.split(key, self.num_envs)))
        buffer = self.logical_view(replay_init(self.local_capacity, self.obs_size, self.action_size))
        return ts.replace(rng=rng), env_state, buffer

    def obs_norm(self, ts: TrainingState) -> dict:
        return normalizer_params(ts.obs_stats, self.sac.normalize_observations, self.sac.obs_std_min)

    def policy_params(self, ts: TrainingState) -> dict:
        """Params for ``policy_apply``: actor weights (the averaged ones with ``policy_average``)
        plus the normaliser it was trained with."""
        actor = ts.actor_params if ts.average_actor_params is None else ts.average_actor_params
        return {"actor": actor, **self.obs_norm(ts)}

    def global_normal(self, key: jax.Array, rows: int) -> jax.Array:
        """This device's rows of ``normal(key, (rows, action_size))``, the one-device draw."""
        return self.dp.own(jax.random.normal(key, (rows, self.action_size), jnp.float32))

    def sgd_step(self, ts: TrainingState, key: jax.Array, buffer: ReplayBuffer):
        """One critic, actor and temperature update on a fresh batch, then the Polyak target."""
        sac, losses, dp, batch_size = self.sac, self.losses, self.dp, self.batch_size
        k_sample, k_critic, k_actor = jax.random.split(key, 3)
        norm = self.obs_norm(ts)
        batch = self.sample_batch(buffer, k_sample)
        batch = batch.replace(
            obs=normalize(batch.obs, norm["obs_mean"], norm["obs_std"]),
            next_obs=normalize(batch.next_obs, norm["obs_mean"], norm["obs_std"]),
        )
        alpha = jnp.exp(ts.log_alpha)

        (critic_loss, q_mean), grads = self.per_device_grad(losses.critic_loss, has_aux=True)(
            ts.critic_params, ts.actor_params, ts.target_critic_params, alpha, batch, None,
            self.global_normal(k_critic, batch_size),
        )
        updates, critic_opt_state = self.critic_opt.update(grads, ts.critic_opt_state, ts.critic_params)
        critic_params = optax.apply_updates(ts.critic_params, updates)

        (actor_loss, log_prob), grads = self.per_device_grad(losses.actor_loss, has_aux=True)(
            ts.actor_params, critic_params, alpha, batch.obs, None, self.global_normal(k_actor, batch_size)
        )
        updates, actor_opt_state = self.actor_opt.update(grads, ts.actor_opt_state, ts.actor_params)
        actor_params = optax.apply_updates(ts.actor_params, updates)

        alpha_loss, grad = self.per_device_grad(losses.alpha_loss)(ts.log_alpha, log_prob)
        updates, alpha_opt_state = self.alpha_opt.update(grad, ts.alpha_opt_state, ts.log_alpha)
        log_alpha = optax.apply_updates(ts.log_alpha, updates)

        target_critic_params = optax.incremental_update(critic_params, ts.target_critic_params, sac.tau)
        if ts.average_actor_params is not None:
            ts = ts.replace(average_actor_params=optax.incremental_update(actor_params, ts.average_actor_params,
                                                                          sac.policy_average))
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
            "entropy": -dp.pmean(jnp.mean(log_prob)),
            "q_mean": dp.pmean(q_mean),
        }
        return ts, metrics

    def collect(self, ts: TrainingState, env_state, buffer: ReplayBuffer):
        """Step this device's envs once with the stochastic policy and store the transitions;
        ``buffer`` is this device's view.  Returns ``(ts, next_state, buffer, update_key)``."""
        num_envs, dp = self.num_envs, self.dp
        rng, k_act, k_random, k_update = jax.random.split(ts.rng, 4)
        obs = env_state.obs  # (num_envs / D, obs_size)
        if self.sac.normalize_observations:
            ts = ts.replace(obs_stats=running_stats_update(ts.obs_stats, obs, AXIS if self.n_dev > 1 else None))
        norm = self.obs_norm(ts)
        mean, log_std = self.networks.actor.apply(ts.actor_params, normalize(obs, norm["obs_mean"], norm["obs_std"]))
        policy_action, _ = sample_tanh_gaussian(mean, log_std, None, self.global_normal(k_act, num_envs))
        random_action = dp.own(jax.random.uniform(k_random, (num_envs, self.action_size), jnp.float32, -1.0, 1.0))
        action = jnp.where(ts.env_steps < self.config.learning_starts, random_action, policy_action)

        next_state = jax.vmap(self.env.step)(env_state, action)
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
        return ts.replace(rng=rng, env_steps=ts.env_steps + num_envs), next_state, buffer, k_update

    def iteration(self, carry, _unused=None):
        """Step this device's envs once, store the transitions, run the gradient updates."""
        ts, env_state, buffer = carry
        ts, next_state, buffer, k_update = self.collect(ts, env_state, self.local_view(buffer))
        done = next_state.done

        def updates(ts):
            ts, m = jax.lax.scan(
                lambda t, k: self.sgd_step(t, k, buffer), ts, jax.random.split(k_update, self.config.updates_per_iteration)
            )
            finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(m[k])) for k in UPDATE_METRICS]))
            return ts, {**{k: jnp.mean(v) for k, v in m.items()}, "updated": jnp.ones((), jnp.float32), "finite": finite}

        def no_updates(ts):
            zero = jnp.zeros((), jnp.float32)
            return ts, {**{k: zero for k in UPDATE_METRICS}, "updated": zero, "finite": jnp.ones((), bool)}

        ts, metrics = jax.lax.cond(buffer.size * self.n_dev >= self.min_replay, updates, no_updates, ts)
        ts = ts.replace(iteration=ts.iteration + 1)

        m = next_state.metrics
        episode = {"episodes": jnp.sum(done), "return_sum": jnp.sum(m["episode_return"] * done),
                   "length_sum": jnp.sum(m["episode_length"] * done)}
        episode.update({name: jnp.sum(m[name] * done) for name in EPISODE_METRICS})
        metrics.update(self.dp.psum(episode))
        return (ts, next_state, self.logical_view(buffer)), metrics

    def train_call_local(self, ts: TrainingState, env_state, buffer: ReplayBuffer):
        """``iterations_per_call`` iterations in one ``lax.scan``; returns a scalar summary."""
        (ts, env_state, buffer), m = jax.lax.scan(self.iteration, (ts, env_state, buffer), None,
                                                  self.config.iterations_per_call)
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

    def training_flops(self, ts: TrainingState, env_state, buffer: ReplayBuffer) -> dict:
        """XLA's cost analysis of one training call of one seed on one device, from its two parts.

        XLA counts a loop body once, whatever its trip count, so ``train_call`` alone under-counts
        by the iterations it scans; this counts its two bodies instead, ``collect`` (act, step
        every env, store) and one ``sgd_step`` (compiled), and multiplies:
        ``per_call = iterations_per_call * (collect + updates_per_iteration * update)``.
        Loops inside the env step (the physics solver's iterations) are still counted once: the
        env's share is a lower bound, the updates' is exact.  Arguments as ``train_call`` takes them.
        """
        if self.n_dev > 1:
            raise DeviceError("training_flops counts the one-device program; build the trainer on one device")
        if self.seed_axis or self.num_seeds > 1:
            ts, env_state, buffer = seed_state((ts, env_state, buffer), 0)

        def flops(fn, *args, compiled: bool) -> float:
            lowered = jax.jit(fn).lower(*args)
            analysis = (lowered.compile() if compiled else lowered).cost_analysis()
            analysis = analysis[0] if isinstance(analysis, (list, tuple)) else analysis
            return float(analysis["flops"])

        # the update as compiled (exact); the env step from its HLO before optimisation (its
        # compilation would cost as much as the count is worth: a few per cent of the total)
        collect_flops = flops(self.collect, ts, env_state, buffer, compiled=False)
        update_flops = flops(lambda t, b, k: self.sgd_step(t, k, b)[0], ts, buffer, ts.rng, compiled=True)
        per_iteration = collect_flops + self.config.updates_per_iteration * update_flops
        return {"collect_flops": collect_flops, "update_flops": update_flops,
                "per_call_flops": self.config.iterations_per_call * per_iteration}


def _compiled(program: _Program) -> tuple[Callable, Callable, Callable]:
    """``init``, ``reset`` and ``train_call`` of ``program``, jitted: one seed over the mesh
    (with ``seed_axis`` the same per-device program, the seed axis of size 1 added and removed
    inside the jit), or ``num_seeds`` vmapped on one device."""
    specs = (REPLICATED, SPLIT, _BUFFER_SPEC)
    dp = program.dp
    if program.num_seeds > 1:
        return (jax.jit(jax.vmap(program.init_local)), jax.jit(jax.vmap(program.reset_local)),
                jax.jit(jax.vmap(program.train_call_local), donate_argnums=(0, 1, 2)))
    # one compilation instead of eager op dispatches
    init = jax.jit(program.init_local, out_shardings=NamedSharding(program.mesh, REPLICATED))
    reset = dp.jit(program.reset_local, REPLICATED, specs)
    train_call = dp.jit(program.train_call_local, specs, (*specs, REPLICATED), donate_argnums=(0, 1, 2))
    if not program.seed_axis:
        return init, reset, train_call
    init_one, reset_one, call_one = init, reset, train_call
    return (jax.jit(lambda keys: add_seed_axis(init_one(keys[0]))),
            jax.jit(lambda ts: add_seed_axis(reset_one(seed_state(ts, 0)))),
            jax.jit(lambda *carry: add_seed_axis(call_one(*seed_state(carry, 0))), donate_argnums=(0, 1, 2)))


def make_trainer(env, config: TrainConfig, sac: SACConfig, mesh: Mesh | None = None, num_seeds: int = 1,
                 seed_axis: bool = False) -> Trainer:
    """Build the pure training functions for ``env`` (single-env ``reset``/``step``, vmapped
    here; an env that does not reset itself is wrapped in :class:`xuav_jax.sim.wrappers.AutoReset`).

    ``mesh``: a 1-D mesh over axis :data:`xuav_jax.parallel.AXIS` (default: the first device)
    whose devices share the envs, the replay and each batch; ``DeviceError`` if they do not
    divide ``num_envs``, ``batch_size`` (and ``replay_capacity`` by ``num_envs``).
    ``num_seeds`` > 1: that many independent runs in one program (one device).  ``seed_axis``:
    one seed's functions take and return its state with the leading seed axis too (size 1),
    as the host loop (:mod:`xuav_jax.sac.loop`) holds every run; the compiled per-device
    program is the one-seed one, the axis added and removed around it.
    """
    program = _Program(env, config, sac, mesh, num_seeds, seed_axis)
    init, reset, train_call = _compiled(program)
    return Trainer(init=init, reset=reset, train_call=train_call, policy_params=program.policy_params, mesh=program.mesh,
                   num_seeds=num_seeds, seed_axis=seed_axis or num_seeds > 1, training_flops=program.training_flops)


def add_seed_axis(tree):
    """``tree`` with a leading seed axis of size 1 on every leaf."""
    return jax.tree.map(lambda x: x[None], tree)


def seed_state(ts, index: int):
    """Seed ``index``'s slice of a many-seed ``TrainingState`` (or any pytree with a leading seed axis)."""
    return jax.tree.map(lambda x: x[index], ts)
