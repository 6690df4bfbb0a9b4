"""SAC networks: a tanh-squashed Gaussian MLP actor, an ensemble of LayerNorm Q networks,
and the observation normaliser that belongs to the policy.

The deployed policy is ``policy_apply(params, obs)``: raw observations in, the deterministic
action ``tanh(mean)`` out.  ``params`` holds the actor weights and the normaliser's mean/std,
so the normalisation the policy was trained with always travels with it, and the function
is differentiable w.r.t. ``obs`` (the gradient explanations take ``jax.grad`` of it).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn
from flax import struct

# log std is squashed into [LOG_STD_MIN, LOG_STD_MAX] smoothly (CleanRL's SAC), not clipped,
# so its gradient never vanishes.
LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0


class Actor(nn.Module):
    """Gaussian policy head over an MLP: obs ``(..., obs_size)`` -> mean, log_std ``(..., A)``.

    Layers are named ``hidden_i`` and ``head`` so ``policy_apply`` can rebuild the module from
    the parameter shapes alone.
    """

    action_size: int
    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = obs
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"hidden_{i}")(x))
        mean, raw_log_std = jnp.split(nn.Dense(2 * self.action_size, name="head")(x), 2, axis=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(raw_log_std) + 1.0)
        return mean, log_std


class QNetwork(nn.Module):
    """One Q(s, a): MLP over ``concat(obs, action)``, optional LayerNorm, -> ``(...,)``."""

    hidden: Sequence[int] = (256, 256)
    layer_norm: bool = True

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        for i, width in enumerate(self.hidden):
            x = nn.Dense(width, name=f"hidden_{i}")(x)
            if self.layer_norm:
                x = nn.LayerNorm(name=f"norm_{i}")(x)
            x = nn.relu(x)
        return nn.Dense(1, name="head")(x)[..., 0]


class Critic(nn.Module):
    """``num_critics`` independent Q networks evaluated as one batched (vmapped) network.

    Returns ``(..., num_critics)``; every parameter has a leading ``num_critics`` axis.
    """

    num_critics: int = 2
    hidden: Sequence[int] = (256, 256)
    layer_norm: bool = True

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        ensemble = nn.vmap(
            QNetwork,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=self.num_critics,
        )
        return ensemble(self.hidden, self.layer_norm, name="q")(obs, action)


class SACNetworks(NamedTuple):
    actor: Actor
    critic: Critic


def make_networks(action_size: int, config) -> SACNetworks:
    """The actor and critic modules for a ``SACConfig``."""
    return SACNetworks(
        actor=Actor(action_size=action_size, hidden=tuple(config.actor_hidden)),
        critic=Critic(
            num_critics=config.num_critics,
            hidden=tuple(config.critic_hidden),
            layer_norm=config.critic_layer_norm,
        ),
    )


def sample_tanh_gaussian(mean: jax.Array, log_std: jax.Array, key: jax.Array | None,
                         eps: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample ``a = tanh(mean + std * eps)`` and its log-density ``(...,)``.

    ``eps = jax.random.normal(key, mean.shape)`` unless ``eps`` (``mean.shape``) is given:
    data-parallel training passes each device its rows of one global draw.  The tanh change
    of variables uses ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))``, stable for large ``|u|``.
    """
    if eps is None:
        eps = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + jnp.exp(log_std) * eps
    gaussian = -0.5 * jnp.square(eps) - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(gaussian - log_det, axis=-1)


# --- observation normalisation ---------------------------------------------------------------


@struct.dataclass
class RunningStats:
    """Running mean/variance of observations (parallel Welford / Chan et al. merge)."""

    mean: jax.Array  # (obs_size,)
    var: jax.Array  # (obs_size,)
    count: jax.Array  # () float32, observations seen


def running_stats_init(obs_size: int) -> RunningStats:
    return RunningStats(
        mean=jnp.zeros((obs_size,), jnp.float32),
        var=jnp.ones((obs_size,), jnp.float32),
        count=jnp.zeros((), jnp.float32),
    )


def running_stats_update(stats: RunningStats, obs: jax.Array, axis_name: str | None = None) -> RunningStats:
    """Merge a batch ``(n, obs_size)`` into the running statistics.

    With ``axis_name`` (inside ``shard_map``), the batch is every device's ``obs`` together
    (equal ``n`` on each): its moments are averaged over that axis, so all devices agree.
    """
    n = jnp.asarray(obs.shape[0], jnp.float32)
    if axis_name is None:
        batch_mean = jnp.mean(obs, axis=0)
        batch_var = jnp.var(obs, axis=0)
    else:
        batch_mean = jax.lax.pmean(jnp.mean(obs, axis=0), axis_name)
        batch_var = jax.lax.pmean(jnp.mean(jnp.square(obs - batch_mean), axis=0), axis_name)
        n = n * jax.lax.axis_size(axis_name)
    total = stats.count + n
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * (n / total)
    m2 = stats.var * stats.count + batch_var * n + jnp.square(delta) * (stats.count * n / total)
    return RunningStats(mean=mean, var=m2 / total, count=total)


def normalizer_params(stats: RunningStats, enabled: bool, std_min: float) -> dict:
    """The ``obs_mean``/``obs_std`` entries of the policy params (identity when disabled)."""
    if not enabled:
        return {"obs_mean": jnp.zeros_like(stats.mean), "obs_std": jnp.ones_like(stats.var)}
    return {"obs_mean": stats.mean, "obs_std": jnp.maximum(jnp.sqrt(stats.var), std_min)}


def normalize(obs: jax.Array, obs_mean: jax.Array, obs_std: jax.Array) -> jax.Array:
    """``(obs - mean) / std``; no clipping, so gradients w.r.t. ``obs`` never vanish."""
    return (obs - obs_mean) / obs_std


# --- the deployed policy ---------------------------------------------------------------------


def actor_from_params(actor_params: dict) -> Actor:
    """Rebuild the ``Actor`` module whose parameters these are (widths read from shapes)."""
    layers = actor_params["params"]
    depth = sum(1 for name in layers if name.startswith("hidden_"))
    hidden = tuple(int(layers[f"hidden_{i}"]["kernel"].shape[-1]) for i in range(depth))
    return Actor(action_size=int(layers["head"]["kernel"].shape[-1]) // 2, hidden=hidden)


def policy_apply(params: dict, obs: jax.Array) -> jax.Array:
    """Deterministic action ``tanh(mean)`` ``(..., action_size)`` for raw ``obs`` ``(..., obs_size)``.

    ``params = {"actor": actor variables, "obs_mean": (obs_size,), "obs_std": (obs_size,)}``
    (as written by ``export_policy``).  Pure and differentiable w.r.t. ``obs``.
    """
    mean, _ = actor_from_params(params["actor"]).apply(
        params["actor"], normalize(obs, params["obs_mean"], params["obs_std"])
    )
    return jnp.tanh(mean)
