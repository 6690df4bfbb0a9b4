"""SAC losses (Haarnoja et al. 2018, "SAC: Algorithms and Applications", eqs. 5, 7, 18).

All three take already-normalised observations; ``alpha`` is ``exp(log_alpha)`` and is a
constant inside the critic and actor losses.  Shapes: batch ``B``, action size ``A``,
``N`` critics.

  critic:  y = r_scale * r + gamma * (1 - terminal) * (min_i Q'_i(s', a') - alpha log pi(a'|s')),
           a' ~ pi(.|s');  L = 0.5 * mean_{b, i} (Q_i(s, a) - y)^2
  actor:   L = mean_b (alpha log pi(a~|s) - min_i Q_i(s, a~)),  a~ ~ pi(.|s) (reparameterised)
  alpha:   L = mean_b (-alpha * (log pi(a~|s) + target_entropy)),  gradient w.r.t. log alpha

``terminal`` is 1 only for a true termination; a time-limit truncation keeps bootstrapping.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from xuav_jax.sac.networks import SACNetworks, sample_tanh_gaussian
from xuav_jax.sac.replay import Transition


class SACLosses(NamedTuple):
    critic_loss: callable
    actor_loss: callable
    alpha_loss: callable


def make_losses(networks: SACNetworks, *, gamma: float, reward_scale: float, target_entropy: float) -> SACLosses:
    """The three SAC losses for these networks."""

    def critic_loss(critic_params, actor_params, target_critic_params, alpha, batch: Transition, key, eps=None):
        """Soft Bellman residual; returns ``(loss, q_mean)``.  ``eps`` (B, A): the draw for a' instead of ``key``'s."""
        mean, log_std = networks.actor.apply(actor_params, batch.next_obs)
        next_action, next_log_prob = sample_tanh_gaussian(mean, log_std, key, eps)
        next_q = jnp.min(networks.critic.apply(target_critic_params, batch.next_obs, next_action), axis=-1)
        soft_value = next_q - alpha * next_log_prob
        target = reward_scale * batch.reward + gamma * (1.0 - batch.terminal) * soft_value
        target = jax.lax.stop_gradient(target)
        q = networks.critic.apply(critic_params, batch.obs, batch.action)  # (B, N)
        loss = 0.5 * jnp.mean(jnp.square(q - target[:, None]))
        return loss, jnp.mean(q)

    def actor_loss(actor_params, critic_params, alpha, obs, key, eps=None):
        """Policy KL objective; returns ``(loss, log_prob (B,))`` (log_prob feeds the alpha loss)."""
        mean, log_std = networks.actor.apply(actor_params, obs)
        action, log_prob = sample_tanh_gaussian(mean, log_std, key, eps)
        q = jnp.min(networks.critic.apply(critic_params, obs, action), axis=-1)
        return jnp.mean(alpha * log_prob - q), log_prob

    def alpha_loss(log_alpha, log_prob):
        """Temperature objective (eq. 18) on the actor's ``log_prob`` ``(B,)``."""
        alpha = jnp.exp(log_alpha)
        return jnp.mean(-alpha * jax.lax.stop_gradient(log_prob + target_entropy))

    return SACLosses(critic_loss, actor_loss, alpha_loss)
