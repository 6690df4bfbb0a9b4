"""Every SAC and training-loop hyperparameter, one documented field each, plus presets.

``SACConfig`` holds the algorithm (networks, losses, optimisers); ``TrainConfig`` holds the
loop (how many envs, updates, steps) and nests a ``SACConfig``.  The ``doc`` of each field is
what ``python -m xuav_jax.train --help`` prints, so it is the one place a field is explained.

Presets: ``cpu`` is sized for a 2-core laptop-class CPU, ``gpu`` for one H100 (thousands of
envs, big batches).  ``default_preset_name()`` picks one from ``jax.default_backend()``.
"""

from __future__ import annotations

import dataclasses
import typing


def _field(default, doc: str):
    """A dataclass field whose one-line ``doc`` becomes its ``--help`` text."""
    return dataclasses.field(default=default, metadata={"doc": doc})


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic (Haarnoja et al. 2018, automatic temperature) hyperparameters."""

    actor_hidden: tuple[int, ...] = _field((256, 256), "actor MLP hidden layer widths")
    critic_hidden: tuple[int, ...] = _field((256, 256), "critic (each Q network) MLP hidden layer widths")
    critic_layer_norm: bool = _field(True, "LayerNorm after every critic hidden layer")
    num_critics: int = _field(2, "Q networks in the critic ensemble; targets use their minimum (2 = twin Q)")
    actor_lr: float = _field(3e-4, "actor Adam learning rate")
    critic_lr: float = _field(3e-4, "critic Adam learning rate")
    alpha_lr: float = _field(3e-4, "entropy temperature (log alpha) Adam learning rate")
    max_grad_norm: float = _field(0.0, "clip actor/critic gradients to this global norm (0 = no clipping)")
    batch_size: int = _field(256, "transitions sampled from the replay buffer per gradient update")
    gamma: float = _field(0.99, "discount factor gamma")
    tau: float = _field(0.005, "Polyak averaging rate of the target critics")
    reward_scale: float = _field(1.0, "multiplies rewards in the critic target")
    init_alpha: float = _field(1.0, "initial entropy temperature alpha")
    target_entropy_per_dim: float = _field(-1.0, "target entropy per action dimension (-1 = the usual -action_dim)")
    normalize_observations: bool = _field(True, "running mean/std observation normalisation (saved with the policy)")
    obs_std_min: float = _field(0.1, "floor on the normaliser's std, so a feature rarely seen non-zero cannot blow up")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The training loop: env count, step budget, updates per iteration, replay, checkpoints."""

    num_envs: int = _field(16, "parallel environments stepped by each training iteration")
    total_env_steps: int = _field(200_000, "stop after this many environment steps (summed over envs)")
    time_budget_s: float = _field(0.0, "also stop once training has run this many wall-clock seconds (0 = no limit)")
    updates_per_iteration: int = _field(4, "SAC gradient updates after each vectorised env step")
    iterations_per_call: int = _field(50, "training iterations fused into one jitted lax.scan call (one log point)")
    replay_capacity: int = _field(300_000, "replay ring-buffer capacity in transitions")
    learning_starts: int = _field(5_000, "env steps of uniform-random actions first; updates wait for this many stored transitions")
    layouts: int = _field(1, "scene layouts trained on, tiled side by side: the committed one plus generated seeds 1000, 1001, ... (each episode starts in a random one)")
    seed: int = _field(0, "random seed (networks, envs, sampling)")
    checkpoint_every_s: float = _field(300.0, "wall-clock seconds between checkpoints (0 = after every call)")
    eval_episodes: int = _field(100, "deterministic-policy evaluation episodes at the end of training")
    eval_every_s: float = _field(0.0, "wall-clock seconds between deterministic evaluations during training, which pick the best policy (0 = none: the last policy ships)")
    eval_during_episodes: int = _field(100, "episodes per evaluation during training (seeds distinct from the final evaluation's)")
    random_start_prob: float = _field(0.0, "probability that a training episode starts at rest at a random clear spot within 120 m of its goal instead of the workspace centre (the evaluations always start at the centre)")
    random_start_near: float = _field(0.0, "if > 0, random starts lie within this many metres of an obstacle surface (and at least 3 m) and face it, within 45 deg; 0 = anywhere clear, facing a random way")
    near_goal_start_prob: float = _field(0.0, "probability that a training episode starts at rest 4-16 m from its goal (a clear spot, a random heading), the last metres of a flight that centre starts only reach at speed (the evaluations always start at the centre)")
    select_scene_seeds: tuple[int, ...] = _field((), "the evaluations during training fly these generated layouts of the training scene (scene seeds, tiled; validation layouts no result table reports) instead of the training env; empty = the training env; unused without eval_every_s or on the toy env")
    sac: SACConfig = dataclasses.field(default_factory=SACConfig, metadata={"doc": "algorithm hyperparameters"})


PRESETS: dict[str, TrainConfig] = {
    # 2 CPU cores: one update at batch 256 costs ~7 ms, so few envs and few updates per step.
    # `make train` stops after 25 min of training (the issue allows 45 with compilation and the
    # final evaluation), evaluating every 4 min to ship the best policy.  From the ablation
    # (experiments/results/ablation_cpu.json): 2 updates per iteration instead of 4 and critics
    # without LayerNorm each ran more env steps in the same time and scored higher here; nine
    # suburban layouts instead of one lifted unseen layouts and the urban scene to 98%.  The
    # evaluations that pick the shipped policy fly validation layouts (suburban seeds 4-6,
    # which no result table reports), 300 episodes each time: picking on the training layouts
    # did not predict the unseen ones (policy_selection.json).  A fifth of the episodes start at
    # rest 4-16 m from the goal: without them the policy had only ever reached the last metres
    # at speed, and in the urban scene it stalled there beside tall buildings; with them two
    # seeds out of two flew the urban rows at 98-100% (train_cpu_near_goal*.json).
    "cpu": TrainConfig(
        total_env_steps=20_000_000,
        time_budget_s=1500.0,
        eval_every_s=240.0,
        checkpoint_every_s=120.0,
        replay_capacity=1_000_000,
        updates_per_iteration=2,
        layouts=9,
        select_scene_seeds=(4, 5, 6),
        eval_during_episodes=300,
        near_goal_start_prob=0.2,
        sac=SACConfig(critic_layer_norm=False),
    ),
    # One H100: updates, not envs, dominate, so many envs and big batches per update.  On D GPUs
    # (--devices) the same global envs and batch are split D ways; the capacity 2^21 is a
    # multiple of num_envs, which a replay split over several devices needs.
    "gpu": TrainConfig(
        num_envs=1024,
        total_env_steps=20_000_000,
        updates_per_iteration=8,
        iterations_per_call=20,
        replay_capacity=2_097_152,
        learning_starts=100_000,
        checkpoint_every_s=600.0,
        sac=SACConfig(batch_size=4096),
    ),
}


def default_preset_name() -> str:
    """``cpu`` on the CPU backend, else ``gpu``."""
    import jax

    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def preset(name: str) -> TrainConfig:
    """The named preset; ``ValueError`` naming the valid ones otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of: {', '.join(PRESETS)}")
    return PRESETS[name]


def flat_fields() -> list[tuple[str, type, str]]:
    """``(name, type, doc)`` of every leaf field: the ``TrainConfig`` fields, then ``SACConfig``'s."""
    out = []
    for cls in (TrainConfig, SACConfig):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name != "sac":
                out.append((f.name, hints[f.name], f.metadata["doc"]))
    return out


def get_flat(config: TrainConfig, name: str):
    """Value of leaf field ``name`` (a ``TrainConfig`` or nested ``SACConfig`` field)."""
    return getattr(config.sac, name) if name in SAC_FIELDS else getattr(config, name)


def replace_flat(config: TrainConfig, **overrides) -> TrainConfig:
    """``config`` with leaf fields replaced by name, wherever they live."""
    sac_over = {k: v for k, v in overrides.items() if k in SAC_FIELDS}
    top_over = {k: v for k, v in overrides.items() if k not in SAC_FIELDS}
    unknown = set(top_over) - TRAIN_FIELDS
    if unknown:
        raise ValueError(f"unknown config field(s): {', '.join(sorted(unknown))}")
    return dataclasses.replace(config, sac=dataclasses.replace(config.sac, **sac_over), **top_over)


def to_dict(config: TrainConfig) -> dict:
    """JSON-ready dict (tuples become lists)."""
    return dataclasses.asdict(config)


def from_dict(d: dict) -> TrainConfig:
    """Inverse of ``to_dict``; ``ValueError`` on unknown fields."""
    d = dict(d)
    sac = dict(d.pop("sac", {}))
    for name in ("actor_hidden", "critic_hidden"):
        if name in sac:
            sac[name] = tuple(int(w) for w in sac[name])
    if "select_scene_seeds" in d:
        d["select_scene_seeds"] = tuple(int(x) for x in d["select_scene_seeds"])
    unknown = (set(d) - TRAIN_FIELDS) | (set(sac) - SAC_FIELDS)
    if unknown:
        raise ValueError(f"unknown config field(s): {', '.join(sorted(unknown))}")
    return TrainConfig(**d, sac=SACConfig(**sac))


def validate(config: TrainConfig) -> None:
    """``ValueError`` with a one-line reason if the values cannot make a run."""
    c, s = config, config.sac
    checks = [
        (c.num_envs >= 1, "num_envs must be >= 1"),
        (c.total_env_steps >= 0, "total_env_steps must be >= 0"),
        (c.updates_per_iteration >= 1, "updates_per_iteration must be >= 1"),
        (c.layouts >= 1, "layouts must be >= 1"),
        (0.0 <= c.random_start_prob <= 1.0, "random_start_prob must be in [0, 1]"),
        (0.0 <= c.near_goal_start_prob <= 1.0, "near_goal_start_prob must be in [0, 1]"),
        (c.random_start_near == 0.0 or c.random_start_near > 3.0, "random_start_near must be 0 or > 3 (metres)"),
        (c.iterations_per_call >= 1, "iterations_per_call must be >= 1"),
        (c.replay_capacity >= c.num_envs, "replay_capacity must be >= num_envs"),
        (c.replay_capacity >= s.batch_size, "replay_capacity must be >= batch_size"),
        (c.learning_starts >= 0, "learning_starts must be >= 0"),
        (c.checkpoint_every_s >= 0, "checkpoint_every_s must be >= 0"),
        (c.time_budget_s >= 0, "time_budget_s must be >= 0"),
        (c.eval_every_s >= 0, "eval_every_s must be >= 0"),
        (c.eval_during_episodes >= 1, "eval_during_episodes must be >= 1"),
        (all(x >= 0 for x in c.select_scene_seeds), "select_scene_seeds must be >= 0"),
        (c.eval_episodes >= 0, "eval_episodes must be >= 0"),
        (len(s.actor_hidden) >= 1 and len(s.critic_hidden) >= 1, "actor_hidden and critic_hidden need at least one layer"),
        (all(w >= 1 for w in s.actor_hidden) and all(w >= 1 for w in s.critic_hidden), "hidden widths must be >= 1"),
        (s.num_critics >= 1, "num_critics must be >= 1"),
        (s.batch_size >= 1, "batch_size must be >= 1"),
        (0.0 <= s.gamma <= 1.0, "gamma must be in [0, 1]"),
        (0.0 < s.tau <= 1.0, "tau must be in (0, 1]"),
        (s.init_alpha > 0.0, "init_alpha must be > 0"),
        (min(s.actor_lr, s.critic_lr, s.alpha_lr) > 0.0, "learning rates must be > 0"),
        (s.max_grad_norm >= 0.0, "max_grad_norm must be >= 0"),
        (s.obs_std_min > 0.0, "obs_std_min must be > 0"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)


TRAIN_FIELDS = frozenset(f.name for f in dataclasses.fields(TrainConfig))
SAC_FIELDS = frozenset(f.name for f in dataclasses.fields(SACConfig))
