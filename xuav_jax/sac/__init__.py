"""Soft Actor-Critic, hand-written: networks, losses, replay, the jitted loop, checkpoints.

Files follow the data flow: ``config`` (hyperparameters) -> ``networks`` (actor, critics,
normaliser, ``policy_apply``) -> ``losses`` -> ``replay`` -> ``training`` (the jitted
iteration) -> ``run_folder``, ``selection``, ``loop`` (the host loop) -> ``checkpoint``
(training state, exported policy); ``run`` is the one way in (``Run``: a run folder's lifecycle).  ``toy`` is a tiny env with the navigation env's contract,
for tests.
"""

from xuav_jax.sac.checkpoint import (
    CheckpointError,
    ContractMismatchError,
    GridMismatchError,
    export_policy,
    load_checkpoint,
    load_policy,
    load_policy_params,
    read_checkpoint_meta,
    save_checkpoint,
)
from xuav_jax.sac.config import SACConfig, TrainConfig
from xuav_jax.sac.networks import policy_apply
from xuav_jax.sac.training import Trainer, TrainingState, make_trainer

__all__ = [
    "CheckpointError",
    "ContractMismatchError",
    "GridMismatchError",
    "SACConfig",
    "TrainConfig",
    "Trainer",
    "TrainingState",
    "export_policy",
    "load_checkpoint",
    "load_policy",
    "load_policy_params",
    "make_trainer",
    "policy_apply",
    "read_checkpoint_meta",
    "save_checkpoint",
]
