"""Loading a policy to fly: the shipped one, a checkpoint, or the fly-straight baseline.

``load(policy, checkpoint, env_config.contract)`` returns a pure, jittable ``policy_fn(obs (..., F)) -> action (..., 2)``
that is differentiable w.r.t. ``obs`` (the explanations differentiate it), and a description
naming the weights by their SHA-256, so a recording says which weights flew it, and by their
portable name (``xuav_jax/assets/policies/suburban_sac.msgpack``; :func:`xuav_jax.files.locate`
finds the file again).

:func:`numpy_forward` is the same forward pass in plain numpy, the reference to copy onto a
flight computer: ``a = tanh(W_head[:, :A]^T relu(... relu(W_0^T ((obs - mean) / std) + b_0) ...) + b_head[:A])``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from xuav_jax.files import portable
from xuav_jax.scenes.loading import assets
from xuav_jax.sim import features

POLICIES = ("sac", "straight")


def default_policy() -> Path:
    """The shipped policy, ``xuav_jax/assets/policies/suburban_sac.msgpack`` (its card beside it)."""
    return assets() / "policies" / "suburban_sac.msgpack"


def digest(path) -> str:
    """SHA-256 of a policy file's bytes: a recording names the weights that flew it."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load(policy: str = "sac", checkpoint: str | None = None, contract: features.Contract = features.Contract()):
    """``(policy_fn, description)`` for ``policy`` ``sac`` (``checkpoint``, default the shipped
    policy) or ``straight``; ``CheckpointError`` for a missing or unusable file, and its
    ``ContractMismatchError`` for a policy whose card records another contract (grid, depth range,
    field of view, mount, goal distance) than ``contract`` (the env's: ``EnvConfig.contract``)."""
    if policy == "straight":
        from xuav_jax.flight.baselines import straight_policy

        return straight_policy, {"policy": "straight"}
    from xuav_jax.sac import CheckpointError, load_policy

    if policy != "sac":
        raise CheckpointError(f"unknown policy {policy!r}; valid: {', '.join(POLICIES)}")
    path = Path(checkpoint) if checkpoint else default_policy()
    fn, card = load_policy(path, action_size=features.NUM_ACTIONS, contract=contract)
    return fn, {"policy": "sac", "checkpoint": portable(path), "checkpoint_sha256": digest(path),
                "card_env_steps": card.get("env_steps")}


def numpy_forward(params: dict, obs: np.ndarray) -> np.ndarray:
    """The deterministic action ``(..., A)`` of exported policy ``params`` for raw ``obs`` ``(..., F)``,
    in float32 numpy: normalise, ReLU hidden layers ``hidden_0 .. hidden_{L-1}``, a ``head`` whose
    first ``A`` outputs are the Gaussian mean (the last ``A`` its log-std, unused here), ``tanh``."""
    layers = params["actor"]["params"]
    x = (np.asarray(obs, np.float32) - np.asarray(params["obs_mean"], np.float32)) / np.asarray(params["obs_std"], np.float32)
    depth = sum(1 for name in layers if name.startswith("hidden_"))
    for i in range(depth):
        x = np.maximum(x @ np.asarray(layers[f"hidden_{i}"]["kernel"], np.float32) + np.asarray(layers[f"hidden_{i}"]["bias"], np.float32), 0.0)
    head = x @ np.asarray(layers["head"]["kernel"], np.float32) + np.asarray(layers["head"]["bias"], np.float32)
    return np.tanh(head[..., : head.shape[-1] // 2])
