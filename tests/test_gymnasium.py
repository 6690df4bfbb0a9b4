"""The Gymnasium faces (issue 26 item 3): Gymnasium's own checker, Gymnasium's own vector env
as the reference for ours, and the fly-straight baseline through the vector env against the
Table I evaluation on the same episodes."""

import warnings

import jax
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

from xuav_jax.errors import UserError  # noqa: E402
from xuav_jax.flight.baselines import straight_policy  # noqa: E402
from xuav_jax.interop.gymnasium import (  # noqa: E402
    GymnasiumError,
    ResetNeeded,
    UavNavEnv,
    UavNavVectorEnv,
    episode_keys,
)
from xuav_jax.sim import features  # noqa: E402

NUM_ENVS = 8  # one shape for every vector env here: the vmapped programs compile once
SEED = 3
straight = jax.jit(straight_policy)


def act(obs: np.ndarray) -> np.ndarray:
    return np.asarray(straight(obs))


def test_spaces_are_the_29_features_and_the_2_commands(suburban_env):
    env = UavNavVectorEnv(NUM_ENVS, suburban_env)
    one = env.single_observation_space
    assert one.shape == (len(features.FEATURE_NAMES),) == (29,) and one.dtype == np.float32
    assert (one.low[:25] == 0).all() and (one.high[:25] == 1).all()
    assert one.low[features.IDX_RELATIVE_YAW] == -1 and one.high[features.IDX_RELATIVE_YAW] == 1
    assert env.single_action_space.shape == (features.NUM_ACTIONS,) == (2,)
    assert (env.single_action_space.low == -1).all() and (env.single_action_space.high == 1).all()
    assert env.observation_space == batch_space(one, NUM_ENVS)
    assert env.action_space == batch_space(env.single_action_space, NUM_ENVS)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_the_single_env_passes_gymnasiums_checker(suburban_env):
    env = UavNavEnv(suburban_env)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    # what it may say: the three state features without a physical bound, and no registered spec
    unexpected = [str(w.message) for w in caught if not any(s in str(w.message) for s in (
        "minimum value is -infinity", "maximum value is infinity", "not having a spec"))]
    assert not unexpected, unexpected


def test_the_vector_env_steps_as_gymnasiums_sync_vector_env(suburban_env):
    """The vector-env check: step for step, until every sub-env has ended an episode and flown
    10 steps of its next (NEXT_STEP autoresets of all), ours equals Gymnasium's reference
    ``SyncVectorEnv`` over the single env.  Flags, outcomes and step counts are exact; the
    vmapped and the one-UAV programs round float32 differently (1e-7 a step, ~1e-4 after 200)."""
    seeds = [11 + 7 * k for k in range(NUM_ENVS)]
    ours = UavNavVectorEnv(NUM_ENVS, suburban_env)
    ref = SyncVectorEnv([lambda: UavNavEnv(suburban_env)] * NUM_ENVS, autoreset_mode=AutoresetMode.NEXT_STEP)
    obs, info = ours.reset(seed=seeds)
    obs_ref, info_ref = ref.reset(seed=seeds)
    np.testing.assert_array_equal(obs, obs_ref)
    assert list(info["outcome"]) == list(info_ref["outcome"]) == ["running"] * NUM_ENVS
    noise = np.random.default_rng(0)
    ended = np.zeros(NUM_ENVS, np.bool_)
    resets = 0
    for t in range(suburban_env.config.max_steps + 12):
        actions = np.clip(act(obs) + noise.normal(0, 0.1, (NUM_ENVS, 2)), -1, 1).astype(np.float32)
        restart = ours._autoreset.copy()
        obs, reward, terminated, truncated, info = ours.step(actions)
        obs_ref, reward_ref, terminated_ref, truncated_ref, info_ref = ref.step(actions)
        assert obs in ours.observation_space and obs.dtype == np.float32 and reward.dtype == np.float64
        np.testing.assert_allclose(obs, obs_ref, atol=1e-3, err_msg=f"step {t}")
        np.testing.assert_allclose(reward, reward_ref, rtol=1e-3, atol=1e-3, err_msg=f"step {t}")
        np.testing.assert_array_equal(terminated, terminated_ref)
        np.testing.assert_array_equal(truncated, truncated_ref)
        assert list(info["outcome"]) == list(info_ref["outcome"]) and list(info["step"]) == list(info_ref["step"])
        assert (reward[restart] == 0).all() and (info["step"][restart] == 0).all() and not terminated[restart].any()
        resets += int(restart.sum())
        ended |= terminated | truncated
        if ended.all() and (info["step"][ended] >= 10).all() and not (terminated | truncated).any():
            break
    assert ended.all() and resets >= NUM_ENVS, f"every sub-env should have ended and restarted in {t + 1} steps"


def test_fly_straight_through_the_vector_env_gives_the_evaluations_episodes(suburban_env, tmp_path):
    """``reset(seed=s)`` starts eval's episodes of seed ``s``: the fly-straight baseline through the
    vector env ends each first episode as ``python -m xuav_jax.eval --policy straight --seed s`` does
    (its evaluation, on the same env); each second episode (NEXT_STEP autoreset) is a real one: it
    flies as a fresh single env reset with the key the first left, step count from 0."""
    from xuav_jax.flight import recording
    from xuav_jax.flight.table import evaluate
    from xuav_jax.sim.env import OUTCOMES, EnvConfig

    row = evaluate(EnvConfig(), NUM_ENVS, SEED, "straight", None, tmp_path, quiet=True, plot=False, env=suburban_env)
    rec = recording.read(tmp_path / "episodes_straight.npz")
    env = UavNavVectorEnv(NUM_ENVS, suburban_env)
    obs, _ = env.reset(seed=SEED)
    np.testing.assert_array_equal(obs, rec["obs"][0], "the starts are eval's")
    episodes = [[] for _ in range(NUM_ENVS)]  # (outcome, length, return) per sub-env
    ret = np.zeros(NUM_ENVS)
    flown = [obs]  # the first episodes' observations, to hold against eval's recording
    for _ in range(2 * suburban_env.config.max_steps):
        obs, reward, terminated, truncated, info = env.step(act(obs))
        if len(flown) < rec["obs"].shape[0]:
            flown.append(obs)
        ret += reward
        for k in np.nonzero(terminated | truncated)[0]:
            episodes[k].append((str(info["outcome"][k]), int(info["step"][k]), ret[k]))
            ret[k] = 0.0  # the next step is the autoreset, reward 0
        if min(len(e) for e in episodes) >= 2:
            break
    first = [e[0] for e in episodes]
    assert [o for o, _, _ in first] == [OUTCOMES[i] for i in rec["outcome"]]
    assert [n for _, n, _ in first] == list(rec["length"])
    for k in range(NUM_ENVS):  # step by step, the flight eval recorded
        steps = int(rec["length"][k])
        np.testing.assert_allclose(np.stack(flown[:steps])[:, k], rec["obs"][:steps, k], atol=1e-4, err_msg=f"episode {k}")
    assert sum(o == "success" for o, _, _ in first) == row["counts"]["success"]

    single = UavNavEnv(suburban_env)
    for k in range(NUM_ENVS):
        o, _ = single.reset(seed=SEED, options={"episode": k})
        np.testing.assert_array_equal(o, rec["obs"][0, k], f"episode {k} of the single env is eval's")
        o, info = single.reset()  # the next episode: the key the first one left
        assert info["step"] == 0 and info["outcome"] == "running"
        total, done = 0.0, False
        while not done:
            o, r, term, trunc, info = single.step(act(o))
            total += r
            done = term or trunc
        with pytest.raises(ResetNeeded):
            single.step(np.zeros(2, np.float32))
        outcome, length, ret_k = episodes[k][1]
        assert (info["outcome"], info["step"]) == (outcome, length), f"second episode of sub-env {k}"
        np.testing.assert_allclose(total, ret_k, rtol=1e-4)
    second = [e[1] for e in episodes]
    assert min(n for _, n, _ in second) > 20, "a second episode that ends at once is no real episode"
    assert {o for o, _, _ in second} <= {"success", "crash"} and len({n for _, n, _ in second}) > 1


def test_reset_mask_resets_only_those_envs(suburban_env):
    env = UavNavVectorEnv(NUM_ENVS, suburban_env)
    obs0, _ = env.reset(seed=SEED)
    for _ in range(5):
        obs, *_ = env.step(act(obs0 if _ == 0 else obs))
    mask = np.zeros(NUM_ENVS, np.bool_)
    mask[[1, 4]] = True
    again, info = env.reset(seed=SEED, options={"reset_mask": mask})
    np.testing.assert_array_equal(again[mask], obs0[mask])
    np.testing.assert_array_equal(again[~mask], obs[~mask])
    assert list(info["step"]) == [0 if m else 5 for m in mask]


def test_seeds_pick_the_evaluations_episode_keys():
    """Episode k of a seed is the same key whatever the episode count (what lets reset(seed=...)
    of N envs, or one env's options['episode'], name eval's episodes)."""
    every = np.asarray(episode_keys(SEED, 100))
    for n in (1, 3, 8):
        np.testing.assert_array_equal(np.asarray(episode_keys(SEED, n)), every[:n])
    np.testing.assert_array_equal(every, np.asarray(jax.random.split(jax.random.PRNGKey(SEED), 100)))


BAD_CALLS = [
    (lambda e, v: e.reset(seed=-1), "a seed must be an integer in [0, 4294967295]"),
    (lambda e, v: e.reset(seed=2**32), "a seed must be an integer in [0, 4294967295]"),
    (lambda e, v: e.reset(seed=1.5), "a seed must be an integer"),
    (lambda e, v: e.reset(options={"episode": 2}), "pass seed= too"),
    (lambda e, v: e.reset(seed=0, options={"episode": -1}), "options['episode'] must be an integer in [0, 19999]"),
    (lambda e, v: e.reset(options={"colour": 1}), "unknown reset option(s) 'colour'"),
    (lambda e, v: v.reset(seed=[1, 2]), f"one per sub-env ({NUM_ENVS}), got 2"),
    (lambda e, v: v.reset(options={"reset_mask": np.ones(3, bool)}), "reset_mask'] must be a bool array"),
    (lambda e, v: v.reset(options={"reset_mask": np.zeros(NUM_ENVS, bool)}), "reset_mask'] must be a bool array"),
    (lambda e, v: (v.reset(seed=0), v.step(np.zeros((NUM_ENVS - 1, 2))))[-1], f"shape ({NUM_ENVS}, 2)"),
    (lambda e, v: (e.reset(seed=0), e.step(np.array([np.nan, 0.0])))[-1], "actions must be finite"),
    (lambda e, v: (e.reset(seed=0), e.step("fast"))[-1], "actions must be numbers"),
    (lambda e, v: UavNavVectorEnv(0, e.nav), "num_envs must be an integer >= 1"),
    (lambda e, v: e.reset(seed=0, options={"episode": 2**40}), "options['episode'] must be an integer in [0, 19999]"),
    (lambda e, v: e.reset(seed=0, options=[("episode", 1)]), "options must be a dict (valid key: 'episode') or None, got list"),
    (lambda e, v: e.reset(seed=0, options="episode"), "options must be a dict (valid key: 'episode') or None, got str"),
    (lambda e, v: v.reset(seed=0, options="reset_mask"), "options must be a dict (valid key: 'reset_mask') or None, got str"),
    (lambda e, v: (e.reset(seed=0), e.step(np.array([0.5 + 1j, 0.0])))[-1], "real (int or float), got a complex128 array"),
    (lambda e, v: (e.reset(seed=0), e.step(np.array(["0.5", "0"])))[-1], "real (int or float), got a <U3 array"),
    (lambda e, v: (v.reset(seed=0), v.step(np.full((NUM_ENVS, 2), 1j)))[-1], "real (int or float), got a complex128 array"),
]


@pytest.mark.parametrize("call, message", BAD_CALLS, ids=[m for _, m in BAD_CALLS])
def test_bad_calls_are_one_line_user_errors(call, message, suburban_env):
    single, vector = UavNavEnv(suburban_env), UavNavVectorEnv(NUM_ENVS, suburban_env)
    with pytest.raises(GymnasiumError) as e:
        call(single, vector)
    assert isinstance(e.value, UserError) and message in str(e.value) and "\n" not in str(e.value)


def test_stepping_before_reset_needs_a_reset(suburban_env):
    for env, action in ((UavNavEnv(suburban_env), np.zeros(2)), (UavNavVectorEnv(NUM_ENVS, suburban_env), np.zeros((NUM_ENVS, 2)))):
        with pytest.raises(ResetNeeded) as e:
            env.step(action)
        assert isinstance(e.value, gymnasium.error.ResetNeeded) and isinstance(e.value, UserError)


def _transitions(env, steps: int):
    """Per sub-env, its transitions ``(obs, reward, terminated, truncated, true next obs)`` in order, the
    fly-straight policy acting; a NEXT_STEP env's autoreset rows are no transitions (they are skipped)."""
    same = env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    out = [[] for _ in range(env.num_envs)]
    obs, _ = env.reset(seed=SEED)
    for _ in range(steps):
        restart = env._autoreset.copy()
        nxt, reward, terminated, truncated, info = env.step(act(obs))
        for k in range(env.num_envs):
            if restart[k] and not same:
                continue
            ended = terminated[k] or truncated[k]
            true_next = info["final_obs"][k] if same and ended else nxt[k]
            if same:
                assert ("final_obs" in info and info["_final_obs"][k]) == ended
            out[k].append((obs[k], reward[k], terminated[k], truncated[k], true_next,
                           info["final_info"]["outcome"][k] if same and ended else info["outcome"][k]))
        obs = nxt
    return out


def test_same_step_autoreset_flies_the_next_step_episodes(suburban_env):
    """SAME_STEP returns the next episode's first observation on the ending step and the true last one
    in ``info["final_obs"]`` (Gymnasium's convention); transition for transition it flies the episodes
    NEXT_STEP flies, without NEXT_STEP's reset rows."""
    next_step = _transitions(UavNavVectorEnv(NUM_ENVS, suburban_env), 260)
    same_step = _transitions(UavNavVectorEnv(NUM_ENVS, suburban_env, autoreset_mode="SameStep"), 260)
    ends = 0
    for k in range(NUM_ENVS):
        n = min(len(next_step[k]), len(same_step[k]))
        assert n >= 250
        for t in range(n):
            a, b = next_step[k][t], same_step[k][t]
            np.testing.assert_allclose(a[0], b[0], atol=1e-4, err_msg=f"sub-env {k} transition {t}")
            np.testing.assert_allclose(a[4], b[4], atol=1e-4, err_msg=f"sub-env {k} transition {t}")
            assert (a[2], a[3], a[5]) == (b[2], b[3], b[5]) and a[1] == pytest.approx(b[1], abs=1e-3)
            if b[2] or b[3]:
                ends += 1
                assert t + 1 < n and same_step[k][t + 1][0][features.IDX_DISTANCE] == pytest.approx(1.0), \
                    "the ending step returned the next episode's first observation"
    assert ends >= NUM_ENVS // 2, "some episodes should have ended within 260 steps"


def test_registered_by_name_with_a_spec_and_one_build_per_config():
    """``gymnasium.make``/``make_vec`` by id, with the env's settings as keyword arguments; every
    Gymnasium env of one config (Gymnasium's own SyncVectorEnv's sub-envs included) shares one build."""
    from xuav_jax.interop.gymnasium import ENV_ID, shared_env
    from xuav_jax.sim.env import EnvConfig

    env = gymnasium.make(ENV_ID, scene="urban")
    assert env.spec.id == ENV_ID == "xuav_jax/UavNav-v0" and env.spec.kwargs == {"scene": "urban"}
    assert env.spec.max_episode_steps == 500  # Gymnasium's TimeLimit holds the single env's limit (test_interop_trainers)
    nav = shared_env(EnvConfig(scene="urban"))
    assert env.unwrapped.nav.tables is nav.tables and env.unwrapped.nav.config.scene == "urban"
    obs, info = env.reset(seed=SEED)
    assert obs.shape == (29,) and info["outcome"] == "running"
    vec = gymnasium.make_vec(ENV_ID, num_envs=3, scene="urban")
    assert isinstance(vec, UavNavVectorEnv) and vec.nav is nav and vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    np.testing.assert_array_equal(vec.reset(seed=[SEED] * 3)[0][0], obs)
    sync = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", scene="urban")
    assert all(e.unwrapped.nav is env.unwrapped.nav for e in sync.envs)
    same = gymnasium.make_vec(ENV_ID, num_envs=2, scene="urban", autoreset_mode=AutoresetMode.SAME_STEP)
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP and same.nav is nav
    with pytest.raises(GymnasiumError, match="autoreset_mode must be one of NextStep, SameStep"):
        UavNavVectorEnv(2, nav, autoreset_mode="Disabled")
    with pytest.raises(GymnasiumError, match="unknown scene 'mars'"):
        UavNavEnv(scene="mars")


@pytest.mark.parametrize("make", ["gymnasium.make", "make_env", "make_env seeds"])
def test_too_many_layouts_are_refused_before_any_build(make):
    """The library checks the layout bound (``make_env``), not only the command line: 100000
    layouts is a one-line ``ConfigError`` at once, not a build that never ends."""
    import time

    from xuav_jax.interop.gymnasium import ENV_ID
    from xuav_jax.sim.env import EnvConfig, make_env
    from xuav_jax.tree import ConfigError

    make = {"gymnasium.make": lambda: gymnasium.make(ENV_ID, env=EnvConfig(layouts=100000)),
            "make_env": lambda: make_env(EnvConfig(layouts=100000)),
            "make_env seeds": lambda: make_env("urban", seeds=range(100, 165))}[make]
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as e:
        make()
    assert "\n" not in str(e.value) and ("layouts must be <= 64" in str(e.value) or "tiles 1..64" in str(e.value))
    assert time.perf_counter() - t0 < 5.0


def test_a_missing_extra_is_one_line_naming_it(monkeypatch):
    import importlib
    import sys

    monkeypatch.setitem(sys.modules, "gymnasium", None)  # as if the extra were not installed
    monkeypatch.delitem(sys.modules, "xuav_jax.interop.gymnasium")
    with pytest.raises(ModuleNotFoundError) as e:
        importlib.import_module("xuav_jax.interop.gymnasium")
    assert str(e.value) == 'xuav_jax.interop.gymnasium needs gymnasium: pip install "xuav_jax[interop]"'
