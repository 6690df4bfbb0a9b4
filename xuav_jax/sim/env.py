"""The navigation environment (``brax.envs.base.Env``): MJX UAV, depth grid, reward.

A UAV at 20 m altitude starts at a workspace centre with a random heading and must reach a
goal 120 m away at a random bearing (paper V-A).  The MJX model holds the UAV alone
(:mod:`xuav_jax.sim.dynamics`); the scene's obstacles are static and live in
:class:`xuav_jax.sim.depth.SceneTables`, which the depth camera and the obstacle distance read.
Resets are table look-ups (:mod:`xuav_jax.sim.starts`).

Actions, both in [-1, 1] (paper III-A):
  * ``a[0]`` planar velocity command: ``v_cmd = (a[0] + 1) / 2 * V_MAX`` in [0, 8] m/s
    along the heading (the UAV flies forward, where its camera looks);
  * ``a[1]`` yaw-rate command: ``omega_cmd = a[1] * OMEGA_MAX`` in [-80, 80] deg/s,
    positive = turn right (clockwise seen from above), as in the paper.

Control runs at 10 Hz (the paper's camera rate) with ``substeps`` MJX physics steps inside.
Episodes end on goal reached (within ``goal_radius``), crash (closer than ``d_crash`` to any
obstacle surface), leaving the workspace (``|x|`` or ``|y|`` > 150 m from its centre) or the
time limit; ``info['outcome']`` records which (see :data:`OUTCOMES`) and ``info['truncation']``
is 1 on the time limit alone.  ``step`` does not reset the physics: a wrapper does
(:mod:`xuav_jax.sim.wrappers`: ``AutoReset`` with a fresh episode, as training flies, and
``wrap_for_brax_training``, the stack for Brax's trainers).  What the env owns it resets
itself: on ``done``, ``step`` returns the episode's bookkeeping (step count, return, previous
goal distance, wind) as :meth:`NavEnv.reset` drew it (``info['episode_start']``), as MuJoCo
Playground's envs do, and a step from physics at time 0 (an episode's start) starts from it,
so a wrapper that puts back only the first physics state and observation (Brax's
``AutoResetWrapper``, after the env's time limit or its own) replays the episode whole.
``EnvConfig(layouts=N)`` tiles N layouts in one world (see
:func:`xuav_jax.scenes.layout.tiled`); each episode starts at a random one's centre.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from xuav_jax import tree
from xuav_jax._quiet import mjx
from xuav_jax.scenes.layout import FLIGHT_ALTITUDE, SCENE_KINDS, WORKSPACE_HALF
from xuav_jax.scenes.loading import SceneError, load_model, load_tiled_model
from xuav_jax.scenes.splits import TRAINING_LAYOUT_SEED
from xuav_jax.sim import depth, disturbances, dynamics, features, reward, starts

MAX_LAYOUTS = 64
"""the most layouts one env tiles (``env.layouts``)"""
MAX_SCENE_SEED = 2**32 - 1
"""the largest layout seed (``env.scene_seed``), as every command's ``--scene-seed`` and ``--seed``"""
OUTCOMES = ("running", "success", "crash", "out_of_bounds", "time_limit")
RUNNING, SUCCESS, CRASH, OUT_OF_BOUNDS, TIME_LIMIT = range(5)
EPISODE_START = "episode_start"
"""info entry :meth:`NavEnv.reset` adds: the per-episode info (goal, origin, d_prev, wind) it
drew, which ``step`` puts back when an episode ends"""
METRICS = ("success", "crash", "out_of_bounds", "time_limit", "episode_return", "episode_length", "overflow", "d_obs")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The environment: scene, episodes, physics, camera, reward and starts."""

    scene: str = "suburban"
    """scene kind: suburban (the paper's training scene) or urban (its unseen test scene)"""
    scene_seed: int | None = None
    """generated layout of the scene kind (`python -m xuav_jax.scenes --seed N`); None = the committed scene"""
    layouts: int = 1
    """layouts tiled side by side: the scene's, then generated seeds 1000, 1001, ... (each episode starts in a random one; 1..64)"""
    max_steps: int = 500
    """time limit in control steps (10 Hz: 50 s; a straight flight takes 15 s)"""
    goal_radius: float = 3.0
    """metres: the goal is reached within this distance"""
    goal_distance: float = features.GOAL_DISTANCE
    """metres from the start to every goal (paper: 120 m)"""
    substeps: int = 4
    """MJX physics steps per 10 Hz control step"""
    heading_table: int = 1440
    """start headings tabulated for cheap resets (0.25 deg apart)"""
    goal_table: int = 3600
    """goal bearings tested for clearance (0.1 deg apart)"""
    camera: depth.CameraConfig = depth.CameraConfig()
    """the depth camera"""
    reward: reward.RewardConfig = reward.RewardConfig()
    """eqs. (1)-(5) constants"""
    starts: starts.StartConfig = starts.StartConfig()
    """start poses of training episodes"""
    wind: disturbances.WindConfig = disturbances.WindConfig()
    """wind and gusts on the UAV (calm by default)"""
    depth_noise: disturbances.DepthNoiseConfig = disturbances.DepthNoiseConfig()
    """noise of the depth camera's pixels (none by default)"""
    calm_share: float = 0.0
    """share of episodes flown in calm air with a noiseless camera, the others under ``wind`` and
    ``depth_noise`` (drawn per episode; 0 = every episode under them): training for wind that keeps calm air"""

    def check(self):
        return [
            (self.scene in SCENE_KINDS, f"scene must be one of: {', '.join(SCENE_KINDS)}"),
            (self.scene_seed is None or 0 <= self.scene_seed <= MAX_SCENE_SEED,
             f"scene_seed must be in [0, {MAX_SCENE_SEED}] or None (the committed scene)"),
            (self.layouts >= 1, "layouts must be >= 1"),
            (self.layouts <= MAX_LAYOUTS, f"layouts must be <= {MAX_LAYOUTS} (the recipe tiles 9; each adds a scene to build and fly)"),
            (self.max_steps >= 1, "max_steps must be >= 1"),
            (0.0 < self.goal_radius < self.goal_distance, "goal_radius must be in (0, goal_distance)"),
            (0.0 < self.goal_distance < WORKSPACE_HALF, f"goal_distance must be in (0, {WORKSPACE_HALF}) metres"),
            (self.substeps >= 1, "substeps must be >= 1"),
            (self.heading_table >= 1 and self.goal_table >= 1, "heading_table and goal_table must be >= 1"),
            (0.0 <= self.calm_share < 1.0, "calm_share must be in [0, 1)"),
            (self.wind.gust_time_constant >= self.substeps * dynamics.TIMESTEP,
             f"wind.gust_time_constant must be >= the control step ({self.substeps * dynamics.TIMESTEP:g} s = substeps "
             f"x {dynamics.TIMESTEP:g} s): the gusts are stepped once per control step"),
        ]

    @property
    def contract(self) -> features.Contract:
        """What a policy flying this env must have been trained with: grid, depth range, field of
        view, mount, goal distance (:class:`xuav_jax.sim.features.Contract`)."""
        c = self.camera
        return features.Contract(c.grid_rows, c.grid_cols, float(c.depth_range), float(c.fov_h_deg), float(c.fov_v_deg),
                                 float(c.forward_offset), float(self.goal_distance))

    @property
    def mixes_calm(self) -> bool:
        """Whether episodes are drawn calm or disturbed (``calm_share`` > 0 with wind or noise on)."""
        return self.calm_share > 0.0 and (self.wind.enabled or self.depth_noise.enabled)


def wrap_angle(a):
    """Angle wrapped to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def relative_yaw(xy, yaw, goal):
    """theta_t (paper III-A): angle to turn right (clockwise) to face the goal, radians in [-pi, pi)."""
    bearing = jnp.arctan2(goal[1] - xy[1], goal[0] - xy[0])
    return -wrap_angle(bearing - yaw)


class NavEnv(Env):
    """UAV point-to-goal navigation; the observation is :attr:`layout`'s features (29 for the default
    5 x 5 depth grid, see :mod:`xuav_jax.sim.features`).

    With Brax's trainers pass the env's stack: ``ppo.train(environment=env, ...,
    wrap_env_fn=xuav_jax.sim.wrappers.wrap_for_brax_training)`` (time-outs stay truncations; the
    pinned brax needs no patch); docs/interop.md.
    """

    def __init__(self, model, config: EnvConfig = EnvConfig(), scene_name: str = "scene", centres=None):
        tree.validate(config)
        self.config = config
        self.scene_name = scene_name
        self.scene_model = model
        centres = np.zeros((1, 2)) if centres is None else np.asarray(centres, np.float64).reshape(-1, 2)
        self.tables = depth.build_tables(model, config.camera, WORKSPACE_HALF, sample_poses=20000 * len(centres),
                                         centres=centres)
        self.obstacles = depth.obstacle_arrays(model)
        self._mjx_model, self._data0 = dynamics.physics_model()
        self.camera = depth.Camera(config.camera, self.tables, model)
        self.starts = starts.build_start_tables(
            self.camera, centres, config.starts, goal_distance=config.goal_distance,
            goal_radius=config.goal_radius, goal_table=config.goal_table, heading_table=config.heading_table)

    def fixed_start(self) -> "NavEnv":
        """This env with the paper's centre start (no random or near-goal starts), sharing every
        table: what evaluations fly when training uses other starts."""
        s = self.config.starts
        if s.random_start_prob == 0 and s.near_goal_start_prob == 0:
            return self
        env = copy.copy(self)
        env.config = dataclasses.replace(self.config, starts=dataclasses.replace(s, random_start_prob=0.0, near_goal_start_prob=0.0))
        return env

    RUNTIME_FIELDS = ("wind", "depth_noise", "calm_share", "reward", "max_steps")
    """config fields no table depends on: :meth:`with_config` swaps them without a rebuild"""

    def with_config(self, config: EnvConfig) -> "NavEnv":
        """This env flying ``config``, sharing every table: ``config`` may differ from this env's in
        :data:`RUNTIME_FIELDS` alone (e.g. ``tree.replace(env.config, "wind.mean_speed", 4.0)``);
        ``tree.ConfigError`` naming the other fields that differ (those need :func:`make_env`)."""
        tree.validate(config)
        bad = [f.name for f in dataclasses.fields(EnvConfig)
               if f.name not in self.RUNTIME_FIELDS and getattr(config, f.name) != getattr(self.config, f.name)]
        if bad:
            raise tree.ConfigError(f"{', '.join(bad)} cannot change without rebuilding the env (make_env)")
        env = copy.copy(self)
        env.config = config
        return env

    # ------------------------------------------------------------------ Env interface
    @property
    def layout(self) -> features.FeatureLayout:
        """The observation's names, counts and indices (the camera's depth grid)."""
        return self.config.camera.layout

    @property
    def observation_size(self) -> int:
        return self.layout.num_features

    @property
    def action_size(self) -> int:
        return features.NUM_ACTIONS

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.config.substeps * dynamics.TIMESTEP

    # ------------------------------------------------------------------ pieces
    def depth_features(self, xy: jax.Array, yaw: jax.Array, key: jax.Array | None = None, strength=None):
        """(grid_rows * grid_cols,) depth features at a pose, and the culling overflow flag, from the env's
        :class:`~xuav_jax.sim.depth.Camera`; with depth noise (``key`` draws it), the grid of its
        noisy image (:mod:`xuav_jax.sim.disturbances`; ``strength`` 0 = noiseless)."""
        return self.camera.features(xy, yaw, self.config.depth_noise, key, strength)

    def observation(self, depth_feats, xy, yaw, qvel, goal) -> jax.Array:
        """The observation (:attr:`layout`'s ``names`` order): the depth features, then the four state features."""
        state = jnp.stack([
            jnp.linalg.norm(goal - xy) / self.config.goal_distance,
            relative_yaw(xy, yaw, goal) / jnp.pi,
            jnp.linalg.norm(qvel[:2]) / features.V_MAX,
            -qvel[2] / features.OMEGA_MAX,  # paper sign: positive = right
        ])
        return jnp.concatenate([depth_feats, state]).astype(jnp.float32)

    # ------------------------------------------------------------------ reset / step
    def reset(self, rng: jax.Array) -> State:
        """A new episode: at rest at a workspace centre (a random layout's when tiled), a random
        tabulated heading, a random table goal 120 m away; with ``random_start_prob`` or
        ``near_goal_start_prob`` (:class:`xuav_jax.sim.starts.StartConfig`) sometimes elsewhere."""
        t, cfg = self.starts, self.config.starts
        if t.centres.shape[0] == 1:  # one workspace: the key stream of a plain scene
            rng, k_goal, k_head = jax.random.split(rng, 3)
            tile = jnp.zeros((), jnp.int32)
        else:
            rng, k_goal, k_head, k_tile = jax.random.split(rng, 4)
            tile = jax.random.randint(k_tile, (), 0, t.centres.shape[0])
        b = t.goal_bearings[tile, jax.random.randint(k_goal, (), 0, t.goal_counts[tile])]
        centre = t.centres[tile]
        goal = centre + self.config.goal_distance * jnp.stack([jnp.cos(b), jnp.sin(b)])
        h = jax.random.randint(k_head, (), 0, t.headings.shape[0])
        pose = (centre, t.headings[h], t.centre_depth[tile, h], goal, jnp.asarray(self.config.goal_distance, jnp.float32))
        if cfg.random_start_prob > 0:  # static: the paper's start keeps its key stream
            rng, k_use, k_idx = jax.random.split(rng, 3)
            pose = self._random_start(k_use, k_idx, tile, pose)
        if cfg.near_goal_start_prob > 0:
            rng, k_use, k_idx = jax.random.split(rng, 3)
            use = jax.random.uniform(k_use) < cfg.near_goal_start_prob
            j = jax.random.randint(k_idx, (), 0, t.near_xy.shape[1])
            near = (t.near_xy[tile, j], t.near_yaw[tile, j], t.near_depth[tile, j], t.near_goal[tile, j])
            xy, yaw, depth0, goal = (jnp.where(use, a, b) for a, b in zip(near, pose[:4]))
            pose = (xy, yaw, depth0, goal, jnp.where(use, jnp.linalg.norm(goal - xy), pose[4]).astype(jnp.float32))
        xy, yaw, depth0, goal, d0 = pose
        extra = {}
        if self.config.mixes_calm:  # static: 1 = this episode flies in the wind and noise, 0 = calm and noiseless
            rng, k_calm = jax.random.split(rng)
            extra["disturbed"] = (jax.random.uniform(k_calm) >= self.config.calm_share).astype(jnp.float32)
        if self.config.wind.enabled:  # static: calm air keeps the key stream and the state
            rng, k_wind = jax.random.split(rng)
            extra["wind"] = disturbances.wind_reset(k_wind, self.config.wind, extra.get("disturbed"))
        if self.config.depth_noise.enabled:
            rng, k_noise = jax.random.split(rng)
            depth0 = self.depth_features(xy, yaw, k_noise, extra.get("disturbed"))[0]
        data = self._data0.replace(qpos=jnp.concatenate([xy, yaw[None]]).astype(jnp.float32),
                                   qvel=jnp.zeros(3, jnp.float32), ctrl=jnp.zeros(3, jnp.float32))
        obs = self.observation(depth0, xy, yaw, data.qvel, goal)
        zero = jnp.zeros((), jnp.float32)
        info = {
            "rng": rng,
            "goal": goal.astype(jnp.float32),
            "origin": centre.astype(jnp.float32),
            "d_prev": d0,
            "step_count": jnp.zeros((), jnp.int32),
            "episode_return": zero,
            "truncation": zero,
            "outcome": jnp.zeros((), jnp.int32),
            **extra,
        }
        info[EPISODE_START] = {k: info[k] for k in ("goal", "origin", "d_prev", *extra)}
        return State(pipeline_state=data, obs=obs, reward=zero, done=zero, metrics={k: zero for k in METRICS}, info=info)

    def _random_start(self, k_use, k_idx, tile, centre_pose):
        """With probability ``random_start_prob``, one of 4 random tabulated starts that lies
        between ``goal_radius + random_start_goal_gap`` and ``goal_distance`` from the goal (the
        first that does; ``centre_pose`` = (xy, yaw, depth grid, goal, goal distance) if none does)."""
        t, cfg = self.starts, self.config
        goal = centre_pose[3]
        idx = jax.random.randint(k_idx, (4,), 0, t.random_xy.shape[1])
        dist = jnp.linalg.norm(goal - t.random_xy[tile, idx], axis=-1)
        ok = (dist <= cfg.goal_distance) & (dist >= cfg.goal_radius + cfg.starts.random_start_goal_gap)
        use = (jax.random.uniform(k_use) < cfg.starts.random_start_prob) & ok.any()
        j = idx[jnp.argmax(ok)]
        chosen = (t.random_xy[tile, j], t.random_yaw[tile, j], t.random_depth[tile, j], goal,
                  dist[jnp.argmax(ok)].astype(jnp.float32))
        return tuple(jnp.where(use, a, b) for a, b in zip(chosen, centre_pose))

    def step(self, state: State, action: jax.Array) -> State:
        """One 10 Hz control step: physics, depth grid, reward eqs. (1)-(5), termination; on ``done``
        the episode's bookkeeping in ``info`` is its start's again (module docstring).  A state whose
        physics is at time 0 is at an episode's start, whoever put it there (a reset, or a wrapper
        that restores the first state after a time limit of its own, which the env never saw end):
        its bookkeeping is the start's too."""
        state = state.replace(info=self._start_bookkeeping(state.info, state.pipeline_state.time == 0))
        cfg, rcfg = self.config, self.config.reward
        a = jnp.clip(action, -1.0, 1.0)
        k_wind = k_noise = None
        if cfg.wind.enabled or cfg.depth_noise.enabled:  # static: calm air without noise runs the plain step
            key = jax.random.fold_in(state.info["rng"], state.info["step_count"])  # this step's draws
            k_wind, k_noise = jax.random.split(key)
        extra, wind = {}, None
        if cfg.wind.enabled:
            extra["wind"] = disturbances.wind_step(k_wind, state.info["wind"], cfg.wind, self.dt)
            wind = disturbances.wind_velocity(extra["wind"])
        data = dynamics.physics_step(self._mjx_model, state.pipeline_state, a, cfg.substeps, wind, cfg.wind)
        xy, yaw = data.qpos[:2], data.qpos[2]
        goal = state.info["goal"]

        d_obs = depth.nearest_obstacle(self.tables, jnp.concatenate([xy, jnp.asarray([FLIGHT_ALTITUDE], jnp.float32)]))
        depth_feats, overflow = self.depth_features(xy, yaw, k_noise, state.info.get("disturbed"))
        obs = self.observation(depth_feats, xy, yaw, data.qvel, goal)

        d_now = jnp.linalg.norm(goal - xy)
        steps = state.info["step_count"] + 1
        crash = d_obs < rcfg.d_crash
        out = jnp.any(jnp.abs(xy - state.info["origin"]) > WORKSPACE_HALF)
        goal_reached = d_now < cfg.goal_radius
        terminal = crash | out | goal_reached
        timeout = (steps >= cfg.max_steps) & ~terminal
        r_c = reward.continuous_reward(state.info["d_prev"], d_now, cfg.goal_distance, d_obs, a[1] * features.OMEGA_MAX,
                                       relative_yaw(xy, yaw, goal), rcfg)
        r = reward.reward(goal_reached, crash, out, r_c, rcfg).astype(jnp.float32)
        done = terminal | timeout
        outcome = jnp.select([crash, out, goal_reached, timeout],
                             [CRASH, OUT_OF_BOUNDS, SUCCESS, TIME_LIMIT], RUNNING).astype(jnp.int32)
        ep_return = state.info["episode_return"] + r
        f32 = lambda x: x.astype(jnp.float32)  # noqa: E731
        metrics = {  # keys other wrappers added (Brax's 'reward') carry through
            **state.metrics,
            "success": f32(outcome == SUCCESS),
            "crash": f32(outcome == CRASH),
            "out_of_bounds": f32(outcome == OUT_OF_BOUNDS),
            "time_limit": f32(outcome == TIME_LIMIT),
            "episode_return": f32(jnp.where(done, ep_return, 0.0)),
            "episode_length": f32(jnp.where(done, steps, 0)),
            "overflow": f32(overflow),
            "d_obs": f32(d_obs),
        }
        info = dict(state.info, d_prev=d_now.astype(jnp.float32), step_count=steps, episode_return=f32(ep_return),
                    truncation=f32(timeout), outcome=outcome, **extra)
        return State(pipeline_state=data, obs=obs, reward=r, done=f32(done), metrics=metrics,
                     info=self._start_bookkeeping(info, done))

    @staticmethod
    def _start_bookkeeping(info: dict, where: jax.Array) -> dict:
        """``info`` with the episode's bookkeeping (step count and return 0, the rest as
        :meth:`reset` drew it: ``info['episode_start']``) where ``where`` is True."""
        start = {**info[EPISODE_START], "step_count": jnp.zeros((), jnp.int32), "episode_return": jnp.zeros((), jnp.float32)}
        now = {k: info[k] for k in start}
        return {**info, **jax.tree_util.tree_map(lambda a, b: jnp.where(where, a, b), start, now)}


def make_env(config: EnvConfig | str = "suburban", *, path: str | None = None, seeds=None) -> NavEnv:
    """The navigation env of ``config``: an :class:`EnvConfig`, or a scene kind for short
    (``make_env("urban")``, its defaults).  Change a setting by its path, e.g.
    ``make_env(tree.replace(EnvConfig(scene="urban"), "reward.alpha1", 50))``.

    ``path``: an MJCF file instead of the scene kind's layout; ``seeds``: these generated layouts
    tiled (e.g. the validation layouts), instead of ``scene_seed`` and ``layouts``.  Raises
    :class:`SceneError` for a scene that cannot be used, ``tree.ConfigError`` for bad values
    (``config``'s checks, ``seeds`` beyond :data:`MAX_LAYOUTS`), before any scene is built.
    """
    if isinstance(config, str):
        if path is None and config not in SCENE_KINDS:
            raise SceneError(f"unknown scene {config!r}; valid scenes: {', '.join(SCENE_KINDS)}")
        config = EnvConfig(scene=config if config in SCENE_KINDS else "suburban")
    if not isinstance(config, EnvConfig):
        raise tree.ConfigError(f"make_env takes an EnvConfig or a scene kind, got {type(config).__name__}")
    tree.validate(config)
    if seeds is not None:
        seeds = list(seeds)
        if not 1 <= len(seeds) <= MAX_LAYOUTS:
            raise tree.ConfigError(f"seeds: {len(seeds)} layouts; an env tiles 1..{MAX_LAYOUTS}")
    if seeds is None and config.layouts > 1:
        seeds = [config.scene_seed or 0] + [TRAINING_LAYOUT_SEED + i for i in range(config.layouts - 1)]
    if seeds is not None:
        if path is not None:
            raise SceneError("several layouts need a scene kind, not an MJCF file")
        model, centres = load_tiled_model(config.scene, seeds)
        return NavEnv(model, config, scene_name=f"{config.scene} x{len(seeds)}", centres=centres)
    model = load_model(config.scene, config.scene_seed, path)
    return NavEnv(model, config, scene_name=config.scene if path is None else Path(path).stem)
