"""Environment wrappers: the auto-reset training uses, and the stack Brax's trainers get.

:class:`AutoReset` (MuJoCo Playground's pattern, with a fresh episode instead of a replayed
first state) makes ``step`` start a new episode from the state's key when one ends, keeping
the transition's reward, ``done``, metrics and its ``truncation``/``outcome``, and putting the
true final observation in ``info['terminal_obs']`` (what a replay buffer stores as ``s'``).

:func:`wrap_for_brax_training` is the one stack for Brax's PPO and SAC (pass it as their
``wrap_env_fn``, as Playground passes its own): vmap, Brax's episode bookkeeping with the env's
time limit kept as a truncation (:class:`EpisodeWrapper`), and an auto-reset, fresh by default
(:class:`BraxFreshReset`) or Brax's replay of each env's first state.  It also makes the
pinned brax run on the pinned jax (:func:`brax_compat`), so a Brax user needs no patch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers import training as brax_training

TRANSITION_KEYS = ("truncation", "outcome")
"""info entries that describe the step that ended an episode, kept over the reset"""
ENV_TRUNCATION = "env_truncation"
"""info entry :func:`wrap_for_brax_training` keeps the env's own truncation flag in, below Brax's episode bookkeeping"""


class AutoReset(Wrapper):
    """``step`` resets an ended episode with ``env.reset(info['rng'])``; adds ``info['terminal_obs']``."""

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        return state.replace(info={**state.info, "terminal_obs": state.obs})

    def step(self, state: State, action: jax.Array) -> State:
        stepped = self.env.step(state, action)
        fresh = self.env.reset(state.info["rng"])
        kept = {k: stepped.info[k] for k in TRANSITION_KEYS if k in stepped.info}
        new_info = {**fresh.info, **kept, "terminal_obs": stepped.obs}
        old_info = {**stepped.info, "rng": jax.random.split(state.info["rng"])[0], "terminal_obs": stepped.obs}
        done = stepped.done > 0
        pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
        ps, obs, info = jax.tree_util.tree_map(pick, (fresh.pipeline_state, fresh.obs, new_info),
                                               (stepped.pipeline_state, stepped.obs, old_info))
        return stepped.replace(pipeline_state=ps, obs=obs, info=info)


def auto_reset(env: Env) -> Env:
    """``env`` wrapped in :class:`AutoReset` unless it already is."""
    return env if isinstance(env, AutoReset) else AutoReset(env)


def brax_compat() -> None:
    """Make the pinned brax (0.14.2) run on the pinned jax: brax's trainers call
    ``jax.device_put_replicated``, which jax 0.10 no longer has (:func:`wrap_for_brax_training` calls this)."""
    if not hasattr(jax, "device_put_replicated"):  # its pmap only needs a leading device axis
        jax.device_put_replicated = lambda x, devices: jax.tree_util.tree_map(
            lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)


class _TagTruncation(Wrapper):
    """Copies the env's ``info['truncation']`` to ``info['env_truncation']``, which Brax's
    episode bookkeeping above does not overwrite."""

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        return state.replace(info={**state.info, ENV_TRUNCATION: state.info["truncation"]})

    def step(self, state: State, action: jax.Array) -> State:
        state = self.env.step(state, action)
        return state.replace(info={**state.info, ENV_TRUNCATION: state.info["truncation"]})


class EpisodeWrapper(brax_training.EpisodeWrapper):
    """Brax's ``EpisodeWrapper`` (step count, episode metrics, its own ``episode_length`` limit),
    except that an episode the env itself ends by its time limit stays a truncation
    (``info['truncation'] = 1``): Brax's sets it to ``1 - done``, 0 whenever the env said done,
    so its PPO and SAC would never bootstrap at the env's time-out."""

    def step(self, state: State, action: jax.Array) -> State:
        state = super().step(state, action)
        truncation = jnp.maximum(state.info["truncation"], state.info[ENV_TRUNCATION].astype(state.info["truncation"].dtype))
        return state.replace(info={**state.info, "truncation": truncation})


class BraxFreshReset(Wrapper):
    """Brax's ``AutoResetWrapper`` with a fresh episode: where a (batched) state is done, the
    next episode is ``raw.reset(info['rng'])`` of each env (a new goal and start, as
    :class:`AutoReset`), the env's own info with it; the info Brax's wrappers keep (``steps``,
    ``truncation``, episode metrics) flows on as under Brax's, which zeroes ``steps``."""

    def __init__(self, env: Env, raw: Env):
        super().__init__(env)
        self._reset = jax.vmap(raw.reset)

    def step(self, state: State, action: jax.Array) -> State:
        if "steps" in state.info:  # a new dict, as everywhere in the stack (Brax's own updates it in place)
            steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
            state = state.replace(info={**state.info, "steps": steps})
        state = self.env.step(state.replace(done=jnp.zeros_like(state.done)), action)
        fresh = self._reset(state.info["rng"])
        done = state.done > 0

        def pick(a, b):
            return jnp.where(done.reshape(done.shape + (1,) * (b.ndim - done.ndim)), a, b)

        own = [k for k in fresh.info if k not in TRANSITION_KEYS]
        ps, obs, info = jax.tree_util.tree_map(pick, (fresh.pipeline_state, fresh.obs, {k: fresh.info[k] for k in own}),
                                               (state.pipeline_state, state.obs, {k: state.info[k] for k in own}))
        return state.replace(pipeline_state=ps, obs=obs, info={**state.info, **info})


def wrap_for_brax_training(env: Env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None,
                           fresh_resets: bool = True) -> Env:
    """The stack Brax's trainers train on: ``ppo.train(environment=env, ..., wrap_env_fn=wrap_for_brax_training)``
    (or ``sac.train``), as Playground's ``wrap_for_brax_training``.

    Vmap, then :class:`EpisodeWrapper` (``episode_length``, the trainer's; the env's own
    ``max_steps`` ends episodes too, as truncations), then an auto-reset: :class:`BraxFreshReset`
    (``fresh_resets``, the default: every episode a new draw, as our trainer flies) or Brax's
    ``AutoResetWrapper`` (each env replays its first episode).  ``randomization_fn`` is not
    supported (the env has no system to randomise); ``ValueError`` if given.  Calls
    :func:`brax_compat`, which the pinned brax's trainers need.
    """
    if randomization_fn is not None:
        raise ValueError("wrap_for_brax_training: randomization_fn is not supported (the env has no Brax system to randomise)")
    brax_compat()
    stack = EpisodeWrapper(brax_training.VmapWrapper(_TagTruncation(env)), episode_length, action_repeat)
    return BraxFreshReset(stack, env) if fresh_resets else brax_training.AutoResetWrapper(stack)
