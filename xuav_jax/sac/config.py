"""The SAC algorithm and its training loop: two nodes of the config tree (:mod:`xuav_jax.config`).

``SACConfig`` holds the algorithm (networks, losses, optimisers); ``TrainConfig`` holds the
loop (how many envs, updates, steps, evaluations, checkpoints).  The string under each field
is its one documentation, printed by every ``--help``; ``check`` holds its ranges.
"""

from __future__ import annotations

import dataclasses

from xuav_jax.scenes.splits import TRAINING_LAYOUT_SEED, UNSEEN_LAYOUTS


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic (Haarnoja et al. 2018, automatic temperature) hyperparameters."""

    actor_hidden: tuple[int, ...] = (256, 256)
    """actor MLP hidden layer widths"""
    critic_hidden: tuple[int, ...] = (256, 256)
    """critic (each Q network) MLP hidden layer widths"""
    critic_layer_norm: bool = True
    """LayerNorm after every critic hidden layer"""
    num_critics: int = 2
    """Q networks in the critic ensemble; targets use their minimum (2 = twin Q)"""
    actor_lr: float = 3e-4
    """actor Adam learning rate"""
    critic_lr: float = 3e-4
    """critic Adam learning rate"""
    alpha_lr: float = 3e-4
    """entropy temperature (log alpha) Adam learning rate"""
    lr_decay_to: float = 1.0
    """the actor and critic learning rates fall along a cosine from their value to this fraction of it over the run's updates (1 = constant)"""
    max_grad_norm: float = 0.0
    """clip actor/critic gradients to this global norm (0 = no clipping)"""
    batch_size: int = 256
    """transitions sampled from the replay buffer per gradient update"""
    gamma: float = 0.99
    """discount factor gamma"""
    tau: float = 0.005
    """Polyak averaging rate of the target critics"""
    policy_average: float = 0.0
    """Polyak rate of an averaged copy of the actor that evaluations, selection and the shipped policy use (0 = the actor itself)"""
    reward_scale: float = 1.0
    """multiplies rewards in the critic target"""
    init_alpha: float = 1.0
    """initial entropy temperature alpha"""
    target_entropy_per_dim: float = -1.0
    """target entropy per action dimension (-1 = the usual -action_dim)"""
    normalize_observations: bool = True
    """running mean/std observation normalisation (saved with the policy)"""
    obs_std_min: float = 0.1
    """floor on the normaliser's std, so a feature rarely seen non-zero cannot blow up"""

    def check(self):
        return [
            (len(self.actor_hidden) >= 1 and len(self.critic_hidden) >= 1, "actor_hidden and critic_hidden need at least one layer"),
            (all(w >= 1 for w in self.actor_hidden + self.critic_hidden), "hidden widths must be >= 1"),
            (self.num_critics >= 1, "num_critics must be >= 1"),
            (self.batch_size >= 1, "batch_size must be >= 1"),
            (0.0 <= self.gamma <= 1.0, "gamma must be in [0, 1]"),
            (0.0 < self.tau <= 1.0, "tau must be in (0, 1]"),
            (self.init_alpha > 0.0, "init_alpha must be > 0"),
            (self.actor_lr > 0.0, "actor_lr must be > 0"),
            (self.critic_lr > 0.0, "critic_lr must be > 0"),
            (self.alpha_lr > 0.0, "alpha_lr must be > 0"),
            (self.max_grad_norm >= 0.0, "max_grad_norm must be >= 0"),
            (0.0 <= self.lr_decay_to <= 1.0, "lr_decay_to must be in [0, 1]"),
            (0.0 <= self.policy_average <= 1.0, "policy_average must be in [0, 1]"),
            (self.reward_scale > 0.0, "reward_scale must be > 0"),
            (self.obs_std_min > 0.0, "obs_std_min must be > 0"),
        ]


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The training loop: env count, step budget, updates per iteration, replay, evaluations."""

    num_envs: int = 16
    """parallel environments stepped by each training iteration"""
    total_env_steps: int = 200_000
    """stop after this many environment steps (summed over envs): the budget that makes a run reproducible"""
    time_budget_s: float = 0.0
    """a user's wall-clock cap: also stop once training has run this many seconds (0 = none, as every preset); a run it cuts says so in its result and card"""
    updates_per_iteration: int = 4
    """SAC gradient updates after each vectorised env step"""
    iterations_per_call: int = 50
    """training iterations fused into one jitted lax.scan call (one log point)"""
    replay_capacity: int = 300_000
    """replay ring-buffer capacity in transitions"""
    learning_starts: int = 5_000
    """env steps of uniform-random actions first; updates wait for this many stored transitions"""
    seed: int = 0
    """random seed (networks, envs, sampling)"""
    checkpoint_every_s: float = 300.0
    """wall-clock seconds between checkpoints (0 = after every call)"""
    eval_episodes: int = 100
    """deterministic-policy evaluation episodes on the training env at the end of training"""
    eval_every_steps: int = 0
    """env steps between deterministic evaluations during training, which pick the policy that ships (0 = none: the last policy ships)"""
    eval_during_episodes: int = 100
    """episodes per evaluation during training (seeds distinct from the final evaluation's); at least one per selection layout"""
    select_tolerance: float = 0.0
    """the latest evaluated policy whose success is at most this far below the best evaluation's ships (0 = the best; later preferred within the noise)"""
    select_scene_seeds: tuple[int, ...] = ()
    """the evaluations during training fly these generated layouts of the training scene (tiled; validation layouts no result table reports); empty = the training env"""

    def check(self):
        return [
            (self.num_envs >= 1, "num_envs must be >= 1"),
            (self.total_env_steps >= 0, "total_env_steps must be >= 0"),
            (self.updates_per_iteration >= 1, "updates_per_iteration must be >= 1"),
            (self.iterations_per_call >= 1, "iterations_per_call must be >= 1"),
            (self.num_envs <= self.replay_capacity < 2**31, "replay_capacity must be >= num_envs and below 2**31 rows"),
            (self.learning_starts >= 0, "learning_starts must be >= 0"),
            (0 <= self.seed < 2**32, "seed must be in [0, 2**32)"),
            (self.checkpoint_every_s >= 0, "checkpoint_every_s must be >= 0"),
            (self.time_budget_s >= 0, "time_budget_s must be >= 0"),
            (self.eval_every_steps >= 0, "eval_every_steps must be >= 0"),
            (self.eval_during_episodes >= 1, "eval_during_episodes must be >= 1"),
            (not (self.eval_every_steps and self.select_scene_seeds) or self.eval_during_episodes >= len(self.select_scene_seeds),
             f"eval_during_episodes ({self.eval_during_episodes}) must give each of the {len(self.select_scene_seeds)} "
             "selection layouts (train.select_scene_seeds) at least one episode"),
            (0.0 <= self.select_tolerance < 1.0, "select_tolerance must be in [0, 1)"),
            (all(0 <= x < TRAINING_LAYOUT_SEED and x not in UNSEEN_LAYOUTS for x in self.select_scene_seeds),
             f"select_scene_seeds must be validation layouts: >= 0, below {TRAINING_LAYOUT_SEED} (trained on) "
             f"and not {', '.join(map(str, UNSEEN_LAYOUTS))} (reported)"),
            (self.eval_episodes >= 0, "eval_episodes must be >= 0"),
        ]
