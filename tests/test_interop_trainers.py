"""The time limit as other people's tools see it: the spec's ``max_episode_steps`` is the env's
limit and changes it, and a time-limit row reaches a trainer with the episode's own final
observation (SB3's single env as Gymnasium builds it; skrl's vector env through the adapter)."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from xuav_jax.interop.gymnasium import (  # noqa: E402
    ENV_ID,
    TIME_LIMIT_STEPS,
    GymnasiumError,
    UavNavEnv,
    UavNavVectorEnv,
    shared_env,
)
from xuav_jax.interop.trainers import TrainerAdapterError, bootstrap_observations, skrl_time_limits  # noqa: E402
from xuav_jax.sim import features  # noqa: E402
from xuav_jax.sim.env import EnvConfig  # noqa: E402

HOVER = np.array([-1.0, 0.0], np.float32)  # 0 m/s, no turn: in calm air only the time limit ends the episode
LIMIT = 6
NUM_ENVS = 3


@pytest.fixture(scope="module")
def nav():
    return shared_env(EnvConfig())  # what gymnasium.make(ENV_ID) flies: one build for the module


def _hover(env, steps: int):
    """Step a single env with HOVER until it ends (at most ``steps``): ``(steps taken, last step's result)``."""
    for t in range(1, steps + 1):
        result = env.step(HOVER)
        if result[2] or result[3]:
            return t, result
    return steps, result


def test_the_spec_is_the_time_limit_and_max_episode_steps_changes_it(nav):
    assert gymnasium.spec(ENV_ID).max_episode_steps == TIME_LIMIT_STEPS == EnvConfig().max_steps == 500
    assert gymnasium.make(ENV_ID).spec.max_episode_steps == 500
    for limit in (LIMIT, 520):  # below and above the env's default 500
        env = gymnasium.make(ENV_ID, max_episode_steps=limit)
        assert env.spec.max_episode_steps == limit and env.unwrapped.nav.tables is nav.tables
        env.reset(seed=0)
        t, (_, _, terminated, truncated, info) = _hover(env, limit + 5)
        assert (t, terminated, truncated, info["step"]) == (limit, False, True, limit), limit
    vec = gymnasium.make_vec(ENV_ID, num_envs=NUM_ENVS, max_episode_steps=LIMIT)
    assert vec.spec.max_episode_steps == LIMIT == vec.nav.config.max_steps and vec.nav.tables is nav.tables
    assert gymnasium.make_vec(ENV_ID, num_envs=2).spec.max_episode_steps == 500
    vec.reset(seed=0)
    for t in range(1, LIMIT + 1):
        _, _, terminated, truncated, info = vec.step(np.tile(HOVER, (NUM_ENVS, 1)))
        assert not terminated.any() and truncated.all() == (t == LIMIT)
    assert list(info["outcome"]) == ["time_limit"] * NUM_ENVS and list(info["step"]) == [LIMIT] * NUM_ENVS
    with pytest.raises(GymnasiumError, match="pass max_episode_steps=300"):
        gymnasium.make(ENV_ID, env=EnvConfig(max_steps=300))
    with pytest.raises(GymnasiumError, match="max_episode_steps must be an integer in"):
        UavNavVectorEnv(2, nav, max_episode_steps=0)


def test_sb3s_single_env_truncates_with_the_episodes_own_last_observation(nav):
    """What SB3's DummyVecEnv keeps as ``terminal_observation`` (and marks ``TimeLimit.truncated``): the
    truncating step's observation, which is the episode's own last one, not the next episode's first."""
    env = gymnasium.make(ENV_ID, max_episode_steps=LIMIT)
    env.reset(seed=0, options={"episode": 1})
    _, (last, _, terminated, truncated, _) = _hover(env, LIMIT)
    direct = UavNavEnv(nav)  # its own 500-step limit: the same episode, not ended at step LIMIT
    direct.reset(seed=0, options={"episode": 1})
    for _ in range(LIMIT):
        own, *_ = direct.step(HOVER)
    assert truncated and not terminated
    np.testing.assert_array_equal(last, own)
    first, _ = env.reset()
    assert first[features.IDX_DISTANCE] == pytest.approx(1.0) and not np.allclose(first, last)


class _Skrl2Agent:
    """skrl 2's ``record_transition`` signature (keyword-only), keeping what it was handed."""

    def __init__(self):
        self.rows = []

    def record_transition(self, *, observations, states, actions, rewards, next_observations, next_states,
                          terminated, truncated, infos, timestep, timesteps):
        self.rows.append({"observations": observations, "next_observations": next_observations,
                          "terminated": terminated, "truncated": truncated})


class _Skrl1Agent:
    """skrl 1's (``states`` / ``next_states`` are the observations)."""

    def __init__(self):
        self.rows = []

    def record_transition(self, *, states, actions, rewards, next_states, terminated, truncated, infos, timestep,
                          timesteps):
        self.rows.append({"observations": states, "next_observations": next_states,
                          "terminated": terminated, "truncated": truncated})


def _skrl_loop(env, agent, steps: int, skrl1: bool = False) -> None:
    """skrl's trainer on a vector env, as its ``train`` runs: act, step, record (by keyword, skrl 1's
    names where ``skrl1``), then ``observations = next_observations`` (no reset of its own); arrays
    as its JAX wrapper gives them."""
    import jax.numpy as jnp

    observations, _ = env.reset(seed=0)
    observations = jnp.asarray(observations)
    for t in range(steps):
        actions = np.tile(HOVER, (env.num_envs, 1))
        next_observations, rewards, terminated, truncated, infos = env.step(actions)
        next_observations = jnp.asarray(next_observations)
        transition = {"actions": jnp.asarray(actions), "rewards": jnp.asarray(rewards).reshape(-1, 1),
                      "terminated": jnp.asarray(terminated).reshape(-1, 1), "truncated": jnp.asarray(truncated).reshape(-1, 1),
                      "infos": infos, "timestep": t, "timesteps": steps}
        if skrl1:
            agent.record_transition(states=observations, next_states=next_observations, **transition)
        else:
            agent.record_transition(observations=observations, states=None, next_observations=next_observations,
                                    next_states=None, **transition)
        observations = next_observations


def _own_final_observations(nav) -> np.ndarray:
    """Each sub-env's episode (episode k of seed 0) flown alone to its LIMIT-th step: (NUM_ENVS, F)."""
    out = []
    for k in range(NUM_ENVS):
        env = UavNavEnv(nav)
        env.reset(seed=0, options={"episode": k})
        for _ in range(LIMIT):
            obs, *_ = env.step(HOVER)
        out.append(obs)
    return np.stack(out)


@pytest.mark.parametrize("agent_type", [_Skrl2Agent, _Skrl1Agent], ids=["skrl2", "skrl1"])
def test_a_time_limit_row_bootstraps_from_its_own_final_observation(nav, agent_type):
    """skrl's loop on the SAME_STEP vector env: without the adapter the time-limit row's next
    observation is the next episode's first; with it, the episode's own last (as the sub-env's
    episode flown alone gives it), and the following row starts the next episode."""
    import jax

    env = UavNavVectorEnv(NUM_ENVS, nav, autoreset_mode="SameStep", max_episode_steps=LIMIT)
    own = _own_final_observations(nav)
    plain, adapted = agent_type(), skrl_time_limits(agent_type())
    _skrl_loop(env, plain, LIMIT + 2, agent_type is _Skrl1Agent)
    _skrl_loop(env, adapted, LIMIT + 2, agent_type is _Skrl1Agent)
    end = LIMIT - 1  # the row of the time-limit step
    for agent in (plain, adapted):
        assert np.asarray(agent.rows[end]["truncated"]).all() and not np.asarray(agent.rows[end]["terminated"]).any()
        assert not np.asarray(agent.rows[end - 1]["truncated"]).any()
    got = adapted.rows[end]["next_observations"]
    assert isinstance(got, jax.Array) and got.dtype == np.float32 and got.shape == (NUM_ENVS, 29)
    np.testing.assert_allclose(np.asarray(got), own, atol=1e-5)  # vmapped and one-UAV programs: float32 rounding
    first = np.asarray(plain.rows[end]["next_observations"])  # what skrl bootstraps from without the adapter
    assert np.allclose(first[:, features.IDX_DISTANCE], 1.0) and not np.allclose(first, own, atol=1e-3)
    np.testing.assert_array_equal(np.asarray(adapted.rows[end + 1]["observations"]), first)  # the next episode starts
    for t in range(LIMIT + 2):  # every other row is handed over untouched
        if t != end:
            np.testing.assert_array_equal(np.asarray(adapted.rows[t]["next_observations"]),
                                          np.asarray(plain.rows[t]["next_observations"]))


def test_the_adapter_refuses_an_env_without_final_observations(nav):
    env = UavNavVectorEnv(NUM_ENVS, nav, max_episode_steps=LIMIT)  # NEXT_STEP: skrl would store its reset rows
    with pytest.raises(TrainerAdapterError, match="autoreset_mode='SameStep'") as e:
        _skrl_loop(env, skrl_time_limits(_Skrl2Agent()), LIMIT)
    assert "\n" not in str(e.value)
    with pytest.raises(TrainerAdapterError, match="takes an skrl agent"):
        skrl_time_limits(object())
    obs = np.zeros((2, 3), np.float32)
    info = {"final_obs": np.array([None, np.ones(3, np.float32)], dtype=object), "_final_obs": np.array([False, True])}
    np.testing.assert_array_equal(bootstrap_observations(obs, info), [[0, 0, 0], [1, 1, 1]])
    assert bootstrap_observations(obs, {}) is obs
