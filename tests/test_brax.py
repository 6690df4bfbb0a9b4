"""The env composes with other people's trainers: Brax's standard training wrappers (episode
limit, auto-reset, vmap) give real episodes, the env resetting its own bookkeeping on ``done``;
the named stack (``wrap_for_brax_training``) hands the env's time limit to Brax's trainers as a
truncation.  Brax's own PPO and SAC train on the env through that stack in
tests/test_brax_vs_ours.py, which runs both to a finite evaluation return."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax import tree
from xuav_jax.sim.wrappers import wrap_for_brax_training

pytestmark = [pytest.mark.slow, pytest.mark.end_to_end]  # Brax's wrappers over the env, in-process


@pytest.fixture(scope="module")
def env():
    from xuav_jax.sim.env import EnvConfig, make_env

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
    from brax.envs.wrappers import training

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


def _unroll(stack, n: int, steps: int, action):
    """Brax's own collection (``acting.generate_unroll``, what its PPO trains on) over ``stack``:
    the transitions' ``discount`` (1 - done), ``truncation`` and the goals, arrays (steps, n)."""
    from brax.training import acting

    def policy(obs, _key):
        return jnp.tile(jnp.asarray(action, jnp.float32), (obs.shape[0], 1)), {}

    @jax.jit
    def go(key):
        state = stack.reset(jax.random.split(key, n))
        _, data = acting.generate_unroll(stack, state, policy, key, steps, extra_fields=("truncation", "goal"))
        return data.discount, data.extras["state_extras"]["truncation"], data.extras["state_extras"]["goal"]

    return [np.asarray(x) for x in go(jax.random.PRNGKey(1))]


def test_the_envs_time_limit_reaches_brax_as_a_truncation(env):
    """Hovering (velocity command 0) ends every episode by the env's 20-step limit: through
    ``wrap_for_brax_training`` Brax's collection sees ``truncation = 1`` there (so PPO and SAC
    bootstrap), under Brax's default ``training.wrap`` it sees 0 (a time-out taken for a
    termination).  Brax's own, shorter limit stays a truncation; fresh resets draw new goals,
    Brax's replay the first."""
    from brax.envs.wrappers import training

    short = env.with_config(tree.replace(env.config, "max_steps", 20))
    hover, n, steps = [-1.0, 0.0], 4, 45
    ended_at = [19, 39]  # the steps whose transition ends an episode
    for fresh in (True, False):
        discount, truncation, goal = _unroll(wrap_for_brax_training(short, episode_length=1000, fresh_resets=fresh),
                                             n, steps, hover)
        assert (np.flatnonzero(discount[:, 0] == 0) == ended_at).all(), np.flatnonzero(discount[:, 0] == 0)
        assert (truncation[ended_at] == 1).all() and truncation.sum() == len(ended_at) * n
        new_goal = np.abs(goal[20] - goal[0]).max(axis=-1) > 1.0  # the second episode's goal against the first's
        assert new_goal.all() if fresh else not new_goal.any(), (fresh, goal[[0, 20]])
    discount, truncation, _ = _unroll(training.wrap(short, episode_length=1000), n, steps, hover)
    assert (discount[ended_at] == 0).all() and (truncation == 0).all()  # Brax's default: the trap the stack closes
    discount, truncation, _ = _unroll(wrap_for_brax_training(short, episode_length=12), n, steps, hover)
    assert (np.flatnonzero(discount[:, 0] == 0) == [11, 23, 35]).all() and (truncation[[11, 23, 35]] == 1).all()


def test_the_stack_needs_no_patch_and_refuses_what_it_cannot_do(env):
    """The named stack makes the pinned brax's trainers run (``jax.device_put_replicated``) with no
    call from the user, and says so when asked for domain randomisation."""
    wrap_for_brax_training(env, episode_length=10)
    assert callable(jax.device_put_replicated)
    with pytest.raises(ValueError, match="randomization_fn is not supported"):
        wrap_for_brax_training(env, episode_length=10, randomization_fn=lambda sys, rng: (sys, None))


def test_the_fresh_reset_leaves_the_state_it_is_given_as_it_was():
    """``BraxFreshReset.step`` is a pure function: where a state is done it restarts Brax's step
    count in a new info dict; the state it was given keeps its own (run eagerly, where an update
    in place would show)."""
    from brax.envs.base import State

    from xuav_jax.sim.wrappers import BraxFreshReset

    class Counting:  # a stand-in for the vmapped stack below: each step adds one to Brax's step count
        def reset(self, rng):
            return State(pipeline_state=None, obs=jnp.zeros(1), reward=jnp.zeros(()), done=jnp.zeros(()), metrics={},
                         info={"rng": rng, "steps": jnp.zeros(())})

        def step(self, state, action):
            return state.replace(info={**state.info, "steps": state.info["steps"] + 1})

    given = Counting().reset(jax.random.PRNGKey(0))
    given = given.replace(done=jnp.array([1.0, 0.0]), obs=jnp.zeros((2, 1)), reward=jnp.zeros(2),
                          info={"rng": jax.random.split(jax.random.PRNGKey(1), 2), "steps": jnp.array([3.0, 3.0])})
    stepped = BraxFreshReset(Counting(), Counting()).step(given, jnp.zeros((2, 2)))
    np.testing.assert_array_equal(stepped.info["steps"], [1.0, 4.0])  # the done env counted from 0 again
    np.testing.assert_array_equal(given.info["steps"], [3.0, 3.0])
