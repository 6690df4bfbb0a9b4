"""The navigation environment: observation layout, dynamics and signs, termination, jit/vmap."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xuav_jax.errors import UserError

from xuav_jax import tree
from xuav_jax.flight.baselines import straight_policy
from xuav_jax.sim import depth, features
from xuav_jax.sim.env import CRASH, OUTCOMES, EnvConfig, SceneError, make_env
from xuav_jax.sim.wrappers import AutoReset


def test_feature_names_and_order():
    names = features.FEATURE_NAMES
    assert len(names) == 29
    assert names[:5] == ("Depth_11", "Depth_12", "Depth_13", "Depth_14", "Depth_15")
    assert names[5] == "Depth_21" and names[24] == "Depth_55"
    assert names[25:] == ("2D Distance", "Relative Yaw", "Velocity", "Yaw Rate")
    assert features.depth_cell(7) == (2, 3)


def test_reset_observation(suburban_env):
    s = jax.jit(suburban_env.reset)(jax.random.PRNGKey(0))
    assert s.obs.shape == (29,) and s.obs.dtype == jnp.float32
    obs = np.asarray(s.obs)
    assert obs[features.IDX_DISTANCE] == pytest.approx(1.0)
    assert obs[features.IDX_VELOCITY] == 0.0 and obs[features.IDX_YAW_RATE] == 0.0
    # Relative yaw: positive when the goal is to the right (clockwise) of the heading.
    goal = np.asarray(s.info["goal"])
    yaw = float(s.pipeline_state.qpos[2])
    ccw = (math.atan2(goal[1], goal[0]) - yaw + math.pi) % (2 * math.pi) - math.pi
    assert obs[features.IDX_RELATIVE_YAW] == pytest.approx(-ccw / math.pi, abs=1e-5)
    assert np.all((obs[:25] >= 0) & (obs[:25] <= 1))
    # The start depth grid from the heading table equals a fresh cast at the origin.
    fresh, _ = jax.jit(suburban_env.depth_features)(jnp.zeros(2), s.pipeline_state.qpos[2])
    np.testing.assert_allclose(obs[:25], np.asarray(fresh), atol=1e-6)


def test_jit_vmap_compiles_once_and_signs(vmapped, suburban_env):
    reset, step = vmapped
    n = 8
    s = reset(jax.random.split(jax.random.PRNGKey(1), n))
    yaw0 = np.asarray(s.pipeline_state.qpos[:, 2])
    # Hover (v = 0) and turn right at the full rate for 1 s.
    act = jnp.tile(jnp.array([[-1.0, 1.0]], jnp.float32), (n, 1))
    for _ in range(10):
        s = step(s, act)
    assert step._cache_size() == 1, "step must not recompile between calls"
    yaw1 = np.asarray(s.pipeline_state.qpos[:, 2])
    assert np.all(yaw1 < yaw0), "positive yaw-rate action turns clockwise (MuJoCo yaw decreases)"
    yaw_rate = np.asarray(s.obs[:, features.IDX_YAW_RATE]) * features.OMEGA_MAX
    np.testing.assert_allclose(yaw_rate, math.radians(80.0), rtol=0.05)
    assert np.all(np.asarray(s.obs[:, features.IDX_VELOCITY]) < 1e-3)


def test_velocity_response_is_realistic(vmapped):
    reset, step = vmapped
    n = 8  # the shape test_jit_vmap_compiles_once_and_signs compiled: no second compilation
    s = reset(jax.random.split(jax.random.PRNGKey(2), n))
    act = jnp.tile(jnp.array([[1.0, 0.0]], jnp.float32), (n, 1))
    speeds = []
    for _ in range(40):  # 4 s at full command
        s = step(s, act)
        speeds.append(np.asarray(s.obs[:, features.IDX_VELOCITY]) * features.V_MAX)
    speeds = np.array(speeds)
    alive = np.asarray(s.info["step_count"]) == 40
    assert alive.any()
    assert speeds[4, alive].max() < 3.0, "acceleration is force-limited (4 m/s^2)"
    assert speeds[-1, alive].min() > 7.5 and speeds.max() <= 8.0 + 1e-3


def test_crash_ends_episode_and_auto_resets(urban_env):
    env = AutoReset(urban_env)
    n = 16
    reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    s = reset(jax.random.split(jax.random.PRNGKey(0), n))
    seen = False
    for _ in range(300):
        nxt = step(s, straight_policy(s.obs))
        done = np.asarray(nxt.done) > 0
        crashed = done & (np.asarray(nxt.info["outcome"]) == CRASH)
        if crashed.any():
            i = int(np.nonzero(crashed)[0][0])
            assert float(nxt.reward[i]) == env.config.reward.crash_penalty
            assert float(nxt.metrics["crash"][i]) == 1.0
            assert float(nxt.metrics["d_obs"][i]) < 1.0
            assert int(nxt.info["step_count"][i]) == 0, "the next episode has started"
            assert float(nxt.obs[i, features.IDX_DISTANCE]) == pytest.approx(1.0)
            assert float(nxt.info["terminal_obs"][i, features.IDX_DISTANCE]) < 1.0
            assert float(nxt.info["truncation"][i]) == 0.0
            seen = True
            break
        s = nxt
    assert seen, "flying straight in the urban scene should crash somewhere"
    assert OUTCOMES[CRASH] == "crash"


def test_unknown_scene_is_a_clear_error(tmp_path):
    with pytest.raises(SceneError, match="valid scenes"):
        make_env("forest")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='box'/></mujoco>")
    with pytest.raises(SceneError, match="malformed MJCF"):
        make_env(path=str(bad))


def test_tiled_layouts_start_goal_bounds_and_depth():
    """Training on several layouts: episodes start at every tile centre, goals and bounds are
    relative to it, and the culled caster matches mj_ray inside a tile away from the origin."""
    from test_depth import _mj_ray_distances

    env = make_env(EnvConfig(layouts=2, heading_table=72, goal_table=360))
    centres = np.asarray(env.starts.centres)
    assert centres.shape == (2, 2) and np.allclose(centres[0], 0) and centres[1, 0] > 300
    keys = jax.random.split(jax.random.PRNGKey(0), 32)
    s = jax.jit(jax.vmap(env.reset))(keys)
    origin = np.asarray(s.info["origin"])
    xy = np.asarray(s.pipeline_state.qpos[:, :2])
    np.testing.assert_allclose(xy, origin)
    assert {tuple(o) for o in origin} == {tuple(c) for c in centres}, "both layouts are used"
    d_goal = np.linalg.norm(np.asarray(s.info["goal"]) - origin, axis=1)
    np.testing.assert_allclose(d_goal, 120.0, atol=1e-3)
    fresh = jax.jit(jax.vmap(lambda p, y: env.depth_features(p, y)[0]))(s.pipeline_state.qpos[:, :2], s.pipeline_state.qpos[:, 2])
    np.testing.assert_allclose(np.asarray(s.obs[:, :25]), np.asarray(fresh), atol=1e-5)  # float32 at 360 m
    # A hovering step in the far tile is inside its own workspace (|x| > 150 m in the world).
    s = jax.jit(jax.vmap(env.step))(s, jnp.tile(jnp.array([[-1.0, 0.0]], jnp.float32), (32, 1)))
    assert np.all(np.asarray(s.info["outcome"]) == 0)
    # Depth in the second tile against MuJoCo's own ray caster.
    dirs = np.asarray(env.tables.dirs)
    rng = np.random.default_rng(7)
    hits = 0
    far = np.concatenate([a["pos"][a["pos"][:, 0] > 250, :2] for a in env.obstacles.values()])
    cast = jax.jit(lambda p, y: depth.cast(env.tables, p, y, env.config.camera))
    for target in far[rng.choice(len(far), 4, replace=False)]:  # 12 m from an obstacle, facing it
        yaw = rng.uniform(-math.pi, math.pi)
        p = target - 12.0 * np.array([math.cos(yaw), math.sin(yaw)])
        ours, overflow = cast(jnp.asarray(p, jnp.float32), jnp.float32(yaw))
        assert not bool(overflow)
        ref = _mj_ray_distances(env.scene_model, p, yaw, dirs)
        in_range = ref * dirs[:, 0] <= env.config.camera.depth_range
        assert np.all(np.isfinite(np.asarray(ours)[in_range])), "missed obstacle"
        np.testing.assert_allclose(np.asarray(ours)[in_range], ref[in_range], atol=1e-3)
        hits += int(in_range.sum())
    assert hits > 50


def test_layouts_must_be_positive():
    with pytest.raises(UserError, match="layouts"):  # make_env checks its config before building anything
        make_env(EnvConfig(layouts=0))


def test_random_starts_are_clear_at_rest_near_and_facing_obstacles():
    """Training's random starts: at rest, clear of obstacles but within ``start_clearance_max``
    of one and facing it, within 120 m of the goal, with a depth grid and goal distance that
    match the pose; ``fixed_start`` (what evaluations fly) starts at the centre again."""
    env = make_env(tree.replace(EnvConfig(heading_table=72, goal_table=360), {
        "starts.random_start_prob": 1.0, "starts.start_table": 64, "starts.start_clearance_max": 8.0,
        "starts.start_facing_obstacle": True}))
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 64))
    xy = np.asarray(s.pipeline_state.qpos[:, :2])
    moved = np.linalg.norm(xy, axis=1) > 1e-3
    assert 0.2 < moved.mean() < 1.0, "some starts random, the rest at the centre when no candidate suits"
    assert np.all(np.asarray(s.pipeline_state.qvel) == 0.0)
    clear = jax.jit(jax.vmap(lambda p: depth.nearest_obstacle(env.tables, jnp.concatenate([p, jnp.full((1,), 20.0)]))))
    d_obs = np.asarray(clear(jnp.asarray(xy[moved])))
    assert np.all((d_obs >= 3.0 - 1e-3) & (d_obs <= 8.0 + 1e-3))
    yaw = np.asarray(s.pipeline_state.qpos[moved, 2])
    ahead = xy[moved] + 0.5 * np.stack([np.cos(yaw), np.sin(yaw)], 1)
    assert np.all(np.asarray(clear(jnp.asarray(ahead, jnp.float32))) < d_obs), "each faces its obstacle"
    d_goal = np.linalg.norm(np.asarray(s.info["goal"]) - xy, axis=1)
    assert np.all((d_goal[moved] <= 120.0 + 1e-3) & (d_goal[moved] >= 13.0 - 1e-3))
    np.testing.assert_allclose(np.asarray(s.info["d_prev"]), np.where(moved, d_goal, 120.0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(s.obs[:, features.IDX_DISTANCE]), d_goal / 120.0, rtol=1e-5)
    fresh = jax.jit(jax.vmap(lambda p, y: env.depth_features(p, y)[0]))(s.pipeline_state.qpos[:, :2], s.pipeline_state.qpos[:, 2])
    np.testing.assert_allclose(np.asarray(s.obs[:, :25]), np.asarray(fresh), atol=1e-4)  # 2 mm, float32
    # Mostly an obstacle within 10 m is in view (not when the nearest surface is a roof or a
    # pole top below the camera's field of view).
    assert (np.asarray(s.obs[moved, :25]).max(axis=1) > 0.5).mean() > 0.8
    s0 = jax.jit(jax.vmap(env.fixed_start().reset))(jax.random.split(jax.random.PRNGKey(3), 16))
    np.testing.assert_allclose(np.asarray(s0.pipeline_state.qpos[:, :2]), 0.0)
    assert env.config.starts.random_start_prob == 1.0, "fixed_start leaves the training env alone"


def test_with_config_shares_the_tables_and_refuses_what_they_depend_on(suburban_env):
    """``with_config``: a new config that differs in runtime fields only (reward, wind, noise, time
    limit) flies on the same tables; one that changes what a table holds needs ``make_env``."""
    windy = tree.replace(suburban_env.config, {"reward.alpha1": 50.0, "wind.mean_speed": 4.0, "max_steps": 100})
    env = suburban_env.with_config(windy)
    assert env.config == windy and env.tables is suburban_env.tables and env.starts is suburban_env.starts
    assert suburban_env.config.reward.alpha1 != 50.0, "the original env keeps its config"
    for path, value in (("camera.fov_h_deg", 100.0), ("goal_table", 360), ("starts.random_start_prob", 0.5)):
        with pytest.raises(tree.ConfigError, match=path.split(".")[0] + " cannot change"):
            suburban_env.with_config(tree.replace(suburban_env.config, path, value))
    with pytest.raises(tree.ConfigError, match="max_steps must be >= 1"):
        suburban_env.with_config(tree.replace(suburban_env.config, "max_steps", 0))


def test_paper_start_keeps_its_episodes(suburban_env):
    """random_start_prob 0 (the default) draws the same goals and headings as before random
    starts existed: the evaluation tables stay reproducible."""
    s = jax.jit(suburban_env.reset)(jax.random.PRNGKey(0))
    k, k_goal, k_head = jax.random.split(jax.random.PRNGKey(0), 3)
    b = suburban_env.starts.goal_bearings[0, jax.random.randint(k_goal, (), 0, suburban_env.starts.goal_counts[0])]
    np.testing.assert_allclose(np.asarray(s.info["goal"]), 120.0 * np.array([math.cos(b), math.sin(b)]), atol=1e-4)
    h = jax.random.randint(k_head, (), 0, suburban_env.starts.headings.shape[0])
    assert float(s.pipeline_state.qpos[2]) == float(suburban_env.starts.headings[h])
    assert np.array_equal(np.asarray(s.info["rng"]), np.asarray(k))


def test_near_goal_starts_are_clear_at_rest_a_few_metres_from_a_table_goal():
    """near_goal_start_prob: the last metres of a flight, from rest, with the start's own goal."""
    env = make_env(tree.replace(EnvConfig(heading_table=72, goal_table=360),
                                {"starts.near_goal_start_prob": 0.5, "starts.start_table": 64}))
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(4), 64))
    xy, goal = np.asarray(s.pipeline_state.qpos[:, :2]), np.asarray(s.info["goal"])
    near = np.linalg.norm(xy, axis=1) > 1e-3
    assert 0.25 < near.mean() < 0.75
    np.testing.assert_allclose(np.linalg.norm(goal, axis=1), 120.0, atol=1e-3)  # goals 120 m from the centre
    bearings = np.arctan2(goal[:, 1], goal[:, 0]) % (2 * np.pi)
    table = np.asarray(env.starts.goal_bearings[0, : int(env.starts.goal_counts[0])])
    assert np.all(np.min(np.abs(bearings[:, None] - table[None]), axis=1) < 1e-4), "goals from the goal table"
    d_goal = np.linalg.norm(goal - xy, axis=1)
    assert np.all((d_goal[near] >= 4.0 - 1e-3) & (d_goal[near] <= 16.0 + 1e-3))
    np.testing.assert_allclose(np.asarray(s.info["d_prev"]), np.where(near, d_goal, 120.0), rtol=1e-5)
    assert np.all(np.asarray(s.pipeline_state.qvel) == 0.0)
    clear = jax.jit(jax.vmap(lambda p: depth.nearest_obstacle(env.tables, jnp.concatenate([p, jnp.full((1,), 20.0)]))))
    assert np.all(np.asarray(clear(jnp.asarray(xy[near]))) >= 3.0 - 1e-3)
    fresh = jax.jit(jax.vmap(lambda p, y: env.depth_features(p, y)[0]))(s.pipeline_state.qpos[:, :2], s.pipeline_state.qpos[:, 2])
    np.testing.assert_allclose(np.asarray(s.obs[:, :25]), np.asarray(fresh), atol=1e-4)
    s0 = jax.jit(jax.vmap(env.fixed_start().reset))(jax.random.split(jax.random.PRNGKey(4), 8))
    np.testing.assert_allclose(np.asarray(s0.pipeline_state.qpos[:, :2]), 0.0)
