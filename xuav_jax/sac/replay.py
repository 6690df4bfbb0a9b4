"""On-device replay: a fixed-capacity ring buffer held in a ``flax.struct`` dataclass.

Adding ``n`` transitions writes rows ``(insert_index + arange(n)) % capacity``, so the oldest
rows are overwritten once the buffer is full.  Everything is a pure function of arrays and can
live inside a jitted ``lax.scan``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One transition per row; leading axes are batch/capacity."""

    obs: jax.Array  # (..., obs_size) raw observation s
    action: jax.Array  # (..., action_size) action a in [-1, 1]
    reward: jax.Array  # (...,) reward r
    terminal: jax.Array  # (...,) 1.0 on a true termination (no bootstrap), 0.0 otherwise
    next_obs: jax.Array  # (..., obs_size) raw next observation s' (pre-reset on episode end)


@struct.dataclass
class ReplayBuffer:
    data: Transition  # every leaf has leading axis ``capacity``
    insert_index: jax.Array  # () int32, row the next transition goes to
    size: jax.Array  # () int32, valid rows (saturates at capacity)

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def replay_init(capacity: int, obs_size: int, action_size: int) -> ReplayBuffer:
    """An empty buffer of ``capacity`` float32 transitions."""
    zeros = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)  # noqa: E731
    return ReplayBuffer(
        data=Transition(
            obs=zeros(obs_size), action=zeros(action_size), reward=zeros(), terminal=zeros(), next_obs=zeros(obs_size)
        ),
        insert_index=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def replay_bytes(capacity: int, obs_size: int, action_size: int) -> int:
    """Bytes of one buffer of ``capacity`` float32 transitions."""
    return 4 * capacity * (2 * obs_size + action_size + 2)


def check_replay_fits(capacity: int, num_seeds: int, obs_size: int, action_size: int, device=None) -> None:
    """``DeviceError`` (one line) unless ``num_seeds`` buffers of ``capacity`` rows fit in 80% of
    the device's memory (a CPU's: its physical memory) and index with int32."""
    import os

    from xuav_jax.parallel import DeviceError

    if capacity >= 2**31:
        raise DeviceError(f"replay_capacity {capacity:,} must be below 2**31 rows (int32 indices)")
    need = num_seeds * replay_bytes(capacity, obs_size, action_size)
    device = device or jax.devices()[0]
    limit = (device.memory_stats() or {}).get("bytes_limit") if hasattr(device, "memory_stats") else None
    if limit is None:
        limit = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > 0.8 * limit:
        raise DeviceError(f"{num_seeds} replay buffer(s) of {capacity:,} rows need {need / 2**30:.1f} GiB; the device has "
                          f"{limit / 2**30:.1f} GiB: lower train.replay_capacity or the seeds")


def replay_add(buffer: ReplayBuffer, batch: Transition) -> ReplayBuffer:
    """Write ``batch`` (leading axis ``n <= capacity``) at the insert index, wrapping around."""
    n = batch.reward.shape[0]
    capacity = buffer.capacity
    if n > capacity:
        raise ValueError(f"cannot add {n} transitions to a buffer of capacity {capacity}")
    rows = (buffer.insert_index + jnp.arange(n, dtype=jnp.int32)) % capacity
    data = jax.tree.map(lambda store, new: store.at[rows].set(new.astype(store.dtype)), buffer.data, batch)
    return ReplayBuffer(
        data=data,
        insert_index=(buffer.insert_index + n) % capacity,
        size=jnp.minimum(buffer.size + n, capacity),
    )


def replay_rows(key: jax.Array, size: jax.Array, batch_size: int) -> jax.Array:
    """``batch_size`` row indices (batch_size,) drawn uniformly, with replacement, from ``[0, size)``."""
    return jax.random.randint(key, (batch_size,), 0, jnp.maximum(size, 1))


def replay_sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Transition:
    """``batch_size`` rows drawn uniformly (with replacement) from the valid rows (:func:`replay_rows`)."""
    rows = replay_rows(key, buffer.size, batch_size)
    return jax.tree.map(lambda store: store[rows], buffer.data)
