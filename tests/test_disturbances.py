"""Wind and depth noise (xuav_jax.sim.disturbances): the calm share of training for wind."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax import tree
from xuav_jax.sim.disturbances import DepthNoiseConfig, noisy_image

MIXED = {"calm_share": 0.5, "wind.mean_speed": 4.0, "wind.speed_spread": 4.0, "wind.gust_intensity": 1.2,
         "depth_noise.range_noise": 0.0033, "depth_noise.dropout": 0.02}


def test_noise_strength_one_is_the_plain_noise_and_zero_leaves_the_image():
    rng = np.random.default_rng(0)
    image = jnp.asarray(np.where(rng.uniform(size=(15, 60)) < 0.2, np.inf, rng.uniform(0.5, 30.0, (15, 60))), jnp.float32)
    cfg = DepthNoiseConfig(range_noise=0.0033, dropout=0.02, max_range=12.0)
    key = jax.random.PRNGKey(4)
    plain = noisy_image(key, image, cfg, 20.0)
    np.testing.assert_array_equal(noisy_image(key, image, cfg, 20.0, jnp.float32(1.0)), plain)
    clean = np.asarray(noisy_image(key, image, cfg, 20.0, jnp.float32(0.0)))
    expected = np.where(np.asarray(image) <= 20.0, np.asarray(image), np.inf)  # only the camera's own range
    np.testing.assert_array_equal(clean, expected)
    assert not np.array_equal(np.asarray(plain), clean)


@pytest.fixture(scope="module")
def mixed(suburban_env):
    """128 episodes of the wind recipe's mixture, reset and stepped 5 times straight ahead."""
    env = suburban_env.with_config(tree.replace(suburban_env.config, MIXED))
    keys = jax.random.split(jax.random.PRNGKey(7), 128)
    state = jax.jit(jax.vmap(env.reset))(keys)
    step = jax.jit(jax.vmap(env.step))
    states = [state]
    for _ in range(5):
        states.append(step(states[-1], jnp.tile(jnp.asarray([0.5, 0.0], jnp.float32), (128, 1))))
    return env, states


def test_calm_share_flies_a_share_of_episodes_calm_and_noiseless(mixed, suburban_env):
    """With ``calm_share`` 0.5 about half the episodes are drawn disturbed; the calm ones keep no
    wind and no gusts over their steps and see the noiseless camera's grid; the others are blown
    and see noise."""
    env, states = mixed
    disturbed = np.asarray(states[0].info["disturbed"]).astype(bool)
    assert 0.35 < disturbed.mean() < 0.65
    depth = suburban_env.camera.features
    for s in states:
        wind = np.asarray(s.info["wind"]["mean"] + s.info["wind"]["gust"])
        assert np.all(wind[~disturbed] == 0.0)
        assert np.all(np.linalg.norm(wind[disturbed], axis=1) > 0.0)
        q = s.pipeline_state.qpos
        clean = np.asarray(jax.vmap(lambda xy, yaw: depth(xy, yaw)[0])(q[:, :2], q[:, 2]))
        obs = np.asarray(s.obs[:, :clean.shape[1]])
        np.testing.assert_allclose(obs[~disturbed], clean[~disturbed], atol=1e-6)
    last = states[-1]
    q = last.pipeline_state.qpos
    clean = np.asarray(jax.vmap(lambda xy, yaw: depth(xy, yaw)[0])(q[:, :2], q[:, 2]))
    seen = clean.any(axis=1) & disturbed
    assert seen.any() and np.abs(np.asarray(last.obs[:, :clean.shape[1]])[seen] - clean[seen]).max() > 1e-4
    # calm episodes drift with the controller alone: the same speed as a calm env's episode from the same start
    calm_env = suburban_env
    calm = jax.jit(jax.vmap(calm_env.step))
    s0 = states[0].replace(info={k: v for k, v in states[0].info.items() if k not in ("wind", "disturbed")})
    s0 = s0.replace(info={**s0.info, "episode_start": {k: v for k, v in s0.info["episode_start"].items()
                                                       if k not in ("wind", "disturbed")}})
    a = jnp.tile(jnp.asarray([0.5, 0.0], jnp.float32), (128, 1))
    np.testing.assert_allclose(np.asarray(calm(s0, a).pipeline_state.qpos)[~disturbed],
                               np.asarray(states[1].pipeline_state.qpos)[~disturbed], atol=1e-5)


def test_calm_share_is_checked_and_swapped_without_a_rebuild(suburban_env):
    with pytest.raises(tree.ConfigError, match="calm_share"):
        tree.validate(tree.replace(suburban_env.config, "calm_share", 1.0))
    env = suburban_env.with_config(tree.replace(suburban_env.config, "calm_share", 0.3))
    assert env.tables is suburban_env.tables and not env.config.mixes_calm  # no wind or noise: nothing to mix
