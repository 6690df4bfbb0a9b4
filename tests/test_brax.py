"""The env composes with other people's trainers: Brax's standard training wrappers (episode
limit, auto-reset, vmap) give real episodes.  Brax's own PPO and SAC train on the env (through
``brax_compat`` and those wrappers) in tests/test_brax_vs_ours.py, which runs both to a finite
evaluation return; the copies that trained them here a second time went (issue 24 item 6)."""

import jax
import numpy as np
import pytest

from xuav_jax.sim.wrappers import brax_compat

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # Brax's wrappers over the env, in-process


@pytest.fixture(scope="module")
def env():
    from xuav_jax.sim.env import EnvConfig, make_env

    brax_compat()
    return make_env(EnvConfig(heading_table=72, goal_table=360, max_steps=100))


def _episodes(done, reward, step_count, outcome):
    """Per env, the (length, return, outcome, step counts before its last step) of each episode that ended;
    arrays (T, N).  (At its last step, AutoReset's state is already the next episode's, Brax's is not.)"""
    out = []
    for i in range(done.shape[1]):
        eps, start = [], 0
        for t in np.flatnonzero(done[:, i] > 0):
            eps.append((t + 1 - start, float(reward[start:t + 1, i].sum()), int(outcome[t, i]),
                        step_count[start:t, i].tolist()))
            start = t + 1
        out.append(eps)
    return out


def test_brax_wrappers_give_fresh_episodes(env):
    """Brax's ``training.wrap`` (EpisodeWrapper + AutoResetWrapper, which restores only the physics
    and the observation) gives real episodes: each one after the first replays the env's first
    episode (Brax restores its first state), with its step count, return and outcome, and as many
    episodes end over N steps as the first one's length allows, as under our AutoReset."""
    import jax.numpy as jnp
    from brax.envs.wrappers import training

    from xuav_jax import tree
    from xuav_jax.sim.env import CRASH, TIME_LIMIT
    from xuav_jax.sim.wrappers import AutoReset

    n, steps, limit = 6, 100, 20
    short = env.with_config(tree.replace(env.config, {"max_steps": limit, "reward.d_crash": 9.0}))  # some crash
    keys = jax.random.split(jax.random.PRNGKey(0), n)

    def rollout(reset, step):
        def go(action):
            def f(s, _):
                s = step(s, action)
                return s, (s.done, s.reward, s.info["step_count"], s.info["outcome"])
            return jax.lax.scan(f, reset(keys), None, steps)[1]
        go = jax.jit(go)
        return lambda action: [np.asarray(x) for x in go(action)]

    brax_env = training.wrap(short, episode_length=1000)  # the env's own time limit ends episodes
    brax_cut = training.wrap(short, episode_length=12)  # Brax's time limit ends episodes
    ours = AutoReset(short)
    runs = {"brax": rollout(brax_env.reset, brax_env.step), "cut": rollout(brax_cut.reset, brax_cut.step),
            "ours": rollout(jax.vmap(ours.reset), jax.vmap(ours.step))}
    outcomes = set()
    for action in ([1.0, 0.0], [0.3, 0.6]):  # straight ahead, and a right turn
        a = jnp.tile(jnp.asarray(action, jnp.float32), (n, 1))
        brax_eps, cut_eps, our_eps = (_episodes(*runs[k](a)) for k in ("brax", "cut", "ours"))
        for i in range(n):
            first = our_eps[i][0]
            length = first[0]
            assert 1 < length <= limit
            assert len(brax_eps[i]) == steps // length, (action, i, [e[0] for e in brax_eps[i]])
            for ep in brax_eps[i]:  # each Brax episode is the first one again, counted from 0
                assert (ep[0], ep[2]) == (length, first[2]) and ep[3] == list(range(1, length)), (action, i, ep, first)
                np.testing.assert_allclose(ep[1], first[1], rtol=1e-5, atol=1e-5)
            for ep in our_eps[i]:  # ours: fresh episodes, also counted from 0
                assert 1 < ep[0] <= limit and ep[3] == list(range(1, ep[0])), (action, i, ep)
            cut = min(length, 12)  # Brax's limit: the first episode's first 12 steps, again and again
            assert [(ep[0], ep[3]) for ep in cut_eps[i]] == [(cut, list(range(1, cut)))] * (steps // cut), (action, i)
            if all(ep[2] == TIME_LIMIT for ep in our_eps[i]):
                assert len(brax_eps[i]) == len(our_eps[i]) == steps // limit
            outcomes.update(ep[2] for ep in brax_eps[i])
    assert {CRASH, TIME_LIMIT} <= outcomes, outcomes
