"""The navigation env for Gymnasium 1.x: one UAV (``gymnasium.Env``) or many (``gymnasium.vector.VectorEnv``).

Both faces hold a :class:`xuav_jax.sim.env.NavEnv` (``make_env(...)``, or one passed in) and
call its jitted ``reset``/``step``; observations, rewards and flags come back as numpy.
:class:`UavNavVectorEnv` steps all its UAVs with one jitted, vmapped program per step.

Spaces (the same for one UAV; the vector env batches them):

* observation ``Box((F,), float32)`` (``F = 29`` for the default 5 x 5 depth grid): the features
  of the env's :attr:`~xuav_jax.sim.env.NavEnv.layout`, in that order: ``Depth_11 .. Depth_55`` in
  [0, 1] (``(20 m - closest depth) / 20 m`` per cell of the camera's grid, 0 = nothing within
  20 m), ``2D Distance`` (to the goal / 120 m, >= 0), ``Relative Yaw`` (theta / pi in [-1, 1],
  positive = goal to the right), ``Velocity`` (planar speed / 8 m/s, >= 0), ``Yaw Rate``
  (omega / 80 deg/s, positive = turning right).  Distance, velocity and yaw rate have no
  finite bound the physics guarantees (wind can push the speed past the controller's 8 m/s),
  so their Box bounds are infinite: ``check_env`` warns about that, and the warning is true.
* action ``Box((2,), float32)`` in [-1, 1]^2: ``v_cmd = (a[0] + 1) / 2 * 8 m/s`` along the
  heading, ``omega_cmd = a[1] * 80 deg/s`` (positive = right); see :mod:`xuav_jax.sim.env`.
  ``step`` refuses an action that is not finite real numbers (NaN, complex, strings, bools) with
  :class:`GymnasiumError`; ``reset`` refuses ``options`` that are not a dict.

Episodes end as the env's do (:data:`xuav_jax.sim.env.OUTCOMES`): ``terminated`` on goal
reached, crash or out of bounds, ``truncated`` on the time limit (``max_steps``, 500 steps
= 50 s by default; ``max_episode_steps=N`` sets it).  ``info["outcome"]`` names how
(``"running"`` until the end) and ``info["step"]`` counts the episode's steps.  Rewards are the
paper's eqs. (1)-(5).

Time limit by name: the registered spec's ``max_episode_steps`` is the env's time limit
(:data:`TIME_LIMIT_STEPS`), and ``max_episode_steps=N`` changes it.  ``gymnasium.make`` hands
``N`` to Gymnasium's ``TimeLimit`` wrapper alone, so the single env it builds leaves the limit
to that wrapper (its own is :data:`NO_LIMIT`; the wrapper's truncating step reads
``info["outcome"] == "running"``, as the env cannot see it); ``gymnasium.make_vec`` passes ``N``
to :class:`UavNavVectorEnv`, whose own limit it becomes.  An ``EnvConfig`` whose ``max_steps``
is not the default is refused there: the limit is ``max_episode_steps``.

Seeds reproduce the rollout engine's episodes (:func:`xuav_jax.sim.rollout.run_episodes`):

* ``UavNavVectorEnv(num_envs=N).reset(seed=s)``: sub-env ``k`` starts episode ``k`` of
  ``python -m xuav_jax.eval --seed s`` (reset key ``split(PRNGKey(s), N)[k]``); jax's split is
  counter-based, so that is episode ``k`` whatever ``--episodes`` (>= N) the eval flew.
* ``UavNavEnv().reset(seed=s, options={"episode": k})``: episode ``k`` of the same eval
  (``k`` = 0 without options; at most 19,999, as an eval flies at most
  :data:`xuav_jax.cli.MAX_EPISODES`).  ``UavNavVectorEnv.reset(seed=[s_0, s_1, ...])``: sub-env ``k``
  as ``UavNavEnv().reset(seed=s_k)``, so the vector env equals Gymnasium's own
  ``SyncVectorEnv`` over :class:`UavNavEnv` given the same list.
* A reset without a seed, and every autoreset, starts the next episode from the key the
  last one left in ``info['rng']``, as training's :class:`xuav_jax.sim.wrappers.AutoReset`
  does: a new goal and heading, the same sequence for the same first seed.

Autoreset (vector env, ``autoreset_mode=``, ``metadata["autoreset_mode"]``): Gymnasium 1.x's
default ``NEXT_STEP``: the step after the one that ended a sub-env's episode resets that
sub-env, ignores its action, and returns the new episode's first observation with reward 0
and ``terminated``/``truncated`` False; the ending step itself returned the episode's true
last observation.  ``SAME_STEP`` (for trainers that store every step as a transition): the
ending step returns the next episode's first observation, and the true last one in
``info["final_obs"]`` (an object array, ``None`` where the sub-env runs on; mask
``info["_final_obs"]``) with its outcome and step count in ``info["final_info"]``, as
Gymnasium's ``SyncVectorEnv`` does.  Both modes fly the same episodes.
``reset(options={"reset_mask": mask})`` resets only the sub-envs where the bool ``mask`` (N,)
is True.

By name: importing this module registers :data:`ENV_ID` (``gymnasium.make("xuav_jax/UavNav-v0",
scene="urban")``, ``gymnasium.make_vec("xuav_jax/UavNav-v0", num_envs=8)``, which uses
:class:`UavNavVectorEnv`; ``gymnasium.make("xuav_jax.interop.gymnasium:xuav_jax/UavNav-v0")``
imports it).  Every env of one config shares one :class:`NavEnv` build (:func:`shared_env`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ModuleNotFoundError:
    raise ModuleNotFoundError('xuav_jax.interop.gymnasium needs gymnasium: pip install "xuav_jax[interop]"') from None

from xuav_jax.cli import MAX_EPISODES
from xuav_jax.errors import UserError
from xuav_jax.scenes.layout import SCENE_KINDS
from xuav_jax.sim import features
from xuav_jax.sim.env import OUTCOMES, TIME_LIMIT, EnvConfig, NavEnv, make_env

TIME_LIMIT_STEPS = EnvConfig().max_steps
"""the registered ``max_episode_steps``: the env's default time limit (500 steps = 50 s)"""
NO_LIMIT = 2**31 - 1
"""steps: the own time limit of a single env that ``gymnasium.make`` built (Gymnasium's
``TimeLimit`` wrapper holds the limit there)"""

ENV_ID = "xuav_jax/UavNav-v0"
"""the Gymnasium id this module registers on import: ``gymnasium.make(ENV_ID, scene="urban")``,
``gymnasium.make_vec(ENV_ID, num_envs=8)``"""

MAX_SEED = 2**32 - 1
"""seeds are ``jax.random.PRNGKey`` seeds, as every command's ``--seed``: 0 .. 2**32 - 1"""
_OUTCOME_NAMES = np.array(OUTCOMES)


class GymnasiumError(UserError, ValueError):
    """A bad seed, option, action or environment count given to the Gymnasium envs."""


class ResetNeeded(GymnasiumError, gymnasium.error.ResetNeeded):
    """``step`` before the first ``reset``, or on an episode that has ended."""


def observation_space(layout: features.FeatureLayout = features.DEFAULT_LAYOUT) -> spaces.Box:
    """One UAV's observation space: ``layout.num_features`` float32 features (bounds in the module
    docstring; the env's is ``observation_space(nav.layout)``)."""
    low, high = layout.bounds()
    return spaces.Box(low, high, dtype=np.float32)


def action_space() -> spaces.Box:
    """One UAV's action space: ``[velocity, yaw rate]`` commands in [-1, 1], float32."""
    return spaces.Box(-1.0, 1.0, (features.NUM_ACTIONS,), dtype=np.float32)


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= MAX_SEED:
        raise GymnasiumError(f"a seed must be an integer in [0, {MAX_SEED}], got {seed!r}")
    return int(seed)


def episode_keys(seed: int, num_episodes: int) -> jax.Array:
    """The reset keys of episodes ``0 .. num_episodes - 1`` of ``seed``: ``split(PRNGKey(seed), n)``,
    what :func:`xuav_jax.sim.rollout.run_episodes` and ``python -m xuav_jax.eval --seed`` use."""
    return jax.random.split(jax.random.PRNGKey(_seed(seed)), int(num_episodes))


@functools.lru_cache(maxsize=4)
def shared_env(config: EnvConfig) -> NavEnv:
    """The :class:`NavEnv` of ``config``, built once per process and shared by every Gymnasium
    env of that config (the sub-envs of a ``SyncVectorEnv`` or SB3's ``DummyVecEnv`` pay one build)."""
    return make_env(config)


def _nav_env(env=None, scene: str | None = None) -> NavEnv:
    """``env`` as a :class:`NavEnv`: itself, or the shared env of an ``EnvConfig`` or a scene kind
    (``env``, else ``scene``, else suburban)."""
    if env is not None and scene is not None:
        raise GymnasiumError("pass env= or scene=, not both")
    if isinstance(env, NavEnv):
        return env
    env = (scene or "suburban") if env is None else env
    if isinstance(env, str):
        if env not in SCENE_KINDS:
            raise GymnasiumError(f"unknown scene {env!r}; valid scenes: {', '.join(SCENE_KINDS)}")
        env = EnvConfig(scene=env)
    if not isinstance(env, EnvConfig):
        raise GymnasiumError(f"env must be a scene kind, an EnvConfig or a NavEnv, got {type(env).__name__}")
    return shared_env(env)


@functools.lru_cache(maxsize=16)
def _with_time_limit(nav: NavEnv, max_steps: int) -> NavEnv:
    """``nav`` ending its episodes after ``max_steps`` steps, its tables shared (one copy per
    limit, so its programs compile once)."""
    if max_steps == nav.config.max_steps:
        return nav
    return nav.with_config(dataclasses.replace(nav.config, max_steps=max_steps))


def _time_limited(nav: NavEnv, max_episode_steps) -> NavEnv:
    """``nav`` with time limit ``max_episode_steps`` (None: its own); ``GymnasiumError`` for a
    bad count or one that contradicts a config's own non-default ``max_steps``."""
    if max_episode_steps is None:
        return nav
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
            or not 1 <= max_episode_steps <= NO_LIMIT:
        raise GymnasiumError(f"max_episode_steps must be an integer in [1, {NO_LIMIT}], got {max_episode_steps!r}")
    own = nav.config.max_steps
    if own != TIME_LIMIT_STEPS and own != max_episode_steps:
        raise GymnasiumError(f"the env config's max_steps is {own} but max_episode_steps is {max_episode_steps}: "
                             f"the time limit is max_episode_steps here (pass max_episode_steps={own})")
    return _with_time_limit(nav, int(max_episode_steps))


def _render_mode(render_mode) -> None:
    if render_mode is not None:
        raise GymnasiumError(f"render_mode {render_mode!r}: the env renders nothing (python -m xuav_jax.report draws flights)")


def _where(mask, a, b):
    """Pytree ``a`` where ``mask`` (leading axes) is True, else ``b``."""
    def pick(x, y):
        return jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - mask.ndim)), x, y)
    return jax.tree_util.tree_map(pick, a, b)


@functools.lru_cache(maxsize=8)
def _single_programs(env: NavEnv):
    """jit(reset(key)) and jit(step(state, action)) of one UAV."""
    return jax.jit(env.reset), jax.jit(env.step)


@functools.lru_cache(maxsize=8)
def _vector_programs(env: NavEnv):
    """The vector env's jitted programs: reset all (keys (N,)), reset where a mask is True, and
    one step of all where the sub-envs flagged ``restart`` start a new episode instead."""
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)

    def step_or_restart(state, actions, restart):
        return _where(restart, reset(state.info["rng"]), step(state, actions))

    def step_then_restart(state, actions):
        stepped = step(state, actions)
        return _where(stepped.done > 0, reset(stepped.info["rng"]), stepped), stepped

    def reset_where(state, keys, mask):
        return _where(mask, reset(keys), state)

    return jax.jit(reset), jax.jit(step_or_restart), jax.jit(step_then_restart), jax.jit(reset_where)


def _options(options, valid: str) -> dict:
    """A copy of reset's ``options``: a dict (or None); ``GymnasiumError`` for anything else."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise GymnasiumError(f"options must be a dict (valid key: {valid!r}) or None, got {type(options).__name__}")
    return dict(options)


def _actions(actions, shape: tuple) -> np.ndarray:
    try:
        given = np.asarray(actions)
        real = jnp.issubdtype(given.dtype, jnp.integer) or jnp.issubdtype(given.dtype, jnp.floating)  # bfloat16 too
        if not real:  # complex, str, bool, object: no command a policy gives
            raise TypeError
        a = given.astype(np.float32)
    except (TypeError, ValueError):
        what = type(actions).__name__ if not isinstance(actions, np.ndarray) else f"a {actions.dtype} array"
        raise GymnasiumError(f"actions must be numbers of shape {shape}, real (int or float), got {what}") from None
    if a.shape != shape:
        raise GymnasiumError(f"actions must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise GymnasiumError("actions must be finite (in [-1, 1]), got NaN or infinity")
    return a


def _readout(state):
    """``(obs, reward, terminated, truncated, outcome index, step)`` of a state, as numpy."""
    obs, reward, done, outcome, step, length = jax.device_get(
        (state.obs, state.reward, state.done, state.info["outcome"], state.info["step_count"],
         state.metrics["episode_length"]))
    ended = np.asarray(done) > 0
    step = np.where(ended, np.asarray(length).astype(np.int64), step)  # an ended episode's count is its length
    truncated = ended & (np.asarray(outcome) == TIME_LIMIT)
    return np.array(obs, np.float32), np.asarray(reward), ended & ~truncated, truncated, np.asarray(outcome), np.asarray(step)


class UavNavEnv(gymnasium.Env):
    """One UAV of :class:`xuav_jax.sim.env.NavEnv` as a ``gymnasium.Env`` (numpy in and out).

    ``env``: a scene kind (``"suburban"``, ``"urban"``), an :class:`xuav_jax.sim.env.EnvConfig`
    (settings by path: ``tree.replace(EnvConfig(), "max_steps", 300)``) or a built ``NavEnv``
    (shares its tables and compiled programs); ``max_episode_steps`` its time limit (default:
    the config's ``max_steps``).  Seeds and episodes: the module docstring.  Stepping after
    ``terminated`` or ``truncated`` raises :class:`ResetNeeded`.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, env: NavEnv | EnvConfig | str | None = None, *, scene: str | None = None, render_mode=None,
                 max_episode_steps: int | None = None):
        _render_mode(render_mode)
        self.nav = _time_limited(_nav_env(env, scene), max_episode_steps)
        self.observation_space = observation_space(self.nav.layout)
        self.action_space = action_space()
        self._reset_fn, self._step_fn = _single_programs(self.nav)
        self._state = None
        self._ended = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode: of ``seed`` (episode ``options["episode"]``, default 0), else the next
        one after the last (or of a seed drawn from ``np_random`` on the first reset)."""
        options = _options(options, "episode")
        episode = options.pop("episode", None)
        if options:
            raise GymnasiumError(f"unknown reset option(s) {', '.join(map(repr, options))}; valid: 'episode'")
        if episode is not None and (isinstance(episode, bool) or not isinstance(episode, (int, np.integer))
                                    or not 0 <= episode < MAX_EPISODES):
            raise GymnasiumError(f"options['episode'] must be an integer in [0, {MAX_EPISODES - 1}] (an episode of an "
                                 f"evaluation, which flies at most {MAX_EPISODES}), got {episode!r}")
        if seed is not None:
            seed = _seed(seed)
        elif episode is not None:
            raise GymnasiumError("options['episode'] picks an episode of a seed: pass seed= too")
        super().reset(seed=seed)
        if seed is None and self._state is not None:
            key = self._state.info["rng"]  # the next episode, as AutoReset starts it
        else:
            if seed is None:
                seed = int(self.np_random.integers(MAX_SEED + 1))
            k = int(episode or 0)
            key = episode_keys(seed, k + 1)[k]
        self._state = self._reset_fn(key)
        self._ended = False
        obs, *_, outcome, step = _readout(self._state)
        return obs, {"outcome": str(_OUTCOME_NAMES[outcome]), "step": int(step)}

    def step(self, action):
        """One 10 Hz control step: ``(obs (F,), reward, terminated, truncated, info)``."""
        if self._ended:
            raise ResetNeeded("call reset() first: " + ("no episode has started" if self._state is None
                                                       else "the episode has ended"))
        self._state = self._step_fn(self._state, _actions(action, (features.NUM_ACTIONS,)))
        obs, reward, terminated, truncated, outcome, step = _readout(self._state)
        self._ended = bool(terminated or truncated)
        return (obs, float(reward), bool(terminated), bool(truncated),
                {"outcome": str(_OUTCOME_NAMES[outcome]), "step": int(step)})


class UavNavVectorEnv(VectorEnv):
    """``num_envs`` UAVs of one :class:`xuav_jax.sim.env.NavEnv` as a ``gymnasium.vector.VectorEnv``.

    Each ``step`` is one jitted, vmapped program over all sub-envs (numpy in and out);
    autoreset is ``NEXT_STEP`` (module docstring).  ``env`` and ``max_episode_steps`` as
    :class:`UavNavEnv` (``gymnasium.make_vec`` passes the spec's); ``spec.max_episode_steps`` is
    the time limit.  ``info["outcome"]`` (N,) names each sub-env's outcome (``"running"``
    until its episode ends), ``info["step"]`` (N,) its episode's step count; each key has its
    ``_key`` mask (all True), Gymnasium's vector info convention.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)

    def __init__(self, num_envs: int, env: NavEnv | EnvConfig | str | None = None, *, scene: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, render_mode=None,
                 max_episode_steps: int | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise GymnasiumError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in self.AUTORESET_MODES:
            raise GymnasiumError(f"autoreset_mode must be one of {', '.join(m.value for m in self.AUTORESET_MODES)}, "
                                 f"got {autoreset_mode!r}")
        _render_mode(render_mode)
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.num_envs = int(num_envs)
        self.nav = _time_limited(_nav_env(env, scene), max_episode_steps)
        self.single_observation_space = observation_space(self.nav.layout)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._reset_fn, self._step_fn, self._step_same_fn, self._reset_where_fn = _vector_programs(self.nav)
        self._state = None
        self._autoreset = np.zeros(self.num_envs, np.bool_)

    @property
    def spec(self):
        """The spec ``gymnasium.make_vec`` gave (``None`` built by hand), with this env's time limit as
        ``max_episode_steps``."""
        spec = self.__dict__.get("_spec")
        return None if spec is None else dataclasses.replace(spec, max_episode_steps=self.nav.config.max_steps)

    @spec.setter
    def spec(self, value) -> None:
        self._spec = value

    def _keys(self, seed) -> jax.Array:
        """One reset key per sub-env for ``seed`` (module docstring)."""
        n = self.num_envs
        if seed is not None and not isinstance(seed, (list, tuple)):
            return episode_keys(seed, n)
        seeds = [None] * n if seed is None else list(seed)
        if len(seeds) != n:
            raise GymnasiumError(f"a list of seeds needs one per sub-env ({n}), got {len(seeds)}")
        keys = []
        for k, s in enumerate(seeds):
            if s is not None:
                keys.append(episode_keys(s, 1)[0])
            elif self._state is not None:
                keys.append(self._state.info["rng"][k])
            else:
                keys.append(episode_keys(int(self.np_random.integers(MAX_SEED + 1)), 1)[0])
        return jnp.stack(keys)

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every sub-env (or those of ``options["reset_mask"]``): ``(obs (N, F), info)``."""
        options = _options(options, "reset_mask")
        mask = options.pop("reset_mask", None)
        if options:
            raise GymnasiumError(f"unknown reset option(s) {', '.join(map(repr, options))}; valid: 'reset_mask'")
        if seed is not None and not isinstance(seed, (list, tuple)):
            seed = _seed(seed)
            super().reset(seed=seed)
        if mask is None:
            self._state = self._reset_fn(self._keys(seed))
            self._autoreset[:] = False
        else:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,) or not mask.any():
                raise GymnasiumError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) "
                                     f"with a True, got {mask.dtype} {mask.shape}")
            if self._state is None:
                raise ResetNeeded("options['reset_mask'] resets some sub-envs: reset all of them first")
            self._state = self._reset_where_fn(self._state, self._keys(seed), mask)
            self._autoreset &= ~mask
        obs, *_, outcome, step = _readout(self._state)
        return obs, self._info(outcome, step)

    def step(self, actions):
        """One 10 Hz control step of every sub-env, actions (N, 2):
        ``(obs (N, F), rewards (N,), terminated (N,), truncated (N,), info)``."""
        if self._state is None:
            raise ResetNeeded("call reset() before step()")
        actions = _actions(actions, (self.num_envs, features.NUM_ACTIONS))
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            self._state, stepped = self._step_same_fn(self._state, actions)
            final_obs, reward, terminated, truncated, final_outcome, final_step = _readout(stepped)
            obs, *_, outcome, step = _readout(self._state)
            info = self._info(outcome, step)
            ended = terminated | truncated
            if ended.any():  # Gymnasium's SAME_STEP convention (SyncVectorEnv): objects, None where running
                info["final_obs"] = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(ended):
                    info["final_obs"][i] = final_obs[i]
                info["_final_obs"] = ended.copy()
                info["final_info"] = {"outcome": _OUTCOME_NAMES[final_outcome], "_outcome": ended.copy(),
                                      "step": final_step.astype(np.int64), "_step": ended.copy()}
                info["_final_info"] = ended.copy()
            return obs, reward.astype(np.float64), terminated, truncated, info
        self._state = self._step_fn(self._state, actions, self._autoreset)
        obs, reward, terminated, truncated, outcome, step = _readout(self._state)
        self._autoreset = terminated | truncated
        return obs, reward.astype(np.float64), terminated, truncated, self._info(outcome, step)

    def _info(self, outcome, step) -> dict:
        every = np.ones(self.num_envs, np.bool_)
        return {"outcome": _OUTCOME_NAMES[outcome], "_outcome": every, "step": step.astype(np.int64), "_step": every.copy()}


def made_by_gymnasium(env: NavEnv | EnvConfig | str | None = None, *, scene: str | None = None,
                      render_mode=None) -> UavNavEnv:
    """The single env as ``gymnasium.make(ENV_ID, ...)`` builds it: its time limit left to the
    ``TimeLimit`` wrapper Gymnasium puts around it (``max_episode_steps``, :data:`TIME_LIMIT_STEPS`
    by default), since Gymnasium hands that count to the wrapper alone."""
    nav = _nav_env(env, scene)
    if nav.config.max_steps != TIME_LIMIT_STEPS:
        raise GymnasiumError(f"the env config's max_steps is {nav.config.max_steps}, but under gymnasium.make the time "
                             f"limit is max_episode_steps: pass max_episode_steps={nav.config.max_steps}")
    return UavNavEnv(nav, render_mode=render_mode, max_episode_steps=NO_LIMIT)


if ENV_ID not in gymnasium.registry:  # on import, as Gymnasium's own suites register theirs
    gymnasium.register(ENV_ID, entry_point="xuav_jax.interop.gymnasium:made_by_gymnasium",
                       vector_entry_point="xuav_jax.interop.gymnasium:UavNavVectorEnv",
                       max_episode_steps=TIME_LIMIT_STEPS)
