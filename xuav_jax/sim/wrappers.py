"""Environment wrappers: the auto-reset training uses, and the shim Brax's own trainers need.

:class:`AutoReset` (MuJoCo Playground's pattern, with a fresh episode instead of a replayed
first state) makes ``step`` start a new episode from the state's key when one ends, keeping
the transition's reward, ``done``, metrics and its ``truncation``/``outcome``, and putting the
true final observation in ``info['terminal_obs']`` (what a replay buffer stores as ``s'``).
Brax's trainers wrap an env in their own ``EpisodeWrapper``/``AutoResetWrapper`` instead;
:func:`brax_compat` is the one shim the pinned brax needs on the pinned jax.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

TRANSITION_KEYS = ("truncation", "outcome")
"""info entries that describe the step that ended an episode, kept over the reset"""


REPLAY_KEYS = ("episode_start",)
"""info entries only a wrapper that replays the first state needs (:meth:`xuav_jax.sim.env.NavEnv.replayed_start`):
:class:`AutoReset` drops them, so its states are as they were before those entries existed"""


def _fresh(state: State) -> State:
    return state.replace(info={k: v for k, v in state.info.items() if k not in REPLAY_KEYS})


class AutoReset(Wrapper):
    """``step`` resets an ended episode with ``env.reset(info['rng'])``; adds ``info['terminal_obs']``."""

    def reset(self, rng: jax.Array) -> State:
        state = _fresh(self.env.reset(rng))
        return state.replace(info={**state.info, "terminal_obs": state.obs})

    def step(self, state: State, action: jax.Array) -> State:
        stepped = self.env.step(state, action)
        fresh = _fresh(self.env.reset(state.info["rng"]))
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
    ``jax.device_put_replicated``, which jax 0.10 no longer has."""
    if not hasattr(jax, "device_put_replicated"):  # its pmap only needs a leading device axis
        jax.device_put_replicated = lambda x, devices: jax.tree_util.tree_map(
            lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)
