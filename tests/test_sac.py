"""SAC: losses against numpy, replay wraparound, learning the toy task, one compilation,
checkpoint and policy round trips, the gpu preset."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax import tree
from xuav_jax.config import PRESETS, default_preset_name
from xuav_jax.sac import (
    CheckpointError,
    export_policy,
    load_checkpoint,
    load_policy,
    make_trainer,
    policy_apply,
    save_checkpoint,
)
from xuav_jax.sac.config import SACConfig
from xuav_jax.sac.losses import make_losses
from xuav_jax.sac.networks import LOG_STD_MAX, LOG_STD_MIN, make_networks
from xuav_jax.sac.replay import Transition, replay_add, replay_init, replay_sample
from xuav_jax.sac.toy import PointToTarget
from xuav_jax.sim.rollout import success_rate

TINY = tree.replace(PRESETS["cpu"], {
    "train.num_envs": 16,
    "train.iterations_per_call": 50,
    "train.updates_per_iteration": 2,
    "train.replay_capacity": 20_000,
    "train.learning_starts": 500,
    "sac.batch_size": 128,
    "sac.actor_hidden": (32, 32),
    "sac.critic_hidden": (32, 32),
    "sac.actor_lr": 1e-3,
    "sac.critic_lr": 1e-3,
    "sac.alpha_lr": 1e-3,
})


class CountingEnv(PointToTarget):
    """The toy env, counting how often ``step`` is traced (== compilations of the iteration)."""

    traces = 0

    def step(self, state, action):
        CountingEnv.traces += 1
        return super().step(state, action)


@pytest.fixture(scope="module")
def setup():
    env = CountingEnv()
    return env, make_trainer(env, TINY.train, TINY.sac)


@pytest.fixture(scope="module")
def trained(setup):
    """A TrainingState after 10 calls (8000 env steps) of the tiny config on the toy env."""
    env, trainer = setup
    ts = trainer.init(jax.random.PRNGKey(0))
    ts, env_state, buffer = trainer.reset(ts)
    for _ in range(10):
        ts, env_state, buffer, summary = trainer.train_call(ts, env_state, buffer)
    assert bool(summary["finite"])
    return ts


# --- losses against hand-written numpy --------------------------------------------------------


def _np_dense(p, x):
    return x @ np.asarray(p["kernel"], np.float64) + np.asarray(p["bias"], np.float64)


def _np_actor(params, obs):
    layers = params["params"]
    x = np.maximum(_np_dense(layers["hidden_0"], obs), 0.0)
    out = _np_dense(layers["head"], x)
    mean, raw = out[:, :2], out[:, 2:]
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (np.tanh(raw) + 1.0)
    return mean, log_std


def _np_critic(params, obs, action):
    """(B, 2): both Q networks, LayerNorm (eps 1e-6) after the hidden layer."""
    q = params["params"]["q"]
    x = np.concatenate([obs, action], axis=-1)
    out = []
    for i in range(2):
        pick = lambda p: {k: np.asarray(v)[i] for k, v in p.items()}  # noqa: E731
        h = _np_dense(pick(q["hidden_0"]), x)
        norm = pick(q["norm_0"])
        h = (h - h.mean(-1, keepdims=True)) / np.sqrt(h.var(-1, keepdims=True) + 1e-6) * norm["scale"] + norm["bias"]
        out.append(_np_dense(pick(q["head"]), np.maximum(h, 0.0))[:, 0])
    return np.stack(out, axis=-1)


def _np_sample(mean, log_std, eps):
    """tanh-Gaussian sample and log-density, the textbook (unstabilised) formula."""
    std = np.exp(log_std)
    u = mean + std * eps
    logpdf = -0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    return np.tanh(u), np.sum(logpdf - np.log(1.0 - np.tanh(u) ** 2), axis=-1)


def test_losses_match_numpy():
    obs_size, action_size, batch_size = 3, 2, 6
    sac = SACConfig(actor_hidden=(4,), critic_hidden=(5,), gamma=0.9, reward_scale=2.0)
    nets = make_networks(action_size, sac)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(batch_size, obs_size)).astype(np.float32)
    action = rng.uniform(-1, 1, size=(batch_size, action_size)).astype(np.float32)
    k = jax.random.split(jax.random.PRNGKey(42), 4)
    actor_params = jax.jit(nets.actor.init)(k[0], obs)
    critic_init = jax.jit(nets.critic.init)
    critic_params, target_params = critic_init(k[1], obs, action), critic_init(k[2], obs, action)
    # LayerNorm's init is scale 1, bias 0: perturb so the numpy check covers both
    critic_params = jax.tree.map(lambda x: x + 0.1 * rng.normal(size=x.shape).astype(np.float32), critic_params)
    batch = Transition(
        obs=obs,
        action=action,
        reward=rng.normal(size=(batch_size,)).astype(np.float32),
        terminal=np.array([0, 1, 0, 0, 1, 0], np.float32),
        next_obs=rng.normal(size=(batch_size, obs_size)).astype(np.float32),
    )
    alpha, log_alpha, target_entropy = 0.3, np.log(0.3), -2.0
    losses = make_losses(nets, gamma=0.9, reward_scale=2.0, target_entropy=target_entropy)
    key = k[3]
    eps = np.asarray(jax.random.normal(key, (batch_size, action_size)), np.float64)
    b = jax.tree.map(lambda x: np.asarray(x, np.float64), batch)

    # critic: y = 2 r + 0.9 (1 - terminal) (min Q'(s', a') - alpha log pi(a'|s'))
    next_action, next_logp = _np_sample(*_np_actor(actor_params, b.next_obs), eps)
    y = 2.0 * b.reward + 0.9 * (1 - b.terminal) * (_np_critic(target_params, b.next_obs, next_action).min(-1) - alpha * next_logp)
    q = _np_critic(critic_params, b.obs, b.action)
    want_critic = 0.5 * np.mean((q - y[:, None]) ** 2)
    got_critic, q_mean = jax.jit(losses.critic_loss)(critic_params, actor_params, target_params, alpha, batch, key)
    np.testing.assert_allclose(got_critic, want_critic, rtol=1e-5)
    np.testing.assert_allclose(q_mean, q.mean(), rtol=1e-5)

    # actor: mean(alpha log pi(a|s) - min Q(s, a)), a reparameterised
    action, logp = _np_sample(*_np_actor(actor_params, b.obs), eps)
    want_actor = np.mean(alpha * logp - _np_critic(critic_params, b.obs, action).min(-1))
    got_actor, got_logp = jax.jit(losses.actor_loss)(actor_params, critic_params, alpha, batch.obs, key)
    np.testing.assert_allclose(got_actor, want_actor, rtol=1e-5)
    np.testing.assert_allclose(got_logp, logp, rtol=1e-5, atol=1e-5)

    # temperature: mean(-alpha (log pi + target entropy)); d/d log_alpha = the same value
    want_alpha = np.mean(-alpha * (logp + target_entropy))
    got_alpha, grad = jax.jit(jax.value_and_grad(losses.alpha_loss))(jnp.float32(log_alpha), got_logp)
    np.testing.assert_allclose(got_alpha, want_alpha, rtol=1e-5)
    np.testing.assert_allclose(grad, want_alpha, rtol=1e-5)


# --- replay ----------------------------------------------------------------------------------


def _rows(start, n):
    v = jnp.arange(start, start + n, dtype=jnp.float32)
    return Transition(obs=v[:, None], action=v[:, None], reward=v, terminal=0 * v, next_obs=v[:, None])


def test_replay_ring_buffer_wraps_around():
    buffer = replay_init(5, 1, 1)
    buffer = replay_add(buffer, _rows(0, 3))
    assert int(buffer.size) == 3 and int(buffer.insert_index) == 3
    sampled = replay_sample(buffer, jax.random.PRNGKey(0), 200)
    assert set(np.asarray(sampled.reward).tolist()) == {0.0, 1.0, 2.0}  # only valid rows

    buffer = replay_add(buffer, _rows(3, 4))  # rows 3, 4 fill the end; 5, 6 overwrite 0, 1
    assert int(buffer.size) == 5 and int(buffer.insert_index) == 2
    np.testing.assert_array_equal(buffer.data.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buffer.data.next_obs[:, 0], [5, 6, 2, 3, 4])
    sampled = replay_sample(buffer, jax.random.PRNGKey(1), 200)
    assert set(np.asarray(sampled.reward).tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}


# --- learning, compilation, checkpoints ------------------------------------------------------


def test_sac_learns_toy_task(setup, trained):
    env, trainer = setup
    rng = jax.random.PRNGKey(7)
    before = success_rate(env, policy_apply, 100, rng, params=trainer.policy_params(trainer.init(jax.random.PRNGKey(0))))
    after = success_rate(env, policy_apply, 100, rng, params=trainer.policy_params(trained))
    assert before["success_rate"] < 0.7  # an untrained 1-D policy pushes one way: ~50%
    assert after["success_rate"] >= 0.9, after
    assert {"crash", "time_limit", "out_of_bounds", "mean_return"} <= set(after)


def test_training_iteration_compiles_once(setup, trained, tmp_path):
    env, trainer = setup
    traces = CountingEnv.traces  # the `trained` fixture compiled the call (evaluation traces too)
    assert traces >= 1
    ts = trainer.init(jax.random.PRNGKey(3))
    ts, env_state, buffer = trainer.reset(ts)
    for _ in range(3):
        ts, env_state, buffer, _ = trainer.train_call(ts, env_state, buffer)
    # a state restored from a checkpoint (numpy leaves) must hit the same compiled call
    save_checkpoint(tmp_path / "c.msgpack", ts, TINY, env.observation_size, env.action_size)
    ts, _ = load_checkpoint(tmp_path / "c.msgpack", trainer.init(jax.random.PRNGKey(0)))
    trainer.train_call(ts, env_state, buffer)
    assert CountingEnv.traces == traces  # no retrace
    assert trainer.train_call._cache_size() == 1


def test_checkpoint_round_trip(setup, trained, tmp_path):
    env, trainer = setup
    path = tmp_path / "checkpoint.msgpack"
    save_checkpoint(path, trained, TINY, env.observation_size, env.action_size, {"wall_clock_s": 1.5})
    restored, meta = load_checkpoint(path, trainer.init(jax.random.PRNGKey(99)), env.observation_size, env.action_size)
    for a, b in zip(jax.tree.leaves(trained), jax.tree.leaves(restored)):
        np.testing.assert_array_equal(a, b)
    assert meta["env_steps"] == int(trained.env_steps) == 8000 and meta["wall_clock_s"] == 1.5
    assert not list(tmp_path.glob("*.tmp"))

    with pytest.raises(CheckpointError, match="obs size 2 but the environment has 4"):
        load_checkpoint(path, trainer.init(jax.random.PRNGKey(0)), obs_size=4)
    other = tree.replace(TINY, "sac.actor_hidden", (16,))
    other = make_trainer(env, other.train, other.sac)
    with pytest.raises(CheckpointError, match="does not match"):
        load_checkpoint(path, other.init(jax.random.PRNGKey(0)))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(path, trainer.init(jax.random.PRNGKey(0)))
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.msgpack", trainer.init(jax.random.PRNGKey(0)))


def test_policy_export_and_load(setup, trained, tmp_path):
    env, trainer = setup
    params = trainer.policy_params(trained)
    msgpack_path, card_path = export_policy(tmp_path / "policy", params, TINY, 2, 1, {"env": "toy"})
    assert msgpack_path.name == "policy.msgpack" and card_path.name == "policy.json"
    policy_fn, card = load_policy(tmp_path / "policy.msgpack", obs_size=2, action_size=1)
    assert card["env"] == "toy" and card["actor_hidden"] == [32, 32]
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, 2))
    np.testing.assert_allclose(policy_fn(obs), policy_apply(params, obs), rtol=1e-6)
    # differentiable w.r.t. the raw observation (the explanation module's jax.grad)
    grad = jax.grad(lambda o: policy_fn(o)[0])(obs[0])
    assert grad.shape == (2,) and np.all(np.isfinite(grad)) and np.any(grad != 0)
    # the loaded closure evaluates like the raw apply
    assert success_rate(env, policy_fn, 20, jax.random.PRNGKey(1))["success_rate"] >= 0.9

    with pytest.raises(CheckpointError, match="action size 1 but the environment has 2"):
        load_policy(tmp_path / "policy", action_size=2)
    msgpack_path.write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_policy(tmp_path / "policy")
    card_path.unlink()
    with pytest.raises(CheckpointError, match="does not exist"):
        load_policy(tmp_path / "policy")


def test_observation_normaliser_is_in_the_policy(setup, trained):
    _, trainer = setup
    params = trainer.policy_params(trained)
    assert float(trained.obs_stats.count) == 8000.0
    assert np.any(np.abs(np.asarray(params["obs_mean"])) > 1e-3) or np.any(np.abs(np.asarray(params["obs_std"]) - 1) > 1e-3)
    off = tree.replace(TINY, "sac.normalize_observations", False)
    off = make_trainer(PointToTarget(), off.train, off.sac)
    plain = off.policy_params(trained)
    np.testing.assert_array_equal(plain["obs_mean"], 0.0)
    np.testing.assert_array_equal(plain["obs_std"], 1.0)


# --- presets ---------------------------------------------------------------------------------


def test_gpu_preset_is_the_recipe_and_runs_one_iteration_on_cpu():
    assert default_preset_name() == "cpu"
    gpu, cpu = PRESETS["gpu"], PRESETS["cpu"]
    different = {leaf.path for leaf, other in zip(tree.leaves(gpu), tree.leaves(cpu)) if leaf.value != other.value}
    scale = {"train.num_envs", "train.updates_per_iteration", "sac.batch_size", "train.replay_capacity", "train.learning_starts",
             "train.total_env_steps", "train.eval_every_steps", "train.iterations_per_call", "train.checkpoint_every_s",
             "train.time_budget_s"}
    assert different <= scale, f"the GPU recipe differs from the cpu one in the loop's scale alone, not in {different - scale}"
    assert gpu.train.replay_capacity % gpu.train.num_envs == 0, "splits over devices"
    config = tree.replace(gpu, {"train.num_envs": 256, "train.iterations_per_call": 1, "train.replay_capacity": 8192,
                                "train.learning_starts": 0})
    env = PointToTarget(dims=2)
    trainer = make_trainer(env, config.train, config.sac)
    ts = trainer.init(jax.random.PRNGKey(0))
    ts, env_state, buffer = trainer.reset(ts)
    # random data so the updates run (they wait for batch_size stored transitions)
    rng = np.random.default_rng(0)
    n = config.sac.batch_size
    random_rows = Transition(
        obs=rng.normal(size=(n, 4)).astype(np.float32),
        action=rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        reward=rng.normal(size=(n,)).astype(np.float32),
        terminal=(rng.uniform(size=(n,)) < 0.05).astype(np.float32),
        next_obs=rng.normal(size=(n, 4)).astype(np.float32),
    )
    buffer = jax.jit(replay_add)(buffer, random_rows)
    ts, env_state, buffer, summary = trainer.train_call(ts, env_state, buffer)
    assert int(ts.env_steps) == 256 and int(ts.updates) == gpu.train.updates_per_iteration
    assert bool(summary["finite"]) and int(buffer.size) == n + 256


# --- many seeds in one program -------------------------------------------------------------


def test_seeds_in_one_program_train_like_single_runs(tmp_path):
    """One loop for any number of seeds: seed s of a two-seed run evaluates and picks like its
    own one-seed run; killed once and resumed, the two-seed run ends with the same bytes."""
    import signal

    from xuav_jax.sac.loop import Interrupted
    from xuav_jax.sac.run import Run, RunError

    config = tree.replace(TINY, {
        "train.num_envs": 8,
        "train.iterations_per_call": 10,
        "train.learning_starts": 64,
        "sac.batch_size": 32,
        "train.total_env_steps": 480,
        "train.eval_every_steps": 160,
        "train.eval_during_episodes": 8,
        "train.eval_episodes": 0,
        "train.checkpoint_every_s": 0.0,
        "train.time_budget_s": 0.0,
        "sac.actor_hidden": (16, 16),
        "sac.critic_hidden": (16, 16),
    })
    stacked = Run(tmp_path, "both").train(config, env_name="toy", seeds=[0, 1])
    assert [r["seed"] for r in stacked["per_seed"]] == [0, 1]
    for i, s in enumerate((0, 1)):
        single = Run(tmp_path, f"s{s}").train(tree.replace(config, "train.seed", s), env_name="toy")
        assert stacked["per_seed"][i]["eval_curve"]["success_rate"] == single["eval_curve"]["success_rate"]
        assert stacked["per_seed"][i]["policy_env_steps"] == single["policy_env_steps"]
        assert (tmp_path / "both" / f"seed-{s}" / "policy.json").is_file()
    calls = []

    def stop_at_third_call(rows, points):
        calls.append(rows)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(Interrupted):
        Run(tmp_path, "cut").train(config, env_name="toy", seeds=[0, 1], progress_fn=stop_at_third_call)
    assert len(calls[0]) == 2, "one CSV row per seed per call"
    with pytest.raises(RunError, match=r"holds a run of seeds \[0, 1\], not \[0, 2\]"):
        Run(tmp_path, "cut").train(config, env_name="toy", seeds=[0, 2], resume="always")
    Run(tmp_path, "cut").train(config, env_name="toy", seeds=[0, 1], resume="always")
    for s in (0, 1):
        assert (tmp_path / "cut" / f"seed-{s}" / "policy.msgpack").read_bytes() == \
            (tmp_path / "both" / f"seed-{s}" / "policy.msgpack").read_bytes()
