"""Batched episode rollouts: every env runs exactly one episode (host loop over jitted chunks).

With ``devices`` > 1 the episodes are split over this process's devices (``shard_map``, no
communication): each device runs its block of episodes, and episode ``k`` keeps its reset key
and its index, so the results match the one-device run.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from xuav_jax.env import OUTCOMES, NavEnv
from xuav_jax.parallel import AXIS, SPLIT, DataParallel, device_mesh

TIME_MAJOR = jax.sharding.PartitionSpec(None, AXIS)  # (steps, episodes, ...) split on the episodes


def run_episodes(env: NavEnv, policy: Callable[[jnp.ndarray], jnp.ndarray], num_episodes: int,
                 seed: int = 0, record: bool = False, chunk: int = 50, progress=None,
                 devices: int | None = 1) -> dict:
    """Run ``num_episodes`` episodes in parallel (one per env) until each has ended once.

    ``policy`` maps observations (num_episodes, 29) to actions (num_episodes, 2).  Episode
    ``k`` always uses the reset key ``split(PRNGKey(seed), num_episodes)[k]``, so a seed
    gives the same goals and flights.  Returns per-episode ``outcome`` (index into
    :data:`OUTCOMES`), ``length``, ``return`` and, with ``record``, per-step arrays
    ``obs`` (T, N, 29), ``action`` (T, N, 2), ``xy`` (T + 1, N, 2), ``yaw`` (T + 1, N)
    and the ``goal`` (N, 2); steps after an episode's end are padding (see ``length``).

    ``devices``: split the episodes over this many local devices (``None``: all); a count that
    does not divide ``num_episodes`` gets padding episodes that start finished and are dropped.
    ``DeviceError`` if there are fewer devices.
    """
    dp = DataParallel(device_mesh(devices, local=True))
    n = num_episodes
    n_run = -(-n // dp.size) * dp.size  # episodes padded to a multiple of the devices
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    if n_run > n:
        keys = jnp.concatenate([keys, jnp.broadcast_to(keys[:1], (n_run - n, *keys.shape[1:]))])
    state = dp.jit(jax.vmap(env.reset), SPLIT, SPLIT)(keys)

    def one(carry, _):
        s, alive = carry
        act = policy(s.obs)
        nxt = jax.vmap(env.step)(s, act)
        rec = (s.obs, act, s.pipeline_state.qpos)
        ended = alive & (nxt.done > 0)
        # Freeze finished episodes (their auto-reset successor is not part of the run).
        nxt = jax.tree_util.tree_map(
            lambda a, b: jnp.where(alive.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), nxt, s)
        return (nxt, alive & ~ended), (rec, ended, nxt.info["outcome"], nxt.metrics["episode_return"], nxt.metrics["episode_length"])

    run_chunk = dp.jit(lambda c: jax.lax.scan(one, c, None, length=chunk), SPLIT, (SPLIT, TIME_MAJOR))
    carry = (state, jax.device_put(np.arange(n_run) < n, state.obs.sharding))  # padding starts finished
    goal = np.asarray(state.info["goal"])[:n]
    outcome = np.zeros(n, np.int64)
    length = np.zeros(n, np.int64)
    ret = np.zeros(n, np.float64)
    obs_l, act_l, qpos_l = [], [], []
    max_chunks = -(-env.config.max_steps // chunk)
    for _ in range(max_chunks):
        carry, (rec, ended, oc, er, st) = run_chunk(carry)
        ended, oc, er, st = (np.asarray(x)[:, :n] for x in (ended, oc, er, st))
        for t in range(chunk):
            idx = np.nonzero(ended[t])[0]
            outcome[idx], ret[idx], length[idx] = oc[t, idx], er[t, idx], st[t, idx]
        if record:
            obs_l.append(np.asarray(rec[0])[:, :n]); act_l.append(np.asarray(rec[1])[:, :n])
            qpos_l.append(np.asarray(rec[2])[:, :n])
        if progress is not None:
            progress(int((~np.asarray(carry[1])[:n]).sum()))
        if not bool(np.asarray(carry[1]).any()):
            break
    out = {"outcome": outcome, "length": length, "return": ret, "goal": goal}
    if record:
        qpos = np.concatenate(qpos_l + [np.asarray(carry[0].pipeline_state.qpos)[None, :n]], 0)
        out.update(obs=np.concatenate(obs_l), action=np.concatenate(act_l), xy=qpos[..., :2], yaw=qpos[..., 2])
    return out


def outcome_counts(outcome: np.ndarray) -> dict[str, int]:
    """Counts per outcome name (``running`` excluded)."""
    return {name: int((outcome == i).sum()) for i, name in enumerate(OUTCOMES) if name != "running"}
