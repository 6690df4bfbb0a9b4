"""The one config tree: ``Config(env, train, sac)``, its presets, and overrides from command lines.

    env     EnvConfig (xuav_jax.sim.env): scene, layouts, episodes, physics
      camera  CameraConfig (xuav_jax.sim.depth): the depth camera
      reward  RewardConfig (xuav_jax.sim.reward): eqs. (1)-(5)
      starts  StartConfig (xuav_jax.sim.starts): where training episodes start
    train   TrainConfig (xuav_jax.sac.config): the loop, budgets, evaluations
    sac     SACConfig (xuav_jax.sac.config): the algorithm

Every leaf is documented once (the string under its field) and set by its dotted path: in
code ``tree.replace(config, "env.reward.alpha1", 40)``; on any command line that builds an env
or trains, ``--set env.reward.alpha1=40`` or ``--env.reward.alpha1 40`` (``--alpha1 40`` where
the last name is unique in the tree; :func:`xuav_jax.cli.add_config_arguments`).  Presets are values of the
tree (Playground's ``default_config()`` plus overrides): ``cpu`` for this project's 2-core
machines, ``gpu`` for one H100.  :func:`xuav_jax.tree.validate` checks every value once.
"""

from __future__ import annotations

import dataclasses

import jax

from xuav_jax import tree
from xuav_jax.sac.config import SACConfig, TrainConfig
from xuav_jax.scenes.splits import VALIDATION_LAYOUTS
from xuav_jax.sim.env import EnvConfig
from xuav_jax.sim.reward import RewardConfig
from xuav_jax.sim.starts import StartConfig
from xuav_jax.tree import ConfigError


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything a training run or an evaluation is made of."""

    env: EnvConfig = EnvConfig()
    """the environment"""
    train: TrainConfig = TrainConfig()
    """the training loop"""
    sac: SACConfig = SACConfig()
    """the algorithm"""

    def check(self):
        t = self.train
        return [
            (t.replay_capacity >= self.sac.batch_size, "train.replay_capacity must be >= sac.batch_size"),
            (t.total_env_steps == 0 or t.total_env_steps >= min(t.learning_starts, t.replay_capacity) + t.num_envs,
             "train.total_env_steps must exceed train.learning_starts (no update would ever run)"),
        ]


_RECIPE = Config(
    env=EnvConfig(layouts=32, starts=StartConfig(near_goal_start_prob=0.2), reward=RewardConfig(delta=0.997)),
    train=TrainConfig(
        total_env_steps=720_000,
        eval_every_steps=120_000,
        checkpoint_every_s=120.0,
        replay_capacity=1_000_000,
        updates_per_iteration=2,
        select_scene_seeds=VALIDATION_LAYOUTS,
        eval_during_episodes=500,
        select_tolerance=0.015,
    ),
    sac=SACConfig(actor_hidden=(128, 128), critic_hidden=(128, 128), critic_layer_norm=False),
)
"""The training recipe: 16 envs, 2 SAC updates of batch 256 per iteration through 128-wide
actor and critics (without LayerNorm), eq. (3)'s delta = 0.997 (a hover step costs
alpha_1 * 0.003 * d / d_0: with delta = 1 hovering is free, and the policy hovered in front of
tall buildings), 32 suburban layouts (the committed one and generated 1000-1030; a step costs
the same as with 9, the build 10 s more), a fifth of the episodes started at
rest near the goal, 720k env steps and no wall-clock cap (the recipe is its steps).  Every 120k
steps the deterministic policy flies 500 episodes spread over suburban validation layouts 4-8
(tiled, each episode in a random one); the latest policy within 1.5 points of the best ships
(near 97.5% a difference of two 500-episode rates has a standard error of 1.0 point: an early
policy that wins by less is a coin, and the early picks were the ones that failed on urban).
The widths and delta were chosen on 2,000 episodes of suburban and urban validation layouts
4-8 (``experiments/results/recipe_validation.json``), the layouts and the pick against a
cosine learning-rate decay over seeds 0-3 on validation layouts
(``experiments/results/recipe_candidates_{A,B}.json``; docs/recipe.md says what it gives)."""

_GPU = tree.replace(_RECIPE, {
    "train.num_envs": 1024,
    "train.updates_per_iteration": 8,
    "sac.batch_size": 4096,
    "train.replay_capacity": 1024 * 1024,
    "train.learning_starts": 100_000,
    "train.total_env_steps": 6_000_000,
    "train.eval_every_steps": 750_000,
    "train.iterations_per_call": 100,
    "train.checkpoint_every_s": 600.0,
})
"""The GPU recipe: the same env, reward, starts, networks and selection as the cpu recipe, with
1,024 envs, 8 updates of batch 4,096 per iteration (the shape that reached 95% in 50 s on one
H100 before, docs/results.md), a 1M-row replay and 6M env steps, evaluated every 750k."""

_WIND = {
    "env.calm_share": 0.5,
    "env.wind.mean_speed": 4.0,
    "env.wind.speed_spread": 4.0,
    "env.wind.gust_intensity": 1.2,
    "env.depth_noise.range_noise": 0.0033,
    "env.depth_noise.dropout": 0.02,
}
"""Training for wind: half the episodes in calm air with a noiseless camera, the other
half in a mean wind drawn from 0-8 m/s towards a random direction with gusts of 1.2 m/s (the
robustness sweep's gusts at 6 m/s) and ZED 2-like depth noise; the validation flights that pick
the policy fly the same mixture.  Fixed before any of its numbers were seen."""

PRESETS: dict[str, Config] = {
    # 2 CPU cores: the updates set the pace (about 2,000 env-steps/s); the step budget ends
    # the run, so a seed gives the same policy on every run of one machine, whatever its load.
    "cpu": _RECIPE,
    # One GPU: thousands of envs, large batches.  Several seeds at once: python -m xuav_jax.release seeds.
    "gpu": _GPU,
    # The same recipes trained for wind and depth noise, keeping calm air (_WIND).
    "cpu-wind": tree.replace(_RECIPE, _WIND),
    "gpu-wind": tree.replace(_GPU, _WIND),
}


def default_preset_name() -> str:
    """``cpu`` on the CPU backend, else ``gpu``."""
    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def preset(name: str) -> Config:
    """The named preset; ``ConfigError`` naming the valid ones otherwise."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of: {', '.join(PRESETS)}")
    return PRESETS[name]


def from_dict(data: dict) -> Config:
    """The config a run folder or policy card recorded (``tree.to_dict``)."""
    return tree.from_dict(Config, data)
