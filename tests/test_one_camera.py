"""One camera for every observation: an episode's first observation (the start tables) comes from
the env's camera, whichever its method; the camera's range travels with the feature layout, and
the explanation's text and the report read it from there."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax import tree
from xuav_jax.sim import depth
from xuav_jax.sim.env import EnvConfig, make_env


def test_resets_and_steps_see_the_same_rays_bruteforce_camera():
    """With ``rays_bruteforce`` the reset's depth features are that camera's at the start pose (not the
    exact camera's, which differ), and a step at rest sees what the reset saw."""
    env = make_env(tree.replace(EnvConfig(heading_table=16, goal_table=360), "camera.method", "rays_bruteforce"))
    n = env.config.heading_table
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    cells = env.layout.num_depth

    def seen(camera, state):
        q = state.pipeline_state.qpos
        return np.asarray(jax.jit(jax.vmap(lambda p, y: camera.features(p, y)[0]))(q[:, :2], q[:, 2]))

    reset_obs = np.asarray(s.obs[:, :cells])
    np.testing.assert_allclose(reset_obs, seen(env.camera, s), atol=1e-6)
    exact = depth.Camera(dataclasses.replace(env.config.camera, method="exact"), env.tables)
    assert np.abs(seen(exact, s) - reset_obs).max() > 1e-3 and reset_obs.any()  # another camera would show
    hover = jnp.tile(jnp.asarray([-1.0, 0.0], jnp.float32), (n, 1))  # 0 m/s, 0 deg/s: the UAV stays at its start
    s1 = jax.jit(jax.vmap(env.step))(s, hover)
    assert np.abs(np.asarray(s1.pipeline_state.qpos - s.pipeline_state.qpos)).max() < 1e-4
    np.testing.assert_allclose(np.asarray(s1.obs[:, :cells]), seen(env.camera, s1), atol=1e-6)
    np.testing.assert_allclose(np.asarray(s1.obs[:, :cells]), reset_obs, atol=1e-4)


def test_the_range_travels_with_the_layout_to_the_explanation_and_the_report(small_recording):
    """A 30 m camera: the layout decodes features with 30 m, a cell at 0.04 (28.8 m) is an obstacle
    in the explanation's text (at 20 m it would be 19.2 m, beyond the 1 m margin: vacant), and the
    report's page gets 30 m and its obstacle threshold."""
    from xuav_jax.explain import explain_window
    from xuav_jax.flight import recording
    from xuav_jax.report.data import payload
    from xuav_jax.scenes.loading import load_model

    camera = depth.CameraConfig(depth_range=30.0)
    layout, default = camera.layout, depth.CameraConfig().layout
    assert layout == default and layout.depth_range == 30.0  # the same grid; another encoding
    assert float(layout.feature_to_depth(0.04)) == pytest.approx(28.8)
    assert float(layout.depth_to_feature(28.8)) == pytest.approx(0.04)
    obs = np.zeros((5, layout.num_features), np.float32)
    obs[:, 12] = 0.04  # Depth_33, the centre cell
    actions = np.stack([np.linspace(-0.5, 0.5, 5), np.zeros(5)], 1).astype(np.float32)  # speeding up
    gradients = np.zeros((2, layout.num_features), np.float32)
    gradients[0, 12] = 1.0  # the centre cell drives the velocity

    def line(lay):
        return explain_window(lambda _window: gradients, obs, actions, 0, 5, layout=lay).lines[0]

    assert "Obstacle at Grid (3,3)" in line(layout) and "Vacant at Grid (3,3)" in line(default)
    rec = recording.read(small_recording)
    manifest, _ = payload(rec, {}, load_model("suburban"), {"scene": "suburban"}, camera=camera)
    assert manifest["constants"]["depth_range"] == 30.0
    assert manifest["constants"]["obstacle_min_value"] == pytest.approx(1.0 / 30.0)
