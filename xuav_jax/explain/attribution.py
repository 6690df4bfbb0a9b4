"""Moving-window gradient attribution (paper IV, Fig. 1).

For a window of steps ``W .. W + window - 1`` the gradient of each deterministic action
(velocity command, yaw-rate command) with respect to each of the 29 inputs is taken at every
step with ``jax.jacobian`` of the jitted policy, then averaged over the window.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp


def make_window_gradients(policy_fn: Callable[[jax.Array], jax.Array]):
    """Jitted ``obs_window (window, 29) -> mean gradients (2, 29)`` for ``policy_fn``.

    Row 0 is d(velocity action)/d(features), row 1 d(yaw-rate action)/d(features).
    """
    jac = jax.jacobian(policy_fn)

    @jax.jit
    def window_gradients(obs_window: jax.Array) -> jax.Array:
        return jnp.mean(jax.vmap(jac)(obs_window), axis=0)

    return window_gradients
